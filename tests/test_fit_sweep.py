"""The fast path of fits through the whole model: one value + Jacobian sweep per iterate (`identification._sweep`)
driven by scipy's trust-region reflective least squares (`calibration._solve_trf`).

References: central differences of the compiled model (`EngineLossModel.evaluate`, another code path), the
closed-form optimum of a linear least-squares problem, known true parameters of noise-free virtual data."""

import numpy as np
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi import calibration as cal
from mechloss_casadi import parameters as prm
from mechloss_casadi.errors import SolverError, SpecError
from mechloss_casadi.identification import Observations, ParameterProblem, _sweep, fit_parameters, free_set
from mechloss_casadi.points import reference_map

OPT = ModelOptions(n_samples=180)
SPEC = load_engine("tormos2018")
KEYS = ("calibration.k_bear", "piston.top.tangential_force_N", "bearings.rod_clearance_ratio_1",
        "coolant_pump.efficiency_1")
CHANNELS = ("N_total", "piston", "bearings", "coolant_pump")


@pytest.fixture(scope="module")
def points_traces():
    points = reference_map(SPEC)
    points = points[points["point_id"].isin(["n1000_l25", "n2500_l50", "n4000_l100"])].reset_index(drop=True)
    traces = EngineLossModel(SPEC, OPT).complete_traces(points, None)
    return points, {k: traces[k] for k in ("p_cyl", "p_v2", "p_v3")}


def test_sweep_values_are_the_models_and_its_jacobian_the_central_difference(points_traces):
    """ŷ of the flat sweep at edited values = `evaluate` of the compiled model at those values (1e-12); ∂ŷ/∂θ =
    central differences of `evaluate` (relative step 1e-5) to 1e-5 of each column's scale."""
    points, traces = points_traces
    fs = free_set(SPEC, KEYS)
    model = EngineLossModel(SPEC, OPT, free=fs.physical_keys)
    args, _ = model.arguments(points, traces)
    numeric = _sweep(model, fs, args, CHANNELS)
    theta = fs.theta0 * np.array([1.2, 1.1, 0.9, 1.05])

    def evaluated(th):
        factors = np.asarray(SPEC.calibration.vector(), float)
        factors[list(fs.factor_index)] = th[:1]
        table = model.evaluate(points, traces, factors=factors, params=th[1:])
        return np.concatenate([table[c].to_numpy() for c in CHANNELS])

    y, jac = numeric(theta)
    assert y == pytest.approx(evaluated(theta), rel=1e-12)
    for i in range(len(theta)):
        step = np.zeros_like(theta)
        step[i] = 1e-5 * theta[i]
        fd = (evaluated(theta + step) - evaluated(theta - step)) / (2 * step[i])
        assert np.max(np.abs(jac[:, i] - fd)) <= 1e-5 * np.max(np.abs(fd)), fs.keys[i]


def test_trf_path_recovers_the_truth_of_noise_free_data_and_matches_ipopt_on_noisy_data(points_traces):
    """Noise-free channels of an engine with known edits: the default fit (scipy trf) returns the edits to 1e-7.
    With 1 % noise it reaches Ipopt's optimum of the same problem (another algorithm) and the same
    identifiability report."""
    points, traces = points_traces
    truth = dict(zip(KEYS, (1.3, 18.0, 0.0015, 0.55), strict=True))
    table = EngineLossModel(prm.edited_spec(SPEC, truth), OPT).evaluate(points, traces)
    exact = {c: (table[c].to_numpy(), 0.01 * table[c].to_numpy()) for c in CHANNELS}
    problem = ParameterProblem(SPEC, KEYS, points, traces, CHANNELS)
    fit = problem.fit(exact)
    assert fit.fit.solver == "scipy trf" and "termination condition" in fit.fit.status
    assert fit.fit.values == pytest.approx(list(truth.values()), rel=1e-7)
    noise = np.random.default_rng(3).standard_normal((len(CHANNELS), len(points)))
    noisy = {c: (v * (1 + 0.01 * e), s) for (c, (v, s)), e in zip(exact.items(), noise, strict=True)}
    ours = problem.fit(noisy)
    ipopt = ParameterProblem(SPEC, KEYS, points, traces, CHANNELS,
                             options=cal.CalibrationOptions(solver="ipopt")).fit(noisy)
    assert ipopt.fit.solver == "Ipopt"
    assert ours.fit.values == pytest.approx(ipopt.fit.values, rel=1e-6)
    assert ours.fit.std_error == pytest.approx(ipopt.fit.std_error, rel=1e-5)
    assert ours.report() == ipopt.report()


