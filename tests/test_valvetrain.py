"""Valve train: lift laws, cam kinematics against finite differences of the geometry, dynamics, friction
power, numpy == CasADi, and bad input."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechloss_casadi.components import valve_drive
from mechloss_casadi.components import valvetrain as vtm
from mechloss_casadi.components.valvetrain import FourierLift, ValveTrain, valvetrain_power
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.errors import DataError, ModelError, SpecError

GRID = CycleGrid(360)
FIRING = GRID.firing_angles((1, 3, 4, 2))
ALPHA_PV = 1.6e-8  # 1/Pa, T18 Table 5 range 1.4e-8 … 1.8e-8
MU = 0.01  # Pa·s


def pressure_traces(p_max: float = 150e5, grid: CycleGrid = GRID) -> np.ndarray:
    """Synthetic full-load traces (n, 4): 1 bar + a Gaussian peak at each cylinder's firing TDC."""
    d = np.mod(grid.alpha + 2 * math.pi, 4 * math.pi) - 2 * math.pi
    p1 = (1e5 + (p_max - 1e5) * np.exp(-(d / 0.6) ** 2)).reshape(-1, 1)
    return np.hstack([grid.delay(p1, phi) for phi in grid.firing_angles((1, 3, 4, 2))])


P_FULL = pressure_traces()
TAPPET = ValveTrain.from_table({})
ROLLER = ValveTrain.from_table({"follower": "roller"})


def rpm(n: float) -> float:
    return n * math.pi / 30.0


def power(vt: ValveTrain, speed_rpm: float, mu: float = MU, p=P_FULL, grid: CycleGrid = GRID):
    return valvetrain_power(vt, grid.alpha, rpm(speed_rpm), mu, ALPHA_PV, p, grid, FIRING)


# ------------------------------------------------------------------------------------------------ lift


def test_polydyne_end_conditions_and_derivatives():
    law = TAPPET.lift_law("intake")
    beta = np.linspace(0, 2 * math.pi, 200001)
    h, h1, h2 = law(beta)
    step = beta[1] - beta[0]
    np.testing.assert_allclose(np.gradient(h, step)[2:-2], h1[2:-2], atol=1e-9 * 8e-3 / step)
    np.testing.assert_allclose(np.gradient(h1, step)[2:-2], h2[2:-2], atol=1e-6)
    assert h.max() == pytest.approx(8e-3, rel=1e-12) and h.min() >= -1e-15
    # C⁴ at the ends: near the closing point h^(d) ∝ ε^(5−d), so halving ε divides h' by 16 and h'' by 8
    eps = np.array([2e-4, 1e-4])
    near = np.array(law(law.center + law.half_width * (1 - eps)))
    np.testing.assert_allclose(np.abs(near[1:, 0] / near[1:, 1]), [16, 8], rtol=0.02)
    # zero-lift timing: intake 20° bTDC (α = 340°) to 40° aBDC (α = 580°)
    assert math.degrees(2 * (law.center - law.half_width)) == pytest.approx(340.0)
    assert math.degrees(2 * (law.center + law.half_width)) == pytest.approx(580.0)


def test_fourier_table_reproduces_polydyne():
    law = TAPPET.lift_law("exhaust")
    table_angle = np.linspace(0.0, 2 * math.pi, 721)
    fit = FourierLift.fit(table_angle, law(table_angle)[0], harmonics=60, tolerance=0.01)
    beta = np.linspace(0, 2 * math.pi, 1000, endpoint=False)
    for got, ref in zip(fit(beta), law(beta), strict=True):
        # truncation of a C⁴ profile with x^34 terms: within 2 % of each derivative's peak
        assert np.max(np.abs(got - ref)) < 0.02 * np.max(np.abs(ref))


def test_lift_table_in_section_gives_same_power():
    law = TAPPET.lift_law("intake")
    angle = np.arange(0.0, 360.0, 1.0)
    table = {"intake_lift_table_cam_deg": list(angle),
             "intake_lift_table_mm": list(1e3 * law(np.radians(angle))[0]), "lift_table_harmonics": 60}
    vt = ValveTrain.from_table(table)
    p_table, tr = power(vt, 2000)
    p_ref, tr_ref = power(TAPPET, 2000)
    assert p_table == pytest.approx(p_ref, rel=0.02)
    np.testing.assert_allclose(tr.intake.lift, tr_ref.intake.lift, atol=2e-6)


