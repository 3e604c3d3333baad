"""Crank-slider dynamics: gas and inertia forces, skirt side force, crank-pin and main-bearing loads.

Quasi-static force balance at constant crank speed, friction and gravity neglected, two-mass rod model
(small-end share reciprocates with the piston, the rest rotates with the crank pin). Frame and angles as in
`kinematics` (x toward the thrust side, y from the crank centre toward the head). Signs:

- ``gas_force``, ``inertia_force``, ``piston_force``: along the cylinder axis, positive toward the crank.
- ``rod_force``: positive in compression. ``side_force``: force of the piston skirt on the liner, positive
  toward the thrust side.
- ``crank_pin_x/_y``: force of the rod's big end on the crank pin in the engine frame (includes the
  rotating rod mass's centrifugal force m_rot·r·ω² along the crank). ``main_x/_y``: force of the crankshaft
  on each main bearing; crank webs and counterweights are not included (their inertia is the crank
  designer's choice and [T18] does not give it).
- ``torque``: crankshaft torque delivered by the cylinder [N·m], positive in the direction of rotation.

[T18] takes these loads from "the dynamic analysis of the engine mechanism" (its ref. [36]); the main
bearings share the crank-pin force as in [T18] Fig. 6 (each takes half the force of each adjacent
crank throw, after its ref. [39]).

V engines (`Geometry.layout = "v"`, docs/design.md §7): each cylinder's slider is solved in its own frame
(y along its axis, tilted by γ_k = ∓β/2 from the engine's vertical) and its crank-pin force rotated into the
engine frame, F = R(γ_k)·F_own; the two rods of a throw (cylinders k and k + z/2, side by side on a shared
pin or on split pins) each load their own big-end bearing, and the throw's force is the sum of both, split
half and half onto the mains either side (Taylor 1985, The Internal-Combustion Engine in Theory and
Practice, Vol. 2, ch. 8: the forces of a V are those of its banks' single-cylinder mechanisms added in the
engine frame).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .. import backend
from ..errors import DataError
from ..schema import Section, param
from ..smooth import WIDTHS
from .kinematics import (
    Geometry,
    SliderKinematics,
    as_backend,
    check_speed,
    crank_terms,
    kinematics_from_terms,
)

_MASS_SOURCE = "assumption: typical for a 75 mm bore passenger-car diesel (the paper gives no masses)"


@dataclass(frozen=True)
class Masses(Section):
    """Moving masses of one cylinder's crank slider (SI attributes, gram TOML keys)."""

    table = "masses"

    piston: float = param("piston_g", 380.0, gt=0, plausible=(30.0, 150000.0),
                          doc="piston without pin and rings", source=_MASS_SOURCE)
    pin: float = param("pin_g", 120.0, ge=0, plausible=(3.0, 50000.0),
                       doc="piston pin with circlips", source=_MASS_SOURCE)
    rings: float = param("rings_g", 25.0, ge=0, plausible=(1.0, 10000.0), doc="ring pack", source=_MASS_SOURCE)
    rod: float = param("rod_g", 550.0, gt=0, plausible=(50.0, 300000.0),
                       doc="connecting rod with bearing shells and bolts",
                       source=_MASS_SOURCE)
    rod_small_end_fraction: float = param(
        "rod_small_end_fraction", 1.0 / 3.0, ge=0, le=1,
        plausible=(0.15, 0.5), doc="share of the rod mass lumped at the small end (reciprocating); the rest rotates",
        source="assumption: usual two-mass rod equivalence, about 1/3 at the small end "
               "(e.g. Taylor 1985, The Internal-Combustion Engine in Theory and Practice, Vol. 2)")

    @property
    def reciprocating(self) -> float:
        """Reciprocating mass m_rec = piston + pin + rings + f_se·rod [kg]."""
        return self.piston + self.pin + self.rings + self.rod_small_end_fraction * self.rod

    @property
    def rotating(self) -> float:
        """Rotating rod mass at the crank pin m_rot = (1 − f_se)·rod [kg]."""
        return (1.0 - self.rod_small_end_fraction) * self.rod


