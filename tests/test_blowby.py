"""Blow-by labyrinth against closed forms (isentropic orifice), an independent steady state, scipy ODE."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from mechloss_casadi import compiled as cm
from mechloss_casadi.components.piston import PistonPack
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine import blowby as bb
from mechloss_casadi.errors import DataError, SpecError

PACK = PistonPack.from_table({})
BB = bb.BlowBy.from_table({})
R, T, CD, GAMMA = 287.0, BB.gas_temperature, BB.discharge_coefficient, BB.heat_capacity_ratio


def closed_form(p0, p, area, gamma=GAMMA):
    """Isentropic nozzle, Heywood 1988 App. C: unchoked (C.8) and choked (C.9), written independently."""
    crit = (2 / (gamma + 1)) ** (gamma / (gamma - 1))
    if p / p0 <= crit:
        return CD * area * p0 * math.sqrt(gamma / (R * T)) * (2 / (gamma + 1)) ** ((gamma + 1) / (2 * (gamma - 1)))
    return (CD * area * p0 / math.sqrt(R * T) * (p / p0) ** (1 / gamma)
            * math.sqrt(2 * gamma / (gamma - 1) * (1 - (p / p0) ** ((gamma - 1) / gamma))))


def synthetic_cylinder(grid, p_max=150e5):
    """Analytic pulsed trace: compression bump + combustion peak after firing TDC (α = 0), 1 bar floor."""
    phi = (grid.alpha + math.pi) % (4 * math.pi) - math.pi
    return 1e5 + 60e5 * np.exp(-(phi / 0.6) ** 2) + (p_max - 61e5) * np.exp(-((phi - 0.2) / 0.45) ** 2)


@pytest.mark.parametrize("ratio", [0.05, 0.3, 0.52, 0.6, 0.9, 0.99])
def test_orifice_equals_closed_form_choked_and_unchoked(ratio):
    area, p0 = 1e-7, 80e5
    got = bb.orifice_mass_flow(np.array([p0]), np.array([ratio * p0]), area, T, CD, GAMMA)[0]
    assert got == pytest.approx(closed_form(p0, ratio * p0, area), rel=1e-12)
    back = bb.orifice_mass_flow(np.array([ratio * p0]), np.array([p0]), area, T, CD, GAMMA)[0]
    assert back == pytest.approx(-got, rel=1e-15)


def test_orifice_linear_band_only_near_equal_pressures():
    p0 = 10e5
    exact = bb.orifice_mass_flow(np.array([p0]), np.array([0.9995 * p0]), 1e-7, T, CD, GAMMA, linear_band=0)[0]
    assert exact == pytest.approx(closed_form(p0, 0.9995 * p0, 1e-7), rel=1e-9)
    zero = bb.orifice_mass_flow(np.array([p0]), np.array([p0]), 1e-7, T, CD, GAMMA)
    assert zero[0] == 0.0


def test_constant_pressure_gives_independent_steady_state():
    grid = CycleGrid(72)
    p_cyl = np.full(72, 40e5)
    res = bb.inter_ring_pressures(BB, PACK, p_cyl, 2000 * math.pi / 30, grid)
    a1, a2, a3 = BB.gap_areas(PACK)
    p_cc = BB.crankcase_pressure

    def balance(x):
        p2, p3 = x * 1e5
        m1 = closed_form(40e5, p2, a1)
        return [(m1 - closed_form(p2, p3, a2)) / m1, (m1 - closed_form(p3, p_cc, a3)) / m1]

    sol = least_squares(balance, [20.0, 5.0], bounds=([1.0, 1.0], [40.0, 40.0]), xtol=1e-15, ftol=1e-15)
    p2, p3 = sol.x * 1e5
    np.testing.assert_allclose(res.p_v2, p2, rtol=1e-6)
    np.testing.assert_allclose(res.p_v3, p3, rtol=1e-6)
    assert res.mass_flow == pytest.approx(closed_form(40e5, p2, a1), rel=1e-6)


def test_mass_conservation_and_periodicity():
    grid = CycleGrid(180)
    res = bb.inter_ring_pressures(BB, PACK, synthetic_cylinder(grid), 2000 * math.pi / 30, grid)
    # inflow past the top ring = outflow into the crankcase over a periodic cycle
    assert res.top_ring_mass_flow == pytest.approx(res.mass_flow, rel=1e-6)
    assert res.periodicity_error < 1e-6 * 150e5
    assert res.cycles <= 8
    assert np.mean(res.crankcase_mass_flow) == pytest.approx(res.mass_flow, rel=2e-2)  # rectangle vs RK4


def test_columns_solved_together_equal_each_column_solved_alone():
    """Columns leave the shooting as they become periodic (a motored, a part-load and a full-load trace converge
    after different numbers of cycles): stacked, each column's traces and blow-by are those of its own solve."""
    grid = CycleGrid(180)
    columns = np.stack([synthetic_cylinder(grid, p_max) for p_max in (40e5, 90e5, 180e5)], axis=1)
    omega = np.array([1000.0, 2500.0, 4000.0]) * math.pi / 30
    both = bb.inter_ring_pressures(BB, PACK, columns, omega, grid)
    for j in range(3):
        alone = bb.inter_ring_pressures(BB, PACK, columns[:, j], omega[j], grid)
        for stacked, own in ((both.p_v2[:, j], alone.p_v2), (both.p_v3[:, j], alone.p_v3)):
            np.testing.assert_allclose(stacked, own, rtol=1e-6, atol=1e-8 * columns[:, j].max())
        assert both.mass_flow[j] == pytest.approx(alone.mass_flow, rel=1e-6)
    assert both.periodicity_error < 1e-8 * columns.max()


