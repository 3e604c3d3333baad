"""The paper's two studies: the engine-map loss analysis ([T18 §6.1]) and the rolling follower ([T18 §6.2])."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from .baselines import BaselineEngine, ChenFlynn, fit_chen_flynn, pnh_fmep
from .components.valvetrain import valvetrain_power
from .cycle import CycleGrid
from .engine.pressure import boost_for_load
from .engine.spec import EngineSpec
from .engine.traces import synthetic_traces
from .model import COMPONENTS, FRICTION, EngineLossModel, active_components
from .points import reference_map
from .units import from_si

#: Bands of the share of N_fr + N_a the paper reports ([T18 §5, Fig 11]), percent.
PAPER_SHARE_BANDS: dict[str, tuple[float, float]] = {
    "piston": (40.0, 60.0), "bearings": (15.0, 25.0), "valvetrain": (5.0, 15.0),
    "coolant_pump": (10.0, 20.0), "oil_pump": (3.0, 7.0), "fuel_pump": (15.0, 25.0),
}


def tidy_results(wide: pd.DataFrame, spec: EngineSpec) -> pd.DataFrame:
    """One row per point and component of the engine (`model.active_components`): power [kW], FMEP [bar],
    % of fuel energy (empty at a motoring point), share of N_fr + N_a [%]."""
    rows = []
    for c in active_components(spec):
        rows.append(pd.DataFrame({
            "point_id": wide["point_id"], "speed_rpm": from_si(wide["speed"].to_numpy(), "rpm"),
            "load_pct": 100.0 * wide["load"].to_numpy(), "component": c,
            "power_kW": wide[c].to_numpy() / 1e3, "fmep_bar": wide[f"{c}_fmep"].to_numpy() / 1e5,
            "fuel_energy_pct": 100.0 * wide[f"{c}_fuel_share"].to_numpy(float, na_value=np.nan),  # empty in CSV
            "share_pct": 100.0 * wide[c].to_numpy() / wide["N_total"].to_numpy(),
        }))
    return pd.concat(rows, ignore_index=True)


def pure_physics(wide: pd.DataFrame) -> pd.DataFrame:
    """The wide results with every factor of [T18 Eq. 65] = 1 (the raw component powers)."""
    out = wide.copy()
    for c in COMPONENTS:
        ratio = (out[f"{c}_raw"] / out[c]).where(out[c] != 0.0, 1.0)   # an absent component stays 0 W
        out[c] = out[f"{c}_raw"]
        out[f"{c}_fmep"] *= ratio
        out[f"{c}_fuel_share"] *= ratio
    out["N_fr"] = out[list(FRICTION)].sum(axis=1)
    out["N_a"] = out[[c for c in COMPONENTS if c not in FRICTION]].sum(axis=1)
    out["N_total"] = out["N_fr"] + out["N_a"]
    return out


def map_study(spec: EngineSpec, model: EngineLossModel | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The reference map of [T18 Table 3] evaluated → (wide SI table, tidy table)."""
    model = model or EngineLossModel(spec)
    wide = model.evaluate(reference_map(spec))
    return wide, tidy_results(wide, spec)


def share_summary(tidy: pd.DataFrame) -> pd.DataFrame:
    """Per component: min/mean/max share of N_fr + N_a [%], max % of fuel energy, and the paper's band (empty
    for a component the paper does not have, e.g. an air-cooled engine's fan)."""
    g = tidy.groupby("component", sort=False)
    table = pd.DataFrame({
        "share_min_pct": g["share_pct"].min(), "share_mean_pct": g["share_pct"].mean(),
        "share_max_pct": g["share_pct"].max(), "max_fuel_pct": g["fuel_energy_pct"].max(),
        "max_kW": g["power_kW"].max(),
    })
    table["paper_band_pct"] = [f"{PAPER_SHARE_BANDS[c][0]:.0f}-{PAPER_SHARE_BANDS[c][1]:.0f}"
                               if c in PAPER_SHARE_BANDS else "" for c in table.index]
    return table


#: roller vs flat-tappet friction reduction of [T18 §6.2, Fig 19]: ≈ 50 % at low, ≈ 70 % at high speed
PAPER_FOLLOWER_BAND = (50.0, 70.0)


