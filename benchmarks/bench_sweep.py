"""Sweeps: variants as inputs of one model vs a model rebuilt per variant; Dask throughput on this machine.

``cases()`` (for ``benchmarks/run.py``): 4 variants of two ring-pack/bearing keys at the 28 map points
(180 samples). Baseline: what a user writes without the sweep module — edit the TOML, build a model,
evaluate, per variant. Candidate: `sweeps.execute.evaluate_chunk`, the variants as the ``params`` input of
one model built once (the build is outside the timing, as a worker keeps its model). Same numbers to 1e-10.

``python benchmarks/bench_sweep.py [--variants 1000] [--samples 180] [--workers 2]`` runs a Latin-hypercube
sweep of ``--variants`` variants × 28 points in the same run in this process (serial, no Dask; cold, then with
the model built) and on a local Dask cluster of ``--workers`` processes (start-up and the workers' model
builds timed apart by a 4-variant warm-up sweep, then the sweep itself), and prints the rates, the
steady-state ratio, the cost per evaluation on the cluster (wall time × workers / evaluations) against the
in-process cost, and the cold ratio with start-up and builds included.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import Case  # noqa: E402
from mechloss_casadi.engine.spec import load_engine, spec_to_toml  # noqa: E402
from mechloss_casadi.model import EngineLossModel, ModelOptions  # noqa: E402
from mechloss_casadi.parameters import edited_spec, select  # noqa: E402
from mechloss_casadi.points import reference_map  # noqa: E402
from mechloss_casadi.sweeps import sweep  # noqa: E402
from mechloss_casadi.sweeps.execute import WORKER_CONFIG, Task, evaluate_chunk  # noqa: E402

KEYS = ("piston.top.tangential_force_N", "bearings.rod_clearance_ratio_1")


def cases() -> list[Case]:
    spec = load_engine("tormos2018")
    points = reference_map(spec)
    chosen = select(spec, KEYS)
    nominal = np.array([p.to_key_unit(float(p.nominal)) for p in chosen])
    values = nominal * np.array([[0.8, 0.9], [0.9, 1.1], [1.1, 0.95], [1.2, 1.2]])  # key units
    si = np.array([[c.si_per_key_unit * v for c, v in zip(chosen, row, strict=True)] for row in values])
    task = Task(0, spec_to_toml(spec), KEYS, 180, points, np.arange(4), si,
                np.tile(spec.calibration.vector(), (4, 1)), ("N_total",))
    evaluate_chunk(task)  # the worker's model, built once

    def rebuild():
        return [EngineLossModel(edited_spec(spec, dict(zip(KEYS, row, strict=True))), ModelOptions(n_samples=180))
                .evaluate(points)["N_total"].to_numpy() for row in values]

    return [Case("sweep_4x28_180", "4 variants × 28 points: one model with params inputs vs a model per variant",
                 rebuild, {"evaluate_chunk (one model)": lambda: evaluate_chunk(task)["N_total_W"].to_numpy()},
                 baseline_name="edit TOML + build + evaluate per variant", rtol=1e-10,
                 notes=["the baseline rebuilds the symbolic model and recomputes the traces for every variant"])]


SWEEP = """[sweep]
design = "latin_hypercube"
variants = {variants}
seed = 1
samples = {samples}
chunk_seconds = {chunk_seconds}
outputs = ["N_total", "fmep_total", "rod_film_min"]
[points]
grid = "table3"
[[parameters]]
key = "piston.top.tangential_force_N"
relative = [0.7, 1.3]
[[parameters]]
key = "bearings.rod_clearance_ratio_1"
relative = [0.8, 1.2]
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=180)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    import dask
    from distributed import Client, LocalCluster

    quiet = lambda m: None  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)

        def sweep_file(name: str, variants: int, chunk_seconds: float) -> Path:
            path = tmp / f"{name}.toml"
            path.write_text(SWEEP.format(variants=variants, samples=args.samples, chunk_seconds=chunk_seconds),
                            encoding="utf-8")
            return path

        # the warm-up: one variant per chunk, so that every worker gets chunks and builds its model
        big, small = sweep_file("big", args.variants, 1.0), sweep_file("warm", 4 * args.workers, 0.001)
        times = {}
        start = time.perf_counter()
        single = sweep(big, tmp / "cold", workers=0, progress=quiet).results          # builds the model once
        times["in-process, cold (model build included)"] = time.perf_counter() - start
        start = time.perf_counter()
        sweep(big, tmp / "warm0", workers=0, progress=quiet)
        times["in-process, model built"] = time.perf_counter() - start
        start = time.perf_counter()
        with dask.config.set(WORKER_CONFIG), LocalCluster(
                n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=40) as cluster, Client(cluster):
            sweep(small, tmp / "warmup", scheduler=cluster.scheduler_address, progress=quiet)  # workers build
            times[f"cluster start + worker builds ({args.workers} workers)"] = time.perf_counter() - start
            start = time.perf_counter()
            distributed = sweep(big, tmp / "dask", scheduler=cluster.scheduler_address, progress=quiet).results
            times[f"local cluster ({args.workers} workers), models built"] = time.perf_counter() - start
    n = len(single)
    same = single.equals(distributed)
    print(f"{args.variants} variants × 28 points = {n} evaluations at {args.samples} samples "
          f"(identical tables: {same})")
    print("| run | wall [s] | evaluations per s |")
    print("|---|---|---|")
    for label, t in times.items():
        rate = f"{n / t:.0f}" if "start" not in label else "–"
        print(f"| {label} | {t:.1f} | {rate} |")
    labels = list(times)
    t_single, t_cluster = times[labels[1]], times[labels[3]]
    print(f"steady-state ratio cluster / in-process: {t_single / t_cluster:.2f}; cost per evaluation: in-process "
          f"{1e3 * t_single / n:.2f} ms, cluster {1e3 * t_cluster * args.workers / n:.2f} ms × workers "
          f"(ratio {t_cluster * args.workers / t_single:.2f}); cold ratio (start-up and builds included): "
          f"{times[labels[0]] / (times[labels[2]] + t_cluster):.2f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
