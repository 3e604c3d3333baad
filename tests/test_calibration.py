"""Tests of calibration.py: [T18 Eq. 65] fit, uncertainty, failures, bad input, auxiliary fits.

Independent references: the Eq 65 model is linear in the constants, so the unconstrained weighted
least-squares solution and its covariance s²(AᵀWA)⁻¹ follow from numpy's `lstsq` on the design matrix
(written here, not taken from the code); the input-uncertainty propagation is checked against central
finite differences of the model evaluation; the auxiliary fits recover constants from data made with
the components' closed forms; coverage is a Monte Carlo over 40 noise seeds of the virtual bench.
"""

from __future__ import annotations

import dataclasses
import math
import re
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from mechloss_casadi import calibration as cal
from mechloss_casadi import virtual_bench as vb
from mechloss_casadi.bench import BenchData, bench_from_frames, write_bench
from mechloss_casadi.components.coolant_pump import CoolantPump, coolant_pressure_drop, mechanical_flow
from mechloss_casadi.components.fuel_pump import FuelPump, fuel_volume_flow_volume_control
from mechloss_casadi.components.oil_pump import OilPump, oil_pressure_closed_form
from mechloss_casadi.engine.spec import EngineSpec, load_engine, spec_to_toml
from mechloss_casadi.errors import DataError, SolverError, SpecError
from mechloss_casadi.model import COMPONENTS, EngineLossModel, ModelOptions
from mechloss_casadi.points import reference_map
from mechloss_casadi.run import report_markdown
from mechloss_casadi.units import to_si

#: the reference engine at every default, with its full-load curve (the defaults have none)
REFERENCE_FULL_LOAD = load_engine("tormos2018").full_load.to_table()

TRUE = {n: getattr(vb.TRUE_FACTORS, n) for n in cal.FREE}


def simple_interring(p_cyl: np.ndarray) -> dict[str, np.ndarray]:
    """Cheap stand-in for the blow-by labyrinth (≈1.5 s per point): fixed fractions of p_cyl − 1 bar."""
    return {"p_v2": 1e5 + 0.3 * (p_cyl - 1e5), "p_v3": 1e5 + 0.05 * (p_cyl - 1e5)}


@pytest.fixture(scope="module")
def setup():
    spec = EngineSpec.from_table({"name": "ref", "full_load": REFERENCE_FULL_LOAD})
    model = EngineLossModel(spec, ModelOptions(n_samples=180))
    points = reference_map(spec)
    inter = simple_interring(model.traces(points)["p_cyl"])
    truth = vb.model_truth(model, points, seal_torque_per_speed=0.0, interring=inter)
    return model, truth, inter


def _noisy_problem(truth, model, seed):
    """Bench-side noise only (torque, pressure traces): the model inputs stay exact, so truth.raw holds."""
    noise = dataclasses.replace(vb.Noise.off(), torque_Nm=0.5, pressure_gain_relative=0.003, pegging_bar=0.05,
                                white_bar=0.02, resolution_bar=0.01)
    bench = vb.measure(truth, model, noise, seed=seed)
    n_i, n_e, w = bench.indicated_power(), bench.brake_power(), bench.omega
    # GUM first order with exact speed: torque and (cylinder-common) pressure gain errors
    return n_i - n_e, np.hypot(w * noise.torque_Nm, noise.pressure_gain_relative * n_i)


def _speed(truth):
    return truth.points["speed"].to_numpy(float)


def test_noise_free_recovery(setup):
    model, truth, inter = setup
    bench = vb.measure(truth, model, vb.Noise.off())
    options = cal.CalibrationOptions(weighting="relative", propagate_inputs=False)
    result = cal.calibrate(bench, model, interring=inter, options=options)
    assert result.status == "Solve_Succeeded"
    for name, value in TRUE.items():
        assert result.value(name) == pytest.approx(value, rel=1e-6)
    factors = result.to_factors()
    assert (factors.k_cool, factors.k_oil, factors.k_f) == (1.0, 1.0, 1.0)
    assert result.r_squared == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("hessian", cal.HESSIANS)
