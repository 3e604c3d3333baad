"""Checks written for mutants that survived the mutmut runs (docs/testing.md lists each one).

Every check states its independent reference: the paper's fits written out, the documented CasADi/numpy
duality of the contact functions (any one argument symbolic), closed forms at a limit, or the documented
bad-input behaviour.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import tribology as tb
from mechloss_casadi.components.bearings import bearing_friction_force, ocvirk_rhs
from mechloss_casadi.components.coolant_pump import CoolantPump, coolant_pump_component
from mechloss_casadi.components.fuel_pump import FuelPump, fuel_pump_component
from mechloss_casadi.components.oil_pump import (
    OilPump,
    gallery_flow,
    gallery_pressure_drop,
    oil_circuit_components,
    oil_pressure_closed_form,
)
from mechloss_casadi.components.piston import (
    OilRing,
    PistonPack,
    SecondRing,
    TopRing,
    piston_component,
    piston_pack_forces,
    skirt_friction_force,
)
from mechloss_casadi.components.valvetrain import ValveTrain, valvetrain_power
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine.kinematics import Geometry, cylinder_volume
from mechloss_casadi.engine.spec import load_engine
from mechloss_casadi.engine.traces import complete_traces
from mechloss_casadi.errors import DataError, ModelError, SpecError
from mechloss_casadi.smooth import WIDTHS

#: a contact of the reference cam at a mid-flank load (SI): R, v_e, F_N, L, E′, μ, α
CONTACT = (0.012, 2.0, 600.0, 0.015, 2.05e11, 0.01, 1.6e-8)


def _eq36(lam: float) -> float:
    """[T18 Eq. 36] as printed."""
    return 1.47 * math.exp(-lam) + 0.0117 * lam**3 - 0.143 * lam**2 + 0.61 * lam - 0.93


def _eq37(lam: float) -> float:
    """[T18 Eq. 37] as printed."""
    return 2.26 * math.exp(-lam) + 0.03 * lam**3 - 0.31 * lam**2 + 1.172 * lam - 1.64


def _symbolic_in_each_argument(fun, args):
    """fun with argument i an SX symbol (the others numbers) evaluates to the all-numeric value, for every i."""
    numeric = float(np.asarray(fun(*args)).ravel()[0])
    for i, value in enumerate(args):
        x = ca.SX.sym("x")
        expr = fun(*args[:i], x, *args[i + 1:])
        assert isinstance(expr, ca.SX), (fun.__name__, i)
        got = float(ca.Function("f", [x], [expr])(value))
        assert got == pytest.approx(numeric, rel=1e-12), (fun.__name__, i)


@pytest.mark.parametrize("fun", [tb.dowson_higginson_film, tb.goksem_hargreaves_traction])
def test_line_contact_functions_accept_a_symbol_in_any_argument(fun):
    _symbolic_in_each_argument(fun, CONTACT)


def test_other_contact_functions_accept_a_symbol_in_any_argument():
    R, _, F, L, E, mu, a = CONTACT
    _symbolic_in_each_argument(tb.hertz_half_width, (F, R, E, L))
    _symbolic_in_each_argument(tb.composite_roughness, (0.3e-6, 0.2e-6))
    _symbolic_in_each_argument(tb.barus_viscosity, (mu, a, 4e8))
    _symbolic_in_each_argument(tb.capped_asperity_load, (300.0, F))
    _symbolic_in_each_argument(lambda A, lam, s: tb.asperity_load(A, lam, 0.055, s, 1e11), (6e-6, 1.2, 1e-3))


def test_asperity_defaults_are_exact_and_fits_are_the_papers():
    A, lam, rzs = 6e-6, 1.4, 0.055
    k_area = math.pi**2 * rzs**2 * A
    k_load = 16 * math.sqrt(2) / 15 * math.pi * rzs**2 * math.sqrt(1e-3) * 1e11 * A
    assert float(tb.asperity_area(A, lam, rzs)) == pytest.approx(k_area * float(tb.gt_F2(lam)), rel=1e-12)
    assert float(tb.asperity_area(A, lam, rzs, fit=True)) == pytest.approx(k_area * _eq36(lam), rel=1e-12)
    assert float(tb.asperity_load(A, lam, rzs, 1e-3, 1e11)) == pytest.approx(k_load * float(tb.gt_F52(lam)),
                                                                               rel=1e-12)
    assert float(tb.asperity_load(A, lam, rzs, 1e-3, 1e11, fit=True)) == pytest.approx(k_load * _eq37(lam),
                                                                                         rel=1e-12)
    assert abs(_eq36(lam) / float(tb.gt_F2(lam)) - 1) > 1e-3      # the fit differs: the branch is visible


def test_film_shear_default_is_the_limiting_model():
    tau_n, tau_lim = 5e7, 2e6 + 0.08 * 4e8          # Newtonian above the limit: the limit applies
    got = float(tb.film_shear_stress(1.0, tau_n * 1e-7, 1e-7, 4e8, 2e6, 0.08))
    assert got == pytest.approx(tau_lim, rel=1e-9)


def test_F52_finite_where_its_polynomial_variable_is_zero():
    """t = 5/c² − 1 = 0 at c = √5, i.e. λ = √5/2 (an interior point of the recurrence)."""
    lam = 0.5 * math.sqrt(5.0)
    assert math.isfinite(float(tb.gt_F52(lam))) and float(tb.gt_F52(lam)) > 0


def test_roller_offset_beyond_the_pitch_circle_is_refused():
    with pytest.raises(SpecError, match="follower_offset_mm"):
        ValveTrain.from_table({"follower": "roller", "follower_offset_mm": 30.0})


def test_roller_traction_is_disc_inertia_times_angular_acceleration():
    """I_f = ½ m R_f² (solid disc); tangential force I_f·(dω_f/dt)/R_f = ½ m R_f · ω_c² · d(ω_f/ω_c)/dβ."""
    grid = CycleGrid(360)
    vt = ValveTrain.from_table({"follower": "roller"})
    speed = 2500 * math.pi / 30
    _, tr = valvetrain_power(vt, grid.alpha, speed, 0.01, 1.6e-8, np.full((360, 4), 1.2e5), grid,
                             grid.firing_angles((1, 3, 4, 2)))
    from mechloss_casadi.components.valvetrain import contact_geometry

    geo = contact_geometry(vt, "intake", grid.cam_ratio * grid.alpha)
    omega_c = grid.cam_ratio * speed
    beta = grid.cam_ratio * grid.alpha
    step = beta[1] - beta[0]
    roller_rate = geo.contact / vt.roller_radius                  # ω_f/ω_c
    d_dbeta = (np.roll(roller_rate, -1) - np.roll(roller_rate, 1)) / (2 * step)
    expected = 0.5 * 0.010 * 9e-3 * omega_c**2 * d_dbeta
    np.testing.assert_allclose(tr.intake.roller_traction[:, 0], expected, rtol=1e-9, atol=1e-9)


def test_skirt_force_at_zero_speed_and_load_is_the_regularisation_floor():
    """With v = 0 and F_N = 0: c·√(π D μ · w_v · w_F), w_v = 1e-3 m/s, w_F = 1 N (documented widths)."""
    got = float(skirt_friction_force(0.01, 0.0, 0.0, 0.075))
    assert got == pytest.approx(2.5 * math.sqrt(math.pi * 0.075 * 0.01 * 1e-3 * 1.0), rel=1e-12)


def test_cylinder_volume_symbolic_equals_numeric():
    geom = Geometry.from_table({})
    theta = np.linspace(-math.pi, math.pi, 7)
    x = ca.SX.sym("theta", 7)
    f = ca.Function("v", [x], [cylinder_volume(geom, x)])
    np.testing.assert_allclose(np.asarray(f(theta)).ravel(), cylinder_volume(geom, theta), rtol=1e-14)
    v_tdc = geom.clearance_volume
    assert float(cylinder_volume(geom, 0.0)) == pytest.approx(v_tdc, rel=1e-12)
    assert float(cylinder_volume(geom, math.pi)) == pytest.approx(v_tdc * geom.compression_ratio, rel=1e-9)


def test_given_cylinder_pressure_is_kept_and_bad_values_are_named():
    spec = load_engine("tormos2018")
    grid = CycleGrid(72)
    points = pd.DataFrame({"point_id": ["a", "b"], "speed": [150.0, 300.0], "load": [0.5, 1.0],
                           "fuel": [1e-3, 3e-3], "p_rail": [1e8, 1.4e8]})
    given = np.full((2, 72, 4), 2.0e5)
    out = complete_traces(spec, grid, points, {"p_cyl": given, "p_v2": given, "p_v3": given})
    np.testing.assert_array_equal(out["p_cyl"], given)
    bad = given.copy()
    bad[1, 5, 2] = 0.0
    with pytest.raises(DataError, match="point b"):
        complete_traces(spec, grid, points, {"p_cyl": bad})


# ------------------------------------------------------------------ survivors of the second round (pumps, piston)
def _symbolic_in_each_argument_without_numpy_fallback(fun, args):
    """As `_symbolic_in_each_argument`, with CasADi's numpy-fallback FutureWarning an error inside the check
    (CasADi shows it once per process otherwise): a symbol in any one argument must take CasADi's own path."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        _symbolic_in_each_argument(fun, args)


