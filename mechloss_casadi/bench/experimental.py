"""The experimental mechanical losses of bench data: [T18 Eq. 1] rearranged.

The paper's mechanical losses are what separates the net indicated power (pumping included in the cycle)
from the brake power, so

    (N_fr + N_a)_exp = N_i,net − N_e,   N_i,net = Σ_k imep_k · V_s · n_c,   N_e = ω · M_e,

with n_c = ω/(2π) · 2/strokes cycles per second, imep_k the net IMEP ∮ p dV / V_s of cylinder k over the
whole cycle (Heywood 1988, "Internal Combustion Engine Fundamentals", §2.4) and M_e the brake torque;
this is the left-hand side of [T18 Eq. 65].
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import backend
from ..cycle import CycleGrid, cycles_per_second
from ..engine.kinematics import Geometry
from ..engine.pressure import imep as _imep

if TYPE_CHECKING:
    from .data import BenchData


def own_frame(geometry: Geometry, grid: CycleGrid, traces: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Engine-frame traces (points, n, z) → each cylinder relative to its own firing TDC (or back)."""
    return grid.own_frame(traces, geometry.firing_angles, inverse)


def imep_of_traces(geometry: Geometry, grid: CycleGrid, traces: np.ndarray) -> np.ndarray:
    """Net IMEP [Pa] of engine-frame traces (points, n, z) → (points, z), via `engine.pressure.imep`."""
    own = own_frame(geometry, grid, np.asarray(traces, dtype=float))
    points, n, z = own.shape
    columns = np.moveaxis(own, 0, 1).reshape(n, points * z)
    return np.asarray(_imep(geometry, grid.alpha, columns), dtype=float).reshape(points, z)


def indicated_power(geometry: Geometry, grid: CycleGrid, traces: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Net indicated power N_i,net = Σ_k imep_k V_s n_c of all cylinders [W] per point (n_c cycles per second,
    `cycle.cycles_per_second`); engine-frame traces (points, n, z) [Pa], ω (points,) [rad/s]."""
    omega = np.asarray(omega, dtype=float).reshape(-1)
    backend.check_input(omega, "speed [rad/s]")
    return (imep_of_traces(geometry, grid, traces).sum(axis=1) * geometry.swept_volume
            * cycles_per_second(omega, geometry.strokes))


def loss_power(bench: BenchData) -> np.ndarray:
    """(N_fr + N_a)_exp = N_i,net − N_e [W] per point, the left side of [T18 Eq. 65]."""
    return backend.finite(bench.indicated_power() - bench.brake_power(), "experimental_loss_power")


def loss_sigma(bench: BenchData) -> np.ndarray:
    """1-sigma of N_i,net − N_e [W]: speed, torque and (fully correlated) cylinder pressure errors.

    First-order propagation (GUM, JCGM 100:2008 §5.1): ∂/∂ω = N_i/ω − M_e, ∂/∂M_e = −ω, and a relative
    pressure error scales N_i.
    """
    n_i, omega = bench.indicated_power(), bench.omega
    torque = bench.points["torque"].to_numpy(dtype=float)
    p_sigma = bench.uncertainty.get("p_cyl")
    s_p = p_sigma.of(n_i) if p_sigma is not None and p_sigma.relative else np.zeros_like(n_i)
    terms = ((n_i / omega - torque) * bench.sigma("speed"), omega * bench.sigma("torque"), s_p)
    return np.sqrt(sum(t**2 for t in terms))
