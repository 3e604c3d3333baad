"""Whole-engine model: the acausal system equals each sub-model evaluated alone on numpy arrays (a different
code path: explicit Newton, closed forms), energy bookkeeping, derivatives, bad input."""

import math

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import COMPONENTS, DataError, EngineLossModel, ModelOptions, SolverError, load_engine
from mechloss_casadi.acausal import rootfinder_calls
from mechloss_casadi.components import bearings as brg
from mechloss_casadi.components.coolant_pump import coolant_pump_power
from mechloss_casadi.components.fuel_pump import fuel_pump_power
from mechloss_casadi.components.oil_pump import oil_pump_power_closed_form
from mechloss_casadi.components.piston import piston_pack_power
from mechloss_casadi.components.valvetrain import valvetrain_power
from mechloss_casadi.engine.dynamics import main_bearing_loads
from mechloss_casadi.points import points_from_frame, reference_map

N = 180


@pytest.fixture(scope="module")
def spec():
    return load_engine("tormos2018")


@pytest.fixture(scope="module")
def model(spec):
    return EngineLossModel(spec, ModelOptions(n_samples=N))


@pytest.fixture(scope="module")
def case(model, spec):
    """Four map points with synthetic cylinder pressure and simple inter-ring pressures (given, not modelled)."""
    points = reference_map(spec)
    points = points[points["point_id"].isin(["n1000_l25", "n2000_l100", "n3000_l50", "n4000_l25"])]
    points = points.reset_index(drop=True)
    traces = model.traces(points)
    traces["p_v2"] = 1e5 + 0.3 * (traces["p_cyl"] - 1e5)
    traces["p_v3"] = 1e5 + 0.05 * (traces["p_cyl"] - 1e5)
    factors = np.array([0.9, 2e-4, 1.3, 0.8, 1.1, 0.95, 1.05])
    return points, traces, factors, model.evaluate(points, traces, factors)


def test_bookkeeping_is_exact(case):
    points, _, factors, res = case
    parts = res[list(COMPONENTS)].to_numpy()
    np.testing.assert_allclose(parts.sum(axis=1), res["N_total"], rtol=1e-14)
    np.testing.assert_allclose(parts[:, :3].sum(axis=1), res["N_fr"], rtol=1e-14)
    np.testing.assert_allclose(res["N_fr"] + res["N_a"], res["N_total"], rtol=1e-14)
    k_pis = factors[0] + factors[1] * points["speed"]
    np.testing.assert_allclose(res["piston"], k_pis * res["piston_raw"], rtol=1e-14)
    for c, k in zip(("bearings", "valvetrain", "coolant_pump", "oil_pump", "fuel_pump"), factors[2:], strict=True):
        np.testing.assert_allclose(res[c], k * res[f"{c}_raw"], rtol=1e-14)
    for c in COMPONENTS[6:]:                                   # auxiliaries: none on the reference engine
        assert (res[c] == 0.0).all() and (res[f"{c}_raw"] == 0.0).all()


def test_fmep_and_fuel_share_closed_forms(case, spec):
    points, _, _, res = case
    g = spec.geometry
    cycles_per_s = points["speed"] / (4.0 * math.pi)          # 4-stroke: n/2 cycles per revolution
    np.testing.assert_allclose(res["piston_fmep"], res["piston"] / (g.displacement * cycles_per_s), rtol=1e-12)
    np.testing.assert_allclose(res["bearings_fuel_share"], res["bearings"] / (points["fuel"] * 42.5e6), rtol=1e-12)