def test_oil_circuit_closed_forms_accept_a_symbol_in_any_argument():
    oil = OilPump.from_table({})
    mu = 0.01                                                   # Pa·s
    _symbolic_in_each_argument_without_numpy_fallback(gallery_pressure_drop, (2e-4, mu, oil.k2, oil.k3))
    _symbolic_in_each_argument_without_numpy_fallback(gallery_flow, (2e5, mu, oil.k2, oil.k3))
    _symbolic_in_each_argument_without_numpy_fallback(lambda w, m: oil_pressure_closed_form(w, m, oil),
                                                      (2000 * 2 * math.pi / 60, mu))


def test_gallery_flow_inverts_eq57():
    # [T18 Eq. 57] Δp[bar] = (k₂ μ)^k₃ · V̇[l/min]^(2−k₃) solved by hand for V̇ at Δp = 2 bar
    oil, mu = OilPump.from_table({}), 0.01
    q_lpm = (2.0 / (oil.k2 * mu) ** oil.k3) ** (1.0 / (2.0 - oil.k3))
    assert gallery_flow(2e5, mu, oil.k2, oil.k3) == pytest.approx(q_lpm / 60e3, rel=1e-12)


def test_piston_forces_accept_a_symbol_in_mu_or_side_force_alone():
    # skirt [T18 Eqs 12–16] and the skirt contact pressure: CasADi's path for a symbol in any one argument
    _symbolic_in_each_argument_without_numpy_fallback(
        lambda mu, v, fn: skirt_friction_force(mu, v, fn, 0.075), (0.01, 5.0, 800.0))
    pack = PistonPack.from_table({})
    n = 4
    rng = np.random.default_rng(3)
    v, fs = rng.uniform(-10, 10, n), rng.uniform(-2e3, 2e3, n)
    p, p2, p3 = 5e6 + 0 * v, 2e5 + 0 * v, 1.2e5 + 0 * v

    def contact(fs_):
        return piston_pack_forces(pack, 0.075, 0.01, v, p, p2, p3, fs_, 1e5).skirt.contact_pressure

    import warnings
    x = ca.SX.sym("fs", n)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        expr = contact(x)
    assert isinstance(expr, ca.SX)
    np.testing.assert_allclose(np.asarray(ca.Function("f", [x], [expr])(fs)).ravel(),
                               np.sqrt(fs**2 + WIDTHS.force**2) / (math.pi * 0.075 * pack.skirt_length), rtol=1e-12)


