"""The channel vocabulary is the one source of units and physical ranges: every reader follows a change to it."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import bench, codegen, load_engine, model
from mechloss_casadi.channels import CHANNELS, P_CYL
from mechloss_casadi.engine.trace_checks import P_MAX_LIMIT_PA
from mechloss_casadi.errors import DataError
from mechloss_casadi.optimisation import OptimisationLimits
from mechloss_casadi.points import points_from_frame
from mechloss_casadi.problems import PointsSection
from mechloss_casadi.schema import leaf_keys

PACKAGE = Path(model.__file__).parent


@pytest.fixture(scope="module")
def spec():
    return load_engine("tormos2018")


def _points_frame(**columns):
    base = {"point_id": ["a", "b"], "speed_rpm": [2000.0, 3000.0], "load_pct": [50.0, 100.0]}
    return pd.DataFrame({**base, **columns})


def _bench_frame():
    return pd.DataFrame({"point_id": ["a", "b"], "speed_rpm": [2000.0, 3000.0], "torque_Nm": [100.0, 150.0],
                         "fuel_g_per_s": [1.0, 2.0], "T_oil_degC": [90.0, 100.0], "T_coolant_degC": [85.0, 85.0],
                         "p_rail_bar": [800.0, 1200.0]})


def test_every_reader_follows_a_change_of_the_vocabulary(monkeypatch, spec):
    """Points reader, bench reader, the model's input check (the calibration evaluates through it) and the C
    API's check all read `channels.CHANNELS` at the time they run: narrowing one range narrows them all."""
    si = points_from_frame(_points_frame(), spec)           # 3000 rpm = 314 rad/s: inside (1, 1500) rad/s
    bench.read_points(_bench_frame())
    m = model.EngineLossModel(spec, model.ModelOptions(n_samples=36))
    m.evaluate(si)
    assert "<= 1500.0" in codegen._c_check("speed", "x")
    monkeypatch.setitem(CHANNELS, "speed", dataclasses.replace(CHANNELS["speed"], high=300.0))  # 2865 rpm
    message = r"point 'b', column 'speed_rpm' = 3000: crank speed outside the physical range 9.5493–2864.8 rpm"
    with pytest.raises(DataError, match=message):
        points_from_frame(_points_frame(), spec)
    with pytest.raises(DataError, match=message):
        bench.read_points(_bench_frame())
    with pytest.raises(DataError, match=r"model input, point 'b', column 'speed' = 3000 rpm: crank speed outside"):
        m.evaluate(si)
    assert "<= 300.0" in codegen._c_check("speed", "x")


def test_problem_and_limit_files_take_their_plausible_ranges_from_the_vocabulary():
    limits = {key: meta["plausible"] for key, meta in leaf_keys(OptimisationLimits)}
    assert limits["T_oil_min_degC"] == limits["T_oil_max_degC"] == CHANNELS["T_oil"].in_unit("degC")
    assert limits["p_rail_max_bar"] == limits["rail_table_bar"] == CHANNELS["p_rail"].in_unit("bar")
    assert limits["coolant_flow_max_lpm"] == CHANNELS["coolant_flow"].in_unit("lpm")
    assert limits["rail_table_speeds_rpm"] == CHANNELS["speed"].in_unit("rpm")
    points = {key: meta["plausible"] for key, meta in leaf_keys(PointsSection)}
    assert points["speeds_rpm"] == CHANNELS["speed"].in_unit("rpm")
    assert P_MAX_LIMIT_PA == 300e5                               # the bench's 300 bar trace limit


def test_no_other_module_declares_a_channel_range():
    """Each range is declared once: no second range table or range checker anywhere in the package."""
    pattern = re.compile(r"^(RANGES\b|def _check_ranges|class Channel\b|_C_CHECKS\b)", re.MULTILINE)
    found = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
             if pattern.search(p.read_text("utf-8")) and p.name != "channels.py"]
    assert not found, found


@pytest.mark.parametrize(("columns", "message"), [
    ({"speed_bar": [20.0, 30.0]}, r"column 'speed_bar': bar is not a unit of speed \(rotational speed; bar "
                                  r"measures pressure\)"),
    ({"p_rail_MPa": [800.0, 1600.0]}, r"p_rail_MPa' = 800: .*0.1–350 MPa; was it given in bar\?"),
    ({"T_oil_degC": [363.15, 373.15]}, r"T_oil_degC' = 363.15: .*was it given in kelvin\?"),
    ({"coolant_flow_m3_per_s": [60.0, 80.0]}, r"was it given in l/min\?"),
    ({"load_pct": [0.5, 1.0]}, None),                        # a 0.5 % load is a valid (tiny) load
    ({"load_pct": [50.0, 150.0]}, r"point 'b', column 'load_pct' = 150: .*0–100 pct"),
])
def test_points_messages_name_column_cause_and_slip(spec, columns, message):
    frame = _points_frame(**columns)
    if "speed_bar" in columns:
        frame = frame.drop(columns="speed_rpm")
    if message is None:
        points_from_frame(frame, spec)
        return
    with pytest.raises(DataError, match=message):
        points_from_frame(frame, spec)


def test_fuel_zero_is_a_motored_point_everywhere(spec):
    """fuel = 0 lies inside the vocabulary's range: points reader, bench reader, model and C check take it."""
    assert CHANNELS["fuel"].zero_allowed and not CHANNELS["speed"].zero_allowed
    si = points_from_frame(_points_frame(fuel_g_per_s=[0.0, 2.0]).drop(columns="load_pct"), spec)
    assert si["fuel"].iloc[0] == 0.0 and si["load"].iloc[0] == 0.0
    table, _ = bench.read_points(_bench_frame().assign(fuel_g_per_s=[0.0, 2.0], torque_Nm=[-20.0, 150.0]))
    assert table["fuel"].iloc[0] == 0.0
    res = model.EngineLossModel(spec, model.ModelOptions(n_samples=36)).evaluate(si)
    assert res["fuel_pump_fuel_share"].isna().iloc[0] and np.isfinite(res["N_total"]).all()
    assert "x >= 0.0 &&" in codegen._c_check("fuel", "x")


def test_ranges_are_si_ordered_and_documented():
    for channel in (*CHANNELS.values(), P_CYL):
        assert channel.low < channel.high and np.isfinite([channel.low, channel.high]).all()
        assert channel.si_unit and channel.units and channel.doc
