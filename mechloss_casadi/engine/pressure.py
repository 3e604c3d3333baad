"""Cylinder pressure p(α): a synthetic-trace generator, IMEP and indicated power (measured traces: `measured`).

Traces are numpy data (they enter the CasADi model as numeric inputs). Angle convention: α [rad] over one
4-stroke cycle of 4π, 0 = firing TDC of the cylinder the trace belongs to; inside this module the cycle is
also written φ = α wrapped to [−2π, 2π) (compression at φ < 0, expansion at φ > 0).

Synthetic trace (single zone, "apparent heat release" form of the first law with a polytropic exponent n;
Heywood 1988, "Internal Combustion Engine Fundamentals", §10.3, Eq. 10.6 with γ → n):

    dp/dφ = −n p V'/V + (n − 1) Q'/V,   n = n_c + (n_e − n_c) x_b(φ) min(m_f/m_ref, 1)

solved in closed form with the integrating factor F = exp(∫ n dlnV):  p = [p_ivc + ∫ F (n − 1)/V dQ] / F,
a cumulative sum on a 0.1 °CA internal grid, then interpolated onto the caller's angles. Q = η_net m_f H_u
x_b(φ), x_b a double Wiebe function (premixed + diffusion; Miyamoto et al. 1985, SAE 850107; Wiebe 1970)
with a = 6.908 (99.9 % burned at the end of each duration). Gas exchange: blow-down from p_evo to the
exhaust pressure p_ex = r_ex p_boost, exponential in crank angle; a tanh blend from p_ex to p_boost around
gas-exchange TDC; intake at p_boost up to IVC. The trace is continuous and periodic.

Calibration of the generator (reference engine, [T18 Table 1]: 1.56 l, 4 cylinders, CR 16, 270 Nm at
1750 rpm, 82 kW): the fuel mass is the brake work of the engine's own full-load curve (`FullLoad`, the
``[full_load]`` table of its file) over η_b H_u, the boost follows the same table, and the default
`CombustionModel` (η_net, SOC, durations) was tuned so that the map
1000–4000 rpm × 25–100 % gives, at full load, p_max ≈ 140–160 bar at 2000–2500 rpm and net IMEP ≈ 20–23 bar
(see `map_summary` and tests/test_pressure.py for the bands actually checked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import backend
from ..cycle import cycles_per_second
from ..errors import DataError, SpecError
from ..schema import Section, param
from ..units import to_si
from .kinematics import Geometry, crank_slider, cylinder_volume

CYCLE_DEG = 720.0
#: Wiebe efficiency parameter: 1 − exp(−6.908) = 0.999 burned at the end of the duration (Heywood 1988 §9.2).
WIEBE_A = 6.908
#: Ambient pressure [Pa] (ISO 2533 standard atmosphere).
P_AMBIENT = 101325.0
#: Internal grid step of the generator [deg].
_STEP_DEG = 0.1



@dataclass(frozen=True)
class FullLoad(Section):
    """The engine's own full-load curve: torque, brake efficiency and boost vs speed (piecewise linear,
    clamped at the ends). It sets the load scale (load = fuel / full-load fuel) and the synthetic traces'
    fuel and boost; an engine without it accepts only points with a fuel flow and no load column."""

    table = "full_load"

    speeds: tuple[float, ...] | None = param("speeds_rpm", None, gt=0.0, plausible=(100.0, 12000.0),
                                              doc="speeds of the full-load curve",
                                              source="the engine's data sheet")
    torque: tuple[float, ...] | None = param("torque_Nm", None, gt=0.0, plausible=(1.0, 1e5),
                                              doc="full-load brake torque",
                                              source="the engine's data sheet")
    brake_efficiency: tuple[float, ...] | None = param(
        "brake_efficiency_1", None, gt=0.0, lt=0.6,
        doc="full-load brake efficiency η_b = 1/(BSFC·H_u) (BSFC 250 g/kWh with 42.5 MJ/kg: 0.339)",
        source="the engine's data sheet (BSFC)")
    boost: tuple[float, ...] | None = param(
        "boost_bar", None, gt=0.5, lt=6.0, doc="full-load intake-manifold pressure, absolute (absent: "
        "naturally aspirated, ambient at every load)", source="the engine's data sheet")
    boost_load_exponent: float = param(
        "boost_load_exponent", 1.5, gt=0.0, le=4.0, doc="part-load boost: p_amb + (p_fl − p_amb)·load^this",
        source="assumption: a turbocharger's exhaust energy grows faster than linearly with fuel")

    def __post_init__(self):
        given = {k: v for k, v in (("torque_Nm", self.torque), ("brake_efficiency_1", self.brake_efficiency),
                                   ("boost_bar", self.boost)) if v is not None}
        if self.speeds is None:
            if given:
                raise SpecError(f"full_load: {sorted(given)} given without speeds_rpm")
            return
        if self.torque is None or self.brake_efficiency is None:
            raise SpecError("full_load: speeds_rpm needs torque_Nm and brake_efficiency_1 of the same length")
        if list(self.speeds) != sorted(set(self.speeds)):
            raise SpecError(f"full_load.speeds_rpm = {[round(v * 30 / math.pi, 6) for v in self.speeds]}: must "
                            f"increase strictly")
        for key, values in given.items():
            if len(values) != len(self.speeds):
                raise SpecError(f"full_load.{key}: {len(values)} values for {len(self.speeds)} speeds_rpm")

    @property
    def defined(self) -> bool:
        """True when the engine has a full-load curve."""
        return self.speeds is not None

    def _curve(self, values, speed):
        if not self.defined:
            raise SpecError("the engine has no full-load curve: add [full_load] speeds_rpm, torque_Nm and "
                            "brake_efficiency_1 to its file, or give points with a fuel flow and no load")
        return np.interp(np.asarray(speed, dtype=float), self.speeds, values)

    def torque_at(self, speed):
        """Full-load brake torque [N·m] at ``speed`` [rad/s]."""
        return self._curve(self.torque, speed)

    def brake_efficiency_at(self, speed):
        """Full-load brake efficiency [-] at ``speed`` [rad/s]."""
        return self._curve(self.brake_efficiency, speed)

    def boost_at(self, speed):
        """Full-load intake-manifold pressure [Pa] (absolute) at ``speed`` [rad/s]; ambient if not given."""
        return self._curve(self.boost, speed) if self.boost is not None else np.full_like(
            np.asarray(speed, dtype=float), P_AMBIENT)


@dataclass(frozen=True)
class CombustionModel(Section):
    """Parameters of the synthetic pressure-trace generator (angles in °CA after firing TDC)."""

    table = "combustion"

    ivc: float = param("ivc_degCA", -150.0, gt=-200.0, lt=-90.0, doc="inlet valve closing",
                       source="assumption: 30 degCA after BDC, typical of a light-duty diesel")
    evo: float = param("evo_degCA", 130.0, gt=90.0, lt=200.0, doc="exhaust valve opening",
                       source="assumption: 50 degCA before BDC, typical of a light-duty diesel")
    n_compression: float = param("polytropic_compression", 1.36, gt=1.0, lt=1.6,
                                 plausible=(1.2, 1.45), option=True, doc="polytropic exponent of compression",
                                 source="Heywood 1988 §9.2: n = 1.3 +/- 0.05 (diesel compression)")
    n_expansion: float = param("polytropic_expansion", 1.30, gt=1.0, lt=1.6,
                               plausible=(1.15, 1.4), option=True,
                               doc="polytropic exponent of the burned gas (expansion)",
                               source="Heywood 1988 §9.2 / §10.3: 1.25-1.3 for burned gas")
    soc: float = param("start_of_combustion_degCA", -4.0, gt=-40.0, lt=30.0,
                       doc="start of combustion",
                       source="assumption (calibrated: p_max location ~8-12 degCA ATDC)")
    premixed_fraction: float = param("premixed_fraction", 0.12, ge=0.0, le=1.0,
                                     doc="premixed fraction of the heat release",
                                     source="assumption: pilot + main injection, small premixed spike")
    premixed_duration: float = param("premixed_duration_degCA", 8.0, gt=0.0, lt=60.0,
                                     doc="premixed burn duration", source="Miyamoto et al. 1985 (SAE 850107)")
    diffusion_delay: float = param("diffusion_delay_degCA", 2.0, ge=0.0, lt=30.0,
                                   doc="diffusion burn start after SOC", source="assumption")
    diffusion_duration: float = param("diffusion_duration_degCA", 50.0, gt=0.0, lt=150.0,
                                      doc="diffusion burn duration at reference speed, fuel, rail pressure",
                                      source="assumption (calibrated to the IMEP/p_max targets)")
    premixed_shape: float = param("wiebe_shape_premixed", 2.0, gt=0.0, lt=10.0,
                                  plausible=(0.1, 6.0), option=True, doc="Wiebe form factor m of the premixed burn",
                                  source="Miyamoto et al. 1985 (SAE 850107): m_p ~ 2-3")
    diffusion_shape: float = param("wiebe_shape_diffusion", 0.9, gt=0.0, lt=10.0,
                                   plausible=(0.1, 6.0), option=True, doc="Wiebe form factor m of the diffusion burn",
                                   source="Miyamoto et al. 1985 (SAE 850107): m_d ~ 0.5-1")
    reference_speed: float = param("reference_speed_rpm", 2000.0, gt=0.0, plausible=(100.0, 12000.0),
                                   doc="speed of the durations",
                                   source="assumption")
    duration_speed_exponent: float = param("duration_speed_exponent", 0.3, ge=0.0, le=1.0,
                                           option=True, doc="durations in degCA scale with (n/n_ref)^this",
                                           source="assumption: burn time shortens less than 1/n with speed "
                                                  "(turbulent mixing grows with speed)")
    reference_fuel: float = param("reference_fuel_mg", 50.0, gt=0.0,
                                  plausible=(1.0, 50000.0), doc="fuel mass per cycle of the durations",
                                  source="assumption: about full-load fuel of the reference engine")
    duration_fuel_exponent: float = param("duration_fuel_exponent", 0.5, ge=0.0, le=1.0,
                                          option=True, doc="diffusion duration scales with (m_f/m_ref)^this",
                                          source="assumption: mixing-controlled burn follows the injection "
                                                 "duration, which grows with the injected mass")
    reference_rail_pressure: float = param("reference_rail_pressure_bar", 1200.0, gt=0.0,
                                           plausible=(100.0, 3500.0),
                                           doc="rail pressure of the durations", source="assumption")
    rail_duration_exponent: float = param("rail_duration_exponent", 0.25, ge=0.0, le=1.0,
                                          option=True, doc="diffusion duration scales with (p_rail_ref/p_rail)^this",
                                          source="assumption: half the Bernoulli exponent 0.5 of the "
                                                 "injection rate (injection duration ~ 1/sqrt(p_rail))")
    net_heat_release_fraction: float = param("net_heat_release_fraction", 0.70, gt=0.0, le=1.0,
                                             plausible=(0.4, 1.0), doc="apparent (net) heat release / fuel energy",
                                             source="assumption (calibrated): combustion efficiency ~0.98 "
                                                    "minus wall heat loss of the closed cycle")
    lower_heating_value: float = param("lower_heating_value_MJ_per_kg", 42.5, gt=0.0,
                                       plausible=(18.0, 125.0), option=True, doc="fuel lower heating value",
                                       source="diesel fuel, Heywood 1988 App. D (LHV ~ 42.5 MJ/kg)")
    exhaust_to_boost_ratio: float = param("exhaust_to_boost_ratio", 1.10, ge=0.5, le=3.0,
                                          plausible=(0.7, 2.0), doc="exhaust / intake manifold pressure",
                                          source="assumption: VGT diesel, exhaust slightly above boost")
    blowdown_width: float = param("blowdown_width_degCA", 25.0, gt=0.0, lt=180.0,
                                  option=True, doc="e-folding angle of the blow-down after EVO", source="assumption")
    exchange_width: float = param("exchange_width_degCA", 10.0, gt=0.0, lt=90.0,
                                  option=True, doc="half-width of the exhaust-to-intake blend at gas-exchange TDC",
                                  source="assumption: valve overlap ~20 degCA")

    def __post_init__(self):
        if self.soc <= self.ivc or self.soc >= self.evo:
            raise SpecError(f"combustion.start_of_combustion_degCA = {math.degrees(self.soc):g}: must lie "
                            f"between ivc_degCA = {math.degrees(self.ivc):g} and evo_degCA = "
                            f"{math.degrees(self.evo):g}")


def _wiebe(phi, start: float, duration: float, shape: float):
    """Cumulative Wiebe burned fraction 1 − exp(−a ((φ − φ0)/Δφ)^(m+1)) (0 before φ0) (Wiebe 1970)."""
    z = np.clip((phi - start) / duration, 0.0, None)
    return 1.0 - np.exp(-WIEBE_A * z ** (shape + 1.0))


def burned_fraction(combustion: CombustionModel, phi, speed: float, fuel_mass: float,
                    rail_pressure: float | None = None):
    """Double-Wiebe burned fraction x_b(φ) [-] at φ [rad] (premixed + diffusion; Miyamoto et al. 1985).

    Durations (in crank angle) scale with (ω/ω_ref)^e_n; the diffusion duration also with (m_f/m_ref)^e_m
    and, if ``rail_pressure`` [Pa] is given, with (p_rail,ref/p_rail)^e_p (floored at the premixed duration).
    """
    c = combustion
    speed_factor = (speed / c.reference_speed) ** c.duration_speed_exponent
    d_pre = c.premixed_duration * speed_factor
    rail_factor = 1.0 if rail_pressure is None else (c.reference_rail_pressure / rail_pressure) ** (
        c.rail_duration_exponent)
    fuel_factor = (max(fuel_mass, 0.0) / c.reference_fuel) ** c.duration_fuel_exponent
    d_diff = max(c.diffusion_duration * speed_factor * fuel_factor * rail_factor, d_pre)
    beta = c.premixed_fraction
    return (beta * _wiebe(phi, c.soc, d_pre, c.premixed_shape)
            + (1.0 - beta) * _wiebe(phi, c.soc + c.diffusion_delay, d_diff, c.diffusion_shape))


def polytropic_exponent(c: CombustionModel, x_b, fuel_mass: float):
    """n(φ) = n_c + (n_e − n_c)·x_b·min(m_f/m_ref, 1) [-]: the burned-gas exponent is approached in proportion
    to the burned fraction and, as the burned-gas share of the charge grows with the fuel, to m_f/m_ref
    (assumption; a motored cycle keeps n_c)."""
    return c.n_compression + (c.n_expansion - c.n_compression) * x_b * min(fuel_mass / c.reference_fuel, 1.0)


def _closed_cycle(geom: Geometry, phi, p_ivc: float, heat, n):
    """Pressure [Pa] on the closed part φ ∈ [ivc, evo] of the internal grid (integrating-factor solution)."""
    lnV = np.log(cylinder_volume(geom, phi))
    n_mid = 0.5 * (n[1:] + n[:-1])
    lnF = np.concatenate([[0.0], np.cumsum(n_mid * np.diff(lnV))])
    F = np.exp(lnF)
    dQ = np.diff(heat)
    weight = 0.5 * (F[1:] * (n[1:] - 1.0) / np.exp(lnV[1:]) + F[:-1] * (n[:-1] - 1.0) / np.exp(lnV[:-1]))
    integral = np.concatenate([[0.0], np.cumsum(weight * dQ)])
    return (p_ivc + integral) / F


def _check_alpha(alpha) -> np.ndarray:
    a = np.asarray(alpha, dtype=float)
    if a.ndim != 1 or a.size < 8 or not np.all(np.isfinite(a)):
        raise DataError(f"alpha: must be a finite 1-D array of >= 8 crank angles [rad], got shape {a.shape}")
    return a


def synthetic_trace(geom: Geometry, alpha, speed: float, fuel_mass_per_cycle: float, boost_pressure: float,
                    combustion: CombustionModel, rail_pressure: float | None = None) -> np.ndarray:
    """Synthetic absolute cylinder pressure [Pa] at angles ``alpha`` [rad] (0 = this cylinder's firing TDC).

    ``speed`` [rad/s]; ``fuel_mass_per_cycle`` [kg] per cylinder (0 gives a motored trace); ``boost_pressure``
    [Pa] absolute intake-manifold pressure; ``rail_pressure`` [Pa] optional (shortens the diffusion burn).
    Model: see the module docstring (single-zone apparent-heat-release first law, double Wiebe).
    """
    if geom.strokes != 4:
        raise SpecError(f"geometry.strokes = {geom.strokes}: the pressure generator is for 4-stroke engines")
    a = _check_alpha(alpha)
    backend.check_input(speed, "speed [rad/s]")
    backend.check_input(boost_pressure, "boost_pressure [Pa]")
    if not (math.isfinite(fuel_mass_per_cycle) and 0.0 <= fuel_mass_per_cycle < 1e-3):
        raise DataError(f"fuel_mass_per_cycle = {fuel_mass_per_cycle * 1e6:.6g} mg per cylinder and cycle: must be "
                        "in [0, 1000) mg; it is the points' fuel flow per cylinder and cycle (from a load: load × "
                        "the full-load fuel of the swept volume, geometry.bore_mm and stroke_mm)")
    if rail_pressure is not None:
        backend.check_input(rail_pressure, "rail_pressure [Pa] (or None)")
    c = combustion
    ivc, evo = math.degrees(c.ivc), math.degrees(c.evo)
    phi_deg = ivc + np.arange(round(CYCLE_DEG / _STEP_DEG) + 1) * _STEP_DEG
    phi = np.radians(phi_deg)
    closed = phi_deg <= evo
    x_b = burned_fraction(c, phi[closed], speed, fuel_mass_per_cycle, rail_pressure)
    heat = c.net_heat_release_fraction * fuel_mass_per_cycle * c.lower_heating_value * x_b
    n = polytropic_exponent(c, x_b, fuel_mass_per_cycle)
    p_closed = _closed_cycle(geom, phi[closed], boost_pressure, heat, n)
    p_evo = p_closed[-1]
    p_ex = c.exhaust_to_boost_ratio * boost_pressure
    phi_open = phi[~closed]
    blowdown = p_ex + (p_evo - p_ex) * np.exp(-(phi_open - c.evo) / c.blowdown_width)
    w = 0.5 * (1.0 + np.tanh((phi_open - 2.0 * math.pi) / c.exchange_width))
    p_fine = np.concatenate([p_closed, (1.0 - w) * blowdown + w * boost_pressure])
    phi_q = ivc + np.mod(np.degrees(a) - ivc, CYCLE_DEG)
    return np.interp(phi_q, phi_deg, p_fine)


def phi_of_alpha(alpha):
    """α [rad] over [0, 4π) → φ in [−2π, 2π) (negative before firing TDC)."""
    return np.mod(np.asarray(alpha) + 2.0 * math.pi, 4.0 * math.pi) - 2.0 * math.pi


def _check_speed_load(speed, load_fraction=1.0) -> None:
    backend.check_input(speed, "speed [rad/s]")
    x = np.asarray(load_fraction, dtype=float)
    if not np.all(np.isfinite(x)) or np.any(x < 0.0) or np.any(x > 1.0):
        raise DataError(f"load_fraction = {load_fraction!r}: must be in [0, 1]")


def full_load_fuel_per_cycle(geom: Geometry, full_load: FullLoad, speed, lower_heating_value: float):
    """Full-load fuel mass per cylinder and cycle [kg] at ``speed`` [rad/s]: W_b/(η_b(n) H_u) with the brake
    work per cylinder and cycle W_b = 2π·(strokes/2)·T(n)/z (T, η_b from the engine's `FullLoad`)."""
    _check_speed_load(speed)
    work = full_load.torque_at(speed) * math.pi * geom.strokes / geom.cylinders
    return work / (full_load.brake_efficiency_at(speed) * lower_heating_value)


def fuel_for_load(geom: Geometry, full_load: FullLoad, speed, load_fraction, lower_heating_value: float):
    """Fuel mass per cylinder and cycle [kg]: ``load_fraction`` (0–1) of full-load fuel at ``speed`` [rad/s].

    Load is the fraction of full-load fuel, as in `engine.operation.Operation.map_loads`.
    """
    _check_speed_load(speed, load_fraction)
    return np.asarray(load_fraction) * full_load_fuel_per_cycle(geom, full_load, speed, lower_heating_value)


def boost_for_load(full_load: FullLoad, speed, load_fraction):
    """Intake-manifold pressure [Pa] (absolute): p_amb + (p_fl(n) − p_amb)·load^x (`FullLoad`; ambient for a
    naturally aspirated engine)."""
    _check_speed_load(speed, load_fraction)
    p_fl = full_load.boost_at(speed)
    return P_AMBIENT + (p_fl - P_AMBIENT) * np.asarray(load_fraction) ** full_load.boost_load_exponent


# ---------------------------------------------------------------------------------------------- IMEP


def _uniform_cycle(alpha) -> tuple[np.ndarray, float]:
    a = _check_alpha(alpha)
    step = 4.0 * math.pi / a.size
    if np.max(np.abs(np.diff(a) - step)) > 1e-9 * 4.0 * math.pi:
        raise DataError(f"alpha: must be a uniform periodic grid of {a.size} samples over 4*pi "
                        f"(step {step:.6g} rad)")
    return a, step


def _check_trace(p, n: int) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[0] != n:
        raise DataError(f"p: shape {arr.shape}; must be ({n},) or ({n}, k) to match alpha")
    backend.check_input(arr, "p", rule="finite")
    return arr


def _work(geom: Geometry, alpha, p, weight_fn) -> np.ndarray:
    if geom.strokes != 4:
        raise SpecError(f"geometry.strokes = {geom.strokes}: IMEP here is for 4-stroke cycles (4*pi)")
    a, step = _uniform_cycle(alpha)
    arr = _check_trace(p, a.size)
    dV = crank_slider(geom, a, 0.0).dvolume_dtheta * weight_fn(a) * step
    return np.tensordot(dV, arr, axes=(0, 0))


def imep(geom: Geometry, alpha, p):
    """Net indicated mean effective pressure ∮ p dV / V_s [Pa] over the 4π cycle.

    ``alpha`` uniform periodic over 4π [rad], ``p`` [Pa] shape (n,) or (n, k) → float or (k,). The
    rectangle rule on a periodic grid is spectrally accurate for smooth traces (Trefethen & Weideman 2014).
    """
    return _work(geom, alpha, p, np.ones_like) / geom.swept_volume


def gross_imep(geom: Geometry, alpha, p):
    """Gross IMEP [Pa]: ∫ p dV / V_s over compression and expansion only (φ from −π to π, trapezoid ends)."""
    def weight(a):
        phi = phi_of_alpha(a)
        w = (np.abs(phi) < math.pi - 1e-9).astype(float)
        return w + 0.5 * (np.abs(np.abs(phi) - math.pi) <= 1e-9)
    return _work(geom, alpha, p, weight) / geom.swept_volume


def indicated_power(geom: Geometry, alpha, p, speed: float):
    """Net indicated power [W] of the engine at ``speed`` [rad/s]: Σ_cyl IMEP·V_s·ω/(4π).

    ``p`` (n,): every cylinder has this trace; (n, z): one column per cylinder, each on its own angle.
    """
    _check_speed_load(speed)
    values = np.atleast_1d(imep(geom, alpha, p))
    cylinders = geom.cylinders if np.ndim(p) == 1 else 1
    return float(np.sum(values) * cylinders * geom.swept_volume * cycles_per_second(speed, geom.strokes))


def map_summary(geom: Geometry, combustion: CombustionModel, full_load: FullLoad, speeds_rpm, loads,
                n_samples: int = 1440):
    """Table of the synthetic map: speed_rpm, load_pct, fuel_mg_per_stroke, boost_bar, p_max_bar, angle_pmax_deg,
    imep_bar.

    ``loads`` are fractions 0–1 of full-load fuel; one row per (speed, load) pair.
    """
    alpha = np.arange(n_samples) * 4.0 * math.pi / n_samples
    rows = []
    for rpm in speeds_rpm:
        speed = to_si(rpm, "rpm")
        for load in loads:
            fuel = float(fuel_for_load(geom, full_load, speed, load, combustion.lower_heating_value))
            boost = float(boost_for_load(full_load, speed, load))
            p = synthetic_trace(geom, alpha, speed, fuel, boost, combustion)
            k = int(np.argmax(p))
            phi_max = math.degrees(phi_of_alpha(alpha[k]))
            rows.append({"speed_rpm": float(rpm), "load_pct": 100.0 * float(load),
                         "fuel_mg_per_stroke": fuel * 1e6, "boost_bar": boost / 1e5, "p_max_bar": p[k] / 1e5,
                         "angle_pmax_deg": phi_max, "imep_bar": float(imep(geom, alpha, p)) / 1e5})
    return pd.DataFrame(rows)
