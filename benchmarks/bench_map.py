"""The whole reference map: 28 operating points × 720 samples × 4 cylinders.

Points from `reference_map(load_engine("tormos2018"))`; synthetic cylinder pressure and blow-by
inter-ring traces precomputed once with `EngineLossModel.complete_traces` (outside the timing). Result:
the raw powers [W] of piston pack, bearings, valve train, coolant pump and fuel pump at every point.

Baseline: the formulas written out in plain numpy, vectorised over points × angles × cylinders at once
(`benchmarks.plain_numpy`, `plain_baseline`; point-independent engine data tabulated once, outside the
timing). Candidates: the package's numpy sub-model functions looped over the points (as in
`tests/test_model.py::test_every_component_equals_its_submodel_alone`), `cycle_losses` mapped over the 28
points (`Function.map` serial and `model.mapped(28)` = "thread" with 2 threads), plain calls (numpy → DM →
numpy conversion of every input and output) and through `Function.buffer` (numpy memory bound once), in
CasADi's VM and as compiled C (`mechloss_casadi.compiled`, serial and 2 threads).

A second case measures long maps: ``EngineLossModel.evaluate`` (chunked, compiled) of 100 and of
``MECHLOSS_BENCH_BIG`` (default 10⁴) distinct operating points spread over the map, each in a fresh
subprocess (``python benchmarks/bench_map.py --scaling M``), end to end (synthetic traces, blow-by, table):
wall and CPU time per point and peak resident memory (``ru_maxrss`` of the child). Its timed rows are the
100-point evaluation in this process (compiled vs VM); the scaling figures are its notes.

The oil pump is not compared: the model solves the acausal oil circuit (smooth relief valve), whose numpy
counterpart is the closed form of [T18 Eqs. 58–59] (up to 1.3 % apart at the relief point: smooth valve).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

if __name__ == "__main__":   # run as a script (the --scaling child): make `benchmarks` importable
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks import Case
from benchmarks.bench_friction import (
    compiled_variants,
    function_args,
    lazy,
    package_friction,
    point_inputs,
    reference_model,
)
from benchmarks.bench_mechanism import Buffered
from benchmarks.plain_numpy import RTOL, engine_tables, raw_powers
from mechloss_casadi import COMPONENTS, EngineLossModel, ModelOptions, load_engine
from mechloss_casadi.components.coolant_pump import coolant_pump_power
from mechloss_casadi.components.fuel_pump import fuel_pump_power
from mechloss_casadi.points import points_from_frame

COMPARED = ("piston", "bearings", "valvetrain", "coolant_pump", "fuel_pump")
ROWS = [COMPONENTS.index(c) for c in COMPARED]
#: points of the reference map (7 speeds × 4 loads)
MAP_POINTS = 28


def numpy_loop(model, points, traces) -> np.ndarray:
    """(5, m) raw powers [W] of `COMPARED` from the package's numpy functions, one point at a time."""
    spec = model.spec
    out = np.empty((len(COMPARED), len(points)))
    for i, (omega, T_oil, p_rail, fuel) in enumerate(points[["speed", "T_oil", "p_rail", "fuel"]].to_numpy()):
        friction = package_friction(model, omega, T_oil, *(traces[k][i] for k in ("p_cyl", "p_v2", "p_v3")))
        out[:, i] = (*friction, coolant_pump_power(omega, spec.coolant_pump),
                     fuel_pump_power(omega, p_rail, fuel, spec.fuel_pump))
    return out


def plain_baseline(model, points, traces) -> Callable[[], np.ndarray]:
    """The fair baseline: (5, m) raw powers of `COMPARED` from `plain_numpy.raw_powers` (tables built here)."""
    tables = engine_tables(model.spec, model.grid)
    inputs = [points[k].to_numpy(float) for k in ("speed", "T_oil", "p_rail", "fuel")]
    inputs[2] = np.nan_to_num(inputs[2], nan=0.0)
    return lambda: raw_powers(tables, *inputs, *(traces[k] for k in ("p_cyl", "p_v2", "p_v3")))[ROWS]


