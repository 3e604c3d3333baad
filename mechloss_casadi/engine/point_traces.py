"""Measured cylinder pressure for a points table: one trace file per point, matched by ``point_id``.

A directory holds ``<point_id>.csv`` (or ``.txt``, ``.dat``, ``.parquet``) in any layout of
`engine.measured`. Each file is read, TDC-corrected, pegged cycle by cycle, averaged and checked
(`engine.trace_checks`); a file with one cylinder's trace gives every cylinder that trace, delayed by its
firing angle; a file with one column per cylinder gives each its own. Points without a file get the synthetic
trace (`engine.traces`) only with ``synthetic_missing``; otherwise a `DataError` names them.

TDC (``tdc_recorded_deg``, the recorded angle of the true firing TDC; α = recorded − it): the points column
``tdc_recorded_deg`` where given, else the ``tdc_recorded_deg`` option (from a motoring trace by
`engine.tdc`), else 0 (the recorded zero is taken as TDC, stated in the table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..cycle import CycleGrid
from ..errors import DataError
from .measured import LAYOUTS, TRACE_SUFFIXES, Pegging, ensemble, read_recording
from .pressure import gross_imep, imep
from .spec import EngineSpec
from .trace_checks import check_trace
from .traces import synthetic_traces


@dataclass(frozen=True)
class TraceOptions:
    """How `point_traces` reads a trace directory.

    directory: the folder of ``<point_id>.<suffix>`` files; layout: "auto", "long" or "wide";
    pressure_unit: for header-less files; pegging: `engine.measured.PEGGING` method (the intake pressure is
    the points column ``p_boost`` where given); tdc_recorded_deg: recorded angle of true TDC for points
    without a ``tdc_recorded_deg`` column, with ``tdc_source`` saying where it came from;
    synthetic_missing: points without a file get synthetic traces instead of an error.
    """

    directory: Path
    layout: str = "auto"
    pressure_unit: str | None = None
    pegging: str = "auto"
    tdc_recorded_deg: float | None = None
    tdc_source: str = "option"
    synthetic_missing: bool = False

    def __post_init__(self):
        if self.layout not in LAYOUTS:
            raise DataError(f"trace layout = {self.layout!r}: must be one of {list(LAYOUTS)}")
        if self.tdc_recorded_deg is not None and not math.isfinite(self.tdc_recorded_deg):
            raise DataError(f"tdc_recorded_deg = {self.tdc_recorded_deg!r}: must be a finite angle [degCA]")


def trace_files(directory: Path) -> dict[str, Path]:
    """``{point_id: file}`` of a trace directory; two files for one point are an error."""
    if not directory.is_dir():
        raise DataError(f"trace directory {str(directory)!r} not found")
    files: dict[str, Path] = {}
    for path in sorted(directory.iterdir()):
        if path.suffix.lower() not in TRACE_SUFFIXES or not path.is_file():
            continue
        if path.stem in files:
            raise DataError(f"{directory}: two trace files for point {path.stem!r}: {files[path.stem].name} and "
                            f"{path.name}")
        files[path.stem] = path
    return files


def _tdc(points: pd.DataFrame, i: int, options: TraceOptions) -> tuple[float, str]:
    if "tdc_recorded" in points:
        return math.degrees(float(points["tdc_recorded"].iloc[i])), "points column tdc_recorded_deg"
    if options.tdc_recorded_deg is not None:
        return options.tdc_recorded_deg, options.tdc_source
    return 0.0, "none: recorded zero taken as TDC"


def point_traces(spec: EngineSpec, grid: CycleGrid, points: pd.DataFrame, options: TraceOptions
                 ) -> tuple[np.ndarray, pd.DataFrame]:
    """Engine-frame p_cyl (points, n, z) [Pa] of an SI points table and a table of what was done per point.

    Table columns: point_id, trace, cylinders, layout, cycles, p_max_bar, angle_pmax_degCA (own frame),
    imep_net_bar (mean over cylinders and cycles at the recorded resolution, `measured.recorded_imep`),
    imep_gross_bar (of the resampled trace, mean over cylinders), cov_imep_pct, pegging, peg_correction_bar (mean),
    samples_le_0, tdc_recorded_deg, tdc_source, warnings.
    """
    geom = spec.geometry
    if geom.strokes != 4 or grid.strokes != 4:
        raise DataError("measured traces are read for 4-stroke engines (720 degCA cycles)")
    files = trace_files(Path(options.directory))
    ids = points["point_id"].astype(str).tolist()
    missing = [pid for pid in ids if pid not in files]
    if missing and not options.synthetic_missing:
        raise DataError(f"{options.directory}: no trace file for point(s) {missing} (expected <point_id> with "
                        f"suffix {', '.join(TRACE_SUFFIXES)}); give them files or allow synthetic traces "
                        f"(--synthetic-missing)")
    firing = geom.firing_angles
    firing_deg = {k + 1: math.degrees(a) for k, a in enumerate(firing)}
    order = "-".join(map(str, geom.firing_order))
    p_cyl = np.empty((len(points), grid.n_samples, geom.cylinders))
    synthetic = synthetic_traces(spec, grid, points.iloc[[ids.index(m) for m in missing]]) if missing else None
    rows = []
    for i, pid in enumerate(ids):   # a loop over points (files), never over crank angles
        if pid in missing:
            p_cyl[i] = synthetic["p_cyl"][missing.index(pid)]
            own = grid.own_frame(p_cyl[i], firing)
            rows.append({"point_id": pid, "trace": "synthetic (engine.pressure generator)",
                         "cylinders": f"synthetic, phase-shifted by firing order {order}", "layout": "-",
                         "cycles": 1, **_summary(own, geom, float(np.mean(imep(geom, grid.alpha, own)))),
                         "cov_imep_pct": math.nan, "pegging": "-", "peg_correction_bar": 0.0, "samples_le_0": 0,
                         "tdc_recorded_deg": math.nan, "tdc_source": "-", "warnings": ""})
            continue
        intake = float(points["p_boost"].iloc[i]) if "p_boost" in points else None
        tdc, source = _tdc(points, i, options)
        rec = read_recording(files[pid], layout=options.layout, pressure_unit=options.pressure_unit)
        peg = Pegging(options.pegging, intake, exponent=spec.combustion.n_compression)
        ens = ensemble(rec, grid.n_samples, tdc_offset_deg=tdc, pegging=peg, geometry=geom, firing_deg=firing_deg)
        if rec.frame == "single":
            own = np.repeat(ens.traces, geom.cylinders, axis=1)
            cylinders = f"one trace, phase-shifted to cylinders 1-{geom.cylinders} by firing order {order}"
            names = [f"point {pid}"]
        else:
            if sorted(ens.channels) != list(range(1, geom.cylinders + 1)):
                raise DataError(f"{files[pid]}: cylinders {sorted(ens.channels)}; the engine has cylinders "
                                f"1-{geom.cylinders} (give all of them, or one cylinder's trace as p_cyl_<unit>)")
            own = ens.traces[:, np.argsort(ens.channels)]
            cylinders = f"per cylinder ({geom.cylinders} channels)"
            names = [f"point {pid}, cylinder {k + 1}" for k in range(geom.cylinders)]
        p_cyl[i] = grid.own_frame(own, firing, inverse=True)
        notes = [w for k, name in enumerate(names) for w in check_trace(geom, own[:, k], name, intake)]
        rows.append({"point_id": pid, "trace": files[pid].name, "cylinders": cylinders, "layout": rec.layout,
                     "cycles": ens.cycles, **_summary(own, geom, float(np.mean(ens.imep_cycles))),
                     "cov_imep_pct": 100.0 * float(np.mean(ens.cov_imep)), "pegging": ens.pegging,
                     "peg_correction_bar": float(np.mean(ens.peg_correction)) / 1e5,
                     "samples_le_0": ens.nonpositive_samples, "tdc_recorded_deg": tdc, "tdc_source": source,
                     "warnings": "; ".join(notes)})
    return p_cyl, pd.DataFrame(rows)


def _summary(own: np.ndarray, geom, net: float) -> dict:
    """Peak pressure [bar] and its angle [°CA after the cylinder's TDC], net and gross IMEP [bar]."""
    n = own.shape[0]
    k, _ = np.unravel_index(int(np.argmax(own)), own.shape)
    alpha = np.arange(n) * 4.0 * math.pi / n
    return {"p_max_bar": float(own.max()) / 1e5, "angle_pmax_degCA": float(np.mod(k * 720.0 / n + 360.0, 720.0)
                                                                           - 360.0),
            "imep_net_bar": net / 1e5, "imep_gross_bar": float(np.mean(gross_imep(geom, alpha, own))) / 1e5}
