"""Friction sub-models (piston pack, rod + main bearings, valve train) at one operating point.

Reference engine (`load_engine("tormos2018")`), map point n2000_l100 (2000 rpm, full load), synthetic
cylinder pressure and blow-by inter-ring pressures from `EngineLossModel.complete_traces`, 4 cylinders ×
720 samples; inputs are built once, outside the timing. Result: the three friction powers [W].

Baseline: what a competent user writes from the paper — the non-implicit formulas vectorised in numpy
(this package's numpy functions are reused for them: mechanism loads `main_bearing_loads`, the piston
pack `piston_pack_power` [T18 Eqs. 5–17], the valve train `valvetrain_power` [T18 Eqs. 24–47], Ocvirk's
load number `load_number`, the friction force `bearing_friction_force` [T18 Eqs. 18–19, 22]), and
Ocvirk's eccentricity [T18 Eq. 21] by a vectorised Newton iteration over all angles and bearings at
once (log form, bisection safeguard: what a competent numpy user writes, not a scalar root find per angle).
Candidates: the package's numpy path (unrolled
Newton, vectorised), the same sub-models as one CasADi MX Function (VM on numeric input, plain call and
`Function.buffer`), and the whole-engine `cycle_losses` Function (friction outputs only) in the VM and as
compiled C (`mechloss_casadi.compiled`: the default flags, and with -ffast-math added). The notes give the
flop-limit estimate: the Function's elementwise operation count (`operation_count`) priced at numpy's
vectorised throughput per element, measured in the same run.

A second case compares d(N_fr)/dT_oil: a central finite difference of the numpy baseline (2 evaluations)
against CasADi's exact derivative of `cycle_losses` (one Function of T_oil → (N_fr, dN_fr/dT_oil)).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from benchmarks import Case
from benchmarks.bench_mechanism import Buffered
from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi import compiled as cm
from mechloss_casadi.components import bearings as brg
from mechloss_casadi.components.piston import piston_pack_power
from mechloss_casadi.components.valvetrain import valvetrain_power
from mechloss_casadi.engine.dynamics import main_bearing_loads
from mechloss_casadi.model import POINT_INPUTS
from mechloss_casadi.points import reference_map

POINT_ID = "n2000_l100"
#: Newton tolerance on ε: 1 − ε ≥ ~1e-2 here, so |Δε| ≤ 1e-15 gives the friction force to ~1e-13
XTOL = 1e-15
MAX_NEWTON = 60
#: the package's regularised zero-load floor W_MIN = 1e-12 and the two Newton forms differ by ~1e-12
RTOL = 1e-9
#: central difference step in T_oil [K]: the cycle-sampled piston power has curvature on a ~0.01 K scale
#: (h = 1e-2 K is 0.2 % off, h ≤ 1e-3 K agrees with the exact slope to ~1e-9)
H_T = 1e-3


@functools.lru_cache(maxsize=1)
def reference_model() -> tuple[EngineLossModel, float]:
    """The reference engine's model on 720 samples (built once per process) and its build time [s]."""
    start = time.perf_counter()
    model = EngineLossModel(load_engine("tormos2018"), ModelOptions(n_samples=720), compiled=False)
    return model, time.perf_counter() - start


#: compiled variants: name → gcc flags
COMPILED = {"compiled C": cm.FLAGS, "compiled C -ffast-math": (*cm.FLAGS, "-ffast-math")}


def compiled_variants(f: ca.Function, notes: list[str]) -> dict[str, ca.Function]:
    """``f`` compiled with each `COMPILED` flag set (cached; build or cache-hit time in ``notes``)."""
    cc = cm.compiler()
    if cc is None:
        notes.append("no C compiler: compiled variants left out")
        return {}
    out = {}
    for name, flags in COMPILED.items():
        start = time.perf_counter()
        out[name] = cm.compiled_function(f, cc, flags)
        shown = " ".join(f for f in flags if f not in ("-fPIC", "-shared"))
        notes.append(f"{name} ({shown}): library ready in {time.perf_counter() - start:.1f} s "
                     f"(a cache hit is < 1 s)")
    return out


#: MX operations that are one transcendental call per element (the rest: one arithmetic operation)
TRANSCENDENTAL = {ca.OP_EXP, ca.OP_LOG, ca.OP_POW, ca.OP_CONSTPOW, ca.OP_SQRT, ca.OP_ERF, ca.OP_EXPM1, ca.OP_LOG1P,
                  ca.OP_SIN, ca.OP_COS, ca.OP_TANH, ca.OP_ATAN, ca.OP_ATAN2}
