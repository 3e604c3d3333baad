"""Engines beyond the reference: motoring points, engines without coolant or rail, auxiliaries in N_a."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi.components.auxiliaries import AUXILIARIES, auxiliary_power
from mechloss_casadi.errors import DataError
from mechloss_casadi.model import COMPONENTS, FRICTION, active_components
from mechloss_casadi.points import points_from_frame

OPT = ModelOptions(n_samples=180)
RPM = 2 * math.pi / 60


def fmep(res: pd.DataFrame, spec) -> np.ndarray:
    """N_fr + N_a as a mean effective pressure [Pa] (4-stroke: n/2 cycles per second)."""
    return res["N_total"].to_numpy() / (spec.geometry.displacement * res["speed"].to_numpy() / (4 * math.pi))


@pytest.fixture(scope="module")
def reference():
    spec = load_engine("tormos2018")
    return spec, EngineLossModel(spec, OPT)


def test_motoring_point_evaluates(reference):
    spec, model = reference
    frame = pd.DataFrame({"speed_rpm": [2000.0, 2000.0, 2000.0], "load_pct": [0.0, 10.0, 25.0],
                          "motoring": [True, False, False], "T_oil_degC": [90.0] * 3})
    res = model.evaluate(points_from_frame(frame, spec))
    motored, low, quarter = fmep(res, spec)
    assert res["fuel"].iloc[0] == 0.0
    # a motored trace: no combustion, the peak is the compression pressure p_boost·(V_max/V_c)^n_c
    g = spec.geometry
    p_comp = 101325.0 * ((g.swept_volume + g.clearance_volume) / g.clearance_volume) ** 1.36
    assert res["p_max"].iloc[0] == pytest.approx(p_comp, rel=0.1) and res["p_max"].iloc[1] > res["p_max"].iloc[0]
    # fuel share undefined without fuel: empty (NA), never NaN/inf, and the CSV cell is empty
    assert res["piston_fuel_share"].isna().tolist() == [True, False, False]
    assert res.to_csv(columns=["point_id", "piston_fuel_share"], index=False).splitlines()[1] == "0,"
    # motored friction is a little below the fired friction at low load (no combustion gas load on rings
    # and bearings, same oil temperature), and grows with load: 0.8 < motored/10 % load < 1 (both at 90 °C)
    assert 0.8 < motored / low < 1.0 and low < quarter
    # every loss finite; the volume-control fuel pump delivers k1·ṁ^k2 = 0 without injection [T18 Eq. 63]
    assert all(res[c].iloc[0] > 0 for c in active_components(spec) if c != "fuel_pump")
    assert res["fuel_pump"].iloc[0] == 0.0


def test_fuel_zero_is_motoring(reference):
    spec, model = reference
    frame = pd.DataFrame({"speed_rpm": [1500.0], "fuel_g_per_s": [0.0], "T_oil_degC": [80.0]})
    points = points_from_frame(frame, spec)
    assert points["load"].iloc[0] == 0.0
    res = model.evaluate(points)
    assert res["N_total"].iloc[0] > 0 and res["fuel_pump_fuel_share"].isna().all()


def test_motoring_errors(reference):
    spec, _ = reference
    with pytest.raises(DataError, match="row 0 is motoring but has fuel"):
        points_from_frame(pd.DataFrame({"speed_rpm": [2000.0], "fuel_g_per_s": [1.0], "motoring": [True]}), spec)
    with pytest.raises(DataError, match="row 1, column 'motoring': 'maybe'"):
        points_from_frame(pd.DataFrame({"speed_rpm": [2000.0] * 2, "motoring": [True, "maybe"]}), spec)
    with pytest.raises(DataError, match="row 1 is not motoring and has neither"):
        points_from_frame(pd.DataFrame({"speed_rpm": [2000.0] * 2, "motoring": [True, False]}), spec)


def test_auxiliaries_enter_n_a_and_leave_friction_alone(reference):
    spec, model = reference
    on = {"mode": "engine_driven"}
    with_aux = spec.replace(auxiliaries=spec.auxiliaries.from_table({n: on for n in AUXILIARIES}))
    points = points_from_frame(pd.DataFrame({"speed_rpm": [1500.0, 3000.0], "load_pct": [50.0, 100.0]}), spec)
    base, res = model.evaluate(points), EngineLossModel(with_aux, OPT).evaluate(points)
    w = points["speed"].to_numpy()
    expected = sum(auxiliary_power(n, w, with_aux.auxiliaries) for n in AUXILIARIES)
    np.testing.assert_allclose(res["N_a"] - base["N_a"], expected, rtol=1e-10)
    np.testing.assert_allclose(res["N_fr"], base["N_fr"], rtol=1e-14)
    for n in AUXILIARIES:
        np.testing.assert_allclose(res[n], auxiliary_power(n, w, with_aux.auxiliaries), rtol=1e-12)
        assert (base[n] == 0.0).all()
    assert active_components(with_aux) == COMPONENTS and active_components(spec) == COMPONENTS[:6]
    assert set(FRICTION) < set(active_components(spec))


# ------------------------------------------------------------------------------------------ built-in engines
@pytest.fixture(scope="module")
def single():
    spec = load_engine("lombardini15ld500")
    return spec, EngineLossModel(spec, OPT)


def test_air_cooled_ohv_single_loads_and_evaluates(single):
    spec, model = single
    g = spec.geometry
    assert g.cylinders == 1 and g.displacement == pytest.approx(505e-6, rel=2e-3)   # data sheet: 505 cm³
    assert spec.valvetrain.layout == "ohv_pushrod" and spec.coolant_pump.mode == "none"
    assert spec.fuel_pump.mode == "jerk" and spec.auxiliaries.cooling_fan.mode == "engine_driven"
    # no coolant temperature and no rail pressure needed: absent from the points, NaN in the SI table
    frame = pd.DataFrame({"speed_rpm": [2000.0, 2000.0, 3600.0], "load_pct": [0.0, 100.0, 100.0],
                          "motoring": [True, False, False], "T_oil_degC": [100.0] * 3})
    points = points_from_frame(frame, spec)
    assert points["T_coolant"].isna().all() and points["p_rail"].isna().all()
    res = model.evaluate(points)
    # full load at 2000 rpm: 31 N·m (data sheet) → fuel 4π·31·n/2 /(η_b H_u) per second
    assert points["fuel"].iloc[1] == pytest.approx(4 * math.pi * 31.0 * (2000 / 120) / (0.325 * 42.5e6))
    assert res["coolant_pump"].eq(0.0).all() and res["fuel_pump"].iloc[0] == 0.0
    # the flywheel fan: 8700 l/min at 1 kPa over η 0.45 at 3600 rpm, 1/8 of it at half speed (cube law)
    assert res["cooling_fan"].iloc[2] == pytest.approx(1e3 * 8.7 / 60 / 0.45, rel=1e-9)
    assert res["N_a"].iloc[2] > res["cooling_fan"].iloc[2]
    # FMEP of a small air-cooled single: 1-3 bar (Heywood 1988 Fig. 13-10 ranges for small diesels)
    assert np.all((fmep(res, spec) > 0.8e5) & (fmep(res, spec) < 3e5))
    assert res["piston_fuel_share"].isna().tolist() == [True, False, False]


def test_points_refuse_coolant_and_rail_on_an_engine_without_them(single):
    spec, _ = single
    with pytest.raises(DataError, match="no coolant"):
        points_from_frame(pd.DataFrame({"speed_rpm": [2000.0], "load_pct": [50.0], "T_coolant_degC": [85.0]}), spec)
    with pytest.raises(DataError, match="no common rail"):
        points_from_frame(pd.DataFrame({"speed_rpm": [2000.0], "load_pct": [50.0], "p_rail_bar": [800.0]}), spec)


def test_inline3_evaluates_with_its_own_load_scale():
    spec = load_engine("inline3")
    ref = load_engine("tormos2018")
    frame = pd.DataFrame({"speed_rpm": [2000.0, 3000.0], "load_pct": [50.0, 100.0]})
    points, ref_points = points_from_frame(frame, spec), points_from_frame(frame, ref)
    np.testing.assert_allclose(points["fuel"], 0.75 * ref_points["fuel"], rtol=1e-12)   # 3/4 of the torque
    res = EngineLossModel(spec, OPT).evaluate(points)
    ref_res = EngineLossModel(ref, OPT).evaluate(ref_points)
    # same cylinder unit at the same BMEP: friction per cylinder within 25 % of the reference (the main
    # bearings are 4 for 3 cylinders instead of 5 for 4, and the crank-pin phasing differs)
    per_cyl, ref_per_cyl = res["N_fr"] / 3, ref_res["N_fr"] / 4
    assert np.all(np.abs(per_cyl / ref_per_cyl - 1) < 0.25)
    assert res["main_film_min"].gt(0).all()


FIRING = {1: [1], 2: [1, 2], 3: [1, 2, 3], 4: [1, 3, 4, 2], 5: [1, 2, 4, 5, 3], 6: [1, 5, 3, 6, 2, 4],
          7: [1, 3, 5, 7, 2, 4, 6], 8: [1, 6, 2, 5, 8, 3, 7, 4]}


@pytest.mark.parametrize("z", sorted(FIRING))
def test_inline_engines_of_1_to_8_cylinders_are_finite(z):
    ref = load_engine("tormos2018")
    spec = ref.replace(geometry=ref.geometry.replace(cylinders=z, firing_order=tuple(FIRING[z])),
                       valvetrain=ref.valvetrain.replace(n_intake_valves=2 * z, n_exhaust_valves=2 * z))
    model = EngineLossModel(spec, ModelOptions(n_samples=z * math.ceil(144 / z)))   # firing angles on the grid
    points = points_from_frame(pd.DataFrame({"speed_rpm": [1500.0, 3000.0], "fuel_g_per_s": [0.3 * z, 0.0]}), spec)
    res = model.evaluate(points)
    per_cylinder = res["N_fr"].to_numpy() / z
    assert np.all(np.isfinite(res["N_total"])) and np.all(per_cylinder > 100.0) and np.all(per_cylinder < 5e3)


# ------------------------------------------------------------------------------------------ bench and C export
def test_bench_of_an_air_cooled_jerk_pump_engine_needs_no_coolant_or_rail(single, tmp_path):
    from mechloss_casadi.bench import load_bench, write_bench
    from mechloss_casadi.calibration import input_sigma, model_points, model_traces
    from mechloss_casadi.virtual_bench import FILE_UNITS, Noise, measure, model_truth

    spec, model = single
    frame = pd.DataFrame({"speed_rpm": [1500.0, 2500.0, 3600.0], "load_pct": [50.0, 100.0, 75.0]})
    truth = model_truth(model, points_from_frame(frame, spec))
    write_bench(tmp_path, measure(truth, model, Noise.off()), units=FILE_UNITS)
    header = (tmp_path / "points.csv").read_text().splitlines()[0].split(",")
    assert not any(c.startswith(("T_coolant", "p_rail")) for c in header)
    with pytest.raises(DataError, match=r"missing required column\(s\) \['T_coolant_degC', 'p_rail_bar'\]"):
        load_bench(tmp_path, spec.geometry, model.grid)        # an engine with coolant and rail needs both
    bench, _ = load_bench(tmp_path, spec.geometry, model.grid, absent=spec.absent_inputs())
    # noise off: the bench's N_i,net − N_e is the true loss (CSV at 12 digits)
    np.testing.assert_allclose(bench.experimental_loss_power(), truth.loss, rtol=1e-8)
    points = model_points(bench, model)
    assert points["T_coolant"].isna().all() and points["p_rail"].isna().all()
    assert np.all(np.isfinite(input_sigma(bench, model, model_traces(bench, model))))
    # a channel the engine does not have is refused, naming it and why
    csv = tmp_path / "points.csv"
    table = pd.read_csv(csv).assign(T_coolant_degC=85.0)
    table.to_csv(csv, index=False)
    with pytest.raises(DataError, match="channel 'T_coolant' given, but the engine has no coolant"):
        load_bench(tmp_path, spec.geometry, model.grid, absent=spec.absent_inputs())


def test_operating_points_of_an_engine_without_coolant_refuse_a_coolant_temperature(single):
    from mechloss_casadi.points import points_from_frame

    spec, _ = single
    frame = pd.DataFrame({"point_id": ["a"], "speed_rpm": [2000.0], "load_pct": [50.0], "T_coolant_degC": [85.0]})
    with pytest.raises(DataError, match="operating points: channel 'T_coolant' given, but the engine has no coolant"):
        points_from_frame(frame, spec)
    assert points_from_frame(frame.drop(columns="T_coolant_degC"), spec)["T_coolant"].isna().all()


def test_c_export_of_an_engine_without_coolant_and_rail_accepts_zero_there(single, tmp_path):
    from mechloss_casadi.codegen import STATUS, CompiledModel, build_shared, export_c

    if shutil.which("gcc") is None:
        pytest.skip("gcc not on PATH: the C export cannot be compiled here")
    spec, _ = single
    n = 36
    export = export_c(tmp_path / "c", spec, n_samples=n, example_point="n2000_l50")
    header = Path(export.files["api_h"]).read_text()
    assert "T_coolant     [K]  unused: the engine has no coolant" in header
    assert "p_rail        [Pa]  unused: the engine has no common rail" in header
    compiled = CompiledModel(build_shared(export, tmp_path / "build", opt="-O0"), export)
    small = EngineLossModel(spec, ModelOptions(n_samples=n))
    points = points_from_frame(pd.DataFrame({"speed_rpm": [2500.0], "load_pct": [80.0]}), spec)
    args, traces = small.arguments(points)
    point = np.array([float(args[name][0, 0]) for name in ("speed", "fuel", "T_oil", "T_coolant", "p_rail",
                                                            "coolant_flow")])
    assert point[3] == 0.0 and point[4] == 0.0        # the model's own value of an input the engine lacks
    out = compiled.evaluate(point, traces["p_cyl"][0], traces["p_v2"][0], traces["p_v3"][0])
    assert out["N_total"].item() == pytest.approx(small.evaluate(points)["N_total"].iloc[0], rel=1e-9)
    bad = point.copy()
    bad[3] = math.nan
    status, _ = compiled.call("evaluate", bad, traces["p_cyl"][0], traces["p_v2"][0], traces["p_v3"][0])
    assert status == {k: v for k, v, _ in STATUS}["ERR_INPUT"]
