"""Calibration of [T18 Eq. 65] on the shipped synthetic data set (b): 28 points × 720 samples × 4 cylinders.

Baseline: the objective r = (A·θ + N_aux − y)/σ is linear in the four constants, so a competent user solves
it as a weighted linear least-squares problem, ``numpy.linalg.lstsq(A/σ, (y − N_aux)/σ)``, with the
component powers A evaluated once (they do not depend on the constants). No bound or constraint is active
at this optimum (checked when the case is built), so the unconstrained answer is the constrained one.
Candidates: this package's Ipopt NLP (`calibration.fit_factors`) with the Gauss-Newton, exact and
limited-memory Hessians (solver built once and cached, as in a Monte-Carlo or repeated calibration).

A second case treats the model as a black box: a user who cannot see inside the model (as with any
simulation code) and does not exploit linearity uses scipy's finite-difference least squares, which
re-evaluates the whole CasADi model for every residual, against one model evaluation + the Ipopt fit.
It runs on a 180-sample grid (the 720-sample traces taken every 4th sample) to
keep the baseline's many model evaluations affordable.

End to end (`end_to_end_case`, the figure of issue 15): `calibrate(bench, model)` against the same job in numpy
and scipy (`numpy_calibration`: `plain_numpy.raw_powers`, forward-difference input sigma, bounded
`least_squares`, the reported statistics). Physical parameters free (`physical_case`, 4 keys;
`wide_cases`, 8 and 12): `ParameterProblem.fit` (trf on the exact Jacobian of one flat sweep per iterate) against
`least_squares` with a finite-difference Jacobian of the compiled model.

Setup (not timed, in each case's first call): loading the data and the blow-by labyrinth of the model for the
inter-ring pressures take up to 2 minutes once.
"""

from __future__ import annotations

import functools
import time
from importlib import resources

import numpy as np
from scipy.optimize import least_squares

from benchmarks import Case
from benchmarks.bench_friction import lazy
from benchmarks.plain_numpy import engine_tables, raw_powers
from mechloss_casadi import calibration as cal
from mechloss_casadi.bench import load_bench
from mechloss_casadi.engine.spec import load_engine
from mechloss_casadi.identification import ParameterProblem
from mechloss_casadi.model import COMPONENTS, EngineLossModel, ModelOptions
from mechloss_casadi.parameters import edited_spec
from mechloss_casadi.points import reference_map

RTOL = 1e-6


@functools.lru_cache(maxsize=1)
def _data():
    spec = load_engine("tormos2018")
    model = EngineLossModel(spec, ModelOptions(n_samples=720))
    root = resources.files("mechloss_casadi").joinpath("data", "bench", "virtual_pnh_b")
    bench, _ = load_bench(root, spec.geometry, model.grid)
    points = cal.model_points(bench, model)
    traces = cal.model_traces(bench, model)
    table = cal.model_components(bench, model, traces)
    raw = table[[f"{c}_raw" for c in COMPONENTS]].to_numpy()
    return spec, bench, points, traces, raw


def _bounds():
    lo, hi = zip(*(cal.DEFAULT_BOUNDS[n] for n in cal.FREE), strict=True)
    return np.array(lo), np.array(hi)


def scipy_fit(residual, x0, nominal):
    """least_squares on scaled variables (the same scaling as the NLP), 2-point FD Jacobian."""
    lo, hi = _bounds()
    sol = least_squares(lambda x: residual(x * nominal), x0 / nominal, jac="2-point", bounds=(lo / nominal,
                        hi / nominal), method="trf", ftol=1e-12, xtol=1e-12, gtol=1e-12)
    return sol.x * nominal, sol


