"""Steady-state points from an MDF4 recording (asammdf, the ``mdf`` extra) in the points.csv layout."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..channels import POINT_ID, split_column
from ..errors import DataError, MissingExtraError
from ..units import split_unit
from .data import COMMENT

#: how MDF files commonly spell our unit suffixes (ASAM MCD-2 MC / vendor practice); used by load_mdf
MDF_UNIT_SPELLINGS: dict[str, tuple[str, ...]] = {
    "rpm": ("rpm", "1/min", "U/min", "min-1", "r/min", "rev/min"), "rad_per_s": ("rad/s",),
    "Nm": ("Nm", "N·m", "N*m", "N m", "N.m"), "degC": ("degC", "°C", "C", "deg C", "grdC"), "K": ("K",),
    "bar": ("bar",), "kPa": ("kPa",), "MPa": ("MPa",), "Pa": ("Pa",), "kg_per_h": ("kg/h",),
    "g_per_s": ("g/s",), "kg_per_s": ("kg/s",), "lpm": ("l/min", "L/min", "lpm"), "m3_per_s": ("m3/s", "m^3/s"),
    "pct": ("%",), "1": ("-", "1"),
}


def load_mdf(path: str | Path, channel_map: Mapping[str, str], *, point_channel: str | None = "point_id",
             segments: Sequence[tuple[str, float, float]] | None = None,
             check_units: bool = True) -> tuple[pd.DataFrame, dict]:
    """Steady-state MDF4 recording → (points table in the points.csv layout, metadata).

    channel_map: vendor channel name → our column name with unit suffix (``{"EngSpd": "speed_rpm"}``),
    pvlib-style; the vendor signal must already be in that unit. Points are segments either marked by
    ``point_channel`` (an integer channel, id > 0 during a steady point, ≤ 0 between points) or given as
    ``segments`` = [(point_id, t_start_s, t_end_s), ...]. Each channel is averaged over each segment;
    metadata holds per-point standard deviations, sample counts and the MDF units. With ``check_units`` a
    non-empty MDF unit that is not a spelling of the target's unit (`MDF_UNIT_SPELLINGS`) is a `DataError`.
    Needs asammdf (``pip install .[mdf]``).
    """
    try:
        from asammdf import MDF
    except ImportError:
        raise MissingExtraError('load_mdf: MDF4 files need asammdf; install the mdf extra '
                                '(python -m pip install ".[mdf]")') from None
    if (point_channel is None) == (segments is None):
        raise DataError("load_mdf: give exactly one of point_channel and segments")
    for vendor, column in channel_map.items():
        if column in (POINT_ID, COMMENT):
            raise DataError(f"channel_map[{vendor!r}] = {column!r}: reserved column name")
        split_column(column, "channel_map")
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such MDF file")
    mdf = MDF(path)
    try:
        available = set(mdf.channels_db)
        wanted = [*channel_map] + ([point_channel] if point_channel else [])
        missing = [c for c in wanted if c not in available]
        if missing:
            raise DataError(f"{path}: channel(s) {missing} not in the file; available: {sorted(available)}")
        marker = mdf.get(point_channel) if point_channel else None
        means, stds, counts, mdf_units = {}, {}, {}, {}
        for vendor, column in channel_map.items():
            signal = mdf.get(vendor)
            if check_units:
                _check_mdf_unit(vendor, str(signal.unit), column)
            ids = _segment_ids(signal.timestamps, marker, segments)
            frame = pd.DataFrame({POINT_ID: ids, "x": np.asarray(signal.samples, dtype=float)})
            grouped = frame[frame[POINT_ID] != ""].groupby(POINT_ID, sort=False)["x"]
            means[column], stds[column] = grouped.mean(), grouped.std(ddof=1)
            counts[column] = grouped.size().to_dict()
            mdf_units[vendor] = {"column": column, "unit": str(signal.unit)}
    finally:
        mdf.close()
    points = pd.DataFrame(means)
    if points.empty:
        raise DataError(f"{path}: no samples fall inside a steady-state point segment")
    points.index.name = POINT_ID
    points = points.reset_index()
    metadata = {"source_files": [str(path)], "channels": mdf_units, "samples": counts,
                "std": pd.DataFrame(stds).reset_index(names=POINT_ID)}
    return points, metadata


def _check_mdf_unit(vendor: str, mdf_unit: str, column: str) -> None:
    unit = split_unit(column)[1]
    spellings = MDF_UNIT_SPELLINGS.get(unit, (unit,))
    if mdf_unit.strip() and mdf_unit.strip() not in spellings:
        raise DataError(f"MDF channel {vendor!r} has unit {mdf_unit!r} but is mapped to {column!r} "
                        f"(unit {unit!r}, spelled {list(spellings)}); map it to a column in its own unit or "
                        f"pass check_units=False")


def _segment_ids(timestamps: np.ndarray, marker, segments) -> np.ndarray:
    """Point id (str, "" outside points) of each sample time, from the marker channel or time windows."""
    t = np.asarray(timestamps, dtype=float)
    ids = np.full(t.shape, "", dtype=object)
    if marker is not None:
        mt, mv = np.asarray(marker.timestamps, dtype=float), np.asarray(marker.samples, dtype=float)
        j = np.clip(np.searchsorted(mt, t, side="right") - 1, 0, len(mt) - 1)
        value = np.where(t >= mt[0], mv[j], np.nan)
        steady = np.isfinite(value) & (value > 0)
        ids[steady] = value[steady].astype(np.int64).astype(str)
        return ids
    for point_id, t0, t1 in segments:
        if not t1 > t0:
            raise DataError(f"segment {point_id!r}: t_end = {t1} must exceed t_start = {t0}")
        ids[(t >= t0) & (t <= t1)] = str(point_id)
    return ids
