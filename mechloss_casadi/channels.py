"""The one vocabulary of operating inputs and bench channels.

Each channel is declared once: its SI column name, the units a file may give it in (column suffixes, the
first one is written), its physical range [SI] (inclusive; 0 inside the range means 0 is a valid reading:
fuel = 0 at a motored point, a flow of a pump that is off), its meaning and its default 1-sigma bench
uncertainty. The points reader (`points`), the bench reader (`bench`), the model's input check
(`model.EngineLossModel.evaluate`, which the calibration goes through), the C API's input checks
(`codegen`) and the plausible ranges of problem and limit files all read it; `read_columns` is the one
reader of unit-suffixed columns. Which channels an engine does not have (no coolant, no rail) is the
engine's business (`EngineSpec.absent_inputs`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import DataError, SpecError
from .units import DIMENSIONS, UNIT_WORDS, from_si, slip_hint, split_unit, to_si

POINT_ID = "point_id"


@dataclass(frozen=True)
class Channel:
    """One operating input or measured channel: SI name, file units, physical range [SI], meaning."""

    name: str
    units: tuple[str, ...]
    low: float
    high: float
    doc: str
    sigma: tuple[float, str] | None = None  #: default 1-sigma (value, unit; 'pct' = relative)
    sigma_source: str = ""

    @property
    def zero_allowed(self) -> bool:
        """Whether 0 is a valid reading (fuel: a motored point; a flow: pump off)."""
        return self.low <= 0.0 <= self.high

    @property
    def si_unit(self) -> str:
        """The SI unit of the channel's values, as text (``'rad/s'``)."""
        return SI_UNITS[self.quantity]

    @property
    def quantity(self) -> str:
        """Physical dimension of the channel (from its units), e.g. 'pressure'."""
        return DIMENSIONS[self.units[0]]

    def in_unit(self, unit: str) -> tuple[float, float]:
        """The physical range (low, high) in a file unit."""
        low, high = sorted((float(from_si(self.low, unit)), float(from_si(self.high, unit))))
        return low, high

    def range_text(self, unit: str) -> str:
        """The physical range in ``unit`` (``'10–14300 rpm'``)."""
        low, high = self.in_unit(unit)
        return f"{low:.5g}–{high:.5g} {unit}" if low >= 0 else f"{low:.5g} to {high:.5g} {unit}"


#: SI unit (text) of each dimension a channel can have
SI_UNITS: dict[str, str] = {"rotational speed": "rad/s", "fraction": "1", "mass flow": "kg/s", "temperature": "K",
                            "pressure": "Pa", "volume flow": "m^3/s", "angle": "rad", "torque": "N m"}
_T2 = "[T18] Table 2 instrument accuracy, read as 1-sigma (assumption)"
_PRESSURES = ("bar", "kPa", "MPa", "Pa")
_FLOWS = ("lpm", "m3_per_s")
_TRANSMITTER = "[T18] Table 2: 0.2 % linearity of a 0-10 bar transmitter, as 1-sigma"

#: every channel by SI name (ranges: what an engine on a test bed can physically show, not a plausibility band)
CHANNELS: dict[str, Channel] = {c.name: c for c in (
    Channel("speed", ("rpm", "rad_per_s"), 1.0, 1500.0, "crank speed", (2.0, "rpm"), _T2),
    Channel("load", ("pct", "1"), 0.0, 1.0, "load as a fraction of full-load fuel (0 = motored)"),
    Channel("fuel", ("g_per_s", "kg_per_h", "kg_per_s"), 0.0, 1.0,
            "fuel mass flow of the engine (0 = a motored point)", (0.2, "pct"), _T2),
    Channel("T_oil", ("degC", "K"), 233.15, 453.15, "oil temperature in the main gallery", (1.5, "K"), _T2),
    Channel("T_coolant", ("degC", "K"), 233.15, 403.15, "coolant temperature at the engine outlet", (1.5, "K"), _T2),
    Channel("p_rail", _PRESSURES, 1e5, 3.5e8, "common-rail fuel pressure, gauge", (1.0, "pct"),
            "assumption: 1 % of reading (rail sensor not listed in [T18] Table 2)"),
    Channel("coolant_flow", _FLOWS, 0.0, 0.01, "coolant volume flow (0 = pump off)", (2.0, "pct"),
            "assumption: 2 % of reading (flow meter not listed in [T18] Table 2)"),
    Channel("p_boost", _PRESSURES, 1e4, 1e7, "intake manifold pressure, absolute", (0.02, "bar"), _TRANSMITTER),
    Channel("tdc_recorded", ("deg", "rad"), -4.0 * math.pi, 4.0 * math.pi,
            "recorded angle of the true firing TDC of a measured trace (within one cycle either way)"),
    Channel("torque", ("Nm",), -1e5, 1e5, "brake torque M_e (negative when motored)", (0.5, "Nm"), _T2),
    Channel("p_oil", _PRESSURES, -1e5, 2e6, "oil gallery pressure, gauge against the crankcase", (0.02, "bar"),
            _TRANSMITTER),
    Channel("blowby", _FLOWS, 0.0, 0.05, "blow-by volume flow", (1.5, "pct"), _T2),
    Channel("air", ("kg_per_h", "g_per_s", "kg_per_s"), 0.0, 20.0, "intake air mass flow", (2.0, "pct"), _T2),
)}