def _prepare(notes: list[str], m: int) -> dict[str, Callable[[], Any]]:
    model, t_build = reference_model()
    start = time.perf_counter()
    points, traces = point_inputs(model)
    t_traces = time.perf_counter() - start
    if len(points) != MAP_POINTS:
        raise ValueError(f"reference map has {len(points)} points; the cases are named for {MAP_POINTS}")
    points, traces = points.iloc[:m].reset_index(drop=True), {k: v[:m] for k, v in traces.items()}
    args = function_args(model, points, traces)
    serial = model.function.map(m, "serial")
    threads = model.mapped(m)
    order = [args[name] for name in serial.name_in()]
    raw = serial.index_out("raw")

    def plain(fun):
        return lambda: fun(*order)[raw].full()[ROWS]

    def buffered(fun):
        call = Buffered(fun)
        return lambda: call(*order)[raw][ROWS].copy()

    fast = EngineLossModel(model.spec, model.options, compiled=True)   # the package's numeric path

    def package(threads: int):
        call = fast.numeric(m, threads)
        return lambda: call(**args)["raw"][ROWS]

    if m == 1:
        notes.append(split_note(fast, args, plain_baseline(model, points, traces), package(1), package(2)))

    notes.insert(0, f"EngineLossModel build (720 samples) {t_build:.2f} s, once per engine (not a ratio); "
                    f"traces of the {MAP_POINTS} points (synthetic p_cyl + blow-by labyrinth) {t_traces:.2f} s, "
                    f"precomputed")
    return {"baseline": plain_baseline(model, points, traces), "loop": lambda: numpy_loop(model, points, traces),
            "serial": plain(serial), "serial_buffer": buffered(serial), "thread": plain(threads),
            "thread_buffer": buffered(threads), **compiled_maps(model, m, plain, buffered, notes),
            "package_1": package(1), "package_2": package(2)}


def compiled_maps(model, m: int, plain, buffered, notes: list[str]) -> dict[str, Callable[[], Any]]:
    """The compiled ``cycle_losses`` mapped serial and on 2 threads (buffer), as callables of `_prepare`."""
    compiled = compiled_variants(model.function, notes).get("compiled C")
    if compiled is None:
        raise RuntimeError("no C compiler: the compiled candidates of this case cannot run")
    return {"compiled_serial": plain(compiled.map(m)), "compiled_thread": buffered(compiled.map(m, "thread", 2))}


def interleaved(calls: dict[str, Callable[[], Any]], rounds: int = 15, block: float = 0.05) -> dict[str, list[float]]:
    """Seconds per call of each of ``calls``, measured in turn: ``rounds`` rounds of one ``block``-second loop
    of each (shared cores drift: the candidates see the same load)."""
    numbers = {}
    for name, fn in calls.items():   # warm-up and loop length
        start, n = time.perf_counter(), 0
        while time.perf_counter() - start < block:
            fn()
            n += 1
        numbers[name] = n
    samples: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, fn in calls.items():
            start = time.perf_counter()
            for _ in range(numbers[name]):
                fn()
            samples[name].append((time.perf_counter() - start) / numbers[name])
    return samples


def split_note(model: EngineLossModel, args: dict, baseline, one_thread, two_threads) -> str:
    """The one-point split (`split_point`) measured interleaved with the baseline: each half alone, the package
    path on 1 and 2 threads (min / median ms), and the halves' estimated cost shares."""
    split = model.split
    if split is None:
        return "one point, 2 threads: no split (the package path makes one call)"
    halves = split.halves
    inputs = [{k: v for k, v in args.items() if k in h.function.name_in()} for h in halves]
    samples = interleaved({"plain numpy": baseline, "1 thread": one_thread, "2 threads": two_threads,
                           "half 0 alone": lambda: halves[0](**inputs[0]),
                           "half 1 alone": lambda: halves[1](**inputs[1])})
    text = ", ".join(f"{name} {min(t) * 1e3:.3f} / {statistics.median(t) * 1e3:.3f} ms" for name, t in samples.items())
    base = statistics.median(samples["plain numpy"])
    shares = " / ".join(f"{c / split.plan.total:.2f}" for c in split.plan.costs)
    leaves = "; ".join(f"half {h}: raw rows {[COMPONENTS[i] for i in split.plan.raw_rows[h]]} + "
                       f"{list(split.plan.leaves[h])}" for h in (0, 1))
    return (f"one point split on two threads, interleaved (15 rounds, min / median): {text}; 2 threads / numpy "
            f"{statistics.median(samples['2 threads']) / base:.2f} (median), 1 thread / numpy "
            f"{statistics.median(samples['1 thread']) / base:.2f}; estimated cost shares of the halves {shares}; "
            f"{leaves}")


def map_case(m: int = MAP_POINTS) -> Case:
    """Raw powers at the first ``m`` reference-map points (``m`` = 1: one point, no thread maps; the package path
    on 2 threads is the split of `split_point`, measured interleaved with the baseline in the notes)."""
    notes = ["the oil pump (implicit circuit in the model, closed form in numpy) is left out of the comparison",
             "package path: `EngineLossModel(compiled=True).numeric(m, threads)`, what `evaluate` calls (compiled C, "
             "numpy bound to the Function's buffer: no DM conversion)"]
    names = ["baseline", "loop", "serial", "serial_buffer", "thread", "thread_buffer", "compiled_serial",
             "compiled_thread", "package_1", "package_2"]
    run = lazy(lambda: _prepare(notes, m), names)
    candidates = {
        "mechloss numpy sub-models, loop over points": run["loop"],
        "cycle_losses map serial": run["serial"],
        "cycle_losses map serial, buffer": run["serial_buffer"],
        "cycle_losses map thread(2) (model.mapped)": run["thread"],
        "cycle_losses map thread(2), buffer": run["thread_buffer"],
        "compiled C map serial": run["compiled_serial"],
        "compiled C map thread(2), buffer": run["compiled_thread"],
        "package path (compiled, zero-copy), 1 thread": run["package_1"],
        "package path (compiled, zero-copy), 2 threads": run["package_2"],
    }
    if m == 1:
        candidates = {k: v for k, v in candidates.items() if "thread(2)" not in k}
    return Case(
        name=f"map_{m}_points_4cyl_720" if m > 1 else "one_point_4cyl_720",
        description=f"raw powers of {', '.join(COMPARED)} at the first {m} reference map point(s)",
        baseline_name="plain numpy formulas, all points at once",
        baseline=run["baseline"],
        candidates=candidates,
        rtol=tuple(RTOL[COMPONENTS.index(c)] for c in COMPARED),
        notes=notes,
    )


