"""Crank mechanism of 4 cylinders × 720 samples: kinematics + dynamics + main-bearing split.

Baseline: the same physics hand-written in vectorised numpy, as a competent user would write it for a
zero-offset crank slider (Heywood 1988 §2.2 closed forms, exact |F|). Candidates: this package's numpy
path and the package's formulas as CasADi Functions (MX and SX graphs built once, VM evaluation on
numeric input, outputs converted to numpy). A second case maps over 16 operating points.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from benchmarks import Case
from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.engine.dynamics import Masses, main_bearing_loads
from mechloss_casadi.engine.kinematics import Geometry
from mechloss_casadi.zero_copy import ZeroCopy

GEOM = Geometry.from_table({})
MASSES = Masses.from_table({})
GRID = CycleGrid(n_samples=720)
TDC = GRID.firing_angles(GEOM.firing_order)
#: per output (velocity, side force, crank-pin load, main load): the kinematics and the side force are the
#: same closed forms (rounding only); the regularised |F| (w = 1 N) differs from the exact norm by < 1 N
RTOL = (1e-12, 1e-12, 1e-3, 1e-3)


def firing_pressure(theta, peak: float = 120e5):
    """Synthetic firing trace [Pa] on angles from each cylinder's firing TDC: 1 bar + a Gaussian peak."""
    wrapped = np.angle(np.exp(1j * theta))
    return 1e5 + peak * np.cos(0.25 * theta) ** 2 * np.exp(-(((wrapped - math.radians(8)) / 0.35) ** 2))


def handwritten(alpha, omega, p, geom=GEOM, masses=MASSES, p0=1e5):
    """Zero-offset crank slider in plain numpy; broadcasts over leading axes of ``omega`` and ``p``."""
    r, lam = geom.crank_radius, geom.crank_radius / geom.rod_length
    theta = alpha[:, None] - TDC[None, :]
    s, c = np.sin(theta), np.cos(theta)
    root = np.sqrt(1.0 - (lam * s) ** 2)
    velocity = r * omega * (s + lam * s * c / root)
    accel = r * omega**2 * (c + lam * (c * c - s * s) / root + lam**3 * (s * c) ** 2 / root**3)
    piston = (p - p0) * geom.piston_area - masses.reciprocating * accel
    side = piston * lam * s / root
    centrifugal = masses.rotating * r * omega**2
    pin_x, pin_y = -side - centrifugal * s, -piston + centrifugal * c
    main_x = np.zeros((*pin_x.shape[:-1], pin_x.shape[-1] + 1))
    main_y = np.zeros_like(main_x)
    for main, pin in ((main_x, pin_x), (main_y, pin_y)):
        main[..., :-1] += 0.5 * pin
        main[..., 1:] += 0.5 * pin
    return velocity, side, np.hypot(pin_x, pin_y), np.hypot(main_x, main_y)


def package_numpy(alpha, omega, p):
    loads = main_bearing_loads(GEOM, MASSES, alpha, omega, p)
    cyl = loads.cylinders
    return cyl.kinematics.velocity, cyl.side_force, cyl.crank_pin_load, loads.main_load


def casadi_function(kind, alpha):
    """(Function, build seconds): (p (n, z), ω) → velocity, side force, crank-pin load, main load."""
    start = time.perf_counter()
    p, w = kind.sym("p", alpha.size, GEOM.cylinders), kind.sym("omega")
    fun = ca.Function("mechanism", [p, w], list(package_numpy(alpha, w, p)))
    return fun, time.perf_counter() - start


def _full(outputs):
    return [o.full() for o in outputs]


class Buffered:
    """Zero-copy evaluation through ``Function.buffer()`` (`mechloss_casadi.zero_copy.ZeroCopy`, what the package's
    numeric calls use), called with positional inputs → the list of outputs (numpy copies)."""

    def __init__(self, fun: ca.Function):
        self._call, self._names = ZeroCopy(fun), (fun.name_in(), fun.name_out())

    def __call__(self, *inputs) -> list[np.ndarray]:
        out = self._call(**dict(zip(self._names[0], inputs, strict=True)))
        return [out[name] for name in self._names[1]]


