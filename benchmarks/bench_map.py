"""The whole reference map: 28 operating points × 720 samples × 4 cylinders.

Points from `reference_map(load_engine("tormos2018"))`; synthetic cylinder pressure and blow-by
inter-ring traces precomputed once with `EngineLossModel.complete_traces` (outside the timing). Result:
the raw powers [W] of piston pack, bearings, valve train, coolant pump and fuel pump at every point.

Baseline: the formulas written out in plain numpy, vectorised over points × angles × cylinders at once
(`benchmarks.plain_numpy`, `plain_baseline`; point-independent engine data tabulated once, outside the
timing). Candidates: the package's numpy sub-model functions looped over the points (as in
`tests/test_model.py::test_every_component_equals_its_submodel_alone`), `cycle_losses` mapped over the 28
points (`Function.map` serial and `model.mapped(28)` = "thread" with 2 threads), plain calls (numpy → DM →
numpy conversion of every input and output) and through `Function.buffer` (numpy memory bound once).

The oil pump is not compared: the model solves the acausal oil circuit (smooth relief valve), whose numpy
counterpart is the closed form of [T18 Eqs. 58–59] (up to 1.3 % apart at the relief point: smooth valve).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks import Case
from benchmarks.bench_friction import function_args, lazy, package_friction, point_inputs, reference_model
from benchmarks.bench_mechanism import Buffered
from benchmarks.plain_numpy import RTOL, engine_tables, raw_powers
from mechloss_casadi import COMPONENTS
from mechloss_casadi.components.coolant_pump import coolant_pump_power
from mechloss_casadi.components.fuel_pump import fuel_pump_power

COMPARED = ("piston", "bearings", "valvetrain", "coolant_pump", "fuel_pump")
ROWS = [COMPONENTS.index(c) for c in COMPARED]
#: points of the reference map (7 speeds × 4 loads)
MAP_POINTS = 28


def numpy_loop(model, points, traces) -> np.ndarray:
    """(5, m) raw powers [W] of `COMPARED` from the package's numpy functions, one point at a time."""
    spec = model.spec
    out = np.empty((len(COMPARED), len(points)))
    for i, (omega, T_oil, p_rail, fuel) in enumerate(points[["speed", "T_oil", "p_rail", "fuel"]].to_numpy()):
        friction = package_friction(model, omega, T_oil, *(traces[k][i] for k in ("p_cyl", "p_v2", "p_v3")))
        out[:, i] = (*friction, coolant_pump_power(omega, spec.coolant_pump),
                     fuel_pump_power(omega, p_rail, fuel, spec.fuel_pump))
    return out


def plain_baseline(model, points, traces) -> Callable[[], np.ndarray]:
    """The fair baseline: (5, m) raw powers of `COMPARED` from `plain_numpy.raw_powers` (tables built here)."""
    tables = engine_tables(model.spec, model.grid)
    inputs = [points[k].to_numpy(float) for k in ("speed", "T_oil", "p_rail", "fuel")]
    inputs[2] = np.nan_to_num(inputs[2], nan=0.0)
    return lambda: raw_powers(tables, *inputs, *(traces[k] for k in ("p_cyl", "p_v2", "p_v3")))[ROWS]


def _prepare(notes: list[str]) -> dict[str, Callable[[], Any]]:
    model, t_build = reference_model()
    start = time.perf_counter()
    points, traces = point_inputs(model)
    t_traces = time.perf_counter() - start
    m = len(points)
    if m != MAP_POINTS:
        raise ValueError(f"reference map has {m} points; this case is named for {MAP_POINTS}")
    args = function_args(model, points, traces)
    serial = model.function.map(m, "serial")
    threads = model.mapped(m)
    order = [args[name] for name in serial.name_in()]
    raw = serial.index_out("raw")

    def plain(fun):
        return lambda: fun(*order)[raw].full()[ROWS]

    def buffered(fun):
        call = Buffered(fun)
        return lambda: call(*order)[raw][ROWS].copy()

    notes.insert(0, f"EngineLossModel build (720 samples) {t_build:.2f} s, once per engine (not a ratio); "
                    f"traces of the {m} points (synthetic p_cyl + blow-by labyrinth) {t_traces:.2f} s, precomputed")
    return {"baseline": plain_baseline(model, points, traces), "loop": lambda: numpy_loop(model, points, traces),
            "serial": plain(serial),
            "serial_buffer": buffered(serial), "thread": plain(threads), "thread_buffer": buffered(threads)}


def map_case() -> Case:
    notes = ["the oil pump (implicit circuit in the model, closed form in numpy) is left out of the comparison"]
    run = lazy(lambda: _prepare(notes), ["baseline", "loop", "serial", "serial_buffer", "thread", "thread_buffer"])
    return Case(
        name=f"map_{MAP_POINTS}_points_4cyl_720",
        description=f"raw powers of {', '.join(COMPARED)} at the {MAP_POINTS} reference map points",
        baseline_name="plain numpy formulas, all points at once",
        baseline=run["baseline"],
        candidates={
            "mechloss numpy sub-models, loop over points": run["loop"],
            "cycle_losses map serial": run["serial"],
            "cycle_losses map serial, buffer": run["serial_buffer"],
            "cycle_losses map thread(2) (model.mapped)": run["thread"],
            "cycle_losses map thread(2), buffer": run["thread_buffer"],
        },
        rtol=tuple(RTOL[COMPONENTS.index(c)] for c in COMPARED),
        notes=notes,
    )


def cases() -> list[Case]:
    return [map_case()]
