"""Calibration of any parameter set: noise-free recovery on virtual data with known truth, identifiability
report on a known confounded combination (coolant pump k1·k2³/η)."""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi import parameters as prm
from mechloss_casadi.calibration import BoundWarning, IdentifiabilityWarning
from mechloss_casadi.identification import Observations, fit_parameters
from mechloss_casadi.model import COMPONENTS
from mechloss_casadi.points import reference_map
from mechloss_casadi.units import to_si

OPT = ModelOptions(n_samples=180)
SPEC = load_engine("tormos2018")
TRUTH = {"calibration.k_bear": 1.3, "piston.top.tangential_force_N": 18.0, "bearings.rod_clearance_ratio_1": 0.0015,
         "coolant_pump.efficiency_1": 0.55}
IDS = ["n1000_l25", "n1000_l100", "n2500_l50", "n4000_l25", "n4000_l100", "n3000_l75"]


@pytest.fixture(scope="module")
def virtual():
    """Component-resolved virtual bench (strip-down-like channels) from an engine with known edits."""
    truth = prm.edited_spec(SPEC, TRUTH)
    points = reference_map(SPEC)
    points = points[points["point_id"].isin(IDS)].reset_index(drop=True)
    model = EngineLossModel(truth, OPT)
    traces = model.complete_traces(points, None)
    traces = {k: traces[k] for k in ("p_cyl", "p_v2", "p_v3")}
    return points, traces, model.evaluate(points, traces)


def _channels(table, names, rel=0.01):
    return {c: (table[c].to_numpy(), rel * table[c].to_numpy()) for c in names}


def test_noise_free_recovery_of_factors_and_physical_parameters(virtual):
    points, traces, table = virtual
    data = Observations(points, traces, _channels(table, ("N_total", "piston", "bearings", "coolant_pump")))
    fit = fit_parameters(SPEC, list(TRUTH), data)
    got = fit.table().set_index("key")["value"]
    for key, value in TRUTH.items():
        assert got[key] == pytest.approx(value, rel=1e-6), key
    assert not fit.refused and not fit.collinear
    # the fitted engine carries the values and reads back like a file
    again = prm.edited_spec(fit.spec, {})
    assert again.piston.top.tangential_force == pytest.approx(18.0, rel=1e-6)
    assert again.calibration.k_bear == pytest.approx(1.3, rel=1e-6)
    assert "piston.top.tangential_force_N = 18" in fit.to_toml()


def test_coolant_constants_enter_only_as_k1_k2_cubed_over_eta(virtual):
    points, traces, table = virtual
    data = Observations(points, traces, _channels(table, ("N_total",)))
    with pytest.warns(IdentifiabilityWarning):
        fit = fit_parameters(SPEC, ["coolant_pump.circuit_dp_bar", "coolant_pump.efficiency_1",
                                    "calibration.k_bear"], data)
    pair = {fit.collinear[0][0], fit.collinear[0][1]}
    assert pair == {"coolant_pump.circuit_dp_bar", "coolant_pump.efficiency_1"}
    assert fit.collinear[0][2] == pytest.approx(1.0, abs=1e-9)
    assert {"coolant_pump.circuit_dp_bar", "coolant_pump.efficiency_1"} <= set(fit.refused)
    table = fit.table().set_index("key")
    assert np.isnan(table.loc["coolant_pump.efficiency_1", "ci95_low"])
    assert "collinear: 1.000" in fit.report()


def test_component_resolved_virtual_bench_through_the_cli(tmp_path, capsys):
    """Virtual bench (mode a, no noise) with component channels → bench files → `mechloss calibrate --free`
    recovers the true factors from the component channels (the seal friction is in the total only)."""
    from mechloss_casadi.bench import write_bench
    from mechloss_casadi.cli import main
    from mechloss_casadi.virtual_bench import FILE_UNITS, TRUE_FACTORS, Noise, measure, model_truth

    model = EngineLossModel(SPEC, OPT)
    points = reference_map(SPEC)
    points = points[points["point_id"].isin(IDS)].reset_index(drop=True)
    truth = model_truth(model, points)
    bench = measure(truth, model, Noise.off(), components=True)
    write_bench(tmp_path / "bench", bench, units=FILE_UNITS)
    header = (tmp_path / "bench" / "points.csv").read_text().splitlines()[0]
    assert "N_bearings_W" in header and "sigma_N_bearings_W" in header
    out = tmp_path / "fit"
    assert main(["calibrate", str(tmp_path / "bench"), "--free", "calibration.k_bear,calibration.k_valv",
                 "--channels", "components", "--samples", "180", "--no-profile", "--out", str(out)]) == 0
    table = pd.read_csv(out / "parameters.csv").set_index("key")
    assert table.loc["calibration.k_bear", "value"] == pytest.approx(TRUE_FACTORS.k_bear, rel=1e-6)
    assert table.loc["calibration.k_valv", "value"] == pytest.approx(TRUE_FACTORS.k_valv, rel=1e-6)
    fitted = load_engine(out / "engine_fitted.toml")
    assert fitted.calibration.k_bear == pytest.approx(TRUE_FACTORS.k_bear, rel=1e-6)
    assert "Identifiability" in capsys.readouterr().out


