"""Tests of bench.py: layout, units, drops and errors, N_i,net − N_e, round trips, MDF4.

Reference for the experimental loss: with p(θ) = p0 + p1·sin θ (θ from the cylinder's own firing TDC,
zero pin offset) the cycle work is ∮ p dV = p1·A·∫₀^{4π} sin θ·x'(θ) dθ = p1·A·2πr = π·p1·V_s, because
x' = r sin θ + (r²/l) sin θ cos θ/√(1 − (r/l)² sin²θ) and the second term integrates to zero against
sin θ over whole periods (it is f(sin θ)·cos θ). So imep = π·p1 exactly, independent of the rod length,
and N_i,net = Σ_k π p1_k V_s ω/(4π) for a 4-stroke. This closed form does not use the code under test.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import bench as bench_mod
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine.kinematics import Geometry
from mechloss_casadi.errors import DataError

GEOM = Geometry.from_table({})                    # reference engine: 75 × 88 mm, 4 cylinders, 1-3-4-2
GRID = CycleGrid(n_samples=144, strokes=4)
P0 = 20e5                              # Pa, mean level of the synthetic trace
P1 = (3.0e5, 3.2e5, 2.9e5, 3.1e5)      # Pa, per cylinder: imep_k = π p1_k ≈ 9.1-10.1 bar


def _points(n: int = 3) -> pd.DataFrame:
    return pd.DataFrame({
        "point_id": [f"p{i + 1}" for i in range(n)],
        "speed_rpm": np.linspace(1500.0, 3000.0, n),
        "torque_Nm": np.linspace(100.0, 110.0, n),
        "fuel_kg_per_h": np.linspace(5.0, 12.0, n),
        "T_oil_degC": 95.0,
        "T_coolant_degC": 85.0,
        "p_rail_bar": np.linspace(600.0, 1200.0, n),
        "p_oil_bar": 3.0,
        "coolant_flow_lpm": 60.0,
        "blowby_lpm": 20.0,
    })


def _traces(ids, reference: str = "cylinder", unit: str = "bar", cycles: int = 2, step_deg: float = 1.0,
            cycle_column: bool = True, offset: float = 0.0) -> pd.DataFrame:
    """Long traces: p = P0 + p1 sin θ_own − offset on a 1° grid, ``cycles`` identical cycles per cylinder.

    Without a cycle column the angles run on over the cycles (0 … 1439 °CA).
    """
    theta_deg = np.arange(0.0, 720.0, step_deg)
    firing = np.degrees(GRID.firing_angles(GEOM.firing_order))
    rows = []
    for pid in ids:
        for k in range(GEOM.cylinders):
            own = np.radians(theta_deg if reference == "cylinder" else theta_deg - firing[k])
            p = P0 + P1[k] * np.sin(own) - offset
            for c in range(cycles):
                angle = theta_deg + (0.0 if cycle_column else 720.0 * c)
                rows.append(pd.DataFrame({"point_id": pid, "cylinder": k + 1, "cycle": c + 1,
                                          "crank_angle_degCA": angle,
                                          f"p_cyl_{unit}": p / {"bar": 1e5, "kPa": 1e3}[unit]}))
    frame = pd.concat(rows, ignore_index=True)
    return frame if cycle_column else frame.drop(columns="cycle")


def _closed_form_loss(points: pd.DataFrame) -> np.ndarray:
    omega = points["speed_rpm"].to_numpy() * 2 * math.pi / 60
    n_i = sum(math.pi * p1 for p1 in P1) * GEOM.swept_volume * omega / (4 * math.pi)
    return n_i - omega * points["torque_Nm"].to_numpy()


def _load(points=None, traces=None, **kw):
    points = _points() if points is None else points
    traces = _traces(points["point_id"]) if traces is None else traces
    return bench_mod.bench_from_frames(points, traces, GEOM, GRID, **kw)


# ------------------------------------------------------------------------------------ experimental loss
def test_experimental_loss_equals_closed_form():
    points = _points()
    bench, meta = _load(points)
    np.testing.assert_allclose(bench.imep(), np.tile(np.pi * np.array(P1), (3, 1)), rtol=1e-6)
    # rtol: spectral rectangle rule on a 2.5° grid; the closed form is exact
    np.testing.assert_allclose(bench.experimental_loss_power(), _closed_form_loss(points), rtol=1e-6)
    assert meta["dropped"] == [] and meta["n_points_kept"] == 3
    loss = bench.experimental_loss_power()
    assert loss.min() > 1e3 and loss.max() < 2e4   # W: a plausible 1.6 l diesel at 1500-3000 rpm


def test_traces_are_stored_in_engine_frame():
    bench, _ = _load()
    theta = GRID.alpha
    for k, phi in enumerate(GRID.firing_angles(GEOM.firing_order)):
        np.testing.assert_allclose(bench.traces[0, :, k], P0 + P1[k] * np.sin(theta - phi), rtol=1e-9)


def test_engine_angle_reference_gives_same_data():
    points = _points()
    a, _ = _load(points)
    traces = _traces(points["point_id"], reference="engine", cycle_column=False)
    b, meta = _load(points, traces, angle_reference="engine")
    assert meta["angle_reference"] == "engine"
    np.testing.assert_allclose(b.traces, a.traces, rtol=1e-9)


def test_pegging_to_boost_and_tdc_offset():
    # a relative transducer: the signal is p − 19 bar; pegging to p_boost at intake BDC (own 540°, where
    # sin θ_own has zero mean over the symmetric window) restores p = p_boost + p1 sin θ_own
    points = _points().assign(p_boost_bar=[3.5, 4.0, 4.5])     # high, so that p_boost − p1 stays > 0
    bench, meta = _load(points, _traces(points["point_id"], offset=19e5),
                        trace_options={"peg_pressure": "p_boost"})
    own = bench_mod.own_frame(GEOM, GRID, bench.traces)
    k540 = 540 // 5                                            # grid step 5°
    np.testing.assert_allclose(own[:, k540, :], np.tile([[3.5e5], [4.0e5], [4.5e5]], (1, 4)), rtol=1e-9)
    np.testing.assert_allclose(bench.experimental_loss_power(), _closed_form_loss(points), rtol=1e-6)
    assert meta["traces"]["p2"][0]["mean_peg_correction_Pa"] == pytest.approx(4.0e5 - 1e5)
    # TDC recorded 10° late in every cylinder: the resampled trace is the true one
    shifted = _traces(points["point_id"]).assign(crank_angle_degCA=lambda f: f["crank_angle_degCA"] + 10.0)
    late, _ = _load(points, shifted, trace_options={"tdc_offset_deg": 10.0})
    reference, _ = _load(points)
    np.testing.assert_allclose(late.traces, reference.traces, rtol=1e-9)
    with pytest.raises(DataError, match="set by the bench layout"):
        _load(points, trace_options={"n_samples": 10})


def test_loss_sigma_matches_finite_difference_of_reloaded_data():
    points = _points()
    bench, _ = _load(points)
    h = 1.0                                                   # rpm; loss is linear in speed and torque
    up = points.assign(speed_rpm=points["speed_rpm"] + h)
    d_speed = (_load(up)[0].experimental_loss_power() - bench.experimental_loss_power()) / h
    d_torque = -bench.omega                                   # ∂(N_i − ω M)/∂M, exact
    expected = np.sqrt((d_speed * 2.0) ** 2 + (d_torque * 0.5) ** 2
                       + (0.003 * bench.indicated_power()) ** 2)   # [T18] Table 2 defaults
    np.testing.assert_allclose(bench.experimental_loss_sigma(), expected, rtol=1e-6)


# ---------------------------------------------------------------------------------------------- units
def test_units_from_column_names():
    points = _points()
    alt = points.rename(columns={"speed_rpm": "speed_rad_per_s", "fuel_kg_per_h": "fuel_g_per_s",
                                 "T_oil_degC": "T_oil_K", "p_rail_bar": "p_rail_MPa"})
    alt["speed_rad_per_s"] = points["speed_rpm"] * math.pi / 30
    alt["fuel_g_per_s"] = points["fuel_kg_per_h"] / 3.6
    alt["T_oil_K"] = points["T_oil_degC"] + 273.15
    alt["p_rail_MPa"] = points["p_rail_bar"] / 10
    a, meta = _load(points)
    b, _ = _load(alt, _traces(points["point_id"], unit="kPa"))
    for col in ("speed", "fuel", "T_oil", "p_rail"):
        np.testing.assert_allclose(b.points[col], a.points[col], rtol=1e-12)
    np.testing.assert_allclose(a.points["speed"], points["speed_rpm"] * 2 * math.pi / 60)
    np.testing.assert_allclose(a.points["fuel"], points["fuel_kg_per_h"] / 3600)
    np.testing.assert_allclose(a.points["T_oil"], 368.15)
    np.testing.assert_allclose(a.points["coolant_flow"], 1e-3)          # 60 l/min = 1 l/s
    np.testing.assert_allclose(b.traces, a.traces, rtol=1e-12)
    assert meta["units"]["speed_rpm"] == "rpm" and meta["units"]["fuel_kg_per_h"] == "kg_per_h"


@pytest.mark.parametrize(("column", "needle"), [("speed", "'speed'"), ("torque_ftlb", "'torque_ftlb'"),
                                                  ("speed_bar", "not a unit of speed")])
def test_bad_column_names_raise(column, needle):
    points = _points().rename(columns={"speed_rpm": column})
    with pytest.raises(DataError, match=needle):
        _load(points)


@pytest.mark.parametrize(("change", "needle"), [
    (lambda p: p.drop(columns="T_oil_degC"), r"missing required column\(s\) \['T_oil_degC'\]"),
    (lambda p: p.assign(point_id=["a", "a", "b"]), "duplicate point_id"),
    (lambda p: p.assign(torque_Nm=["100", "1O5", "110"]), r"point 'p2', column 'torque_Nm': '1O5'"),
    (lambda p: p.assign(speed_rpm=[1500.0, -2000.0, 3000.0]), r"point 'p2', column 'speed_rpm' = -2000: crank"),
    (lambda p: p.assign(fuel_g_per_s=1.0), "channel 'fuel' given twice"),
])
def test_bad_points_raise(change, needle):
    with pytest.raises(DataError, match=needle):
        _load(change(_points()), _traces(["p1", "p2", "p3"]))


def test_bad_trace_columns_raise():
    traces = _traces(["p1", "p2", "p3"]).rename(columns={"p_cyl_bar": "p_cyl_degC"})
    with pytest.raises(DataError, match="not a pressure unit"):
        _load(traces=traces)
    traces = _traces(["p1", "p2", "p3"]).assign(cylinder=7)
    with pytest.raises(DataError, match=r"cylinder number\(s\) \[7\]"):
        _load(traces=traces)


# ----------------------------------------------------------------------------------- drops and strict
def _drop_case(case: str):
    points, traces = _points(), _traces(["p1", "p2", "p3"])
    if case == "nan":
        points.loc[1, "T_oil_degC"] = np.nan
    elif case == "no_traces":
        traces = traces[traces["point_id"] != "p2"]
    elif case == "missing_cylinder":
        traces = traces[~((traces["point_id"] == "p2") & (traces["cylinder"] == 3))]
    elif case == "torque":
        points.loc[1, "torque_Nm"] = 200.0          # indicated torque is ≈ 124 N·m
    return points, traces


@pytest.mark.parametrize(("case", "column", "reason"), [
    ("nan", "T_oil_degC", "NaN"), ("no_traces", "p_cyl", "no pressure traces"),
    ("missing_cylinder", "p_cyl", r"cylinder\(s\) \[3\]"), ("torque", "torque", "not below the indicated"),
])
def test_bad_point_is_dropped_with_reason_or_raises_in_strict_mode(case, column, reason):
    points, traces = _drop_case(case)
    bench, meta = _load(points, traces)
    assert bench.point_ids == ["p1", "p3"]
    (drop,) = meta["dropped"]
    assert drop["point_id"] == "p2" and drop["column"] == column
    assert re.search(reason, drop["reason"])
    np.testing.assert_allclose(bench.experimental_loss_power(), _closed_form_loss(points.iloc[[0, 2]]),
                               rtol=1e-6)
    with pytest.raises(DataError, match=rf"point 'p2', column '{column}'.*{reason}"):
        _load(points, traces, strict=True)


def test_corrupt_trace_is_dropped_and_stray_traces_listed():
    traces = _traces(["p1", "p2", "p3", "p9"])
    traces.loc[(traces["point_id"] == "p3") & (traces["cylinder"] == 2) & (traces.index % 97 == 0),
               "p_cyl_bar"] = np.nan
    bench, meta = _load(traces=traces)
    assert bench.point_ids == ["p1", "p2"] and meta["traces_without_point"] == ["p9"]
    (drop,) = meta["dropped"]
    assert drop["point_id"] == "p3" and "cylinder 2: trace cannot be processed" in drop["reason"]


def test_all_points_dropped_raises():
    points = _points().assign(torque_Nm=500.0)
    with pytest.raises(DataError, match="no operating point with positive"):
        _load(points)


def test_validate_for_calibration():
    bench, _ = _load()
    assert bench_mod.validate_for_calibration(bench, 2) == {"n_points": 3, "n_constants": 2, "dof": 1}
    with pytest.raises(DataError, match=r"needs at least 4 operating points; the bench data has 3"):
        bench_mod.validate_for_calibration(bench, 3)
    with pytest.raises(DataError, match="n_constants"):
        bench_mod.validate_for_calibration(bench, 0)
    # stated uncertainties: as many points as constants (no residual degree of freedom) are enough
    assert bench_mod.validate_for_calibration(bench, 3, min_dof=0) == {"n_points": 3, "n_constants": 3, "dof": 0}
    with pytest.raises(DataError, match=r"calibration of 4 constants needs at least 4 operating points"):
        bench_mod.validate_for_calibration(bench, 4, min_dof=0)
    twice = bench_mod.BenchData(pd.concat([bench.points.iloc[:1]] * 2).assign(point_id=["a", "b"]),
                                np.concatenate([bench.traces[:1]] * 2), GEOM, GRID)
    assert bench_mod.distinct_points(twice) == 1
    with pytest.raises(DataError, match=r"only 1 distinct operating point\(s\) \(equal values in every channel: "
                                        r"\['a', 'b'\]\); copies add no information"):
        bench_mod.validate_for_calibration(twice, 1, min_dof=0)     # copies never count, whatever the fit


def test_benchdata_checks_shapes_and_values():
    bench, _ = _load()
    with pytest.raises(DataError, match=r"traces: shape \(3, 144, 3\)"):
        bench_mod.BenchData(bench.points, bench.traces[:, :, :3], GEOM, GRID)
    with pytest.raises(DataError, match="non-finite"):
        bench_mod.BenchData(bench.points, np.where(bench.traces > P0, np.nan, bench.traces), GEOM, GRID)
    assert not bench.traces.flags.writeable


# -------------------------------------------------------------------------------------------- files
METADATA = """
[engine]
name = "DV6-type 1.6 l diesel"
[source]
provenance = "synthetic test data"
[uncertainty]
torque_Nm = 1.0
fuel_pct = 0.5
T_oil_degC = 0.5
"""


@pytest.mark.parametrize("layout", ["long", "per_point"])
def test_write_load_round_trip(tmp_path, layout):
    points = _points()
    points["comment"] = ["a", "b", "c"]
    bench, _ = _load(points, uncertainty={"torque_Nm": 1.0})
    files = bench_mod.write_bench(tmp_path, bench, metadata={"engine": {"name": "ref"}}, layout=layout)
    assert all(f.exists() for f in files)
    again, meta = bench_mod.load_bench(tmp_path, GEOM, GRID)
    pd.testing.assert_frame_equal(again.points, bench.points, check_exact=False, rtol=1e-11)
    np.testing.assert_allclose(again.traces, bench.traces, rtol=1e-11)
    assert again.uncertainty["torque"].value == pytest.approx(1.0)
    assert meta["engine"] == {"name": "ref"} and str(tmp_path / "points.csv") in meta["source_files"]
    assert meta["units"]["fuel_kg_per_h"] == "kg_per_h"


def test_write_bench_errors(tmp_path):
    bench, _ = _load(_points().assign(point_id=["a/b", "c", "d"]))
    with pytest.raises(DataError, match=r"\['a/b'\]: cannot be file names"):
        bench_mod.write_bench(tmp_path, bench, layout="per_point")
    with pytest.raises(DataError, match="not a unit of speed"):
        bench_mod.write_bench(tmp_path, bench, units={"speed": "bar"})
    assert not (tmp_path / "points.csv").exists()


def test_load_bench_reads_metadata_toml(tmp_path):
    points = _points()
    points.to_csv(tmp_path / "points.csv", index=False)
    _traces(points["point_id"]).to_csv(tmp_path / "traces.csv", index=False)
    (tmp_path / "metadata.toml").write_text(METADATA)
    bench, meta = bench_mod.load_bench(tmp_path, GEOM, GRID)
    assert meta["engine"]["name"].startswith("DV6") and meta["source"]["provenance"]
    np.testing.assert_allclose(bench.sigma("torque"), 1.0)
    np.testing.assert_allclose(bench.sigma("fuel"), 0.005 * bench.points["fuel"])
    np.testing.assert_allclose(bench.sigma("T_oil"), 0.5)          # a difference: no 273.15 offset
    np.testing.assert_allclose(bench.sigma("speed"), 2 * math.pi / 30)   # default 2 rpm, [T18] Table 2
    # trace recording options from [traces]: TDC 10° late, relative transducer pegged to p_boost
    points.assign(p_boost_bar=[3.5, 4.0, 4.5]).to_csv(tmp_path / "points.csv", index=False)
    _traces(points["point_id"], offset=19e5).assign(
        crank_angle_degCA=lambda f: f["crank_angle_degCA"] + 10.0).to_csv(tmp_path / "traces.csv", index=False)
    (tmp_path / "metadata.toml").write_text('[traces]\ntdc_offset_deg = 10.0\npeg_to = "p_boost"\n')
    pegged, _ = bench_mod.load_bench(tmp_path, GEOM, GRID)
    np.testing.assert_allclose(pegged.experimental_loss_power(), _closed_form_loss(points), rtol=1e-6)
    np.testing.assert_allclose(pegged.traces[:, 0, 0], [3.5e5, 4.0e5, 4.5e5], rtol=1e-9)   # p_boost + p1 sin 0
    (tmp_path / "metadata.toml").write_text("[uncertainty]\nspeed_bar = 1.0\n")
    with pytest.raises(DataError, match=r"'speed_bar'.*not a unit of speed"):
        bench_mod.load_bench(tmp_path, GEOM, GRID)
    (tmp_path / "metadata.toml").write_text("[uncertainties]\n")
    with pytest.raises(DataError, match=r"unknown table\(s\) \['uncertainties'\]"):
        bench_mod.load_bench(tmp_path, GEOM, GRID)


def test_load_bench_file_errors(tmp_path):
    with pytest.raises(DataError, match=r"no points\.csv"):
        bench_mod.load_bench(tmp_path, GEOM, GRID)
    _points().to_csv(tmp_path / "points.csv", index=False)
    with pytest.raises(DataError, match=r"no traces\.csv and no traces/"):
        bench_mod.load_bench(tmp_path, GEOM, GRID)
    _traces(["p1", "p2", "p3"]).to_csv(tmp_path / "traces.csv", index=False)
    (tmp_path / "traces").mkdir()
    with pytest.raises(DataError, match=r"both traces\.csv and traces/"):
        bench_mod.load_bench(tmp_path, GEOM, GRID)


# ---------------------------------------------------------------------------------------------- MDF4
def test_load_mdf_without_asammdf_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(__import__("sys").modules, "asammdf", None)
    with pytest.raises(ImportError, match=r"pip install \"\.\[mdf\]\""):
        bench_mod.load_mdf(tmp_path / "x.mf4", {"EngSpd": "speed_rpm"})


def test_mdf_round_trip(tmp_path):
    asammdf = pytest.importorskip("asammdf")
    t = np.arange(0.0, 30.0, 0.01)                       # 100 Hz, three 8 s points with 2 s transitions
    marker = np.select([(t >= 1) & (t < 9), (t >= 11) & (t < 19), (t >= 21) & (t < 29)], [1, 2, 3], 0)
    rng = np.random.default_rng(0)
    level = {0: 1000.0, 1: 1500.0, 2: 2250.0, 3: 3000.0}
    speed = np.vectorize(level.get)(marker) + rng.normal(0.0, 2.0, t.size)
    t_slow = np.arange(0.0, 30.0, 0.1)                   # 10 Hz torque channel: different raster
    torque = 100.0 + 5.0 * np.sin(2 * np.pi * t_slow)    # ripple, zero mean over whole seconds
    fast = [asammdf.Signal(marker.astype(np.int32), t, name="PointNo", unit=""),
            asammdf.Signal(speed, t, name="EngSpd", unit="rpm")]
    with asammdf.MDF(version="4.10") as mdf:
        mdf.append(fast)                                 # one channel group per raster
        mdf.append([asammdf.Signal(torque, t_slow, name="Trq", unit="Nm")])
        mdf.save(tmp_path / "steady.mf4", overwrite=True)
    points, meta = bench_mod.load_mdf(tmp_path / "steady.mf4", {"EngSpd": "speed_rpm", "Trq": "torque_Nm"},
                              point_channel="PointNo")
    assert points["point_id"].tolist() == ["1", "2", "3"]
    # tolerance: mean of 800 samples of N(0, 2 rpm) noise → standard error 0.07 rpm
    np.testing.assert_allclose(points["speed_rpm"], [1500.0, 2250.0, 3000.0], atol=0.3)
    # tolerance: a boundary sample more or less shifts the mean of 80 ripple samples by <= 5/80 N·m
    np.testing.assert_allclose(points["torque_Nm"], 100.0, atol=0.07)
    assert meta["samples"]["speed_rpm"] == {"1": 800, "2": 800, "3": 800}
    assert all(abs(n - 80) <= 1 for n in meta["samples"]["torque_Nm"].values())
    assert meta["channels"]["EngSpd"] == {"column": "speed_rpm", "unit": "rpm"}
    np.testing.assert_allclose(meta["std"]["speed_rpm"], 2.0, rtol=0.15)
    windows, _ = bench_mod.load_mdf(tmp_path / "steady.mf4", {"EngSpd": "speed_rpm"}, point_channel=None,
                            segments=[("low", 2.0, 8.0), ("high", 22.0, 28.0)])
    np.testing.assert_allclose(windows["speed_rpm"], [1500.0, 3000.0], atol=0.3)
    with pytest.raises(DataError, match=r"channel\(s\) \['Lambda'\] not in the file"):
        bench_mod.load_mdf(tmp_path / "steady.mf4", {"Lambda": "lambda_1"}, point_channel="PointNo")
    with pytest.raises(DataError, match="'speed'"):
        bench_mod.load_mdf(tmp_path / "steady.mf4", {"EngSpd": "speed"}, point_channel="PointNo")
    with pytest.raises(DataError, match=r"'EngSpd' has unit 'rpm' but is mapped to 'speed_rad_per_s'"):
        bench_mod.load_mdf(tmp_path / "steady.mf4", {"EngSpd": "speed_rad_per_s"}, point_channel="PointNo")
    loose, _ = bench_mod.load_mdf(tmp_path / "steady.mf4", {"EngSpd": "speed_rad_per_s"},
                                  point_channel="PointNo", check_units=False)
    assert list(loose.columns) == ["point_id", "speed_rad_per_s"]