def test_ring_sections_read_their_own_keys_eqs_7_8():
    top = TopRing.from_table({"height_mm": 1.2, "tangential_force_N": 12.0, "end_gap_mm": 0.3,
                              "back_pressure": "none"})
    assert (top.height, top.end_gap, top.back_pressure) == (pytest.approx(1.2e-3), pytest.approx(0.3e-3), "none")
    assert top.mounting_force == pytest.approx(2 * math.pi * 12.0, rel=1e-12)           # [T18 Eq. 7]
    second = SecondRing.from_table({"diametral_force_N": 20.0})
    assert second.mounting_force == pytest.approx(0.9 * math.pi * 20.0, rel=1e-12)      # [T18 Eq. 8]
    # defaults as documented: compression rings loaded from above, the oil ring's groove drained
    assert [r.from_table({}).back_pressure for r in (TopRing, SecondRing, OilRing)] == ["above", "above", "none"]
    assert [f.name for f in dataclasses.fields(OilRing)] == ["height", "tangential_force", "diametral_force",
                                                             "end_gap", "back_pressure"]
    with pytest.raises(SpecError, match="end_gap_mm"):
        TopRing.from_table({"end_gap_mm": 0.0})


def test_piston_pack_refuses_a_zero_bore_and_names_the_inputs():
    pack = PistonPack.from_table({})
    v = np.array([1.0, -1.0])
    with pytest.raises(DataError, match="bore"):
        piston_pack_forces(pack, 0.0, 0.01, v, 5e6 + 0 * v, 2e5 + 0 * v, 1.2e5 + 0 * v, 100.0 + 0 * v, 1e5)
    grid = CycleGrid(36, 4)
    sym = lambda name: ca.MX.sym(name, 36, 1)  # noqa: E731
    c = piston_component(pack, grid, 0.075, 1e5, 0.01, sym("v"), sym("fs"), sym("p"))
    assert [s.name for s in c.of_role("input")] == ["p_v2", "p_v3"]        # the blow-by solver's names


