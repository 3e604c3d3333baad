"""Running a sweep: chunks of variants × points on Dask (or in this process), results that survive.

Variants are grouped by structure (one `EngineLossModel` per combination of structural choices); inside a
group the continuous parameters are the model's ``params`` input and the Eq-65 factors its ``factors``
input, so one model built once per worker serves every variant. A chunk is a block of variants of one
group at every point, sized to about ``chunk_seconds`` of work by timing one evaluation before the sweep.
Each finished chunk is written as one Parquet file (temporary name, then renamed: atomic) and recorded in
the manifest, so an interrupted sweep resumes where it stopped; a chunk lost with a worker is recomputed
(Dask retries). The table is the same whatever ran it: every chunk is evaluated by the same function on
the same inputs, and the assembled table is sorted by variant and point.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..engine.factors import FACTOR_NAMES
from ..engine.spec import EngineSpec, spec_to_toml
from ..errors import OutputError, SpecError
from ..model import COMPONENTS, EngineLossModel, ModelOptions
from ..parameters import Parameter, edited_spec, inventory
from ..units import to_si

MANIFEST = "sweep_manifest.json"
CHUNKS = "chunks"

#: Dask settings for the local cluster's workers (and for ``dask worker``: docs/scaling.md). Two defaults cost
#: time, measured here on 30-variant chunks (1.12 s of CPU in this process): (1) the stack profiler sampling every
#: 10 ms, the 100 ms memory and 20 ms event-loop checks: +0.4 s of CPU per chunk in other threads; (2) the
#: nanny's ``MALLOC_TRIM_THRESHOLD_=65536``, which fixes glibc's mmap threshold at 128 KiB, so every large
#: temporary array is a fresh mmap with page faults: +0.15 s in the task itself. With these settings a chunk costs
#: a worker what it costs this process (1.11 s). Memory is still watched, every 2 s; glibc keeps at most 64 MiB
#: of freed heap per worker.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.system-monitor.interval": "10s",
                 "distributed.worker.memory.monitor-interval": "2s",
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.tick.limit": "30s",
                 "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 64 * 2**20,
                 "distributed.nanny.pre-spawn-environ.MALLOC_MMAP_THRESHOLD_": 32 * 2**20}

def output_columns() -> dict[str, tuple[str, float]]:
    """Every output a sweep can keep: its column name (unit in the name) and SI → column factor."""
    cols = {"N_total": ("N_total_W", 1.0), "N_fr": ("N_fr_W", 1.0), "N_a": ("N_a_W", 1.0),
            "fmep_total": ("fmep_total_bar", 1e-5), "rod_film_min": ("rod_film_min_um", 1e6),
            "main_film_min": ("main_film_min_um", 1e6), "cam_lambda_min": ("cam_lambda_min", 1.0),
            "oil_dp": ("oil_dp_bar", 1e-5)}
    for c in COMPONENTS:
        cols[c] = (f"{c}_W", 1.0)
        cols[f"{c}_fmep"] = (f"{c}_fmep_bar", 1e-5)
    return cols


@dataclass(frozen=True)
class Task:
    """One chunk: the structural group's engine, the free keys, the points, and the variants' values (SI)."""

    chunk: int
    engine_toml: str
    free: tuple[str, ...]
    samples: int
    points: pd.DataFrame
    variant_ids: np.ndarray
    params: np.ndarray        # (variants, free) SI
    factors: np.ndarray       # (variants, 7)
    outputs: tuple[str, ...]


_WORKER_MODELS: dict[tuple, tuple[EngineLossModel, dict]] = {}


def _model_and_traces(task: Task) -> tuple[EngineLossModel, dict]:
    """The group's model and the points' traces, built once per process and kept (no per-task rebuild)."""
    key = (task.engine_toml, task.free, task.samples, pd.util.hash_pandas_object(task.points).sum())
    if key not in _WORKER_MODELS:
        spec = EngineSpec.from_toml(task.engine_toml)
        model = EngineLossModel(spec, ModelOptions(n_samples=task.samples), free=task.free)
        _WORKER_MODELS.clear()  # one group at a time per process: bounded memory
        _WORKER_MODELS[key] = (model, model.complete_traces(task.points, None))
    return _WORKER_MODELS[key]


def evaluate_chunk(task: Task) -> pd.DataFrame:
    """Evaluate every variant of ``task`` at every point → one row per (variant, point), outputs with units."""
    model, traces = _model_and_traces(task)
    v, p = len(task.variant_ids), len(task.points)
    points = pd.concat([task.points] * v, ignore_index=True)
    tiled = {name: np.tile(arr, (v,) + (1,) * (arr.ndim - 1)) for name, arr in traces.items()}
    table = model.evaluate(points, tiled, factors=np.repeat(task.factors, p, axis=0),
                           params=np.repeat(task.params, p, axis=0) if task.free else None, threads=1)
    table["fmep_total"] = table[[f"{c}_fmep" for c in COMPONENTS]].sum(axis=1)
    cols = output_columns()
    out = pd.DataFrame({"variant_id": np.repeat(task.variant_ids, p), "point_id": points["point_id"]})
    for name in task.outputs:
        column, factor = cols[name]
        out[column] = table[name].to_numpy(float) * factor
    return out


# ------------------------------------------------------------------------------------------ planning
def split_keys(spec: EngineSpec, keys: list[str]) -> tuple[list[Parameter], list[Parameter]]:
    """Continuous keys → (free engine parameters, Eq-65 factors ``calibration.*``), with clear refusals."""
    rows = {p.key: p for p in inventory(spec)}
    free, factors = [], []
    for key in keys:
        if key not in rows:
            raise SpecError(f"sweep parameter {key!r}: no such key in the engine spec")
        if key.startswith("calibration."):
            factors.append(rows[key])
        elif rows[key].freeable:
            free.append(rows[key])
        else:
            raise SpecError(f"sweep parameter {key!r} cannot vary continuously ({rows[key].reason}); list it "
                            f"under [[structural]] with its choices instead")
    return free, factors


def key_to_si(p: Parameter, values) -> np.ndarray:
    """Values in the key's unit (as written in TOML) → SI."""
    values = np.asarray(values, dtype=float)
    return values if p.unit == "1" else np.asarray(to_si(values, p.unit), dtype=float)


