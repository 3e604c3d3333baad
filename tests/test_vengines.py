"""V engines: bank geometry and firing, bank B's kinematics from the engine frame, the classical V-twin primary
force, a V6 and the 3-cylinder engine evaluated from Python and from `mechloss evaluate`."""

import math

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi.cli import main
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine.dynamics import Masses, main_bearing_loads
from mechloss_casadi.engine.kinematics import Geometry
from mechloss_casadi.errors import SpecError
from mechloss_casadi.points import points_from_frame

GRID = CycleGrid(n_samples=720)
MASSES = Masses.from_table({})
OMEGA = 3000 * math.pi / 30
SAMPLES = "180"


def v_geometry(bank_deg: float, firing_deg: list[float], pins: str = "shared", **extra) -> Geometry:
    z = len(firing_deg)
    order = [int(k) + 1 for k in np.argsort(firing_deg, kind="stable")]
    return Geometry.from_table({"cylinders": z, "layout": "v", "bank_angle_deg": bank_deg, "crank_pins": pins,
                                "firing_order": order, "firing_angles_deg": firing_deg, **extra})


#: 90° V6 with shared pins: odd firing 90/150 °CA (the crank of the first 90° V6 engines)
ODD_V6 = [0.0, 480.0, 240.0, 90.0, 570.0, 330.0]


def test_v6_builtin_crank_has_three_throws_split_by_30_degrees():
    g = load_engine("v6").geometry
    assert (g.layout, g.crank_throws, g.banks) == ("v", 3, 2)
    # even firing every 120° in the order 1-4-3-6-2-5
    np.testing.assert_allclose(np.degrees(g.firing_angles), [0, 480, 240, 120, 600, 360], atol=1e-12)
    # throws at 0/120/240°, bank B's pin 30° behind bank A's on the same throw: 120° − 90° (firing − bank offset)
    np.testing.assert_allclose(np.degrees(g.crank_pin_angles), [0, 120, 240, 30, 150, 270], atol=1e-9)
    assert load_engine("v6").bearings.resolved(g.bore, g.cylinders, g.crank_throws).n_main == 4


@pytest.mark.parametrize(("table", "message"), [
    ({"cylinders": 6, "layout": "v", "bank_angle_deg": 90.0, "firing_order": [1, 4, 3, 6, 2, 5]},
     r"cylinders 1 and 4 share crank pin 1 .* bank_angle = 90 deg .* put it 120 deg"),
    ({"cylinders": 3, "layout": "v", "bank_angle_deg": 60.0, "firing_order": [1, 2, 3]}, "even number"),
    ({"cylinders": 4, "layout": "v", "firing_order": [1, 3, 4, 2]}, "bank_angle_deg"),
    ({"bank_angle_deg": 60.0}, "only for layout = 'v'"),
    ({"firing_order": [1, 3, 4, 2], "firing_angles_deg": [0.0, 180.0, 360.0, 540.0]},
     r"fire in the order \[1, 2, 3, 4\]"),
    ({"firing_angles_deg": [10.0, 180.0, 360.0, 540.0]}, "cylinder 1 first at 0"),
    ({"cylinders": 2, "firing_order": [1, 2], "firing_angles_deg": [0.0, 800.0]}, "720"),
])
def test_inconsistent_v_layouts_are_refused(table, message):
    with pytest.raises(SpecError, match=message):
        Geometry.from_table(table)


def _engine_frame_position(g: Geometry, alpha: np.ndarray, k: int) -> np.ndarray:
    """Piston k's distance from TDC from the engine-frame geometry alone: crank pin of cylinder k at
    r(−sin χ, cos χ) with χ = α + γ_1 − δ_k (cylinder 1 at TDC at α = 0), projected on cylinder k's axis."""
    r, L = g.crank_radius, g.rod_length
    gamma, delta = g.axis_angles, g.crank_pin_angles
    chi = alpha + gamma[0] - delta[k]
    pin = r * np.stack([-np.sin(chi), np.cos(chi)])
    axis = np.array([-np.sin(gamma[k]), np.cos(gamma[k])])
    across = np.array([np.cos(gamma[k]), np.sin(gamma[k])])
    along, lateral = axis @ pin, across @ pin
    return (L + r) - (along + np.sqrt(L**2 - lateral**2))