def follower_study(spec: EngineSpec, load: float = 1.0, n_samples: int = 720) -> pd.DataFrame:
    """Cam/follower friction of the flat tappet and the roller follower over speed at ``load`` ([T18 Fig 19]).

    Same engine, same operating points (full load by default, oil temperature and traces from the
    engine's rules); only ``valvetrain.follower`` changes, the roller with its pin bearing (the spec's
    ``roller_pin_bearing``) and slip (``roller_slip`` on). Returns speed_rpm, tappet_W, roller_W,
    reduction_pct and the paper's band paper_band_pct (`PAPER_FOLLOWER_BAND`).
    """
    model_grid = CycleGrid(n_samples, spec.geometry.strokes)
    points = reference_map(spec)
    points = points[np.isclose(points["load"], load)].reset_index(drop=True)
    traces = synthetic_traces(spec, model_grid, points)["p_cyl"]
    oil = spec.lubricant.get_oil()
    tdc = spec.geometry.firing_angles
    rows = []
    for i, point in points.iterrows():
        mu = float(oil.viscosity(point["T_oil"]))
        power = {}
        for follower in ("flat_tappet", "roller"):
            vt = dataclasses.replace(spec.valvetrain, follower=follower, roller_slip=follower == "roller")
            power[follower], _ = valvetrain_power(vt, model_grid.alpha, float(point["speed"]), mu,
                                                  oil.pressure_viscosity, traces[i], model_grid, tdc)
        rows.append({"speed_rpm": point["speed"] * 30.0 / math.pi, "tappet_W": float(power["flat_tappet"]),
                     "roller_W": float(power["roller"])})
    table = pd.DataFrame(rows)
    table["reduction_pct"] = 100.0 * (1.0 - table["roller_W"] / table["tappet_W"])
    table["paper_band_pct"] = f"{PAPER_FOLLOWER_BAND[0]:.0f}-{PAPER_FOLLOWER_BAND[1]:.0f}"
    return table


def pnh_layout(layout: str, camshafts_per_bank: int) -> str:
    """The PNH coefficient row (`baselines.VALVETRAIN`) of a valve-train layout (`valve_drive.LAYOUTS`).

    A DOHC rocker arm has no row of its own; it takes the SOHC rocker row (same contacts per valve)."""
    cams = "dohc" if camshafts_per_bank == 2 else "sohc"
    return {"direct": f"{cams}_direct", "finger_follower": f"{cams}_finger", "rocker_arm": "sohc_rocker",
            "ohv_pushrod": "ohv"}[layout]


def baseline_engine(spec: EngineSpec) -> BaselineEngine:
    """The engine's geometry in the form of the Patton–Nitschke–Heywood correlation (`baselines`); the
    valve-train row follows ``valvetrain.layout`` and ``camshafts_per_bank`` (`pnh_layout`)."""
    g, vt = spec.geometry, spec.valvetrain
    b = spec.bearings.resolved(g.bore, g.cylinders, g.crank_throws)
    return BaselineEngine.from_table({
        "bore_mm": g.bore * 1e3, "stroke_mm": g.stroke * 1e3, "cylinders": g.cylinders,
        "compression_ratio_1": g.compression_ratio, "main_bearing_diameter_mm": b.main.diameter * 1e3,
        "main_bearing_length_mm": b.main.length * 1e3, "main_bearings": b.n_main,
        "rod_bearing_diameter_mm": b.rod.diameter * 1e3, "rod_bearing_length_mm": b.rod.length * 1e3,
        "valves": vt.n_intake_valves + vt.n_exhaust_valves,
        "valve_lift_mm": 1e3 * max(vt.intake_max_lift, vt.exhaust_max_lift),
        "follower": "roller" if vt.follower == "roller" else "flat",
        "valvetrain_layout": pnh_layout(vt.layout, vt.camshafts_per_bank),
        "cam_bearings": b.n_main * vt.camshafts_per_bank * g.banks,
    })