def test_hessians_agree_with_weighted_lstsq(setup, hessian):
    model, truth, _ = setup
    y, sigma = _noisy_problem(truth, model, seed=7)
    result = cal.fit_factors(truth.raw, _speed(truth), y, sigma,
                             options=cal.CalibrationOptions(hessian=hessian))
    # independent: unconstrained weighted linear least squares (no bound is active at this optimum)
    w = _speed(truth)
    design = np.column_stack([truth.raw[:, 0], truth.raw[:, 0] * w, truth.raw[:, 1], truth.raw[:, 2]])
    rhs = y - truth.raw[:, 3:].sum(axis=1)
    a, b = design / sigma[:, None], rhs / sigma
    theta, *_ = np.linalg.lstsq(a, b, rcond=None)
    r = a @ theta - b
    s2 = r @ r / (len(y) - 4)
    cov = s2 * np.linalg.inv(a.T @ a)
    np.testing.assert_allclose(result.values, theta, rtol=1e-6)
    np.testing.assert_allclose(result.covariance, cov, rtol=1e-5)
    assert result.s2 == pytest.approx(s2, rel=1e-6)
    assert result.iterations > 0 and result.wall_time > 0


@pytest.mark.filterwarnings("ignore::mechloss_casadi.calibration.BoundWarning")  # some noise draws put k_valv at 0
def test_coverage_of_95_percent_intervals(setup):
    model, truth, _ = setup
    inside = []
    for seed in range(40):
        y, sigma = _noisy_problem(truth, model, seed=100 + seed)
        result = cal.fit_factors(truth.raw, _speed(truth), y, sigma)
        inside.append([lo <= TRUE[n] <= hi for n, (lo, hi) in zip(result.names, result.ci95, strict=True)])
    coverage = np.mean(inside, axis=0)
    print("coverage per constant", dict(zip(cal.FREE, coverage, strict=True)))
    # binomial(40, 0.95): 2.3 sigma below 0.95 is 0.87
    assert np.all(coverage >= 0.85)
    assert coverage.mean() >= 0.88


@pytest.mark.filterwarnings("ignore::mechloss_casadi.calibration.BoundWarning")  # some noise draws put k_valv at 0
def test_random_starts_find_the_same_optimum(setup):
    model, truth, _ = setup
    y, sigma = _noisy_problem(truth, model, seed=3)
    rng = np.random.default_rng(0)
    ref = cal.fit_factors(truth.raw, _speed(truth), y, sigma)
    for _ in range(20):
        start = {n: rng.uniform(*cal.DEFAULT_BOUNDS[n]) for n in cal.FREE}
        start["k2_pis"] = rng.uniform(0.0, cal.DEFAULT_BOUNDS["k2_pis"][1])   # k_pis > 0 at the start
        other = cal.fit_factors(truth.raw, _speed(truth), y, sigma, start=start)
        # k_bear sits on its lower bound 1e-3 here: Ipopt's bound relaxation (1e-8) leaves ~1e-8 of play
        np.testing.assert_allclose(other.values, ref.values, rtol=1e-6, atol=2e-8)


def test_ipopt_failure_raises_with_status(setup):
    model, truth, _ = setup
    y, sigma = _noisy_problem(truth, model, seed=3)
    k2_neg = (float(to_si(-5e-3, "per_rpm")), float(to_si(-4e-3, "per_rpm")))
    impossible = cal.CalibrationOptions(bounds={"k1_pis": (1e-3, 1e-2), "k2_pis": k2_neg})
    with pytest.raises(SolverError, match="Infeasible") as info:    # k_pis(4000 rpm) > 0 cannot hold
        cal.fit_factors(truth.raw, _speed(truth), y, sigma, options=impossible)
    assert info.value.status == "Infeasible_Problem_Detected"
    with pytest.raises(SolverError) as info:
        cal.fit_factors(truth.raw, _speed(truth), y, sigma,
                        options=cal.CalibrationOptions(ipopt={"max_iter": 1}))
    assert info.value.status == "Maximum_Iterations_Exceeded"