def test_default_fit_through_the_model_uses_trf_and_ipopt_options_select_ipopt(points_traces):
    points, traces = points_traces
    table = EngineLossModel(SPEC, OPT).evaluate(points, traces)
    data = Observations(points, traces, {"bearings": (table["bearings"].to_numpy(), 0.01 * table["bearings"])})
    free = ["bearings.rod_clearance_ratio_1"]
    assert fit_parameters(SPEC, free, data).fit.solver == "scipy trf"
    options = cal.CalibrationOptions(ipopt={"max_iter": 100})
    assert fit_parameters(SPEC, free, data, options=options).fit.solver == "Ipopt"
    with pytest.raises(SpecError, match="solver"):
        cal.CalibrationOptions(solver="newton")


def _problem(numeric, measured, lower=(0.0, 0.0), upper=(10.0, 10.0)) -> cal._Problem:
    """A two-parameter `_Problem` with only the numeric sweep (the trf path)."""
    m = len(measured)
    return cal._Problem(names=("a", "b"), model=lambda th: th, measured=np.asarray(measured, float),
                        sigma=np.full(m, 0.1), nominal=np.ones(2), lower=np.array(lower), upper=np.array(upper),
                        ids=[str(i) for i in range(m)], symbolic="MX", numeric=numeric)


def test_trf_keeps_the_bounds_and_reaches_the_constrained_least_squares_optimum():
    """ŷ = A θ with the unconstrained optimum b > 3 outside the bound b ≤ 3: the fit ends on the bound, with b
    held, a = the least squares of the first column on y − 3·A[:, 1] (closed form), and a `BoundWarning`."""
    rng = np.random.default_rng(5)
    design = np.column_stack([np.ones(12), np.linspace(0.0, 1.0, 12)])
    y = design @ np.array([1.0, 5.0]) + 0.01 * rng.standard_normal(12)
    problem = _problem(lambda th: (design @ th, design), y, upper=(10.0, 3.0))
    with pytest.warns(cal.BoundWarning, match="b = 3 is at its upper bound"):
        fit = cal._fit(problem, cal.CalibrationOptions(), np.array([2.0, 1.0]))
    a = design[:, 0] @ (y - 3.0 * design[:, 1]) / (design[:, 0] @ design[:, 0])
    assert fit.values[1] <= 3.0 and fit.values[1] == pytest.approx(3.0, abs=1e-8)
    assert fit.values[0] == pytest.approx(a, rel=1e-7)


def test_trf_failure_raises_with_the_solvers_status():
    """ŷ = A θ with the optimum at b = 2.2 (closed form): (1) no value at the start; (2) no value away from the
    start (every trial refused until the trust region collapses onto the start, whose zero step meets xtol);
    (3) no value beyond b = 1.5, so the accepted steps shrink against that edge until one meets xtol. (2) and (3)
    stop at points that are not stationary. Each raises `SolverError` with its status, never a silent result."""
    y = np.array([1.0, 3.0, 2.0, 5.0])
    design = np.column_stack([np.ones(4), np.arange(4.0)])
    assert np.linalg.lstsq(design, y, rcond=None)[0][1] == pytest.approx(1.1)
    y = 2.0 * y                                                 # optimum b = 2.2
    with pytest.raises(SolverError, match="no finite value at the start") as exc:
        cal._fit(_problem(lambda th: (np.full(4, np.nan), design), y), cal.CalibrationOptions(), np.ones(2))
    assert exc.value.status == "start_not_finite"
    start = np.array([1.0, 1.0])

    def only_at_start(th):
        return (design @ th if np.array_equal(th, start) else np.full(4, np.inf)), design

    with pytest.raises(SolverError, match=r"did not solve.*not stationary") as exc:
        cal._fit(_problem(only_at_start, y), cal.CalibrationOptions(), start)
    assert exc.value.status == "trf_not_stationary" and exc.value.stats["nfev"] > 1

    def up_to_one_and_a_half(th):
        return (design @ th if th[1] <= 1.5 else np.full(4, np.nan)), design

    with pytest.raises(SolverError, match="not stationary") as exc:
        cal._fit(_problem(up_to_one_and_a_half, y), cal.CalibrationOptions(), start)
    assert exc.value.status == "trf_not_stationary"
