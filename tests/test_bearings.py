"""Journal bearings [T18 §4.2]: checks against closed forms, quadrature, finite differences and limits."""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from mechloss_casadi import backend
from mechloss_casadi.components import bearings as b
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine.dynamics import load_magnitude, main_bearing_split
from mechloss_casadi.errors import DataError, SpecError

BORE = 0.075
GEO = b.Bearings.from_table({}).resolved(BORE)
ROD = GEO.rod
K_EXACT = 16.0 / math.pi**2 - 1.0


def rhs_printed(eps):
    """[T18 Eq. 21] right side, typed from the paper (0.62 replaced by 16/π² − 1)."""
    return math.pi * eps / (1 - eps**2) ** 2 * np.sqrt(K_EXACT * eps**2 + 1)


def short_bearing_components(eps, mu, U, L, c):
    """Radial and tangential load of Ocvirk's short bearing (Hamrock, Schmid & Jacobson 2004,
    Fundamentals of Fluid Film Lubrication, ch. 13):
    W_r = μUL³ε²/(c²(1−ε²)²), W_t = πμUL³ε/(4c²(1−ε²)^1.5)."""
    w_r = mu * U * L**3 * eps**2 / (c**2 * (1 - eps**2) ** 2)
    w_t = math.pi * mu * U * L**3 * eps / (4 * c**2 * (1 - eps**2) ** 1.5)
    return w_r, w_t


# --- Table 4 geometry and the parameter section --------------------------------------------------------

def test_table4_rules_for_reference_bore():
    # Table 4: rod D = 0.7B, L = 0.28B, c = 0.0018B; main D = 0.6B, L = 0.24B, c = 0.0015B; z + 1 mains
    assert (ROD.diameter, ROD.length, ROD.clearance) == pytest.approx((0.0525, 0.021, 135e-6))
    assert (GEO.main.diameter, GEO.main.length, GEO.main.clearance) == pytest.approx((0.045, 0.018, 112.5e-6))
    assert (GEO.n_rod, GEO.n_main) == (4, 5)


def test_spec_overrides_and_ratio():
    spec = b.Bearings.from_table({"rod_clearance_um": 30.0, "main_clearance_ratio_1": 0.0005,
                                  "n_main_bearings": 3, "main_diameter_mm": 55.0})
    geo = spec.resolved(BORE, cylinders=2)
    assert geo.rod.clearance == pytest.approx(30e-6)
    assert geo.main.clearance == pytest.approx(0.0005 * BORE)
    assert geo.main.diameter == pytest.approx(0.055)
    assert (geo.n_rod, geo.n_main) == (2, 3)
    assert b.Bearings.from_table(spec.to_table()) == spec


@pytest.mark.parametrize(("table", "key"), [
    ({"rod_clearance_um": 0.0}, "rod_clearance_um"),
    ({"main_clearance_um": -5.0}, "main_clearance_um"),
    ({"rod_diameter_mm": 50.0, "rod_clearance_um": 600.0}, "rod_clearance_um"),
    ({"main_diameter_mm": 40.0, "main_length_mm": 80.0}, "main_length_mm"),
    ({"friction_law": "eq20"}, "friction_law"),
    ({"eps_max_1": 1.0}, "eps_max_1"),
])
def test_bad_spec_names_the_key(table, key):
    with pytest.raises(SpecError, match=key):
        b.Bearings.from_table(table)


def test_resolved_checks_derived_clearance_and_names_the_rule():
    # c = 0.004·75 mm = 300 µm on a 20 mm journal: c/r = 0.03 > 0.02, the clearance came from the ratio rule
    with pytest.raises(SpecError, match=r"main_clearance_um .*main_clearance_ratio_1 0.004·bore.*bore_mm = 75"):
        b.Bearings.from_table({"main_diameter_mm": 20.0, "main_clearance_ratio_1": 0.004}).resolved(BORE)


# --- Ocvirk: load number, eccentricity, attitude ---------------------------------------------------------

def test_published_check_values_at_eps_half():
    # Independent: short-bearing components at ε = 0.5; |W|c²/(μUL³) = 0.750381, φ = atan(W_t/W_r) = 53.680°
    mu, omega, (D, L, c) = 0.01, 300.0, (ROD.diameter, ROD.length, ROD.clearance)
    w_r, w_t = short_bearing_components(0.5, mu, omega * D / 2, L, c)
    F = math.hypot(w_r, w_t)
    assert F * c**2 / (mu * omega * D / 2 * L**3) == pytest.approx(0.750381, abs=5e-7)
    assert math.degrees(math.atan2(w_t, w_r)) == pytest.approx(53.680, abs=5e-4)
    W = b.load_number(F, mu, omega, D, L, c)
    assert pytest.approx(4 * 0.750381, rel=1e-6) == W      # Eq 21's left side is 4x that form
    eps = b.solve_eccentricity(W)
    assert eps == pytest.approx(0.5, abs=1e-13)
    assert math.degrees(b.attitude_angle(eps)) == pytest.approx(53.680, abs=5e-4)


