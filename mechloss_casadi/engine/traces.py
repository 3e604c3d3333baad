"""Pressure traces of a points table: synthetic cylinder pressure, blow-by inter-ring pressures, checks.

Shapes (points, n, z): one cycle of n crank-angle samples per point and cylinder, absolute pressures [Pa].
The synthetic p_cyl is one trace per point from `engine.pressure` (Wiebe heat release, boost for the load),
phase-shifted for each cylinder by its firing angle; the inter-ring pressures p_v2, p_v3 come from the
blow-by labyrinth of `engine.blowby`.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
import pandas as pd

from ..cycle import CycleGrid, cycles_per_second
from ..errors import DataError
from .blowby import R_GAS, inter_ring_pressures
from .pressure import boost_for_load, synthetic_trace
from .spec import EngineSpec

#: Trace inputs of the model, each (points, n, z) [Pa].
TRACE_NAMES: tuple[str, ...] = ("p_cyl", "p_v2", "p_v3")


def synthetic_traces(spec: EngineSpec, grid: CycleGrid, points: pd.DataFrame) -> dict[str, np.ndarray]:
    """Synthetic p_cyl (points, n, z) [Pa] of each point: one trace per point, phase-shifted by firing order;
    a point without fuel gets a motored trace (compression and expansion only, `pressure.synthetic_trace`)."""
    geom = spec.geometry
    tdc = geom.firing_angles
    cycles_per_s = cycles_per_second(points["speed"].to_numpy(), geom.strokes)
    fuel_per_cycle = points["fuel"].to_numpy() / (geom.cylinders * cycles_per_s)
    boost = boost_for_load(spec.full_load, points["speed"].to_numpy(), np.clip(points["load"].to_numpy(), 0.0, 1.0))
    p = np.empty((len(points), grid.n_samples, geom.cylinders))
    for i, (speed, fuel, p_boost, p_rail) in enumerate(zip(points["speed"], fuel_per_cycle, boost,
                                                            points["p_rail"], strict=True)):
        rail = float(p_rail) if spec.fuel_pump.has_rail else None   # no rail: no rail-pressure effect on the burn
        one = synthetic_trace(geom, grid.alpha, float(speed), float(fuel), float(p_boost), spec.combustion, rail)
        p[i] = grid.own_frame(np.tile(one[:, None], (1, geom.cylinders)), tdc, inverse=True)
    return {"p_cyl": p}


#: Inter-ring solutions kept per point: (ring pack, labyrinth, grid, p_cyl of the point, speed) → p_v2, p_v3,
#: blow-by. The periodic shooting is the costliest step of a trace (75 % of a calibration); evaluate, calibrate,
#: optimise and sweeps ask for the same points again. ≈ 50 kB per point at 720 × 4: 512 points ≈ 25 MB.
_INTERRING_CACHE: OrderedDict[tuple, tuple[np.ndarray, np.ndarray, float]] = OrderedDict()
INTERRING_CACHE_SIZE = 512


def interring_traces(spec: EngineSpec, grid: CycleGrid, p_cyl: np.ndarray, speeds,
                     compiled: str | bool = "auto") -> dict[str, np.ndarray]:
    """Inter-ring pressures p_v2, p_v3 (points, n, z) [Pa] from the blow-by labyrinth of `engine.blowby`, and
    the blow-by volume flow per point [m³/s] at crankcase conditions. Points solved before (same ring pack,
    labyrinth, grid, trace and speed, bit for bit) come from a bounded cache; the others are solved in one
    vectorised call (one column per point and cylinder). ``compiled``: whether the labyrinth cycle runs as
    generated C ("auto", True, False: `EngineLossModel.compiled`; the same numbers to 1e-15 either way)."""
    p_cyl = np.asarray(p_cyl, dtype=float)
    speeds = np.asarray(speeds, dtype=float).reshape(-1)
    head = (hash(spec.piston), hash(spec.blowby), grid.n_samples, grid.strokes)
    keys = [(*head, hashlib.sha1(np.ascontiguousarray(p_cyl[i])).hexdigest(), float(speeds[i]))
            for i in range(len(speeds))]
    todo = [i for i, key in enumerate(keys) if key not in _INTERRING_CACHE]
    if todo:
        fresh = _solve_interring(spec, grid, p_cyl[todo], speeds[todo], compiled)
        for j, i in enumerate(todo):
            _INTERRING_CACHE[keys[i]] = (fresh["p_v2"][j], fresh["p_v3"][j], float(fresh["blowby"][j]))
            while len(_INTERRING_CACHE) > INTERRING_CACHE_SIZE:
                _INTERRING_CACHE.popitem(last=False)
    for key in keys:
        _INTERRING_CACHE.move_to_end(key)
    rows = [_INTERRING_CACHE[key] for key in keys]
    return {"p_v2": np.stack([r[0] for r in rows]), "p_v3": np.stack([r[1] for r in rows]),
            "blowby": np.array([r[2] for r in rows])}


def clear_interring_cache() -> None:
    """Forget every cached inter-ring solution (the next `interring_traces` call solves afresh)."""
    _INTERRING_CACHE.clear()


def _solve_interring(spec: EngineSpec, grid: CycleGrid, p_cyl: np.ndarray, speeds,
                     compiled: str | bool = "auto") -> dict[str, np.ndarray]:
    """Inter-ring traces of engine-frame p_cyl (points, n, z): one shooting column per distinct trace in its
    cylinder's own frame and speed. The labyrinth is shift-invariant on the grid (RK4 at the grid step, p_cyl
    linear between samples), so cylinders whose own-frame traces are equal — every cylinder of a synthetic
    trace — share one solution, shifted back to each cylinder's frame."""
    m, n, z = p_cyl.shape
    angles = spec.geometry.firing_angles
    own = np.moveaxis(grid.own_frame(p_cyl, angles), 0, 1).reshape(n, m * z)
    keys = np.vstack([own, np.repeat(np.asarray(speeds, dtype=float), z)])
    distinct, index = np.unique(keys, axis=1, return_inverse=True)
    result = inter_ring_pressures(spec.blowby, spec.piston, distinct[:n], distinct[n], grid, compiled=compiled)

    def back(columns):
        return grid.own_frame(np.moveaxis(np.asarray(columns)[:, index.ravel()].reshape(n, m, z), 1, 0), angles,
                              inverse=True)

    bb = spec.blowby
    rho_cc = bb.crankcase_pressure / (R_GAS * bb.crankcase_temperature)
    blowby = np.asarray(result.mass_flow)[index.ravel()].reshape(m, z).sum(axis=1) / rho_cc
    return {"p_v2": back(result.p_v2), "p_v3": back(result.p_v3), "blowby": blowby}