def test_pump_components_have_their_documented_parameter_and_output_names():
    # the names the docstrings promise and the model, calibration (free=...) and export address them by
    def names(c):
        return sorted(s.name for s in c.of_role("parameter")), sorted(c.outputs)

    oil = dict((c.name, names(c)) for c in oil_circuit_components(OilPump.from_table({}))[0])
    assert oil == {"oil_pump": (["efficiency", "k1"], ["dp", "flow", "power"]),
                   "oil_gallery": (["k2", "k3"], []), "oil_relief": (["conductance", "dp_max"], ["flow"])}
    assert names(coolant_pump_component(CoolantPump.from_table({}))) == (
        ["efficiency", "k1", "k2"], ["dp", "flow", "flow_used", "power"])
    assert names(fuel_pump_component(FuelPump.from_table({}))) == (["efficiency", "k1", "k2"], ["flow", "power"])
    assert names(fuel_pump_component(FuelPump.from_table({"mode": "jerk"}))) == (
        ["efficiency", "injection_pressure"], ["flow", "power"])
    assert names(fuel_pump_component(FuelPump.from_table({"mode": "conventional"}))) == (
        ["efficiency", "k1_conventional"], ["flow", "power"])


@pytest.mark.parametrize("eps", [0.1, 0.5, 0.8, 0.95])
def test_ocvirk_rhs_is_the_short_bearing_film_force(eps):
    # [T18 Eq. 21] right side = 4c²/(μUL³)·|W| with Ocvirk's radial and tangential short-bearing loads
    # W_r = μUL³ε²/(c²(1−ε²)²), W_t = πμUL³ε/(4c²(1−ε²)^1.5) (Hamrock, Schmid & Jacobson 2004, ch. 13)
    w_r = eps**2 / (1 - eps**2) ** 2
    w_t = math.pi * eps / (4 * (1 - eps**2) ** 1.5)
    assert ocvirk_rhs(eps) == pytest.approx(4 * math.hypot(w_r, w_t), rel=1e-12)


def test_bearing_friction_force_accepts_a_symbol_in_any_argument():
    # [T18 Eqs 18–19] at a mid-load point (SI): μ, ω, D, L, c, ε, F
    _symbolic_in_each_argument_without_numpy_fallback(
        bearing_friction_force, (0.01, 300.0, 0.05, 0.02, 4.5e-5, 0.6, 8e3))