def test_every_component_equals_its_submodel_alone(case, model, spec):
    """Each raw power from the system equals the sub-model's own numpy function on the same inputs."""
    points, traces, _, res = case
    grid, g = model.grid, spec.geometry
    oil = spec.lubricant.get_oil()
    for i, p in points.iterrows():
        omega, mu = float(p["speed"]), float(oil.viscosity(p["T_oil"]))
        p_cyl = traces["p_cyl"][i]
        loads = main_bearing_loads(g, spec.masses, grid.alpha, omega, p_cyl)
        cyl = loads.cylinders
        pis = piston_pack_power(spec.piston, g.bore, mu, cyl.kinematics.velocity, p_cyl, traces["p_v2"][i],
                                traces["p_v3"][i], cyl.side_force, spec.blowby.crankcase_pressure, grid)
        geo = spec.bearings.resolved(g.bore, g.cylinders)
        rod_speed = brg.rod_bearing_speed(omega, cyl.kinematics.rod_angular_velocity,
                                          spec.bearings.include_rod_rotation)
        law = spec.bearings.friction_law
        bear = (brg.bearing_power(cyl.crank_pin_load, mu, rod_speed, **geo.rod.kwargs(), grid=grid, law=law,
                                  newton_steps=6).total
                + brg.bearing_power(loads.main_load, mu, omega, **geo.main.kwargs(), grid=grid, law=law,
                                    newton_steps=6).total)
        valv, _ = valvetrain_power(spec.valvetrain, grid.alpha, omega, mu, oil.pressure_viscosity, p_cyl, grid,
                                   grid.firing_angles(g.firing_order))
        expected = {
            "piston": pis.total, "bearings": bear, "valvetrain": valv,
            "coolant_pump": coolant_pump_power(omega, spec.coolant_pump),
            "fuel_pump": fuel_pump_power(omega, p["p_rail"], p["fuel"], spec.fuel_pump),
        }
        for c, value in expected.items():
            assert res[f"{c}_raw"].iloc[i] == pytest.approx(float(value), rel=1e-9), c
        # the acausal oil circuit (smooth relief valve) against the paper's closed forms [T18 Eqs 58/59]
        closed = float(oil_pump_power_closed_form(omega, mu, spec.oil_pump))
        assert res["oil_pump_raw"].iloc[i] == pytest.approx(closed, rel=5e-3)


def test_map_equals_single_point_calls(case, model):
    points, traces, factors, res = case
    f = model.function
    i = 2
    p = points.iloc[i]
    out = f(speed=p["speed"], fuel=p["fuel"], T_oil=p["T_oil"], T_coolant=p["T_coolant"], p_rail=p["p_rail"],
            coolant_flow=0.0, p_cyl=traces["p_cyl"][i], p_v2=traces["p_v2"][i], p_v3=traces["p_v3"][i],
            factors=factors)
    assert float(out["N_total"]) == pytest.approx(res["N_total"].iloc[i], rel=1e-12)


def test_derivative_wrt_oil_temperature_equals_finite_difference(case, model):
    points, traces, factors, _ = case
    i = 1
    p = points.iloc[i]
    T = ca.MX.sym("T")
    args = dict(speed=p["speed"], fuel=p["fuel"], T_oil=T, T_coolant=p["T_coolant"], p_rail=p["p_rail"],
                coolant_flow=0.0, p_cyl=traces["p_cyl"][i], p_v2=traces["p_v2"][i], p_v3=traces["p_v3"][i],
                factors=factors)
    total = model.function.call(args)["N_total"]
    f = ca.Function("f", [T], [total, ca.jacobian(total, T)])
    T0, h = float(p["T_oil"]), 1e-3
    value, slope = (float(v) for v in f(T0))
    fd = (float(f(T0 + h)[0]) - float(f(T0 - h)[0])) / (2 * h)
    assert slope == pytest.approx(fd, rel=1e-5)
    assert value > 0.0


def test_losses_positive_and_ordered(case):
    _, _, _, res = case
    assert (res[[f"{c}_raw" for c in COMPONENTS[:6]]].to_numpy() > 0).all()   # friction and the 3 pumps
    fast = res["point_id"] == "n4000_l25"
    slow = res["point_id"] == "n1000_l25"
    assert float(res.loc[fast, "N_total"].iloc[0]) > 3 * float(res.loc[slow, "N_total"].iloc[0])


