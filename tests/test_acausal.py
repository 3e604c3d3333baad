"""Acausal core: a pump / quadratic resistance / relief valve network against its closed form."""

from __future__ import annotations

import math
import re
import time

import casadi as ca
import numpy as np
import pytest

from mechloss_casadi.acausal import Component, Flange, FluidPort, System, connect, rootfinder_calls
from mechloss_casadi.errors import ModelError
from mechloss_casadi.smooth import WIDTHS, reg_pow, smooth_positive

V_DISP = 1e-5      # m³ per revolution
K_RES = 1e13       # Pa/(m³/s)²: 2.5 bar at 1.6e-4 m³/s
DP_MAX = 5e5       # Pa
G_RELIEF = 1e-8    # m³/(s·Pa): relief valve conductance above cracking


def network(*, drop_equation: str | None = None, extra_equation: bool = False):
    """Volumetric pump → node → (quadratic resistance ∥ relief valve) → sump (p = 0)."""
    pump = Component("pump")
    n = pump.input("speed", unit="rad/s", nominal=300.0)
    v = pump.parameter("v_disp", V_DISP, unit="m3")
    qp = v * n / (2 * math.pi)
    pin = pump.add_port(FluidPort("inlet", boundary_pressure=0.0))
    pout = pump.add_port(FluidPort("outlet", q_start=-qp))
    pump.equation(pin.q + pout.q, name="continuity", scale=1e-4)
    if drop_equation != "pump":
        pump.equation(pin.q - qp, name="displacement", scale=1e-4)
    if extra_equation:
        pump.equation(pin.p, name="extra", scale=1e5)
    pump.output("dp", pout.p - pin.p, unit="Pa")
    res = Component("res")
    k = res.parameter("k", K_RES, unit="Pa s2/m6")
    a = res.add_port(FluidPort("inlet", q_start=qp, p_start=k * qp**2))
    b = res.add_port(FluidPort("outlet", boundary_pressure=0.0))
    res.equation(a.q + b.q, name="continuity", scale=1e-4)
    res.equation(a.p - b.p - k * reg_pow(a.q, 2.0, 1e-7), name="law", scale=1e5)
    rv = Component("relief")
    pmax = rv.parameter("dp_max", DP_MAX, unit="Pa")
    g = rv.parameter("conductance", G_RELIEF, unit="m3/(s Pa)")
    c = rv.add_port(FluidPort("inlet"))
    d = rv.add_port(FluidPort("outlet", boundary_pressure=0.0))
    rv.equation(c.q + d.q, name="continuity", scale=1e-4)
    rv.equation(c.q - g * smooth_positive(c.p - d.p - pmax, WIDTHS.pressure), name="law", scale=1e-4)
    rv.output("flow", c.q, unit="m3/s")
    return System("net", [pump, res, rv], [connect(pout, a, c)])


def exact_dp(speed: np.ndarray, k: float = K_RES, v: float = V_DISP) -> np.ndarray:
    """Closed form with a hard valve: Δp = kQ² below Δp_max; above, √(Δp/k) + G(Δp − Δp_max) = Q,
    a quadratic in s = √Δp: G s² + s/√k − (G Δp_max + Q) = 0."""
    q = v * speed / (2 * math.pi)
    below = k * q**2
    s = (-1 / math.sqrt(k) + np.sqrt(1 / k + 4 * G_RELIEF * (G_RELIEF * DP_MAX + q))) / (2 * G_RELIEF)
    return np.where(below < DP_MAX, below, s**2)


@pytest.fixture(scope="module")
def fn():
    return network().to_function("net", newton_steps=8)


def test_network_matches_closed_form_both_sides_of_relief(fn):
    speed = np.array([50.0, 100.0, 120.0, 160.0, 250.0, 400.0, 600.0])
    ref = exact_dp(speed)
    assert np.any(ref < 0.9 * DP_MAX) and np.any(ref > DP_MAX)
    out = fn.map(len(speed))(speed[None, :], V_DISP, K_RES, DP_MAX, G_RELIEF)
    dp, norm = np.ravel(out[0].full()), np.ravel(out[2].full())
    assert np.all(norm < 1e-9)
    # away from the cracking point (|Δp − Δp_max| > 20 w) smooth and hard valve differ by < w = 1e3 Pa
    far = np.abs(ref - DP_MAX) > 20 * WIDTHS.pressure
    assert far.sum() >= 5
    np.testing.assert_allclose(dp[far], ref[far], atol=WIDTHS.pressure, rtol=0)