def test_component_channel_without_its_sigma_is_refused(tmp_path):
    from mechloss_casadi.bench import load_bench, write_bench
    from mechloss_casadi.cycle import CycleGrid
    from mechloss_casadi.errors import DataError
    from mechloss_casadi.identification import bench_observations
    from mechloss_casadi.virtual_bench import FILE_UNITS, Noise, measure, model_truth

    model = EngineLossModel(SPEC, OPT)
    points = reference_map(SPEC).iloc[:3]
    bench = measure(model_truth(model, points), model, Noise.off(), components=True)
    write_bench(tmp_path, bench, units=FILE_UNITS)
    frame = pd.read_csv(tmp_path / "points.csv").drop(columns=["sigma_N_piston_W"])
    frame.to_csv(tmp_path / "points.csv", index=False)
    loaded, _ = load_bench(tmp_path, SPEC.geometry, CycleGrid(180, 4))
    with pytest.raises(DataError, match="sigma_N_piston"):
        bench_observations(loaded, model)


def test_profile_interval_equals_the_exact_interval_of_a_linear_parameter(virtual):
    """k_bear enters linearly: the cost is quadratic in it, so its profile-likelihood interval is exactly
    θ̂ ± t·se (F(1, ν) = t²_ν) — an independent route (re-evaluations of the model) to the same numbers."""
    from mechloss_casadi.identification import profile_interval

    points, traces, table = virtual
    rng = np.random.default_rng(7)
    y = table["bearings"].to_numpy()
    data = Observations(points, traces, {"bearings": (y * (1 + 0.02 * rng.standard_normal(len(y))), 0.02 * y)})
    fit = fit_parameters(SPEC, ["calibration.k_bear"], data)
    key, lo, hi = profile_interval(SPEC, fit, data)
    assert key == "calibration.k_bear"
    se = fit.fit.std_error[0]
    assert lo == pytest.approx(fit.fit.ci95[0, 0], abs=1e-3 * se)
    assert hi == pytest.approx(fit.fit.ci95[0, 1], abs=1e-3 * se)


def test_total_loss_data_cannot_split_the_friction_and_say_so():
    """Shipped virtual bench a (true k_valv = 0.9, k_bear = 1.3): on the total loss alone the fit puts
    k_valv at its bound and k_bear far off; the report names k1_pis/k_valv as the most collinear pair and
    refuses k_valv's interval instead of printing one that leaves the allowed range."""
    from mechloss_casadi.bench import load_bench
    from mechloss_casadi.cycle import CycleGrid
    from mechloss_casadi.identification import bench_observations

    path = Path(__file__).parent.parent / "mechloss_casadi" / "data" / "bench" / "virtual_model_a"
    bench, _ = load_bench(path, SPEC.geometry, CycleGrid(180, 4))
    data = bench_observations(bench, EngineLossModel(SPEC, OPT), "total")
    with pytest.warns(BoundWarning, match="k_valv"):
        fit = fit_parameters(SPEC, ["calibration.k1_pis", "calibration.k2_pis_per_rpm", "calibration.k_bear",
                                    "calibration.k_valv"], data)
    assert "calibration.k_valv" in fit.refused and "leaves the allowed range" in fit.refused["calibration.k_valv"]
    assert set(fit.most_collinear[:2]) == {"calibration.k1_pis", "calibration.k_valv"}
    assert abs(fit.table().set_index("key").loc["calibration.k_bear", "value"] - 1.3) > 0.5


# --------------------------------------------------------------------- coverage over many noise draws
#: the true Eq-65 factors of the coverage benches (virtual bench a's constants)
COVER_TRUTH = {"calibration.k1_pis": 0.8, "calibration.k2_pis_per_rpm": 1e-4, "calibration.k_bear": 1.3,
               "calibration.k_valv": 0.9}
#: noise draws of the coverage study (the tolerance on the count is binomial, see the test)
COVER_SEEDS = 120