def test_identifiability_warning_names_the_pair(setup):
    _, truth, _ = setup
    raw = truth.raw.copy()
    wiggle = 1 + 1e-3 * np.sin(np.arange(len(raw)))
    raw[:, 1] = 0.5 * raw[:, 2] * (1 + 1e-5 * np.cos(np.arange(len(raw))))   # bearing ≈ ∝ valve train: barely separable
    y = raw[:, 0] + raw[:, 1] + raw[:, 2] + raw[:, 3:].sum(axis=1)
    with warnings.catch_warnings(record=True) as seen:          # (k_valv may also end at a bound)
        warnings.simplefilter("always")
        result = cal.fit_factors(raw, _speed(truth), y * wiggle, 0.01 * y)
    assert any(w.category is cal.IdentifiabilityWarning and re.search("k_bear and k_valv|k_valv and k_bear",
                                                                      str(w.message)) for w in seen)
    assert result.warnings and np.all(np.isfinite(result.ci95))
    raw[:, 1] = 0.5 * raw[:, 2]                                      # exactly proportional: not separable at all
    with pytest.raises(DataError, match=r"cannot identify (k_bear and k_valv|k_valv and k_bear).*--fit overall"):
        cal.fit_factors(raw, _speed(truth), y * wiggle, 0.01 * y)
    overall = cal.fit_factors(raw, _speed(truth), y * wiggle, 0.01 * y, fit="overall")   # what the data carry
    assert np.all(np.isfinite(overall.ci95))


def test_bound_warning(setup):
    _, truth, _ = setup
    y = truth.raw[:, :3].sum(axis=1) + truth.raw[:, 3:].sum(axis=1)        # all factors 1
    with pytest.warns(cal.BoundWarning, match="k_bear = 0.5 is at its upper bound"):
        result = cal.fit_factors(truth.raw, _speed(truth), y, 0.01 * y,
                                 options=cal.CalibrationOptions(bounds={"k_bear": (0.1, 0.5)}))
    assert result.value("k_bear") == pytest.approx(0.5, rel=1e-6)


def test_bad_input(setup):
    model, truth, inter = setup
    bench = vb.measure(truth, model, vb.Noise.off())
    few = BenchData(bench.points.iloc[:3], bench.traces[:3], bench.geometry, bench.grid, bench.uncertainty)
    with pytest.raises(DataError, match="calibration of 4 constants with confidence intervals needs at least 5 "
                                        "operating points; the bench data has 3"):
        cal.calibrate(few, model, interring={k: v[:3] for k, v in inter.items()}, fit="all")
    with pytest.raises(SpecError, match="fit = 'some'"):
        cal.calibrate(few, model, interring={k: v[:3] for k, v in inter.items()}, fit="some")
    with pytest.raises(DataError, match="raw"):
        cal.fit_factors(truth.raw[:, :3], _speed(truth), truth.loss, truth.loss)
    with pytest.raises(DataError, match="<= 0"):
        cal.fit_factors(truth.raw, _speed(truth), -truth.loss, truth.loss)
    with pytest.raises(DataError, match="sigma <= 0"):
        cal.fit_factors(truth.raw, _speed(truth), truth.loss, 0.0 * truth.loss)
    with pytest.raises(SpecError, match="hessian"):
        cal.CalibrationOptions(hessian="newton")
    with pytest.raises(SpecError, match="not fitted"):
        cal.fit_factors(truth.raw, _speed(truth), truth.loss, truth.loss,
                        options=cal.CalibrationOptions(bounds={"k_cool": (0.5, 2.0)}))
    other = EngineLossModel(model.spec, ModelOptions(n_samples=144))
    with pytest.raises(DataError, match="samples"):
        cal.model_components(bench, other)