@dataclass(frozen=True)
class CylinderForces:
    """Per-angle forces of one crank slider [N] (and torque [N·m]); every field has the shape of theta."""

    kinematics: SliderKinematics
    gas_force: Any        #: (p − p_crankcase)·A, toward the crank
    inertia_force: Any    #: −m_rec·a (d'Alembert), toward the crank
    piston_force: Any     #: gas + inertia, toward the crank
    rod_force: Any        #: piston_force / cos φ, compression positive
    side_force: Any       #: piston_force·tan φ, skirt on liner, thrust side positive
    crank_pin_x: Any      #: big end on crank pin, engine x
    crank_pin_y: Any      #: big end on crank pin, engine y
    crank_pin_load: Any   #: |crank-pin force| (regularised, see `load_magnitude`)
    torque: Any           #: piston_force·dx/dθ [N·m]


@dataclass(frozen=True)
class BearingLoads:
    """Loads of an engine: ``cylinders`` fields are (n, z), ``main_*`` are (n, throws + 1) (front first)."""

    cylinders: CylinderForces
    main_x: Any           #: crankshaft on main bearing j, engine x [N]
    main_y: Any           #: crankshaft on main bearing j, engine y [N]
    main_load: Any        #: |main-bearing force| [N] (regularised, see `load_magnitude`)

    @property
    def crank_pin_x(self):
        """Crank-pin force x of each cylinder (n, z) [N]."""
        return self.cylinders.crank_pin_x

    @property
    def crank_pin_y(self):
        """Crank-pin force y of each cylinder (n, z) [N]."""
        return self.cylinders.crank_pin_y

    @property
    def crank_pin_load(self):
        """Crank-pin load magnitude of each cylinder (n, z) [N]."""
        return self.cylinders.crank_pin_load


def load_magnitude(fx, fy, xp, width: float = WIDTHS.force):
    """|F| ≈ √(F_x² + F_y² + w²) [N]: smooth (docs/design.md §3), ≥ w, error ≤ w at 0 and ≈ w²/(2|F|) far from 0."""
    return xp.sqrt(fx * fx + fy * fy + width * width)


def _check_shapes(theta, p_gas, symbolic: bool) -> None:
    if symbolic:
        shapes = {tuple(x.shape) for x in (theta, p_gas) if not np.isscalar(x) and x.shape != (1, 1)}
        if len(shapes) > 1:
            raise DataError(f"p_gas shape {p_gas.shape} does not match theta shape {theta.shape}")
        return
    try:
        np.broadcast_shapes(np.shape(theta), np.shape(p_gas))
    except ValueError:
        raise DataError(f"p_gas shape {np.shape(p_gas)} does not broadcast to theta shape "
                        f"{np.shape(theta)}") from None
    backend.check_input(p_gas, "p_gas (absolute pressure) [Pa]", rule="nonnegative")


def _forces(geom: Geometry, masses: Masses, theta, omega, p_gas, p_crankcase, xp) -> CylinderForces:
    t = crank_terms(geom, theta, xp)
    kin = kinematics_from_terms(geom, t, omega)
    gas = (p_gas - p_crankcase) * geom.piston_area
    inertia = -masses.reciprocating * kin.acceleration
    piston = gas + inertia
    side = piston * t["tan_phi"]
    centrifugal = masses.rotating * geom.crank_radius * omega**2
    pin_x = -side - centrifugal * t["sin_a"]
    pin_y = -piston + centrifugal * t["cos_a"]
    return CylinderForces(
        kinematics=kin, gas_force=gas, inertia_force=inertia, piston_force=piston,
        rod_force=piston * t["sec_phi"], side_force=side, crank_pin_x=pin_x, crank_pin_y=pin_y,
        crank_pin_load=load_magnitude(pin_x, pin_y, xp), torque=piston * t["dx"])


def cylinder_forces(geom: Geometry, masses: Masses, theta, omega, p_gas, p_crankcase: float = 1e5
                    ) -> CylinderForces:
    """Forces of one crank slider at ``theta`` [rad from TDC], speed ``omega`` [rad/s], gas pressure [Pa].

    ``p_gas``: absolute cylinder pressure, shape of theta (or scalar); ``p_crankcase`` [Pa] acts under the
    piston. Numpy in → numpy out; any CasADi input → CasADi expressions (1-D numpy becomes a column).
    """
    xp = backend.namespace(theta, omega, p_gas, p_crankcase)
    symbolic = xp is backend.CA
    theta = as_backend(theta, "theta", symbolic)
    p_gas = as_backend(p_gas, "p_gas", symbolic)
    p_crankcase = as_backend(p_crankcase, "p_crankcase", symbolic)
    _check_shapes(theta, p_gas, symbolic)
    return _forces(geom, masses, theta, check_speed(omega, symbolic), p_gas, p_crankcase, xp)