@dataclass(frozen=True)
class Group:
    """Variants sharing one structure: their engine (TOML text), ids and SI inputs."""

    engine_toml: str
    variant_ids: np.ndarray
    params: np.ndarray
    factors: np.ndarray


def plan_groups(spec: EngineSpec, variants: pd.DataFrame, free: list[Parameter], factor_keys: list[Parameter],
                structural: list[str]) -> list[Group]:
    """Group the variants by their structural values and convert the continuous values to SI inputs."""
    groups = []
    by = variants.groupby(structural, sort=False) if structural else [((), variants)]
    for values, part in by:
        values = values if isinstance(values, tuple) else (values,)
        group_spec = edited_spec(spec, dict(zip(structural, values, strict=True))) if structural else spec
        params = np.column_stack([key_to_si(p, part[p.key]) for p in free]) if free else \
            np.zeros((len(part), 0))
        factors = np.tile(np.asarray(group_spec.calibration.vector(), float), (len(part), 1))
        for p in factor_keys:
            factors[:, FACTOR_NAMES.index(p.attrs[-1])] = key_to_si(p, part[p.key])
        groups.append(Group(spec_to_toml(group_spec), part["variant_id"].to_numpy(np.int64), params, factors))
    return groups


def chunk_tasks(groups: list[Group], free: tuple[str, ...], samples: int, points: pd.DataFrame,
                outputs: tuple[str, ...], variants_per_chunk: int) -> list[Task]:
    """Cut every group into chunks of ``variants_per_chunk`` variants (numbered in a fixed order)."""
    tasks = []
    for g in groups:
        for start in range(0, len(g.variant_ids), variants_per_chunk):
            sl = slice(start, start + variants_per_chunk)
            tasks.append(Task(len(tasks), g.engine_toml, free, samples, points, g.variant_ids[sl], g.params[sl],
                              g.factors[sl], outputs))
    return tasks


def variants_per_chunk(task: Task, chunk_seconds: float) -> int:
    """Variants per chunk for about ``chunk_seconds`` of work, from one timed evaluation (after the build)."""
    probe = Task(task.chunk, task.engine_toml, task.free, task.samples, task.points, task.variant_ids[:1],
                 task.params[:1], task.factors[:1], task.outputs)
    evaluate_chunk(probe)  # builds and caches the model and traces
    t0 = time.perf_counter()
    evaluate_chunk(probe)
    per_variant = max(time.perf_counter() - t0, 1e-6)
    return max(1, int(chunk_seconds / per_variant))


# ------------------------------------------------------------------------------------------ results folder
class Manifest:
    """``sweep_manifest.json``: the sweep's digest, the chunk count and the chunks done (rewritten atomically)."""

    def __init__(self, folder: Path, digest: str, n_chunks: int, chunk_size: int):
        self.path = folder / MANIFEST
        self.digest, self.n_chunks, self.chunk_size = digest, n_chunks, chunk_size
        self.done: set[int] = set()

    @classmethod
    def read(cls, folder: Path) -> dict | None:
        try:
            return json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def write(self) -> None:
        body = {"tool": "mechloss_casadi", "kind": "sweep", "digest": self.digest, "chunks": self.n_chunks,
                "variants_per_chunk": self.chunk_size, "done": sorted(self.done)}
        _atomic_write(self.path, json.dumps(body, indent=1).encode("utf-8"))


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def chunk_path(folder: Path, chunk: int) -> Path:
    return folder / CHUNKS / f"chunk-{chunk:06d}.parquet"


