"""How the model builds its input traces, checked from outside the code.

Both sides of the model-vs-sub-model test receive the same traces, so the trace builders need checks of
their own: the phase of each cylinder from the firing order (written out here, not taken from
`CycleGrid.firing_angles`), the fuel mass per cycle through the indicated work it produces (∮p dV with
the crank-slider volume written out here) against the fuel energy, the multi-point blow-by against one
call per point, and the routing of p, p_v2, p_v3 to the rings (distinct constant pressures).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi.components.piston import piston_pack_forces
from mechloss_casadi.engine.blowby import inter_ring_pressures
from mechloss_casadi.engine.traces import clear_interring_cache
from mechloss_casadi.points import reference_map

N = 180
R_GAS = 287.0  # J/(kg K), dry air (Heywood 1988 App. D: 287 J/(kg K))


SPEC = load_engine("tormos2018")


@pytest.fixture(scope="module")
def spec():
    return SPEC


@pytest.fixture(scope="module")
def model():
    return EngineLossModel(SPEC, ModelOptions(n_samples=N))


@pytest.fixture(scope="module")
def points(spec):
    pts = reference_map(spec)
    ids = ["n1000_l25", "n2000_l100", "n3000_l50", "n4000_l75"]
    return pts[pts["point_id"].isin(ids)].reset_index(drop=True)


@pytest.fixture(scope="module")
def p_cyl(model, points):
    return model.traces(points)["p_cyl"]


def _firing_delay_deg(order: tuple[int, ...], strokes: int = 4) -> dict[int, float]:
    """Firing TDC of each cylinder after cylinder 1 [deg]: the j-th cylinder in the order fires j·720/z later."""
    cycle = 360.0 * strokes / 2
    return {cyl: j * cycle / len(order) for j, cyl in enumerate(order)}


def test_each_cylinder_is_cylinder_1_shifted_by_its_firing_angle(spec, p_cyl):
    step_deg = 720.0 / N
    delays = _firing_delay_deg(spec.geometry.firing_order)
    assert delays == {1: 0.0, 3: 180.0, 4: 360.0, 2: 540.0}  # 1-3-4-2
    for i in range(p_cyl.shape[0]):
        one = p_cyl[i, :, 0]
        for cyl, delay in delays.items():
            k = round(delay / step_deg)
            # cylinder `cyl` at engine angle α sees cylinder 1's trace at α − delay
            np.testing.assert_array_equal(p_cyl[i, :, cyl - 1], np.roll(one, k), err_msg=f"cylinder {cyl}")
            # and its peak sits just after its own firing TDC (combustion starts near TDC: 0 … 30 deg ATDC)
            peak_deg = np.argmax(p_cyl[i, :, cyl - 1]) * step_deg
            assert 0.0 <= (peak_deg - delay) % 720.0 <= 30.0, (cyl, peak_deg)


def _volume(geom, alpha):
    """Cylinder volume V(α) [m³] of a centred crank slider: V_c + A_p·(r + l − r cos α − √(l² − r² sin² α))."""
    r, l_rod = 0.5 * geom.stroke, geom.rod_length
    area = 0.25 * math.pi * geom.bore**2
    v_s = area * geom.stroke
    v_c = v_s / (geom.compression_ratio - 1.0)
    return v_c + area * (r + l_rod - r * np.cos(alpha) - np.sqrt(l_rod**2 - (r * np.sin(alpha)) ** 2))


def test_fuel_per_cycle_through_indicated_work(spec, model, points, p_cyl):
    """The synthetic trace of each point must release the fuel of one cycle: net indicated work per cylinder
    and cycle ∮ p dV (trapezoid on the closed loop, 4° steps) over the fuel energy m_f·H_v, with
    m_f = ṁ_f/(z·n/2) (4-stroke: one cycle per two revolutions), must be a diesel's indicated efficiency.
    Bounds: net indicated fuel-conversion efficiency 0.30–0.50 (Heywood 1988, Internal Combustion Engine
    Fundamentals, §§ 3.6, 5.7: DI diesels ≈ 0.4–0.5 gross, less pumping). Fuel per revolution taken as per
    cycle would give half of it, per second as per cycle a fraction of a percent."""
    geom = spec.geometry
    alpha = model.grid.alpha
    vol = _volume(geom, alpha)
    for i, row in points.iterrows():
        p = p_cyl[i, :, 0]
        pc, vc = np.append(p, p[0]), np.append(vol, vol[0])
        work = float(np.sum(0.5 * (pc[1:] + pc[:-1]) * np.diff(vc)))          # ∮ p dV [J]
        cycles_per_s = row["speed"] / (2.0 * math.pi) / 2.0
        fuel_per_cycle = row["fuel"] / (geom.cylinders * cycles_per_s)
        eta = work / (fuel_per_cycle * 42.5e6)
        assert 0.30 < eta < 0.50, (row["point_id"], eta)


def test_multi_point_blowby_equals_one_call_per_point_and_cylinder(spec, model, points, p_cyl):
    """All points in one labyrinth call (columns point × cylinder, each at its own speed) must equal one call
    per (point, cylinder); the blow-by volume flow is the sum over cylinders at crankcase ρ = p/(R T)."""
    full = model.complete_traces(points, {"p_cyl": p_cyl})
    bb = spec.blowby
    rho_cc = bb.crankcase_pressure / (R_GAS * bb.crankcase_temperature)
    assert len(set(points["speed"])) == len(points)  # distinct speeds: a tiled/repeated mix-up shows
    for i, row in points.iterrows():
        total = 0.0
        for k in range(spec.geometry.cylinders):
            one = inter_ring_pressures(bb, spec.piston, p_cyl[i, :, k], float(row["speed"]), model.grid)
            np.testing.assert_allclose(full["p_v2"][i, :, k], one.p_v2, rtol=1e-6)
            np.testing.assert_allclose(full["p_v3"][i, :, k], one.p_v3, rtol=1e-6)
            total += one.mass_flow
        assert full["blowby"][i] == pytest.approx(total / rho_cc, rel=1e-6)
    # per-point model evaluation with only p_cyl given fills the same p_v2 as the batch (solved afresh, not
    # taken from the inter-ring cache the batch filled)
    clear_interring_cache()
    single = model.complete_traces(points.iloc[[2]].reset_index(drop=True), {"p_cyl": p_cyl[2:3]})
    np.testing.assert_allclose(single["p_v2"][0], full["p_v2"][2], rtol=1e-6)


def test_reference_blowby_pinned_to_its_stated_calibration(spec, model, points, p_cyl):
    """The blow-by clearances were chosen for ≈ 18 l/min at 2000 rpm full load (tormos2018.toml, [blowby]);
    T18 Table 2 lists blow-by as measured in l/min. Pinned within 10 % (the statement says ≈)."""
    full = model.complete_traces(points, {"p_cyl": p_cyl})
    i = int(np.flatnonzero(points["point_id"] == "n2000_l100")[0])
    assert full["blowby"][i] * 60e3 == pytest.approx(18.0, rel=0.10)


def test_each_ring_is_loaded_by_its_own_pressure_difference(spec):
    """Constant, distinct p > p_v2 > p_v3 > p_cc: top ring F_m + πDh(p − p_v2), second F_m + πDh(p_v2 − p_v3),
    oil ring (groove open above) F_m + πDh(p_v3 − p_cc) [T18 Eqs 5–8, net force]; F_m = 2π F_t [T18 Eq. 7];
    the smooth (·)⁺ is within 0.01 N."""
    pack = spec.piston.replace(oil=spec.piston.oil.replace(back_pressure="above"))
    bore = spec.geometry.bore
    n = 8
    p, p2, p3, pcc = 60e5, 17e5, 4e5, 1e5
    tr = piston_pack_forces(pack, bore, 0.01, np.full(n, 5.0), np.full(n, p), np.full(n, p2), np.full(n, p3),
                            np.zeros(n), pcc)
    expected = {
        "top": 2 * math.pi * 15.0 + math.pi * bore * 1.5e-3 * (p - p2),
        "second": 2 * math.pi * 10.0 + math.pi * bore * 1.5e-3 * (p2 - p3),
        "oil": 2 * math.pi * 30.0 + math.pi * bore * 2.5e-3 * (p3 - pcc),
    }
    for name, value in expected.items():
        np.testing.assert_allclose(np.asarray(tr.rings[name].normal_force).ravel(), value, rtol=0, atol=0.01,
                                   err_msg=name)
    # the drained oil ring of the reference engine carries its mounting force only
    drained = piston_pack_forces(spec.piston, bore, 0.01, np.full(n, 5.0), np.full(n, p), np.full(n, p2),
                                 np.full(n, p3), np.zeros(n), pcc)
    np.testing.assert_allclose(np.asarray(drained.rings["oil"].normal_force).ravel(), 2 * math.pi * 30.0,
                               rtol=1e-12)


def test_synthetic_trace_starts_compression_at_the_full_load_boost_of_its_speed(points):
    # p(IVC) = p_amb + (p_fl(n) − p_amb)·load^1.5, p_fl interpolated by hand in the [full_load] table of
    # tormos2018.toml (boost_bar over speeds_rpm), p_amb = 101325 Pa; IVC at −150 °CA = engine angle 570°
    from mechloss_casadi.cycle import CycleGrid
    from mechloss_casadi.engine.traces import synthetic_traces

    speeds = [1000.0, 1500.0, 1750.0, 2000.0, 2500.0, 3000.0, 3600.0, 4000.0]
    boost = [1.35, 1.95, 2.25, 2.26, 2.28, 2.3, 2.21, 2.15]
    grid = CycleGrid(720)
    p = synthetic_traces(SPEC, grid, points)["p_cyl"]
    n_rpm = points["speed"].to_numpy() * 30 / math.pi
    p_fl = 1e5 * np.interp(n_rpm, speeds, boost)
    expected = 101325.0 + (p_fl - 101325.0) * points["load"].to_numpy() ** 1.5
    np.testing.assert_allclose(p[:, 570, 0], expected, rtol=1e-6)


def test_synthetic_trace_burns_with_the_points_own_rail_pressure(points):
    # the rail pressure shortens the diffusion burn [(p_ref/p_rail)^0.25, engine.pressure]: two copies of a point
    # that differ only in p_rail get cylinder 1's generator trace at their own rail pressure, and differ
    from mechloss_casadi.cycle import CycleGrid
    from mechloss_casadi.engine.pressure import synthetic_trace
    from mechloss_casadi.engine.traces import synthetic_traces

    grid = CycleGrid(720)
    two = points.iloc[[1, 1]].reset_index(drop=True)
    two["p_rail"] = [800e5, 1800e5]
    p = synthetic_traces(SPEC, grid, two)["p_cyl"][:, :, 0]
    g, omega = SPEC.geometry, float(two["speed"].iloc[0])
    fuel_per_cycle = float(two["fuel"].iloc[0]) / (g.cylinders * omega / (4 * math.pi))   # 4-stroke
    boost = p[0, 570]                                        # at IVC (checked against the full-load table above)
    for row, rail in enumerate((800e5, 1800e5)):
        ref = synthetic_trace(g, grid.alpha, omega, fuel_per_cycle, boost, SPEC.combustion, rail)
        np.testing.assert_allclose(p[row], ref, rtol=1e-9)
    assert p[1].max() > 1.01 * p[0].max()
