"""Crank-slider kinematics of one cylinder, exact, with piston-pin offset.

Frame and sign conventions (used by `dynamics` too):

- Engine frame: ``y`` along the cylinder axis from the crank centre toward the head, ``x`` across it,
  positive toward the **thrust side** (the liner side the piston is pressed against during expansion).
- The crank rotates from +y toward −x; the crank pin sits at ``r·(−sin θ_a, cos θ_a)`` where θ_a is the
  crank angle measured from the cylinder axis.
- The piston pin is offset by ``e`` (``pin_offset_mm``) toward the thrust side. With ``e ≠ 0`` top dead
  centre is not at θ_a = 0 but at θ_a = −asin(e/(l + r)); ``theta`` in this module is measured from TDC
  (θ = θ_a + asin(e/(l + r))), so θ = 0 is TDC for every offset, as the crank-angle grid requires.
- ``position`` is the piston's distance from TDC (≥ 0), ``velocity`` its time derivative (positive
  moving toward BDC); the rod angle φ is measured from the cylinder axis, positive when the piston pin
  is on the thrust side of the crank pin (sin φ = (e + r sin θ_a)/l).

References: Heywood 1988, "Internal Combustion Engine Fundamentals", McGraw-Hill, §2.2 (s(θ) and
V(θ) for zero offset); the offset terms are the standard offset slider-crank, derived here and
reducing to Heywood's form at e = 0. [T18] takes piston speed and loads from "the engine mechanism
dynamics" (its ref. [36]) and states no equations for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .. import backend
from ..cycle import CycleGrid
from ..errors import DataError, SpecError
from ..schema import Section, param

LAYOUTS = ("inline", "v")
CRANK_PINS = ("shared", "split")


@dataclass(frozen=True)
class Geometry(Section):
    """Cylinder and crank geometry of an inline or V engine (SI attributes, unit-suffixed TOML keys)."""

    table = "geometry"

    bore: float = param("bore_mm", 75.0, gt=0, plausible=(25.0, 400.0), doc="cylinder bore", source="[T18] Table 1")
    stroke: float = param("stroke_mm", 88.0, gt=0, plausible=(25.0, 500.0),
                          doc="stroke = 2 × crank radius", source="[T18] Table 1")
    rod_length: float = param("rod_length_mm", 136.8, gt=0, plausible=(50.0, 1500.0),
                              doc="connecting-rod length, centre to centre",
                              source="assumption: PSA/Ford DV6 family value; the paper does not state it")
    compression_ratio: float = param("compression_ratio", 16.0, gt=1,
                                     plausible=(6.0, 25.0), doc="geometric compression ratio (V_c + V_s)/V_c",
                                     source="[T18] Table 1")
    pin_offset: float = param("pin_offset_mm", 0.0,
                              plausible=(-10.0, 10.0), doc="piston-pin offset, positive toward the thrust side",
                              source="assumption: no offset (not stated in the paper)")
    cylinders: int = param("cylinders", 4, ge=1, le=16, doc="number of cylinders (all banks)",
                           source="[T18] Table 1")
    firing_order: tuple[int, ...] = param("firing_order", (1, 3, 4, 2), ge=1, le=16,
                                          doc="firing order, cylinder numbers (V: bank A 1..z/2, bank B "
                                              "z/2+1..z, each from the front)",
                                          source="assumption: usual inline-4 order")
    strokes: int = param("strokes", 4, choices=(2, 4), doc="strokes per cycle", source="[T18] Table 1")
    layout: str = param("layout", "inline", choices=LAYOUTS, option=True,
                        doc="'inline': one bank, one crank throw per cylinder; 'v': two banks, cylinders k "
                            "(bank A) and k + z/2 (bank B) side by side on crank throw k",
                        source="docs/design.md §7")
    bank_angle: float | None = param("bank_angle_deg", None, gt=0, le=180, plausible=(10.0, 180.0),
                                     doc="V angle between the banks (layout 'v' only); bank A leans "
                                         "−angle/2, bank B +angle/2 from the engine's vertical",
                                     source="docs/design.md §7")
    crank_pins: str = param("crank_pins", "shared", choices=CRANK_PINS, option=True,
                            doc="layout 'v': the two rods of a throw on one pin ('shared', rods side by side) "
                                "or on two pins offset as the firing angles require ('split')",
                            source="Taylor 1985, Vol. 2, ch. 8 (V-engine crank arrangements)")
    given_firing_angles: tuple[float, ...] | None = param(
        "firing_angles_deg", None, ge=0, lt=720, plausible=(0.0, 720.0),
        doc="firing TDC of cylinders 1..z after cylinder 1 [deg CA] (uneven firing); default evenly spaced "
            "in the firing order", source="user data")

    def __post_init__(self):
        for name, key in (("bore", "bore_mm"), ("stroke", "stroke_mm"), ("rod_length", "rod_length_mm")):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SpecError(f"geometry.{key} = {value * 1e3:g}: must be a finite number > 0")
        if not self.compression_ratio > 1:
            raise SpecError(f"geometry.compression_ratio = {self.compression_ratio:g}: must be > 1")
        limit = self.crank_radius + abs(self.pin_offset)
        if not self.rod_length > limit:
            raise SpecError(f"geometry.rod_length_mm = {self.rod_length * 1e3:g}: must exceed crank radius + "
                            f"|pin offset| = {limit * 1e3:g} mm")
        if sorted(self.firing_order) != list(range(1, self.cylinders + 1)):
            raise SpecError(f"geometry.firing_order = {list(self.firing_order)}: must be a permutation of "
                            f"1..{self.cylinders} (geometry.cylinders = {self.cylinders})")
        if self.strokes not in (2, 4):
            raise SpecError(f"geometry.strokes = {self.strokes!r}: must be 2 or 4")
        self._check_banks()
        self._check_firing_angles()

    def _check_banks(self) -> None:
        if self.layout == "inline":
            if self.bank_angle is not None:
                raise SpecError(f"geometry.bank_angle_deg = {math.degrees(self.bank_angle):g}: only for "
                                f"layout = 'v' (layout is 'inline')")
            return
        if self.cylinders % 2 or self.bank_angle is None:
            raise SpecError(f"geometry.layout = 'v': needs an even number of cylinders (cylinders = "
                            f"{self.cylinders}) and geometry.bank_angle_deg"
                            + ("" if self.bank_angle is None else f" (given: {math.degrees(self.bank_angle):g})"))

    def _check_firing_angles(self) -> None:
        """Explicit firing angles: cylinder 1 at 0, distinct, in the firing order; shared pins: the bank offset."""
        period = CycleGrid(n_samples=8, strokes=self.strokes).period
        if self.given_firing_angles is not None:
            angles = [round(math.degrees(a), 9) for a in self.given_firing_angles]
            if len(angles) != self.cylinders or angles[0] != 0.0 or len(set(angles)) != len(angles) or \
                    max(angles) >= math.degrees(period):
                raise SpecError(f"geometry.firing_angles_deg = {angles}: needs {self.cylinders} distinct angles "
                                f"(one per cylinder, cylinder 1 first at 0) below {math.degrees(period):g} deg")
            order = [k + 1 for k in sorted(range(self.cylinders), key=angles.__getitem__)]
            if order != list(self.firing_order):
                raise SpecError(f"geometry.firing_angles_deg = {angles} fire in the order {order}, but "
                                f"geometry.firing_order = {list(self.firing_order)}")
        if self.layout != "v" or self.crank_pins != "shared":
            return
        half = self.cylinders // 2
        pins = np.degrees(self.crank_pin_angles)
        for k in range(half):
            split = (pins[k + half] - pins[k] + 180.0) % 360.0 - 180.0
            if abs(split) > 1e-6:
                fired = math.degrees(self.firing_angles[k + half] - self.firing_angles[k]) % 360.0
                raise SpecError(
                    f"geometry: cylinders {k + 1} and {k + half + 1} share crank pin {k + 1} (crank_pins = "
                    f"'shared'), so cylinder {k + half + 1} reaches TDC bank_angle = "
                    f"{math.degrees(self.bank_angle):g} deg (mod 360) after cylinder {k + 1}; the firing angles "
                    f"put it {fired:g} deg (mod 360) after: give firing_angles_deg, another firing_order, or "
                    f"crank_pins = 'split'")

    @property
    def firing_angles(self) -> np.ndarray:
        """Firing TDC angle of each cylinder after cylinder 1's [rad] (z,): ``firing_angles_deg``, or evenly
        spaced over the cycle in the firing order (docs/design.md §2)."""
        if self.given_firing_angles is not None:
            return np.asarray(self.given_firing_angles, dtype=float)
        return CycleGrid(n_samples=8, strokes=self.strokes).firing_angles(self.firing_order)

    @property
    def banks(self) -> int:
        """Cylinder banks: 1 inline, 2 in a V."""
        return 2 if self.layout == "v" else 1

    @property
    def crank_throws(self) -> int:
        """Number of crank throws: one per cylinder inline, one per cylinder pair in a V."""
        return self.cylinders // 2 if self.layout == "v" else self.cylinders

    @property
    def throw_of_cylinder(self) -> np.ndarray:
        """Crank throw (0 = front) of each cylinder (z,): k inline, k mod z/2 in a V."""
        return np.arange(self.cylinders) % self.crank_throws

    @property
    def axis_angles(self) -> np.ndarray:
        """Angle of each cylinder axis from the engine's vertical y [rad] (z,), in the sense of rotation:
        0 inline; −β/2 for bank A and +β/2 for bank B of a V (Taylor 1985 Vol. 2 ch. 8)."""
        if self.layout != "v":
            return np.zeros(self.cylinders)
        half = self.cylinders // 2
        return np.repeat([-0.5 * self.bank_angle, 0.5 * self.bank_angle], half)

    @property
    def crank_pin_angles(self) -> np.ndarray:
        """Angle of each cylinder's crank pin behind cylinder 1's [rad] in [0, 2π) (z,): TDC of cylinder k
        is where its pin lies on its own axis, δ_k = φ_k − (γ_k − γ_1) mod 2π (φ firing, γ axis angle)."""
        gamma = self.axis_angles
        return np.mod(self.firing_angles - (gamma - gamma[0]), 2.0 * math.pi)

    @property
    def crank_radius(self) -> float:
        """Crank radius r = S/2 [m]."""
        return 0.5 * self.stroke

    @property
    def piston_area(self) -> float:
        """Piston crown area π B²/4 [m²]."""
        return 0.25 * math.pi * self.bore**2

    @property
    def tdc_axis_angle(self) -> float:
        """Crank angle from the cylinder axis at TDC: −asin(e/(l + r)) [rad] (0 without offset)."""
        e, L, r = self.pin_offset, self.rod_length, self.crank_radius
        return -backend.namespace(e, L, r).asin(e / (L + r))

    @property
    def bdc_angle(self) -> float:
        """Crank angle of BDC after TDC: π − asin(e/(l − r)) + asin(e/(l + r)) [rad] (π without offset)."""
        L, r, e = self.rod_length, self.crank_radius, self.pin_offset
        xp = backend.namespace(L, r, e)
        return math.pi - xp.asin(e / (L - r)) + xp.asin(e / (L + r))

    @property
    def piston_travel(self) -> float:
        """TDC-to-BDC piston travel √((l+r)² − e²) − √((l−r)² − e²) [m] (= stroke without offset)."""
        L, r, e = self.rod_length, self.crank_radius, self.pin_offset
        xp = backend.namespace(L, r, e)
        return xp.sqrt((L + r) ** 2 - e**2) - xp.sqrt((L - r) ** 2 - e**2)

    @property
    def swept_volume(self) -> float:
        """Swept volume of one cylinder, piston area × piston travel [m³] (Heywood 1988 §2.2)."""
        return self.piston_area * self.piston_travel

    @property
    def clearance_volume(self) -> float:
        """Clearance volume V_s/(r_c − 1) [m³] (Heywood 1988 §2.2)."""
        return self.swept_volume / (self.compression_ratio - 1.0)

    @property
    def displacement(self) -> float:
        """Engine displacement z·V_s [m³]."""
        return self.cylinders * self.swept_volume


@dataclass(frozen=True)
class SliderKinematics:
    """Per-angle kinematics of one crank slider; every field has the shape of ``theta``."""

    position: Any              #: piston distance from TDC [m], ≥ 0
    velocity: Any              #: d(position)/dt [m/s], positive toward BDC
    acceleration: Any          #: d²(position)/dt² [m/s²], positive toward BDC
    rod_angle: Any             #: φ from the cylinder axis [rad], positive with the pin on the thrust side
    rod_angular_velocity: Any  #: dφ/dt [rad/s]
    volume: Any                #: cylinder volume V_c + A·position [m³]
    dvolume_dtheta: Any        #: dV/dθ [m³/rad]


def as_backend(x, name: str, symbolic: bool):
    """``x`` as a finite float numpy array, or as DM (1-D → column) when the computation is symbolic.

    Numeric input with NaN/inf raises `DataError` naming ``name``; symbolic input passes through.
    """
    if backend.is_symbolic(x):
        return x
    backend.check_input(x, name, rule="finite")
    arr = backend.to_numpy(x)
    if not symbolic:
        return arr
    if arr.ndim == 0:
        return float(arr)
    if arr.ndim > 2:
        raise DataError(f"{name}: shape {arr.shape}; a CasADi computation takes at most 2-D arrays")
    return ca.DM(arr.reshape(-1, 1) if arr.ndim == 1 else arr)


def check_speed(omega, symbolic: bool):
    """Crank speed ω [rad/s]: a scalar ≥ 0 (float) or a 1×1 CasADi symbol."""
    if backend.is_symbolic(omega):
        if omega.shape != (1, 1):
            raise DataError(f"omega: shape {omega.shape}; must be a scalar (constant crank speed)")
        return omega
    value = as_backend(omega, "omega", symbolic=False)
    if value.size != 1 or not value.item() >= 0:
        raise DataError(f"omega = {omega!r}: must be a scalar crank speed >= 0 rad/s")
    return float(value.item())


def crank_terms(geom: Geometry, theta, xp) -> dict:
    """Position and its crank-angle derivatives (per rad of crank, not per s) at ``theta`` from TDC.

    With s = e + r sin θ_a and q = √(l² − s²) (q = l cos φ > 0 by the geometry check):
    y_pin(θ) = r cos θ_a + q, position x = y_pin(TDC) − y_pin, x' = r sin θ_a + s s'/q,
    x'' = r cos θ_a + (s'² + s s'')/q + (s s')²/q³ with s' = r cos θ_a, s'' = −r sin θ_a
    (offset crank-slider; Heywood 1988 §2.2 at e = 0).
    """
    r, L, e = geom.crank_radius, geom.rod_length, geom.pin_offset
    theta_a = theta + geom.tdc_axis_angle
    sin_a, cos_a = xp.sin(theta_a), xp.cos(theta_a)
    s = e + r * sin_a
    ds, dds = r * cos_a, -r * sin_a
    q = xp.sqrt(L**2 - s * s)
    y_tdc = backend.namespace(L, r, e).sqrt((L + r) ** 2 - e**2)
    return {
        "sin_a": sin_a, "cos_a": cos_a,
        "x": y_tdc - r * cos_a - q,
        "dx": r * sin_a + s * ds / q,
        "ddx": r * cos_a + (ds * ds + s * dds) / q + (s * ds) ** 2 / q**3,
        "phi": xp.atan2(s, q),
        "dphi": ds / q,
        "tan_phi": s / q,
        "sec_phi": L / q,
    }


def kinematics_from_terms(geom: Geometry, terms: dict, omega) -> SliderKinematics:
    """`SliderKinematics` from `crank_terms` at constant speed ``omega`` [rad/s] (v = ω x', a = ω² x'')."""
    area = geom.piston_area
    return SliderKinematics(
        position=terms["x"],
        velocity=omega * terms["dx"],
        acceleration=omega**2 * terms["ddx"],
        rod_angle=terms["phi"],
        rod_angular_velocity=omega * terms["dphi"],
        volume=geom.clearance_volume + area * terms["x"],
        dvolume_dtheta=area * terms["dx"],
    )


def crank_slider(geom: Geometry, theta, omega) -> SliderKinematics:
    """Exact crank-slider kinematics at crank angle ``theta`` [rad] from this cylinder's TDC, speed ``omega``.

    ``theta``: numpy array of any shape, or CasADi SX/MX; ``omega`` [rad/s]: scalar (constant speed).
    Numpy in → numpy out (shape of theta); symbolic in → CasADi expressions (1-D numpy becomes a column).
    Velocity = ω x', acceleration = ω² x'' (constant speed), dφ/dt = ω r cos θ_a / (l cos φ).
    """
    xp = backend.namespace(theta, omega)
    symbolic = xp is backend.CA
    theta = as_backend(theta, "theta", symbolic)
    omega = check_speed(omega, symbolic)
    return kinematics_from_terms(geom, crank_terms(geom, theta, xp), omega)


def cylinder_volume(geom: Geometry, theta):
    """Cylinder volume V(θ) = V_c + (πB²/4)·x(θ) [m³] (Heywood 1988 §2.2, with pin offset)."""
    xp = backend.namespace(theta)
    symbolic = xp is backend.CA
    theta = as_backend(theta, "theta", symbolic)
    return geom.clearance_volume + geom.piston_area * crank_terms(geom, theta, xp)["x"]