def test_drops_from_the_loader_are_listed(setup, tmp_path):
    """NaN channel, missing traces and an impossible torque: the loader drops them with reasons."""
    model, truth, inter = setup
    bench = vb.measure(truth, model, vb.Noise(), seed=1)
    write_bench(tmp_path, bench, units=vb.FILE_UNITS)
    points = pd.read_csv(tmp_path / "points.csv", dtype={"point_id": str})
    traces = pd.read_csv(tmp_path / "traces.csv", dtype={"point_id": str})
    points.loc[0, "T_oil_degC"] = np.nan
    traces = traces[traces.point_id != points.point_id[1]]
    points.loc[2, "torque_Nm"] = 1e3
    loaded, meta = bench_from_frames(points, traces, model.spec.geometry, model.grid)
    reasons = {d["point_id"]: d["reason"] for d in meta["dropped"]}
    assert set(reasons) == set(points.point_id[:3])
    assert "NaN" in reasons[points.point_id[0]] and "no pressure traces" in reasons[points.point_id[1]]
    assert "not below the indicated torque" in reasons[points.point_id[2]]
    keep = [i for i, p in enumerate(truth.points.point_id) if p in set(loaded.point_ids)]
    result = cal.calibrate(loaded, model, interring={k: v[keep] for k, v in inter.items()},
                           options=cal.CalibrationOptions(propagate_inputs=False), drops=meta["dropped"])
    assert len(result.residuals) == 25
    assert sum("dropped point" in w for w in result.warnings) == 3
    with pytest.raises(DataError, match="strict"):
        bench_from_frames(points, traces, model.spec.geometry, model.grid, strict=True)


def test_input_sigma_against_finite_differences(setup):
    model, truth, inter = setup
    idx = [0, 27]
    bench = vb.measure(truth, model, vb.Noise(), seed=5)
    small = BenchData(bench.points.iloc[idx], bench.traces[idx], bench.geometry, bench.grid, bench.uncertainty)
    traces = {"p_cyl": small.traces, **{k: v[idx] for k, v in inter.items()}}
    got = cal.input_sigma(small, model, traces)
    pts = cal.model_points(small, model)
    terms = np.zeros(len(idx))
    for name, h in (("speed", 1e-2), ("fuel", 1e-6), ("T_oil", 1e-2), ("T_coolant", 1e-2), ("p_rail", 1e4)):
        plus, minus = pts.copy(), pts.copy()
        plus[name] += h
        minus[name] -= h
        d = (model.evaluate(plus, traces)["N_total"].to_numpy() - model.evaluate(minus, traces)["N_total"].to_numpy())
        terms += (d / (2 * h) * small.sigma(name)) ** 2
    np.testing.assert_allclose(got, np.sqrt(terms), rtol=1e-3)


def test_toml_round_trip(setup, tmp_path):
    model, truth, _ = setup
    y, sigma = _noisy_problem(truth, model, seed=11)
    result = cal.fit_factors(truth.raw, _speed(truth), y, sigma, base=model.spec.calibration)
    path = tmp_path / "engine.toml"
    path.write_text(result.to_toml(model.spec), encoding="utf-8")
    back = load_engine(path).calibration
    for name in cal.FREE:
        assert getattr(back, name) == pytest.approx(result.value(name), rel=1e-10)
    table = result.table()
    k2 = table.set_index("name").loc["k2_pis"]
    assert k2["value_toml"] == pytest.approx(result.value("k2_pis") * 2 * np.pi / 60)
    assert "Calibration" in report_markdown(result)


def test_coolant_pump_fit():
    spec = CoolantPump.from_table({})
    k1, k2 = 1.7 * spec.k1, 0.8 * spec.k2
    w = to_si(np.linspace(1000, 4000, 7), "rpm")
    q = mechanical_flow(w, k2)
    fit, fitted = cal.calibrate_coolant_pump(w, q, coolant_pressure_drop(q, k1), spec)
    assert fitted.k1 == pytest.approx(k1, rel=1e-8) and fitted.k2 == pytest.approx(k2, rel=1e-8)
    assert fit.status == "Solve_Succeeded"


