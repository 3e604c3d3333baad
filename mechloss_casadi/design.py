"""Experiment design: the D-optimal choice of bench points for calibrating a free set of keys.

For a free set θ (Eq-65 factors and/or freeable engine parameters, `identification.free_set`) and a
candidate point i, the scaled sensitivity rows J_i = diag(1/σ_i)·∂y_i/∂θ·diag(s) (y_i: the channels
measured there, σ_i their 1-sigma, s the scale of `FreeSet.scale`, as the fit's variables x = θ/s) give the
point's Fisher information F_i = J_iᵀJ_i; a design S has F_S = Σ_{i∈S} F_i, and with known σ the
linearised covariance of the fitted θ is diag(s)·F_S⁻¹·diag(s) (Bates & Watts 1988 §2.3). A D-optimal
design maximises log det F_S, i.e. minimises the volume of the confidence ellipsoid (Atkinson, Donev &
Tobias 2007, "Optimum Experimental Designs, with SAS", ch. 11).

The derivatives are exact (reverse AD through ``cycle_losses``, `EngineLossModel(spec, free=...)`). The
1-sigma of each channel is what a bench would report at the point: for ``N_total`` = N_i,net − N_e the
instrument accuracies of [T18] Table 2 propagated by `bench.BenchData.experimental_loss_sigma` (speed,
torque, cylinder pressure; the torque of the point from the model, M_e = (N_i,net − N_fr − N_a)/ω
[T18 Eq. 1]); for a component channel the relative 1-sigma of a strip-down test
(`virtual_bench.Noise.component_relative`, at least 1 mW), the same the virtual bench writes.

`d_optimal` picks N distinct candidates: greedy (each step adds the candidate that raises log det most),
then Fedorov's exchange (Fedorov 1972, "Theory of Optimal Experiments", §3.1): the best single swap of a
chosen and an unchosen candidate, until no swap raises log det. Ties go to the earlier candidate, so the
design is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .bench import BenchData, experimental, parse_uncertainty
from .engine.factors import FACTOR_NAMES
from .engine.spec import EngineSpec
from .errors import DataError
from .identification import FreeSet, free_set
from .model import COMPONENTS, EngineLossModel, ModelOptions, active_components
from .sensitivity import point_jacobians
from .virtual_bench import Noise

#: which channels the bench will measure: the total loss, or each component's power (strip-down)
CHANNEL_SETS: tuple[str, ...] = ("total", "components")
#: relative improvement of log det below which a swap does not count (ends the exchange; keeps ties stable)
IMPROVEMENT_TOL = 1e-10


@dataclass(frozen=True)
class PointInformation:
    """Scaled sensitivity rows of each candidate: ``rows`` (points, channels, keys) = ∂y/∂θ·s/σ, with the
    free set ``free``, its scales ``scale`` [SI] and the channel names."""

    free: FreeSet
    scale: np.ndarray
    channels: tuple[str, ...]
    rows: np.ndarray

    def fisher(self, chosen: Sequence[int]) -> np.ndarray:
        """Scaled Fisher information Σ_{i∈chosen} J_iᵀJ_i (keys × keys); a point may appear twice (repeats)."""
        j = self.rows[list(chosen)].reshape(-1, self.rows.shape[2])
        return j.T @ j

    def sigma(self, chosen: Sequence[int]) -> np.ndarray:
        """Predicted 1-sigma [SI] of each key fitted on the points ``chosen`` (known channel σ)."""
        return self.scale * np.sqrt(np.diag(np.linalg.inv(self.fisher(chosen))))


def point_information(spec: EngineSpec, free: Sequence[str], points: pd.DataFrame, *, channels: str = "total",
                      traces: Mapping[str, np.ndarray] | None = None, n_samples: int = 180,
                      uncertainty: Mapping[str, float] | None = None) -> PointInformation:
    """`PointInformation` of the SI ``points`` (`points.points_from_frame`) for the keys ``free``, on
    synthetic traces unless ``traces`` are given. ``uncertainty``: the bench's ``[uncertainty]`` table
    (1-sigma, default [T18] Table 2, `bench.parse_uncertainty`)."""
    fs = free_set(spec, free)
    model = EngineLossModel(spec, ModelOptions(n_samples=n_samples), free=fs.physical_keys)
    return _information(model, fs, points, channels, traces, uncertainty)


def _information(model: EngineLossModel, fs: FreeSet, points: pd.DataFrame, channels: str,
                 traces: Mapping[str, np.ndarray] | None, uncertainty: Mapping[str, float] | None) -> PointInformation:
    """`point_information` on a model already built for ``fs``."""
    if channels not in CHANNEL_SETS:
        raise DataError(f"channels = {channels!r}: must be one of {list(CHANNEL_SETS)}")
    points = points.reset_index(drop=True)
    m = len(points)
    args, full = model.arguments(points, None if traces is None else dict(traces))
    output = "N_total" if channels == "total" else "power"
    res = point_jacobians(model, args, m, [output], ("factors", "params") if fs.physical else ("factors",))
    rows = 1 if channels == "total" else len(COMPONENTS)
    # ∂(output)/∂θ (points, rows, keys): the free factors' columns, then the free parameters'
    parts = [res[f"jac_{output}_factors"].reshape(rows, m, len(FACTOR_NAMES))[:, :, list(fs.factor_index)]]
    if fs.physical:
        parts.append(res[f"jac_{output}_params"].reshape(rows, m, len(fs.physical)))
    d = np.moveaxis(np.concatenate(parts, axis=2), 1, 0)
    if channels == "total":
        omega = points["speed"].to_numpy(float)
        indicated = experimental.indicated_power(model.spec.geometry, model.grid, full["p_cyl"], omega)
        torque = (indicated - res["N_total"].reshape(m)) / omega                # [T18 Eq. 1]
        bench = BenchData(points.drop(columns=["coolant_flow"]).fillna({"T_coolant": 0.0, "p_rail": 0.0})
                          .assign(torque=torque), full["p_cyl"], model.spec.geometry, model.grid,
                          parse_uncertainty(uncertainty))
        sigma = bench.experimental_loss_sigma()[:, None]
        names: tuple[str, ...] = ("N_total",)
    else:
        present = [i for i, c in enumerate(COMPONENTS) if c in active_components(model.spec)]
        sigma = Noise().component_sigma(res["power"].reshape(len(COMPONENTS), m).T[:, present])
        d = d[:, present, :]
        names = tuple(COMPONENTS[i] for i in present)
    scale = fs.scale()
    rows_scaled = d * scale[None, None, :] / sigma[:, :, None]
    if not np.all(np.isfinite(rows_scaled)):
        raise DataError("experiment design: non-finite sensitivities at points "
                        f"{list(points['point_id'][~np.isfinite(rows_scaled).all(axis=(1, 2))])}")
    return PointInformation(fs, scale, names, rows_scaled)


def log_det(fisher: np.ndarray) -> float:
    """log det of a Fisher matrix; −inf when it is singular."""
    sign, value = np.linalg.slogdet(fisher)
    return float(value) if sign > 0 else -np.inf


def d_optimal(info: np.ndarray, n: int) -> list[int]:
    """Indices (in candidate order) of ``n`` distinct candidates maximising log det Σ F_i; ``info``
    (candidates, k, k) the per-point Fisher matrices. Greedy start, then Fedorov exchange (module doc)."""
    c, k = info.shape[0], info.shape[1]
    if n < k:
        raise DataError(f"design of {n} point(s) for {k} free keys: the Fisher matrix of fewer points than keys is "
                        f"singular (log det = −inf); choose --n >= {k}")
    if n > c:
        raise DataError(f"design of {n} points from {c} candidates: give at least {n} candidate points")
    # the greedy start passes through rank-deficient sets: a ridge far below any point's information
    ridge = 1e-9 * max(float(np.trace(info.sum(axis=0))) / (k * c), 1e-300) * np.eye(k)

    def objective(chosen) -> float:
        return log_det(info[list(chosen)].sum(axis=0) + ridge)

    chosen: list[int] = []
    for _ in range(n):
        scores = [objective([*chosen, j]) if j not in chosen else -np.inf for j in range(c)]
        chosen.append(int(np.argmax(scores)))                 # argmax: the first of equal scores
    current = objective(chosen)
    while True:
        best, swap = current, None
        for pos in range(n):
            for j in range(c):
                if j in chosen:
                    continue
                trial = objective([*chosen[:pos], j, *chosen[pos + 1:]])
                if trial > best + IMPROVEMENT_TOL * (1.0 + abs(best)):
                    best, swap = trial, (pos, j)
        if swap is None:
            return sorted(chosen)
        chosen[swap[0]] = swap[1]
        current = best


@dataclass(frozen=True)
class Design:
    """A D-optimal design and its comparison with a reference design (both on the same free set)."""

    chosen: list[int]
    candidates: PointInformation
    reference: PointInformation
    candidate_ids: list[str]

    @property
    def log_det(self) -> float:
        return log_det(self.candidates.fisher(self.chosen))

    @property
    def reference_log_det(self) -> float:
        return log_det(self.reference.fisher(range(len(self.reference.rows))))

    def table(self) -> pd.DataFrame:
        """Per key: value, predicted 1-sigma and 95 % half-width (known σ: normal quantile) of the design and
        of the reference, in the key's TOML unit, and the ratio of the half-widths."""
        fs = self.candidates.free
        z = float(stats.norm.ppf(0.975))
        s_d = self.candidates.sigma(self.chosen) / fs.si_per_key
        s_r = self.reference.sigma(range(len(self.reference.rows))) / fs.si_per_key
        return pd.DataFrame({"key": fs.keys, "value": fs.theta0 / fs.si_per_key, "sigma_design": s_d,
                             "half95_design": z * s_d, "sigma_reference": s_r, "half95_reference": z * s_r,
                             "ratio": s_d / s_r})