def baseline_comparison(spec: EngineSpec, wide: pd.DataFrame) -> pd.DataFrame:
    """Our total FMEP beside the PNH/Sandoval correlation (same geometry, viscosity and boost) per point."""
    oil = spec.lubricant.get_oil()
    speed = wide["speed"].to_numpy()
    mu = np.asarray(oil.viscosity(wide["T_oil"].to_numpy()), dtype=float)
    boost = boost_for_load(spec.full_load, speed, np.clip(wide["load"].to_numpy(), 0.0, 1.0))
    pnh = pnh_fmep(baseline_engine(spec), speed, p_intake=boost, viscosity=mu)
    cycles = speed / (2.0 * math.pi) * 2.0 / spec.geometry.strokes
    ours = wide["N_total"].to_numpy() / (spec.geometry.displacement * cycles)
    return pd.DataFrame({"point_id": wide["point_id"], "speed_rpm": from_si(speed, "rpm"),
                         "load_pct": 100.0 * wide["load"], "fmep_bar": ours / 1e5,
                         "pnh_fmep_bar": np.asarray(pnh.fmep["total"]) / 1e5,
                         "fmep_ratio_1": ours / np.asarray(pnh.fmep["total"])})


def chen_flynn_of_map(spec: EngineSpec, wide: pd.DataFrame) -> ChenFlynn:
    """Chen–Flynn fit FMEP = A + B·p_max + C·c_m + D·c_m² of the model's total FMEP over the map."""
    cycles = wide["speed"] / (2.0 * math.pi) * 2.0 / spec.geometry.strokes
    fmep = wide["N_total"] / (spec.geometry.displacement * cycles)
    c_m = 2.0 * spec.geometry.stroke * wide["speed"] / (2.0 * math.pi)
    return fit_chen_flynn(fmep.to_numpy(), wide["p_max"].to_numpy(), c_m.to_numpy())


def point_diagnostics(spec: EngineSpec, speed_rpm: float = 2000.0, load: float = 1.0, n_samples: int = 720) -> dict:
    """Per-angle traces of every friction sub-model at one map-like point (numpy path of each sub-model).

    Returns a dict with ``grid``, ``piston`` (`PistonPackTraces`), ``rod`` / ``main`` (`BearingTraces`),
    ``rod_load_angle`` / ``main_load_angle`` [rad] and ``valvetrain`` (tappet and roller `ValveTrainTraces`).
    """
    from .components import bearings as journal_bearings
    from .components.piston import piston_pack_forces
    from .engine.blowby import inter_ring_pressures
    from .engine.dynamics import main_bearing_loads
    from .points import points_from_frame

    grid = CycleGrid(n_samples, spec.geometry.strokes)
    point = points_from_frame(pd.DataFrame({"speed_rpm": [speed_rpm], "load_pct": [100.0 * load]}), spec)
    omega = float(point["speed"].iloc[0])
    mu = float(spec.lubricant.get_oil().viscosity(point["T_oil"].iloc[0]))
    p_cyl = synthetic_traces(spec, grid, point)["p_cyl"][0]
    g = spec.geometry
    loads = main_bearing_loads(g, spec.masses, grid.alpha, omega, p_cyl)
    cyl = loads.cylinders
    ring_gas = inter_ring_pressures(spec.blowby, spec.piston, p_cyl, omega, grid)
    piston = piston_pack_forces(spec.piston, g.bore, mu, cyl.kinematics.velocity, p_cyl, ring_gas.p_v2,
                                ring_gas.p_v3, cyl.side_force, spec.blowby.crankcase_pressure)
    geo = spec.bearings.resolved(g.bore, g.cylinders)
    rod_speed = journal_bearings.rod_bearing_speed(omega, cyl.kinematics.rod_angular_velocity,
                                                   spec.bearings.include_rod_rotation)
    law = spec.bearings.friction_law
    tdc = g.firing_angles
    oil = spec.lubricant.get_oil()
    valves = {}
    for follower, label in (("flat_tappet", "flat tappet"), ("roller", "roller")):
        vt = dataclasses.replace(spec.valvetrain, follower=follower)
        valves[label] = valvetrain_power(vt, grid.alpha, omega, mu, oil.pressure_viscosity, p_cyl, grid, tdc)[1]
    return {
        "grid": grid, "piston": piston,
        "rod": journal_bearings.bearing_traces(cyl.crank_pin_load, mu, rod_speed, **geo.rod.kwargs(), law=law),
        "main": journal_bearings.bearing_traces(loads.main_load, mu, omega, **geo.main.kwargs(), law=law),
        "rod_load_angle": np.arctan2(cyl.crank_pin_y, cyl.crank_pin_x),
        "main_load_angle": np.arctan2(loads.main_y, loads.main_x),
        "valvetrain": valves,
    }