def weighted_lstsq(design: np.ndarray, rhs: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """θ minimising Σ((Aθ − b)/σ)², by numpy's SVD least squares."""
    return np.linalg.lstsq(design / sigma[:, None], rhs / sigma, rcond=None)[0]


def fit_case() -> Case:
    spec, bench, _, _, raw = _data()
    w, y, sigma = bench.omega, bench.experimental_loss_power(), bench.experimental_loss_sigma()
    design = np.column_stack([raw[:, 0], raw[:, 0] * w, raw[:, 1], raw[:, 2]])
    fixed = raw[:, 3:].sum(axis=1)

    def ipopt(hessian):
        options = cal.CalibrationOptions(hessian=hessian)
        return lambda: cal.fit_factors(raw, w, y, sigma, base=spec.calibration, options=options).values

    theta = weighted_lstsq(design, y - fixed, sigma)
    lo, hi = _bounds()
    k_pis = theta[0] + theta[1] * w
    if np.any(theta <= lo) or np.any(theta >= hi) or np.any(k_pis <= 0):
        raise ValueError("a bound is active at the unconstrained optimum: lstsq is not the baseline here")
    iterations = {h: cal.fit_factors(raw, w, y, sigma, base=spec.calibration,
                                     options=cal.CalibrationOptions(hessian=h)).iterations for h in cal.HESSIANS}
    return Case(
        name="calibration_eq65_fit_28pts",
        description="Eq 65 fit of k1_pis, k2_pis, k_bear, k_valv on data set (b), component powers precomputed",
        baseline_name="numpy lstsq, weighted (linear problem)",
        baseline=lambda: weighted_lstsq(design, y - fixed, sigma),
        candidates={f"Ipopt {h} Hessian (cached solver)": ipopt(h) for h in cal.HESSIANS},
        rtol=RTOL,
        notes=["Ipopt iterations: " + ", ".join(f"{h} {n}" for h, n in iterations.items()),
               "each of the 4 constants is checked on its own scale (k2_pis ~1e-4 s beside factors ~1)",
               "the package pays for generality (bounds, constraints, nonlinear models, statistics); on this "
               "linear problem lstsq is the fair reference"],
    )


def blackbox_case() -> Case:
    spec, bench, points, traces, _ = _data()
    model = EngineLossModel(spec, ModelOptions(n_samples=180))
    m = len(points)
    args = {n: points[n].to_numpy(float)[None, :] for n in ("speed", "fuel", "T_oil", "T_coolant", "p_rail")}
    args["coolant_flow"] = np.zeros((1, m))
    for name in ("p_cyl", "p_v2", "p_v3"):
        args[name] = np.concatenate(list(traces[name][:, ::4, :]), axis=1)
    mapped = model.mapped(m)
    base = np.asarray(spec.calibration.vector(), float)
    y, sigma, w = bench.experimental_loss_power(), bench.experimental_loss_sigma(), bench.omega
    nominal = np.array([1.0, 1.0 / w.max(), 1.0, 1.0])
    x0 = base[:4]
    calls = {"n": 0}

    def residual(theta):
        calls["n"] += 1
        factors = np.concatenate([theta, base[4:]])
        out = mapped(**args, factors=np.repeat(factors[:, None], m, axis=1))
        return (np.asarray(out["N_total"]).ravel() - y) / sigma

    def ours():
        out = mapped(**args, factors=np.repeat(base[:, None], m, axis=1))
        raw = np.asarray(out["raw"]).T
        return cal.fit_factors(raw, w, y, sigma, base=spec.calibration).values

    scipy_fit(residual, x0, nominal)
    return Case(
        name="calibration_blackbox_28pts_180",
        description="the same fit with the model as a black box (180 samples): every residual evaluates the model",
        baseline_name="scipy least_squares, FD Jacobian, model per residual",
        baseline=lambda: scipy_fit(residual, x0, nominal)[0],
        candidates={"1 model evaluation + Ipopt Gauss-Newton": ours},
        rtol=RTOL,
        notes=["the model is `cycle_losses` as `EngineLossModel` runs it by default (compiled C when a compiler "
               "is present) for baseline and candidate alike",
               f"scipy evaluated the 28-point model {calls['n']} times per fit (FD Jacobian: 5 per iteration)"],
    )


#: the physical-parameter case: a virtual engine with known edits (an Eq-65 factor and three engine parameters:
#: top-ring tangential force, rod-bearing clearance ratio, coolant-pump efficiency), fitted from the engine's
#: values to the total loss and the piston, bearing and coolant-pump channels (a strip-down campaign) of the 28
#: reference points, 1 % noise (seed 1) with 1 % 1-sigma; 180 samples, inter-ring pressures fixed fractions of
#: p_cyl (as examples/coverage_study.py)
PHYSICAL_TRUTH = {"calibration.k_bear": 1.3, "piston.top.tangential_force_N": 18.0,
                  "bearings.rod_clearance_ratio_1": 0.0015, "coolant_pump.efficiency_1": 0.55}
PHYSICAL_CHANNELS = ("N_total", "piston", "bearings", "coolant_pump")
#: more free keys, each active on the bench channels and the set identifiable from the total loss and every
#: component channel (cond of the scaled Fisher matrix at the engine's values: 1.3e3 for 8 keys, 2.9e3 for 12;
#: largest |cos| between two keys' effects 0.96): the valve-train spring preload, the oil- and fuel-pump
#: efficiencies and the piston skirt coefficient, then the valve mass, the top-ring height, the oil-circuit
#: exponent k2 and the oil-ring tangential force
WIDE_TRUTH = {**PHYSICAL_TRUTH, "valvetrain.spring_preload_N": 200.0, "oil_pump.efficiency_1": 0.75,
              "fuel_pump.efficiency_1": 0.65, "piston.skirt_coefficient": 2.8, "valvetrain.valve_mass_g": 50.0,
              "piston.top.height_mm": 1.7, "oil_pump.k2_1": 2.2, "piston.oil.tangential_force_N": 27.0}
WIDE_CHANNELS = ("N_total", "piston", "bearings", "valvetrain", "coolant_pump", "oil_pump", "fuel_pump")


def physical_data(truth=None, channels=PHYSICAL_CHANNELS):
    """The spec, points, traces and channels {name: (values, sigma)} [W] of a virtual engine with the edits
    ``truth`` (default `PHYSICAL_TRUTH`): 1 % noise (seed 1), 1 % 1-sigma."""
    spec = load_engine("tormos2018")
    points = reference_map(spec)
    model = EngineLossModel(edited_spec(spec, truth or PHYSICAL_TRUTH), ModelOptions(n_samples=180))
    p = model.traces(points)["p_cyl"]
    traces = {"p_cyl": p, "p_v2": 1e5 + 0.3 * (p - 1e5), "p_v3": 1e5 + 0.05 * (p - 1e5)}
    table = model.evaluate(points, traces)
    noise = np.random.default_rng(1).standard_normal((len(channels), len(points)))
    measured = {c: (table[c].to_numpy() * (1.0 + 0.01 * e), 0.01 * table[c].to_numpy())
                for c, e in zip(channels, noise, strict=True)}
    return spec, points, traces, measured


def fd_fit(spec, problem: ParameterProblem, points, traces, measured):
    """The baseline: `least_squares` (trf, 2-point FD Jacobian) on the same scaled variables, bounds and
    tolerances, the residual from the compiled `cycle_losses` with the free parameters as its ``params``
    input; returns the fit (SI values) and a counter of model evaluations."""
    fs = problem.free_set
    model = EngineLossModel(spec, ModelOptions(n_samples=180), free=fs.physical_keys)
    m, n_factors = len(points), len(fs.factor_keys)
    args, _ = model.arguments(points, traces)
    mapped, base = model.mapped(m), np.asarray(spec.calibration.vector(), float)
    rows = [COMPONENTS.index(c) for c in problem.channels if c != "N_total"]
    y, sigma = (np.concatenate([measured[c][i] for c in problem.channels]) for i in (0, 1))
    calls = {"n": 0}

    def residual(x):
        calls["n"] += 1
        theta = x * fs.scale()
        factors = base.copy()
        factors[list(fs.factor_index)] = theta[:n_factors]
        out = mapped(**{**args, "factors": np.repeat(factors[:, None], m, axis=1),
                        "params": np.repeat(theta[n_factors:, None], m, axis=1)})
        modelled = np.concatenate([np.asarray(out["N_total"]).ravel(), np.asarray(out["power"])[rows].ravel()])
        return (modelled - y) / sigma

    def fit():
        sol = least_squares(residual, fs.theta0 / fs.scale(), jac="2-point", method="trf",
                            bounds=(fs.lower / fs.scale(), fs.upper / fs.scale()), xtol=1e-12, ftol=1e-12,
                            gtol=1e-12)
        return sol.x * fs.scale()

    return fit, calls


def physical_case(name: str = "calibration_physical_28pts_180", truth=None, channels=PHYSICAL_CHANNELS,
                  with_ipopt: bool = True) -> Case:
    truth = truth or PHYSICAL_TRUTH
    keys = tuple(truth)

    def setup():
        spec, points, traces, measured = physical_data(truth, channels)
        start = time.perf_counter()
        problem = ParameterProblem(spec, keys, points, traces, channels)
        built = time.perf_counter() - start
        fit = problem.fit(measured)
        baseline, calls = fd_fit(spec, problem, points, traces, measured)
        baseline()
        notes.extend([f"ParameterProblem build (model, flat value + Jacobian Function, its map) {built:.2f} s, "
                      f"once per design (outside the timing of the first candidate); trf {fit.fit.iterations} "
                      f"sweeps (residual and exact Jacobian each)",
                      f"scipy evaluated the 28-point model {calls['n']} times per fit (FD Jacobian: "
                      f"{len(keys) + 1} per iteration)"])
        run = {"baseline": baseline, "cached": lambda: problem.fit(measured).fit.values,
               "fresh": lambda: ParameterProblem(spec, keys, points, traces, channels).fit(measured).fit.values}
        if with_ipopt:
            ipopt = ParameterProblem(spec, keys, points, traces, channels,
                                     options=cal.CalibrationOptions(solver="ipopt"))
            done = ipopt.fit(measured)                    # builds and caches the Ipopt solver
            notes.append(f"Ipopt (solver='ipopt', NLP built once): {done.fit.iterations} iterations")
            run["ipopt"] = lambda: ipopt.fit(measured).fit.values
        return run

    notes: list[str] = []
    run = lazy(setup, ["baseline", "cached", "fresh", *(["ipopt"] if with_ipopt else [])])
    candidates = {"ParameterProblem.fit, trf + exact Jacobian (problem built once)": run["cached"],
                  "ParameterProblem + fit, trf + exact Jacobian (problem built in the call)": run["fresh"]}
    if with_ipopt:
        candidates["ParameterProblem.fit, Ipopt Gauss-Newton (solver='ipopt', NLP built once)"] = run["ipopt"]
    return Case(
        name=name,
        description=f"fit of {len(keys)} keys ({', '.join(keys)}) to {', '.join(channels)} of a virtual engine "
                    "(180 samples): nonlinear in the physical parameters, every iteration evaluates the model",
        baseline_name="scipy least_squares, FD Jacobian of the compiled model", baseline=run["baseline"],
        candidates=candidates, rtol=RTOL, notes=notes)


def wide_cases() -> list[Case]:
    """The physical-parameter fit with 8 and 12 free keys on every channel (`WIDE_TRUTH`, `WIDE_CHANNELS`)."""
    return [physical_case(f"calibration_physical_{n}keys_28pts_180", dict(list(WIDE_TRUTH.items())[:n]),
                          WIDE_CHANNELS, with_ipopt=False) for n in (8, 12)]


#: forward-difference step of the numpy baseline's input derivatives, relative to each input (its error
#: against the exact derivative is ≤ 1e-6 relative on these points; central differences are not needed)
FD_STEP = 1e-6
#: per output of `statistics`: the 4 constants, their 4 standard errors, R², RMSE. The plain numpy oil pump
#: is the closed form of [T18 Eqs. 58–59] (the model's relief valve is smooth: up to 1 % apart at the relief
#: points, benchmarks/plain_numpy.py); it enters the fixed part of the fit and moves the constants by up to
#: 1.1e-3 and their standard errors by 2e-3 relative (with the model's oil pump power in the numpy fit they
#: agree to 5e-5, the rest being the oil pump's derivative in the input sigma)
E2E_RTOL = (3e-3,) * 8 + (1e-4, 3e-3)


def statistics(theta: np.ndarray, design: np.ndarray, y: np.ndarray, modelled: np.ndarray,
               sigma: np.ndarray) -> np.ndarray:
    """The 4 constants, their standard errors s·√diag (JᵀJ)⁻¹ (J = A/σ, s² = Σr²/(m − p)), R² of y and RMSE [W]
    (the statistics `calibrate` reports, module docstring of `mechloss_casadi.calibration`)."""
    r = (modelled - y) / sigma
    j = design / sigma[:, None]
    s2 = r @ r / (len(y) - len(theta))
    std = np.sqrt(np.diag(s2 * np.linalg.inv(j.T @ j)))
    resid = modelled - y
    r2 = 1.0 - resid @ resid / np.sum((y - y.mean()) ** 2)
    return np.concatenate([theta, std, [r2, np.sqrt(np.mean(resid**2))]])


def numpy_calibration(tables, bench, traces, base: np.ndarray) -> np.ndarray:
    """The same job as `calibrate(bench, model)` written with numpy and scipy: the component powers of
    `plain_numpy.raw_powers` at every point, the 1-sigma of the experimental loss plus the measured model
    inputs' (forward differences of N_total, `FD_STEP`), the bounded [T18 Eq. 65] fit by
    `scipy.optimize.least_squares` (exact constant Jacobian A/σ of the linear residual) and `statistics`."""
    pts = bench.points
    inputs = {k: pts[k].to_numpy(float) for k in ("speed", "T_oil", "p_rail", "fuel")}
    y, sigma = bench.experimental_loss_power(), bench.experimental_loss_sigma()

    def total(u):
        raw = raw_powers(tables, *u.values(), traces["p_cyl"], traces["p_v2"], traces["p_v3"])
        return raw, (base[0] + base[1] * u["speed"]) * raw[0] + base[2:7] @ raw[1:]

    raw, n_total = total(inputs)
    variance = sigma**2                                   # T_coolant enters none of the formulas: ∂N/∂T_c = 0
    for name, u in inputs.items():
        h = FD_STEP * np.abs(u)
        slope = (total({**inputs, name: u + h})[1] - n_total) / h
        variance = variance + (slope * bench.sigma(name)) ** 2
    sigma = np.sqrt(variance)
    w = inputs["speed"]
    design = np.column_stack([raw[0], raw[0] * w, raw[1], raw[2]])
    fixed = base[4:7] @ raw[3:]
    nominal = np.array([1.0, 1.0 / w.max(), 1.0, 1.0])
    lo, hi = _bounds()
    jac = design * nominal / sigma[:, None]
    sol = least_squares(lambda x: (design @ (x * nominal) + fixed - y) / sigma, base[:4] / nominal,
                        jac=lambda x: jac, bounds=(lo / nominal, hi / nominal), method="trf", xtol=1e-15,
                        ftol=1e-15, gtol=1e-15)
    theta = sol.x * nominal
    if not np.all(theta[0] + theta[1] * w > 0):
        raise ValueError("k_pis <= 0 at a bench speed: the bounded least_squares is not the calibration here")
    return statistics(theta, design, y, design @ theta + fixed, sigma)


def calibrate_statistics(bench, model) -> np.ndarray:
    """`calibrate(bench, model)` reduced to the outputs of `statistics`."""
    r = cal.calibrate(bench, model)
    return np.concatenate([r.values, r.std_error, [r.r_squared, r.rmse]])


def end_to_end_case() -> Case:
    def setup():
        spec, bench, _, traces, _ = _data()
        models = {flag: EngineLossModel(spec, ModelOptions(n_samples=720), compiled=flag) for flag in (False, True)}
        if np.any(cal.model_components(bench, models[True], traces)[[f"{c}_raw" for c in COMPONENTS[6:]]]):
            raise ValueError("the engine has auxiliaries: the numpy baseline writes out only the six components")
        tables = engine_tables(spec, models[True].grid)
        base = np.asarray(spec.calibration.vector(), float)
        return {"baseline": lambda: numpy_calibration(tables, bench, traces, base),
                **{flag: (lambda m=m: calibrate_statistics(bench, m)) for flag, m in models.items()}}

    run = lazy(setup, ["baseline", False, True])
    return Case(
        name="calibration_end_to_end_28pts_720",
        description="`calibrate` on data set (b), 720 samples: the model at every point, the input uncertainty, "
                    "the fit and its statistics (constants, standard errors, R², RMSE)",
        baseline_name="numpy + least_squares (plain_numpy formulas, FD input sigma)", baseline=run["baseline"],
        candidates={"calibrate(), CasADi VM": run[False], "calibrate(), compiled C": run[True]}, rtol=E2E_RTOL,
        notes=["inter-ring traces (blow-by labyrinth) outside both timings: the package's per-(engine, point, "
               "trace) cache after the first, untimed call; the baseline gets the same arrays precomputed",
               "the experimental loss and its 1-sigma (bench.experimental_loss_power/_sigma) inside both",
               "baseline input sigma: forward differences in speed, T_oil, p_rail, fuel (4 more evaluations of "
               "the numpy model); calibrate: one reverse-mode sweep of the CasADi model"])


def cases() -> list[Case]:
    return [fit_case(), blackbox_case(), end_to_end_case(), physical_case(), *wide_cases()]