def test_periodic_state_holds_under_independent_integrator():
    grid = CycleGrid(180)
    omega = 2000 * math.pi / 30
    p = synthetic_cylinder(grid)
    res = bb.inter_ring_pressures(BB, PACK, p, omega, grid)
    a1, a2, a3 = BB.gap_areas(PACK)
    alpha_ext = np.append(grid.alpha, grid.period)
    p_ext = np.append(p, p[0])

    def rhs(alpha, y):
        pc = np.interp(alpha, alpha_ext, p_ext)
        flow = [bb.orifice_mass_flow(np.array([u]), np.array([d]), a, T, CD, GAMMA)[0]
                for u, d, a in ((pc, y[0], a1), (y[0], y[1], a2), (y[1], BB.crankcase_pressure, a3))]
        return [R * T / BB.volume_2 * (flow[0] - flow[1]) / omega, R * T / BB.volume_3 * (flow[1] - flow[2]) / omega]

    y0 = [res.p_v2[0], res.p_v3[0]]
    sol = solve_ivp(rhs, (0, grid.period), y0, method="LSODA", rtol=1e-9, atol=1e-3, t_eval=grid.alpha,
                    max_step=grid.step)
    np.testing.assert_allclose(sol.y[0], res.p_v2, rtol=2e-3, atol=2e3)
    np.testing.assert_allclose(sol.y[1], res.p_v3, rtol=2e-3, atol=2e3)


def test_reference_engine_plausibility():
    """Full load, 2000 rpm, p_max 150 bar: blow-by of a 1.6 l diesel is of order 10–40 l/min ([T18] Table 2
    meter range 1.5–75 l/min); the second land pressure peaks after TDC at a fraction of p_max."""
    grid = CycleGrid(180)
    p = synthetic_cylinder(grid)
    res = bb.inter_ring_pressures(BB, PACK, np.column_stack([p, p]), [2000 * math.pi / 30] * 2, grid)
    lpm_engine = 4 * res.volume_flow_total_lpm / 2
    assert 10 < lpm_engine < 40
    ratio = res.p_v2[:, 0].max() / p.max()
    assert 0.15 < ratio < 0.5
    assert grid.alpha[np.argmax(res.p_v2[:, 0])] > grid.alpha[np.argmax(p)]
    assert np.all(res.p_v3 <= res.p_v2.max())
    assert res.p_v2.shape == (180, 2)
    np.testing.assert_allclose(res.p_v2[:, 0], res.p_v2[:, 1], rtol=1e-12)


def test_bad_input_raises():
    grid = CycleGrid(72)
    with pytest.raises(DataError, match="p_cyl"):
        bb.inter_ring_pressures(BB, PACK, -np.ones(72), 200.0, grid)
    with pytest.raises(DataError, match="samples"):
        bb.inter_ring_pressures(BB, PACK, np.full(50, 1e6), 200.0, grid)
    with pytest.raises(DataError, match="omega"):
        bb.inter_ring_pressures(BB, PACK, np.full(72, 1e6), 0.0, grid)
    with pytest.raises(SpecError, match="top_gap_clearance_um"):
        bb.BlowBy.from_table({"top_gap_clearance_um": 0.0})
    with pytest.raises(SpecError, match="discharge_coefficient"):
        bb.BlowBy.from_table({"discharge_coefficient": 1.5})


