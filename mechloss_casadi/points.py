"""Operating points at the edge: a table with units in its column names → validated SI columns.

A points table has one row per operating point. Columns (unit in the name, any known unit of `units`):

=================  ========  =============================================================
column (example)   required  meaning
=================  ========  =============================================================
``speed_rpm``      yes       crank speed
``load_pct``       one of    load as a fraction of full-load fuel
``fuel_g_per_s``   these     fuel mass flow (``fuel_kg_per_h`` …); derived from load if absent
``T_oil_degC``     no        oil temperature (default: the engine's operating rule)
``T_coolant_degC`` no        coolant temperature (default: the engine's operating rule); not for
                             an engine without coolant (``coolant_pump.mode = "none"``)
``p_rail_bar``     no        rail pressure (default: the engine's rail-pressure requirement); not
                             for an engine without a common rail (``fuel_pump.mode = "jerk"``)
``coolant_flow_lpm`` no      coolant flow of an electric pump (default: k2·n [T18 Eq. 50]); for a
                             mechanical pump only the optimiser's start flow (the model takes k2·n)
``p_boost_bar``    no        intake manifold pressure, absolute (pegs measured traces)
``tdc_recorded_deg`` no      recorded angle of the true firing TDC of a measured trace (`engine.tdc`)
``motoring``       no        true/false: a motored point (no fuel, no combustion); fuel = 0 is the
                             same
``point_id``       no        a label (default: the row number)
=================  ========  =============================================================

Quantities that do not apply to the engine (no coolant, no rail) are NaN in the SI table, and so is a
mechanical pump's coolant flow that is not given.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .components.coolant_pump import mechanical_flow
from .engine.pressure import fuel_for_load
from .engine.spec import EngineSpec
from .errors import DataError, SpecError
from .files import read_csv
from .units import UNIT_WORDS, dimension, split_unit, to_si

#: SI column name → (allowed physical minimum, maximum) used to validate a row (SI units).
RANGES: dict[str, tuple[float, float]] = {
    "speed": (1.0, 1500.0),             # rad/s: ~10 to ~14 300 rpm
    "load": (0.0, 1.0),                 # fraction of full-load fuel (the synthetic traces need <= 1)
    "fuel": (0.0, 0.1),                 # kg/s
    "T_oil": (233.15, 453.15),          # -40 to 180 degC
    "T_coolant": (233.15, 403.15),
    "p_rail": (1e5, 3.5e8),
    "coolant_flow": (0.0, 0.01),        # m3/s (600 l/min)
    "p_boost": (1e4, 1e7),              # Pa absolute: 0.1-100 bar
    "tdc_recorded": (-4.0 * np.pi, 4.0 * np.pi),   # rad: within one cycle either way
}
#: physical dimension (`units.DIMENSIONS`) of each quantity, and an example column for messages
DIMENSION_OF: dict[str, str] = {"speed": "rotational speed", "load": "fraction", "fuel": "mass flow",
                                "T_oil": "temperature", "T_coolant": "temperature", "p_rail": "pressure",
                                "coolant_flow": "volume flow", "p_boost": "pressure", "tdc_recorded": "angle"}
EXAMPLE_COLUMN: dict[str, str] = {"speed": "speed_rpm", "load": "load_pct", "fuel": "fuel_g_per_s",
                                  "T_oil": "T_oil_degC", "T_coolant": "T_coolant_degC", "p_rail": "p_rail_bar",
                                  "coolant_flow": "coolant_flow_lpm", "p_boost": "p_boost_bar",
                                  "tdc_recorded": "tdc_recorded_deg"}
#: optional columns passed through to the SI table for the measured-trace reader
PASSED_THROUGH = ("p_boost", "tdc_recorded")
OPTIONAL_TEXT = ("point_id", "motoring")


def points_from_frame(frame: pd.DataFrame, spec: EngineSpec) -> pd.DataFrame:
    """Validate a points table (units in column names) and return SI columns with defaults filled in.

    Output columns: point_id, speed [rad/s], load [-], fuel [kg/s], T_oil [K], T_coolant [K], p_rail [Pa],
    coolant_flow [m³/s] (NaN where the pump's own law applies), and p_boost [Pa], tdc_recorded [rad] if given.
    Errors name the row and the column.
    """
    if frame.empty:
        raise DataError("operating points: the table has no rows")
    out = pd.DataFrame(index=frame.index)
    for column in frame.columns:
        if column in OPTIONAL_TEXT:
            continue
        try:
            quantity, unit = split_unit(str(column))
        except SpecError as exc:
            raise DataError(f"operating points: column {column!r}: {exc}") from None
        if quantity not in RANGES:
            raise DataError(f"operating points: unknown column {column!r}; known quantities: {sorted(RANGES)}")
        expected = DIMENSION_OF[quantity]
        if dimension(unit) != expected:
            raise DataError(f"operating points: column {column!r}: {UNIT_WORDS.get(unit, unit)} is not a unit of "
                            f"{expected} ({unit} measures {dimension(unit)}); e.g. {EXAMPLE_COLUMN[quantity]}")
        if quantity in out:
            raise DataError(f"operating points: quantity {quantity!r} given twice (column {column!r})")
        values = pd.to_numeric(frame[column], errors="coerce")
        for row, (raw, value) in enumerate(zip(frame[column], values, strict=True)):
            if not np.isfinite(value) and not (quantity == "coolant_flow" and pd.isna(raw)):
                raise DataError(f"operating points: row {row}, column {column!r}: {raw!r} is not a number")
        out[quantity] = to_si(values.to_numpy(dtype=float), unit)
    _check_applicable(out, spec)
    if "motoring" in frame:
        _apply_motoring(out, frame["motoring"])
    if "speed" not in out:
        raise DataError("operating points: missing column 'speed_rpm' (crank speed)")
    if "load" not in out and "fuel" not in out:
        raise DataError("operating points: need 'load_pct' or a fuel flow column such as 'fuel_g_per_s'")
    out.insert(0, "point_id", frame["point_id"].astype(str) if "point_id" in frame else
               [str(i) for i in range(len(frame))])
    repeated = out["point_id"][out["point_id"].duplicated()].unique().tolist()
    if repeated:
        rows = np.flatnonzero(out["point_id"].isin(repeated)).tolist()
        raise DataError(f"operating points: column 'point_id': {', '.join(map(repr, repeated))} given more than once "
                        f"(rows {rows}); each point needs its own id")
    _check_ranges(out)
    return _fill_defaults(out.reset_index(drop=True), spec)


def _check_applicable(table: pd.DataFrame, spec: EngineSpec) -> None:
    """Refuse a coolant temperature or rail pressure for an engine that has no coolant or no rail."""
    for quantity, reason in spec.absent_inputs().items():
        if quantity in table:
            raise DataError(f"operating points: column with {quantity} given, but {reason}; drop the column")


def _apply_motoring(table: pd.DataFrame, column: pd.Series) -> None:
    """``motoring`` column (true/false): fuel 0 and load 0 on motored rows; a fuel flow there must be 0."""
    flags = []
    for row, raw in enumerate(column):
        value = raw.strip().lower() if isinstance(raw, str) else raw
        if value in (True, "true", 1, "1", "yes"):
            flags.append(True)
        elif value in (False, "false", 0, "0", "no", ""):
            flags.append(False)
        else:
            raise DataError(f"operating points: row {row}, column 'motoring': {raw!r} is not true or false")
    flags = np.asarray(flags, dtype=bool)
    for quantity in ("fuel", "load"):
        if quantity in table:
            bad = np.flatnonzero(flags & (table[quantity].to_numpy() != 0.0))
            if bad.size:
                raise DataError(f"operating points: row {int(bad[0])} is motoring but has {quantity} = "
                                f"{table[quantity].iloc[int(bad[0])]:g} (SI); a motored point has none")
    if "fuel" not in table and "load" not in table:
        if not flags.all():
            raise DataError(f"operating points: row {int(np.flatnonzero(~flags)[0])} is not motoring and has "
                            f"neither 'load_pct' nor a fuel flow column")
        table["fuel"] = 0.0


def _check_ranges(table: pd.DataFrame) -> None:
    for quantity, (low, high) in RANGES.items():
        if quantity not in table:
            continue
        values = table[quantity].to_numpy()
        bad = np.nonzero(~np.isnan(values) & ((values < low) | (values > high)))[0]
        if bad.size:
            row = int(bad[0])
            raise DataError(f"operating points: row {row} (point {table['point_id'].iloc[row]}), {quantity} = "
                            f"{values[row]:.6g} (SI) outside the physical range [{low:g}, {high:g}]")


def _fill_defaults(table: pd.DataFrame, spec: EngineSpec) -> pd.DataFrame:
    geom, op = spec.geometry, spec.operation
    speed = table["speed"].to_numpy()
    cycles_per_s = speed / (2.0 * np.pi) * 2.0 / geom.strokes
    if "fuel" not in table:
        per_cycle = fuel_for_load(geom, spec.full_load, speed, table["load"].to_numpy(), spec.lower_heating_value)
        table["fuel"] = per_cycle * geom.cylinders * cycles_per_s
    if "load" not in table:
        fuel = table["fuel"].to_numpy()
        fired = fuel > 0.0              # a motored point (fuel 0) has load 0 on any engine, curve or not
        full = fuel_for_load(geom, spec.full_load, speed[fired], np.ones(fired.sum()), spec.lower_heating_value)
        table["load"] = 0.0
        table.loc[fired, "load"] = fuel[fired] / (full * geom.cylinders * cycles_per_s[fired])
    rated = max(op.map_speeds)
    not_applicable = lambda: np.full_like(speed, np.nan)  # noqa: E731
    defaults = {
        "T_oil": lambda: op.oil_temperature(speed, table["load"].to_numpy(), rated),
        "T_coolant": lambda: np.full_like(speed, op.T_coolant),
        "p_rail": lambda: op.rail_pressure(speed, table["load"].to_numpy()),
        "coolant_flow": not_applicable,
    }
    absent = spec.absent_inputs()
    for quantity, make in defaults.items():
        if quantity not in table:
            table[quantity] = not_applicable() if quantity in absent else make()
    if spec.coolant_pump.mode == "electric":   # the flow reaches the pump: an empty cell is k2·n [T18 Eq. 50]
        given = table["coolant_flow"].to_numpy(float)
        table["coolant_flow"] = np.where(np.isnan(given), mechanical_flow(speed, spec.coolant_pump.k2), given)
    extra = [c for c in PASSED_THROUGH if c in table]
    return table[["point_id", "speed", "load", "fuel", "T_oil", "T_coolant", "p_rail", "coolant_flow", *extra]]


def reference_map(spec: EngineSpec) -> pd.DataFrame:
    """The engine map of [T18 Table 3] (speeds × loads of ``spec.operation``) as an SI points table."""
    op = spec.operation
    speeds, loads = np.meshgrid(np.asarray(op.map_speeds), np.asarray(op.map_loads), indexing="ij")
    frame = pd.DataFrame({"speed_rpm": speeds.ravel() * 30.0 / np.pi, "load_pct": loads.ravel() * 100.0})
    frame.insert(0, "point_id", [f"n{s:.0f}_l{lo:.0f}" for s, lo in zip(frame.speed_rpm, frame.load_pct,
                                                                       strict=True)])
    return points_from_frame(frame, spec)


def read_points(path, spec: EngineSpec) -> pd.DataFrame:
    """A points CSV (units in the column names) → the SI points table of `points_from_frame`."""
    return points_from_frame(read_csv(path, "points CSV"), spec)
