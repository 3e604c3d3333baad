"""Coolant pump power [T18 §4.4, Eqs 48–51].

N_cool = Δp·V̇/η [T18 Eq. 48] with the circuit law Δp = k₁·V̇² [T18 Eq. 49]. A mechanical (belt/gear
driven) pump delivers V̇ = k₂·n [T18 Eq. 50] (`mechanical_flow`), hence N_cool = k₁ k₂³ n³/η [T18 Eq. 51];
an electric pump's flow is an operating input (then only Eqs 48–49 apply and the power is electric, not
crankshaft, power); an air-cooled engine has no coolant pump (``mode = "none"``: 0 W, no coolant flow, no
coolant temperature). The power always follows from a flow (`coolant_pump_power_from_flow`): the pump's own
delivery, the electric pump's input, or — a mechanical pump on a variable drive (``driven``, the optimiser's
coolant-flow variable) — a flow chosen for it.

Table 6 gives k₁ = 5.14e-5 bar/(l/min)²; it is stored here as the circuit pressure drop at a reference
flow (0.514 bar at 100 l/min), so the TOML keys carry known units and the attribute is SI.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from .. import backend
from ..acausal import Component, Flange
from ..errors import DataError
from ..schema import Section, param

Array = Any  # numpy array, float or CasADi SX/MX
_T6 = "Tormos et al. 2018, Table 6"
MODES = ("mechanical", "electric", "none")


@dataclass(frozen=True)
class CoolantPump(Section):
    """Coolant pump and circuit [T18 Eqs 48–51, Table 6]."""

    table: ClassVar[str] = "coolant_pump"

    mode: str = param("mode", "mechanical", choices=MODES,
                      doc="'mechanical': V̇ = k2·n [T18 Eq. 50]; 'electric': V̇ is an operating input; "
                          "'none': no coolant circuit (air-cooled engine, 0 W)",
                      source="T18 §4.4; electric pumps T18 refs [20-22]")
    circuit_dp: float = param(
        "circuit_dp_bar", 0.514, gt=0,
        plausible=(0.01, 5.0), doc="circuit pressure drop at circuit_flow; k1 = dp/flow² [T18 Eq. 49]",
        source=_T6 + ": k1,cool = 5.14e-5 bar/(l/min)² × (100 l/min)²")
    circuit_flow: float = param(
        "circuit_flow_lpm", 100.0, gt=0, plausible=(1.0, 5000.0), option=True, doc="reference flow of circuit_dp",
        source="convention of this package (any flow; only the ratio dp/flow² counts)")
    k2: float = param("k2_lpm_per_rpm", 5.51e-2, gt=0, plausible=(1e-3, 5.0),
                      doc="delivery per engine speed [T18 Eq. 50]",
                      source=_T6)
    efficiency: float = param("efficiency_1", 0.5, gt=0, le=1, plausible=(0.1, 0.95),
                              doc="pump efficiency η_cool [T18 Eq. 48]",
                              source="assumption: automotive centrifugal coolant pump, 0.4-0.6; not in T18")

    @property
    def k1(self) -> float:
        """Circuit coefficient k₁ [Pa/(m³/s)²] of Δp = k₁ V̇² [T18 Eq. 49]."""
        return self.circuit_dp / self.circuit_flow**2


def mechanical_flow(omega: Array, k2: Array) -> Array:
    """Delivery of a mechanical pump V̇ [m³/s] = k₂·n [T18 Eq. 50]; ω [rad/s], k₂ [m³/s per rad/s]."""
    return k2 * omega


def coolant_pressure_drop(flow: Array, k1: Array) -> Array:
    """Circuit Δp [Pa] = k₁·V̇² [T18 Eq. 49] (V̇ ≥ 0 [m³/s])."""
    return k1 * flow**2


def coolant_pump_power_from_flow(flow: Array, k1: Array, efficiency: Array) -> Array:
    """N_cool [W] = Δp·V̇/η = k₁ V̇³/η [T18 Eqs 48–49, 51]."""
    return coolant_pressure_drop(flow, k1) * flow / efficiency


def coolant_pump_power(omega: Array, spec: CoolantPump, flow: Array | None = None) -> Array:
    """N_cool [W] at crank speed ω [rad/s] (mechanical) or coolant flow V̇ [m³/s] (electric) [T18 Eq. 51];
    0 for mode 'none'."""
    if spec.mode == "none":
        if flow is not None:
            raise DataError("coolant_pump_power: mode = 'none' (no coolant pump) takes no flow")
        return 0.0 * omega
    if (spec.mode == "electric") != (flow is not None):
        raise DataError(f"coolant_pump_power: give flow exactly when mode = 'electric' "
                        f"(mode is {spec.mode!r})")
    flow = mechanical_flow(omega, spec.k2) if flow is None else flow
    power = coolant_pump_power_from_flow(flow, spec.k1, spec.efficiency)
    return power if backend.is_symbolic(power) else backend.finite(power, "coolant pump power")


def coolant_pump_component(spec: CoolantPump, name: str = "coolant_pump", driven: bool = False) -> Component:
    """Acausal component (explicit, no unknowns): flange ``shaft``; parameters ``k1`` [Pa s²/m⁶], ``k2``
    [m³/rad], ``efficiency``; electric mode, and a mechanical pump on a variable drive (``driven``), have the
    input ``flow`` [m³/s] instead of ``k2``. Outputs ``dp`` [Pa], ``power`` [W], ``flow_used`` [m³/s] (every
    mode) and, mechanical on its own drive, ``flow``. The flange loss power is N_cool for a mechanical pump and 0 in
    electric mode (the electric pump is fed by the alternator, see `components.auxiliaries`). Mode 'none'
    has no parameters and 0 for every output."""
    c = Component(name)
    shaft = c.add_port(Flange("shaft"))
    if spec.mode == "none":
        shaft.power = 0.0
        for output, unit in (("flow_used", "m3/s"), ("dp", "Pa"), ("power", "W")):
            c.output(output, 0.0, unit=unit, description="no coolant pump (mode 'none')")
        return c
    k1 = c.parameter("k1", spec.k1, unit="Pa s2/m6", lower=0.0,
                     description="circuit coefficient [T18 Eq. 49]")
    eta = c.parameter("efficiency", spec.efficiency, unit="1", lower=0.0, upper=1.0)
    if spec.mode == "electric" or driven:
        flow = c.input("flow", unit="m3/s", nominal=1e-3,
                       description="coolant flow of the electric pump" if spec.mode == "electric" else
                       "coolant flow of the mechanical pump on a variable drive")
    else:
        k2 = c.parameter("k2", spec.k2, unit="m3/rad", lower=0.0, nominal=1e-5,
                         description="delivery per crank angle [T18 Eq. 50]")
        flow = mechanical_flow(shaft.speed, k2)
    power = coolant_pump_power_from_flow(flow, k1, eta)
    shaft.power = power if spec.mode == "mechanical" else 0.0
    if spec.mode == "mechanical" and not driven:
        c.output("flow", flow, unit="m3/s", description="pump delivery [T18 Eq. 50]")
    c.output("flow_used", flow, unit="m3/s", description="coolant flow in either mode")
    c.output("dp", coolant_pressure_drop(flow, k1), unit="Pa")
    c.output("power", power, unit="W", description="coolant pump power N_cool")
    return c
