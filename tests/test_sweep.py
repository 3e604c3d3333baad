"""Sweeps: designs with known properties, Sobol indices of a function with known indices (Ishigami), engine
variants equal to models rebuilt from edited specs, the same table from one process, a local cluster and a
separately started scheduler with workers, survival of a killed worker and a killed client."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from mechloss_casadi.engine.spec import load_engine
from mechloss_casadi.errors import OutputError, SpecError
from mechloss_casadi.model import EngineLossModel, ModelOptions
from mechloss_casadi.parameters import edited_spec
from mechloss_casadi.points import reference_map
from mechloss_casadi.problems import load_problem
from mechloss_casadi.sweeps import analysis, design, read_sweep, sweep
from mechloss_casadi.sweeps.config import parse_sweep

SAMPLES = 120
POINTS = ("n1000_l25", "n4000_l100")
KEYS = ("piston.top.tangential_force_N", "bearings.rod_clearance_ratio_1", "calibration.k_valv")


def sweep_text(design_name: str = "saltelli", variants: int = 64, extra: str = "", chunk_seconds: float = 1.0,
               outputs=("N_total", "fmep_total", "piston", "bearings", "rod_film_min")) -> str:
    ranges = {"piston.top.tangential_force_N": "relative = [0.95, 1.05]",
              "bearings.rod_clearance_ratio_1": "relative = [0.95, 1.05]",
              "calibration.k_valv": "low = 0.9\nhigh = 1.1"}
    params = "".join(f'\n[[parameters]]\nkey = "{k}"\n{ranges[k]}\n' for k in KEYS)
    return (f'[sweep]\ndesign = "{design_name}"\nvariants = {variants}\nseed = 3\nsamples = {SAMPLES}\n'
            f'chunk_seconds = {chunk_seconds}\noutputs = {list(outputs)!r}\n'.replace("'", '"')
            + f'[points]\ngrid = "ids"\nids = {list(POINTS)!r}\n'.replace("'", '"') + params + extra)


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory):
    """A Saltelli sweep over 3 continuous keys, run in this process (the reference table)."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write(folder, sweep_text(extra="[analysis]\nsobol = true\nbootstrap = 100\n"))
    return path, sweep(path, folder / "out", workers=0, progress=lambda m: None)


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    """24 variants in chunks of one variant (24 tasks), run in this process: the reference of the Dask tests."""
    folder = tmp_path_factory.mktemp("small")
    path = write(folder, sweep_text("latin_hypercube", 24, chunk_seconds=1e-6, outputs=("N_total", "rod_film_min")))
    return path, sweep(path, folder / "out", workers=0, progress=lambda m: None)


# ------------------------------------------------------------------------------------------ the file
@pytest.mark.parametrize(("edit", "message"), [
    ("[sweep]\ndesign = 'latin_hypercube'\nbogus = 1\n[[parameters]]\nkey='a'\nlow=0\nhigh=1\n", "unknown key"),
    ("[sweep]\n[[parameters]]\nkey = 'a'\nlow = 1.0\n", "takes high/low or relative"),
    ("[sweep]\n[[parameters]]\nkey = 'a'\nlow = 2.0\nhigh = 1.0\n", "must be < high"),
    ("[sweep]\ndesign = 'latin_hypercube'\n[analysis]\nsobol = true\n[[parameters]]\nkey='a'\nlow=0\nhigh=1\n",
     "needs sweep.design = 'saltelli'"),
    ("[sweep]\n[[parameters]]\nkey='a'\nlow=0\nhigh=1\n[[parameters]]\nkey='a'\nlow=0\nhigh=1\n", "more than once"),
    ("[sweep]\n", "needs at least one"),
    ("[sweep]\ndesign = 'full_factorial'\n[[parameters]]\nkey='a'\nlow=0\nhigh=1\n", "levels"),
    ("[sweep]\nkind = 'uncertainty'\n", "sweep.calibration"),
    ("[sweeps]\n", "unknown table"),
    ("[sweep]\ndesign = 'saltelli'\n[[parameters]]\nkey='a'\ndistribution='normal'\nmean=1\nsd=0.1\n",
     "samples uniform ranges"),
])
def test_bad_sweep_files_are_refused_naming_the_key(edit, message):
    with pytest.raises(SpecError, match=message):
        parse_sweep(edit, Path("."))