def test_bearing_component_has_one_ocvirk_unknown_per_sample_and_the_documented_outputs():
    from mechloss_casadi.components.bearings import Bearings, bearing_component

    n, z = 36, 4
    sym = lambda name, cols: ca.MX.sym(name, n, cols)  # noqa: E731
    c = bearing_component(Bearings.from_table({}), CycleGrid(n, 4), 0.075, 0.01, sym("Fr", z), sym("wr", z),
                          sym("Fm", z + 1))
    assert c.name == "bearings" and sorted(c.outputs) == ["main_film", "power", "rod_film"]
    shapes = {s.name: s.sym.shape for s in c.of_role("variable")}
    assert shapes == {"rod_v": (n, z), "main_v": (n, z + 1)}                # Eq 21 per sample and bearing
    assert sorted(e.name for e in c.equations) == ["main_ocvirk", "rod_ocvirk"]


# ------------------------------------------------------------------ survivors of the third round (open list)
@pytest.mark.parametrize(("ring", "key", "low", "high"), [
    (TopRing, "tangential_force_N", 1.0, 1000.0), (OilRing, "tangential_force_N", 1.0, 1000.0),
    (SecondRing, "diametral_force_N", 1.0, 3000.0), (TopRing, "height_mm", 0.5, 8.0),
    (OilRing, "end_gap_mm", 0.05, 3.0)])
def test_ring_plausible_ranges_are_inclusive_and_refuse_just_beyond(ring, key, low, high):
    # the documented plausible ranges (docs/spec.md): both ends accepted, 1e-4 beyond refused by name
    for x in (low, high):
        ring.from_table({key: x})
    for x in ((1 - 1e-4) * low, (1 + 1e-4) * high):
        with pytest.raises(SpecError, match=f"{key} = .*not plausible"):
            ring.from_table({key: x})


def test_ring_back_pressure_takes_only_its_documented_choices():
    assert OilRing.from_table({"back_pressure": "above"}).back_pressure == "above"     # [T18] Fig. 4
    with pytest.raises(SpecError, match="back_pressure"):
        TopRing.from_table({"back_pressure": "below"})


def test_a_ring_force_below_one_newton_set_in_si_is_valid_eq_7():
    # Ring's own check is force > 0 (the TOML plausible range is the reader's, not the ring's): Eq 7 at 0.5 N
    ring = dataclasses.replace(TopRing.from_table({}), tangential_force=0.5)
    assert ring.mounting_force == pytest.approx(math.pi, rel=1e-12)
    with pytest.raises(SpecError, match="tangential_force_N"):
        dataclasses.replace(ring, tangential_force=0.0)


def test_coolant_pump_on_a_variable_drive_is_eq_51_at_the_chosen_flow():
    # a mechanical pump driven to V̇ on the same circuit (the optimiser's coolant-flow variable, which replaced
    # the affinity rescaling N_own·(V̇/V̇_own)³): N = k₁V̇³/η [T18 Eqs 48–49, 51], taken from the crankshaft
    from mechloss_casadi.acausal import System

    pump = CoolantPump.from_table({})
    hand = lambda q: pump.k1 * q**3 / pump.efficiency  # noqa: E731
    c = coolant_pump_component(pump, driven=True)
    assert sorted(s.name for s in c.of_role("parameter")) == ["efficiency", "k1"]
    f = System("c", [c]).to_function("cool")
    for flow in (0.5e-3, 2.2e-3):
        out = f(coolant_pump__flow=flow, coolant_pump__shaft__speed=300.0)      # the speed does not enter
        assert float(out["coolant_pump__power"]) == pytest.approx(hand(flow), rel=1e-12)
        assert float(out["coolant_pump__shaft__power"]) == pytest.approx(hand(flow), rel=1e-12)


@pytest.mark.parametrize(("mode", "key"), [("volume_control", "k1"), ("volume_control", "k2"),
                                           ("conventional", "k1_conventional")])
