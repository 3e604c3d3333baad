"""Reading bench data: points and trace tables with units in the column names, a data directory, checks
and drops (`load_bench` / `bench_from_frames` return ``(BenchData, metadata)``, pvlib style: the metadata
dict lists source files, units found and every dropped point with its reason)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from ..channels import CHANNELS, P_CYL, POINT_ID, check_absent, numeric_column, read_columns, read_ids, split_column
from ..cycle import CycleGrid
from ..engine.kinematics import Geometry
from ..engine.measured import CYCLE_DEG, trace_from_frame
from ..engine.trace_checks import unit_slip
from ..errors import DataError, SpecError
from ..files import read_csv, read_toml
from .data import (
    ANGLE,
    BENCH_CHANNELS,
    COMMENT,
    CYCLE,
    CYLINDER,
    PRESSURE,
    BenchData,
    parse_uncertainty,
    required_channels,
)
from .experimental import own_frame

_METADATA_TABLES = ("engine", "source", "uncertainty", "traces")
_ANGLE_REFERENCES = ("cylinder", "engine")


def read_points(frame: pd.DataFrame, where: str = "points", absent: Mapping[str, str] | None = None
                ) -> tuple[pd.DataFrame, dict[str, str]]:
    """Points table with unit-suffixed columns → (SI DataFrame, {SI column: file unit}); NaN kept.

    ``absent``: channels the engine does not have → why (`EngineSpec.absent_inputs`): not required, refused
    if given. Raises `DataError` for a missing ``point_id``/required channel and everything
    `channels.read_columns` refuses (no unit suffix, a unit that does not fit the channel, a channel given
    twice, a duplicate point_id, a non-number, a reading outside the channel's physical range).
    """
    ids = read_ids(frame, where, required=True)
    columns, units = read_columns(frame, where, BENCH_CHANNELS, ids=ids, skip=(POINT_ID, COMMENT),
                                  keep_unknown=True)
    check_absent(columns, absent, where)
    missing = [f"{n}_{CHANNELS[n].units[0]}" for n in required_channels(absent) if n not in columns]
    if missing:
        raise DataError(f"{where}: missing required column(s) {missing} (any unit of the channel will do)")
    out = {POINT_ID: np.asarray(ids, dtype=object), **columns}
    if COMMENT in frame:
        out[COMMENT] = frame[COMMENT].fillna("").astype(str).to_numpy()
    return pd.DataFrame(out), units


def read_traces(frame: pd.DataFrame, where: str = "traces") -> tuple[pd.DataFrame, str]:
    """Check a long trace table → (table with str point_id, int cylinder and continuous angles, p column).

    With a ``cycle`` column the cycles are laid end to end (angle + 720·rank of the cycle), the form
    `engine.measured.trace_from_frame` reads; without it the angles must already run on over the cycles.
    The angle and pressure values are checked there (a bad trace drops its point).
    """
    pressure = [c for c in frame.columns if str(c).startswith(PRESSURE + "_")]
    missing = [c for c in (POINT_ID, CYLINDER, ANGLE) if c not in frame]
    if missing or len(pressure) != 1:
        raise DataError(f"{where}: needs columns {[POINT_ID, CYLINDER, ANGLE]} and exactly one "
                        f"'p_cyl_<unit>' column; found {list(frame.columns)}")
    _, unit = split_column(pressure[0], where)
    if unit not in P_CYL.units:
        raise DataError(f"{where}, column {pressure[0]!r}: unit {unit!r} is not a pressure unit; use one of "
                        f"{', '.join(P_CYL.units)}")
    ids = frame[POINT_ID].astype(str).str.strip()
    out = pd.DataFrame({POINT_ID: ids})
    cylinder = numeric_column(frame, CYLINDER, where, ids)
    if np.isnan(cylinder).any() or (cylinder != np.round(cylinder)).any():
        raise DataError(f"{where}, column {CYLINDER!r}: must hold integer cylinder numbers 1..z")
    out[CYLINDER] = cylinder.astype(int)
    angle = numeric_column(frame, ANGLE, where, ids)
    if CYCLE in frame:
        cycle = numeric_column(frame, CYCLE, where, ids)
        if np.isnan(cycle).any():
            raise DataError(f"{where}, column {CYCLE!r}: empty cycle number")
        rank = pd.DataFrame({POINT_ID: ids, CYLINDER: out[CYLINDER], CYCLE: cycle}).groupby(
            [POINT_ID, CYLINDER])[CYCLE].rank(method="dense").to_numpy()
        angle = angle + CYCLE_DEG * (rank - 1.0)
    out[ANGLE] = angle
    out[pressure[0]] = frame[pressure[0]].to_numpy()
    return out.sort_values([POINT_ID, CYLINDER, ANGLE], kind="stable"), pressure[0]


class _Drops:
    """Collects dropped points with reasons, or raises at the first one in strict mode."""

    def __init__(self, strict: bool):
        self.strict, self.items = strict, []

    def add(self, point_id: str, column: str, reason: str) -> None:
        if self.strict:
            raise DataError(f"point {point_id!r}, column {column!r}: {reason} (strict mode)")
        self.items.append({POINT_ID: point_id, "column": column, "reason": reason})


def _point_traces(group: pd.DataFrame, point_id: str, geometry: Geometry, grid: CycleGrid,
                  options: Mapping) -> tuple[np.ndarray, list]:
    """(n, z) own-frame traces [Pa] of one point via `engine.measured.trace_from_frame`.

    ``options`` are its keywords; ``tdc_offset_deg`` may be a per-cylinder sequence (index 0 = cylinder 1).
    """
    found = set(group[CYLINDER].unique().tolist())
    expected = set(range(1, geometry.cylinders + 1))
    if found - expected:
        raise DataError(f"traces of point {point_id!r}: cylinder number(s) {sorted(found - expected)} "
                        f"outside 1..{geometry.cylinders}")
    if expected - found:
        raise _UnusableTracesError(f"no pressure trace for cylinder(s) {sorted(expected - found)}")
    traces, meta = [], []
    for k in range(1, geometry.cylinders + 1):
        rows = group[group[CYLINDER] == k]
        kwargs = {**options, "tdc_offset_deg": options["tdc_offset_deg"][k - 1]}
        try:
            p, m = trace_from_frame(rows, n_samples=grid.n_samples, **kwargs)
        except DataError as exc:
            raise _UnusableTracesError(f"cylinder {k}: trace cannot be processed ({exc})") from None
        if np.max(p) > P_CYL.high:     # beyond any production engine: refuse, naming the probable slip
            slip = unit_slip(geometry, p) or "a unit slip"
            column = next(c for c in rows.columns if str(c).startswith(PRESSURE + "_"))
            raise DataError(f"traces of point {point_id!r}, cylinder {k}, column {column!r}: peak "
                            f"{np.max(p) / 1e5:.4g} bar is not plausible for compression ratio "
                            f"{geometry.compression_ratio:g}; likely {slip}")
        traces.append(np.asarray(p, dtype=float).reshape(-1))
        meta.append(m)
    return np.column_stack(traces), meta


class _UnusableTracesError(Exception):
    """A point's traces are missing or unusable: the point is dropped (or strict mode raises)."""


def bench_from_frames(points: pd.DataFrame, traces: pd.DataFrame, geometry: Geometry, grid: CycleGrid, *,
                      uncertainty: Mapping[str, float] | None = None, strict: bool = False,
                      angle_reference: str = "cylinder", trace_options: Mapping | None = None,
                      where: str = "frames", absent: Mapping[str, str] | None = None) -> tuple[BenchData, dict]:
    """In-memory bench data (file layout, unit-suffixed columns) → ``(BenchData, metadata)``.

    points: the points.csv table; traces: the long traces.csv table (point_id, cylinder,
    crank_angle_degCA, p_cyl_<unit> [, cycle]); uncertainty: ``{channel_unit: 1-sigma}`` overriding the
    defaults; angle_reference: "cylinder" (angles from each cylinder's own firing TDC) or "engine" (from
    cylinder 1's); trace_options: keywords of `engine.measured.trace_from_frame` (``tdc_offset_deg``, a
    number or one per cylinder; ``peg_pressure`` [Pa], or "p_boost" to peg each point to its p_boost).
    absent: channels the engine does not have (`EngineSpec.absent_inputs`; no T_coolant of an air-cooled
    engine, no p_rail without a common rail). A point with a NaN channel, missing traces, a trace that
    cannot be processed, or a brake torque at or above the indicated torque (N_i,net − N_e ≤ 0) is dropped
    and listed in ``metadata["dropped"]``; with ``strict=True`` each of these raises `DataError` instead.
    """
    if angle_reference not in _ANGLE_REFERENCES:
        raise DataError(f"angle_reference = {angle_reference!r}: must be one of {list(_ANGLE_REFERENCES)}")
    if grid.strokes != geometry.strokes or grid.strokes != 4:
        raise SpecError(f"grid.strokes = {grid.strokes}, geometry.strokes = {geometry.strokes}: bench traces "
                        f"need a 4-stroke engine and grid (engine.measured.trace_from_frame)")
    sigma = parse_uncertainty(uncertainty, where)
    table, units = read_points(points, f"points ({where})", absent)
    long, p_column = read_traces(traces, f"traces ({where})")
    options = _trace_options(trace_options, geometry, grid, angle_reference, p_column)
    if options.get("peg_pressure") == "p_boost" and "p_boost" not in table:
        raise DataError("trace_options peg_pressure='p_boost' needs a p_boost_<unit> column in points")
    drops = _Drops(strict)
    numeric = [c for c in table.columns if c not in (POINT_ID, COMMENT)]
    groups = dict(tuple(long.groupby(POINT_ID, sort=False)))
    kept, own, trace_meta = [], [], {}
    for i, point_id in enumerate(table[POINT_ID]):
        nan = [f"{c}_{units[c]}" for c in numeric if np.isnan(table[c].iloc[i])]
        if nan:
            drops.add(point_id, ", ".join(nan), "NaN (empty) channel value")
            continue
        if point_id not in groups:
            drops.add(point_id, PRESSURE, "no pressure traces for this point")
            continue
        peg = options.get("peg_pressure")
        point_options = {**options, "peg_pressure": table["p_boost"].iloc[i]} if peg == "p_boost" else options
        try:
            p, m = _point_traces(groups[point_id], point_id, geometry, grid, point_options)
        except _UnusableTracesError as exc:
            drops.add(point_id, PRESSURE, str(exc))
            continue
        kept.append(i)
        own.append(p)
        trace_meta[point_id] = m
    if not kept:
        raise DataError(f"{where}: no usable operating point; dropped: {drops.items}")
    own_traces = np.stack(own, axis=0)
    frame = table.iloc[kept].reset_index(drop=True)
    engine_traces = own_frame(geometry, grid, own_traces, inverse=True)
    bench = BenchData(frame, engine_traces, geometry, grid, sigma, units, absent or {})
    bench = _drop_nonpositive_losses(bench, drops)
    unknown = sorted(set(groups) - set(table[POINT_ID]))
    metadata = {
        "source_files": [], "units": {f"{c}_{u}": u for c, u in units.items()},
        "n_points_read": len(table), "n_points_kept": len(bench.points), "dropped": drops.items,
        "traces_without_point": unknown, "angle_reference": angle_reference, "traces": trace_meta,
        "uncertainty": {k: {"value": s.value, "relative": s.relative, "source": s.source}
                        for k, s in sigma.items()},
    }
    return bench, metadata


def _trace_options(options: Mapping | None, geometry: Geometry, grid: CycleGrid, angle_reference: str,
                   p_column: str) -> dict:
    """Keywords for `trace_from_frame`; engine-frame angles become per-cylinder TDC offsets (firing angle)."""
    options = dict(options or {})
    reserved = sorted(set(options) & {"angle_column", "pressure_column", "n_samples"})
    if reserved:
        raise DataError(f"trace_options {reserved}: set by the bench layout and the grid, not allowed here")
    offsets = np.broadcast_to(np.asarray(options.get("tdc_offset_deg", 0.0), dtype=float),
                              (geometry.cylinders,))
    if angle_reference == "engine":
        offsets = offsets + np.degrees(geometry.firing_angles)
    # α = recorded − offset is taken modulo 720 °CA: wrap to [−360, 360), the range trace_from_frame accepts
    options["tdc_offset_deg"] = tuple(float(x) for x in np.mod(offsets + 360.0, CYCLE_DEG) - 360.0)
    options["pressure_column"] = p_column
    return options


def _drop_nonpositive_losses(bench: BenchData, drops: _Drops) -> BenchData:
    """Drop points whose brake torque is not below the indicated torque N_i,net/ω (loss ≤ 0 is unphysical)."""
    loss = bench.indicated_power() - bench.brake_power()
    bad = np.flatnonzero(loss <= 0.0)
    for i in bad:
        torque = bench.points["torque"].iloc[i]
        indicated = bench.indicated_power()[i] / bench.omega[i]
        drops.add(bench.point_ids[i], "torque",
                  f"brake torque {torque:.4g} N·m is not below the indicated torque {indicated:.4g} N·m from "
                  f"the pressure traces (N_i,net − N_e = {loss[i]:.4g} W <= 0, but friction and auxiliaries "
                  f"consume power): check torque sign/units, pressure pegging, TDC position and cylinder "
                  f"numbering")
    if len(bad) == len(loss):
        raise DataError(f"no operating point with positive N_i,net − N_e; dropped: {drops.items}")
    if not len(bad):
        return bench
    keep = np.setdiff1d(np.arange(len(loss)), bad)
    return BenchData(bench.points.iloc[keep], bench.traces[keep], bench.geometry, bench.grid,
                     bench.uncertainty, bench.units, bench.absent)


def _read_metadata(path: Path) -> dict:
    if not path.exists():
        return {}
    meta = read_toml(path, "bench metadata")
    unknown = sorted(set(meta) - set(_METADATA_TABLES))
    if unknown:
        raise DataError(f"{path}: unknown table(s) {unknown}; allowed: {list(_METADATA_TABLES)}")
    for name, table in meta.items():
        if not isinstance(table, dict):
            raise DataError(f"{path}: {name!r} must be a table ([{name}])")
    return meta


def _read_csv(path: Path, **kwargs) -> pd.DataFrame:
    return read_csv(path, "bench CSV", dtype={POINT_ID: str}, skipinitialspace=True, comment="#", **kwargs)


def _read_trace_files(root: Path) -> tuple[pd.DataFrame, list[str]]:
    single, folder = root / "traces.csv", root / "traces"
    if single.exists() and folder.is_dir():
        raise DataError(f"{root}: both traces.csv and traces/ exist; keep one layout")
    if single.exists():
        return _read_csv(single), [str(single)]
    if not folder.is_dir():
        raise DataError(f"{root}: no traces.csv and no traces/ directory")
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise DataError(f"{folder}: no <point_id>.csv files")
    frames = []
    for f in files:
        frame = _read_csv(f)
        if POINT_ID in frame:
            raise DataError(f"{f}: a per-point trace file takes its point_id from the file name; "
                            f"remove the {POINT_ID!r} column")
        frames.append(frame.assign(**{POINT_ID: f.stem}))
    return pd.concat(frames, ignore_index=True), [str(f) for f in files]


#: [traces] keys of metadata.toml → trace_from_frame keyword and SI scale of the value
_TRACE_KEYS = {"tdc_offset_deg": ("tdc_offset_deg", 1.0), "peg_angle_deg": ("peg_angle_deg", 1.0),
               "peg_window_deg": ("peg_window_deg", 1.0), "peg_pressure_bar": ("peg_pressure", 1e5)}


def _trace_table(table: Mapping, path: Path) -> tuple[str, dict]:
    """``[traces]`` of metadata.toml → (angle_reference, trace_from_frame keywords in SI/deg)."""
    table = dict(table)
    reference = table.pop("angle_reference", "cylinder")
    unknown = sorted(set(table) - {*_TRACE_KEYS, "peg_to"})
    if unknown:
        raise DataError(f"{path}: unknown key(s) {unknown} in [traces]; allowed: "
                        f"{['angle_reference', 'peg_to', *_TRACE_KEYS]}")
    options = {}
    for key, (name, scale) in _TRACE_KEYS.items():
        if key in table:
            value = table[key]
            options[name] = [v * scale for v in value] if isinstance(value, list) else value * scale
    if "peg_to" in table:
        if table["peg_to"] != "p_boost" or "peg_pressure_bar" in table:
            raise DataError(f"{path}: [traces] peg_to = {table['peg_to']!r}: the only choice is \"p_boost\" "
                            f"(and not together with peg_pressure_bar)")
        options["peg_pressure"] = "p_boost"
    return reference, options


def load_bench(path: str | Path, geometry: Geometry, grid: CycleGrid, *, strict: bool = False,
               trace_options: Mapping | None = None, absent: Mapping[str, str] | None = None
               ) -> tuple[BenchData, dict]:
    """Read a bench data directory (points.csv, traces.csv or traces/, metadata.toml) → (BenchData, metadata).

    See `bench_from_frames` for the checks and drops; metadata additionally holds ``source_files`` and the
    ``engine``/``source`` tables of metadata.toml. ``[traces]`` gives the angle frame (angle_reference) and
    defaults for ``trace_options`` (tdc_offset_deg, peg_pressure_bar or peg_to = "p_boost", peg_angle_deg,
    peg_window_deg); ``trace_options`` given here take precedence. ``absent``: the engine's
    `EngineSpec.absent_inputs` (channels it does not have).
    """
    root = Path(path)
    if not root.is_dir():
        raise DataError(f"bench data folder {root}: {'is a file' if root.exists() else 'not found'}; give the folder "
                        f"that holds points.csv and the traces")
    points_file = root / "points.csv"
    if not points_file.exists():
        raise DataError(f"{root}: no points.csv")
    toml = _read_metadata(root / "metadata.toml")
    reference, file_options = _trace_table(toml.get("traces", {}), root / "metadata.toml")
    traces, trace_files = _read_trace_files(root)
    bench, meta = bench_from_frames(_read_csv(points_file), traces, geometry, grid,
                                    uncertainty=toml.get("uncertainty"), strict=strict,
                                    angle_reference=reference,
                                    trace_options={**file_options, **(trace_options or {})}, where=str(root),
                                    absent=absent)
    files = [str(points_file), *trace_files]
    if (root / "metadata.toml").exists():
        files.append(str(root / "metadata.toml"))
    meta.update(source_files=files, engine=toml.get("engine", {}), source=toml.get("source", {}))
    return bench, meta