def test_unknown_and_trace_only_keys_are_refused(tmp_path):
    bad = sweep_text().replace("bearings.rod_clearance_ratio_1", "bearings.no_such_key")
    with pytest.raises(SpecError, match="no such key"):
        sweep(write(tmp_path, bad), tmp_path / "o", workers=0)
    trace_only = sweep_text().replace("bearings.rod_clearance_ratio_1", "geometry.compression_ratio")
    with pytest.raises(SpecError, match=r"\[\[structural\]\]"):
        sweep(write(tmp_path, trace_only), tmp_path / "o", workers=0)


# ------------------------------------------------------------------------------------------ designs
def test_latin_hypercube_has_one_sample_per_stratum_and_sobol_needs_a_power_of_two():
    u = design.unit_cube("latin_hypercube", 50, 3, seed=1)
    for j in range(3):
        assert sorted(np.floor(u[:, j] * 50).astype(int)) == list(range(50))
    assert design.unit_cube("sobol", 64, 2, seed=1).shape == (64, 2)
    with pytest.raises(SpecError, match="power of 2"):
        design.unit_cube("sobol", 60, 2, seed=1)


def test_distributions_map_the_unit_cube_to_their_moments():
    u = design.unit_cube("latin_hypercube", 20000, 1, seed=4)[:, 0]
    text = "[sweep]\n[[parameters]]\nkey='a'\ndistribution='{d}'\nmean=2.0\nsd=0.3\n"
    for d in ("normal", "lognormal"):
        p = parse_sweep(text.format(d=d), Path(".")).parameters[0]
        x = design.from_unit(p, u, nominal=1.0)
        assert abs(x.mean() - 2.0) < 2e-3 and abs(x.std() - 0.3) < 3e-3
        assert d == "normal" or x.min() > 0.0


def test_full_factorial_and_structural_choices_cross():
    text = ("[sweep]\ndesign='full_factorial'\n[[parameters]]\nkey='a'\ndistribution='levels'\nlevels=[1.0, 2.0, 3.0]"
            "\n[[parameters]]\nkey='b'\ndistribution='levels'\nlevels=[5.0, 6.0]\n[[structural]]\nkey='c'\n"
            "choices=['x', 'y']\n")
    v = design.variants(parse_sweep(text, Path(".")), {"a": 1.0, "b": 1.0})
    assert len(v) == 12 and list(v.variant_id) == list(range(12))
    assert len(v.drop_duplicates(["a", "b", "c"])) == 12


def test_covariance_draws_reproduce_the_covariance():
    mean = pd.Series({"x": 1.0, "y": -2.0})
    cov = pd.DataFrame([[0.04, 0.018], [0.018, 0.09]], index=mean.index, columns=mean.index)
    draws = design.covariance_variants(mean, cov, 40000, seed=5)
    np.testing.assert_allclose(draws.cov().to_numpy(), cov.to_numpy(), atol=3e-3)
    with pytest.raises(SpecError, match="positive semi-definite"):
        design.covariance_variants(mean, cov * np.array([[1.0, 5.0], [5.0, 1.0]]), 10, seed=5)


# ------------------------------------------------------------------------------------------ analysis
def test_sobol_indices_of_the_ishigami_function():
    """Ishigami (a = 7, b = 0.1) on [−π, π]³: S1 = 0.3139, 0.4424, 0; ST = 0.5576, 0.4424, 0.2437 (Ishigami &
    Homma 1990; values as tabulated by Saltelli et al. 2008, Global Sensitivity Analysis, §2.9)."""
    text = "[sweep]\ndesign='saltelli'\nvariants=4096\nseed=11\n" + "".join(
        f"[[parameters]]\nkey='x{i}'\nlow={-math.pi}\nhigh={math.pi}\n" for i in range(3))
    sw = parse_sweep(text, Path("."))
    v = design.variants(sw, {f"x{i}": 0.0 for i in range(3)})
    x = v[["x0", "x1", "x2"]].to_numpy()
    y = np.sin(x[:, 0]) + 7.0 * np.sin(x[:, 1]) ** 2 + 0.1 * x[:, 2] ** 4 * np.sin(x[:, 0])
    results = pd.DataFrame({"variant_id": v.variant_id, "point_id": "p", "y": y})
    problem = design.salib_problem(sw.parameters, {f"x{i}": 0.0 for i in range(3)})
    table = analysis.sobol_indices(problem, results, ["y"], resamples=300, seed=1).query("point_id == 'p'")
    exact_s1, exact_st = [0.3139, 0.4424, 0.0], [0.5576, 0.4424, 0.2437]
    assert np.all(np.abs(table.S1 - exact_s1) <= table.S1_conf95 + 0.01)
    assert np.all(np.abs(table.ST - exact_st) <= table.ST_conf95 + 0.01)