#: cylinder pressure of a trace, absolute (pegged or to be pegged by engine.pressure); above 300 bar is beyond
#: any production engine (assumption: heavy-duty diesels reach 220-250 bar), the bench reader names the slip
P_CYL = Channel("p_cyl", _PRESSURES, 0.0, 300e5, "cylinder pressure, absolute", (0.3, "pct"),
                "[T18] Table 2: AVL GH13P linearity 0.3 %, as 1-sigma (assumption)")

#: the model's operating-point inputs, in the order of its ``point`` input (and of the C API's point vector)
MODEL_INPUTS: tuple[str, ...] = ("speed", "fuel", "T_oil", "T_coolant", "p_rail", "coolant_flow")


def file_range(name: str, unit: str) -> tuple[float, float]:
    """Physical range of channel ``name`` in a file unit (for the plausible range of a TOML key)."""
    return CHANNELS[name].in_unit(unit)


def check_absent(columns, absent: Mapping[str, str] | None, where: str) -> None:
    """Refuse a channel the engine does not have (a coolant temperature of an air-cooled engine, ...)."""
    for name in columns:
        stem = str(name)
        if stem in (absent or {}):
            raise DataError(f"{where}: channel {stem!r} given, but {absent[stem]}; drop the column")


def split_column(column: str, where: str) -> tuple[str, str]:
    """``'speed_rpm'`` → ``('speed', 'rpm')``; a column without a known unit suffix is a `DataError`."""
    try:
        return split_unit(column)
    except SpecError as exc:
        raise DataError(f"{where}, column {column!r}: {exc}") from None


def check_unit(channel: Channel, unit: str, column: str, where: str) -> None:
    """Refuse a unit suffix that is not one of the channel's file units, saying what it measures."""
    if unit in channel.units:
        return
    measures = DIMENSIONS.get(unit)
    what = (f"{UNIT_WORDS.get(unit, unit)} is not a unit of {channel.name} ({channel.quantity}; {unit} measures "
            f"{measures})" if measures != channel.quantity else f"unit {unit!r} is not accepted for {channel.name}")
    raise DataError(f"{where}, column {column!r}: {what}; {channel.name}: {channel.doc}; use one of "
                    f"{', '.join(channel.units)}, e.g. {channel.name}_{channel.units[0]}")


def _row(i: int, ids: Sequence[str] | None) -> str:
    """``point 'x'`` when the rows have ids, else ``row i`` (0-based, the table's row index)."""
    return f"point {list(ids)[i]!r}" if ids is not None else f"row {i}"


