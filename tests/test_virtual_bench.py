"""Tests of virtual_bench.py: truths of modes a and b, measurement noise statistics, files, shipped data.

References: mode a's loss is rebuilt here from the raw component powers and the true constants by
[T18 Eq. 65] plus c_s·ω²; mode b's friction from the PNH FMEP by P = fmep·V_d·ω/(4π) (Heywood 1988 §2.7);
the noise statistics against the stated 1-sigma values (sample standard deviation over many draws, with
the tolerance of its sampling error); the energy balance N_i,net − N_e = N_fr + N_a of [T18 Eq. 1].
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from importlib import resources

import numpy as np
import pytest

from mechloss_casadi import virtual_bench as vb
from mechloss_casadi.baselines import BaselineEngine, pnh_fmep
from mechloss_casadi.bench import load_bench
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine.pressure import boost_for_load
from mechloss_casadi.engine.spec import EngineSpec, load_engine
from mechloss_casadi.errors import DataError
from mechloss_casadi.model import EngineLossModel, ModelOptions
from mechloss_casadi.points import reference_map
from mechloss_casadi.units import to_si

#: the reference engine at every default, with its full-load curve (the defaults have none)
REFERENCE_FULL_LOAD = load_engine("tormos2018").full_load.to_table()


def simple_interring(p_cyl):
    return {"p_v2": 1e5 + 0.3 * (p_cyl - 1e5), "p_v3": 1e5 + 0.05 * (p_cyl - 1e5)}


@pytest.fixture(scope="module")
def setup():
    spec = EngineSpec.from_table({"name": "ref", "full_load": REFERENCE_FULL_LOAD})
    model = EngineLossModel(spec, ModelOptions(n_samples=180))
    points = reference_map(spec).iloc[::3].reset_index(drop=True)     # 10 points over the map
    inter = simple_interring(model.traces(points)["p_cyl"])
    return model, points, inter, vb.model_truth(model, points, interring=inter)


def test_mode_a_is_eq65_plus_seal_friction(setup):
    _, points, _, truth = setup
    w = points["speed"].to_numpy()
    k = vb.TRUE_FACTORS
    eq65 = ((k.k1_pis + k.k2_pis * w) * truth.raw[:, 0] + k.k_bear * truth.raw[:, 1]
            + k.k_valv * truth.raw[:, 2] + truth.raw[:, 3:].sum(axis=1))
    np.testing.assert_allclose(truth.loss, eq65 + vb.SEAL_TORQUE_PER_SPEED * w**2, rtol=1e-12)
    assert k.k2_pis == pytest.approx(1e-4 * 60 / (2 * math.pi))
    seal_4000 = vb.SEAL_TORQUE_PER_SPEED * to_si(4000.0, "rpm") ** 2
    assert 50 < seal_4000 < 150          # "small": ~1-2 % of N_fr + N_a at 4000 rpm


def test_mode_b_components_are_the_pnh_terms_and_the_seals_stay_in_the_total(setup):
    model, points, inter, _ = setup
    truth = vb.correlation_truth(model, points, interring=inter)
    w = points["speed"].to_numpy()
    terms = pnh_fmep(BaselineEngine.from_table({}), w, p_intake=boost_for_load(
        model.spec.full_load, w, points["load"].to_numpy()), viscosity=model.spec.lubricant.get_oil().viscosity(
        points["T_oil"].to_numpy())).terms
    to_w = BaselineEngine.from_table({}).displacement * w / (4 * math.pi)       # W per Pa of FMEP, 4-stroke
    piston = (terms["piston_skirt"] + terms["ring_tension"] + terms["ring_gas_loading"]) * to_w
    np.testing.assert_allclose(truth.components[:, 0], piston, rtol=1e-12)
    np.testing.assert_allclose(truth.loss - truth.components.sum(axis=1), terms["crankshaft_seals"] * to_w,
                               rtol=1e-9)
    np.testing.assert_array_equal(truth.components[:, 3:], truth.raw[:, 3:])   # the pumps are the model's


def test_mode_b_is_pnh_friction_plus_auxiliaries(setup):
    model, points, inter, _ = setup
    truth = vb.correlation_truth(model, points, interring=inter)
    w = points["speed"].to_numpy()
    engine = BaselineEngine.from_table({})
    boost = boost_for_load(model.spec.full_load, w, points["load"].to_numpy())
    mu = model.spec.lubricant.get_oil().viscosity(points["T_oil"].to_numpy())
    fmep = pnh_fmep(engine, w, p_intake=boost, viscosity=mu).fmep
    friction = (sum(fmep[g] for g in ("crankshaft", "reciprocating", "valvetrain"))
                * engine.displacement * w / (4 * math.pi))
    np.testing.assert_allclose(truth.loss - truth.raw[:, 3:].sum(axis=1), friction, rtol=1e-10)
    assert np.all((truth.loss > 0) & (truth.loss < truth.indicated))


def test_noise_free_bench_closes_the_energy_balance(setup):
    model, _, _, truth = setup
    bench = vb.measure(truth, model, vb.Noise.off())
    np.testing.assert_allclose(bench.experimental_loss_power(), truth.loss, rtol=1e-12)
    np.testing.assert_array_equal(bench.traces, truth.traces["p_cyl"])


def test_noise_statistics(setup):
    model, _, _, truth = setup
    noise = vb.Noise()
    draws = [vb.measure(truth, model, noise, seed=s) for s in range(40)]
    torque = np.array([b.points["torque"].to_numpy() - truth.torque for b in draws]).ravel()
    t_oil = np.array([b.points["T_oil"].to_numpy() - truth.points["T_oil"].to_numpy() for b in draws]).ravel()
    n = torque.size                                        # 400 draws: std error of a std ≈ 1/√(2n) = 3.5 %
    assert np.std(torque) == pytest.approx(noise.torque_Nm, rel=4 / math.sqrt(2 * n))
    assert np.std(t_oil) == pytest.approx(noise.temperature_K, rel=4 / math.sqrt(2 * n))
    # pressure gain: ratio of the trace's spread over the cycle (a pegging offset drops out; white noise of
    # 0.02 bar against a spread of tens of bar is negligible), one value per point
    p = truth.traces["p_cyl"]
    gain = np.array([(b.traces.std(axis=1) / p.std(axis=1)).mean(axis=1) - 1 for b in draws]).ravel()
    assert np.std(gain) == pytest.approx(noise.pressure_gain_relative, rel=4 / math.sqrt(2 * gain.size))
    step = to_si(noise.resolution_bar, "bar")
    assert np.allclose(draws[0].traces / step, np.round(draws[0].traces / step))
    assert draws[0].uncertainty["torque"].value == noise.torque_Nm
    assert draws[0].uncertainty["p_cyl"].relative


def test_written_dataset_loads_back(setup, tmp_path):
    model, _, _, truth = setup
    noise = vb.Noise()
    bench = vb.measure(truth, model, noise, seed=4)
    files = vb.write_dataset(tmp_path, truth, bench, command="python -m mechloss_casadi.virtual_bench a X",
                             seed=4, noise=noise)
    assert {f.name for f in files} == {"points.csv", "traces.csv", "metadata.toml", "README.md"}
    assert "NOT MEASURED" in (tmp_path / "README.md").read_text()
    back, meta = load_bench(tmp_path, model.spec.geometry, model.grid)
    assert not meta["dropped"] and meta["source"]["synthetic"] is True
    # written at 0.01 bar and 1e-12 relative in points.csv: the loss survives to ≪ its 1-sigma
    diff = back.experimental_loss_power() - bench.experimental_loss_power()
    assert np.all(np.abs(diff) < 1e-3 * bench.experimental_loss_sigma())


@pytest.mark.parametrize("name", ["virtual_model_a", "virtual_pnh_b"])
def test_shipped_dataset_headers(name):
    root = resources.files("mechloss_casadi").joinpath("data", "bench", name)
    meta = tomllib.loads(root.joinpath("metadata.toml").read_text("utf-8"))
    assert meta["source"]["synthetic"] is True and meta["source"]["generator"] == "mechloss_casadi.virtual_bench"
    assert re.search(r"virtual[_-]bench", meta["source"]["command"])     # the command that wrote it
    assert meta["source"]["mode"][0] == name[-1]
    assert "NOT MEASURED" in root.joinpath("README.md").read_text("utf-8")


def test_shipped_dataset_b_loads():
    """Data set (b) calibrates the reference engine: all 28 points load and give plausible losses."""
    root = resources.files("mechloss_casadi").joinpath("data", "bench", "virtual_pnh_b")
    spec = EngineSpec.from_table({"name": "ref", "full_load": REFERENCE_FULL_LOAD})
    bench, info = load_bench(root, spec.geometry, CycleGrid(n_samples=720))
    assert info["n_points_kept"] == 28 and not info["dropped"]
    loss = bench.experimental_loss_power()
    assert np.all((loss > 300) & (loss < 20e3))            # W: 0.3-20 kW for a 1.6 l diesel map


def test_bad_input(setup):
    model, points, inter, truth = setup
    with pytest.raises(DataError, match="torque_Nm"):
        vb.Noise(torque_Nm=-1.0)
    with pytest.raises(DataError, match="seal_torque_per_speed"):
        vb.model_truth(model, points, seal_torque_per_speed=-1.0, interring=inter)
    huge = dataclasses.replace(vb.Noise.off(), pegging_bar=50.0)
    with pytest.raises(DataError, match="<= 0"):
        vb.measure(truth, model, huge)


POINTS_CSV = "point_id,speed_rpm,load_pct\np1,1500,50\np2,2500,75\np3,3500,25\n"


def _virtual_bench(tmp_path, *extra, out="data"):
    from mechloss_casadi.cli import main

    (tmp_path / "points.csv").write_text(POINTS_CSV, encoding="utf-8")
    return main(["virtual-bench", "--samples", "96", "--points", str(tmp_path / "points.csv"), "--out",
                 str(tmp_path / out), *extra])


def test_cli_writes_the_true_engine_its_values_and_component_channels(tmp_path):
    """--set true values, exact readings, component channels: the energy balance [T18 Eq. 1] N_i,net − N_e of
    the written readings equals the sum of the written component powers (friction + auxiliaries), and the
    ring tension set moves the piston channel the way the ring friction scales."""
    assert _virtual_bench(tmp_path, "--set", "piston.top.tangential_force_N=25", "--set", "calibration.k_bear=1.3",
                          "--noise", "none", "--components", "--seed", "11") == 0
    assert _virtual_bench(tmp_path, "--noise", "none", "--components", out="nominal") == 0
    root = tmp_path / "data"
    meta = tomllib.loads((root / "metadata.toml").read_text("utf-8"))
    source = meta["source"]
    assert source["seed"] == 11 and source["set"] == ["piston.top.tangential_force_N=25", "calibration.k_bear=1.3"]
    assert source["true_k_bear"] == 1.3 and source["noise_torque_Nm"] == 0.0
    assert "--set piston.top.tangential_force_N=25" in source["command"]
    assert meta["uncertainty"]["torque_Nm"] == 0.5            # Table 2 stated for the exact readings
    true = load_engine(root / source["true_engine"])
    assert true.piston.top.tangential_force == 25.0 and true.calibration.k_bear == 1.3
    spec = load_engine("tormos2018")
    bench, info = load_bench(root, spec.geometry, CycleGrid(n_samples=96))
    assert not info["dropped"] and len(bench.points) == 3
    channels = [f"N_{c}" for c in ("piston", "bearings", "valvetrain", "coolant_pump", "oil_pump", "fuel_pump")]
    total = bench.points[channels].sum(axis=1).to_numpy()
    np.testing.assert_allclose(bench.experimental_loss_power(), total, rtol=1e-8)
    np.testing.assert_allclose(bench.points["sigma_N_piston"], 0.02 * bench.points["N_piston"], rtol=1e-9)
    nominal, _ = load_bench(tmp_path / "nominal", spec.geometry, CycleGrid(n_samples=96))
    ratio = bench.points["N_piston"].to_numpy() / nominal.points["N_piston"].to_numpy()
    assert np.all((ratio > 1.0) & (ratio < 1.0 + (25.0 - 15.0) / 15.0))   # top ring only: part of the piston
    np.testing.assert_allclose(bench.points["N_bearings"] / nominal.points["N_bearings"],
                               1.3 / spec.calibration.k_bear, rtol=1e-9)   # the factor scales the channel


def test_cli_noise_is_table2_and_reproducible_by_seed(tmp_path):
    assert _virtual_bench(tmp_path, "--seed", "5", out="a") == 0
    assert _virtual_bench(tmp_path, "--seed", "5", out="b") == 0
    assert _virtual_bench(tmp_path, "--seed", "6", out="c") == 0
    text = {k: (tmp_path / k / "points.csv").read_text("utf-8") for k in "abc"}
    assert text["a"] == text["b"] != text["c"]
    source = tomllib.loads((tmp_path / "a" / "metadata.toml").read_text("utf-8"))["source"]
    assert (source["noise_speed_rpm"], source["noise_torque_Nm"], source["noise_pressure_gain_relative"]) == (
        2.0, 0.5, 0.003)                                          # [T18 Table 2]: ±2 rpm, 0.5 N·m, 0.3 %


@pytest.mark.parametrize(("extra", "words"), [
    (("--set", "piston.top.bogus_N=3"), ("piston.top", "unknown key", "bogus_N")),
    (("--set", "piston.top.tangential_force_N=-5"), ("tangential_force_N = -5", "must be > 0")),
    (("--set", "calibration.k_bear=1e6"), ("k_bear", "not plausible")),
    (("--set", "piston.top.tangential_force_N"), ("KEY=VALUE",)),
    (("--set", "calibration.k_bear=1", "--set", "calibration.k_bear=2"), ("given twice",)),
    (("--points", "missing.csv"), ("missing.csv",)),
])
def test_cli_refuses_bad_settings_naming_the_key(tmp_path, capsys, extra, words):
    assert _virtual_bench(tmp_path, *extra) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not (tmp_path / "data").exists()