def test_derivatives_through_newton_equal_finite_differences(fn):
    speed, k = ca.MX.sym("n"), ca.MX.sym("k")
    dp = fn(pump__speed=speed, res__k=k)["pump__dp"]
    jac = ca.Function("j", [speed, k], [ca.jacobian(dp, ca.vertcat(speed, k))])
    for n0 in (100.0, 400.0):   # below and above the relief point
        ad = jac(n0, K_RES).full().ravel()
        h_n, h_k = 1e-3, 1e6
        fd_n = (exact_dp(np.array(n0 + h_n)) - exact_dp(np.array(n0 - h_n))) / (2 * h_n)
        fd_k = (exact_dp(np.array(n0), K_RES + h_k) - exact_dp(np.array(n0), K_RES - h_k)) / (2 * h_k)
        np.testing.assert_allclose(ad, [fd_n, fd_k], rtol=2e-3)
    # below relief the closed-form derivative: dΔp/dn = 2 k Q V/(2π)
    q = V_DISP * 100.0 / (2 * math.pi)
    assert jac(100.0, K_RES).full().ravel()[0] == pytest.approx(2 * K_RES * q * V_DISP / (2 * math.pi),
                                                                     rel=1e-3)


@pytest.mark.parametrize("method", ["newton", "fast_newton"])
def test_rootfinder_agrees_with_unrolled_newton(fn, method):
    rf = network().to_function("net_rf", solver="rootfinder", rootfinder_method=method)
    for n0 in (80.0, 300.0):
        a, b = fn(pump__speed=n0), rf(pump__speed=n0)
        assert float(b["residual_norm"]) < 1e-9
        assert float(a["pump__dp"]) == pytest.approx(float(b["pump__dp"]), rel=1e-10)


def test_residual_norm_flags_too_few_newton_steps():
    one = network().to_function("net1", newton_steps=1)
    assert float(one(pump__speed=400.0)["residual_norm"]) > 1e-3


@pytest.mark.parametrize("kwargs", [{"drop_equation": "pump"}, {"extra_equation": True}])
def test_unbalanced_component_is_named(kwargs):
    with pytest.raises(ModelError, match=r"'pump' has \d scalar equation"):
        network(**kwargs).check()


def test_open_fluid_port_without_boundary_is_an_error():
    c = Component("pipe")
    a = c.add_port(FluidPort("a"))
    c.equation(a.q, name="closed")
    with pytest.raises(ModelError, match="pipe__a is not connected"):
        System("s", [c]).check()


def test_elementwise_system_uses_diagonal_path():
    c = Component("cubic")
    a = c.input("a", shape=(720, 5))
    x = c.variable("x", shape=(720, 5), start=a / (1 + ca.fabs(a)))
    c.equation(x**3 + x - a, name="law")
    c.output("x", x)
    t0 = time.perf_counter()
    f = System("elementwise", [c]).to_function("cubic_solve", newton_steps=10)
    rng = np.random.default_rng(0)
    av = rng.uniform(-50.0, 50.0, size=(720, 5))
    out = f(cubic__a=av)
    elapsed = time.perf_counter() - t0
    xv = out["cubic__x"].full()
    # independent reference: Cardano's real root of x³ + x − a = 0
    d = np.sqrt(av**2 / 4 + 1 / 27)
    ref = np.cbrt(av / 2 + d) + np.cbrt(av / 2 - d)
    np.testing.assert_allclose(xv, ref, atol=1e-9)
    assert float(out["residual_norm"]) < 1e-9
    assert elapsed < 2.0   # a dense 3600×3600 solve per Newton step would take far longer


def test_flange_node_shares_speed_and_sums_power():
    comps = []
    for i, coef in enumerate((2.0, 3.0)):
        c = Component(f"loss{i}")
        f = c.add_port(Flange("shaft"))
        f.power = coef * f.speed**2
        comps.append(c)
    s = System("shaft", comps, [connect(comps[0].port("shaft"), comps[1].port("shaft"))])
    fn = s.to_function("shaft_power")
    assert fn.name_in() == ["loss0__shaft__speed"]
    assert float(fn(loss0__shaft__speed=10.0)["loss0__shaft__power"]) == pytest.approx(500.0)


def test_bad_declarations_raise_clear_errors():
    c = Component("comp")
    with pytest.raises(ModelError, match="single underscores"):
        c.input("bad__name")
    with pytest.raises(ModelError, match="outside its bounds"):
        c.parameter("k", -1.0, lower=0.0)
    f = c.add_port(Flange("shaft"))
    with pytest.raises(ModelError, match="never assigns"):
        System("s", [c]).check()
    f.power = 0.0
    y = c.variable("y")
    c.variable("z", start=y)
    c.equation(y - 1.0, name="y_def")
    c.equation(c.symbols["z"].sym - y, name="z_def")
    with pytest.raises(ModelError, match="start values depend on symbols"):
        System("s", [c]).to_function("f")
    with pytest.raises(ModelError, match="cannot connect port kinds"):
        connect(f, FluidPort("p"))


