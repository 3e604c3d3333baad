"""Design sensitivities: exact derivatives of the losses w.r.t. engine parameters by reverse AD.

`sensitivity(model, points)` differentiates ``N_total`` (and, with ``components=True``, each component's
power [W] and FMEP [bar]) w.r.t. the model's free parameters (`EngineLossModel(spec, free=...)`) at every
point, in one reverse sweep per output through ``cycle_losses`` (the implicit Ocvirk / oil-circuit
equations by the implicit-function theorem). The traces are inputs and stay fixed. The table is tidy:
``derivative`` is per unit of the key as written in the TOML file (W per N, W per mm, ...), ``elasticity``
= θ/y·∂y/∂θ with θ in SI (absolute for temperatures).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from .errors import SpecError
from .model import COMPONENTS, EngineLossModel, active_components

#: Output units of the sensitivity table.
OUTPUT_UNITS = {"N_total": "W", **{c: "W" for c in COMPONENTS}, **{f"{c}_fmep": "bar" for c in COMPONENTS}}


def point_jacobians(model: EngineLossModel, args: dict, m: int, outputs: Sequence[str],
                    wrt: Sequence[str] = ("params",)) -> dict[str, np.ndarray]:
    """Exact ∂output/∂input (``jac_<output>_<input>``, CasADi's mapped layout: (rows, points·columns),
    point-major) and the values of ``outputs`` of ``cycle_losses`` at ``m`` points, inputs ``args`` of
    `EngineLossModel.arguments`; one reverse sweep per output row, the points on 2 threads."""
    f = model.function
    jac = f.factory("point_jacobians", f.name_in(), [f"jac:{o}:{w}" for o in outputs for w in wrt] + list(outputs))
    out = (jac.map(m, "thread", 2) if m > 1 else jac)(**args)
    return {k: np.asarray(v) for k, v in out.items()}


def sensitivity(model: EngineLossModel, points: pd.DataFrame, traces: dict | None = None, factors=None,
                components: bool = False) -> pd.DataFrame:
    """Tidy table of exact derivatives at each point: ``point_id``, ``output``, ``parameter`` (TOML key
    path), ``value`` and ``unit`` (as in the TOML), ``derivative`` [output unit per key unit], ``elasticity``
    [-], ``output_unit`` (W or bar) and ``output_value``."""
    if not model.free:
        raise SpecError("sensitivity: the model has no free parameters; build it with "
                        "EngineLossModel(spec, free=KEYS) (model.parameters lists the freeable keys)")
    m = len(points)
    args, _ = model.arguments(points, traces, factors)
    out = point_jacobians(model, args, m, ["N_total", "power", "fmep"] if components else ["N_total"])
    k = len(model.free)
    blocks = {"N_total": (out["jac_N_total_params"].reshape(1, m, k), out["N_total"].reshape(1, m))}
    if components:
        blocks["power"] = (out["jac_power_params"].reshape(len(COMPONENTS), m, k),
                           out["power"].reshape(len(COMPONENTS), m))
        blocks["fmep"] = (out["jac_fmep_params"].reshape(len(COMPONENTS), m, k) / 1e5,
                          out["fmep"].reshape(len(COMPONENTS), m) / 1e5)
    names = {"N_total": ["N_total"], "power": list(COMPONENTS), "fmep": [f"{c}_fmep" for c in COMPONENTS]}
    si = model.params_nominal
    per_key = np.array([p.si_per_key_unit for p in model.free])
    rows = []
    present = set(active_components(model.spec))   # components this engine lacks are 0 W, no sensitivity
    for block, (d, y) in blocks.items():
        for r, output in enumerate(names[block]):
            if block != "N_total" and output.removesuffix("_fmep") not in present:
                continue
            for i, pid in enumerate(points["point_id"]):
                for j, p in enumerate(model.free):
                    dy = float(d[r, i, j])
                    rows.append({"point_id": pid, "output": output, "parameter": p.key,
                                 "value": p.to_key_unit(si[j]), "unit": p.unit, "derivative": dy * per_key[j],
                                 "elasticity": si[j] * dy / float(y[r, i]) if y[r, i] != 0.0 else np.nan,
                                 "output_unit": OUTPUT_UNITS[output], "output_value": float(y[r, i])})
    return pd.DataFrame(rows)


def ranked(table: pd.DataFrame, output: str = "N_total") -> pd.DataFrame:
    """Parameters ranked by their largest |elasticity| of ``output`` over the points: key, unit, value,
    median and range of the elasticity and of the derivative."""
    rows = table[table["output"] == output]
    g = rows.groupby(["parameter", "unit", "value"], sort=False)
    summary = g.agg(elasticity_median=("elasticity", "median"), elasticity_min=("elasticity", "min"),
                    elasticity_max=("elasticity", "max"), derivative_median=("derivative", "median"))
    summary["rank_by"] = g["elasticity"].apply(lambda e: float(np.max(np.abs(e))))
    return summary.sort_values("rank_by", ascending=False).drop(columns="rank_by").reset_index()