_ARITHMETIC = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV, ca.OP_NEG, ca.OP_SQ, ca.OP_TWICE, ca.OP_FABS,
               ca.OP_FMIN, ca.OP_FMAX, ca.OP_INV, ca.OP_IF_ELSE_ZERO, ca.OP_LT, ca.OP_LE}


def operation_count(f: ca.Function) -> dict[str, int]:
    """Elementwise operations of one call of the MX Function ``f`` (nested MX Functions included, each
    called once; a rootfinder is counted as one call of its residual): transcendental and arithmetic."""
    count = {"transcendental": 0, "arithmetic": 0}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == ca.OP_CALL:
            inner = f.instruction_MX(k).which_function()
            inner = inner if inner.class_name() == "MXFunction" else inner.oracle()
            for key, n in operation_count(inner).items():
                count[key] += n
        elif op in TRANSCENDENTAL or op in _ARITHMETIC:
            size = f.instruction_MX(k).nnz()
            count["transcendental" if op in TRANSCENDENTAL else "arithmetic"] += size
    return count


def flop_limit(f: ca.Function) -> str:
    """The operation count of ``f`` and the time it takes at numpy's vectorised rates (measured now)."""
    count = operation_count(f)
    x = np.random.default_rng(0).uniform(0.5, 2.0, 2880)   # one 720 × 4 trace: in cache, as in the model
    out, rate = np.empty_like(x), {}
    for key, op in (("transcendental", np.exp), ("arithmetic", np.multiply)):
        args = (x, out) if op is np.exp else (x, x, out)
        op(*args)
        start = time.perf_counter()
        for _ in range(2000):
            op(*args)
        rate[key] = (time.perf_counter() - start) / (2000 * x.size)
    limit = sum(count[k] * rate[k] for k in count)
    return (f"flop limit: {count['transcendental']:,} transcendental + {count['arithmetic']:,} arithmetic "
            f"element operations per call ({f.n_instructions()} outer MX instructions); at numpy's vectorised "
            f"{rate['transcendental'] * 1e9:.1f} ns per exp and {rate['arithmetic'] * 1e9:.2f} ns per multiply "
            f"element that is {limit * 1e3:.2f} ms per call")


def _mechanism(model: EngineLossModel, omega, p_cyl):
    spec, grid = model.spec, model.grid
    loads = main_bearing_loads(spec.geometry, spec.masses, grid.alpha, omega, p_cyl)
    rod_speed = brg.rod_bearing_speed(omega, loads.cylinders.kinematics.rod_angular_velocity,
                                      spec.bearings.include_rod_rotation)
    return loads, rod_speed


def _piston_and_valves(model: EngineLossModel, loads, omega, mu, p_cyl, p_v2, p_v3):
    """Piston pack [T18 Eqs. 5–17] and valve-train [T18 Eqs. 24–47] friction powers [W] (numpy or CasADi)."""
    spec, grid, g = model.spec, model.grid, model.spec.geometry
    cyl = loads.cylinders
    piston = piston_pack_power(spec.piston, g.bore, mu, cyl.kinematics.velocity, p_cyl, p_v2, p_v3,
                               cyl.side_force, spec.blowby.crankcase_pressure, grid).total
    valves, _ = valvetrain_power(spec.valvetrain, grid.alpha, omega, mu, spec.lubricant.get_oil().pressure_viscosity,
                                 p_cyl, grid, grid.firing_angles(g.firing_order))
    return piston, valves


def package_friction(model: EngineLossModel, omega, T_oil, p_cyl, p_v2, p_v3):
    """The package's friction path: (piston, bearings, valve train) [W]; numpy in → floats, MX in → MX."""
    spec, grid = model.spec, model.grid
    mu = spec.lubricant.get_oil().viscosity(T_oil)
    loads, rod_speed = _mechanism(model, omega, p_cyl)
    piston, valves = _piston_and_valves(model, loads, omega, mu, p_cyl, p_v2, p_v3)
    geo = spec.bearings.resolved(spec.geometry.bore, spec.geometry.cylinders)
    law, steps = spec.bearings.friction_law, model.options.newton_steps
    bearings = sum(brg.bearing_power(load, mu, speed, **g.kwargs(), grid=grid, law=law, newton_steps=steps).total
                   for load, speed, g in ((loads.cylinders.crank_pin_load, rod_speed, geo.rod),
                                          (loads.main_load, omega, geo.main)))
    return piston, bearings, valves