def complete_traces(spec: EngineSpec, grid: CycleGrid, points: pd.DataFrame, traces: dict | None,
                    compiled: str | bool = "auto") -> dict[str, np.ndarray]:
    """Check given traces (points, n, z) [Pa] and fill what is missing (synthetic p_cyl, blow-by p_v2/p_v3;
    ``compiled`` as `interring_traces`)."""
    m, n, z = len(points), grid.n_samples, spec.geometry.cylinders
    traces = dict(traces or {})
    if "p_cyl" not in traces:
        traces.update(synthetic_traces(spec, grid, points))
    for name in TRACE_NAMES:
        if name not in traces:
            continue
        arr = np.asarray(traces[name], dtype=float)
        if arr.shape != (m, n, z):
            raise DataError(f"trace {name!r}: shape {arr.shape}; expected (points, samples, cylinders) = "
                            f"{(m, n, z)}")
        bad = np.argwhere(~np.isfinite(arr) | (arr <= 0.0))
        if bad.size:
            i = int(bad[0][0])
            raise DataError(f"trace {name!r}: point {points['point_id'].iloc[i]} has a non-finite or "
                            f"non-positive pressure")
        traces[name] = arr
    if "p_v2" not in traces or "p_v3" not in traces:
        traces.update(interring_traces(spec, grid, traces["p_cyl"], points["speed"], compiled))
    return traces
