"""Operating-parameter NLP, joint NLP and shadow prices (coarse grid: 180 samples, one or two points).

References are independent of the NLP assembly: finite differences of the numeric model, closed-form
rail/coolant relations, numpy least squares, and re-evaluation of the model on a temperature grid.
"""

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from mechloss_casadi.engine.factors import CalibrationFactors
from mechloss_casadi.engine.spec import load_engine
from mechloss_casadi.errors import DataError, SolverError, SpecError
from mechloss_casadi.model import COMPONENTS, EngineLossModel, ModelOptions
from mechloss_casadi.optimisation import (
    CalibrationBlock,
    IpoptSolver,
    JointProblem,
    LossOptimiser,
    OptimisationLimits,
    _OneSweep,
    _warm_started,
)
from mechloss_casadi.points import reference_map


@pytest.fixture(scope="module")
def model():
    """The reference engine with pure-physics factors (all 1): the tests are about the physics of the optimum,
    not about the constants fitted to the synthetic bench data."""
    spec = load_engine("tormos2018").with_calibration(CalibrationFactors.from_table({}))
    return EngineLossModel(spec, ModelOptions(n_samples=180))


@pytest.fixture(scope="module")
def point(model):
    return reference_map(model.spec).query("point_id == 'n2500_l25'").reset_index(drop=True)


@pytest.fixture(scope="module")
def oil_only(model, point):
    return LossOptimiser(model, point, free=("T_oil",))


@pytest.fixture(scope="module")
def oil_result(oil_only):
    return oil_only.solve()


@pytest.fixture(scope="module")
def full(model, point):
    opt = LossOptimiser(model, point)
    return opt, opt.solve()


def _losses(opt, **settings):
    base = {k: v.copy() for k, v in opt.baseline_settings.items()}
    base.update({k: np.atleast_1d(np.asarray(v, float)) for k, v in settings.items()})
    return float(opt.point_losses(base)[0])


def test_oil_temperature_optimum_is_interior(oil_only, oil_result, model, point):
    """Hydrodynamic (bearing) friction falls and ring boundary friction rises with temperature: the curve
    N(T) of the numeric model has its minimum inside the limits, where the NLP finds it."""
    temps = np.arange(353.15, 403.16, 2.5)
    curve = np.array([_losses(oil_only, T_oil=t) for t in temps])
    i = int(np.argmin(curve))
    assert 0 < i < len(temps) - 1
    T_opt = oil_result.settings["T_oil"].iloc[0]
    assert abs(T_opt - temps[i]) <= 2.5
    assert oil_result.objective <= curve.min() + 1e-6
    # the two trends that make the optimum interior
    cold, hot = point.copy(), point.copy()
    cold["T_oil"], hot["T_oil"] = 353.15, 403.15
    w = model.evaluate(pd.concat([cold, hot], ignore_index=True))
    assert w["bearings"].iloc[1] < w["bearings"].iloc[0]
    assert w["piston"].iloc[1] > w["piston"].iloc[0]
    # no oil-temperature bound is active at the interior optimum
    assert not oil_result.bounds["active"].any()


