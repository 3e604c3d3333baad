"""Exported C vs CasADi's virtual machine vs numpy: the six raw component powers of the whole-engine model.

Baseline: the formulas written out in plain numpy (`benchmarks.plain_numpy.raw_powers`: vectorised over
points, angles and cylinders; the oil pump by its closed form [T18 Eqs. 58/59] instead of the acausal oil
circuit — hence its tolerance). Candidates: the sub-models' own numpy functions (`numpy_raw`, as
tests/test_model.py::test_every_component_equals_its_submodel_alone evaluates them), ``cycle_losses`` in
CasADi's VM, and the `codegen.export_c` library compiled with gcc -O1 and -O2, called through ctypes (the
checked C API).
Set ``MECHLOSS_BENCH_SAMPLES`` to change the grid (default 720); the export and both builds take minutes.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from benchmarks import Case
from benchmarks.bench_friction import lazy
from benchmarks.plain_numpy import RTOL, engine_tables, raw_powers
from mechloss_casadi import COMPONENTS, EngineLossModel, ModelOptions, load_engine
from mechloss_casadi.codegen import CompiledModel, build_shared, export_c
from mechloss_casadi.components import bearings as brg
from mechloss_casadi.components.coolant_pump import coolant_pump_power
from mechloss_casadi.components.fuel_pump import fuel_pump_power
from mechloss_casadi.components.oil_pump import oil_pump_power_closed_form
from mechloss_casadi.components.piston import piston_pack_power
from mechloss_casadi.components.valvetrain import valvetrain_power
from mechloss_casadi.engine.dynamics import main_bearing_loads
from mechloss_casadi.model import POINT_INPUTS
from mechloss_casadi.points import reference_map

N = int(os.environ.get("MECHLOSS_BENCH_SAMPLES", "720"))
#: compared rows: [T18]'s six components (the auxiliaries after them are 0 W on the reference engine)
T18 = 6
#: gcc optimisation levels of the compiled candidates
OPTS = ("-O1", "-O2")


def numpy_raw(spec, grid, point, p_cyl, p_v2, p_v3) -> np.ndarray:
    """The six raw component powers [W] from the sub-models' numpy functions (one point)."""
    g, oil = spec.geometry, spec.lubricant.get_oil()
    omega, mu = float(point["speed"]), float(oil.viscosity(point["T_oil"]))
    loads = main_bearing_loads(g, spec.masses, grid.alpha, omega, p_cyl)
    cyl = loads.cylinders
    pis = piston_pack_power(spec.piston, g.bore, mu, cyl.kinematics.velocity, p_cyl, p_v2, p_v3, cyl.side_force,
                            spec.blowby.crankcase_pressure, grid).total
    geo, law = spec.bearings.resolved(g.bore, g.cylinders), spec.bearings.friction_law
    rod_speed = brg.rod_bearing_speed(omega, cyl.kinematics.rod_angular_velocity, spec.bearings.include_rod_rotation)
    bear = sum(brg.bearing_power(load, mu, speed, **part.kwargs(), grid=grid, law=law, newton_steps=6).total
               for load, speed, part in ((cyl.crank_pin_load, rod_speed, geo.rod), (loads.main_load, omega, geo.main)))
    valv, _ = valvetrain_power(spec.valvetrain, grid.alpha, omega, mu, oil.pressure_viscosity, p_cyl, grid,
                               grid.firing_angles(g.firing_order))
    return np.array([float(pis), float(bear), float(valv), float(coolant_pump_power(omega, spec.coolant_pump)),
                     float(oil_pump_power_closed_form(omega, mu, spec.oil_pump)),
                     float(fuel_pump_power(omega, point["p_rail"], point["fuel"], spec.fuel_pump))])


def operation_count(f: ca.Function) -> int:
    """Elementwise operations of an MX Function: output elements of every instruction, recursing into calls
    (a linear solve counts its solution's elements only, so this is a lower bound of the flops)."""
    if f.is_a("SXFunction"):
        return f.n_instructions() - f.nnz_in() - f.nnz_out()
    if not f.is_a("MXFunction"):   # e.g. a rootfinder: count its outputs (it has no instruction list)
        return f.nnz_out()
    total = 0
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER):
            continue
        x = f.instruction_MX(k)
        total += operation_count(x.which_function()) if op == ca.OP_CALL else x.nnz()
    return total


def _timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def _setup():
    spec = load_engine("tormos2018")
    model, t_build = _timed(lambda: EngineLossModel(spec, ModelOptions(n_samples=N)))
    points = reference_map(spec)
    traces = model.complete_traces(points, None)
    folder = Path(tempfile.mkdtemp(prefix="mechloss_bench_export_"))
    export, t_export = _timed(lambda: export_c(folder / "c", spec, n_samples=N))
    libraries, notes = {}, []
    for opt in OPTS:
        libraries[opt], t_cc = _timed(lambda opt=opt: build_shared(export, folder / opt, opt=opt))
        notes.append(f"gcc {opt} -Wall -Werror: {t_cc:.0f} s wall (2 shared cores), library "
                     f"{libraries[opt].stat().st_size / 1e6:.1f} MB")
    size = export.files["model_c"].stat().st_size / 1e6
    notes = [f"model build {t_build:.1f} s, export (codegen) {t_export:.1f} s, {export.files['model_c'].name} "
             f"{size:.1f} MB", *notes]
    return spec, model, points, traces, export, libraries, notes