def test_pareto_front_is_the_non_dominated_set():
    rng = np.random.default_rng(2)
    t = pd.DataFrame({"variant_id": range(200), "f": rng.random(200), "g": rng.random(200)})
    front = analysis.pareto_front(t, "f", "g")
    dominated = [any((o.f <= r.f) and (o.g >= r.g) and (o.f < r.f or o.g > r.g) for o in t.itertuples())
                 for r in front.itertuples()]
    assert not any(dominated)
    others = t[~t.variant_id.isin(front.variant_id)]
    assert all(((front.f <= r.f) & (front.g >= r.g)).any() for r in others.itertuples())


# ------------------------------------------------------------------------------------------ the engine
def test_variants_equal_models_rebuilt_from_edited_specs(reference_sweep):
    """The sweep's one model with params/factors inputs = a model built from the edited TOML, per variant."""
    _, result = reference_sweep
    spec = load_engine("tormos2018")
    points = reference_map(spec).set_index("point_id").loc[list(POINTS)].reset_index()
    for vid in (0, 5, len(result.variants) - 1):
        row = result.variants.set_index("variant_id").loc[vid]
        edited = edited_spec(spec, {k: float(row[k]) for k in KEYS})
        table = EngineLossModel(edited, ModelOptions(n_samples=SAMPLES)).evaluate(points)
        got = result.results[result.results.variant_id == vid]
        np.testing.assert_allclose(got["N_total_W"].to_numpy(), table["N_total"].to_numpy(), rtol=1e-10)
        np.testing.assert_allclose(got["rod_film_min_um"].to_numpy(), 1e6 * table["rod_film_min"].to_numpy(),
                                   rtol=1e-10)


def test_sobol_on_the_engine_sums_below_one_and_ranks_as_the_local_gradient(reference_sweep):
    """±5 % ranges keep N_total near-linear: then S_i ≈ (∂N/∂θ_i · Δθ_i)² / Σ_j (…)² (uniform inputs)."""
    _, result = reference_sweep
    si = result.tables["sobol_indices"].query("point_id == 'n4000_l100' and output == 'N_total_W'")
    assert si.S1.sum() <= 1.0 + si.S1_conf95.max()
    spec = load_engine("tormos2018")
    free = KEYS[:2]
    model = EngineLossModel(spec, ModelOptions(n_samples=SAMPLES), free=free)
    points = reference_map(spec).set_index("point_id").loc[["n4000_l100"]].reset_index()
    table = model.evaluate(points)
    f = model.function
    args = {n: ca.MX.sym(n, f.size_in(n)) for n in f.name_in()}
    grad = ca.Function("g", list(args.values()), [ca.jacobian(f.call(args)["N_total"], args["params"])],
                       list(args), ["g"])
    traces = model.complete_traces(points, None)
    values = {n: points[n].iloc[0] for n in ("speed", "fuel", "T_oil", "T_coolant", "p_rail")}
    g = np.asarray(grad(**values, coolant_flow=0.0, **{k: traces[k][0] for k in ("p_cyl", "p_v2", "p_v3")},
                        factors=spec.calibration.vector(), params=model.params_nominal)["g"]).ravel()
    width = 0.1 * model.params_nominal                      # relative [0.95, 1.05]
    valv = table["valvetrain"].iloc[0] / spec.calibration.k_valv * 0.2   # k_valv on [0.9, 1.1]
    linear = np.array([*(g * width), valv]) ** 2
    assert list(np.argsort(-linear)) == list(np.argsort(-si.ST.to_numpy()))
    share = linear / linear.sum()
    assert np.all(np.abs(si.S1.to_numpy() - share) <= si.S1_conf95.to_numpy() + 0.02), (si, share)
    assert np.all(np.abs(si.ST.to_numpy() - share) <= si.ST_conf95.to_numpy() + 0.02), (si, share)