def single_point_case() -> Case:
    alpha, omega = GRID.alpha, 4000 * math.pi / 30
    p = firing_pressure(alpha[:, None] - TDC[None, :])
    f_mx, t_mx = casadi_function(ca.MX, alpha)
    f_sx, t_sx = casadi_function(ca.SX, alpha)
    b_mx, b_sx = Buffered(f_mx), Buffered(f_sx)
    return Case(
        name="mechanism_4cyl_720",
        description="velocity, side force, crank-pin and main-bearing loads; 4 cyl × 720 samples, 4000 rpm",
        baseline_name="numpy hand-written",
        baseline=lambda: handwritten(alpha, omega, p),
        candidates={
            "mechloss numpy path": lambda: package_numpy(alpha, omega, p),
            "CasADi MX Function (VM)": lambda: _full(f_mx(p, omega)),
            "CasADi SX Function (VM)": lambda: _full(f_sx(p, omega)),
            "CasADi MX Function.buffer (VM, zero-copy)": lambda: b_mx(p, omega),
            "CasADi SX Function.buffer (VM, zero-copy)": lambda: b_sx(p, omega),
        },
        rtol=RTOL,
        notes=[f"graph build + Function: MX {t_mx * 1e3:.0f} ms, SX {t_sx * 1e3:.0f} ms (once per engine)",
               "a plain Function call converts numpy -> DM and DM -> numpy (most of its time); "
               "`Function.buffer()` binds numpy memory once and each call only copies the inputs in"],
    )


def map_case(points: int = 16) -> Case:
    alpha = GRID.alpha
    omega = np.linspace(1000, 4000, points) * math.pi / 30
    peaks = np.linspace(40e5, 160e5, points)
    theta = alpha[:, None] - TDC[None, :]
    p = np.stack([firing_pressure(theta, peak) for peak in peaks])  # (m, n, z)
    f_mx, t_mx = casadi_function(ca.MX, alpha)
    serial, threads = f_mx.map(points, "serial"), f_mx.map(points, "thread", 2)
    p_wide = np.concatenate(list(p), axis=1)  # (n, z·m): point j in columns j·z … j·z + z − 1

    def per_point(outputs):  # (n, k·m) -> (m, n, k)
        return [np.asarray(o).reshape(alpha.size, points, -1).transpose(1, 0, 2) for o in outputs]

    def mapped(fun):
        return lambda: per_point(_full(fun(p_wide, omega)))

    def mapped_buffer(fun):
        call = Buffered(fun)
        return lambda: per_point(call(p_wide, omega))

    def loop_numpy():
        outs = [package_numpy(alpha, w, pj) for w, pj in zip(omega, p, strict=True)]
        return [np.stack(o) for o in zip(*outs, strict=True)]

    return Case(
        name=f"mechanism_map_{points}_points",
        description=f"the same outputs at {points} operating points (1000-4000 rpm, 40-160 bar peaks)",
        baseline_name="numpy hand-written, broadcast over points",
        baseline=lambda: handwritten(alpha, omega[:, None, None], p),
        candidates={
            "mechloss numpy path, loop over points": loop_numpy,
            "CasADi MX map serial": mapped(serial),
            "CasADi MX map thread(2)": mapped(threads),
            "CasADi MX map serial, buffer": mapped_buffer(serial),
            "CasADi MX map thread(2), buffer": mapped_buffer(threads),
        },
        rtol=RTOL,
        notes=[f"graph build {t_mx * 1e3:.0f} ms; map(..., 'thread', 2) on {points} points"],
    )


def cases() -> list[Case]:
    return [single_point_case(), map_case()]