def test_ocvirk_root_satisfies_eq21_after_four_steps():
    W = np.logspace(-4, 4, 401)
    eps = b.solve_eccentricity(W, newton_steps=4)
    assert np.max(np.abs(rhs_printed(eps) / W - 1)) < 1e-10
    for w in W[::50]:           # and equals an independent bracketing root
        assert eps[list(W).index(w)] == pytest.approx(brentq(lambda e, w=w: rhs_printed(e) - w, 0, 1 - 1e-12,
                                                             xtol=1e-15), abs=1e-12)


def test_declared_ocvirk_steps_reach_machine_precision_over_the_whole_load_range():
    """The model solves Eq 21 by exactly `OCVIRK_NEWTON_STEPS` steps (declared elementwise): every W in
    [W_MIN, W_MAX] must then be at machine precision — and one step fewer is not."""
    W = np.logspace(math.log10(b.W_MIN), math.log10(b.W_MAX), 20001)
    steps = b.OCVIRK_NEWTON_STEPS
    assert np.max(np.abs(b.ocvirk_residual(b.solve_ocvirk_v(W, steps), W))) < 1e-13
    assert np.max(np.abs(b.ocvirk_residual(b.solve_ocvirk_v(W, steps - 1), W))) > 1e-10


def test_ocvirk_root_up_to_eps_0999():
    eps_true = np.linspace(1e-4, 0.999, 300)
    eps = b.solve_eccentricity(rhs_printed(eps_true), newton_steps=4)
    assert np.max(np.abs(eps - eps_true)) < 1e-12


def test_residual_and_start_standalone():
    W = np.logspace(-4, 6, 50)
    v = b.solve_ocvirk_v(W)
    assert np.max(np.abs(b.ocvirk_residual(v, W))) < 1e-12
    # start limits: u0 -> W²/π² for W -> 0 (Eq 21 ~ πε, u ~ ε²)
    assert math.exp(b.ocvirk_start(1e-6)) == pytest.approx(1e-12 / math.pi**2, rel=1e-9)
    # for W -> ∞ the start in v approaches the exact root (offset in u stays bounded)
    v_big = b.solve_ocvirk_v(np.array([1e8]))
    assert abs(b.ocvirk_start(1e8) - v_big[0]) < 0.06


def test_eccentricity_from_v_in_open_interval():
    v = np.linspace(-40, 3.3, 200)
    eps = b.eccentricity_from_v(v)
    assert np.all((eps > 0) & (eps < 1))
    assert np.allclose(np.log(-np.log1p(-(eps**2))), v, atol=1e-9)


def test_deps_dW_from_casadi_matches_finite_difference_and_implicit():
    W = ca.SX.sym("W")
    f = ca.Function("f", [W], [ca.jacobian(b.solve_eccentricity(W), W)])
    for w in (1e-3, 0.3, 3.0, 50.0, 5e3):
        ad = float(f(w))
        h = 1e-6 * w
        fd = (b.solve_eccentricity(w + h) - b.solve_eccentricity(w - h)) / (2 * h)
        eps = b.solve_eccentricity(w)
        he = 1e-7 * (1 - eps)
        implicit = 2 * he / (rhs_printed(eps + he) - rhs_printed(eps - he))   # 1/(dW/dε)
        assert ad == pytest.approx(fd, rel=1e-6)
        assert ad == pytest.approx(implicit, rel=1e-6)


def test_load_number_regularisation_is_negligible_inside_its_range():
    # floor W_MIN = 1e-12 and cap W_MAX = 1e12: away from them the root is the exact one (rel. 1e-12)
    for w in (1e-8, 1e-6, 1e8, 1e11):
        exact = brentq(lambda e, w=w: rhs_printed(e) / w - 1, 0, 1 - 1e-15, xtol=1e-16, rtol=1e-15)
        assert b.solve_eccentricity(w) == pytest.approx(exact, rel=1e-12)


