"""Writing bench data in the directory layout that `bench.read.load_bench` reads."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from ..channels import CHANNELS, P_CYL, POINT_ID
from ..errors import DataError
from ..toml_text import tables_text
from ..units import UNITS, from_si
from .data import ANGLE, COMMENT, CYLINDER, PRESSURE, BenchData
from .experimental import own_frame

_SAFE_ID = re.compile(r"^[A-Za-z0-9_.+-]+$")


def _file_unit(name: str, bench: BenchData, units: Mapping[str, str]) -> str:
    if name in units:
        unit = units[name]
    elif name in bench.units:
        unit = bench.units[name]
    elif name in CHANNELS:
        unit = CHANNELS[name].units[0]
    else:
        raise DataError(f"write_bench: no file unit for channel {name!r}; pass units={{{name!r}: ...}}")
    if name in CHANNELS and unit not in CHANNELS[name].units:
        raise DataError(f"write_bench: unit {unit!r} is not a unit of {name}; use one of "
                        f"{', '.join(CHANNELS[name].units)}")
    if unit not in UNITS:
        raise DataError(f"write_bench: unknown unit {unit!r} for channel {name!r}")
    return unit


def _uncertainty_table(bench: BenchData) -> dict:
    out = {}
    for name, s in bench.uncertainty.items():
        if s.relative:
            out[f"{name}_pct"] = s.value * 1e2
        else:
            unit = bench.units.get(name) or (CHANNELS[name].units[0] if name in CHANNELS else P_CYL.units[0])
            out[f"{name}_{unit}"] = s.value / UNITS[unit][0]
    return out


def write_bench(path: str | Path, bench: BenchData, *, units: Mapping[str, str] | None = None,
                metadata: Mapping[str, Mapping] | None = None, layout: str = "long",
                pressure_unit: str = "bar") -> list[Path]:
    """Write ``bench`` in the directory layout that `load_bench` reads; returns the files written.

    units: file unit per SI channel (default: the unit the data came with, else the first of `CHANNELS`);
    metadata: ``{"engine": {...}, "source": {...}}`` tables for metadata.toml (uncertainties are written
    from ``bench.uncertainty``); layout: "long" (traces.csv) or "per_point" (traces/<point_id>.csv).
    Traces are written in each cylinder's own frame (angle_reference = "cylinder"), one cycle per cylinder.
    """
    if layout not in ("long", "per_point"):
        raise DataError(f"layout = {layout!r}: must be 'long' or 'per_point'")
    if pressure_unit not in P_CYL.units:
        raise DataError(f"pressure_unit = {pressure_unit!r}: must be one of {', '.join(P_CYL.units)}")
    extra = sorted(set(metadata or {}) - {"engine", "source"})
    if extra:
        raise DataError(f"write_bench: metadata table(s) {extra} not allowed; use 'engine' and 'source'")
    unsafe = [pid for pid in bench.point_ids if not _SAFE_ID.match(pid)]
    if layout == "per_point" and unsafe:
        raise DataError(f"point_id(s) {unsafe}: cannot be file names; use letters, digits and _.+- "
                        f"or layout='long'")
    root = Path(path)
    root.mkdir(parents=True, exist_ok=True)
    units = dict(units or {})
    columns = {POINT_ID: bench.points[POINT_ID]}
    for name in bench.points.columns:
        if name in (POINT_ID, COMMENT):
            continue
        unit = _file_unit(name, bench, units)
        columns[f"{name}_{unit}"] = from_si(bench.points[name].to_numpy(dtype=float), unit)
    if COMMENT in bench.points:
        columns[COMMENT] = bench.points[COMMENT]
    written = [root / "points.csv"]
    pd.DataFrame(columns).to_csv(written[0], index=False, float_format="%.12g")
    own = own_frame(bench.geometry, bench.grid, bench.traces)
    n, z = own.shape[1], own.shape[2]
    angle = np.tile(from_si(bench.grid.alpha, "degCA"), z)
    cylinder = np.repeat(np.arange(1, z + 1), n)
    frames = {pid: pd.DataFrame({CYLINDER: cylinder, ANGLE: angle,
                                 f"{PRESSURE}_{pressure_unit}": from_si(own[i].T.reshape(-1), pressure_unit)})
              for i, pid in enumerate(bench.point_ids)}
    if layout == "long":
        long = pd.concat([f.assign(**{POINT_ID: pid}) for pid, f in frames.items()], ignore_index=True)
        written.append(root / "traces.csv")
        long[[POINT_ID, CYLINDER, ANGLE, f"{PRESSURE}_{pressure_unit}"]].to_csv(
            written[-1], index=False, float_format="%.12g")
    else:
        (root / "traces").mkdir(exist_ok=True)
        for pid, frame in frames.items():
            written.append(root / "traces" / f"{pid}.csv")
            frame.to_csv(written[-1], index=False, float_format="%.12g")
    tables = {**{k: dict(v) for k, v in (metadata or {}).items()}, "uncertainty": _uncertainty_table(bench),
              "traces": {"angle_reference": "cylinder"}}
    written.append(root / "metadata.toml")
    written[-1].write_text(tables_text(tables), encoding="utf-8")
    return written