@pytest.mark.parametrize(("angle", "lift", "match"), [
    (np.linspace(0, 360, 721), "nonperiodic", "not periodic"),
    (np.linspace(0, 300, 601), "ok", "covers only"),
    (np.linspace(0, 400, 801), "ok", "one revolution"),
    (np.linspace(0, 360, 721), "square", "not representable"),
])
def test_bad_lift_tables(angle, lift, match):
    law = TAPPET.lift_law("intake")
    h = 1e3 * law(np.radians(angle))[0]
    if lift == "nonperiodic":
        h[-1] = h[0] + 2.0
    elif lift == "square":
        h = np.where(np.mod(angle, 90) < 45, 8.0, 0.0)
    with pytest.raises(SpecError, match=match) as err:
        ValveTrain.from_table({"intake_lift_table_cam_deg": list(angle), "intake_lift_table_mm": list(h)})
    assert "intake_lift_table_mm" in str(err.value)


# ------------------------------------------------------------------------------------------ kinematics


def _rot(beta, pts):
    """Rotate fixed-frame points (2, n) into the cam frame (cam turned by +β): R(−β)."""
    c, s = np.cos(beta), np.sin(beta)
    return np.stack([c * pts[0] + s * pts[1], -s * pts[0] + c * pts[1]])


def _curvature(pts, step):
    x1, y1 = np.gradient(pts, step, axis=1)
    x2, y2 = np.gradient(np.stack([x1, y1]), step, axis=1)
    return -(x1 * y2 - y1 * x2) / (x1**2 + y1**2) ** 1.5, np.hypot(x1, y1)


def test_tappet_kinematics_against_cam_profile():
    """Build the cam profile as the envelope of the tappet face (from lift samples only), then check
    the contact point x_a (A.5), v_t (A.6), v_c = ω R_c (A.7) and R_c (A.8) by finite differences."""
    law = TAPPET.lift_law("exhaust")
    R0 = TAPPET.base_radius
    beta = np.linspace(law.center - 1.2, law.center + 1.2, 48001)
    step = beta[1] - beta[0]
    h = law(beta)[0]
    dh_fd = np.gradient(h, step)
    # envelope of the lines y = R0 + h(β) (fixed frame) seen from the cam: contact point (x, y) where
    # the tappet touches, x from the support-function derivative (FD of lift, not the analytic h')
    contact_fixed = np.stack([dh_fd, R0 + h])
    profile = _rot(beta, contact_fixed)
    kappa, ds = _curvature(profile, step)
    geo = vtm.tappet_geometry(beta, law, R0)
    sl = slice(10, -10)
    # the contact point is the profile's highest point along the tappet axis: check with a brute search
    for k in (12000, 24000, 30000):
        c, s = np.cos(beta[k]), np.sin(beta[k])
        y_fixed = s * profile[0] + c * profile[1]  # fixed-frame y of every profile point
        j = int(np.argmax(y_fixed))
        x_fixed = c * profile[0, j] - s * profile[1, j]
        assert x_fixed == pytest.approx(geo.dlift[k], abs=2e-6)  # A.5, within the profile sampling
    np.testing.assert_allclose((1 / kappa)[sl], geo.radius[sl], atol=2e-6)  # R_c, A.8
    np.testing.assert_allclose(ds[sl], geo.contact[sl], atol=2e-6)  # v_c/ω = ds/dβ, A.7
    np.testing.assert_allclose(np.gradient(dh_fd, step)[sl], geo.d2lift[sl], atol=1e-5)  # v_t/ω, A.6
    np.testing.assert_allclose(geo.sliding, R0 + h)  # A.2
    np.testing.assert_allclose(geo.entrainment, 0.5 * (geo.contact + geo.d2lift))  # A.9
    assert np.min(geo.entrainment) < 0  # item 17: v_e changes sign near the nose of this cam


