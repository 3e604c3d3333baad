"""Plots of an operating-parameter optimum: settings and savings over the map, the loss vs oil-temperature
curve with the optimum and the active constraint. Each function takes an optional Axes (or axes array),
imports matplotlib lazily and returns the Axes."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..units import from_si

#: the constraint groups that depend on the oil temperature
OIL_LIMITS = ("rod_film", "main_film", "cam_lambda")
_SETTINGS = (("T_oil_degC", "oil temperature [°C]"), ("p_rail_bar", "rail pressure [bar]"),
             ("coolant_flow_lpm", "coolant flow [l/min]"))


def _axes(axes, n: int, size=(4.2, 3.4)):
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(1, n, figsize=(size[0] * n, size[1]), squeeze=False)
        return axes[0]
    return np.atleast_1d(axes)


def _scatter(ax, points: pd.DataFrame, values, label: str):
    art = ax.scatter(points["speed_rpm"], points["load_pct"], c=values, s=90, cmap="viridis", edgecolors="k")
    ax.figure.colorbar(art, ax=ax, label=label)
    ax.set_xlabel("speed [rpm]")
    ax.set_ylabel("load [%]")
    return art


def plot_settings_map(result, points: pd.DataFrame, axes=None):
    """Optimal oil temperature, rail pressure and coolant flow at each point over speed × load.
    ``points`` needs speed_rpm and load_pct in the result's point order."""
    axes = _axes(axes, len(_SETTINGS))
    for ax, (column, label) in zip(axes, _SETTINGS, strict=False):
        _scatter(ax, points, result.settings[column].to_numpy(), label)
        ax.set_title("optimal " + label.split(" [")[0])
    return axes[0]


def plot_savings_map(result, points: pd.DataFrame, axes=None):
    """Saving N_base − N_opt at each point [kW] and [%] over speed × load."""
    axes = _axes(axes, 2)
    _scatter(axes[0], points, result.losses["saving"].to_numpy() / 1e3, "saving [kW]")
    _scatter(axes[1], points, result.losses["saving_pct"].to_numpy(), "saving [%]")
    axes[0].set_title("saving of $N_{fr}+N_a$ [kW]")
    axes[1].set_title("saving of $N_{fr}+N_a$ [%]")
    return axes[0]


def oil_curve(optimiser, result, temperatures=None) -> pd.DataFrame:
    """Weighted N_fr + N_a [W] over oil temperature with the other variables at their optimum, and the
    smallest relative margin of the film / λ limits (`OIL_LIMITS`, ≥ 0 feasible) at each temperature."""
    lim = optimiser.limits
    temps = np.linspace(lim.T_oil_min, lim.T_oil_max, 41) if temperatures is None else np.asarray(temperatures)
    temps = np.unique(np.r_[temps, result.settings["T_oil"].to_numpy()])     # the optimum on the curve
    keys = ("T_oil", "p_rail", "coolant_flow", *(p.key for p in optimiser.design))   # design values at the optimum
    settings = {k: result.settings[k].to_numpy() for k in keys}
    rows = []
    for T in temps:
        trial = dict(settings, T_oil=np.full_like(settings["T_oil"], T))
        x = optimiser.scaled(trial)
        _, g = optimiser.function(x, result.factors)
        g = np.asarray(g).ravel()
        margins = {grp.name: float(g[grp.rows].min() - 1.0) for grp in optimiser.groups if grp.name in OIL_LIMITS}
        worst = min(margins, key=margins.get) if margins else ""
        rows.append({"T_oil": T, "N": float(optimiser.weights @ optimiser.point_losses(trial, result.factors)),
                     "margin": margins.get(worst, np.inf), "limiting": worst})
    return pd.DataFrame(rows)


def plot_oil_curve(optimiser, result, ax=None, temperatures=None):
    """Loss vs oil temperature (`oil_curve`), the optimum, the temperature limits and, where a film or λ
    limit is violated, the infeasible range shaded with the constraint's name."""
    ax = _axes(ax, 1)[0]
    curve = oil_curve(optimiser, result, temperatures)
    T_c = from_si(curve["T_oil"].to_numpy(), "degC")
    ax.plot(T_c, curve["N"], "-", color="C0", label="weighted $N_{fr}+N_a$")
    T_opt = float(np.average(result.settings["T_oil_degC"], weights=optimiser.weights))
    ax.plot([T_opt], [result.objective], "o", color="C3", label=f"optimum {T_opt:.1f} °C")
    bad = curve["margin"].to_numpy() < -1e-6
    if bad.any():
        ax.fill_between(T_c, curve["N"].min(), curve["N"].max(), where=bad, color="C1", alpha=0.25,
                        label=f"violates {curve['limiting'][bad].iloc[0]}")
    for side in ("lower", "upper"):
        rows = result.bounds[(result.bounds["variable"] == "T_oil") & (result.bounds["side"] == side)]
        if len(rows):
            value = from_si(float(rows["value"].iloc[0]), "degC")
            style = "-" if rows["active"].any() else ":"
            ax.axvline(value, color="k", ls=style, lw=1, label=f"T_oil {side} limit" +
                       (" (active)" if rows["active"].any() else ""))
    ax.set_xlabel("oil temperature [°C]")
    ax.set_ylabel("$N_{fr}+N_a$ [W]")
    ax.legend(fontsize=7)
    return ax