def eccentricity_newton(W: np.ndarray) -> np.ndarray:
    """ε solving π ε √(1 + (16/π² − 1) ε²)/(1 − ε²)² = W [T18 Eq. 21] for all angles and bearings at once:
    Newton on the log of both sides (monotonic in ε), safeguarded by bisection inside the bracket (0, 1)."""
    k = brg.OCVIRK_K
    log_w = np.log(np.asarray(W, dtype=float))
    eps = np.asarray(W, dtype=float) / (math.pi + np.asarray(W, dtype=float))   # in (0, 1), right for W → 0
    lo, hi = np.zeros_like(eps), np.ones_like(eps)
    for _ in range(MAX_NEWTON):
        e2 = eps * eps
        g = math.log(math.pi) + np.log(eps) + 0.5 * np.log1p(k * e2) - 2.0 * np.log1p(-e2) - log_w
        lo, hi = np.where(g < 0, eps, lo), np.where(g > 0, eps, hi)
        step = g / (1.0 / eps + k * eps / (1.0 + k * e2) + 4.0 * eps / (1.0 - e2))
        new = eps - step
        new = np.where((new > lo) & (new < hi), new, 0.5 * (lo + hi))
        done = np.max(np.abs(new - eps)) <= XTOL
        eps = new
        if done:
            return eps
    raise RuntimeError(f"Ocvirk Newton did not converge in {MAX_NEWTON} steps")


def _bearing_power_newton(model: EngineLossModel, load, mu, speed, g) -> float:
    """Cycle-average friction power of k bearings [W] [T18 Eqs. 18–23] with ε from `eccentricity_newton`."""
    kw = g.kwargs()
    W = brg.load_number(load, mu, speed, **kw)
    eps = eccentricity_newton(np.broadcast_to(W, np.shape(load)))
    force = brg.bearing_friction_force(mu, speed, kw["diameter"], kw["length"], kw["clearance"], eps, load,
                                       model.spec.bearings.friction_law)
    return float(np.sum(np.mean(force * np.abs(speed) * kw["diameter"] / 2.0, axis=0)))


def baseline_friction(model: EngineLossModel, omega: float, T_oil: float, p_cyl, p_v2, p_v3):
    """numpy baseline: (piston, bearings, valve train) [W], Ocvirk ε by a vectorised safeguarded Newton."""
    spec = model.spec
    mu = float(spec.lubricant.get_oil().viscosity(T_oil))
    loads, rod_speed = _mechanism(model, omega, p_cyl)
    piston, valves = _piston_and_valves(model, loads, omega, mu, p_cyl, p_v2, p_v3)
    geo = spec.bearings.resolved(spec.geometry.bore, spec.geometry.cylinders)
    bearings = (_bearing_power_newton(model, loads.cylinders.crank_pin_load, mu, rod_speed, geo.rod)
                + _bearing_power_newton(model, loads.main_load, mu, omega, geo.main))
    return np.array([piston, bearings, valves])   # three outputs, each checked on its own scale


def point_inputs(model: EngineLossModel, point_ids: list[str] | None = None):
    """(points, traces) of the reference map (all points, or the given ids), traces (m, n, z) [Pa]."""
    points = reference_map(model.spec)
    if point_ids is not None:
        points = points[points["point_id"].isin(point_ids)].reset_index(drop=True)
    traces = model.complete_traces(points, None)
    return points, traces


def function_args(model: EngineLossModel, points, traces) -> dict[str, np.ndarray]:
    """Inputs of ``cycle_losses`` (mapped over the m points: scalars 1 × m, traces n × z·m) as numpy."""
    m = len(points)
    args = {name: points[name].to_numpy(float)[None, :] for name in POINT_INPUTS}
    args["coolant_flow"] = np.nan_to_num(args["coolant_flow"], nan=0.0)
    for name in ("p_cyl", "p_v2", "p_v3"):
        args[name] = np.concatenate(list(traces[name]), axis=1)
    args["factors"] = np.repeat(np.asarray(model.spec.calibration.vector(), float)[:, None], m, axis=1)
    return args


def lazy(setup: Callable[[], dict[str, Callable[[], Any]]], names: list[str]) -> dict[str, Callable[[], Any]]:
    """Callables that run ``setup`` (model build, traces, Functions) once, on their first call.

    `benchmarks.run` creates every module's cases before it selects them; the expensive preparation then
    happens only for the cases that run, in their untimed first call.
    """
    prepared = functools.cache(setup)
    return {name: (lambda name=name: prepared()[name]()) for name in names}