@pytest.mark.parametrize("offset", [0.0, 3e-3])
def test_roller_kinematics_against_cam_profile(offset):
    vt = ROLLER.replace(offset=offset)
    law = vt.lift_law("intake")
    R0, Rf = vt.base_radius, vt.roller_radius
    beta = np.linspace(law.center - 1.3, law.center + 1.3, 52001)
    step = beta[1] - beta[0]
    h = law(beta)[0]
    centre = np.stack([np.full_like(h, offset), math.sqrt((R0 + Rf) ** 2 - offset**2) + h])
    pitch = _rot(beta, centre)
    tangent = np.gradient(pitch, step, axis=1)
    normal = np.stack([-tangent[1], tangent[0]]) / np.hypot(*tangent)  # outward (cam turns clockwise here)
    profile = pitch - Rf * normal
    kappa_cam, ds = _curvature(profile, step)
    geo = vtm.roller_geometry(beta, law, R0, Rf, offset)
    sl = slice(20, -20)
    # equivalent radius 1/R' = 1/ρ_cam + 1/R_f (item 15) with ρ_cam from the FD profile
    np.testing.assert_allclose((1.0 / (kappa_cam + 1.0 / Rf))[sl], geo.radius[sl], rtol=2e-4)
    # pressure angle: angle between the fixed-frame normal and the follower axis (A.22)
    normal_fixed = _rot(-beta, normal)
    np.testing.assert_allclose(np.arctan2(-normal_fixed[0], normal_fixed[1])[sl],
                               np.arccos(geo.cos_phi[sl]) * np.sign(geo.dlift[sl] - offset), atol=1e-6)
    # entrainment = rate the contact runs along the cam profile; roller peripheral speed = that minus
    # R_f dφ/dβ (no slip, contact point turning around the roller centre)
    np.testing.assert_allclose(ds[sl], geo.entrainment[sl], rtol=1e-6, atol=1e-9)
    phi = np.arctan2(-normal_fixed[0], normal_fixed[1])
    np.testing.assert_allclose((ds - Rf * np.gradient(phi, step))[sl], geo.contact[sl], atol=1e-6)
    # literal A.18 agrees on the base circle only
    lit = vtm.roller_geometry(beta, law, R0, Rf, offset, literal=True)
    closed = h == 0
    np.testing.assert_allclose(lit.contact[closed], geo.contact[closed], rtol=1e-12)
    assert np.max(np.abs(lit.contact - geo.contact)) > 1e-3


# ------------------------------------------------------------------------------------------ dynamics


def test_normal_force_closed_form_and_inertia_sign():
    speed = 3000.0
    _, tr = power(TAPPET, speed, p=np.full((GRID.n_samples, 4), 1.0e5))
    geo = vtm.contact_geometry(TAPPET, "intake", GRID.cam_ratio * GRID.alpha)
    omega_c = rpm(speed) / 2
    m = 0.045 + 0.035 + 0.035 / 2
    gas = math.pi / 4 * 0.026**2 * (1.0e5 - 1.0e5)
    expected = 180.0 + 30e3 * geo.lift + m * omega_c**2 * geo.d2lift + gas  # A.26 with "+" inertia (item 4)
    np.testing.assert_allclose(tr.intake.normal_force_raw[:, 0], expected, rtol=1e-12)
    open_ = geo.lift > 1.5 * TAPPET.open_lift
    closed = geo.lift < 0.5 * TAPPET.open_lift
    np.testing.assert_allclose(tr.intake.normal_force[open_, 0], expected[open_], atol=0.5)  # clamp width
    assert np.all(tr.intake.normal_force[closed] == 0.0)  # no load on the base circle (T18 App. A.3)


def test_gas_load_on_exhaust_valve():
    p_low, p_high = np.full((GRID.n_samples, 4), 1.1e5), np.full((GRID.n_samples, 4), 6.1e5)
    _, low = power(TAPPET, 2000, p=p_low)
    _, high = power(TAPPET, 2000, p=p_high)
    diff = high.exhaust.normal_force_raw - low.exhaust.normal_force_raw
    np.testing.assert_allclose(diff, math.pi / 4 * 0.023**2 * 5e5, rtol=1e-12)  # A_v Δp


def test_separation_flag_and_clamp():
    _, ok = power(TAPPET, 4000)
    assert not ok.separated
    weak = TAPPET.replace(spring_preload=20.0, spring_rate=2e3)
    _, bad = power(weak, 4000)
    assert bad.separated
    neg = bad.intake.normal_force_raw < -10.0
    assert np.any(neg)
    assert np.all(bad.intake.normal_force[neg] == 0.0) and np.all(bad.intake.power[neg] == 0.0)  # gate → 0


# ------------------------------------------------------------------------------------------ friction


