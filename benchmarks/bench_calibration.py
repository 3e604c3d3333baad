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

Setup (not timed): loading the data and the blow-by labyrinth of the model for the inter-ring pressures take
about 2 minutes once.
"""

from __future__ import annotations

import functools
from importlib import resources

import numpy as np
from scipy.optimize import least_squares

from benchmarks import Case
from mechloss_casadi import calibration as cal
from mechloss_casadi.bench import load_bench
from mechloss_casadi.engine.spec import load_engine
from mechloss_casadi.model import COMPONENTS, EngineLossModel, ModelOptions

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


def end_to_end_case() -> Case:
    spec, bench, *_ = _data()
    models = {flag: EngineLossModel(spec, ModelOptions(n_samples=720), compiled=flag) for flag in (False, True)}

    def calibrate(model):
        return lambda: np.asarray(cal.calibrate(bench, model).values)

    return Case(
        name="calibration_end_to_end_28pts_720",
        description="`calibrate` on data set (b), 720 samples: traces, blow-by, the model at every point, the fit "
                    "and its statistics",
        baseline_name="calibrate(), CasADi VM", baseline=calibrate(models[False]),
        candidates={"calibrate(), compiled C": calibrate(models[True])}, rtol=1e-9,
        notes=["blow-by traces are cached per (engine, point, trace) after the first (untimed) call"])


def cases() -> list[Case]:
    return [fit_case(), blackbox_case(), end_to_end_case()]