def test_structurally_singular_system_is_rejected():
    c = Component("comp")
    x, y = c.variable("x"), c.variable("y")
    c.equation(x - 1.0, name="a")
    c.equation(2 * x - 2.0, name="b")
    c.output("y", y)
    with pytest.raises(ModelError, match="structurally singular"):
        System("s", [c]).to_function("f")


def test_nlp_pieces_residuals_vanish_at_the_solution(fn):
    pieces = network().nlp_pieces()
    assert pieces.x.numel() == len(pieces.x_names) == 12
    syms = [*pieces.inputs.values(), *pieces.parameters.values()]
    vals = [300.0, *[v.item() for v in pieces.parameter_values.values()]]
    g = ca.Function("g", [pieces.x, *syms], [pieces.g])
    x0 = ca.Function("x0", syms, [pieces.x_start])(*vals)
    x = ca.rootfinder("rf", "newton", g)(x0, *vals)
    assert float(ca.norm_inf(g(x, *vals))) < 1e-10
    out = ca.Function("o", [pieces.x, *syms], [pieces.outputs["pump__dp"]])(x, *vals)
    assert float(out) == pytest.approx(float(fn(pump__speed=300.0)["pump__dp"]), rel=1e-9)


@pytest.mark.parametrize("solver", ["newton_unrolled", "rootfinder"])
def test_generated_c_has_no_error_directive(solver, tmp_path, monkeypatch):
    # docs/design.md §4: rootfinder('newton') emits '#error'; unrolled Newton and 'fast_newton' code-generate
    monkeypatch.chdir(tmp_path)
    f = network().to_function("net_c", solver=solver, rootfinder_method="fast_newton")
    f.generate("net_c.c")
    assert "#error" not in (tmp_path / "net_c.c").read_text()


def test_array_start_values_and_shape_errors():
    c = Component("vec")
    a = c.input("a", shape=(3, 1))
    x = c.variable("x", shape=(3, 1), start=np.array([1.0, 2.0, 3.0]))
    c.equation(x - a, name="law")
    c.output("x", x)
    f = System("s", [c]).to_function("f", newton_steps=1)
    np.testing.assert_allclose(f(vec__a=[4.0, 5.0, 6.0])["vec__x"].full().ravel(), [4.0, 5.0, 6.0])
    bad = Component("bad")
    y = bad.variable("y", shape=(3, 1), start=np.ones(2))
    bad.equation(y, name="law")
    with pytest.raises(ModelError, match="does not fit"):
        System("s", [bad]).to_function("f")