def write_chunk(folder: Path, chunk: int, table: pd.DataFrame) -> None:
    """One chunk's table as Parquet, atomically (temporary name, then rename)."""
    path = chunk_path(folder, chunk)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    table.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def open_folder(folder: Path, digest: str) -> dict | None:
    """Check the results folder: new, empty, or a sweep folder of the same definition (→ its manifest).
    Anything else is refused: a sweep never deletes or overwrites what it did not write."""
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"sweep results folder {folder}: is an existing file; choose another --out")
    if not folder.exists() or not any(folder.iterdir()):
        return None
    manifest = Manifest.read(folder)
    if manifest is None or manifest.get("tool") != "mechloss_casadi" or manifest.get("kind") != "sweep":
        raise OutputError(f"sweep results folder {folder}: holds files that are not a mechloss sweep; choose an "
                          f"empty or new --out")
    if manifest.get("digest") != digest:
        raise OutputError(f"sweep results folder {folder}: holds a different sweep (definition {manifest.get('digest')}"
                          f", this one {digest}); choose another --out to keep both")
    return manifest


# ------------------------------------------------------------------------------------------ execution
Progress = Callable[[str], None]


def run_tasks(tasks: list[Task], folder: Path, manifest: Manifest, scheduler: str | None, workers: int | None,
              say: Progress) -> None:
    """Run the tasks not yet done: in this process (``workers == 0``), on a local Dask cluster (default), or
    on the cluster at ``scheduler``; write each chunk as it finishes."""
    todo = [t for t in tasks if t.chunk not in manifest.done]
    if not todo:
        say(f"all {len(tasks)} chunks already done")
        return
    meter = _Meter(len(tasks), len(tasks) - len(todo), say)
    if workers == 0 and scheduler is None:
        for task in todo:
            _record(folder, manifest, task.chunk, evaluate_chunk(task), meter)
        return
    client, cluster = _client(scheduler, workers, say)
    try:
        from distributed import as_completed

        futures = {client.submit(evaluate_chunk, t, key=f"mechloss-chunk-{manifest.digest}-{t.chunk}",
                                 retries=3, pure=False): t.chunk for t in todo}
        for future in as_completed(futures):
            _record(folder, manifest, futures[future], future.result(), meter)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _record(folder: Path, manifest: Manifest, chunk: int, table: pd.DataFrame, meter: _Meter) -> None:
    write_chunk(folder, chunk, table)
    manifest.done.add(chunk)
    manifest.write()
    meter.tick()


def _client(scheduler: str | None, workers: int | None, say: Progress):
    import dask
    from distributed import Client, LocalCluster  # the sweep extra (checked by `sweep.sweep`)

    if scheduler:
        client = Client(scheduler, timeout="30s")
        say(f"connected to the Dask scheduler {scheduler}; dashboard: {client.dashboard_link}")
        return client, None
    n = workers or os.cpu_count() or 1
    with dask.config.set(WORKER_CONFIG):  # passed on to the worker processes by their nannies
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=40)
    client = Client(cluster)
    say(f"local Dask cluster: {n} worker process(es); dashboard: {client.dashboard_link}")
    return client, cluster


class _Meter:
    """Progress line: chunks done / total, rate, ETA (the first chunk, then at most one line every 2 s, and the
    last one)."""

    def __init__(self, total: int, done: int, say: Progress):
        self.total, self.done, self.start_done, self.say = total, done, done, say
        self.t0 = time.perf_counter()
        self.last = -math.inf

    def tick(self) -> None:
        self.done += 1
        now = time.perf_counter()
        if now - self.last < 2.0 and self.done < self.total:
            return
        self.last = now
        rate = (self.done - self.start_done) / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        self.say(f"chunks {self.done}/{self.total} ({100 * self.done / self.total:.0f} %), {rate:.2f}/s, "
                 f"ETA {eta:.0f} s")


def assemble(folder: Path, n_chunks: int) -> pd.DataFrame:
    """Every chunk's table, in variant and point order (the same whatever ran the chunks)."""
    missing = [i for i in range(n_chunks) if not chunk_path(folder, i).exists()]
    if missing:
        raise OutputError(f"sweep results folder {folder}: chunk(s) {missing[:5]} missing; run the sweep again "
                          f"to compute them")
    return pd.concat([pd.read_parquet(chunk_path(folder, i)) for i in range(n_chunks)], ignore_index=True)