def test_power_positive_and_roller_below_tappet():
    results = {}
    for name, vt in (("tappet", TAPPET), ("roller", ROLLER)):
        for speed in (1000, 2000, 4000):
            total, tr = power(vt, speed)
            for t in (tr.intake, tr.exhaust):
                assert np.all(t.power >= 0.0) and np.all(t.friction_force >= 0.0)
            results[name, speed] = total
    for speed in (1000, 2000, 4000):
        assert 0 < results["roller", speed] < 0.5 * results["tappet", speed]
    assert results["tappet", 1000] < results["tappet", 2000] < results["tappet", 4000]
    # plausibility: T18 §4.3 / Fig. 14: valve train well under 1 % of fuel power (≈ 1–2 kW at full load)
    assert 50.0 < results["tappet", 2000] < 1500.0


def test_options_change_the_result_as_expected():
    base, _ = power(TAPPET, 2000)
    contact, _ = power(TAPPET.replace(power_speed="contact"), 2000)
    e_prime, _ = power(TAPPET.replace(asperity_modulus="E_prime"), 2000)
    fit, _ = power(TAPPET.replace(asperity_functions="fit"), 2000)
    literal, _ = power(TAPPET.replace(shear_model="literal"), 2000)
    assert contact > 0 and contact != pytest.approx(base, rel=1e-3)
    assert e_prime > base  # twice the asperity load → more boundary friction
    assert fit > 0 and literal > 0
    roller_lit, _ = power(ROLLER.replace(roller_kinematics="literal"), 2000)
    assert roller_lit > 0


def test_numpy_equals_casadi_mx():
    grid = CycleGrid(144)
    p = pressure_traces(grid=grid)
    fa = grid.firing_angles((1, 3, 4, 2))
    for vt in (TAPPET, ROLLER):
        w, mu, pc, pe = ca.MX.sym("w"), ca.MX.sym("mu"), ca.MX.sym("p", grid.n_samples, 4), ca.MX.sym("pe")
        a_pv = ca.MX.sym("a_pv")
        total, tr = valvetrain_power(vt, grid.alpha, w, mu, a_pv, pc, grid, fa, p_exhaust_port=pe)
        f = ca.Function("vt", [w, mu, a_pv, pc, pe],
                        [total, tr.exhaust.power, ca.gradient(total, ca.vertcat(w, mu, a_pv))])
        out = f(rpm(2500), MU, ALPHA_PV, p, 1.3e5)
        with pytest.raises(ModelError, match="numeric"):
            _ = tr.separated
        ref, tr_ref = valvetrain_power(vt, grid.alpha, rpm(2500), MU, ALPHA_PV, p, grid, fa, p_exhaust_port=1.3e5)
        assert float(out[0]) == pytest.approx(ref, rel=1e-10)
        np.testing.assert_allclose(np.asarray(out[1]), tr_ref.exhaust.power, rtol=1e-9, atol=1e-12)
        grad = np.asarray(out[2]).ravel()
        assert np.all(np.isfinite(grad))
        h = 1e-3
        fd = (valvetrain_power(vt, grid.alpha, rpm(2500) * (1 + h), MU, ALPHA_PV, p, grid, fa,
                               p_exhaust_port=1.3e5)[0]
              - valvetrain_power(vt, grid.alpha, rpm(2500) * (1 - h), MU, ALPHA_PV, p, grid, fa,
                                 p_exhaust_port=1.3e5)[0]) / (2 * h * rpm(2500))
        assert grad[0] == pytest.approx(fd, rel=1e-4)


def test_open_weight_is_exact_outside_the_ramp():
    h0 = TAPPET.open_lift
    lift = np.concatenate([np.linspace(0, 0.5 * h0, 20), np.linspace(1.5 * h0, 10 * h0, 20)])
    w = vtm.open_weight(lift, h0)
    np.testing.assert_array_equal(w, (lift > h0).astype(float))


def _closed(trace, vt):
    return np.asarray(trace.lift) <= 0.5 * vt.open_lift


@pytest.mark.parametrize("vt", [TAPPET, ROLLER], ids=["tappet", "roller"])
def test_closed_valve_has_no_friction(vt):
    """T18 App. A.3: F_N = 0 on the base circle, so friction and its power are exactly 0 there (numpy and
    CasADi), and the cycle mean equals the mean over the open interval alone."""
    for speed in (1000, 4000):
        total, tr = power(vt, speed)
        mean_open = 0.0
        for kind, n_valves in (("intake", vt.n_intake_valves), ("exhaust", vt.n_exhaust_valves)):
            t = getattr(tr, kind)
            closed = _closed(t, vt)
            assert closed.sum() > 100
            every = t.power + t.pin_power + t.pivot_power
            assert np.all(t.friction_force[closed] == 0.0) and np.all(every[closed] == 0.0)
            mean_open += n_valves * np.mean(np.sum(np.where(closed[:, None], 0.0, every), axis=0)) / GRID.n_samples
        assert total == pytest.approx(mean_open, rel=1e-12)
    w = ca.MX.sym("w")
    _, tr_sym = valvetrain_power(vt, GRID.alpha, w, MU, ALPHA_PV, P_FULL, GRID, FIRING)
    closed_power = ca.Function("p", [w], [tr_sym.intake.power])(rpm(2000)).full()[_closed(tr_sym.intake, vt)]
    assert np.all(closed_power == 0.0)


