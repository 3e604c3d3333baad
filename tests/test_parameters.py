"""Engine parameters as symbols: the parametrised model equals the fixed model at nominal and a model rebuilt
from an edited spec at perturbed values, for every freeable parameter; the inventory explains the others."""

import numpy as np
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, SpecError, load_engine
from mechloss_casadi import parameters as prm
from mechloss_casadi.model import active_components
from mechloss_casadi.points import reference_map

OPT = ModelOptions(n_samples=180)
SPEC = load_engine("tormos2018")
PRESENT = active_components(SPEC)   # the absent auxiliaries are 0 W whatever the parameters
OUTPUTS = ["N_total", *PRESENT, *[f"{c}_fmep" for c in PRESENT], "rod_film_min", "cam_lambda_min"]
TABLE = EngineLossModel(SPEC, OPT).parameters
FREEABLE = TABLE.loc[TABLE["freeable"], "key"].tolist()


@pytest.fixture(scope="module")
def fixed():
    return EngineLossModel(SPEC, OPT)


@pytest.fixture(scope="module")
def free_all():
    return EngineLossModel(SPEC, OPT, free=tuple(FREEABLE))


@pytest.fixture(scope="module")
def two_points(fixed):
    points = reference_map(SPEC)
    points = points[points["point_id"].isin(["n1000_l25", "n4000_l100"])].reset_index(drop=True)
    traces = fixed.complete_traces(points, None)
    return points, {k: traces[k] for k in ("p_cyl", "p_v2", "p_v3")}


def test_inventory_accounts_for_every_leaf():
    assert len(TABLE) == len(prm.inventory(SPEC))
    assert TABLE["key"].is_unique
    assert (TABLE["freeable"] == (TABLE["reason"] == "")).all()
    assert len(FREEABLE) >= 55
    numeric = TABLE[TABLE["freeable"]]
    assert numeric["nominal_si"].map(np.isfinite).all()
    for key in ("piston.top.tangential_force_N", "bearings.rod_clearance_ratio_1", "coolant_pump.k2_lpm_per_rpm",
                "valvetrain.limiting_shear_slope_1", "oil_pump.k3_1", "geometry.stroke_mm"):
        assert key in FREEABLE
    reasons = TABLE.set_index("key")["reason"]
    assert reasons["geometry.cylinders"].startswith("structural")
    assert reasons["combustion.start_of_combustion_degCA"].startswith("trace-only")
    assert reasons["valvetrain.roller_mass_g"].startswith("inactive")   # flat tappet engine


def test_nominal_equals_fixed_model_on_the_reference_map(fixed, free_all):
    points = reference_map(SPEC)
    traces = fixed.complete_traces(points, None)
    a = fixed.evaluate(points, traces)[OUTPUTS].to_numpy()
    b = free_all.evaluate(points, traces)[OUTPUTS].to_numpy()
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=0)


def _perturbed(key: str) -> float:
    """The key's TOML value moved by 3 % (inside its bounds), or by 0.5 of its unit if it is 0."""
    row = TABLE.set_index("key").loc[key]
    value = row["nominal"]
    if value == 0:
        return 0.5
    up = value * 1.03
    p = prm.select(SPEC, [key])[0]
    return up if p.upper is None or p.to_key_unit(p.upper) > up else value * 0.97


@pytest.mark.parametrize("key", FREEABLE)
def test_perturbed_equals_model_of_edited_spec(key, free_all, two_points):
    points, traces = two_points
    changes = {key: _perturbed(key)}
    if key.startswith("piston.stribeck."):   # the printed check value f_cr must follow B·S_cr^m
        st = {n: changes.get(f"piston.stribeck.{n}", getattr(SPEC.piston.stribeck, n)) for n in ("m", "ln_B", "S_cr")}
        changes["piston.stribeck.f_cr"] = float(np.exp(st["ln_B"]) * st["S_cr"] ** st["m"])
    edited = prm.edited_spec(SPEC, changes)
    values = free_all.params_nominal.copy()
    i = FREEABLE.index(key)
    values[i] = prm.select(edited, [key])[0].nominal
    got = free_all.evaluate(points, traces, params=values)[OUTPUTS].to_numpy()
    want = EngineLossModel(edited, OPT).evaluate(points, traces)[OUTPUTS].to_numpy()
    nominal = free_all.evaluate(points, traces)[OUTPUTS].to_numpy()
    assert np.max(np.abs(want - nominal) / np.abs(nominal)) > 1e-7    # the edit changes the losses
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=0)


@pytest.mark.parametrize(("key", "match"), [
    ("geometry.cylinders", "structural"), ("combustion.premixed_fraction", "trace-only"),
    ("valvetrain.roller_mass_g", "inactive"), ("piston.top.tension_N", "no such key"),
    ("calibration.k_bear", "factors"),
])
def test_unfreeable_keys_are_refused_with_the_reason(key, match):
    with pytest.raises(SpecError, match=match):
        EngineLossModel(SPEC, OPT, free=(key,))


def test_params_are_checked(free_all, two_points):
    points, traces = two_points
    with pytest.raises(Exception, match="params"):
        free_all.evaluate(points, traces, params=free_all.params_nominal[:-1])


def test_roller_engine_lists_its_parameters_and_frees_its_pin_radius(two_points):
    """A roller-follower engine: the contact geometry (R_f, offset) is tabulated at load, so those two keys are
    refused with the reason; the roller-pin radius (pin friction, symbolic) is free and equals a rebuild."""
    roller = prm.edited_spec(SPEC, {"valvetrain.follower": "roller"})
    table = EngineLossModel(roller, OPT).parameters.set_index("key")
    for key in prm.ROLLER_GEOMETRY:
        assert not table.loc[key, "freeable"] and "tabulated" in table.loc[key, "reason"]
        with pytest.raises(SpecError, match="tabulated"):
            EngineLossModel(roller, OPT, free=(key,))
    key = "valvetrain.roller_pin_radius_mm"
    assert table.loc[key, "freeable"]
    points, traces = two_points
    free = EngineLossModel(roller, OPT, free=(key,))
    radius_mm = 1.5 * table.loc[key, "nominal"]
    got = free.evaluate(points, traces, params=[radius_mm * 1e-3])[OUTPUTS].to_numpy()
    want = EngineLossModel(prm.edited_spec(roller, {key: radius_mm}), OPT) \
        .evaluate(points, traces)[OUTPUTS].to_numpy()
    assert np.max(np.abs(got - free.evaluate(points, traces)[OUTPUTS].to_numpy()) / np.abs(want)) > 1e-9
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=0)


def test_variable_scale_is_the_nominal_or_a_tenth_of_the_range():
    import numpy as np

    from mechloss_casadi.parameters import variable_scale

    scale = variable_scale([-2.0, 0.0, 0.0], [-5.0, -1.0, -np.inf], [5.0, 3.0, np.inf])
    np.testing.assert_array_equal(scale, [2.0, 0.4, 0.1])