def test_zero_and_huge_load_stay_finite():
    eps = b.solve_eccentricity(np.array([0.0, 1e15]))
    assert eps[0] == pytest.approx(0.0, abs=1e-12)
    assert 1 - eps[1] > 1e-8 and np.isfinite(b.attitude_angle(eps)).all()
    W = ca.SX.sym("W")
    g = ca.Function("g", [W], [ca.jacobian(b.solve_eccentricity(W), W)])
    assert np.isfinite(float(g(0.0))) and np.isfinite(float(g(1e15)))


def test_attitude_and_film_limits():
    assert b.attitude_angle(0.0) == pytest.approx(math.pi / 2)       # light load: load ⟂ line of centres
    assert b.attitude_angle(1 - 1e-12) == pytest.approx(0.0, abs=1e-5)
    assert b.minimum_film_thickness(0.25, 40e-6) == pytest.approx(30e-6)


# --- friction force and power ----------------------------------------------------------------------------

def test_film_integral_equals_quadrature():
    for eps in (0.0, 0.3, 0.7, 0.95):
        ref, _ = quad(lambda t, e=eps: 1 / (1 + e * math.cos(t)), 0, 2 * math.pi, epsabs=1e-13)
        assert b.film_integral_j(eps) == pytest.approx(ref, rel=1e-10)


def test_petroff_limit_and_literal_ratio():
    mu, omega, (D, L, c) = 0.008, 209.4, (ROD.diameter, ROD.length, ROD.clearance)
    r = D / 2
    petroff = 2 * math.pi * mu * omega * r**2 * L / c      # Petroff 1883: τ = μωr/c over 2πrL
    assert b.bearing_friction_force(mu, omega, D, L, c, 0.0, 0.0) == pytest.approx(petroff, rel=1e-14)
    literal = b.bearing_friction_force(mu, omega, D, L, c, 0.0, 0.0, law="eq20_literal")
    assert literal / petroff == pytest.approx(4.0, rel=1e-14)    # docs/errata.md #2
    # a light load gives ε -> 0 and the friction tends to Petroff's
    t = b.bearing_traces(np.array([1e-2]), mu, omega, D, L, c)
    assert t.eps[0] < 1e-3
    assert t.friction_force[0] == pytest.approx(petroff, rel=1e-6)


def test_friction_at_eps_half_from_components():
    mu, omega, (D, L, c) = 0.01, 300.0, (ROD.diameter, ROD.length, ROD.clearance)
    F = math.hypot(*short_bearing_components(0.5, mu, omega * D / 2, L, c))
    # Eq 18 + Eq 19: shear π μ D² ω L/(2c√0.75) + pressure couple c·0.5·F·sin φ/D
    expected = math.pi * mu * D**2 * omega * L / (2 * c * math.sqrt(0.75)) \
        + c * 0.5 * F * math.sin(math.radians(53.68020)) / D
    t = b.bearing_traces(np.full(8, F), mu, omega, D, L, c)
    assert t.friction_force == pytest.approx(np.full(8, expected), rel=1e-6)
    p = b.bearing_power(np.full(8, F), mu, omega, D, L, c, CycleGrid(8))
    assert p.total == pytest.approx(expected * omega * D / 2, rel=1e-6)


def _reference_rod_load(grid: CycleGrid, peak: float, inertia_4000: float, rpm: float, lam: float):
    """Synthetic crank-pin load [N]: Gaussian gas pulse (peak at 10° ATDC, 25° wide) minus the reciprocating
    inertia (cos α + λ cos 2α) scaled from its 4000 rpm TDC value, along the rod (× 1/cos φ)."""
    a = grid.alpha
    a_c = np.where(a > 2 * np.pi, a - 4 * np.pi, a)
    gas = peak * np.exp(-0.5 * ((a_c - np.radians(10)) / np.radians(25)) ** 2)
    inertia = inertia_4000 * (rpm / 4000) ** 2 * (np.cos(a) + lam * np.cos(2 * a)) / (1 + lam)
    axial = gas - inertia
    return axial, axial * np.tan(np.arcsin(lam * np.sin(a)))