def test_base_circle_preload_loads_the_closed_cam():
    """A lash adjuster's preload puts friction on the base circle; the tappet there slides at ω_c R₀ (A.2)
    and the load along the normal is the preload (the base circle has h = h'' = 0)."""
    loaded = TAPPET.replace(base_circle_preload=30.0)
    _, tr = power(loaded, 2000)
    t = tr.intake
    closed = _closed(t, loaded)
    np.testing.assert_allclose(t.normal_force[closed], 30.0 + 1.0 / 120.0, rtol=1e-6)  # + smooth_positive w²/4F
    circle = np.asarray(t.lift) == 0.0
    np.testing.assert_allclose(t.speed[circle], rpm(2000) / 2 * loaded.base_radius, rtol=1e-12)
    assert np.all(t.power[closed] > 0.0)
    more, _ = power(loaded.replace(base_circle_preload=60.0), 2000)
    base, _ = power(TAPPET, 2000)
    assert base < power(loaded, 2000)[0] < more


# ------------------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(("key", "value"), [("spring_rate_N_per_mm", -1.0), ("base_radius_mm", 0.0),
                                            ("roller_radius_mm", -2.0), ("cam_width_mm", 0.0),
                                            ("follower", "mushroom")])
def test_bad_section_values_raise(key, value):
    with pytest.raises(SpecError, match=key):
        ValveTrain.from_table({key: value})


def test_direct_construction_is_checked():
    with pytest.raises(SpecError, match="spring_rate_N_per_mm"):
        TAPPET.replace(spring_rate=-5.0)
    with pytest.raises(SpecError, match="base_radius_mm"):
        TAPPET.replace(base_radius=-0.01)


def test_infeasible_cams_raise():
    with pytest.raises(SpecError, match="R_c"):  # flat tappet: concave cam needed
        ValveTrain.from_table({"base_radius_mm": 12.0, "intake_max_lift_mm": 10.0})
    with pytest.raises(SpecError, match="tappet_diameter_mm"):
        ValveTrain.from_table({"tappet_diameter_mm": 20.0})
    with pytest.raises(SpecError, match="undercut"):
        ValveTrain.from_table({"follower": "roller", "roller_radius_mm": 30.0, "exhaust_max_lift_mm": 12.0,
                               "exhaust_open_bbdc_deg": 0.0, "exhaust_close_atdc_deg": -60.0})


def test_bad_operating_inputs_raise():
    with pytest.raises(DataError, match="p_cyl"):
        valvetrain_power(TAPPET, GRID.alpha, rpm(2000), MU, ALPHA_PV, P_FULL[:, :3], GRID, FIRING)
    with pytest.raises(DataError, match="alpha"):
        valvetrain_power(TAPPET, GRID.alpha[:-1], rpm(2000), MU, ALPHA_PV, P_FULL, GRID, FIRING)
    with pytest.raises(DataError, match="omega"):
        valvetrain_power(TAPPET, GRID.alpha, -1.0, MU, ALPHA_PV, P_FULL, GRID, FIRING)
    with pytest.raises(SpecError, match="4-stroke"):
        two = CycleGrid(360, strokes=2)
        valvetrain_power(TAPPET, two.alpha, rpm(2000), MU, ALPHA_PV, P_FULL, two, FIRING)


def test_plot_cam_traces():
    from mechloss_casadi.plots.cam import plot_cam_traces

    _, tappet = power(TAPPET, 2000)
    _, roller = power(ROLLER, 2000)
    ax = plot_cam_traces({"flat tappet": tappet, "roller": roller}, kind="exhaust")
    assert len(ax.lines) == 4
    with pytest.raises(DataError, match="kind"):
        plot_cam_traces({"flat tappet": tappet}, kind="camshaft", ax=ax)
    import matplotlib.pyplot as plt

    plt.close(ax.figure)