def test_inter_ring_solutions_are_cached_per_point_and_bit_identical(monkeypatch):
    """A point solved once is not solved again (evaluate, calibrate and optimise share it); a subset or a new
    order of known points costs no solve; another ring pack, trace or speed is solved; values are identical."""
    from mechloss_casadi import load_engine
    from mechloss_casadi.cycle import CycleGrid
    from mechloss_casadi.engine import traces as tr
    from mechloss_casadi.points import reference_map

    spec = load_engine("tormos2018")
    grid = CycleGrid(180)
    points = reference_map(spec).iloc[[0, 9, 27]].reset_index(drop=True)
    p_cyl = tr.synthetic_traces(spec, grid, points)["p_cyl"]
    tr.clear_interring_cache()
    fresh = tr.interring_traces(spec, grid, p_cyl, points["speed"])
    solved = []
    original = tr._solve_interring
    monkeypatch.setattr(tr, "_solve_interring", lambda *a: solved.append(len(a[3])) or original(*a))
    again = tr.interring_traces(spec, grid, p_cyl[::-1], points["speed"][::-1])
    assert solved == []
    for name in ("p_v2", "p_v3", "blowby"):
        np.testing.assert_array_equal(again[name], fresh[name][::-1])
    tr.interring_traces(spec, grid, p_cyl * np.r_[1.0, 1.0, 1.01][:, None, None], points["speed"])
    assert solved == [1]                                      # only the changed trace
    other = spec.replace(piston=spec.piston.replace(top=spec.piston.top.replace(end_gap=2 * spec.piston.top.end_gap)))
    changed = tr.interring_traces(other, grid, p_cyl, points["speed"])
    assert solved == [1, 3] and not np.array_equal(changed["p_v2"], fresh["p_v2"])


def test_cylinders_with_one_own_frame_trace_share_a_solution_shifted_to_each_cylinder(monkeypatch):
    """A synthetic trace is one trace phase-shifted per cylinder: it is solved once per point (the labyrinth is
    shift-invariant on the grid) and each cylinder gets it in its own crank angle, equal to solving that
    cylinder's engine-frame column directly; cylinders with traces of their own are solved one by one."""
    from mechloss_casadi import load_engine
    from mechloss_casadi.cycle import CycleGrid
    from mechloss_casadi.engine import traces as tr
    from mechloss_casadi.points import reference_map

    spec = load_engine("tormos2018")
    grid = CycleGrid(180)
    points = reference_map(spec).iloc[[0, 27]].reset_index(drop=True)
    p_cyl = tr.synthetic_traces(spec, grid, points)["p_cyl"]
    columns = []
    original = bb.inter_ring_pressures
    monkeypatch.setattr(tr, "inter_ring_pressures", lambda *a, **k: columns.append(a[2].shape[1]) or original(*a, **k))
    tr.clear_interring_cache()
    shared = tr.interring_traces(spec, grid, p_cyl, points["speed"])
    assert columns == [2]                                       # one column per point, not 2 × 4
    for i in range(2):
        own = original(spec.blowby, spec.piston, p_cyl[i], float(points["speed"][i]), grid)
        np.testing.assert_allclose(shared["p_v2"][i], own.p_v2, rtol=1e-6)
        np.testing.assert_allclose(shared["p_v3"][i], own.p_v3, rtol=1e-6)
        assert shared["blowby"][i] == pytest.approx(own.volume_flow_total, rel=1e-6)
    distinct = p_cyl * np.r_[1.0, 1.02, 1.04, 1.06][None, None, :]
    tr.interring_traces(spec, grid, distinct, points["speed"])
    assert columns == [2, 8]


def test_own_frame_round_trip_numpy_and_casadi():
    import casadi as ca

    from mechloss_casadi.cycle import CycleGrid

    grid = CycleGrid(36)
    angles = np.radians([0.0, 540.0, 180.0, 360.0])
    one = np.sin(grid.alpha) + 0.1 * grid.alpha
    # engine frame by index arithmetic: cylinder k fires angles[k] later, y_k[i] = one[i − s_k]
    engine = np.stack([one[(np.arange(36) - round(a / grid.step)) % 36] for a in angles], axis=1)
    np.testing.assert_array_equal(grid.own_frame(engine, angles), np.tile(one[:, None], (1, 4)))
    np.testing.assert_array_equal(grid.own_frame(grid.own_frame(engine, angles), angles, inverse=True), engine)
    stacked = np.stack([engine, 2 * engine])                 # (points, n, z)
    np.testing.assert_array_equal(grid.own_frame(stacked, angles)[1], 2 * np.tile(one[:, None], (1, 4)))
    symbolic = ca.MX.sym("p", 36, 4)
    own = ca.Function("own", [symbolic], [grid.own_frame(symbolic, angles)])
    np.testing.assert_array_equal(np.asarray(own(engine)), grid.own_frame(engine, angles))