def check_range(channel: Channel, values_si: np.ndarray, where: str, column: str | None = None,
                ids: Sequence[str] | None = None) -> None:
    """Refuse finite SI values outside the channel's physical range, naming row, column, the value as the
    file gave it (``column``'s unit, else SI) and a probable unit slip; NaN (an empty cell) passes."""
    values = np.asarray(values_si, dtype=float)
    bad = np.flatnonzero(np.isfinite(values) & ((values < channel.low) | (values > channel.high)))
    inf = np.flatnonzero(np.isinf(values))
    if inf.size:
        raise DataError(f"{where}, {_row(int(inf[0]), ids)}, column {column or channel.name!r}: not finite")
    if not bad.size:
        return
    i = int(bad[0])
    unit = split_column(column, where)[1] if column else None
    unit = unit if unit in channel.units else channel.units[0]
    shown = float(from_si(values[i], unit))
    low, high = channel.in_unit(unit)
    value = f"{shown:.6g}" if column else f"{shown:.6g} {unit}"     # an SI table: shown in the channel's unit
    raise DataError(f"{where}, {_row(i, ids)}, column {column or channel.name!r} = {value}: {channel.doc} "
                    f"outside the physical range {channel.range_text(unit)}{slip_hint(shown, unit, low, high)}")


def check_si(table: pd.DataFrame, names: Sequence[str], where: str) -> None:
    """Check SI columns ``names`` of ``table`` against the vocabulary (NaN passes: an absent reading)."""
    ids = table[POINT_ID].astype(str).tolist() if POINT_ID in table else None
    for name in names:
        if name in table:
            check_range(CHANNELS[name], table[name].to_numpy(dtype=float), where, None, ids)


def numeric_column(frame: pd.DataFrame, column: str, where: str, ids: Sequence[str] | None = None) -> np.ndarray:
    """Column as floats; an empty cell is NaN, an entry that is not a number a `DataError` naming it."""
    raw = frame[column]
    if pd.api.types.is_numeric_dtype(raw) and not pd.api.types.is_bool_dtype(raw):
        return raw.to_numpy(dtype=float)
    values = pd.to_numeric(raw, errors="coerce")
    bad = values.isna() & raw.notna() & (raw.astype(str).str.strip() != "")
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise DataError(f"{where}, {_row(i, ids)}, column {column!r}: {raw.iloc[i]!r} is not a number")
    return values.to_numpy(dtype=float)


def read_ids(frame: pd.DataFrame, where: str, required: bool) -> list[str] | None:
    """The ``point_id`` column as stripped strings (None when absent and not ``required``); empty or
    duplicate ids are a `DataError` naming them and their rows."""
    if POINT_ID not in frame:
        if required:
            raise DataError(f"{where}: no {POINT_ID!r} column (columns: {list(frame.columns)})")
        return None
    ids = frame[POINT_ID]
    if ids.isna().any():
        raise DataError(f"{where}: empty point_id in row(s) {np.flatnonzero(ids.isna()).tolist()}")
    ids = ids.astype(str).str.strip()
    duplicated = ids[ids.duplicated()].unique().tolist()
    if duplicated:
        rows = np.flatnonzero(ids.isin(duplicated)).tolist()
        raise DataError(f"{where}: duplicate point_id(s) {duplicated} (rows {rows}): each operating point needs "
                        f"its own id")
    return ids.tolist()


def read_columns(frame: pd.DataFrame, where: str, known: Sequence[str], *, ids: Sequence[str] | None = None,
                 skip: Sequence[str] = (), keep_unknown: bool = False) -> tuple[dict[str, np.ndarray],
                                                                               dict[str, str]]:
    """Unit-suffixed columns → ({SI name: SI values}, {SI name: file unit}); NaN where a cell is empty.

    Only channels in ``known`` are accepted (with ``keep_unknown`` other unit-suffixed columns pass under
    their stem name, unchecked); columns in ``skip`` are ignored. Refused: a column without a unit suffix,
    an unknown channel, a unit that does not fit the channel, a channel given twice, a non-number and a
    value outside the channel's physical range — each naming the row, the column and the cause.
    """
    if frame.empty:
        raise DataError(f"{where}: the table has no rows")
    out, units = {}, {}
    for column in frame.columns:
        if column in skip:
            continue
        name, unit = split_column(str(column), where)
        channel = CHANNELS.get(name) if name in known else None
        if channel is None and not keep_unknown:
            raise DataError(f"{where}: unknown column {column!r}; known channels: {', '.join(known)}")
        if name in out:
            raise DataError(f"{where}: channel {name!r} given twice ({units[name]!r} and {unit!r} columns)")
        if channel is not None:
            check_unit(channel, unit, str(column), where)
        values = to_si(numeric_column(frame, column, where, ids), unit)
        if channel is not None:
            check_range(channel, values, where, str(column), ids)
        out[name], units[name] = values, unit
    return out, units
