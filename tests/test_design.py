"""D-optimal experiment design: better than the grid and than random subsets, equal to brute force on a small
candidate set, reproducible, refuses a singular design, and its predicted σ is the σ a calibration reports on a
virtual bench at the chosen points."""

import itertools

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import load_engine
from mechloss_casadi.cli import main
from mechloss_casadi.design import d_optimal, design_experiment, log_det, point_information
from mechloss_casadi.errors import DataError
from mechloss_casadi.points import read_points, reference_map

SPEC = load_engine("tormos2018")
FACTORS = ["calibration.k1_pis", "calibration.k2_pis_per_rpm", "calibration.k_bear", "calibration.k_valv"]


@pytest.fixture(scope="module")
def candidates():
    """The Table 3 grid at two oil temperatures (56 candidates)."""
    grid = reference_map(SPEC)
    hot = grid.assign(T_oil=grid["T_oil"] + 20.0, point_id=grid["point_id"] + "_hot")
    return pd.concat([grid, hot], ignore_index=True)


@pytest.fixture(scope="module")
def info(candidates):
    rows = point_information(SPEC, FACTORS, candidates).rows
    return np.einsum("icj,ick->ijk", rows, rows)


def _brute_force(info, n):
    return max(itertools.combinations(range(len(info)), n), key=lambda s: np.linalg.slogdet(info[list(s)].sum(0))[1])


def test_d_optimal_beats_the_grid_prefix_and_random_subsets(info):
    n = 8
    best = log_det(info[d_optimal(info, n)].sum(axis=0))
    assert best >= log_det(info[:n].sum(axis=0))
    rng = np.random.default_rng(3)
    for _ in range(20):
        assert best >= log_det(info[rng.choice(len(info), n, replace=False)].sum(axis=0))


def test_d_optimal_28_points_beat_the_table3_grid_they_include(info):
    """The candidates hold the 28 grid points themselves (first 28) and the grid 20 K hotter: 28 D-optimal
    points cannot be worse than the grid, and the exchange finds better ones."""
    assert log_det(info[d_optimal(info, 28)].sum(axis=0)) > log_det(info[:28].sum(axis=0)) + 0.1


def test_greedy_plus_exchange_equals_brute_force_on_eight_candidates():
    two = point_information(SPEC, ["calibration.k_bear", "piston.top.tangential_force_N"],
                            reference_map(SPEC).iloc[::3].head(8)).rows
    small = np.einsum("icj,ick->ijk", two, two)
    assert d_optimal(small, 3) == sorted(_brute_force(small, 3))
    rng = np.random.default_rng(11)                    # and on random rank-one informations of 3 parameters
    for _ in range(10):
        v = rng.normal(size=(8, 3)) * rng.uniform(0.1, 3.0, size=(8, 1))
        rand = np.einsum("ij,ik->ijk", v, v)
        assert d_optimal(rand, 4) == sorted(_brute_force(rand, 4))


def test_fewer_points_than_keys_is_refused_by_name(info):
    with pytest.raises(DataError, match=r"fewer points than keys is singular.*--n >= 4"):
        d_optimal(info, 3)
    with pytest.raises(DataError, match="from 56 candidates"):
        d_optimal(info, 57)


def test_ties_go_to_the_earlier_candidate():
    v = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    assert d_optimal(np.einsum("ij,ik->ijk", v, v), 2) == [0, 2]


@pytest.mark.parametrize("channels", ["total", "components"])
def test_predicted_sigma_is_the_calibration_sigma_on_a_virtual_bench(channels):
    from mechloss_casadi import EngineLossModel, ModelOptions
    from mechloss_casadi.identification import bench_observations, fit_parameters, free_set
    from mechloss_casadi.virtual_bench import Noise, measure, model_truth

    free = ["calibration.k_bear", "calibration.k_valv", "piston.top.tangential_force_N"]
    grid = reference_map(SPEC)
    design = design_experiment(SPEC, free, grid, 6, channels=channels)
    points = grid.iloc[design.chosen].reset_index(drop=True)
    model = EngineLossModel(SPEC, ModelOptions(n_samples=180))
    truth = model_truth(model, points, factors=SPEC.calibration, seal_torque_per_speed=0.0)
    bench = measure(truth, model, Noise.off(), components=True, stated=Noise())   # exact readings, Table 2 σ
    fit = fit_parameters(SPEC, free, bench_observations(bench, model, channels))
    assert fit.fit.values == pytest.approx(design.candidates.free.theta0, rel=1e-6)
    # the fit reports s·√diag((JᵀJ)⁻¹) with s² the residual variance; the design assumes σ known (s = 1). Exact
    # readings can be matched exactly (s² = 0), so √diag((JᵀJ)⁻¹) from the fit's Jacobian at its optimum
    j_theta = fit.fit.jacobian_x / free_set(SPEC, free).scale()
    reported = np.sqrt(np.diag(np.linalg.inv(j_theta.T @ j_theta)))
    assert reported == pytest.approx(design.candidates.sigma(design.chosen), rel=1e-6)


def test_command_writes_a_reproducible_design(tmp_path, candidates):
    csv = tmp_path / "candidates.csv"
    candidates = candidates.iloc[::2]
    frame = candidates.assign(speed_rpm=candidates["speed"] * 30 / np.pi, load_pct=100 * candidates["load"],
                              T_oil_degC=candidates["T_oil"] - 273.15)[["point_id", "speed_rpm", "load_pct",
                                                                         "T_oil_degC"]]
    frame.to_csv(csv, index=False)
    outs = []
    for name in ("a", "b"):
        args = ["design-experiment", "--engine", "tormos2018", "--free", ",".join(FACTORS), "--candidates",
                str(csv), "--n", "10", "--samples", "72", "--out", str(tmp_path / name)]
        assert main(args) == 0
        outs.append((tmp_path / name / "design_points.csv").read_text())
    assert outs[0] == outs[1]
    chosen = read_points(tmp_path / "a" / "design_points.csv", SPEC)
    assert len(chosen) == 10 and set(chosen["point_id"]) <= set(candidates["point_id"])
    report = (tmp_path / "a" / "report.md").read_text()
    assert "log det" in report and "reference" in report
    table = pd.read_csv(tmp_path / "a" / "design.csv")
    assert list(table["key"]) == FACTORS
    assert main(["design-experiment", "--engine", "tormos2018", "--free", ",".join(FACTORS), "--candidates",
                 str(csv), "--n", "3", "--out", str(tmp_path / "c")]) == 2