def main_bearing_split(throws) -> np.ndarray:
    """(z, T + 1) matrix S with S[k, t] = S[k, t + 1] = ½ for cylinder k on crank throw t: main loads =
    crank-pin loads · S ([T18] Fig. 6). ``throws``: the throw of each cylinder (z,), or z for an inline engine."""
    throws = np.arange(throws) if np.ndim(throws) == 0 else np.asarray(throws, dtype=int)
    split = np.zeros((throws.size, throws.max() + 2))
    idx = np.arange(throws.size)
    split[idx, throws] = split[idx, throws + 1] = 0.5
    return split


def to_engine_frame(geom: Geometry, fx, fy, xp):
    """Forces (n, z) in each cylinder's own frame → engine frame: R(γ_k)·(f_x, f_y), γ_k = `Geometry.axis_angles`
    (the crank turns from +y toward −x, so a cylinder axis at γ points along (−sin γ, cos γ))."""
    gamma = geom.axis_angles
    if not np.any(gamma):
        return fx, fy
    cos, sin = np.cos(gamma)[None, :], np.sin(gamma)[None, :]
    if xp is backend.CA:
        rows = fx.shape[0]
        cos, sin = ca.repmat(ca.DM(cos), rows, 1), ca.repmat(ca.DM(sin), rows, 1)
    return cos * fx - sin * fy, sin * fx + cos * fy


def cylinder_angles(geom: Geometry, alpha, symbolic: bool):
    """(n, z) crank angle of each cylinder from its own firing TDC: θ_k = α − α_TDC,k [rad]."""
    tdc = geom.firing_angles
    if backend.is_symbolic(alpha):
        if alpha.shape[1] != 1:
            raise DataError(f"alpha: shape {alpha.shape}; must be a column of engine crank angles")
        return backend.tile_columns(alpha, len(tdc)) - ca.repmat(ca.DM(tdc).T, alpha.shape[0], 1)
    alpha = as_backend(alpha, "alpha", symbolic=False)
    if alpha.ndim != 1:
        raise DataError(f"alpha: shape {alpha.shape}; must be 1-D (n,) engine crank angles")
    theta = alpha[:, None] - tdc[None, :]
    return ca.DM(theta) if symbolic else theta


def main_bearing_loads(geom: Geometry, masses: Masses, alpha, omega, p_gas_cylinders,
                       p_crankcase: float = 1e5) -> BearingLoads:
    """Crank-pin (n, z) and main-bearing (n, throws + 1) loads of an inline or V engine [N].

    ``alpha`` (n,) [rad]: engine crank angle, 0 at firing TDC of cylinder 1; ``p_gas_cylinders`` (n, z)
    [Pa]: absolute pressure of cylinder k (column k − 1) on the engine angle. Crank-pin forces are in the
    engine frame (`to_engine_frame`); main bearing j (front = 0) takes half the force vector of throws j − 1
    and j ([T18] Fig. 6), so the main loads sum to the crank-pin loads. Numpy or CasADi (for example an MX
    (n, z) pressure input).
    """
    xp = backend.namespace(alpha, omega, p_gas_cylinders, p_crankcase)
    symbolic = xp is backend.CA
    theta = cylinder_angles(geom, alpha, symbolic)
    p_gas = as_backend(p_gas_cylinders, "p_gas_cylinders", symbolic)
    if tuple(p_gas.shape) != tuple(theta.shape):
        raise DataError(f"p_gas_cylinders: shape {tuple(p_gas.shape)}; expected (n, z) = "
                        f"{tuple(theta.shape)}")
    _check_shapes(theta, p_gas, symbolic)
    p_crankcase = as_backend(p_crankcase, "p_crankcase", symbolic)
    forces = _forces(geom, masses, theta, check_speed(omega, symbolic), p_gas, p_crankcase, xp)
    pin_x, pin_y = to_engine_frame(geom, forces.crank_pin_x, forces.crank_pin_y, xp)
    forces = dataclasses.replace(forces, crank_pin_x=pin_x, crank_pin_y=pin_y)
    split = main_bearing_split(geom.throw_of_cylinder)
    if symbolic:
        main_x, main_y = ca.mtimes(forces.crank_pin_x, split), ca.mtimes(forces.crank_pin_y, split)
    else:
        main_x, main_y = forces.crank_pin_x @ split, forces.crank_pin_y @ split
    return BearingLoads(cylinders=forces, main_x=main_x, main_y=main_y,
                        main_load=load_magnitude(main_x, main_y, xp))