@pytest.mark.parametrize("geometry", [
    pytest.param(lambda: v_geometry(90.0, ODD_V6), id="90deg-V6-shared-pins"),
    pytest.param(lambda: load_engine("v6").geometry, id="v6-split-pins"),
    pytest.param(lambda: v_geometry(60.0, [0.0, 420.0]), id="60deg-twin"),
])
def test_each_piston_follows_its_crank_pin_in_the_engine_frame(geometry):
    g = geometry()
    p = np.full((GRID.n_samples, g.cylinders), 1e5)
    kin = main_bearing_loads(g, MASSES, GRID.alpha, OMEGA, p).cylinders.kinematics
    for k in range(g.cylinders):
        np.testing.assert_allclose(kin.position[:, k], _engine_frame_position(g, GRID.alpha, k), atol=1e-12)


def test_bank_b_on_a_shared_pin_is_bank_a_shifted_by_the_bank_angle():
    g = v_geometry(90.0, ODD_V6)
    p = np.full((GRID.n_samples, 6), 1e5)
    kin = main_bearing_loads(g, MASSES, GRID.alpha, OMEGA, p).cylinders.kinematics
    shift = GRID.shift_samples(math.radians(90.0))
    for a in range(3):
        np.testing.assert_allclose(kin.position[:, a + 3], np.roll(kin.position[:, a], shift), atol=1e-14)
        np.testing.assert_allclose(kin.velocity[:, a + 3], np.roll(kin.velocity[:, a], shift), atol=1e-10)


def _first_harmonics(g: Geometry) -> tuple[np.ndarray, complex, complex]:
    """Total main-bearing force F_x + iF_y without gas (inertia only) and its forward/backward first harmonic
    over one crank revolution (F = A⁺e^{iχ} + A⁻e^{−iχ} + other harmonics, χ = α)."""
    grid = CycleGrid(n_samples=720, strokes=2)        # one revolution: inertia forces repeat every turn
    p = np.full((grid.n_samples, g.cylinders), 1e5)
    loads = main_bearing_loads(g, MASSES, grid.alpha, OMEGA, p, p_crankcase=1e5)
    total = loads.main_x.sum(axis=1) + 1j * loads.main_y.sum(axis=1)
    forward = np.mean(total * np.exp(-1j * grid.alpha))
    backward = np.mean(total * np.exp(1j * grid.alpha))
    return total, forward, backward


@pytest.mark.parametrize("bank_deg", [45.0, 60.0, 90.0, 120.0])
def test_v_twin_primary_force_with_one_crank_pin(bank_deg):
    # Each cylinder's force is a function of its own crank angle along axes fixed in its own frame; with one
    # pin, bank B's angle lags by the bank angle β as its axis turns by β. The first harmonic's forward part
    # then adds unchanged and the backward parts add with a phase 2β: |A⁻_V| = 2|cos β|·|A⁻_single| (Taylor 1985,
    # Vol. 2, ch. 8: the primary force of a 90° V-twin is a constant vector turning with the crank).
    twin = v_geometry(bank_deg, [0.0, bank_deg], strokes=2)
    single = Geometry.from_table({"cylinders": 1, "firing_order": [1], "strokes": 2})
    _, fwd_v, bwd_v = _first_harmonics(twin)
    _, fwd_1, bwd_1 = _first_harmonics(single)
    assert abs(fwd_v) == pytest.approx(2 * abs(fwd_1), rel=1e-12)
    assert abs(bwd_v) == pytest.approx(2 * abs(math.cos(math.radians(bank_deg))) * abs(bwd_1), abs=1e-9 * abs(fwd_1))
    if bank_deg == 90.0:
        # classical 90° V-twin: rotating + primary reciprocating force = (m_rec + 2 m_rot)·r·ω², constant; the rod's
        # lateral force adds O(λ²) (λ = r/l = 0.32 here) to the first harmonic
        lam = single.crank_radius / single.rod_length
        classical = (MASSES.reciprocating + 2 * MASSES.rotating) * single.crank_radius * OMEGA**2
        assert abs(fwd_v) == pytest.approx(classical, rel=lam**2 / 2)
        assert abs(bwd_v) < 1e-12 * classical


def test_long_rod_90_degree_twin_has_the_classical_primary_force():
    # with l = 10 r the rod's angularity terms are λ² = 1 %: the first harmonic is the classical primary force
    table = {"cylinders": 2, "layout": "v", "bank_angle_deg": 90.0, "strokes": 2, "firing_order": [1, 2],
             "firing_angles_deg": [0.0, 90.0], "rod_length_mm": 440.0}
    g = Geometry.from_table(table)
    _, forward, _ = _first_harmonics(g)
    classical = (MASSES.reciprocating + 2 * MASSES.rotating) * g.crank_radius * OMEGA**2
    assert abs(forward) == pytest.approx(classical, rel=0.01 / 2)
    assert abs(abs(forward) / classical - 1) > 1e-4         # ... and the λ² term is there, not dropped