def test_cylinder_phasing_and_eq47_sum():
    """Identical cylinders fired in order 1-3-4-2: every cylinder's own-frame pressure is the same, so all
    columns agree only if the phase shift has the right sign; the total is N_IV·P_int + N_EV·P_exh."""
    total, tr = power(TAPPET, 2500)
    for t in (tr.intake, tr.exhaust):
        np.testing.assert_allclose(t.mean_power, t.mean_power[0], rtol=1e-12)
    assert total == pytest.approx(8 * tr.intake.mean_power[0] + 8 * tr.exhaust.mean_power[0], rel=1e-12)
    # traces are in each cylinder's own frame (α − φ_k): with identical cylinders all columns coincide;
    # a wrong shift sign would put cylinders 2 and 3's gas load 360° off (intake instead of expansion)
    raw = tr.exhaust.normal_force_raw
    np.testing.assert_allclose(raw, np.repeat(raw[:, :1], 4, axis=1), rtol=1e-12)
    fewer, _ = power(TAPPET.replace(n_intake_valves=4, n_exhaust_valves=4), 2500)
    assert fewer == pytest.approx(total / 2, rel=1e-12)


@settings(max_examples=12, deadline=None)
@given(speed=st.floats(600.0, 5000.0), mu=st.floats(2e-3, 0.2), p_max=st.floats(20e5, 200e5),
       follower=st.sampled_from(["flat_tappet", "roller"]))
def test_power_finite_and_nonnegative_over_operating_range(speed, mu, p_max, follower):
    vt = TAPPET if follower == "flat_tappet" else ROLLER
    total, tr = power(vt, speed, mu=mu, p=pressure_traces(p_max))
    assert math.isfinite(total) and total > 0
    for t in (tr.intake, tr.exhaust):
        assert np.all(np.isfinite(t.power)) and np.all(t.power >= 0)
        assert np.all(t.film_thickness > 0)


# ------------------------------------------------------------------------------------------ layouts

OHV = {"layout": "ohv_pushrod", "camshafts_per_bank": 1, "rocker_ratio_1": 1.6, "rocker_cam_arm_mm": 30.0,
       "rocker_inertia_g_cm2": 300.0, "pushrod_mass_g": 60.0, "follower_mass_g": 40.0, "intake_max_lift_mm": 9.6,
       "exhaust_max_lift_mm": 9.6, "base_radius_mm": 16.0, "tappet_diameter_mm": 24.0}


def test_lever_kinematics_and_inertia_by_virtual_work():
    """Cam power = d/dt(kinetic energy of every part) + spring power, each part's energy written
    separately (valve, spring m_s/2, lifter and pushrod at the cam-side speed, arm at θ̇ = ḣ_c/L_c)."""
    vt = ValveTrain.from_table(OHV)
    grid = CycleGrid(7200)
    p = np.full((grid.n_samples, 4), 1.0e5)  # = intake port pressure: no gas load
    speed = rpm(3000.0)
    _, tr = valvetrain_power(vt, grid.alpha, speed, MU, ALPHA_PV, p, grid, grid.firing_angles((1, 3, 4, 2)))
    t = grid.alpha / speed
    h_v = vt.lift_law("intake")(grid.cam_ratio * grid.alpha)[0]          # valve lift, independent of the model
    v_v = np.gradient(h_v, t)
    v_c = v_v / 1.6                                                       # lifter and pushrod
    kinetic = 0.5 * (0.045 + 0.035 / 2) * v_v**2 + 0.5 * (0.040 + 0.060) * v_c**2 + 0.5 * 300e-7 * (v_c / 0.030) ** 2
    spring = (180.0 + 30e3 * h_v) * v_v
    cam = np.asarray(tr.intake.normal_force_raw)[:, 0] * v_c             # flat lifter: force along the axis
    np.testing.assert_allclose(tr.intake.lift, h_v, rtol=1e-12)
    open_ = h_v > 1e-4
    np.testing.assert_allclose(cam[open_], (np.gradient(kinetic, t) + spring)[open_], rtol=2e-3,
                               atol=2e-3 * np.max(np.abs(cam)))