def test_oil_pump_fit_drops_relief_points():
    truth = OilPump.from_table({"k2_1": 1.6, "k3_1": 0.55})
    w = to_si(np.linspace(800, 4000, 12), "rpm")
    mu = np.linspace(0.003, 0.012, 12)[::-1] * np.where(np.arange(12) % 2, 1.0, 0.6)  # Δp 1.2-5 bar
    dp = oil_pressure_closed_form(w, mu, truth)
    # k2 enters Eq 57 only as k3·log k2: from pressures alone k2 and k3 are ~0.998 correlated (a finding)
    with pytest.warns(cal.IdentifiabilityWarning, match="k2 and k3"):
        _fit, fitted, dropped = cal.calibrate_oil_pump(w, mu, dp, OilPump.from_table({}))
    assert dropped == [i for i in range(12) if dp[i] >= 0.95 * truth.relief_pressure] and dropped
    assert fitted.k2 == pytest.approx(1.6, rel=1e-6) and fitted.k3 == pytest.approx(0.55, rel=1e-6)
    fit3, fitted3, _ = cal.calibrate_oil_pump(w, mu, dp, OilPump.from_table({}),   # flow data separate k1
                                              flow=0.9 * OilPump.from_table({}).k1 * w)
    assert fit3.names == ("k1", "k2", "k3")
    assert fitted3.k1 == pytest.approx(0.9 * OilPump.from_table({}).k1, rel=1e-6)


def test_fuel_pump_fit():
    spec = FuelPump.from_table({})
    mf = np.linspace(0.3e-3, 4e-3, 9)
    q = fuel_volume_flow_volume_control(mf, 1.3 * spec.k1, 0.7, spec.mass_flow_scale)
    # V̇ = k1·x^k2 with x ~ 1e4-1e5 mg/min: log k1 and k2 are ~0.998 correlated (reference point x = 1)
    with pytest.warns(cal.IdentifiabilityWarning, match="k1 and k2"):
        _, fitted = cal.calibrate_fuel_pump(mf, q, spec)
    assert fitted.k1 == pytest.approx(1.3 * spec.k1, rel=1e-6) and fitted.k2 == pytest.approx(0.7, rel=1e-6)
    with pytest.raises(DataError, match="> 0"):
        cal.calibrate_fuel_pump(-mf, q, spec)


def test_components_order_is_the_models():
    assert COMPONENTS[:3] == ("piston", "bearings", "valvetrain")


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::mechloss_casadi.calibration.CalibrationWarning")
def test_cli_calibrate_writes_a_loadable_results_folder(tmp_path, capsys):
    """End to end on 5 synthetic points at 96 samples (the blow-by labyrinth runs for real: ≈0.5 s/point)."""
    from mechloss_casadi.cli import main

    spec = EngineSpec.from_table({"name": "ref", "full_load": REFERENCE_FULL_LOAD})
    model = EngineLossModel(spec, ModelOptions(n_samples=96))
    points = reference_map(spec).iloc[[0, 7, 13, 20, 27]].reset_index(drop=True)
    truth = vb.model_truth(model, points, interring=simple_interring(model.traces(points)["p_cyl"]))
    vb.write_dataset(tmp_path / "data", truth, vb.measure(truth, model, seed=2), command="test", seed=2,
                     noise=vb.Noise())
    (tmp_path / "engine_in.toml").write_text(spec_to_toml(spec), encoding="utf-8")
    out = tmp_path / "results"
    assert main(["calibrate", str(tmp_path / "data"), "--engine", str(tmp_path / "engine_in.toml"),
                 "--out", str(out), "--samples", "96"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"engine.toml", "report.md", "constants.csv", "residuals.csv", "parity.png", "residuals.png",
            "constants.png"} <= names
    back = load_engine(out / "engine.toml").calibration
    constants = pd.read_csv(out / "constants.csv").set_index("name")
    assert back.k_bear == pytest.approx(constants.loc["k_bear", "value"], rel=1e-10)
    assert "Solve_Succeeded" in (out / "report.md").read_text(encoding="utf-8")
    assert main(["calibrate", str(tmp_path / "nothing"), "--samples", "96", "--out", str(tmp_path / "x")]) == 2
    # two of the points: the full fit is refused on request, the default fits one overall factor
    two = tmp_path / "two"
    shutil.copytree(tmp_path / "data", two)
    table = (two / "points.csv").read_text(encoding="utf-8").splitlines()
    (two / "points.csv").write_text("\n".join(table[:3]) + "\n", encoding="utf-8")
    args = ["calibrate", str(two), "--engine", str(tmp_path / "engine_in.toml"), "--samples", "96"]
    assert main([*args, "--out", str(tmp_path / "r_all"), "--fit", "all"]) == 2
    assert "calibration of 4 constants with confidence intervals needs at least 5" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "r2")]) == 0
    printed = capsys.readouterr().out
    assert "friction_scale = " in printed and "held: k_cool = 1, k_oil = 1, k_f = 1" in printed
    scaled = load_engine(tmp_path / "r2" / "engine.toml").calibration
    assert scaled.k_valv / scaled.k_bear == pytest.approx(spec.calibration.k_valv / spec.calibration.k_bear)
    assert "held: k_cool" in (tmp_path / "r2" / "report.md").read_text(encoding="utf-8")