def test_fuel_pump_component_refuses_a_negative_constant_set_in_si(mode, key):
    # the component's parameter bounds (>= 0) guard programmatic edits that bypass the TOML reader
    pump = dataclasses.replace(FuelPump.from_table({"mode": mode}), **{key: -1e-8})
    with pytest.raises(ModelError, match=f"fuel_pump.{key} = .*outside its bounds"):
        fuel_pump_component(pump)


@pytest.mark.parametrize("include_rod_rotation", [True, False])
def test_bearing_component_rod_film_uses_the_speed_relative_to_the_rod_eye(include_rod_rotation):
    # the component solved numerically vs Ocvirk's Eq 21 solved by brentq at ω_rel = ω + dφ/dt (docs/errata.md
    # #10) written out: W = 8Fc²/(μ ω_rel D L³) = πε√(1 + (16/π² − 1)ε²)/(1 − ε²)², h_min = c(1 − ε)
    from scipy.optimize import brentq

    from mechloss_casadi.acausal import Component, System
    from mechloss_casadi.components.bearings import Bearings, bearing_component

    n, z, bore, mu, omega = 8, 1, 0.075, 0.01, 300.0
    section = Bearings.from_table({"include_rod_rotation": include_rod_rotation})
    src = Component("src")
    f_rod, w_rod, f_main = src.input("Fr", (n, z)), src.input("wr", (n, z)), src.input("Fm", (n, z + 1))
    comp = bearing_component(section, CycleGrid(n, 4), bore, mu, f_rod, w_rod, f_main)
    fun = System("one", [src, comp]).to_function("one", solver="rootfinder", max_iter=50, tol=1e-14)
    load = np.linspace(2e3, 3e4, n)[:, None]
    rate = 0.3 * omega * np.cos(np.linspace(0.0, 2 * np.pi, n, endpoint=False))[:, None]   # dφ/dt, λ = 0.3
    out = fun(src__Fr=load, src__wr=rate, src__Fm=np.hstack([load, load]), bearings__shaft__speed=omega)
    g = section.resolved(bore, z).rod
    speed = omega + rate.ravel() if include_rod_rotation else np.full(n, omega)
    k = 16 / math.pi**2 - 1
    eps = [brentq(lambda e, w=8 * F * g.clearance**2 / (mu * s * g.diameter * g.length**3):
                  math.pi * e * math.sqrt(1 + k * e**2) / (1 - e**2) ** 2 - w, 1e-12, 1 - 1e-12, xtol=1e-15)
           for F, s in zip(load.ravel(), speed, strict=True)]
    np.testing.assert_allclose(np.asarray(out["bearings__rod_film"]).ravel(), g.clearance * (1 - np.array(eps)),
                               rtol=1e-9)


def test_lift_table_end_mismatch_is_judged_by_the_sections_own_tolerance():
    # lift_table_tolerance_pct: a table whose last lift misses the first by 0.6 % of the peak passes the
    # default 1 % and is refused at 0.5 %
    vt = ValveTrain.from_table({})
    angle = np.linspace(0.0, 360.0, 721)
    h = 1e3 * vt.lift_law("intake")(np.radians(angle))[0]
    h[-1] = h[0] + 0.006 * h.max()
    table = {"intake_lift_table_cam_deg": list(angle), "intake_lift_table_mm": list(h)}
    ValveTrain.from_table(table)
    with pytest.raises(SpecError, match="not periodic"):
        ValveTrain.from_table({**table, "lift_table_tolerance_pct": 0.5})


def test_valvetrain_total_is_eq_47_of_its_contact_traces():
    # N_fr,valv = (N_IV Σ_k ⟨P_int,k⟩ + N_EV Σ_k ⟨P_exh,k⟩)/z [T18 Eq. 47] from the per-contact cycle means
    vt, grid = ValveTrain.from_table({}), CycleGrid(360)
    firing = grid.firing_angles((1, 3, 4, 2))
    p = 1e5 + 4e6 * np.exp(-((grid.alpha[:, None] - firing[None, :] + np.pi) % (4 * np.pi) - np.pi) ** 2)
    total, traces = valvetrain_power(vt, grid.alpha, 300.0, 0.01, 1.6e-8, p, grid, firing)
    by_hand = (vt.n_intake_valves * np.sum(traces.intake.mean_power)
               + vt.n_exhaust_valves * np.sum(traces.exhaust.mean_power)) / 4
    assert traces.total_power == pytest.approx(by_hand, rel=1e-12) and total == pytest.approx(by_hand, rel=1e-12)