def _labyrinth_cycle(monkeypatch, compiled: bool, *args):
    monkeypatch.setenv(cm.SWITCH_ENV, "1" if compiled else "0")
    bb._compiled_cycle.cache_clear()
    try:
        assert (bb._compiled_cycle(BB, PACK, args[2]) is not None) is compiled
        return bb._cycle(BB, PACK, *args)
    finally:
        bb._compiled_cycle.cache_clear()


def test_compiled_cycle_equals_the_numpy_loop(monkeypatch, tmp_path):
    """The generated-C cycle (blocks of CYCLE_BLOCK columns, the last one padded) = the numpy RK4 loop."""
    if cm.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv(cm.CACHE_ENV, str(tmp_path))
    grid = CycleGrid(180)
    k = bb.CYCLE_BLOCK + 7
    p = np.column_stack([synthetic_cylinder(grid, p_max) for p_max in np.linspace(60e5, 180e5, k)])
    omega = np.linspace(800.0, 4000.0, k) * math.pi / 30
    start = np.vstack([np.linspace(1.5e5, 9e5, k), np.linspace(1.1e5, 3e5, k)])
    (end_n, traces_n, mass_n), (end_c, traces_c, mass_c) = (
        _labyrinth_cycle(monkeypatch, flag, p, omega, grid, start) for flag in (False, True))
    np.testing.assert_allclose(end_c, end_n, rtol=1e-12)
    np.testing.assert_allclose(mass_c, mass_n, rtol=1e-12)
    for a, b in zip(traces_c, traces_n, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_labyrinth_cycle_falls_back_to_numpy_without_a_compiler_or_when_a_build_fails(monkeypatch):
    from mechloss_casadi.errors import CompilerError

    grid = CycleGrid(36)
    monkeypatch.setenv(cm.SWITCH_ENV, "1")
    bb._compiled_cycle.cache_clear()
    monkeypatch.setattr(cm, "compiler", lambda: None)
    assert bb._compiled_cycle(BB, PACK, grid) is None           # silent: the model's fallback names the cause
    bb._compiled_cycle.cache_clear()
    monkeypatch.setattr(cm, "compiler", lambda: "/usr/bin/cc")

    def failing(*_a, **_k):
        raise CompilerError("compiling the model with /usr/bin/cc failed (exit 1): boom")

    monkeypatch.setattr(cm, "compiled_function", failing)
    with pytest.warns(RuntimeWarning, match="blow-by cycle runs as a numpy loop"):
        assert bb._compiled_cycle(BB, PACK, grid) is None
    bb._compiled_cycle.cache_clear()


@pytest.mark.parametrize("mode", [False, True])
def test_the_model_compiled_setting_governs_the_blowby_cycle(monkeypatch, mode):
    """`EngineLossModel(compiled=False)` runs no compiler for its blow-by traces, even with the switch on;
    `compiled=True` refuses to fall back to numpy when no compiler works."""
    from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
    from mechloss_casadi.engine import traces as tr
    from mechloss_casadi.errors import CompilerError
    from mechloss_casadi.points import reference_map

    monkeypatch.setenv(cm.SWITCH_ENV, "1")
    bb._compiled_cycle.cache_clear()
    tr.clear_interring_cache()
    built = []

    def no_build(*args, **_kwargs):
        built.append(args)
        raise CompilerError("no build in this test")

    monkeypatch.setattr(cm, "compiled_function", no_build)
    monkeypatch.setattr(cm, "compiler", lambda: None if mode else "/usr/bin/cc")
    spec = load_engine("tormos2018")
    model = EngineLossModel(spec, ModelOptions(n_samples=36), compiled=mode)
    points = reference_map(spec).iloc[:1]
    try:
        if mode:
            with pytest.raises(CompilerError, match="blow-by cycle"):
                model.complete_traces(points, None)
        else:
            traces = model.complete_traces(points, None)
            assert np.all(np.isfinite(traces["p_v2"])) and built == []
    finally:
        bb._compiled_cycle.cache_clear()
        tr.clear_interring_cache()