@pytest.fixture(scope="module")
def coverage_bench():
    """Virtual engine with known factors on the 28-point map, 180 samples; inter-ring pressures as fixed
    fractions of p_cyl (the labyrinth is not what is tested); the model inputs are exact, the readings carry
    the bench-side errors of [T18 Table 2] (torque 0.5 N·m, pressure gain 0.3 %, pegging, white noise,
    0.01 bar resolution) and 2 % component channels."""
    from mechloss_casadi import virtual_bench as vb

    true = prm.edited_spec(SPEC, COVER_TRUTH)
    model = EngineLossModel(true, OPT)
    points = reference_map(SPEC)
    p = model.traces(points)["p_cyl"]
    inter = {"p_v2": 1e5 + 0.3 * (p - 1e5), "p_v3": 1e5 + 0.05 * (p - 1e5)}
    truth = vb.model_truth(model, points, factors=true.calibration, seal_torque_per_speed=0.0, interring=inter)
    noise = dataclasses.replace(vb.Noise(), speed_rpm=0.0, fuel_relative=0.0, temperature_K=0.0,
                                p_rail_relative=0.0, coolant_flow_relative=0.0)

    def draw(seed: int, channels) -> dict:
        bench = vb.measure(truth, model, noise, seed=seed, components=True)
        out = {"N_total": (bench.experimental_loss_power(), bench.experimental_loss_sigma())}
        out.update({c: (bench.points[f"N_{c}"].to_numpy(), bench.points[f"sigma_N_{c}"].to_numpy())
                    for c in channels if c != "N_total"})
        return {c: out[c] for c in channels}

    return true, truth, {k: truth.traces[k] for k in ("p_cyl", "p_v2", "p_v3")}, draw


@pytest.mark.filterwarnings("ignore::mechloss_casadi.calibration.CalibrationWarning")
@pytest.mark.parametrize(("free", "channels"), [
    (("calibration.k1_pis", "calibration.k_bear"), ("N_total",)),                       # what total data carry
    (tuple(COVER_TRUTH), ("N_total", "piston", "bearings", "valvetrain")),              # component-resolved
])
def test_95_percent_intervals_cover_the_truth_at_the_nominal_rate(coverage_bench, free, channels):
    """The model is built once and its NLP re-solved for each draw (`ParameterProblem`, the NLP of
    `mechloss calibrate --free`); keys not free are held at the truth. Exact data first: recovery to 1e-6
    from a start 30 % off. Then, over COVER_SEEDS draws, each key's count K of 95 % intervals that cover the
    truth must lie in the central 99.9 % of Binomial(COVER_SEEDS, 0.95) (105..120 of 120), and the mean
    coverage must stay below 0.99 (intervals twice too wide would cover ~99.99 %)."""
    from scipy import stats

    from mechloss_casadi.identification import ParameterProblem

    true, truth, traces, draw = coverage_bench
    problem = ParameterProblem(true, free, truth.points, traces, channels)
    theta = np.array([COVER_TRUTH[k] * (to_si(1.0, "per_rpm") if k.endswith("_per_rpm") else 1.0) for k in free])
    sigma = draw(0, channels)
    exact = {c: (truth.loss if c == "N_total" else truth.components[:, COMPONENTS.index(c)], sigma[c][1])
             for c in channels}
    start = {k: 1.3 * v for k, v in zip(free, theta, strict=True)}
    np.testing.assert_allclose(problem.fit(exact, start=start).fit.values, theta, rtol=1e-6)
    covered = np.zeros(len(free), int)
    for seed in range(COVER_SEEDS):
        fit = problem.fit(draw(1000 + seed, channels))
        assert not fit.refused, fit.report()
        lo, hi = fit.fit.ci95.T
        covered += (lo <= theta) & (theta <= hi)
    low, high = stats.binom.ppf([0.0005, 0.9995], COVER_SEEDS, 0.95)
    print(dict(zip(free, covered / COVER_SEEDS, strict=True)))
    assert np.all((covered >= low) & (covered <= high)), dict(zip(free, covered, strict=True))
    assert covered.mean() / COVER_SEEDS < 0.99


def test_report_flags_the_coolant_product_k1_k2_cubed_over_eta(virtual):
    """N_cool = Δp·V̇/η = k1·(k2·n)³/η ([T18 Eqs. 49-51]): the three log-derivatives are 1, 3, −1 at every
    point, so every pair of the three columns of J_x is collinear (|cos| = 1) and no interval is given."""
    points, traces, table = virtual
    keys = ["coolant_pump.circuit_dp_bar", "coolant_pump.k2_lpm_per_rpm", "coolant_pump.efficiency_1"]
    data = Observations(points, traces, _channels(table, ("coolant_pump",)))
    with pytest.warns(IdentifiabilityWarning):
        fit = fit_parameters(SPEC, keys, data)
    pairs = {frozenset(p[:2]): p[2] for p in fit.collinear}
    assert set(pairs) == {frozenset(p) for p in [keys[:2], keys[1:], keys[::2]]}
    assert all(c == pytest.approx(1.0, abs=1e-9) for c in pairs.values())
    assert set(fit.refused) == set(keys)
    assert fit.singular_values[1] < 1e-8 * fit.singular_values[0]    # rank one: only the product is seen