def test_nlp_pieces_calibrate_a_parameter_with_ipopt(fn):
    """Equality-constrained fit: recover the resistance k from two synthetic pressures (one per speed)."""
    pieces = network().nlp_pieces()
    fixed = {k: v.item() for k, v in pieces.parameter_values.items() if k != "res__k"}
    n_sym, k_sym = pieces.inputs["pump__speed"], pieces.parameters["res__k"]
    others = [pieces.parameters[k] for k in fixed]
    g = ca.Function("g", [pieces.x, n_sym, k_sym, *others], [pieces.g])
    dp = ca.Function("dp", [pieces.x, n_sym, k_sym, *others], [pieces.outputs["pump__dp"]])
    x0 = ca.Function("x0", [n_sym, k_sym, *others], [pieces.x_start])
    vals = list(fixed.values())
    speeds = [60.0, 110.0]                       # both below the relief point
    data = [float(fn(pump__speed=n, res__k=1.3e13)["pump__dp"]) for n in speeds]   # synthetic truth
    k_scaled = ca.MX.sym("k_scaled")             # k = 1e13·k_scaled, scaled to order one
    xs = [ca.MX.sym(f"x{i}", pieces.x.numel()) for i in range(2)]
    cons = ca.vertcat(*[g(x, n, 1e13 * k_scaled, *vals) for x, n in zip(xs, speeds, strict=True)])
    obj = sum(((dp(x, n, 1e13 * k_scaled, *vals) - d) / 1e5) ** 2
              for x, n, d in zip(xs, speeds, data, strict=True))
    solver = ca.nlpsol("fit", "ipopt", {"x": ca.vertcat(*xs, k_scaled), "f": obj, "g": cons},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    start = ca.vertcat(*[x0(n, K_RES, *vals) for n in speeds], 1.0)
    sol = solver(x0=start, lbg=0, ubg=0)
    assert solver.stats()["success"], solver.stats()["return_status"]
    assert float(sol["x"][-1]) == pytest.approx(1.3, rel=1e-6)


def test_reference_to_a_component_outside_the_system_is_named():
    outside = Component("outside")
    a = outside.input("a")
    c = Component("inside")
    x = c.variable("x")
    c.equation(x - a, name="law")
    with pytest.raises(ModelError, match=r"\['outside__a'\].*missing from the system"):
        System("s", [c]).to_function("f")


def cubic(newton_steps: int | None, n: int = 50, coupling: float = 0.0) -> Component:
    """x³ + x − a = 0 per entry (Cardano's root is the reference), optionally declared elementwise; with
    ``coupling`` ≠ 0 entry i also involves entry i − 1 (not elementwise)."""
    c = Component("cubic")
    a = c.input("a", shape=(n, 1))
    x = c.variable("x", shape=(n, 1), start=ca.sign(a) * ca.fabs(a) ** (1.0 / 3.0))
    c.equation(x**3 + x - a + coupling * ca.vertcat(0, x[:-1]), name="law", newton_steps=newton_steps)
    c.output("x", x)
    return c


def cardano(a: np.ndarray) -> np.ndarray:
    d = np.sqrt(a**2 / 4 + 1 / 27)
    return np.cbrt(a / 2 + d) + np.cbrt(a / 2 - d)


def rootfinder_sizes(f: ca.Function) -> list[int]:
    """Unknowns of each rootfinder called in the (inlined) graph of ``f``."""
    return [c.which_function().size1_in(0) for c in rootfinder_calls(f)]


@pytest.mark.parametrize("method", ["newton", "fast_newton"])
def test_declared_elementwise_block_is_solved_apart_from_the_coupled_rootfinder(method):
    """The network (12 coupled unknowns) beside 50 elementwise cubics: the rootfinder sees only the network,
    and both answers equal the joint rootfinder's and their closed forms."""
    def system(steps):
        net = network()
        return System("both", [*net.components, cubic(steps)], net.connections)

    split = system(6).to_function("split", solver="rootfinder", rootfinder_method=method)
    joint = system(None).to_function("joint", solver="rootfinder", rootfinder_method=method)
    assert rootfinder_sizes(split) == [12] and rootfinder_sizes(joint) == [62]
    a = np.linspace(-40.0, 40.0, 50)
    for speed in (100.0, 400.0):      # below and above the relief point
        s, j = split(pump__speed=speed, cubic__a=a), joint(pump__speed=speed, cubic__a=a)
        np.testing.assert_allclose(s["cubic__x"].full().ravel(), cardano(a), rtol=1e-13, atol=1e-13)
        assert float(s["pump__dp"]) == pytest.approx(float(j["pump__dp"]), rel=1e-12)
        assert float(s["pump__dp"]) == pytest.approx(float(exact_dp(np.array(speed))), abs=WIDTHS.pressure)
        assert float(s["residual_norm"]) < 1e-12


def test_derivative_through_the_elementwise_steps_is_the_implicit_one():
    """dx/da = 1/(3x² + 1) for x³ + x = a (implicit-function theorem), through the unrolled steps."""
    f = System("s", [cubic(6)]).to_function("f", solver="rootfinder")
    a = ca.MX.sym("a", 50)
    x = f(cubic__a=a)["cubic__x"]
    jac = ca.Function("j", [a], [ca.jacobian(x, a)])
    av = np.linspace(-40.0, 40.0, 50)
    xv = cardano(av)
    d = jac(av).full()
    np.testing.assert_allclose(np.diag(d), 1.0 / (3.0 * xv**2 + 1.0), rtol=1e-12)
    assert np.count_nonzero(d - np.diag(np.diag(d))) == 0


def test_too_few_declared_steps_show_in_the_residual_norm():
    f = System("s", [cubic(1)]).to_function("f", solver="rootfinder")
    assert float(f(cubic__a=np.linspace(-40.0, 40.0, 50))["residual_norm"]) > 1e-3


def test_elementwise_declaration_that_is_false_is_refused():
    with pytest.raises(ModelError, match=r"'cubic__law' is declared elementwise.*other entries"):
        System("s", [cubic(6, coupling=0.1)]).to_function("f", solver="rootfinder")
    net = network()
    pump = net.components[0]
    pump.equations[-1].newton_steps = 3      # the pump's displacement law shares its unknowns with the network
    with pytest.raises(ModelError, match=r"'pump__displacement' is declared elementwise.*coupled to the equations"):
        net.to_function("f", solver="rootfinder")
    for steps in (0, True, 2.0):
        with pytest.raises(ModelError, match=re.escape(f"newton_steps = {steps!r}: must be an integer >= 1")):
            Component("c").equation(ca.MX(0), name="law", newton_steps=steps)
    with pytest.raises(ModelError, match=r"c\.law: newton_steps declared for an empty equation"):
        Component("c").equation(ca.MX(0, 1), name="law", newton_steps=2)
    with pytest.raises(ModelError, match="solver = 'newton'"):
        network().to_function("f", solver="newton")
    with pytest.raises(ModelError, match="newton_steps = True"):
        network().to_function("f", newton_steps=True)