#: points of the long map (`scaling_case`) and of its reference
BIG = int(os.environ.get("MECHLOSS_BENCH_BIG", "10000"))
SMALL = 100
SCALING_KEYS = ("points", "wall_s", "per_point_ms", "cpu_per_point_ms", "peak_rss_MB")


def spread_points(spec, m: int) -> pd.DataFrame:
    """``m`` distinct SI operating points on a speed × load lattice over the engine's map range."""
    op = spec.operation
    side = int(np.ceil(np.sqrt(m)))
    rpm = np.linspace(min(op.map_speeds), max(op.map_speeds), side) * 30.0 / np.pi
    load = np.linspace(min(op.map_loads), max(op.map_loads), side) * 100.0
    speeds, loads = (a.ravel()[:m] for a in np.meshgrid(rpm, load, indexing="ij"))
    frame = pd.DataFrame({"point_id": [f"p{i}" for i in range(m)], "speed_rpm": speeds, "load_pct": loads})
    return points_from_frame(frame, spec)


def scaling_run(m: int, compiled: bool = True) -> dict[str, float]:
    """Evaluate ``m`` spread points end to end in this process: wall seconds, per point, peak RSS [MB]."""
    spec = load_engine("tormos2018")
    model = EngineLossModel(spec, ModelOptions(n_samples=720), compiled=compiled)
    assert model.fast is not None   # build or load the library outside the timing
    points = spread_points(spec, m)
    start, cpu = time.perf_counter(), time.process_time()
    table = model.evaluate(points)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    if len(table) != m or not np.all(np.isfinite(table["N_total"])):
        raise RuntimeError("scaling run: incomplete or non-finite results")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"points": m, "wall_s": wall, "per_point_ms": wall / m * 1e3, "cpu_per_point_ms": cpu / m * 1e3,
            "peak_rss_MB": peak_mb}


def _child(m: int) -> dict[str, float]:
    run = subprocess.run([sys.executable, __file__, "--scaling", str(m)], capture_output=True, text=True, check=True)
    return dict(zip(SCALING_KEYS, map(float, run.stdout.split()), strict=True))


def scaling_case() -> Case:
    notes = []

    def setup():
        spec = load_engine("tormos2018")
        small, big = _child(SMALL), _child(BIG)
        for r in (small, big):
            notes.append(f"{int(r['points'])} points end to end (subprocess): {r['wall_s']:.1f} s, "
                         f"{r['per_point_ms']:.1f} ms per point ({r['cpu_per_point_ms']:.1f} ms CPU), "
                         f"peak RSS {r['peak_rss_MB']:.0f} MB")
        notes.append(f"time per point {BIG} vs {SMALL}: wall {big['per_point_ms'] / small['per_point_ms']:.2f}×, "
                     f"CPU {big['cpu_per_point_ms'] / small['cpu_per_point_ms']:.2f}×")
        points = spread_points(spec, SMALL)
        vm = EngineLossModel(spec, ModelOptions(n_samples=720), compiled=False)
        fast = EngineLossModel(spec, ModelOptions(n_samples=720), compiled=True)
        traces = vm.complete_traces(points, None)

        def table(model):
            return lambda: model.evaluate(points, traces)[["N_fr", "N_a", "N_total"]].to_numpy().T

        return {"vm": table(vm), "compiled": table(fast)}

    run = lazy(setup, ["vm", "compiled"])
    return Case(name=f"evaluate_{SMALL}_and_{BIG}_points_720",
                description=f"EngineLossModel.evaluate of {SMALL} spread points (traces given); scaling to {BIG} "
                            "points end to end in the notes",
                baseline_name="evaluate, CasADi VM", baseline=run["vm"],
                candidates={"evaluate, compiled C": run["compiled"]}, rtol=1e-12, notes=notes)


def cases() -> list[Case]:
    return [map_case(1), map_case(), scaling_case()]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="one scaling run: evaluate M spread points end to end")
    parser.add_argument("--scaling", type=int, required=True, metavar="M")
    result = scaling_run(parser.parse_args().scaling)
    print(*(result[k] for k in SCALING_KEYS))