def test_lever_layouts_add_pivot_friction_and_scale_the_cam_load():
    base = dict(OHV)
    vt = ValveTrain.from_table(base)
    _, tr = power(vt, 2000)
    assert np.all(tr.intake.pivot_power >= 0.0) and np.max(tr.intake.pivot_power) > 0.0
    _, direct = power(TAPPET, 2000)
    assert np.all(direct.intake.pivot_power == 0.0)
    # centre pivot (rocker) against end pivot (finger): R/F_c = (1 + 1/r)/(1 − 1/r) at equal cam loads
    finger = ValveTrain.from_table(base | {"layout": "finger_follower", "pushrod_mass_g": 0.0})
    rocker = ValveTrain.from_table(base | {"layout": "rocker_arm", "pushrod_mass_g": 0.0})
    _, tf = power(finger, 2000)
    _, tr_ = power(rocker, 2000)
    np.testing.assert_allclose(tr_.intake.normal_force, tf.intake.normal_force, rtol=1e-12)
    ratio = (1 + 1 / 1.6) / (1 - 1 / 1.6)
    np.testing.assert_allclose(tr_.intake.pivot_power, ratio * tf.intake.pivot_power, rtol=1e-12)


@pytest.mark.parametrize(("table", "key"), [
    ({"rocker_ratio_1": 1.5}, "rocker_ratio_1"),
    ({"layout": "rocker_arm", "pushrod_mass_g": 50.0}, "pushrod_mass_g"),
    ({"layout": "finger_follower", "rocker_ratio_1": 0.9}, "rocker_ratio_1"),
    ({"layout": "ohv_pushrod"}, "camshafts_per_bank"),
    ({"layout": "rotary"}, "layout"),
])
def test_inconsistent_layout_raises(table, key):
    with pytest.raises(SpecError, match=key):
        ValveTrain.from_table(table)


# ------------------------------------------------------------------------------------------ roller losses


def test_roller_slip_dynamics_against_closed_forms():
    from mechloss_casadi import backend
    from mechloss_casadi.components import valve_drive as vd

    n, dt, inertia, radius = 400, 1e-4, 4e-7, 9e-3
    target = (200.0 + 50.0 * np.sin(np.linspace(0, 2 * math.pi, n, endpoint=False)))[:, None]
    pin = np.full((n, 1), 2e-3)
    # ample traction: the roller rolls at every sample (explicit step reaches the target exactly)
    w, f, slip = vd.roller_slip(target, dt, pin, np.full((n, 1), 1e6), inertia, radius, backend.NP, 1e-9)
    np.testing.assert_allclose(w, target, rtol=1e-9)
    np.testing.assert_allclose(f[:-1, 0], (inertia * np.diff(target[:, 0]) / dt + 2e-3) / radius, rtol=1e-6)
    # no traction: the pin torque spins the roller down linearly, ω = ω₀ − T_p t/I_f
    w, f, slip = vd.roller_slip(target, dt, pin, np.zeros((n, 1)), inertia, radius, backend.NP, 1e-9)
    np.testing.assert_allclose(w[:, 0], 200.0 - 2e-3 * dt * np.arange(n) / inertia, rtol=1e-9)
    np.testing.assert_allclose(slip[:, 0], radius * (target[:, 0] - w[:, 0]), rtol=1e-12)


def test_roller_slip_loss_only_where_traction_is_short():
    """With the default traction limit the roller rolls except at load onset; with a weak film
    (τ₀, κ → small) it slips: the contact dissipates F·v_slip ≥ 0 on top, the lagging roller turns its
    pin slower, and the closed valve stays at 0 W."""
    grid = CycleGrid(144)
    fa = grid.firing_angles((1, 3, 4, 2))
    p = pressure_traces(grid=grid)
    w0 = rpm(4000)

    def run(vt, w=w0):
        return valvetrain_power(vt, grid.alpha, w, MU, ALPHA_PV, p, grid, fa)

    rolls, _ = run(ROLLER)
    # only where the load comes on (ramp, load → 0) the contact cannot spin the roller up: < 0.2 % here
    assert run(ROLLER.replace(roller_slip=True))[0] == pytest.approx(rolls, rel=2e-3)
    weak = ROLLER.replace(roller_slip=True, eyring_stress=1e3, limiting_shear_slope=1e-4)
    _, slips = run(weak)
    _, sticks = run(weak.replace(roller_slip=False))
    extra = slips.intake.power - sticks.intake.power
    assert np.all(extra >= 0.0) and np.max(extra) > 1e-2  # W (weak film: F_max·v_slip is small)
    assert np.all(slips.intake.pin_power <= sticks.intake.pin_power * (1 + 1e-9))
    assert np.any(slips.intake.pin_power < 0.9 * sticks.intake.pin_power)
    closed = _closed(slips.intake, weak)
    assert np.all((slips.intake.power + slips.intake.pin_power)[closed] == 0.0)
    w = ca.MX.sym("w")
    total_sym, _ = run(weak, w)
    assert float(ca.Function("f", [w], [total_sym])(w0)) == pytest.approx(run(weak)[0], rel=1e-10)


