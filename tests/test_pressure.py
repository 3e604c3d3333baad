"""Tests of mechloss_casadi.engine.pressure: IMEP against closed-form cycles, the generator against an ODE
solver and plausibility bands of the reference engine, the trace loader round trip and its errors."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mechloss_casadi import load_engine
from mechloss_casadi.engine import pressure as P  # noqa: N812
from mechloss_casadi.engine.kinematics import Geometry, crank_slider, cylinder_volume
from mechloss_casadi.errors import DataError, SpecError

GEOM = Geometry.from_table({})
COMB = P.CombustionModel.from_table({})
FULL = load_engine("tormos2018").full_load
RPM = 2.0 * math.pi / 60.0


def grid(n):
    return np.arange(n) * 4.0 * math.pi / n


def phi_of(alpha):
    return np.mod(alpha + 2.0 * math.pi, 4.0 * math.pi) - 2.0 * math.pi


def ideal_cycle(alpha, p1, n, dp_tdc, cutoff_rad):
    """Polytropic compression BDC→TDC, heat addition at TDC (jump dp_tdc, then constant pressure to
    ``cutoff_rad``), polytropic expansion to BDC, constant p1 over exhaust and intake. → (p, W_closed)."""
    phi = phi_of(alpha)
    V = cylinder_volume(GEOM, alpha)
    Vb, Vc = float(cylinder_volume(GEOM, math.pi)), GEOM.clearance_volume
    p2 = p1 * (Vb / Vc) ** n
    p3 = p2 + dp_tdc
    V3 = float(cylinder_volume(GEOM, cutoff_rad)) if cutoff_rad > 0 else Vc
    p4 = p3 * (V3 / Vb) ** n
    p = np.full_like(alpha, p1)
    comp = (phi >= -math.pi) & (phi < 0.0)
    heat = (phi >= 0.0) & (phi < cutoff_rad)
    expa = (phi >= cutoff_rad) & (phi <= math.pi)
    p[comp] = p1 * (Vb / V[comp]) ** n
    p[heat] = p3
    p[expa] = p3 * (V3 / V[expa]) ** n
    work = p3 * (V3 - Vc) + (p3 * V3 - p4 * Vb) / (n - 1.0) - (p2 * Vc - p1 * Vb) / (n - 1.0)
    return p, work


@pytest.mark.parametrize("cutoff_deg", [0.0, 20.0])
def test_imep_closed_form_cycles(cutoff_deg):
    # Otto (cutoff 0) and a limited-pressure (Seiliger) cycle from polytropes: closed-form work
    # W = p3(V3 − Vc) + (p3V3 − p4Vb)/(n−1) − (p2Vc − p1Vb)/(n−1). The pressure jumps at TDC/BDC
    # (where dV/dα = 0) and the kink at cut-off limit the rectangle rule to O(h²): 2e-4 at 7200 samples.
    alpha = grid(7200)
    p, work = ideal_cycle(alpha, 1e5, 1.35, 40e5, math.radians(cutoff_deg))
    assert P.imep(GEOM, alpha, p) == pytest.approx(work / GEOM.swept_volume, rel=2e-4)
    assert P.gross_imep(GEOM, alpha, p) == pytest.approx(work / GEOM.swept_volume, rel=2e-4)
    both = P.imep(GEOM, alpha, np.column_stack([p, 2 * p]))
    np.testing.assert_allclose(both, [work / GEOM.swept_volume, 2 * work / GEOM.swept_volume], rtol=2e-4)


def test_imep_spectral_for_smooth_trace():
    # p = p0 + p1 cos α: ∮ p dV = p1 ∮ cos α V'(α) dα, evaluated by scipy quadrature; 64 samples suffice.
    alpha = grid(64)
    p = 10e5 + 3e5 * np.cos(alpha)
    from scipy.integrate import quad
    ref = quad(lambda a: 3e5 * math.cos(a) * float(crank_slider(GEOM, a, 0.0).dvolume_dtheta), 0, 4 * math.pi,
               limit=200)[0]
    assert P.imep(GEOM, alpha, p) * GEOM.swept_volume == pytest.approx(ref, rel=1e-10)


def test_generator_matches_ode_solution():
    # Independent integration (solve_ivp) of dp/dφ = −n p V'/V + (n−1) Q'/V,
    # n = n_c + (n_e − n_c) x_b m_f/m_ref.
    speed, fuel, boost = 2000 * RPM, 40e-6, 2.0e5
    c = COMB
    q_tot = c.net_heat_release_fraction * fuel * c.lower_heating_value

    def xb(phi):
        return P.burned_fraction(c, np.atleast_1d(phi), speed, fuel)[0]

    def rhs(phi, p):
        k = crank_slider(GEOM, phi, 0.0)
        n = c.n_compression + (c.n_expansion - c.n_compression) * xb(phi) * min(fuel / c.reference_fuel, 1)
        h = 1e-6
        dq = q_tot * (xb(phi + h) - xb(phi - h)) / (2 * h)
        return [-n * p[0] * float(k.dvolume_dtheta) / float(k.volume) + (n - 1.0) * dq / float(k.volume)]

    check = np.radians([-90.0, -10.0, 0.0, 5.0, 10.0, 20.0, 60.0, 120.0])
    sol = solve_ivp(rhs, (c.ivc, c.evo), [boost], t_eval=check, rtol=1e-8, atol=1.0,
                    max_step=math.radians(1.0))
    p = P.synthetic_trace(GEOM, np.mod(check, 4 * math.pi), speed, fuel, boost, c)
    np.testing.assert_allclose(p, sol.y[0], rtol=2e-4)   # 0.1 °CA internal grid + linear interpolation


def test_motored_trace_zero_gross_and_pumping_net():
    # No fuel: compression and expansion along (nearly) the same polytrope, so the gross IMEP is the small
    # IVC/EVO asymmetry; the net IMEP is about −(p_ex − p_in) (pumping loop at constant exhaust and intake p).
    alpha = grid(1440)
    boost = 1.5e5
    p = P.synthetic_trace(GEOM, alpha, 2000 * RPM, 0.0, boost, COMB)
    gross, net = P.gross_imep(GEOM, alpha, p), P.imep(GEOM, alpha, p)
    pumping = (COMB.exhaust_to_boost_ratio - 1.0) * boost
    assert abs(gross) < 0.1e5
    assert net - gross == pytest.approx(-pumping, abs=0.05e5)
    v_ratio = float(cylinder_volume(GEOM, COMB.ivc)) / GEOM.clearance_volume
    assert p.max() == pytest.approx(boost * v_ratio**COMB.n_compression, rel=2e-3)


def test_reference_engine_map_plausible():
    # Bands: full load at 1750-2500 rpm p_max 140-165 bar and net IMEP 20-24 bar (BMEP 21.75 bar from 270 Nm
    # [T18 Table 1] + FMEP ~1 bar); whole map p_max 55-170 bar (< 250 bar sensor range, [T18 Table 2]),
    # p_max at 4-15 °CA ATDC, IMEP rising with load; indicated power at 3600 rpm above the rated 82 kW.
    df = P.map_summary(GEOM, COMB, FULL, [1000, 1500, 1750, 2000, 2500, 3000, 3600, 4000], [0.25, 0.5, 0.75, 1.0],
                       n_samples=720)
    assert list(df.columns) == ["speed_rpm", "load_pct", "fuel_mg_per_stroke", "boost_bar", "p_max_bar",
                                "angle_pmax_deg", "imep_bar"]
    plateau = df[(df.load_pct == 100.0) & df.speed_rpm.between(1750, 2500)]
    assert plateau.p_max_bar.between(140, 165).all() and plateau.imep_bar.between(20, 24).all()
    assert df.p_max_bar.between(55, 170).all() and df.angle_pmax_deg.between(4, 15).all()
    assert (df.groupby("speed_rpm").imep_bar.apply(lambda s: np.all(np.diff(s.to_numpy()) > 0))).all()
    rated = df[(df.load_pct == 100.0) & (df.speed_rpm == 3600)].imep_bar.iloc[0] * 1e5
    power = rated * GEOM.displacement * 3600 / 120
    assert 82e3 < power < 82e3 / 0.8


def test_rail_pressure_shortens_burn():
    alpha = grid(720)
    args = (GEOM, alpha, 2000 * RPM, 40e-6, 1.8e5, COMB)
    p_lo, p_hi = P.synthetic_trace(*args, rail_pressure=800e5), P.synthetic_trace(*args, rail_pressure=1800e5)
    assert p_hi.max() > p_lo.max() and P.imep(GEOM, alpha, p_hi) > P.imep(GEOM, alpha, p_lo)


def test_trace_continuous_periodic_positive():
    alpha = grid(1440)
    p = P.synthetic_trace(GEOM, alpha, 3000 * RPM, 45e-6, 2.2e5, COMB)
    assert np.all(np.isfinite(p)) and p.min() > 0.9 * 2.2e5
    jumps = np.abs(np.diff(np.append(p, p[0])))
    assert jumps.max() < 0.03 * p.max()   # no steps: largest 0.5 °CA change is during combustion
    ivc = round((math.degrees(COMB.ivc) % 720) * 2)
    assert p[ivc] == pytest.approx(2.2e5, rel=1e-6)


def test_indicated_power():
    alpha = grid(720)
    p = P.synthetic_trace(GEOM, alpha, 2000 * RPM, 40e-6, 1.8e5, COMB)
    power = P.indicated_power(GEOM, alpha, p, 2000 * RPM)
    assert power == pytest.approx(P.imep(GEOM, alpha, p) * GEOM.displacement * 2000 / 120, rel=1e-12)
    assert P.indicated_power(GEOM, alpha, np.column_stack([p] * 4), 2000 * RPM) == pytest.approx(power)


def test_load_functions():
    speed = 1750 * RPM
    fl = P.full_load_fuel_per_cycle(GEOM, FULL, speed, 42.5e6)
    # 270 Nm: brake work per cylinder 4π·270/4 J; η_b = 0.38 at 1750 rpm (interpolated), H_u = 42.5 MJ/kg
    assert fl == pytest.approx(4 * math.pi * 270 / 4 / (0.385 * 42.5e6), rel=5e-3)
    assert P.fuel_for_load(GEOM, FULL, speed, 0.5, 42.5e6) == pytest.approx(0.5 * fl)
    assert P.boost_for_load(FULL, speed, 0.0) == pytest.approx(P.P_AMBIENT)
    assert P.boost_for_load(FULL, speed, 1.0) == pytest.approx(2.25e5)
    with pytest.raises(DataError, match="load_fraction"):
        P.fuel_for_load(GEOM, FULL, speed, 1.5, 42.5e6)
    with pytest.raises(DataError, match="speed"):
        P.boost_for_load(FULL, -1.0, 0.5)


def test_imep_and_generator_input_errors():
    alpha = grid(720)
    with pytest.raises(DataError, match="shape"):
        P.imep(GEOM, alpha, np.ones(719))
    with pytest.raises(DataError, match="uniform"):
        P.imep(GEOM, alpha**1.01, np.ones(720))
    with pytest.raises(DataError, match="non-finite"):
        P.imep(GEOM, alpha, np.full(720, np.nan))
    with pytest.raises(DataError, match="boost_pressure"):
        P.synthetic_trace(GEOM, alpha, 200.0, 1e-5, -1.0, COMB)
    with pytest.raises(DataError, match="fuel_mass"):
        P.synthetic_trace(GEOM, alpha, 200.0, -1e-5, 1e5, COMB)


def test_combustion_section():
    assert COMB.to_table()["start_of_combustion_degCA"] == pytest.approx(-4.0)
    with pytest.raises(SpecError, match="start_of_combustion_degCA"):
        P.CombustionModel.from_table({"start_of_combustion_degCA": -170.0, "ivc_degCA": -150.0})
    with pytest.raises(SpecError, match="premixed_fraction"):
        P.CombustionModel.from_table({"premixed_fraction": 1.5})


@pytest.mark.parametrize("speed_rpm", [1000.0, 3000.0])
def test_burned_fraction_is_the_double_wiebe_written_out(speed_rpm):
    # x_b = β W(φ; soc, Δ_p, m_p) + (1 − β) W(φ; soc + δ, Δ_d, m_d), W = 1 − exp(−6.908 z^(m+1)), z = (φ − φ0)/Δ
    # (Heywood 1988 §9.2.1; Miyamoto et al. 1985), Δ_p = Δ_p,ref (n/n_ref)^0.3, Δ_d = Δ_d,ref (n/n_ref)^0.3
    # (m_f/m_ref)^0.5 — the documented defaults (premixed 12 %, 8 °CA, m 2; diffusion +2 °CA, 50 °CA, m 0.9)
    fuel, deg = 30e-6, math.radians(1.0)
    speed = (speed_rpm / 2000.0) ** 0.3
    d_p, d_d = 8 * deg * speed, 50 * deg * speed * (30.0 / 50.0) ** 0.5
    soc = -4 * deg

    def wiebe(phi, start, duration, m):
        z = max(phi - start, 0.0) / duration
        return 1.0 - math.exp(-6.908 * z ** (m + 1))

    phi = np.radians([-10.0, -1.0, 3.0, 10.0, 30.0, 60.0])
    expected = [0.12 * wiebe(f, soc, d_p, 2.0) + 0.88 * wiebe(f, soc + 2 * deg, d_d, 0.9) for f in phi]
    np.testing.assert_allclose(P.burned_fraction(COMB, phi, speed_rpm * RPM, fuel), expected, rtol=1e-12, atol=1e-15)


def test_map_summary_fuel_is_the_full_load_fuel_per_stroke_by_hand():
    # full-load fuel per cylinder and cycle m_f = 4π T/(z η_b H_u) (brake power T·ω over η_b H_u, ω/4π cycles per
    # second, z cylinders) at 2000 rpm from tormos2018's [full_load] (269.15625 N·m, η_b 0.39), 42.5 MJ/kg; loads
    # are fractions of it
    df = P.map_summary(GEOM, COMB, FULL, [2000], [0.5, 1.0], n_samples=720)
    full_mg = 4 * math.pi * 269.15625 / (4 * 0.39 * 42.5e6) * 1e6
    np.testing.assert_allclose(df.fuel_mg_per_stroke, [0.5 * full_mg, full_mg], rtol=1e-12)
