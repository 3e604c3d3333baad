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

from .channels import POINT_ID, check_absent, read_columns, read_ids
from .components.coolant_pump import mechanical_flow
from .engine.pressure import fuel_for_load
from .engine.spec import EngineSpec
from .errors import DataError
from .files import read_csv

#: channels of a points table (declared in `channels.CHANNELS`: units, physical range, meaning)
POINT_CHANNELS: tuple[str, ...] = ("speed", "load", "fuel", "T_oil", "T_coolant", "p_rail", "coolant_flow",
                                   "p_boost", "tdc_recorded")
#: channels whose cells may be empty (an electric pump's flow: k2·n; a mechanical pump's: its own delivery)
MAY_BE_EMPTY = ("coolant_flow",)
#: optional columns passed through to the SI table for the measured-trace reader
PASSED_THROUGH = ("p_boost", "tdc_recorded")
MOTORING = "motoring"


def points_from_frame(frame: pd.DataFrame, spec: EngineSpec, where: str = "operating points") -> pd.DataFrame:
    """Validate a points table (units in column names) and return SI columns with defaults filled in.

    Output columns: point_id, speed [rad/s], load [-], fuel [kg/s], T_oil [K], T_coolant [K], p_rail [Pa],
    coolant_flow [m³/s] (NaN where the pump's own law applies), and p_boost [Pa], tdc_recorded [rad] if given.
    Errors name the row and the column (`channels.read_columns`: unit, physical range, probable unit slip).
    """
    ids = read_ids(frame, where, required=False)
    columns, units = read_columns(frame, where, POINT_CHANNELS, ids=ids, skip=(POINT_ID, MOTORING))
    for name, values in columns.items():
        empty = np.flatnonzero(np.isnan(values))
        if empty.size and name not in MAY_BE_EMPTY:
            raise DataError(f"{where}, row {int(empty[0])}, column {name + '_' + units[name]!r}: empty cell (a "
                            f"number is needed)")
    out = pd.DataFrame(columns, index=range(len(frame)))
    check_absent(out.columns, spec.absent_inputs(), where)
    if MOTORING in frame:
        _apply_motoring(out, frame[MOTORING])
    if "speed" not in out:
        raise DataError(f"{where}: missing column 'speed_rpm' (crank speed)")
    if "load" not in out and "fuel" not in out:
        raise DataError(f"{where}: need 'load_pct' or a fuel flow column such as 'fuel_g_per_s'")
    out.insert(0, POINT_ID, ids if ids is not None else [str(i) for i in range(len(frame))])
    return _fill_defaults(out, spec)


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
    return table[[POINT_ID, "speed", "load", "fuel", "T_oil", "T_coolant", "p_rail", "coolant_flow", *extra]]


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
    return points_from_frame(read_csv(path, "points CSV"), spec, f"points CSV {path}")