def test_reference_engine_plausibility():
    grid, rpm, mu = CycleGrid(720), 2000.0, 0.008
    omega, lam = rpm * math.pi / 30, 0.044 / 0.1368
    fx, fy = _reference_rod_load(grid, 20e3, 5e3, rpm, lam)
    dphi = omega * lam * np.cos(grid.alpha) / np.sqrt(1 - (lam * np.sin(grid.alpha)) ** 2)
    rod = b.bearing_power(load_magnitude(fx, fy, backend.NP), mu, b.rod_bearing_speed(omega, dphi),
                          **ROD.kwargs(), grid=grid)
    assert 0.05 < rod.traces.eps.min() < 0.2 and 0.9 < rod.peak_eps < 0.995
    assert 1e-6 < rod.min_film < 5e-6
    assert 10 < rod.total < 60                       # W per big end; Petroff alone at ε = 0 gives
    petroff = 2 * math.pi * mu * omega * (ROD.diameter / 2) ** 2 * ROD.length / ROD.clearance
    assert rod.total > petroff * omega * ROD.diameter / 2
    cyl = grid.firing_angles((1, 3, 4, 2))
    split = main_bearing_split(4)
    mx = np.column_stack([grid.delay(fx, x) for x in cyl]) @ split
    my = np.column_stack([grid.delay(fy, x) for x in cyl]) @ split
    mains = b.bearing_power(load_magnitude(mx, my, backend.NP), mu, omega, **GEO.main.kwargs(), grid=grid)
    assert mains.per_bearing.shape == (5,) and np.all((mains.per_bearing > 5) & (mains.per_bearing < 40))
    assert mains.per_bearing == pytest.approx(mains.per_bearing[::-1], rel=1e-9)   # symmetric crank


def test_heavy_load_low_viscosity_flags_contact():
    grid = CycleGrid(16)
    load = np.linspace(1e3, 2e6, 16)
    p = b.bearing_power(load, 1e-4, 50.0, **ROD.kwargs(), grid=grid, eps_max=0.95)
    assert np.isfinite(p.total) and p.total > 0
    assert bool(p.near_contact) and p.min_film > 0
    light = b.bearing_power(np.full(16, 100.0), 0.01, 300.0, **ROD.kwargs(), grid=grid)
    assert not bool(light.near_contact)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 1e5), min_size=8, max_size=8), st.floats(1e-3, 0.1), st.floats(10.0, 700.0),
       st.sampled_from(b.FRICTION_LAWS))
def test_power_nonnegative(loads, mu, omega, law):
    p = b.bearing_power(np.array(loads), mu, omega, **ROD.kwargs(), grid=CycleGrid(8), law=law)
    assert p.total >= 0 and np.all(p.traces.friction_power >= 0)


# --- kinematics of the big end ---------------------------------------------------------------------------

def test_rod_relative_speed_from_geometry():
    # crank pin at r(−sin θ, cos θ) (crank turns +ω), piston pin on the axis; the relative angular speed is
    # d/dt(crank angle − rod angle) of the absolute directions, by central differences in θ
    r, rod, omega = 0.044, 0.1368, 200.0
    theta = np.linspace(0, 2 * np.pi, 37)
    h = 1e-6

    def absolute_angles(t):
        pin = np.stack([-r * np.sin(t), r * np.cos(t)])
        piston = np.stack([np.zeros_like(t), r * np.cos(t) + np.sqrt(rod**2 - (r * np.sin(t)) ** 2)])
        rod_dir = piston - pin
        return np.arctan2(pin[1], pin[0]), np.arctan2(rod_dir[1], rod_dir[0])

    (c1, r1), (c0, r0) = absolute_angles(theta + h), absolute_angles(theta - h)
    def wrapped(d):
        return (d + np.pi) % (2 * np.pi) - np.pi

    rel_geom = omega * (wrapped(c1 - c0) - wrapped(r1 - r0)) / (2 * h)
    dphi = omega * r * np.cos(theta) / np.sqrt(rod**2 - (r * np.sin(theta)) ** 2)   # d/dt asin(r sin θ/l)
    assert b.rod_bearing_speed(omega, dphi) == pytest.approx(rel_geom, rel=1e-7)
    assert b.rod_bearing_speed(omega, dphi)[0] == pytest.approx(omega * (1 + r / rod))   # TDC: ω(1 + λ)
    assert b.rod_bearing_speed(omega, dphi, include_rod_rotation=False) == pytest.approx(np.full(37, omega))


def test_rod_speed_sign_matches_kinematics_module():
    from mechloss_casadi.engine.kinematics import Geometry, crank_slider
    geom = Geometry.from_table({})
    kin = crank_slider(geom, np.array([0.0, np.pi]), 100.0)
    lam = geom.crank_radius / geom.rod_length
    assert b.rod_bearing_speed(100.0, kin.rod_angular_velocity) == pytest.approx(
        [100.0 * (1 + lam), 100.0 * (1 - lam)])


# --- numpy == CasADi, errors, export ---------------------------------------------------------------------