def test_structural_variants_use_one_model_per_choice(tmp_path):
    text = sweep_text("latin_hypercube", 2, extra='[[structural]]\nkey = "lubricant.oil"\nchoices = ["0W-20", '
                      '"10W-30"]\n', outputs=("N_total",))
    result = sweep(write(tmp_path, text), tmp_path / "o", workers=0, progress=lambda m: None)
    spec = load_engine("tormos2018")
    points = reference_map(spec).set_index("point_id").loc[list(POINTS)].reset_index()
    for vid in (0, 3):
        row = result.variants.set_index("variant_id").loc[vid]
        edited = edited_spec(spec, {k: (row[k] if k == "lubricant.oil" else float(row[k]))
                                    for k in (*KEYS, "lubricant.oil")})
        ref = EngineLossModel(edited, ModelOptions(n_samples=SAMPLES)).evaluate(points)["N_total"].to_numpy()
        np.testing.assert_allclose(result.results.query("variant_id == @vid").N_total_W, ref, rtol=1e-10)


def test_uncertainty_band_of_the_factors_is_the_linear_propagation(tmp_path):
    """N_total is linear in the Eq-65 factors, so its variance is exactly Nᵀ Σ N: the sampled sd must match."""
    spec = load_engine("tormos2018")
    cal = tmp_path / "cal"
    cal.mkdir()
    from mechloss_casadi.engine.spec import spec_to_toml

    (cal / "engine.toml").write_text(spec_to_toml(spec), encoding="utf-8")
    keys = ["calibration.k_bear", "calibration.k_valv"]
    cov = np.array([[0.04, -0.01], [-0.01, 0.09]])
    pd.DataFrame(cov, index=keys, columns=keys).to_csv(cal / "covariance.csv")
    text = (f'[sweep]\nkind = "uncertainty"\ncalibration = "cal"\nvariants = 800\nseed = 9\nsamples = {SAMPLES}\n'
            f'outputs = ["N_total"]\n[points]\ngrid = "ids"\nids = ["n2000_l100"]\n')
    result = sweep(write(tmp_path, text), tmp_path / "o", workers=0, progress=lambda m: None)
    table = EngineLossModel(spec, ModelOptions(n_samples=SAMPLES)).evaluate(
        reference_map(spec).query("point_id == 'n2000_l100'"))
    n = np.array([table.bearings.iloc[0] / spec.calibration.k_bear, table.valvetrain.iloc[0] / spec.calibration.k_valv])
    band = result.tables["uncertainty"].query("point_id == 'n2000_l100'").iloc[0]
    assert band["sd"] == pytest.approx(math.sqrt(n @ cov @ n), rel=0.08)   # 800 draws: sd error ≈ 2.5 % (3σ)
    assert band["mean"] == pytest.approx(table.N_total.iloc[0], rel=2e-3)


# ------------------------------------------------------------------------------------------ the folder
def test_a_folder_that_is_not_a_sweep_or_holds_another_sweep_is_refused(tmp_path, reference_sweep):
    path, _ = reference_sweep
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("mine", encoding="utf-8")
    with pytest.raises(OutputError, match="not a mechloss sweep"):
        sweep(path, user, workers=0)
    assert [p.name for p in user.iterdir()] == ["notes.txt"]
    other = write(tmp_path, sweep_text(variants=4), "other.toml")
    with pytest.raises(OutputError, match="different sweep"):
        sweep(other, path.parent / "out", workers=0)


def test_a_finished_sweep_reruns_without_computing(reference_sweep):
    path, first = reference_sweep
    again = sweep(path, first.folder, workers=0, progress=lambda m: None)
    assert again.computed_chunks == 0
    pd.testing.assert_frame_equal(again.results, first.results)


# ------------------------------------------------------------------------------------------ Dask
def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.slow
def test_local_cluster_gives_the_same_table(small_sweep, tmp_path):
    path, first = small_sweep
    result = sweep(path, tmp_path / "dask", workers=2, progress=lambda m: None)
    assert result.computed_chunks == 24
    pd.testing.assert_frame_equal(result.results, first.results)