def _closed_form_scale(column, y, sigma, stated: bool = True):
    """Weighted least squares of y = s·c (one parameter, no solver): s and its 95 % half-width (Student t
    with s² from the residuals; for m = 1 the normal quantile with the stated σ, or NaN when not stated)."""
    w = 1.0 / sigma**2
    s = float(np.sum(w * column * y) / np.sum(w * column**2))
    m = len(y)
    if m == 1:
        return s, stats.norm.ppf(0.975) * math.sqrt(1.0 / np.sum(w * column**2)) if stated else math.nan
    s2 = float(np.sum(w * (y - s * column) ** 2) / (m - 1))
    return s, stats.t.ppf(0.975, m - 1) * math.sqrt(s2 / np.sum(w * column**2))


def _friction(raw, w, base):
    """Friction of [T18 Eq. 65] at the factors ``base`` and the fixed rest (pumps at theirs, auxiliaries 1) [W]."""
    fixed = raw[:, 3:6] @ np.array([base.k_cool, base.k_oil, base.k_f]) + raw[:, 6:].sum(axis=1)
    return raw[:, 0] * (base.k1_pis + base.k2_pis * w) + raw[:, 1] * base.k_bear + raw[:, 2] * base.k_valv, fixed


@pytest.mark.parametrize("m", [1, 3])
@pytest.mark.parametrize("fit", ["overall", "k_pis"])
def test_few_point_fits_match_one_parameter_least_squares(setup, m, fit):
    model, truth, _ = setup
    base = model.spec.calibration
    raw, w = truth.raw[:m], _speed(truth)[:m]
    friction, fixed = _friction(raw, w, base)
    y = (1.1 * friction + fixed) * (1.0 + 0.01 * np.array([1.0, -1.0, 0.5])[:m])   # 10 % more friction, scatter
    sigma = 0.02 * y
    if fit == "overall":
        value, half = _closed_form_scale(friction, y - fixed, sigma)
        assert value == pytest.approx(1.1, rel=0.02)
    else:
        value, half = _closed_form_scale(raw[:, 0], y - fixed - (friction - raw[:, 0] * base.k1_pis), sigma)
    result = cal.fit_factors(raw, w, y, sigma, base=base, fit=fit)
    assert result.values[0] == pytest.approx(value, rel=1e-7)
    lo, hi = result.ci95[0]
    assert (hi - lo) / 2 == pytest.approx(half, rel=1e-6)
    others = {"k_cool", "k_oil", "k_f"} | ({"k2_pis", "k_bear", "k_valv"} if fit == "k_pis" else set())
    assert set(result.held) == others
    factors = result.to_factors()
    if fit == "overall":
        for name in cal.FREE:
            assert getattr(factors, name) == pytest.approx(value * getattr(base, name), rel=1e-12)
        var = result.covariance[0, 0]     # the four constants' covariance is rank one: k = s·k_base
        cov = result.covariance_table()
        assert list(cov.index) == ["calibration.k1_pis", "calibration.k2_pis_per_rpm", "calibration.k_bear",
                                   "calibration.k_valv"]
        assert cov.loc["calibration.k_bear", "calibration.k_valv"] == pytest.approx(var * base.k_bear * base.k_valv)
    else:
        assert factors.k1_pis == pytest.approx(value) and factors.k_bear == base.k_bear
    assert (m == 1) == any("no residual degree of freedom" in note for note in result.warnings)