def test_report_flags_k1_k2_of_the_piston_factor_at_one_speed(virtual):
    """All points at one speed: k_pis = k1 + k2·n is one number, so k1_pis and k2_pis_per_rpm act on the
    data identically (|cos| = 1); the report names the pair and refuses both intervals."""
    points, traces, table = virtual
    one = points["speed"] == points["speed"].iloc[0]
    data = Observations(points[one].reset_index(drop=True), {k: v[one.to_numpy()] for k, v in traces.items()},
                        _channels(table[one.to_numpy()].reset_index(drop=True), ("N_total", "piston")))
    with pytest.warns(IdentifiabilityWarning):
        fit = fit_parameters(SPEC, ["calibration.k1_pis", "calibration.k2_pis_per_rpm", "calibration.k_bear"], data)
    a, b, c = fit.collinear[0]
    assert {a, b} == {"calibration.k1_pis", "calibration.k2_pis_per_rpm"} and c == pytest.approx(1.0, abs=1e-9)
    assert {"calibration.k1_pis", "calibration.k2_pis_per_rpm"} <= set(fit.refused)
    assert "calibration.k1_pis and calibration.k2_pis_per_rpm are collinear: 1.000" in fit.report()


@pytest.mark.filterwarnings("ignore::mechloss_casadi.calibration.CalibrationWarning")
def test_cli_recovers_the_truth_of_an_exact_virtual_bench_total_only_and_by_component(tmp_path, capsys):
    """`mechloss virtual-bench --noise none` with known true values → `mechloss calibrate --free`: the four
    Eq-65 factors from the total loss alone, and two factors plus a ring tension from the component
    channels, to 1e-6 (each fit starts from the engine's own values, far from the truth; every value that
    differs from the engine is free)."""
    from mechloss_casadi.cli import main

    points = tmp_path / "points.csv"
    points.write_text("point_id,speed_rpm,load_pct\na,1000,25\nb,1000,100\nc,2000,50\nd,3000,75\ne,4000,25\n"
                      "f,4000,100\n", encoding="utf-8")
    ring = {"calibration.k_bear": 1.3, "calibration.k_valv": 0.9, "piston.top.tangential_force_N": 18.0}
    for name, truth, channels in (("total", COVER_TRUTH, "total"), ("ring", ring, "components")):
        sets = [w for k, v in truth.items() for w in ("--set", f"{k}={v}")]
        assert main(["virtual-bench", *sets, "--noise", "none", "--components", "--points", str(points),
                     "--samples", "96", "--out", str(tmp_path / name)]) == 0
        out = tmp_path / f"fit_{name}"
        assert main(["calibrate", str(tmp_path / name), "--free", ",".join(truth), "--channels", channels,
                     "--samples", "96", "--no-profile", "--out", str(out)]) == 0
        got = pd.read_csv(out / "parameters.csv").set_index("key")["value"]
        for key, value in truth.items():
            assert got[key] == pytest.approx(value, rel=1e-6), (name, key)
    capsys.readouterr()


def test_reference_engine_constants_are_the_component_fit_to_pnh():
    """tormos2018.toml's [calibration] recipe, redone independently: the PNH/Sandoval terms of each friction
    component (`baselines.pnh_fmep`, mapped by `virtual_bench.PNH_COMPONENTS`) against the model's powers at
    factors 1, weighted least squares with 2 % 1-sigma by numpy's lstsq (k_pis = k1 + k2·n on the piston,
    one factor each on bearings and valve train), on the 28-point map at 180 samples (the shipped fit used
    720: the constants agree to 0.1 %, k2_pis to 1.5 % of its value, a twentieth of its standard error)."""
    from mechloss_casadi import virtual_bench as vb

    truth = vb.correlation_truth(EngineLossModel(SPEC, OPT))
    w = truth.points["speed"].to_numpy()

    def wls(columns, y):
        weight = 1.0 / (0.02 * y)
        return np.linalg.lstsq(columns * weight[:, None], y * weight, rcond=None)[0]

    k1, k2 = wls(np.column_stack([truth.raw[:, 0], truth.raw[:, 0] * w]), truth.components[:, 0])
    (k_bear,), (k_valv,) = (wls(truth.raw[:, [i]], truth.components[:, i]) for i in (1, 2))
    c = SPEC.calibration
    assert (c.k1_pis, c.k_bear, c.k_valv) == pytest.approx((k1, k_bear, k_valv), rel=2e-3)
    assert c.k2_pis == pytest.approx(k2, rel=0.03)
    assert (c.k_cool, c.k_oil, c.k_f) == (1.0, 1.0, 1.0)