def test_kkt_at_optimum_by_finite_differences(full, point):
    opt, res = full
    s = {k: res.settings[k].to_numpy() for k in ("T_oil", "p_rail", "coolant_flow")}

    def n(**change):
        return _losses(opt, **{**s, **change})

    # T_oil free and interior: the central difference over ±1.5 K (wider than the kink spacing of the
    # Stribeck law, ≈ 1 K at 180 samples) is small against the slope ±5 W/K found 10 K away
    dT = (n(T_oil=s["T_oil"] + 1.5) - n(T_oil=s["T_oil"] - 1.5)) / 3.0
    far = (n(T_oil=s["T_oil"] + 11.5) - n(T_oil=s["T_oil"] + 8.5)) / 3.0
    assert abs(dT) < 0.2 * abs(far)
    # rail pressure sits on its requirement; stationarity: ∂N/∂p = shadow price of the requirement
    rail = res.constraints.set_index("name").loc["rail_requirement"]
    assert rail["active"]
    assert s["p_rail"][0] == pytest.approx(opt.rail_requirement[0], rel=1e-6)
    dp = (n(p_rail=s["p_rail"] + 1e5) - n(p_rail=s["p_rail"] - 1e5)) / 2.0          # W per bar
    assert rail["shadow_price"] == pytest.approx(dp, rel=1e-3)
    # coolant flow sits where ΔT = ΔT_max; stationarity ∂N/∂V̇ = (∂N*/∂ΔT_max)·∂ΔT/∂V̇, ΔT = Q/(ρ c_p V̇)
    lim = opt.limits
    rise = res.constraints.set_index("name").loc["coolant_rise"]
    assert rise["active"]
    flow = opt.coolant_heat[0] / (lim.coolant_density * lim.coolant_cp * lim.coolant_rise_max)
    assert s["coolant_flow"][0] == pytest.approx(flow, rel=1e-6)
    h = 1e-7
    dV = (n(coolant_flow=s["coolant_flow"] + h) - n(coolant_flow=s["coolant_flow"] - h)) / (2 * h)
    dT_dV = -lim.coolant_rise_max / s["coolant_flow"][0]
    assert rise["shadow_price"] * dT_dV == pytest.approx(dV, rel=1e-3)
    # active set ⇔ multipliers: inactive groups have slack and (near) zero prices
    inactive = res.constraints[~res.constraints["active"]]
    assert (inactive["min_margin"] > 1e-3).all()
    assert set(res.active_set) == {"coolant_rise@n2500_l25", "rail_requirement@n2500_l25"}