@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_numpy_equals_casadi(sym):
    grid = CycleGrid(16)
    rng = np.random.default_rng(0)
    load = rng.uniform(0, 3e4, size=(16, 3))
    omega = 200 + 20 * np.sin(grid.alpha)
    ref = b.bearing_power(load, 0.008, omega, **ROD.kwargs(), grid=grid)
    F, w, mu = sym.sym("F", 16, 3), sym.sym("w", 16, 1), sym.sym("mu")
    p = b.bearing_power(F, mu, w, **ROD.kwargs(), grid=grid)
    f = ca.Function("bear", [F, w, mu], [p.per_bearing, p.total, p.traces.eps, p.peak_eps, p.near_contact])
    per, tot, eps, peak, flag = f(load, omega, 0.008)
    assert np.ravel(per.full()) == pytest.approx(ref.per_bearing, rel=1e-12)
    assert float(tot) == pytest.approx(ref.total, rel=1e-12)
    assert eps.full() == pytest.approx(ref.traces.eps, rel=1e-12)
    assert np.ravel(peak.full()) == pytest.approx(ref.peak_eps, rel=1e-12)
    assert np.ravel(flag.full()).astype(bool).tolist() == ref.near_contact.tolist()


def test_solver_code_generates(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                 # Function.generate writes to the working directory
    W = ca.SX.sym("W")
    f = ca.Function("ocvirk_eps", [W], [b.solve_eccentricity(W), ca.jacobian(b.solve_eccentricity(W), W)])
    name = f.generate("ocvirk_eps.c", {"with_header": True})
    assert "ocvirk_eps" in (tmp_path / name).read_text()


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"mu": -1e-3}, "mu"),
    ({"clearance": 0.0}, "clearance"),
    ({"clearance": -1e-5}, "clearance"),
    ({"omega": 0.0}, "omega"),
    ({"load": -5.0}, "load"),
])
def test_bad_inputs_name_the_argument(kwargs, field):
    args = {"load": 1e3, "mu": 0.008, "omega": 200.0, **ROD.kwargs()}
    args.update(kwargs)
    with pytest.raises(DataError, match=field):
        b.load_number(**args)


def test_bad_options_and_shapes():
    with pytest.raises(SpecError, match="friction law"):
        b.bearing_friction_force(0.008, 200.0, *ROD.kwargs().values(), 0.3, 1e3, law="eq20")
    for steps in (-1, True, 3.0):
        with pytest.raises(SpecError, match=re.escape(f"newton_steps = {steps!r}: must be an integer >= 0")):
            b.solve_eccentricity(1.0, newton_steps=steps)
    with pytest.raises(DataError, match="rows"):
        b.bearing_traces(np.ones(8), 0.008, np.full(9, 200.0), **ROD.kwargs())
    with pytest.raises(DataError, match="samples"):
        b.bearing_power(np.ones(8), 0.008, 200.0, **ROD.kwargs(), grid=CycleGrid(16))


def test_plots_smoke():
    import matplotlib.pyplot as plt

    from mechloss_casadi.plots.bearing import plot_bearing_orbit, plot_eccentricity_film
    grid = CycleGrid(72)
    fx, fy = _reference_rod_load(grid, 20e3, 5e3, 2000.0, 0.32)
    t = b.bearing_traces(load_magnitude(fx, fy, backend.NP), 0.008, 209.4, **ROD.kwargs())
    ax_eps, ax_h = plot_eccentricity_film(grid.alpha, t)
    assert ax_eps.get_ylabel().startswith("eccentricity") and len(ax_h.lines) == 1
    ax = plot_bearing_orbit(t.eps, np.arctan2(fy, fx), t.attitude)
    assert ax.name == "polar"
    with pytest.raises(DataError):
        plot_bearing_orbit(t.eps, np.zeros(3), np.zeros(3))
    plt.close("all")


def test_derivative_wrt_symbolic_clearance():
    # calibration/optimisation may make the clearance a decision variable: AD equals a central difference
    grid = CycleGrid(16)
    load = 2e4 * np.exp(-np.linspace(-2, 2, 16) ** 2)
    c = ca.MX.sym("c")
    p = b.bearing_power(load, 0.008, 209.4, ROD.diameter, ROD.length, c, grid=grid)
    f = ca.Function("f", [c], [p.total, ca.gradient(p.total, c), ca.mmin(p.traces.min_film)])
    c0, h = 40e-6, 1e-11
    value, grad, h_min = (float(x) for x in f(c0))
    fd = (float(f(c0 + h)[0]) - float(f(c0 - h)[0])) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-5)
    numeric = b.bearing_power(load, 0.008, 209.4, ROD.diameter, ROD.length, c0, grid)
    assert value == pytest.approx(numeric.total, rel=1e-12)
    assert 0 < h_min < c0