def _single_point(notes: list[str]) -> dict[str, Callable[[], Any]]:
    model, t_build = reference_model()
    points, traces = point_inputs(model, [POINT_ID])
    omega, T_oil = float(points["speed"].iloc[0]), float(points["T_oil"].iloc[0])
    p_cyl, p_v2, p_v3 = (traces[k][0] for k in ("p_cyl", "p_v2", "p_v3"))
    n, z = p_cyl.shape

    start = time.perf_counter()
    sym = {"omega": ca.MX.sym("omega"), "T_oil": ca.MX.sym("T_oil"),
           **{k: ca.MX.sym(k, n, z) for k in ("p_cyl", "p_v2", "p_v3")}}
    sub = ca.Function("friction", list(sym.values()), [ca.vertcat(*package_friction(model, *sym.values()))])
    t_sub = time.perf_counter() - start
    sub_buffer = Buffered(sub)
    sub_args = (omega, T_oil, p_cyl, p_v2, p_v3)

    whole = model.function
    args = function_args(model, points, traces)
    order = [args[name] for name in whole.name_in()]
    whole_buffer = Buffered(whole)
    raw = whole.index_out("raw")
    notes.insert(0, f"EngineLossModel build {t_build:.2f} s (once per engine); sub-model MX Function build "
                    f"{t_sub * 1e3:.0f} ms")
    notes.append(flop_limit(whole))
    compiled = compiled_variants(whole, notes)
    return {
        **{name: (lambda c=c: c(*order)[raw].full()[:3]) for name, c in compiled.items()},
        "baseline": lambda: baseline_friction(model, omega, T_oil, p_cyl, p_v2, p_v3),
        "numpy": lambda: np.array(package_friction(model, *sub_args)),
        "sub": lambda: sub(*sub_args).full(),
        "sub_buffer": lambda: sub_buffer(*sub_args)[0].copy(),
        "whole": lambda: whole(*order)[raw].full()[:3],
        "whole_buffer": lambda: whole_buffer(*order)[raw][:3].copy(),
    }


def single_point_case() -> Case:
    notes = ["baseline reuses the package's numpy functions for everything but Ocvirk's ε (see module doc)",
             "cycle_losses computes all 6 components (pumps, oil circuit, film diagnostics) to give the "
             "3 friction powers"]
    run = lazy(lambda: _single_point(notes), ["baseline", "numpy", "sub", "sub_buffer", "whole", "whole_buffer",
                                              *COMPILED])
    return Case(
        name="friction_1pt_4cyl_720",
        description=f"piston + bearings + valve-train friction powers at {POINT_ID} (4 cyl × 720 samples)",
        baseline_name="numpy, vectorised Newton for Ocvirk's ε",
        baseline=run["baseline"],
        candidates={
            "mechloss numpy path (unrolled Newton)": run["numpy"],
            "CasADi MX Function of the sub-models (VM)": run["sub"],
            "CasADi MX Function of the sub-models, buffer": run["sub_buffer"],
            "cycle_losses Function (friction of raw)": run["whole"],
            "cycle_losses Function, buffer": run["whole_buffer"],
            **{f"cycle_losses {name}": run[name] for name in COMPILED},
        },
        rtol=RTOL,
        notes=notes,
    )


def _gradient() -> dict[str, Callable[[], Any]]:
    model, _ = reference_model()
    points, traces = point_inputs(model, [POINT_ID])
    omega, T0 = float(points["speed"].iloc[0]), float(points["T_oil"].iloc[0])
    p_cyl, p_v2, p_v3 = (traces[k][0] for k in ("p_cyl", "p_v2", "p_v3"))
    args = function_args(model, points, traces)
    T = ca.MX.sym("T_oil")
    n_fr = ca.sum1(model.function.call({**args, "T_oil": T})["raw"][:3])   # before the Eq 65 factors
    grad = ca.Function("dNfr_dT", [T], [n_fr, ca.jacobian(n_fr, T)])

    def finite_difference():
        up = baseline_friction(model, omega, T0 + H_T, p_cyl, p_v2, p_v3).sum()
        down = baseline_friction(model, omega, T0 - H_T, p_cyl, p_v2, p_v3).sum()
        return np.array([(up - down) / (2.0 * H_T)])

    return {"baseline": finite_difference, "exact": lambda: grad(T0)[1].full().ravel()}


def gradient_case() -> Case:
    run = lazy(_gradient, ["baseline", "exact"])
    return Case(
        name="friction_dT_oil_1pt",
        description=f"d(piston + bearings + valve-train power)/dT_oil [W/K] at {POINT_ID}",
        baseline_name="central FD of the numpy Newton baseline (2 evaluations)",
        baseline=run["baseline"],
        candidates={"CasADi exact derivative of cycle_losses (value + slope)": run["exact"]},
        rtol=1e-6,
        notes=[f"FD step {H_T:g} K; the CasADi Function returns the friction total and its slope in one call"],
    )


def cases() -> list[Case]:
    return [single_point_case(), gradient_case()]