def test_nlp_jacobian_equals_central_differences(full):
    """The exact Jacobian of the one-point NLP (objective and the five aggregated rows over T_oil, p_rail and the
    coolant flow, through the inlined model graph) equals central differences of its value off the optimum;
    the rail pressure and the coolant flow reach only the objective and their own rows."""
    opt, res = full
    factors = opt.model.spec.calibration.vector()
    x = res.x + np.array([0.31, 0.05, -0.04])              # 3.1 K, 50 bar, -0.04 l/s away from the optimum
    jac = opt.function.jacobian()(x, factors, 0, 0)
    exact = np.vstack([np.asarray(jac[0]), np.asarray(ca.densify(jac[2]))])

    def value(y):
        objective, g = opt.function(y, factors)
        return np.r_[float(objective), np.asarray(g).ravel()]

    h = 1e-5                                               # scaled: 0.1 mK, 1 kPa, 1e-8 m³/s
    central = np.column_stack([(value(x + h * e) - value(x - h * e)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(exact, central, rtol=1e-6, atol=1e-8 * np.abs(exact).max())
    assert np.all(exact[1:4, 1:] == 0.0) and exact[4, 1] == 0.0 and exact[5, 2] == 0.0
    assert np.all(exact[0] != 0.0) and np.all(exact[1:4, 0] != 0.0)


def test_one_sweep_solver_gives_the_jacobian_at_the_point_asked(full):
    """The limited-memory solver takes the rows and their Jacobian from one kept sweep: Ipopt's Jacobian
    Function answers at the x it is given (central differences of its rows there), also right after the rows
    were asked at another x, and the rows are those of the NLP."""
    opt, res = full
    nlp = opt.nlp(opt.model.spec.calibration.vector())
    solver = IpoptSolver(nlp)
    rows, jac = solver.nlpsol.get_function("nlp_g"), solver.nlpsol.get_function("nlp_jac_g")
    direct = ca.Function("direct", [nlp["x"]], [nlp["g"], nlp["f"]])
    t = 0.9                                                     # the epigraph variable: row f − t
    for x in (res.x + np.array([0.31, 0.05, -0.04]), res.x + np.array([-0.2, -0.1, 0.1])):
        y = np.r_[x, t]
        rows(np.r_[res.x, t], [])                               # the kept sweep is at another x
        g, exact = (np.asarray(ca.densify(v)) for v in jac(y, []))
        g_ref, f_ref = (np.asarray(v).ravel() for v in direct(x))
        assert np.allclose(g.ravel(), np.r_[g_ref, f_ref - t], rtol=1e-14, atol=0)
        h = 1e-5
        central = np.column_stack([(np.asarray(rows(y + h * e, [])) - np.asarray(rows(y - h * e, []))).ravel() / (2 * h)
                                   for e in np.eye(4)])
        assert np.allclose(exact, central, rtol=1e-6, atol=1e-8 * np.abs(exact).max())


def test_a_signal_inside_the_one_sweep_callback_stops_the_solve(full, monkeypatch, capfd):
    """SIGINT/SIGTERM's exception raised while Ipopt runs the one-sweep callback ends the solve with that
    exception (CasADi would print it and hand Ipopt a failed evaluation, which it steps around); the next
    solve is unaffected."""
    from mechloss_casadi import optimisation

    opt, res = full
    calls, original = [], optimisation._OneSweep.at

    def at(self, x):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return original(self, x)

    monkeypatch.setattr(optimisation._OneSweep, "at", at)
    with pytest.raises(KeyboardInterrupt):
        opt.solve()
    assert "Traceback" not in capfd.readouterr().err
    monkeypatch.undo()
    assert opt.solve().objective == pytest.approx(res.objective, rel=1e-9)


def test_warm_started_sweep_gives_the_rows_of_a_cold_start(full):
    """The one sweep starts the model's rootfinder (the 12 unknowns of the oil circuit; Ocvirk's eccentricities
    are unrolled elementwise steps) from the last solution instead of its explicit start: 3 K away from that
    solution the rows and their Jacobian are those of the explicit start, and the solution returned is the
    rootfinder's."""
    opt, res = full
    nlp = opt.nlp(opt.model.spec.calibration.vector())
    sweep, start = _warm_started(nlp["x"], ca.MX.sym("p", 0, 1), ca.vertcat(nlp["f"], nlp["g"]))
    assert sweep.size1_out(2) == 12
    x0, x1 = res.x, res.x + np.array([0.3, 0.05, -0.04])
    _, _, z0 = sweep(x0, [], start(x0, []))
    warm, cold = sweep(x1, [], z0), sweep(x1, [], start(x1, []))
    for a, b in zip(warm, cold, strict=True):
        a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
        assert np.allclose(a, b, rtol=1e-12, atol=1e-13 * np.abs(b).max())
    assert np.abs(np.asarray(z0) - np.asarray(warm[2])).max() > 1e-6      # the solution moved with T_oil


def test_a_failed_rootfinder_solve_is_not_the_next_start():
    """A sweep whose rootfinder fails (z² = x at x < 0: NaN) does not start the next one: at x = 4 the rows are
    those of a start from the explicit guess, z = 2."""
    z, x = ca.MX.sym("z"), ca.MX.sym("x")
    root = ca.rootfinder("root", "fast_newton", ca.Function("r", [z, x], [z ** 2 - x]), {"error_on_fail": False})
    solved = root(1.0 + 0.0 * x, x)
    sweep, start = _warm_started(x, ca.MX.sym("p", 0, 1), ca.vertcat(solved, 3.0 * solved))
    rows = _OneSweep(sweep, start)
    rows.bind(np.zeros(0))
    assert np.all(np.isnan(np.asarray(rows.at([-1.0])[0])))
    assert np.allclose(np.asarray(rows.at([4.0])[0]).ravel(), [2.0, 6.0], rtol=1e-12)
    assert np.allclose(np.asarray(rows.at([4.41])[1]).ravel(), [1 / 4.2, 3 / 4.2], rtol=1e-10)   # dz/dx = 1/(2z)


def test_multiplier_of_active_temperature_limit(model, point, oil_result):
    """With T_oil_max below the unconstrained optimum the upper bound is active; its shadow price is the
    slope of the loss curve there (finite difference of the numeric model)."""
    T_opt = oil_result.settings["T_oil"].iloc[0]
    cap_degC = round(T_opt - 273.15 - 10.0)
    limits = OptimisationLimits.from_table({"T_oil_max_degC": cap_degC})
    opt = LossOptimiser(model, point, free=("T_oil",), limits=limits)
    res = opt.solve()
    assert res.settings["T_oil"].iloc[0] == pytest.approx(cap_degC + 273.15, abs=1e-3)
    upper = res.bounds.query("side == 'upper'").iloc[0]
    assert upper["active"]
    slope = (_losses(opt, T_oil=cap_degC + 273.15 + 0.5) - _losses(opt, T_oil=cap_degC + 273.15 - 0.5)) / 1.0
    assert upper["shadow_price"] == pytest.approx(slope, rel=0.15)
    assert upper["shadow_price"] < 0.0


def test_infeasible_limits_name_the_conflict(model, point):
    limits = OptimisationLimits.from_table({"rod_film_min_um": 30.0, "T_oil_max_degC": 100.0})
    opt = LossOptimiser(model, point, free=("T_oil",), limits=limits)
    with pytest.raises(SolverError) as info:
        opt.solve()
    assert "rod_film" in str(info.value)
    assert info.value.status in ("Infeasible_Problem_Detected", "Restoration_Failed",
                                 "Maximum_Iterations_Exceeded", "Local_Infeasibility")


# ------------------------------------------------------------------------------------ joint NLP
@pytest.fixture(scope="module")
def calibration(model):
    """A synthetic bench: the model's raw powers at five map points, 'measured' = true factors × raw
    with a deterministic ±2 % scatter, σ = 2 %, five points for four free factors."""
    ids = ["n1000_l25", "n1500_l50", "n2500_l75", "n3500_l100", "n4000_l50"]
    pts = reference_map(model.spec).set_index("point_id").loc[ids].reset_index()
    wide = model.evaluate(pts.reset_index(drop=True))
    raw = wide[[f"{c}_raw" for c in COMPONENTS]].to_numpy()
    speed = wide["speed"].to_numpy()
    k_true = np.array([0.8, 1e-3, 1.3, 1.1, 1, 1, 1])
    truth = raw @ np.r_[k_true[0], k_true[2:], np.ones(len(COMPONENTS) - 6)] + k_true[1] * speed * raw[:, 0]
    measured = truth * np.array([1.02, 0.98, 1.01, 0.99, 1.015])
    return CalibrationBlock(raw, speed, measured, 0.02 * measured)


def test_calibration_block_against_numpy_lstsq(calibration):
    k, misfit, _ = calibration.solve()
    speed, raw = calibration.speed, calibration.raw
    A = np.column_stack([raw[:, 0], raw[:, 0] * speed, raw[:, 1], raw[:, 2]]) / calibration.sigma[:, None]
    b = (calibration.measured - raw[:, 3:].sum(axis=1)) / calibration.sigma
    ref, *_ = np.linalg.lstsq(A, b, rcond=None)
    np.testing.assert_allclose(k, ref, rtol=1e-9)
    assert misfit == pytest.approx(float(np.sum((A @ ref - b) ** 2)), rel=1e-9, abs=1e-12)
    import casadi as ca

    sym = ca.MX.sym("k", 4)
    f = ca.Function("m", [sym], [calibration.misfit(sym)])
    assert float(f(k + 0.1)) == pytest.approx(calibration.misfit(k + 0.1), rel=1e-12)


@pytest.fixture(scope="module")
def sequential(oil_only, calibration):
    """Sequential answer: calibrate (closed-form least squares), then optimise at the constants."""
    k_star, *_ = calibration.solve()
    return oil_only.solve(calibration.factors(k_star))


def test_joint_equals_sequential_at_delta_zero(oil_only, calibration, sequential):
    joint = JointProblem(oil_only, calibration)
    res = joint.solve(delta=0.0, sequential=sequential)
    assert res.low.objective == pytest.approx(sequential.objective, rel=1e-6)
    np.testing.assert_allclose(res.k_low, joint.k_star, rtol=1e-6)
    assert res.low.settings["T_oil"].iloc[0] == pytest.approx(sequential.settings["T_oil"].iloc[0], abs=1e-2)


def test_joint_savings_band(oil_only, calibration, sequential):
    joint = JointProblem(oil_only, calibration)
    delta = 0.5
    res = joint.solve(delta=delta, max_high_iter=2, sequential=sequential)
    seq = res.sequential.objective
    assert res.low.objective <= seq + 1e-6
    assert res.high.objective >= seq - 1e-6
    assert res.high_upper_bound >= res.high.objective - 1e-6
    assert res.low.objective < res.high.objective
    for misfit in (res.misfit_low, res.misfit_high):
        assert misfit <= (1 + delta) * res.misfit_star * (1 + 1e-6)
    band = res.band()
    assert list(band["case"]) == ["sequential", "low", "high"]


# ------------------------------------------------------------------------------------ inputs
def test_limits_schema_errors():
    with pytest.raises(SpecError, match="cam_lambda"):
        OptimisationLimits.from_table({"cam_lambda": 0.1})
    with pytest.raises(SpecError, match="T_oil_min"):
        OptimisationLimits.from_table({"T_oil_min_degC": 140.0, "T_oil_max_degC": 120.0})
    with pytest.raises(SpecError, match="rail_table_bar"):
        OptimisationLimits.from_table({"rail_table_speeds_rpm": [1000, 2000], "rail_table_loads_pct": [50],
                                       "rail_table_bar": [500.0]})
    with pytest.raises(SpecError, match="coolant_rise_max_K"):
        OptimisationLimits.from_table({"coolant_rise_max_K": -1.0})


def test_user_rail_table_bilinear(model):
    limits = OptimisationLimits.from_table({"rail_table_speeds_rpm": [1000, 3000], "rail_table_loads_pct": [0, 100],
                                            "rail_table_bar": [300.0, 700.0, 900.0, 1700.0]})
    speed = np.array([2000.0, 5000.0]) * np.pi / 30
    p = limits.rail_requirement(model.spec, speed, np.array([0.5, 1.0]))
    # (2000 rpm, 50 %): mean of the four corners; 5000 rpm is held at the 3000 rpm row
    np.testing.assert_allclose(p, [0.25 * (300 + 700 + 900 + 1700) * 1e5, 1700e5], rtol=1e-12)


def test_bad_decision_variables_and_weights(model, point):
    with pytest.raises(SpecError, match="speed"):
        LossOptimiser(model, point, free=("speed",))
    with pytest.raises(SpecError, match="shared"):
        LossOptimiser(model, point, free=("T_oil",), shared=("p_rail",))
    with pytest.raises(DataError, match="weights"):
        LossOptimiser(model, point, free=("T_oil",), weights=[-1.0])
    raw = np.ones((2, len(COMPONENTS)))
    with pytest.raises(DataError, match="rank"):
        CalibrationBlock(raw, np.ones(2), np.ones(2), np.ones(2))


def test_point_losses_match_model_evaluate(oil_only, model, point):
    """The optimiser's numeric path (fixed traces, mechanical pump law) equals `model.evaluate`."""
    wide = model.evaluate(point)
    assert oil_only.point_losses(oil_only.baseline_settings)[0] == pytest.approx(wide["N_total"].iloc[0],
                                                                                 rel=1e-9)


def test_closed_form_k_star_equals_the_calibration_module(calibration):
    """k* of the ε-constraint (QR least squares) is the answer of `calibration.fit_factors` (Ipopt NLP)."""
    from mechloss_casadi.calibration import fit_factors

    fit = fit_factors(calibration.raw, calibration.speed, calibration.measured, calibration.sigma)
    k_star, *_ = calibration.solve()
    np.testing.assert_allclose([fit.value(n) for n in calibration.free], k_star, rtol=1e-5, atol=1e-9)


def test_band_shrinks_to_the_sequential_answer(oil_only, calibration, sequential):
    res = JointProblem(oil_only, calibration).solve(delta=1e-6, max_high_iter=2, sequential=sequential)
    seq = sequential.objective
    assert res.low.objective == pytest.approx(seq, rel=1e-3)
    assert res.high.objective == pytest.approx(seq, rel=1e-3)


def test_coolant_flow_enters_through_the_pump_law(oil_only):
    """Mechanical pump in the spec: a flow V̇ other than k2·n costs k1·V̇³/η ([T18 Eqs. 48–49]) — compared with
    the coolant-pump component's own formula."""
    from mechloss_casadi.components.coolant_pump import coolant_pump_power_from_flow

    pump = oil_only.model.spec.coolant_pump
    base = dict(oil_only.baseline_settings)
    flow = 0.4 * base["coolant_flow"]
    n_base = oil_only.point_losses(base)[0]
    n_new = oil_only.point_losses({**base, "coolant_flow": flow})[0]
    expected = coolant_pump_power_from_flow(flow, pump.k1, pump.efficiency) - \
        coolant_pump_power_from_flow(base["coolant_flow"], pump.k1, pump.efficiency)
    assert n_new - n_base == pytest.approx(float(expected[0]), rel=1e-9)


def test_electric_pump_spec_gives_the_same_losses(oil_only, point):
    """coolant_pump.mode = 'electric' feeds the flow to the model's own input; the mechanical spec applies
    the V̇³ law outside: both give the same N_fr + N_a at any flow."""
    spec = oil_only.model.spec
    electric = EngineLossModel(spec.replace(coolant_pump=spec.coolant_pump.replace(mode="electric")),
                               ModelOptions(n_samples=180))
    opt_e = LossOptimiser(electric, point, free=("T_oil",))
    settings = {**oil_only.baseline_settings, "coolant_flow": 0.3 * oil_only.baseline_settings["coolant_flow"]}
    assert opt_e.point_losses(settings)[0] == pytest.approx(oil_only.point_losses(settings)[0], rel=1e-9)


def test_aggregated_film_rows_give_the_per_sample_optimum_with_the_true_minimum_on_the_limit(model, point):
    """A rod-film limit that binds (2.5 µm at n2500_l25): one smooth-minimum row per film group, refined by the
    measured gap, finds the same oil temperature and losses as the unaggregated NLP (one row per sample), and
    the true per-sample minimum sits on the limit."""
    limits = OptimisationLimits.from_table({"rod_film_min_um": 2.5})
    agg = LossOptimiser(model, point, free=("T_oil",), limits=limits)
    rows = LossOptimiser(model, point, free=("T_oil",), limits=limits, sharpness=None)
    assert agg.lbg.size == 3 and rows.lbg.size == 180 * (4 + 5 + 8)
    a, r = agg.solve(hessian="exact"), rows.solve(hessian="exact")
    assert a.settings["T_oil"].iloc[0] == pytest.approx(r.settings["T_oil"].iloc[0], abs=2e-3)
    assert a.objective == pytest.approx(r.objective, rel=1e-6)
    rod = a.constraints.set_index("name").loc["rod_film"]
    assert bool(rod["active"]) and rod["true_extreme"] == pytest.approx(2.5, rel=1e-4)
    film = model.evaluate(point.assign(T_oil=a.settings["T_oil"].iloc[0]))["rod_film_min"].iloc[0]
    assert film == pytest.approx(2.5e-6, rel=1e-4)                     # an independent evaluation of the film
    assert rod["shadow_price"] == pytest.approx(r.constraints.set_index("name").loc["rod_film", "shadow_price"],
                                                rel=2e-2)


# ------------------------------------------------------------------------------------ separable maps
@pytest.fixture(scope="module")
def two_points(model):
    """Two map points, weighted 1 and 2, with a rod-film limit (2.5 µm) that binds at the optimum."""
    pts = reference_map(model.spec).set_index("point_id").loc[["n2500_l25", "n3500_l50"]].reset_index()
    opt = LossOptimiser(model, pts, weights=[1.0, 2.0], limits=OptimisationLimits.from_table({"rod_film_min_um": 2.5}))
    return opt, opt.solve(), opt.solve(joint=True)


def test_separable_map_solved_point_by_point_gives_the_joint_optimum(two_points):
    """No shared variable and no design parameter: the map NLP is block-diagonal. Solved point by point it has
    the joint NLP's optimum, active set and shadow prices (multipliers rescaled from each point's objective
    scale to the map's), with the true film minimum on its limit wherever the film row is active."""
    opt, by_point, joint = two_points
    assert opt.separable
    assert by_point.objective == pytest.approx(joint.objective, rel=1e-7)
    assert np.allclose(by_point.x, joint.x, atol=2e-4)          # scaled: 2 mK, 20 kPa, 0.2 ml/s
    assert set(by_point.active_set) == set(joint.active_set)
    assert "rod_film@n2500_l25" in by_point.active_set
    for table in ("constraints", "bounds"):
        a, b = getattr(by_point, table), getattr(joint, table)
        assert np.allclose(a["shadow_price"][a["active"]], b["shadow_price"][b["active"]], rtol=1e-3)
    rod = by_point.constraints.query("name == 'rod_film' and active")
    assert np.allclose(rod["true_extreme"], 2.5, rtol=1e-4)


def test_each_point_of_a_separable_map_is_its_own_one_point_optimum(model, two_points):
    """Point i of the weighted map minimises w_i·N_i alone: the one-point optimiser of each point (its own NLP
    with the point's data as constants) finds the same settings and the same shadow prices (W per unit)."""
    opt, by_point, _ = two_points
    for i in range(2):
        alone = LossOptimiser(model, opt.points.iloc[[i]], weights=[opt.weights[i]], limits=opt.limits).solve()
        assert np.allclose(by_point.x.reshape(3, 2)[:, i], alone.x, atol=2e-4)
        mine = by_point.constraints[by_point.constraints["point_id"] == opt.points["point_id"][i]]
        active = mine["active"].to_numpy()
        assert active.tolist() == alone.constraints["active"].tolist() and active.any()
        assert np.allclose(mine["shadow_price"][active], alone.constraints["shadow_price"][active], rtol=1e-3)


def test_separable_map_failure_names_the_point(model):
    """λ ≥ 0.1 on the cams is reachable at 3000 rpm but not at 1000 rpm (λ < 0.08 even at 80 °C): the failure
    of that point's NLP raises with Ipopt's status and names the point and the conflicting group."""
    pts = reference_map(model.spec).set_index("point_id").loc[["n3000_l25", "n1000_l25"]].reset_index()
    opt = LossOptimiser(model, pts, free=("T_oil",), limits=OptimisationLimits.from_table({"cam_lambda_min_1": 0.1}))
    with pytest.raises(SolverError, match=r"of point n1000_l25 .*cam_lambda@n1000_l25") as info:
        opt.solve()
    assert "n3000_l25" not in str(info.value)
    assert info.value.status in ("Infeasible_Problem_Detected", "Restoration_Failed", "Local_Infeasibility")


def test_shared_or_design_variables_keep_the_joint_nlp(model, two_points):
    """A shared oil temperature couples the points: not separable, one NLP, whose one T_oil lies between the two
    points' own optimal oil temperatures (it minimises the sum of their losses)."""
    opt = LossOptimiser(model, two_points[0].points, free=("T_oil",), shared=("T_oil",))
    assert not opt.separable
    shared = opt.solve().settings["T_oil"].iloc[0]
    own = LossOptimiser(model, two_points[0].points, free=("T_oil",)).solve().settings["T_oil"]
    assert own.min() - 1e-6 <= shared <= own.max() + 1e-6


def test_point_by_point_solve_reports_each_point(two_points):
    """``progress`` gets one line per point solve (Ipopt's status and iterations), in the order of the points;
    a point whose aggregated film bound was refined is solved (and reported) again."""
    opt, _, _ = two_points
    lines = []
    res = opt.solve(progress=lines.append)
    assert [line.split()[1] for line in lines[:2]] == ["n2500_l25", "n3500_l50"]
    assert all(line.split()[1] in ("n2500_l25", "n3500_l50") and "iterations" in line for line in lines)
    assert np.isfinite(res.objective)


def test_a_single_point_solve_reports_no_point_line(oil_only, oil_result):
    """One point: its result is the report, no extra "point … (1/1)" progress line."""
    lines = []
    res = oil_only.solve(progress=lines.append)
    assert lines == []
    assert res.objective == pytest.approx(oil_result.objective, rel=1e-9)