def test_bad_traces_are_refused(case, model):
    points, traces, _, _ = case
    with pytest.raises(DataError, match=r"p_cyl.*shape"):
        model.evaluate(points, {"p_cyl": traces["p_cyl"][:, :-1]})
    bad = traces["p_cyl"].copy()
    bad[1, 5, 2] = np.nan
    with pytest.raises(DataError, match="point n2000_l100"):
        model.evaluate(points, {**traces, "p_cyl": bad})
    with pytest.raises(DataError, match="factors"):
        model.evaluate(points, traces, factors=[1.0, 2.0])


def test_non_converged_newton_raises(spec, case):
    points, traces, _, _ = case
    for solver in ("fast_newton", "unrolled"):
        crude = EngineLossModel(spec, ModelOptions(n_samples=N, newton_steps=1, solver=solver))
        with pytest.raises(SolverError, match="not converged"):
            crude.evaluate(points, traces)


def test_unrolled_and_rootfinder_solvers_agree(spec, case):
    points, traces, factors, res = case
    unrolled = EngineLossModel(spec, ModelOptions(n_samples=N, solver="unrolled"))
    other = unrolled.evaluate(points, traces, factors)
    np.testing.assert_allclose(other["N_total"], res["N_total"], rtol=1e-12)


def test_only_the_oil_circuit_is_left_to_the_rootfinder_and_ocvirk_is_the_numpy_solution(spec, case, model):
    """The bearings' Ocvirk equations are declared elementwise: solved by their own unrolled steps, equal to
    `bearings.solve_ocvirk_v`'s, while the rootfinder iterates the 12 oil-circuit unknowns only."""
    assert [c.which_function().size1_in(0) for c in rootfinder_calls(model.function)] == [12]
    points, traces, _, _ = case
    g, oil = spec.geometry, spec.lubricant.get_oil()
    p = points.iloc[1]
    omega, mu = float(p["speed"]), float(oil.viscosity(p["T_oil"]))
    loads = main_bearing_loads(g, spec.masses, model.grid.alpha, omega, traces["p_cyl"][1])
    geo = spec.bearings.resolved(g.bore, g.cylinders)
    law, rod = spec.bearings.friction_law, geo.rod.kwargs()
    rod_speed = brg.rod_bearing_speed(omega, loads.cylinders.kinematics.rod_angular_velocity,
                                      spec.bearings.include_rod_rotation)
    expected = {"main_film": brg.bearing_traces(loads.main_load, mu, omega, **geo.main.kwargs(), law=law),
                "rod_film": brg.bearing_traces(loads.crank_pin_load, mu, rod_speed, **rod, law=law)}
    out = model.function(speed=p["speed"], fuel=p["fuel"], T_oil=p["T_oil"], T_coolant=p["T_coolant"],
                         p_rail=p["p_rail"], coolant_flow=0.0, p_cyl=traces["p_cyl"][1], p_v2=traces["p_v2"][1],
                         p_v3=traces["p_v3"][1], factors=spec.calibration.vector())
    for name, numpy_traces in expected.items():
        np.testing.assert_allclose(out[name].full(), numpy_traces.min_film, rtol=1e-13, err_msg=name)


def test_too_few_declared_ocvirk_steps_are_refused(spec, case, monkeypatch):
    """The residual norm covers the elementwise blocks too: one Ocvirk step leaves a residual of ~1e-2."""
    monkeypatch.setattr(brg, "OCVIRK_NEWTON_STEPS", 1)
    points, traces, _, _ = case
    with pytest.raises(SolverError, match="not converged"):
        EngineLossModel(spec, ModelOptions(n_samples=N)).evaluate(points, traces)


def test_long_maps_are_evaluated_in_chunks_with_identical_numbers():
    """Chunked evaluation (traces made per chunk, per-point factors split with the points) equals one block."""
    spec = load_engine("tormos2018")
    model = EngineLossModel(spec, ModelOptions(n_samples=180))
    points = reference_map(spec).iloc[:5]
    factors = np.tile(spec.calibration.vector(), (5, 1)) * np.linspace(0.9, 1.1, 5)[:, None]
    whole = model.evaluate(points, factors=factors)
    lines = []
    chunked = model.evaluate(points, factors=factors, chunk_size=2, progress=lines.append)
    pd.testing.assert_frame_equal(chunked, whole)
    assert lines == ["evaluated 2/5 points", "evaluated 4/5 points", "evaluated 5/5 points"]