def test_valvetrain_component_power_equals_the_function_on_numbers():
    # the acausal component (symbolic μ, p_cyl, speed) evaluated at numbers = valvetrain_power on the numbers
    from mechloss_casadi.acausal import Component, System
    from mechloss_casadi.components.valvetrain import valvetrain_component

    vt, grid = ValveTrain.from_table({}), CycleGrid(180)
    firing = grid.firing_angles((1, 3, 4, 2))
    src = Component("src")
    mu, p_sym = src.input("mu"), src.input("p", (180, 4))
    comp = valvetrain_component(vt, grid, mu, 1.6e-8, p_sym, firing)
    fun = System("one", [src, comp]).to_function("one")
    p = 1e5 + 4e6 * np.exp(-((grid.alpha[:, None] - firing[None, :] + np.pi) % (4 * np.pi) - np.pi) ** 2)
    out = fun(src__mu=0.01, src__p=p, valvetrain__shaft__speed=300.0)
    expected, _ = valvetrain_power(vt, grid.alpha, 300.0, 0.01, 1.6e-8, p, grid, firing)
    assert float(out["valvetrain__power"]) == pytest.approx(expected, rel=1e-12)


def test_orifice_flow_falls_linearly_to_zero_in_the_last_band_of_pressure_ratio():
    # Heywood 1988 App. C (C.8–C.9): ṁ = C_d A p_up/√(RT)·√(2γ/(γ−1)·(r^(2/γ) − r^((γ+1)/γ))), ramped linearly
    # to 0 over the last `linear_band` of r = p_down/p_up: half-way (r = 1 − band/2) it is half the value at 1 − band
    from mechloss_casadi.engine.blowby import orifice_mass_flow

    A, T, cd, g, band, p_up = 2e-7, 400.0, 0.8, 1.4, 1e-3, 3e5
    r = 1 - band
    edge = cd * A * p_up / math.sqrt(287.0 * T) * math.sqrt(2 * g / (g - 1) * (r ** (2 / g) - r ** ((g + 1) / g)))
    half = orifice_mass_flow(p_up, (1 - band / 2) * p_up, A, T, cd, g, linear_band=band)
    assert float(half) == pytest.approx(0.5 * edge, rel=1e-12)


def test_naturally_aspirated_full_load_boost_is_ambient_at_every_speed():
    # no boost_bar in [full_load]: the intake pressure is the ambient 101325 Pa, one value per speed
    from mechloss_casadi.engine.pressure import FullLoad

    full = FullLoad.from_table({"speeds_rpm": [1000.0, 3000.0], "torque_Nm": [20.0, 25.0],
                                "brake_efficiency_1": [0.3, 0.32]})
    got = full.boost_at(np.array([150.0, 250.0, 300.0]))
    assert got.dtype == float and got.tolist() == [101325.0] * 3


def test_cylinder_angles_of_a_symbolic_crank_angle_are_the_numeric_ones():
    # θ_k = α − α_TDC,k with the firing order 1-3-4-2 written out: TDC of cylinders 1, 2, 3, 4 at 0, 540, 180, 360°
    from mechloss_casadi.engine.dynamics import cylinder_angles

    geom, alpha = Geometry.from_table({}), np.linspace(0.0, 4 * np.pi, 16, endpoint=False)
    a = ca.SX.sym("a", 16, 1)
    theta = ca.Function("f", [a], [cylinder_angles(geom, a, True)])(alpha).full()
    np.testing.assert_allclose(theta, alpha[:, None] - np.radians([0.0, 540.0, 180.0, 360.0])[None, :], atol=1e-15)