def test_one_point_relative_weighting_refuses_the_interval_and_says_why(setup):
    model, truth, _ = setup
    raw, w = truth.raw[:1], _speed(truth)[:1]
    friction, fixed = _friction(raw, w, model.spec.calibration)
    result = cal.fit_factors(raw, w, 1.2 * friction + fixed, friction, base=model.spec.calibration, fit="overall",
                             options=cal.CalibrationOptions(weighting="relative"))
    assert result.values[0] == pytest.approx(1.2, rel=1e-8)
    assert np.all(np.isnan(result.ci95))
    assert any("no interval (s² cannot be estimated and the weights are no stated uncertainties)" in note
               for note in result.warnings)


@pytest.mark.parametrize("m", [1, 3])
def test_calibrate_few_points_of_a_virtual_bench_recovers_the_overall_factor(setup, m):
    # truth: every friction factor of the engine times 1.25 (the ratios the overall fit holds), no seal friction
    model = setup[0]
    base = model.spec.calibration
    true = base.replace(**{n: 1.25 * getattr(base, n) for n in cal.FREE})
    pts = reference_map(model.spec).iloc[[3, 12, 25][:m]].reset_index(drop=True)
    sub_inter = simple_interring(model.traces(pts)["p_cyl"])
    truth = vb.model_truth(model, pts, factors=true, seal_torque_per_speed=0.0, interring=sub_inter)
    bench = vb.measure(truth, model, vb.Noise.off())
    with pytest.warns(cal.CalibrationWarning, match=rf"{m} point\(s\) \({m} distinct\) for the 4 constants of "
                      r"the full fit \(which needs 5\): fitted one factor friction_scale"):
        result = cal.calibrate(bench, model, interring=sub_inter, options=cal.CalibrationOptions(
            weighting="relative"))          # noise-free readings state no uncertainty
    assert result.names == ("friction_scale",)
    assert result.value("friction_scale") == pytest.approx(1.25, rel=1e-6)
    assert "held: k_cool = 1, k_oil = 1, k_f = 1" in result.warnings[-1]
    assert np.all(np.isfinite(result.ci95)) == (m > 1)       # one point, relative weights: interval refused
    assert result.to_factors().k_valv == pytest.approx(1.25 * base.k_valv, rel=1e-6)
    noisy = vb.measure(truth, model, vb.Noise(), seed=7)      # Table 2 noise: a finite, honest interval
    with pytest.warns(cal.CalibrationWarning):
        lo, hi = cal.calibrate(noisy, model, interring=sub_inter).interval("friction_scale")
    assert 0.0 < lo < hi and hi - lo < 1.0


def test_jacobian_once_per_point_follows_every_new_point():
    """The per-iterate cache of fits through the model (`calibration._OncePerPoint`) must give r and ∂r/∂x of
    the point asked for, never a stale one, and evaluate the model once per point asked for twice in a row:
    r = (x² − y)·w, ∂r/∂x = 2x·w in closed form, points revisited."""
    import casadi as ca

    class Counting(ca.Callback):
        def __init__(self, f):
            ca.Callback.__init__(self)
            self.f, self.calls = f, 0
            self.construct("counting", {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 2

        def get_sparsity_in(self, i):
            return self.f.sparsity_in(i)

        def get_sparsity_out(self, i):
            return self.f.sparsity_out(i)

        def eval(self, arg):
            self.calls += 1
            return self.f(*arg)

    x, data = ca.MX.sym("x", 2), ca.MX.sym("data", 4)
    r = (x**2 - data[:2]) * data[2:]
    counted = Counting(ca.Function("r_jac", [x, data], [r, ca.jacobian(r, x)]))
    once = cal._OncePerPoint(counted)
    y, w = np.array([1.0, -2.0]), np.array([0.5, 3.0])
    asked = 0
    for point in ([1.0, 2.0], [3.0, -1.0], [1.0, 2.0], [1.0, 2.0]):
        p = np.array(point)
        for d in (np.r_[y, w], np.r_[y + 1.0, w]):
            for _ in range(2):                    # ∇f and the Hessian ask at the same iterate
                got_r, got_j = once(p, d)
                np.testing.assert_array_equal(np.asarray(got_r).ravel(), (p**2 - d[:2]) * d[2:])
                np.testing.assert_array_equal(np.asarray(ca.densify(got_j)), np.diag(2.0 * p * d[2:]))
            asked += 1
    assert counted.calls == asked