def test_active_components_follow_the_engine_files():
    # the data files state them: lombardini15ld500 air-cooled ([coolant_pump] mode = "none") with a flywheel fan
    # and alternator; tormos2018 with [T18]'s six components and no auxiliaries
    from mechloss_casadi.model import active_components

    assert active_components(load_engine("tormos2018")) == COMPONENTS[:6]
    assert active_components(load_engine("lombardini15ld500")) == (
        "piston", "bearings", "valvetrain", "oil_pump", "fuel_pump", "cooling_fan", "alternator")


def test_given_traces_reach_every_chunk_and_the_table_starts_with_the_points(case, model):
    points, traces, factors, res = case
    assert list(res.columns[:len(points.columns)]) == list(points.columns)      # no stray index column
    given = {k: 1.05 * v for k, v in traces.items()}
    out = model.evaluate(points, given, factors, chunk_size=3)
    np.testing.assert_allclose(out["p_max"], given["p_cyl"].max(axis=(1, 2)), rtol=1e-15)   # the given traces


def test_fuel_share_is_empty_exactly_at_motoring_points(case, model):
    points, traces, factors, _ = case
    two = points.iloc[:2].copy()
    two.loc[1, "fuel"] = 0.0                                                     # a motored point
    out = model.evaluate(two, {k: v[:2] for k, v in traces.items()}, factors)
    share = out["piston_fuel_share"]
    assert share.isna().tolist() == [False, True]
    assert float(share.iloc[0]) == pytest.approx(out["piston"].iloc[0] / (two["fuel"].iloc[0] * 42.5e6), rel=1e-12)


def test_symbolic_factors_give_the_numeric_evaluation(case, model):
    # the optimiser's and calibration's path: factors as one CasADi vector, repeated to one column per point
    points, traces, factors, res = case
    k = ca.MX.sym("k", len(factors))
    args, _ = model.arguments(points, traces, k)
    assert args["factors"].shape == (len(factors), len(points))
    total = ca.Function("total", [k], [model.mapped(len(points))(**args)["N_total"]])
    np.testing.assert_allclose(np.asarray(total(factors)).ravel(), res["N_total"], rtol=1e-12)


def test_coolant_flow_left_empty_is_the_pumps_own_delivery(model, spec):
    # [T18 Eq. 50] V̇ = k₂·n by hand where the points leave it NaN; a given flow is kept
    points = reference_map(spec).iloc[:3].reset_index(drop=True)
    points.loc[1, "coolant_flow"] = 2.5e-3
    own = spec.coolant_pump.k2 * points["speed"].to_numpy()
    np.testing.assert_allclose(model.coolant_flow(points), [own[0], 2.5e-3, own[2]], rtol=1e-15)


def test_an_engine_without_rail_or_coolant_evaluates_with_those_inputs_empty():
    # lombardini15ld500: air-cooled, jerk pump (no rail); its points leave T_coolant and p_rail NaN
    spec = load_engine("lombardini15ld500")
    model = EngineLossModel(spec, ModelOptions(n_samples=N))
    points = reference_map(spec).iloc[:2]
    assert points[["T_coolant", "p_rail"]].isna().all().all()
    out = model.evaluate(points)
    assert np.isfinite(out["N_total"]).all() and (out["coolant_pump"] == 0.0).all()
    args, _ = model.arguments(points)
    assert np.isfinite(args["p_rail"]).all() and np.isfinite(args["T_coolant"]).all()


def _called_classes(f: ca.Function) -> set[str]:
    """CasADi classes of the non-graph Functions a Function calls (recursively)."""
    if not f.is_a("MXFunction"):
        return {f.class_name()}
    return set().union(*(_called_classes(f.instruction_MX(k).which_function()) for k in range(f.n_instructions())
                         if f.instruction_id(k) == ca.OP_CALL))


