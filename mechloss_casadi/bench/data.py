"""Bench data model: the measured channels, their uncertainties and the validated `BenchData` (SI).

Layout of a bench data directory (full description in docs/bench_data.md)::

    points.csv         one row per steady operating point; units in the column names
    traces.csv         long format: point_id, cylinder, crank_angle_degCA, p_cyl_bar [, cycle]
      or traces/<point_id>.csv   the same columns without point_id, one file per point
    metadata.toml      optional: [engine], [source], [uncertainty] (1-sigma), [traces]

`BenchData` holds the points in SI without unit suffixes (``speed`` [rad/s], ``torque`` [N·m], ``fuel``
[kg/s], ``T_oil`` [K], ...), the cylinder pressure traces (points, n, z) [Pa] on the crank-angle grid in the
engine frame (α = 0 at firing TDC of cylinder 1, cylinder k delayed by its firing angle, docs/design.md §2) and the
channel uncertainties; its experimental N_fr + N_a is `bench.experimental`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..channels import CHANNELS, P_CYL, POINT_ID, Channel, check_absent, split_column
from ..cycle import CycleGrid
from ..engine.kinematics import Geometry
from ..errors import DataError, SpecError
from ..units import UNITS
from . import experimental

COMMENT = "comment"
CYLINDER = "cylinder"
CYCLE = "cycle"
ANGLE = "crank_angle_degCA"
PRESSURE = "p_cyl"


#: channels a bench points file must hold (any unit of the channel, `channels.CHANNELS`)
REQUIRED: tuple[str, ...] = ("speed", "torque", "fuel", "T_oil", "T_coolant", "p_rail")
#: channels of a bench points file that are checked; other unit-suffixed columns pass under their stem name
BENCH_CHANNELS: tuple[str, ...] = (*REQUIRED, "p_oil", "coolant_flow", "blowby", "air", "p_boost", "load")


def required_channels(absent: Mapping[str, str] | None = None) -> list[str]:
    """Names of the `REQUIRED` channels less those the engine does not have (``absent``: name → why)."""
    return [n for n in REQUIRED if n not in (absent or {})]


@dataclass(frozen=True)
class Sigma:
    """A 1-sigma channel uncertainty: absolute in SI, or relative (a fraction of the reading)."""

    value: float
    relative: bool
    source: str = ""

    def of(self, reading) -> np.ndarray:
        """Absolute 1-sigma [SI] for each ``reading`` [SI]."""
        reading = np.asarray(reading, dtype=float)
        return self.value * np.abs(reading) if self.relative else np.full(reading.shape, self.value)


def parse_uncertainty(table: Mapping[str, float] | None, source: str = "metadata.toml") -> dict[str, Sigma]:
    """1-sigma uncertainties from ``{channel_unit: value}`` (``torque_Nm = 0.5``, ``fuel_pct = 0.2``).

    A ``_pct`` key is relative to the reading; any other unit is absolute and converted by its scale only
    (a temperature uncertainty in degC is a difference). Channels not given keep their default
    (`channels.CHANNELS`).
    """
    known = {**{n: CHANNELS[n] for n in BENCH_CHANNELS}, PRESSURE: P_CYL}
    out = {name: Sigma(*_sigma_si(c.sigma, c), source=c.sigma_source)
           for name, c in known.items() if c.sigma is not None}
    for key, value in (table or {}).items():
        name, unit = split_column(key, f"[uncertainty] in {source}")
        if name not in known:
            raise DataError(f"[uncertainty] {key!r} in {source}: unknown channel {name!r}; "
                            f"known channels: {sorted(known)}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise DataError(f"[uncertainty] {key} = {value!r} in {source}: must be a number >= 0")
        if unit != "pct" and unit not in known[name].units:
            raise DataError(f"[uncertainty] {key!r} in {source}: unit {unit!r} is not a unit of {name}; "
                            f"use one of {', '.join((*known[name].units, 'pct'))}")
        out[name] = Sigma(*_sigma_si((float(value), unit), known[name]), source=source)
    return out


def _sigma_si(sigma: tuple[float, str], channel: Channel) -> tuple[float, bool]:
    value, unit = sigma
    if unit == "pct" and "pct" not in channel.units:
        return value * 1e-2, True
    return value * UNITS[unit][0], False


@dataclass(frozen=True)
class BenchData:
    """Validated steady-state bench data in SI.

    points: one row per operating point, column ``point_id`` (str) and SI channel columns without unit
        suffixes (see `BENCH_CHANNELS`; extra channels keep their SI value under their stem name).
    traces: cylinder pressure [Pa], shape (points, grid.n_samples, geometry.cylinders), engine frame.
    uncertainty: 1-sigma per channel name (``p_cyl`` for the traces).
    units: file unit of each column, used by `write_bench` to write the layout back.
    absent: channels the engine does not have → why (`EngineSpec.absent_inputs`: T_coolant of an
        air-cooled engine, p_rail without a common rail); they are not required and must not be given.
    """

    points: pd.DataFrame
    traces: np.ndarray
    geometry: Geometry
    grid: CycleGrid
    uncertainty: Mapping[str, Sigma] = field(default_factory=lambda: parse_uncertainty(None))
    units: Mapping[str, str] = field(default_factory=dict)
    absent: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.grid.strokes != self.geometry.strokes:
            raise SpecError(f"grid.strokes = {self.grid.strokes} differs from geometry.strokes = "
                            f"{self.geometry.strokes}")
        points = self.points.reset_index(drop=True).copy()
        missing = [c for c in (POINT_ID, *required_channels(self.absent)) if c not in points]
        if missing:
            raise DataError(f"BenchData.points: missing column(s) {missing}")
        check_absent(points.columns, self.absent, "BenchData.points")
        points[POINT_ID] = points[POINT_ID].astype(str)
        duplicated = points[POINT_ID][points[POINT_ID].duplicated()].tolist()
        if duplicated:
            raise DataError(f"BenchData.points: duplicate point_id(s) {duplicated}")
        numeric = [c for c in points.columns if c not in (POINT_ID, COMMENT)]
        for column in numeric:
            _check_finite(points[column].to_numpy(dtype=float), f"BenchData.points[{column!r}]")
        expected = (len(points), self.grid.n_samples, self.geometry.cylinders)
        traces = np.array(self.traces, dtype=float)
        if traces.shape != expected:
            raise DataError(f"BenchData.traces: shape {traces.shape}, expected (points, n_samples, "
                            f"cylinders) = {expected}")
        _check_finite(traces, "BenchData.traces")
        traces.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "traces", traces)
        object.__setattr__(self, "units", dict(self.units))
        object.__setattr__(self, "uncertainty", dict(self.uncertainty))
        object.__setattr__(self, "absent", dict(self.absent))

    @property
    def point_ids(self) -> list[str]:
        """Point identifiers in row order."""
        return self.points[POINT_ID].tolist()

    @property
    def omega(self) -> np.ndarray:
        """Crank speed ω [rad/s] per point."""
        return self.points["speed"].to_numpy(dtype=float)

    def imep(self) -> np.ndarray:
        """Net IMEP ∮ p dV / V_s of each point and cylinder [Pa], shape (points, cylinders)."""
        return experimental.imep_of_traces(self.geometry, self.grid, self.traces)

    def indicated_power(self) -> np.ndarray:
        """Net indicated power N_i,net = Σ_k imep_k V_s ω/(4π) of all cylinders [W] per point."""
        return experimental.indicated_power(self.geometry, self.grid, self.traces, self.omega)

    def brake_power(self) -> np.ndarray:
        """Brake power N_e = ω M_e [W] per point."""
        return self.omega * self.points["torque"].to_numpy(dtype=float)

    def experimental_loss_power(self) -> np.ndarray:
        """(N_fr + N_a)_exp = N_i,net − N_e [W] per point, the left side of [T18 Eq. 65]."""
        return experimental.loss_power(self)

    def sigma(self, channel: str) -> np.ndarray:
        """Absolute 1-sigma [SI] of ``channel`` at each point (0 where no uncertainty is known)."""
        if channel not in self.points:
            raise DataError(f"sigma: no channel {channel!r}; channels: {list(self.points.columns[1:])}")
        reading = self.points[channel].to_numpy(dtype=float)
        if channel not in self.uncertainty:
            return np.zeros_like(reading)
        return self.uncertainty[channel].of(reading)

    def experimental_loss_sigma(self) -> np.ndarray:
        """1-sigma of N_i,net − N_e [W] (`experimental.loss_sigma`)."""
        return experimental.loss_sigma(self)


def _check_finite(values: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        first = tuple(int(i[0]) for i in np.nonzero(bad))
        raise DataError(f"{name}: {int(bad.sum())} non-finite value(s), first at index {first}")


def distinct_points(bench: BenchData) -> int:
    """Number of distinct operating points (points whose channels are all equal count once)."""
    return len(bench.points.drop(columns=POINT_ID).drop_duplicates())


def validate_for_calibration(bench: BenchData, n_constants: int, min_dof: int = 1) -> dict:
    """Check the data can identify ``n_constants`` calibration constants ([T18 Eq. 65]).

    Raises `DataError` unless there are at least ``n_constants + min_dof`` distinct points (fewer than
    ``n_constants`` leave the least-squares problem underdetermined; as many fit exactly and leave no degree
    of freedom to estimate the confidence intervals from the residuals: ``min_dof = 0`` accepts that when the
    1-sigma uncertainties are stated). Points whose channels are all equal (copies) are refused.
    Returns ``{"n_points", "n_constants", "dof"}``.
    """
    if isinstance(n_constants, bool) or not isinstance(n_constants, int) or n_constants < 1:
        raise DataError(f"n_constants = {n_constants!r}: must be an integer >= 1")
    if min_dof not in (0, 1):
        raise DataError(f"min_dof = {min_dof!r}: must be 0 or 1")
    n, need = len(bench.points), n_constants + min_dof
    what = "with confidence intervals " if min_dof else ""
    if n < need:
        raise DataError(f"calibration of {n_constants} constants {what}needs at least {need} operating points; "
                        f"the bench data has {n} ({bench.point_ids})")
    distinct = distinct_points(bench)
    if distinct < n:
        copies = bench.points.drop(columns=POINT_ID).duplicated(keep=False).to_numpy()
        raise DataError(f"the {n} bench points hold only {distinct} distinct operating point(s) (equal values in "
                        f"every channel: {[str(p) for p in np.asarray(bench.point_ids)[copies]]}); copies add no "
                        f"information and would fake degrees of freedom: remove them")
    loss = bench.experimental_loss_power()
    if (loss <= 0).any():
        bad = [bench.point_ids[i] for i in np.flatnonzero(loss <= 0)]
        raise DataError(f"points {bad}: N_i,net − N_e <= 0, cannot enter a relative-error fit")
    return {"n_points": n, "n_constants": n_constants, "dof": n - n_constants}