def test_calibration_solver_cache_keeps_the_newest_sixteen():
    # a bounded cache: after 18 distinct solvers (Ipopt options differ) 16 remain, the two oldest evicted, and a
    # fit with the newest options still gives the weighted lstsq answer
    from mechloss_casadi import calibration as cal
    from mechloss_casadi.model import COMPONENTS as ALL

    rng = np.random.default_rng(5)
    m = 8
    raw = np.zeros((m, len(ALL)))
    raw[:, :6] = rng.uniform([300, 400, 200, 100, 300, 50], [900, 1200, 600, 400, 900, 150], (m, 6))
    speed = rng.uniform(100.0, 400.0, m)
    truth = np.array([0.9, 2e-4, 1.2, 0.8])
    y = raw[:, 0] * (truth[0] + truth[1] * speed) + raw[:, 1] * truth[2] + raw[:, 2] * truth[3] + raw[:, 3:6].sum(1)
    cal._SOLVERS.clear()
    keys = []
    for i in range(18):
        result = cal.fit_factors(raw, speed, y, 0.01 * y, options=cal.CalibrationOptions(ipopt={"max_iter": 200 + i}))
        keys.append(repr(sorted({"max_iter": 200 + i}.items())))
    held = [k[2] for k in cal._SOLVERS]
    assert len(held) == 16 and held == keys[2:]
    np.testing.assert_allclose([result.value(n) for n in ("k1_pis", "k2_pis", "k_bear", "k_valv")], truth, rtol=1e-6)


def test_pump_fits_keep_the_given_section_and_name_bad_columns():
    # calibrate_fuel_pump returns the given section with k1, k2 replaced (η and the unit reading kept);
    # calibrate_coolant_pump names the column with a non-finite value
    from mechloss_casadi import calibration as cal
    from mechloss_casadi.components.fuel_pump import fuel_volume_flow_volume_control

    spec = dataclasses.replace(FuelPump.from_table({}), efficiency=0.45)
    mf = np.linspace(0.3e-3, 4e-3, 9)
    q = fuel_volume_flow_volume_control(mf, 1.3 * spec.k1, 0.7, spec.mass_flow_scale)
    with pytest.warns(cal.IdentifiabilityWarning):
        _, fitted = cal.calibrate_fuel_pump(mf, q, spec)
    assert fitted.efficiency == 0.45 and fitted.k2 == pytest.approx(0.7, rel=1e-6)
    w = np.linspace(100.0, 400.0, 6)
    with pytest.raises(DataError, match=r"^flow: 1 non-finite"):
        cal.calibrate_coolant_pump(w, np.where(w > 350, np.nan, 1e-5 * w), 1e4 * w)


def test_eq65_fit_reports_its_table_failures_and_bad_options():
    # the residual table's documented columns; an Ipopt stop carries Ipopt's status and iteration count; an
    # unknown fit mode is refused naming the choices
    from mechloss_casadi import calibration as cal
    from mechloss_casadi.errors import SolverError
    from mechloss_casadi.model import COMPONENTS as ALL

    rng = np.random.default_rng(9)
    raw = np.zeros((8, len(ALL)))
    raw[:, :6] = rng.uniform(100.0, 900.0, (8, 6))
    speed = rng.uniform(100.0, 400.0, 8)
    y = raw[:, 0] * (0.9 + 2e-4 * speed) + raw[:, 1] * 1.2 + raw[:, 2] * 0.8 + raw[:, 3:6].sum(1)
    result = cal.fit_factors(raw, speed, y * (1 + 0.01 * rng.standard_normal(8)), 0.01 * y)
    documented = {"id", "measured", "modelled", "residual", "sigma", "weighted_residual", "relative_error"}
    assert result.residuals.columns[0] == "id" and documented <= set(result.residuals.columns)
    with pytest.raises(SolverError) as err:
        cal.fit_factors(raw, speed, 1.3 * y, 0.01 * y, options=cal.CalibrationOptions(ipopt={"max_iter": 1}))
    assert err.value.stats == {"return_status": "Maximum_Iterations_Exceeded", "iter_count": 1}
    with pytest.raises(SpecError, match=r"fit_factors takes one of \["):
        cal.fit_factors(raw, speed, y, 0.01 * y, fit="bogus")