def design_experiment(spec: EngineSpec, free: Sequence[str], candidates: pd.DataFrame, n: int, *,
                      channels: str = "total", reference: pd.DataFrame | None = None, n_samples: int = 180,
                      uncertainty: Mapping[str, float] | None = None) -> Design:
    """D-optimal ``n`` of the SI ``candidates`` for calibrating ``free`` on ``channels``; compared with the
    ``reference`` points (default: the engine map of [T18 Table 3], `points.reference_map`)."""
    from .points import reference_map

    fs = free_set(spec, free)
    model = EngineLossModel(spec, ModelOptions(n_samples=n_samples), free=fs.physical_keys)
    cand = _information(model, fs, candidates, channels, None, uncertainty)
    info = np.einsum("icj,ick->ijk", cand.rows, cand.rows)
    chosen = d_optimal(info, n)
    ref_points = reference_map(spec) if reference is None else reference
    ref = _information(model, fs, ref_points, channels, None, uncertainty)
    if log_det(ref.fisher(range(len(ref.rows)))) == -np.inf:
        raise DataError(f"reference design of {len(ref.rows)} points cannot determine {list(cand.free.keys)} "
                        "(singular Fisher matrix); give a larger reference")
    return Design(chosen, cand, ref, candidates["point_id"].astype(str).tolist())


