"""Measured cylinder-pressure traces: file layouts, per-cycle pegging and the ensemble average.

A recording is read into cycles (each an array of recorded angles [°CA] and pressures [Pa]) per channel,
then every cycle is TDC-corrected, resampled on the model's grid α_k = k·720/n °CA, pegged and averaged
(docs/measured_traces.md shows each layout with an example file).

Layouts (``layout`` = "long", "wide" or "auto"):

- **long**: a crank-angle column whose values run on over consecutive cycles (or restart per cycle with a
  ``cycle`` column) and one pressure column: ``p_cyl_<unit>`` (one cylinder), ``p_cyl1_<unit>``,
  ``p_cyl2_<unit>`` … (one per cylinder, all angles from cylinder 1's firing TDC, as one crank encoder
  records them), or ``p_cyl_<unit>`` with a ``cylinder`` column (angles from each cylinder's own TDC, the
  layout `bench.write_bench` writes);
- **wide**: the first column the crank angle over one cycle, then one pressure column per cycle of one
  cylinder (any names; the unit from a suffix ``_bar``, a bracket ``p [bar]``, a second header line of units,
  or ``pressure_unit``).

Text files are CSV (``,`` or ``;`` with decimal comma) or whitespace/tab separated, with or without a header
line; a header-less file needs ``pressure_unit`` (its first column is the crank angle in °CA). Parquet files
(``.parquet``) are read with pandas (needs pyarrow: ``pip install .[parquet]``).

Angle convention: ``tdc_offset_deg`` is the **recorded** angle at which the true firing TDC lies; the
corrected angle is α = recorded − tdc_offset_deg (modulo 720 °CA). A motoring trace that peaks before the
recorded zero has a negative offset (see `engine.tdc`).

Pegging (each cycle shifted by a constant before averaging; a constant leaves the net and gross IMEP
unchanged, ∮ dV = 0 and V(−π) = V(π), but sets p_max and the model's friction loads):

- ``"intake"``: the cycle's mean over the intake-BDC window ``peg_angle_deg`` ± ``peg_window_deg``/2
  equals the intake pressure (Randolph 1990, SAE 900170; Brunt & Pond 1997, SAE 970036);
- ``"polytropic"``: on the compression window −100…−65 °CA, p + Δp = C·V^(−n) is fitted by linear least
  squares in (C, Δp) with the compression exponent n (Brunt & Pond 1997, SAE 970036, the "polytropic
  index" method; n = 1.3 ± 0.05 for diesel compression, Heywood 1988 §9.2);
- ``"none"``: the signal is already absolute;
- ``"auto"``: ``"intake"`` when the intake pressure is known, else ``"polytropic"`` when the geometry is
  given, else ``"none"``.

Single samples ≤ 0 (noise of an absolute signal during gas exchange) are accepted and counted; only the
pegged ensemble must be > 0 everywhere.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..channels import P_CYL
from ..errors import DataError, SpecError
from ..files import read_csv
from ..units import UNITS, split_unit, to_si
from .kinematics import Geometry, cylinder_volume
from .pressure import CYCLE_DEG

#: Fewest samples per cycle a measured trace may have (10 °CA resolution).
MIN_SAMPLES_PER_CYCLE = 72
LAYOUTS: tuple[str, ...] = ("auto", "long", "wide")
PEGGING: tuple[str, ...] = ("auto", "none", "intake", "polytropic")
#: Compression window of the polytropic pegging [°CA after firing TDC] (valves closed, before injection;
#: Brunt & Pond 1997, SAE 970036, use a window of this kind, well after IVC and before SOC).
POLYTROPIC_WINDOW_DEG: tuple[float, float] = (-100.0, -65.0)
#: Default compression exponent of the polytropic pegging (Heywood 1988 §9.2: n = 1.3 ± 0.05, diesel).
POLYTROPIC_EXPONENT = 1.32
TRACE_SUFFIXES: tuple[str, ...] = (".csv", ".txt", ".dat", ".parquet")
#: header spellings of units that are not our suffixes (indicating-system exports)
_UNIT_SPELLINGS = {"°ca": "degCA", "°kw": "degCA", "°": "deg", "deg": "deg", "degca": "degCA", "ca": "degCA",
                   "grad": "deg", "°crank": "degCA", "bar": "bar", "kpa": "kPa", "mpa": "MPa", "pa": "Pa",
                   "rad": "rad"}
_ANGLE_UNITS = ("degCA", "deg", "rad")
_PRESSURE_UNITS = P_CYL.units              # the cylinder-pressure channel of the vocabulary (`channels`)
_CYLINDER_COLUMN = re.compile(r"^p_cyl(\d+)$")
_SPACES = re.compile(r"\s+")
_BRACKET = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]+?)\s*[\])]\s*$")


@dataclass(frozen=True)
class Recording:
    """Recorded cycles of one file (SI pressures, angles in °CA as recorded).

    channels: channel number (1-based cylinder) → list of cycles ``(angle_deg, pressure_Pa)``;
    frame: ``"single"`` (one cylinder's trace, to be phase-shifted to the others by firing order),
    ``"engine"`` (one channel per cylinder, angles from cylinder 1's firing TDC) or ``"cylinder"`` (one
    channel per cylinder, angles from each cylinder's own firing TDC); layout: "long" or "wide".
    """

    channels: dict[int, list[tuple[np.ndarray, np.ndarray]]]
    frame: str
    layout: str
    source: str = ""
    info: dict = field(default_factory=dict)

    @property
    def n_cycles(self) -> int:
        return min(len(c) for c in self.channels.values())


# ------------------------------------------------------------------------------------------------ reading
def key_unit(token: str) -> str | None:
    token = token.strip()
    if token in UNITS:
        return token
    return _UNIT_SPELLINGS.get(token.lower())


def _normalise_name(name: str, unit_line: str | None) -> str:
    """``'p [bar]'`` / ``'p'`` + unit line ``'bar'`` / ``'p_bar'`` → ``'p_bar'``; unknown units unchanged."""
    name = name.strip().strip('"').strip("'")
    match = _BRACKET.match(name)
    if match and key_unit(match.group(2)):
        return f"{_SPACES.sub('_', match.group(1).strip()) or 'x'}_{key_unit(match.group(2))}"
    if unit_line is not None and key_unit(unit_line):
        return f"{_SPACES.sub('_', name) or 'x'}_{key_unit(unit_line)}"
    return _SPACES.sub("_", name)


def _is_number(token: str, decimal: str) -> bool:
    try:
        float(token.strip().replace(decimal, ".") if decimal != "." else token.strip())
    except ValueError:
        return False
    return True


def _split(line: str, sep: str | None) -> list[str]:
    return line.split(sep) if sep is not None else line.split()


def read_frame(path: str | Path, *, pressure_unit: str | None = None) -> pd.DataFrame:
    """A trace file → a frame with unit-suffixed column names (``crank_angle_degCA``, ``p_cyl_bar``, …).

    Text: the separator (``;``, ``,``, tab or whitespace) and a decimal comma (with ``;``) are detected from
    the first data line; a header line is optional, a second header line of units is read as units. A
    header-less file is named ``crank_angle_degCA`` and ``p_<i>_<pressure_unit>`` (``pressure_unit`` needed).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"pressure trace file {str(path)!r} not found")
    if path.suffix.lower() == ".parquet":
        try:
            frame = pd.read_parquet(path)
        except ImportError:
            raise DataError(f"{path}: reading parquet needs pyarrow (pip install .[parquet])") from None
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: cannot be read as parquet ({exc})") from None
        return frame.rename(columns=lambda c: _normalise_name(str(c), None))
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot be read as text ({exc})") from None
    content = [(i, line) for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if len(content) < 2:
        raise DataError(f"{path}: fewer than two non-comment lines; not a pressure trace")
    first = content[0][1]
    sep = ";" if ";" in first else "," if "," in first else "\t" if "\t" in first else None
    data_line = next((line for _, line in content if all(_is_number(t, ".") or _is_number(t, ",")
                                                        for t in _split(line, sep) if t.strip())), "")
    decimal = "," if sep == ";" and "," in data_line else "."
    header = [t for t in _split(first, sep)] if not all(_is_number(t, decimal) for t in _split(first, sep)
                                                        if t.strip()) else None
    skip = 0
    units = None
    if header is not None:
        skip = 1
        second = _split(content[1][1], sep)
        if not any(_is_number(t, decimal) for t in second if t.strip()):
            units, skip = second, 2
    body = [line for _, line in content[skip:]]
    rows = [[t.strip() for t in _split(line, sep)] for line in body]
    width = len(rows[0])
    ragged = next((k for k, r in enumerate(rows) if len(r) != width), None)
    if ragged is not None:
        raise DataError(f"{path}: data line {content[skip + ragged][0] + 1} has {len(rows[ragged])} fields; the "
                        f"first data line has {width}")
    if header is None:
        if pressure_unit not in _PRESSURE_UNITS:
            raise DataError(f"{path}: no header line; give the pressure unit (pressure_unit / --pressure-unit, "
                            f"one of {', '.join(_PRESSURE_UNITS)}); the first column is read as crank angle "
                            f"in degCA")
        names = ["crank_angle_degCA", *(f"p_{i}_{pressure_unit}" for i in range(1, width))]
    else:
        if len(header) != width or (units is not None and len(units) != width):
            raise DataError(f"{path}: the header has {len(header)} names but the data lines {width} fields")
        names = [_normalise_name(h, None if units is None else units[k]) for k, h in enumerate(header)]
    if len(set(names)) != len(names):
        raise DataError(f"{path}: duplicate column names {sorted({n for n in names if names.count(n) > 1})}")
    frame = pd.DataFrame(rows, columns=names)
    if decimal == ",":
        frame = frame.apply(lambda s: s.str.replace(",", ".", regex=False))
    return frame


def _numeric(frame: pd.DataFrame, name: str, where: str) -> np.ndarray:
    values = pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise DataError(f"{where}, column {name!r}: {bad.size} missing/non-numeric value(s), first at row "
                        f"{int(bad[0])} (0-based data row; {frame[name].iloc[int(bad[0])]!r})")
    return values


def _unit(name: str, allowed: tuple[str, ...], what: str, where: str, fallback: str | None = None) -> str:
    try:
        unit = split_unit(name)[1]
    except SpecError:
        unit = fallback
    if unit not in allowed:
        raise DataError(f"{where}, column {name!r} has no unit suffix; needs a {what} unit "
                        f"({', '.join(allowed)}) as a suffix ('{name}_{allowed[0]}'), "
                        f"in brackets ('{name} [{allowed[0]}]') or given as an option")
    return unit


def _angle_deg(frame: pd.DataFrame, name: str, where: str) -> np.ndarray:
    unit = _unit(name, _ANGLE_UNITS, "crank-angle", where)
    return np.degrees(to_si(_numeric(frame, name, where), unit))


def _split_cycles(angle_deg: np.ndarray, pressure: np.ndarray, where: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Continuous angles over consecutive cycles → whole cycles of 720 °CA (a partial cycle at the end is
    dropped)."""
    if angle_deg.size < MIN_SAMPLES_PER_CYCLE:
        raise DataError(f"{where}: {angle_deg.size} rows; need at least {MIN_SAMPLES_PER_CYCLE} samples per "
                        f"cycle (<= 10 degCA resolution)")
    step = np.diff(angle_deg)
    if np.any(step <= 0.0):
        row = int(np.flatnonzero(step <= 0.0)[0]) + 1
        raise DataError(f"{where}: crank angle must increase strictly; row {row} ({angle_deg[row]:g} deg) does "
                        f"not exceed row {row - 1} ({angle_deg[row - 1]:g} deg)")
    span = angle_deg[-1] - angle_deg[0] + float(np.median(step))
    cycles = math.floor(span / CYCLE_DEG + 1e-6)
    if cycles < 1:
        raise DataError(f"{where}: the angles span {span:g} degCA; need at least one cycle of {CYCLE_DEG:g} "
                        f"degCA")
    if angle_deg.size < cycles * MIN_SAMPLES_PER_CYCLE:
        raise DataError(f"{where}: {angle_deg.size} rows for {cycles} cycle(s); need at least "
                        f"{MIN_SAMPLES_PER_CYCLE} samples per cycle (<= 10 degCA resolution)")
    start = angle_deg[0]
    out = []
    for c in range(cycles):   # a loop over cycles (tens), never over crank angles
        sel = (angle_deg >= start + c * CYCLE_DEG - 1e-9) & (angle_deg < start + (c + 1) * CYCLE_DEG - 1e-9)
        out.append((angle_deg[sel], pressure[sel]))
    return out


def _long(frame: pd.DataFrame, where: str, pressure_unit: str | None) -> Recording:
    angle_name = next((c for c in frame.columns if str(c).startswith(("crank_angle_", "angle_"))), frame.columns[0])
    angle = _angle_deg(frame, angle_name, where)
    per_cyl = {}
    for column in frame.columns:
        stem = _stem(str(column))
        match = _CYLINDER_COLUMN.match(stem)
        if match:
            per_cyl[int(match.group(1))] = column
    single = [c for c in frame.columns if _stem(str(c)) == "p_cyl"]
    if bool(per_cyl) == bool(single):
        raise DataError(f"{where}: a long trace needs one 'p_cyl_<unit>' column or columns 'p_cyl1_<unit>', "
                        f"'p_cyl2_<unit>', ...; found {list(frame.columns)}")
    if "cycle" in frame.columns:   # cycles laid end to end: angle + 720·(rank of the cycle − 1)
        cycle = _numeric(frame, "cycle", where)
        group = _numeric(frame, "cylinder", where) if "cylinder" in frame.columns else np.zeros_like(cycle)
        rank = pd.DataFrame({"g": group, "k": cycle}).groupby("g")["k"].rank(method="dense").to_numpy()
        angle = angle + CYCLE_DEG * (rank - 1.0)
    columns = per_cyl or {1: single[0]}
    channels: dict[int, list] = {}
    if "cylinder" in frame.columns:
        if per_cyl:
            raise DataError(f"{where}: a 'cylinder' column goes with one 'p_cyl_<unit>' column, not with "
                            f"{list(per_cyl.values())}")
        cylinder = _numeric(frame, "cylinder", where)
        if np.any(cylinder != np.round(cylinder)) or np.any(cylinder < 1):
            raise DataError(f"{where}, column 'cylinder': must hold integer cylinder numbers 1..z")
        p = _pressure(frame, single[0], where, pressure_unit)
        for k in np.unique(cylinder).astype(int):
            sel = cylinder == k
            channels[int(k)] = _split_cycles(angle[sel], p[sel], f"{where}, cylinder {k}")
        frame_kind = "cylinder"
    else:
        for k, column in sorted(columns.items()):
            channels[k] = _split_cycles(angle, _pressure(frame, column, where, pressure_unit), where)
        frame_kind = "engine" if per_cyl else "single"
    return Recording(channels, frame_kind, "long")


def _stem(name: str) -> str:
    try:
        return split_unit(name)[0]
    except SpecError:
        return name


def _pressure(frame: pd.DataFrame, name: str, where: str, fallback: str | None) -> np.ndarray:
    return to_si(_numeric(frame, name, where), _unit(name, _PRESSURE_UNITS, "pressure", where, fallback))


def _wide(frame: pd.DataFrame, where: str, pressure_unit: str | None) -> Recording:
    names = list(frame.columns)
    if len(names) < 2:
        raise DataError(f"{where}: a wide trace needs a crank-angle column and at least one pressure column")
    angle = _angle_deg(frame, names[0], where)
    step = np.diff(angle)
    if angle.size < MIN_SAMPLES_PER_CYCLE or np.any(step <= 0.0):
        raise DataError(f"{where}: the first column ({names[0]!r}) must be the crank angle of one cycle, strictly "
                        f"increasing, with at least {MIN_SAMPLES_PER_CYCLE} samples")
    span = angle[-1] - angle[0] + float(np.median(step))
    if abs(span - CYCLE_DEG) > 1.5 * float(np.max(step)):
        raise DataError(f"{where}: the crank angle of a wide trace must span one cycle of {CYCLE_DEG:g} degCA; it "
                        f"spans {span:g} degCA (a long trace has one pressure column; use layout='long')")
    cycles = [(angle, _pressure(frame, n, where, pressure_unit)) for n in names[1:]]
    return Recording({1: cycles}, "single", "wide")


def recording_from_frame(frame: pd.DataFrame, *, layout: str = "auto", pressure_unit: str | None = None,
                         source: str = "frame") -> Recording:
    """A frame of one trace file (unit-suffixed names, see `read_frame`) → `Recording` of its cycles."""
    if layout not in LAYOUTS:
        raise DataError(f"layout = {layout!r}: must be one of {list(LAYOUTS)}")
    if frame.empty:
        raise DataError(f"{source}: the trace has no rows")
    stems = {_stem(str(c)) for c in frame.columns}
    if layout == "auto":
        longish = "p_cyl" in stems or "cycle" in stems or any(_CYLINDER_COLUMN.match(s) for s in stems)
        layout = "long" if longish or frame.shape[1] == 2 else "wide"
    rec = _long(frame, source, pressure_unit) if layout == "long" else _wide(frame, source, pressure_unit)
    return Recording(rec.channels, rec.frame, rec.layout, source)


def read_recording(path: str | Path, *, layout: str = "auto", pressure_unit: str | None = None) -> Recording:
    """Read a trace file (.csv, .txt, .dat, .parquet; any layout of the module docstring) → `Recording`."""
    path = Path(path)
    if path.suffix.lower() not in TRACE_SUFFIXES:
        raise DataError(f"{path}: unknown trace file type {path.suffix!r}; use one of {', '.join(TRACE_SUFFIXES)}")
    return recording_from_frame(read_frame(path, pressure_unit=pressure_unit), layout=layout,
                                pressure_unit=pressure_unit, source=str(path))


# ------------------------------------------------------------------------------------------------ ensemble
@dataclass(frozen=True)
class Pegging:
    """How each cycle is pegged (module docstring): method, intake pressure [Pa], window, exponent."""

    method: str = "auto"
    intake_pressure: float | None = None
    angle_deg: float = 540.0
    window_deg: float = 10.0
    exponent: float = POLYTROPIC_EXPONENT

    def __post_init__(self):
        if self.method not in PEGGING:
            raise DataError(f"pegging = {self.method!r}: must be one of {list(PEGGING)}")
        if self.intake_pressure is not None and not (math.isfinite(self.intake_pressure)
                                                     and self.intake_pressure > 0.0):
            raise DataError(f"peg_pressure = {self.intake_pressure!r}: must be an absolute pressure > 0 Pa or None")
        if self.method == "intake" and self.intake_pressure is None:
            raise DataError("pegging 'intake' needs the intake pressure (a p_boost_<unit> column in the points or "
                            "peg_pressure)")
        if not (math.isfinite(self.exponent) and 1.0 < self.exponent < 1.7):
            raise DataError(f"polytropic peg exponent = {self.exponent!r}: must be in (1, 1.7)")

    def resolved(self, geometry: Geometry | None) -> str:
        """The method actually used (``auto`` resolved)."""
        if self.method != "auto":
            if self.method == "polytropic" and geometry is None:
                raise DataError("pegging 'polytropic' needs the engine geometry")
            return self.method
        if self.intake_pressure is not None:
            return "intake"
        return "polytropic" if geometry is not None else "none"


def _grid_deg(n_samples: int) -> np.ndarray:
    return np.arange(n_samples) * CYCLE_DEG / n_samples


def _peg(stack: np.ndarray, method: str, peg: Pegging, geometry: Geometry | None) -> np.ndarray:
    """Per-cycle additive corrections Δp [Pa] (cycles,) of traces ``stack`` (cycles, n) on the α grid."""
    cycles, n = stack.shape
    alpha_deg = _grid_deg(n)
    if method == "none":
        return np.zeros(cycles)
    if method == "intake":
        dist = np.abs(np.mod(alpha_deg - peg.angle_deg + 360.0, CYCLE_DEG) - 360.0)
        window = dist <= max(0.5 * peg.window_deg, 0.5 * CYCLE_DEG / n) + 1e-9
        return peg.intake_pressure - stack[:, window].mean(axis=1)
    phi = np.mod(alpha_deg + 360.0, CYCLE_DEG) - 360.0
    window = (phi >= POLYTROPIC_WINDOW_DEG[0]) & (phi <= POLYTROPIC_WINDOW_DEG[1])
    if window.sum() < 3:
        raise DataError(f"polytropic pegging: fewer than 3 grid samples in {POLYTROPIC_WINDOW_DEG} degCA; use "
                        f"more samples per cycle")
    v = np.asarray(cylinder_volume(geometry, np.radians(alpha_deg[window])), dtype=float)
    design = np.column_stack([v ** (-peg.exponent), -np.ones_like(v)])   # p = C V^-n − Δp
    coef, *_ = np.linalg.lstsq(design, stack[:, window].T, rcond=None)
    return coef[1]


@dataclass(frozen=True)
class Ensemble:
    """Ensemble-averaged own-frame traces and what was done to get them.

    traces (n, channels) [Pa] on α_k = k·720/n °CA from each channel's own firing TDC; channels: their
    numbers; cycles: cycles averaged per channel; pegging: method used; peg_correction (channels, cycles)
    [Pa]; imep_cycles (channels, cycles) [Pa] net IMEP of each cycle at its recorded resolution
    (`recorded_imep`; NaN without geometry);
    nonpositive_samples: samples ≤ 0 Pa as recorded (before pegging); tdc_offset_deg as applied.
    """

    traces: np.ndarray
    channels: tuple[int, ...]
    cycles: int
    pegging: str
    peg_correction: np.ndarray
    imep_cycles: np.ndarray
    nonpositive_samples: int
    tdc_offset_deg: float

    @property
    def cov_imep(self) -> np.ndarray:
        """Coefficient of variation std/mean of the net IMEP over the cycles, per channel [-]
        (Heywood 1988 §9.4; NaN for one cycle)."""
        if self.cycles < 2:
            return np.full(len(self.channels), np.nan)
        return np.std(self.imep_cycles, axis=1, ddof=1) / np.abs(np.mean(self.imep_cycles, axis=1))


def recorded_imep(geometry: Geometry, angle_deg: np.ndarray, p: np.ndarray) -> float:
    """Net IMEP ∮ p dV / V_s [Pa] of one cycle at its recorded samples: the trapezoid rule, closed over the
    cycle (last sample → first + 720 °CA); ``angle_deg`` are true angles (after the TDC correction)."""
    v = np.asarray(cylinder_volume(geometry, np.radians(angle_deg)), dtype=float)
    dv = np.diff(np.append(v, v[0]))
    return float(np.sum(0.5 * (p + np.roll(p, -1)) * dv) / geometry.swept_volume)


def ensemble(recording: Recording, n_samples: int, *, tdc_offset_deg: float = 0.0, pegging: Pegging | None = None,
             geometry: Geometry | None = None, firing_deg: dict[int, float] | None = None) -> Ensemble:
    """TDC-correct, resample, peg and average every cycle of ``recording`` → `Ensemble` (own frames).

    ``firing_deg``: firing angle [°CA after cylinder 1] of each cylinder, needed when the recording's angles
    are from cylinder 1's TDC (frame "engine"): each channel is moved to its own frame by it. With
    ``geometry`` the per-cycle net IMEP (`recorded_imep`) gives the COV.
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 8:
        raise DataError(f"n_samples = {n_samples!r}: must be an integer >= 8")
    if not math.isfinite(tdc_offset_deg):
        raise DataError(f"tdc_offset_deg = {tdc_offset_deg!r}: must be a finite angle [degCA] (any value, mod 720)")
    peg = pegging or Pegging("none")
    method = peg.resolved(geometry)
    alpha_deg = _grid_deg(n_samples)
    shifts = (firing_deg or {}) if recording.frame == "engine" else {}
    if recording.frame == "engine" and not set(recording.channels) <= set(shifts):
        raise DataError(f"{recording.source}: channels {list(recording.channels)} share cylinder 1's angle; give "
                        f"the firing angle of each (firing_deg)")
    cycles = recording.n_cycles
    traces, corrections, imeps, nonpositive = [], [], [], 0
    for k, cyc in recording.channels.items():
        offset = tdc_offset_deg + shifts.get(k, 0.0)
        stack = np.vstack([np.interp(alpha_deg, a - offset, p, period=CYCLE_DEG) for a, p in cyc[:cycles]])
        delta = _peg(stack, method, peg, geometry)
        nonpositive += sum(int(np.count_nonzero(p <= 0.0)) for _, p in cyc[:cycles])
        stack = stack + delta[:, None]
        traces.append(stack.mean(axis=0))
        corrections.append(delta)
        imeps.append([recorded_imep(geometry, a - offset, p) for a, p in cyc[:cycles]] if geometry is not None
                     else np.full(cycles, np.nan))
    trace = np.column_stack(traces)
    bad = np.argwhere(~(trace > 0.0))
    if bad.size:
        i, c = bad[0]
        channel = list(recording.channels)[int(c)]
        raise DataError(f"{recording.source}, channel {channel}: the pegged ensemble has a non-positive pressure "
                        f"({trace[i, c]:.6g} Pa at {alpha_deg[i]:g} degCA after TDC, pegging {method!r}); give "
                        f"the intake pressure to peg a relative signal, and check the pressure unit")
    return Ensemble(trace, tuple(recording.channels), cycles, method, np.array(corrections),
                    np.array(imeps), nonpositive, float(tdc_offset_deg))


def trace_from_frame(df: pd.DataFrame, *, angle_column: str = "crank_angle_degCA",
                     pressure_column: str = "p_cyl_bar", n_samples: int = 720, tdc_offset_deg: float = 0.0,
                     peg_pressure: float | None = None, peg_angle_deg: float = 540.0,
                     peg_window_deg: float = 10.0) -> tuple[np.ndarray, dict]:
    """Ensemble-averaged, pegged, TDC-corrected trace [Pa] on α_k = k·4π/n from a long frame of one cylinder.

    Columns carry their unit as a suffix; the angle runs on over consecutive cycles. ``tdc_offset_deg``: the
    recorded angle of the true firing TDC. ``peg_pressure`` [Pa]: intake pegging at ``peg_angle_deg`` ±
    ``peg_window_deg``/2 (None: absolute signal). Returns (trace, metadata). [T18 §3] pegs and locates TDC by
    the methods of its refs. [26–28] (Payri et al.); here the values are given.
    """
    for name in (angle_column, pressure_column):
        if name not in df.columns:
            raise DataError(f"column {name!r} not found; columns are {list(df.columns)}")
    where = f"column {pressure_column!r}"
    angle = _angle_deg(df, angle_column, f"column {angle_column!r}")
    p = _pressure(df, pressure_column, where, None)
    rec = Recording({1: _split_cycles(angle, p, f"column {angle_column!r}")}, "single", "long", where)
    peg = Pegging("none" if peg_pressure is None else "intake", peg_pressure, peg_angle_deg, peg_window_deg)
    ens = ensemble(rec, n_samples, tdc_offset_deg=tdc_offset_deg, pegging=peg)
    corr = ens.peg_correction[0]
    meta = {"cycles_used": ens.cycles, "samples_in": int(angle.size), "n_samples": n_samples,
            "tdc_offset_deg": tdc_offset_deg, "peg_pressure_Pa": peg_pressure, "peg_angle_deg": peg_angle_deg,
            "pegging": ens.pegging, "peg_correction_Pa": corr.tolist() if peg_pressure is not None else [],
            "mean_peg_correction_Pa": float(np.mean(corr)), "nonpositive_samples": ens.nonpositive_samples,
            "pressure_unit": split_unit(pressure_column)[1]}
    return ens.traces[:, 0], meta


def load_trace_csv(path: str | Path, **kwargs) -> tuple[np.ndarray, dict]:
    """Read a long CSV of crank angle and cylinder pressure; process it with `trace_from_frame` (same keywords)."""
    trace, meta = trace_from_frame(read_csv(path, "pressure trace"), **kwargs)
    meta["source"] = str(path)
    return trace, meta
