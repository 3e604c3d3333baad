"""Engine parameters as decision variables of the loss NLP: KKT at the optimum checked by central differences
and a 1-D scan, the film limit binding where expected, spec checks as constraints (Stribeck f_cr < f0 stops
the optimiser), the joint NLP and the shipped problem file."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi import parameters as prm
from mechloss_casadi.errors import SpecError
from mechloss_casadi.optimisation import LossOptimiser, OptimisationLimits
from mechloss_casadi.points import reference_map
from mechloss_casadi.spec_checks import spec_checks

SPEC = load_engine("tormos2018")
KEY = "bearings.rod_clearance_ratio_1"
OPT = ModelOptions(n_samples=180)
PROBLEM = Path(__file__).resolve().parent.parent / "problems" / "rod_clearance_oil_temperature.toml"


def _point(pid: str) -> pd.DataFrame:
    return reference_map(SPEC).set_index("point_id").loc[[pid]].reset_index()


@pytest.fixture(scope="module")
def clearance_model():
    return EngineLossModel(SPEC, OPT, free=(KEY,))


@pytest.fixture(scope="module")
def film_limited(clearance_model):
    opt = LossOptimiser(clearance_model, _point("n3000_l100"), free=("T_oil",), design=(KEY,),
                        limits=OptimisationLimits.from_table({"rod_film_min_um": 2.0}))
    return opt, opt.solve()


def test_film_limit_binds_and_the_optimum_satisfies_kkt(film_limited):
    opt, res = film_limited
    assert res.active_set == ["rod_film@n3000_l100"]
    row = next(j for j, grp in enumerate(opt.groups) if grp.name == "rod_film")

    def loss(x):
        return float(opt.function(x, res.factors)[0])

    def film(x):                                            # true per-sample minimum / limit
        return float(np.asarray(opt.true_minima(x, res.factors)).ravel()[row])

    assert film(res.x) == pytest.approx(1.0, abs=1e-6)
    step = 1e-4
    ratios = []
    for j in range(2):                                      # T_oil, clearance: ∂N/∂x_j = λ·∂h/∂x_j (KKT)
        e = np.zeros(2)
        e[j] = step
        dn = (loss(res.x + e) - loss(res.x - e)) / (2 * step)
        dh = (film(res.x + e) - film(res.x - e)) / (2 * step)
        ratios.append(dn / dh)
    assert ratios[0] > 0 and ratios[0] == pytest.approx(ratios[1], rel=1e-2)
    # the reported shadow price dN*/d(limit) is the same multiplier, per µm of film
    price = res.constraints.set_index("name").loc["rod_film", "shadow_price"]
    assert price == pytest.approx(ratios[0] / 2.0, rel=2e-2)


def test_one_dimensional_scans_at_the_optimum(film_limited):
    """Over the clearance (at the optimal oil temperature) and over the oil temperature (at the optimal
    clearance) no feasible scan point is cheaper; hotter oil would be cheaper but thins the film below
    the limit, so the limit stops the oil temperature."""
    opt, res = film_limited
    row = next(j for j, grp in enumerate(opt.groups) if grp.name == "rod_film")
    best = float(opt.function(res.x, res.factors)[0])
    cheaper_infeasible = {}
    for j, name in enumerate(("T_oil", "clearance")):
        cheaper_infeasible[name] = 0
        for rel in np.linspace(-0.05, 0.05, 11):
            x = res.x.copy()
            x[j] = res.x[j] + rel * (1.0 if j == 0 else res.x[j])     # ±0.5 K of oil, ±5 % of clearance
            n = float(opt.function(x, res.factors)[0])
            feasible = float(np.asarray(opt.true_minima(x, res.factors)).ravel()[row]) >= 1.0 - 1e-7
            if feasible:
                assert n >= best * (1 - 1e-9), (name, rel)
            cheaper_infeasible[name] += (not feasible) and n < best
    assert cheaper_infeasible["T_oil"] > 0


def test_stribeck_check_stops_the_dry_friction_coefficient_at_f_cr():
    key = "piston.stribeck.f0"
    model = EngineLossModel(SPEC, OPT, free=(key,))
    opt = LossOptimiser(model, _point("n1000_l25"), free=(), design=(key,))
    res = opt.solve()
    # lower f0 lowers the mixed ring friction [T18 Eq. 11]: the schema bound 0.02 is below f_cr = B·S_cr^m
    assert res.design["value"].iloc[0] == pytest.approx(SPEC.piston.stribeck.f_cr, rel=1e-5)
    assert res.active_set == ["stribeck_f_cr_below_f0@all"]
    assert not res.bounds["active"].any()


def test_clearance_check_is_c_over_r_of_the_resolved_bearing(clearance_model):
    (check,) = [c for c in spec_checks(clearance_model) if c.name == "rod_bearing_clearance_ratio"]
    edited = prm.edited_spec(SPEC, {KEY: 0.004})
    rod = edited.bearings.resolved(edited.geometry.bore, edited.geometry.cylinders).rod
    assert float(check.ratio([0.004])) * check.maximum == pytest.approx(rod.clearance / (0.5 * rod.diameter),
                                                                        rel=1e-12)
    assert [c.name for c in spec_checks(clearance_model)] == ["rod_bearing_clearance_ratio"]  # L/D not moved


def test_design_parameters_must_be_free_and_bounded_inside_the_schema(clearance_model):
    point = _point("n3000_l100")
    with pytest.raises(SpecError, match=r"piston\.top\.tangential_force_N.*not free in the model"):
        LossOptimiser(clearance_model, point, free=("T_oil",), design=("piston.top.tangential_force_N",))
    with pytest.raises(SpecError, match=r"design bounds of bearings\.rod_clearance_ratio_1.*allowed range"):
        LossOptimiser(clearance_model, point, free=("T_oil",), design=(KEY,), design_bounds={KEY: (1e-3, 0.02)})


def test_joint_nlp_with_a_design_parameter_at_delta_zero_is_the_sequential_optimum(clearance_model):
    from mechloss_casadi.bench import load_bench
    from mechloss_casadi.optimisation import CalibrationBlock, JointProblem
    from mechloss_casadi.problems import bench_path

    opt = LossOptimiser(clearance_model, _point("n2000_l100"), free=("T_oil",), design=(KEY,))
    bench, _ = load_bench(bench_path("virtual_pnh_b", Path(".")), SPEC.geometry, clearance_model.grid)
    res = JointProblem(opt, CalibrationBlock.from_bench(clearance_model, bench)).solve(0.0)
    assert res.low.objective == pytest.approx(res.sequential.objective, rel=1e-6)
    assert res.low.design["value"].iloc[0] == pytest.approx(res.sequential.design["value"].iloc[0], rel=1e-4)


def test_shipped_problem_file_runs_with_the_solve_command(tmp_path, capsys):
    from mechloss_casadi.cli import main

    assert main(["solve", str(PROBLEM), "--out", str(tmp_path / "out")]) == 0
    design = pd.read_csv(tmp_path / "out" / "design.csv")
    assert list(design["key"]) == [KEY] and 0.0005 < design["value"].iloc[0] < 0.004
    active = pd.read_csv(tmp_path / "out" / "constraints.csv").query("active")
    assert set(active["name"]) == {"rod_film"}
    assert "Design parameters" in (tmp_path / "out" / "report.md").read_text()


def test_free_parameter_not_designed_keeps_its_nominal_value_and_the_map_separable(clearance_model):
    """A parameter free in the model but not a design variable stays at its nominal value: the optimiser of two
    points (solved point by point) finds the optimum of the model without free parameters (was a DataError on
    the params input)."""
    pts = reference_map(SPEC).set_index("point_id").loc[["n2500_l25", "n1000_l50"]].reset_index()
    opt = LossOptimiser(clearance_model, pts)
    plain = LossOptimiser(EngineLossModel(SPEC, OPT), pts).solve()
    assert opt.separable
    res = opt.solve()
    assert res.objective == pytest.approx(plain.objective, rel=1e-9)
    assert np.allclose(res.x, plain.x, atol=1e-5)