def _prepared(notes: list[str], map_notes: list[str]) -> dict:
    """Model, export and compiled libraries (minutes), built on the first call of a selected case only."""
    spec, model, points, traces, export, libraries, build_notes = _setup()
    m, factors = len(points), np.array(spec.calibration.vector())
    arrays = [np.nan_to_num(points[list(POINT_INPUTS)].to_numpy(float), nan=0.0)]
    per_point = [(arrays[0][i], *(np.asfortranarray(traces[k][i]) for k in ("p_cyl", "p_v2", "p_v3")))
                 for i in range(m)]
    compiled = {opt: CompiledModel(lib, export) for opt, lib in libraries.items()}
    vm = export.losses
    wide = [arrays[0].T, *(np.concatenate(list(traces[k]), axis=1) for k in ("p_cyl", "p_v2", "p_v3")),
            np.repeat(factors[:, None], m, axis=1)]
    vm_map = vm.map(m, "thread", 2)
    i0 = int(np.flatnonzero(points["point_id"] == "n2000_l50")[0])
    one = per_point[i0]
    n_ops = operation_count(vm)
    notes += [*build_notes,
              f"operation count of {vm.name()} ({N} samples x {model.n_cylinders} cylinders): "
              f"{vm.n_instructions()} outer MX instructions, {vm.n_nodes()} nodes, {n_ops:,} elementwise operations "
              f"(recursive, lower bound of flops); {export.tangent.name()}: {operation_count(export.tangent):,}",
              f"components: {', '.join(COMPONENTS)}; divide the per-point time by {n_ops:,} ops for ns/op"]
    map_notes.append("same libraries as the single-point case; casadi.external cannot load the export "
                     "(generated with casadi_int = int, CasADi's loader expects 64-bit casadi_int)")
    tables = engine_tables(spec, model.grid)
    inputs = [points[k].to_numpy(float) for k in ("speed", "T_oil", "p_rail", "fuel")]
    inputs[2] = np.nan_to_num(inputs[2], nan=0.0)
    at = [x[i0:i0 + 1] for x in inputs], [traces[k][i0:i0 + 1] for k in ("p_cyl", "p_v2", "p_v3")]
    run = {
        "one:baseline": lambda: raw_powers(tables, *at[0], *at[1])[:, 0],
        "map:baseline": lambda: raw_powers(tables, *inputs, *(traces[k] for k in ("p_cyl", "p_v2", "p_v3"))),
        "one:package": lambda: numpy_raw(spec, model.grid, points.iloc[i0], *one[1:]),
        "one:vm": lambda: np.asarray(vm(*one, factors)[0]).ravel()[:T18],
        "map:package": lambda: np.stack([numpy_raw(spec, model.grid, points.iloc[i], *per_point[i][1:])
                                          for i in range(m)]).T,
        "map:vm": lambda: np.asarray(vm_map(*wide)[0])[:T18],
    }
    for opt in OPTS:
        run[f"one:{opt}"] = lambda opt=opt: compiled[opt].evaluate(*one)["raw"][:T18, 0]
        run[f"map:{opt}"] = lambda opt=opt: np.stack([compiled[opt].evaluate(*args)["raw"][:T18, 0]
                                                      for args in per_point]).T
    return run


def cases() -> list[Case]:
    notes: list[str] = []
    map_notes: list[str] = []
    keys = ["one:baseline", "one:package", "one:vm", "map:baseline", "map:package", "map:vm",
            *(f"{w}:{o}" for w in ("one", "map") for o in OPTS)]
    run = lazy(lambda: _prepared(notes, map_notes), keys)
    single = Case(
        name=f"export_one_point_{N}",
        description=f"raw component powers of one operating point (n2000_l50), {N} samples x 4 cylinders",
        baseline_name="plain numpy formulas",
        baseline=run["one:baseline"],
        candidates={"mechloss numpy sub-model functions": run["one:package"],
                    "CasADi VM (MX Function call)": run["one:vm"],
                    **{f"compiled C {opt} (ctypes, checked API)": run[f"one:{opt}"] for opt in OPTS}},
        rtol=RTOL, notes=notes)
    whole = Case(
        name="export_map_28_points_" + str(N),
        description="raw component powers of the 28 reference-map points (one output per component)",
        baseline_name="plain numpy formulas, all points at once",
        baseline=run["map:baseline"],
        candidates={"mechloss numpy sub-model functions, loop over points": run["map:package"],
                    "CasADi VM map thread(2)": run["map:vm"],
                    **{f"compiled C {opt}, ctypes loop (serial)": run[f"map:{opt}"] for opt in OPTS}},
        rtol=RTOL, notes=map_notes)
    return [single, whole]