def run_design(spec: EngineSpec, free: Sequence[str], candidates_csv: Path, n: int, out: Path, *,
               channels: str = "total", reference_csv: Path | None = None, n_samples: int = 180,
               progress: Callable[[str], None] = lambda _m: None, force: bool = False) -> str:
    """`mechloss design-experiment`: ``out`` with ``design_points.csv`` (the chosen rows of the candidates
    file, as written there), ``design.csv`` (per key) and ``report.md``; returns the report."""
    from .files import read_csv
    from .points import points_from_frame
    from .report import check_target, markdown_table, results_folder, write_csv

    raw = read_csv(candidates_csv, "candidates CSV")
    candidates = points_from_frame(raw, spec)
    reference = None if reference_csv is None else points_from_frame(read_csv(reference_csv, "reference CSV"), spec)
    progress(f"exact sensitivities of {list(free)} at {len(candidates)} candidate points ({channels})")
    design = design_experiment(spec, free, candidates, n, channels=channels, reference=reference,
                               n_samples=n_samples)
    ref_name = f"{reference_csv.name} ({len(design.reference.rows)} points)" if reference_csv else \
        f"the engine map of [T18 Table 3] ({len(design.reference.rows)} points)"
    ids = [design.candidate_ids[i] for i in design.chosen]
    report = "\n\n".join([
        f"# D-optimal experiment: {spec.name}, {n} of {len(candidates)} candidates",
        f"Free keys: {', '.join(design.candidates.free.keys)}; channels: {', '.join(design.candidates.channels)} "
        "(1-sigma: [T18] Table 2 instruments for the total loss, strip-down accuracy for components).",
        f"Chosen points: {', '.join(ids)}",
        f"log det of the scaled Fisher matrix: design {design.log_det:.6g}, reference {design.reference_log_det:.6g} "
        f"({ref_name}).",
        "Predicted 1-sigma and 95 % half-width (linearised, known instrument σ) in the key's TOML unit; ratio = "
        "design / reference:",
        markdown_table(design.table(), ".4g", index=False),
    ])
    check_target(out, force)
    with results_folder(out, force) as folder:
        write_csv(raw.iloc[design.chosen], folder / "design_points.csv")
        write_csv(design.table(), folder / "design.csv")
        (folder / "report.md").write_text(report + "\n", encoding="utf-8")
    return report