def test_rod_loads_per_rod_and_mains_from_both_banks():
    g = load_engine("v6").geometry
    base_p = np.full((GRID.n_samples, 6), 1e5)
    base = main_bearing_loads(g, MASSES, GRID.alpha, OMEGA, base_p)
    assert base.main_x.shape == (GRID.n_samples, 4)
    # fire one cylinder at a time: its gas force acts along its own axis (bank A −45°, bank B +45° from the
    # vertical) on the two mains either side of its throw (cylinders 1-3 and 4-6 on throws 1-3), half each
    for k, throw, lean in ((0, 0, -45.0), (3, 0, 45.0), (4, 1, 45.0), (2, 2, -45.0)):
        p = base_p.copy()
        p[:, k] += 60e5 * np.exp(-(np.angle(np.exp(1j * (GRID.alpha - g.firing_angles[k]))) / 0.3) ** 2)
        loads = main_bearing_loads(g, MASSES, GRID.alpha, OMEGA, p)
        peak = int(np.argmax(p[:, k]))
        gas = (p[peak, k] - 1e5) * g.piston_area
        axis = np.array([-math.sin(math.radians(lean)), math.cos(math.radians(lean))])   # toward the head
        want = np.zeros((2, 4))
        want[:, [throw, throw + 1]] = -0.5 * gas * axis[:, None]
        got = np.stack([loads.main_x[peak] - base.main_x[peak], loads.main_y[peak] - base.main_y[peak]])
        np.testing.assert_allclose(got, want, atol=1e-6 * gas)
        # each rod has its own big-end load; the other five are unchanged
        others = [j for j in range(6) if j != k]
        np.testing.assert_allclose(loads.crank_pin_load[:, others], base.crank_pin_load[:, others], rtol=1e-12)
    # CasADi gives the same loads
    w, p_sym = ca.MX.sym("w"), ca.MX.sym("p", GRID.n_samples, 6)
    sym = main_bearing_loads(g, MASSES, GRID.alpha, w, p_sym)
    f = ca.Function("f", [w, p_sym], [sym.main_x, sym.main_y, sym.crank_pin_load])
    for got, want in zip(f(OMEGA, p), (loads.main_x, loads.main_y, loads.crank_pin_load), strict=True):
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-8)


# ------------------------------------------------------------------------------------------ whole engines
FRAME = pd.DataFrame({"speed_rpm": [1000.0, 2000.0, 4000.0], "load_pct": [50.0, 100.0, 75.0]})


@pytest.fixture(scope="module")
def evaluated():
    out = {}
    for name in ("v6", "tormos2018"):
        spec = load_engine(name)
        points = points_from_frame(FRAME, spec)
        out[name] = spec, EngineLossModel(spec, ModelOptions(n_samples=180)).evaluate(points)
    return out


def test_v6_friction_is_the_sum_of_its_parts_and_plausible(evaluated):
    spec, res = evaluated["v6"]
    _, ref = evaluated["tormos2018"]
    np.testing.assert_allclose(res["N_fr"], res[["piston", "bearings", "valvetrain"]].sum(axis=1), rtol=1e-12)
    # same cylinder unit at the same BMEP: the piston pack and valve train are those of the inline-4 per cylinder
    for part in ("piston", "valvetrain"):
        np.testing.assert_allclose(res[part] / 6, ref[part] / 4, rtol=1e-9)
    # bearings: 6 big ends + 4 mains carrying two rods each, against 4 + 5; friction FMEP 1-2.5 bar
    assert np.all(res["bearings"] / ref["bearings"] > 1.0) and np.all(res["bearings"] / ref["bearings"] < 1.5)
    fmep = res["N_fr"] / (spec.geometry.displacement * res["speed"] / (4 * math.pi))
    assert np.all((fmep > 0.8e5) & (fmep < 2.5e5))
    assert res["main_film_min"].gt(0).all()


@pytest.mark.parametrize("engine", ["v6", "inline3"])
def test_v6_and_three_cylinder_evaluate_from_the_command_line(engine, tmp_path):
    points = tmp_path / "points.csv"
    FRAME.assign(point_id=["a", "b", "c"]).to_csv(points, index=False)
    out = tmp_path / "eval"
    assert main(["evaluate", "--engine", engine, "--points", str(points), "--out", str(out),
                 "--samples", SAMPLES]) == 0
    table = pd.read_csv(out / "points_SI.csv")
    spec = load_engine(engine)
    direct = EngineLossModel(spec, ModelOptions(n_samples=int(SAMPLES))).evaluate(points_from_frame(FRAME, spec))
    np.testing.assert_allclose(table["N_total_W"], direct["N_total"], rtol=1e-9)