@pytest.mark.slow
def test_local_cluster_workers_get_the_worker_config():
    """The local cluster's workers get `WORKER_CONFIG`: no 10 ms stack sampling, and glibc's dynamic mmap
    threshold instead of the nanny's 64 KiB trim (together +40 % CPU per chunk), in config and environment."""
    import dask

    from mechloss_casadi.sweeps.execute import WORKER_CONFIG, _client

    client, cluster = _client(None, 2, lambda m: None)
    try:
        malloc = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_")
        seen = client.run(lambda: ({k: dask.config.get(k) for k in WORKER_CONFIG},
                                   {k: os.environ.get(k) for k in malloc}))
    finally:
        client.close()
        cluster.close()
    assert len(seen) == 2
    for config, environ in seen.values():
        assert config == WORKER_CONFIG
        assert environ == {"MALLOC_TRIM_THRESHOLD_": str(64 * 2**20), "MALLOC_MMAP_THRESHOLD_": str(32 * 2**20)}


def test_the_documented_dask_worker_config_is_the_local_clusters():
    """docs/scaling.md's YAML for `dask worker` holds exactly `WORKER_CONFIG`."""
    import yaml

    from mechloss_casadi.sweeps.execute import WORKER_CONFIG

    text = (Path(__file__).resolve().parents[1] / "docs" / "scaling.md").read_text(encoding="utf-8")
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]

    def flat(tree, prefix=""):
        for key, value in tree.items():
            name = f"{prefix}.{key}" if prefix else key
            yield from flat(value, name) if isinstance(value, dict) else [(name, value)]

    documented = dict(flat(yaml.safe_load(block)))
    assert documented == WORKER_CONFIG


@pytest.mark.slow
def test_external_scheduler_with_a_killed_worker_gives_the_same_table(small_sweep, tmp_path):
    """A scheduler and two workers started by hand (`dask scheduler`, `dask worker`); one worker is killed as
    soon as the first chunk arrives: Dask recomputes its chunks on the other, the table is the same."""
    small, first = small_sweep
    bin_dir = Path(sys.executable).parent
    scheduler_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--port", "0", "--dashboard-address", ":0",
                               "--scheduler-file", str(scheduler_file)], env=_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if scheduler_file.exists() and scheduler_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nworkers", "1",
                                           "--nthreads", "1", "--no-dashboard"], env=_env(),
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        killed = []

        def kill_one(message: str) -> None:
            if message.startswith("chunks") and not killed:
                procs[1].send_signal(signal.SIGKILL)
                killed.append(message)

        result = sweep(small, tmp_path / "remote", scheduler=address, progress=kill_one)
        assert killed and procs[1].wait(10) != 0
        pd.testing.assert_frame_equal(result.results, first.results)
    finally:
        for p in procs:
            p.kill()
            p.wait(10)


@pytest.mark.slow
def test_a_killed_client_resumes_without_recomputing_finished_chunks(small_sweep, tmp_path):
    small, first = small_sweep
    out = tmp_path / "resume"
    proc = subprocess.Popen([sys.executable, "-m", "mechloss_casadi.cli", "sweep", str(small), "--out", str(out),
                             "--workers", "0"], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        manifest = out / "sweep_manifest.json"
        deadline = time.time() + 240
        while time.time() < deadline:
            try:
                done = json.loads(manifest.read_text())["done"]
            except (OSError, ValueError):
                done = []
            if len(done) >= 2:
                break
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    state = json.loads(manifest.read_text())
    finished = {i: (out / "chunks" / f"chunk-{i:06d}.parquet").stat().st_mtime_ns for i in state["done"]}
    assert 2 <= len(finished) < state["chunks"]
    result = sweep(small, out, workers=0, progress=lambda m: None)
    assert result.computed_chunks == state["chunks"] - len(finished)
    assert {i: (out / "chunks" / f"chunk-{i:06d}.parquet").stat().st_mtime_ns for i in finished} == finished
    pd.testing.assert_frame_equal(result.results, first.results)


def test_shipped_sweep_files_parse():
    root = Path(__file__).resolve().parents[1] / "problems"
    files = sorted(root.glob("*sweep*.toml"))
    assert files
    for f in files:
        read_sweep(f)
        with pytest.raises(SpecError, match="a sweep file"):
            load_problem(f)