def test_pin_bearing_power_at_the_pin_speed():
    """P_pin = μ_pin·F·(r_pin/R_f)·v_roll: the plain bush (0.015) costs 6× the needle bearing (0.0025)."""
    _, needle = power(ROLLER, 2000)
    _, plain = power(ROLLER.replace(roller_pin_bearing="plain"), 2000)
    _, none = power(ROLLER.replace(roller_pin_bearing="none"), 2000)
    np.testing.assert_allclose(plain.intake.pin_power, 6.0 * needle.intake.pin_power, rtol=1e-12)
    assert np.all(none.intake.pin_power == 0.0)
    t = needle.intake
    speed = rpm(2000) / 2 * np.abs(vtm.contact_geometry(ROLLER, "intake", GRID.cam_ratio * GRID.alpha).contact)
    np.testing.assert_allclose(t.pin_power, 0.0025 * t.normal_force * (4.0 / 9.0) * speed[:, None], rtol=1e-12)


def test_rotating_bucket_reduces_sliding():
    _, still = power(TAPPET, 2000)
    _, turning = power(TAPPET.replace(tappet_rotation=0.2), 2000)
    np.testing.assert_allclose(turning.intake.speed, 0.8 * still.intake.speed, rtol=1e-12)
    assert power(TAPPET.replace(tappet_rotation=0.2), 2000)[0] < power(TAPPET, 2000)[0]


def test_bucket_rotation_from_the_lobe_offset_by_hand():
    # e = 2 mm, L = 15 mm: y* = √(4 + 56.25) = 7.762087 mm, f = 2/7.762087 = 0.257663; a = −5.5/7.762087 =
    # −0.708572, b = 9.5/7.762087 = 1.223898, s = ((1 − a)² + (b − 1)²)/(2(b − a)) = (2.919218 + 0.050130)/3.864940
    # = 0.768278
    f, s = valve_drive.bucket_rotation(2e-3, 15e-3)
    assert f == pytest.approx(0.257663, abs=1e-6) and s == pytest.approx(0.768278, abs=1e-6)
    # independent checks by quadrature over the line contact y ∈ [e − L/2, e + L/2], ω_t = f·v_s/e (v_s = 1):
    y = np.linspace(-5.5e-3, 9.5e-3, 300001)
    slide = 1.0 - f / 2e-3 * y
    assert abs(np.trapezoid(np.sign(slide) * y, y)) < 1e-5 * np.trapezoid(np.abs(y), y)  # friction moment 0
    assert np.trapezoid(np.abs(slide), y) / 15e-3 == pytest.approx(s, rel=1e-7)           # mean sliding speed
    assert valve_drive.bucket_rotation(0.0, 15e-3) == (0.0, 1.0)            # centred lobe: T18's tappet
    assert valve_drive.bucket_rotation(5e-3, 1e-6)[0] == pytest.approx(1.0, abs=1e-6)     # point contact: rolls


def test_offset_bucket_in_the_valve_train():
    _, still = power(TAPPET, 2000)
    offset = TAPPET.replace(tappet_lobe_offset=2e-3)
    total, turning = power(offset, 2000)
    _, s = offset.bucket_rotation
    np.testing.assert_allclose(turning.intake.speed, s * still.intake.speed, rtol=1e-12)
    assert total < power(TAPPET, 2000)[0]
    assert power(TAPPET.replace(tappet_lobe_offset=0.0), 2000)[0] == power(TAPPET, 2000)[0]
    with pytest.raises(SpecError, match="not both"):
        ValveTrain.from_table({"tappet_lobe_offset_mm": 2.0, "tappet_rotation_1": 0.1})
    assert ValveTrain.from_table({"tappet_lobe_offset_mm": 2.0, "follower": "roller"}).bucket_rotation == (0.0, 1.0)
    with pytest.raises(SpecError, match="must stay on the tappet face"):
        ValveTrain.from_table({"tappet_lobe_offset_mm": 9.0})
