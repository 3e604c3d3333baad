"""The main job and the CLI: results folder contents, atomic writes, user points, clear errors."""

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import BUILTIN_ENGINES, COMPONENTS, load_engine
from mechloss_casadi import run as run_module
from mechloss_casadi.cli import main
from mechloss_casadi.studies import follower_study

SAMPLES = "180"


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("job") / "results"
    assert main(["run", "--samples", SAMPLES, "--out", str(out)]) == 0
    return out


def test_main_job_writes_the_study(results):
    names = {p.name for p in results.iterdir()}
    assert {"summary.md", "map_components.csv", "map_points_SI.csv", "breakdown.png", "follower_study.csv",
            "follower_study.png", "pressure_traces_summary.csv", "baseline_pnh_comparison.csv",
            "chen_flynn_fmep_table.csv", "stribeck_top_ring.png", "bearing_film_rod.png", "bearing_orbit_rod1.png",
            "cam_exhaust_forces.png"} <= names
    present = COMPONENTS[:6]                                  # the reference engine has no other auxiliary
    for c in present:
        assert f"map_{c}_power_kW.png" in names and f"map_{c}_fuel_energy_pct.png" in names
    tidy = pd.read_csv(results / "map_components.csv")
    assert len(tidy) == 28 * len(present) and not any(f"map_{c}_power_kW.png" in names for c in COMPONENTS[6:])
    shares = tidy.groupby("point_id")["share_pct"].sum()
    np.testing.assert_allclose(shares, 100.0, rtol=1e-10)     # the breakdown closes at every point (CSV: 12 digits)
    summary = (results / "summary.md").read_text()
    assert "Rolling follower" in summary and "paper_band_pct" in summary


@pytest.mark.parametrize("engine", [e for e in BUILTIN_ENGINES if e != "tormos2018"])
def test_main_job_runs_on_every_built_in_engine(engine, tmp_path):
    """Each built-in engine's main job completes; a component the paper has no band for (the air-cooled
    engine's fan and alternator) gets an empty band, the others the paper's."""
    out = tmp_path / engine
    assert main(["run", "--engine", engine, "--samples", "72", "--out", str(out)]) == 0
    tidy = pd.read_csv(out / "map_components.csv")
    summary = (out / "summary.md").read_text()
    assert "paper_band_pct" in summary and np.isfinite(tidy["power_kW"]).all()
    if engine == "lombardini15ld500":
        assert {"cooling_fan", "alternator"} <= set(tidy["component"]) and "coolant_pump" not in set(tidy["component"])


def test_failed_run_leaves_nothing(tmp_path, monkeypatch):
    def broken(*_args, **_kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(run_module, "save_figure", broken)
    monkeypatch.setattr(run_module, "_write_map_outputs", broken)
    out = tmp_path / "results"
    with pytest.raises(RuntimeError, match="disk full"):
        main(["run", "--samples", SAMPLES, "--out", str(out)])
    assert list(tmp_path.iterdir()) == []


def test_evaluate_user_points(tmp_path, capsys):
    points = tmp_path / "points.csv"
    pd.DataFrame({"point_id": ["a", "b"], "speed_rpm": [1500, 3500], "load_pct": [40, 90],
                  "T_oil_degC": [95, 110]}).to_csv(points, index=False)
    out = tmp_path / "eval"
    assert main(["evaluate", "--engine", "tormos2018", "--points", str(points), "--out", str(out),
                 "--samples", SAMPLES]) == 0
    table = pd.read_csv(out / "points_SI.csv")
    assert list(table["point_id"]) == ["a", "b"]
    assert (table["N_total_W"] > 0).all()
    assert "total_kW" in capsys.readouterr().out


def test_evaluate_bad_column_names_it(tmp_path, capsys):
    points = tmp_path / "points.csv"
    pd.DataFrame({"speed": [1500], "load_pct": [40]}).to_csv(points, index=False)
    code = main(["evaluate", "--engine", "tormos2018", "--points", str(points), "--out", str(tmp_path / "x"),
                 "--samples", SAMPLES])
    assert code == 2
    assert "'speed'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_roller_follower_reduces_cam_friction():
    study = follower_study(load_engine("tormos2018"), n_samples=int(SAMPLES))
    assert (study["roller_W"] < study["tappet_W"]).all()
    assert (study["reduction_pct"] > 20.0).all()