def test_solver_option_chooses_the_rootfinder_or_the_unrolled_newton(spec):
    # ModelOptions: "fast_newton" = CasADi's FastNewton rootfinder, "unrolled" = Newton steps in the graph
    assert _called_classes(EngineLossModel(spec, ModelOptions(n_samples=36)).function) == {"FastNewton"}
    assert _called_classes(EngineLossModel(spec, ModelOptions(n_samples=36, solver="unrolled")).function) == set()


def test_electric_coolant_pump_takes_the_points_flow_eqs_48_49(case, spec):
    # electric pump: N_cool = k₁V̇³/η at the given flow [T18 Eqs 48–49], whatever the engine speed
    import dataclasses

    from mechloss_casadi.components.coolant_pump import CoolantPump

    electric = dataclasses.replace(spec, coolant_pump=CoolantPump.from_table({"mode": "electric"}))
    model = EngineLossModel(electric, ModelOptions(n_samples=N))
    points, traces, factors, _ = case
    points = points.assign(coolant_flow=[0.5e-3, 1.0e-3, 1.5e-3, 2.0e-3])
    out = model.evaluate(points, traces, factors)
    pump = electric.coolant_pump
    np.testing.assert_allclose(out["coolant_pump_raw"], pump.k1 * points["coolant_flow"] ** 3 / pump.efficiency,
                               rtol=1e-12)


def test_a_speed_where_the_piston_factor_is_not_positive_is_refused():
    spec = load_engine("tormos2018")
    model = EngineLossModel(spec, ModelOptions(n_samples=36))
    points = points_from_frame(pd.DataFrame({"speed_rpm": [2000.0, 3000.0], "load_pct": [50.0, 50.0]}), spec)
    # k_pis = k1 + k2·n = 1 − 4e-4·n[rpm]: 0.2 at 2000 rpm, −0.2 at 3000 rpm
    factors = spec.calibration.replace(k1_pis=1.0, k2_pis=-4e-4 * 30 / math.pi).vector()
    assert model.evaluate(points.iloc[:1], factors=factors)["piston"].iloc[0] > 0
    with pytest.raises(DataError, match=r"point 1: piston factor k_pis = k1_pis \+ k2_pis·n = -0.2 <= 0 at 3000 rpm"):
        model.evaluate(points, factors=factors)


def test_packing_reads_no_nan_and_the_variable_drive_takes_the_chosen_flow(case, model, spec):
    """The mechanical pump's flow is its own k₂·n [T18 Eq. 50] whatever the points say; on the variable drive
    the same pump takes the chosen flow: k_cool·k₁V̇³/η [T18 Eqs 48–49] (closed form) and nothing else moves.
    A NaN in an input the model reads is refused naming the point."""
    points, traces, factors, res = case
    pump = spec.coolant_pump
    own = pump.k2 * points["speed"].to_numpy()
    np.testing.assert_allclose(model.input_row(points.assign(coolant_flow=1.0), "coolant_flow"), own, rtol=1e-15)
    np.testing.assert_allclose(res["coolant_flow_used"], own, rtol=1e-15)
    driven = model.with_variable_coolant_drive()
    assert driven is model.with_variable_coolant_drive() and driven.takes_coolant_flow and not model.takes_coolant_flow
    flow = np.array([0.5, 1.0, 2.0, 3.0]) * 1e-3
    other = driven.evaluate(points.assign(coolant_flow=flow), traces, factors)
    np.testing.assert_allclose(other["coolant_pump"], factors[4] * pump.k1 * flow**3 / pump.efficiency, rtol=1e-12)
    rest = [c for c in COMPONENTS if c != "coolant_pump"]
    np.testing.assert_array_equal(other[rest].to_numpy(), res[rest].to_numpy())
    with pytest.raises(DataError, match=r"model input 'coolant_flow' of point 'n2000_l100'"):
        driven.evaluate(points.assign(coolant_flow=[1e-3, np.nan, 1e-3, 1e-3]), traces, factors)
    with pytest.raises(DataError, match=r"model input 'T_oil' of point 'n1000_l25'"):
        model.evaluate(points.assign(T_oil=[np.nan, 380.0, 380.0, 380.0]), traces, factors)
