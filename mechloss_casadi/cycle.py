"""Crank-angle grid and cycle averaging.

Crank angle α [rad] is 0 at firing TDC of cylinder 1; a 4-stroke cycle spans Θ = 4π, a 2-stroke 2π.
The grid is uniform and periodic (α_k = k·Θ/N, k = 0..N−1), so the cycle mean (1/Θ)∮ y dα is the
rectangle rule, which is spectrally accurate for smooth periodic integrands (Trefethen & Weideman,
SIAM Review 56 (2014) 385) — the power convention of docs/errata.md #1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import SpecError, check_count


def cycles_per_second(speed, strokes: int):
    """Engine cycles per second at crank speed ``speed`` [rad/s]: ω/(2π)·2/strokes, one cycle per two
    revolutions of a 4-stroke and per revolution of a 2-stroke (Heywood 1988 §2.7); numpy or CasADi."""
    if strokes not in (2, 4):
        raise SpecError(f"strokes = {strokes!r}: must be 2 or 4")
    return speed / (2.0 * math.pi) * 2.0 / strokes


@dataclass(frozen=True)
class CycleGrid:
    """Uniform periodic crank-angle grid of ``n_samples`` points over one cycle of ``strokes`` strokes."""

    n_samples: int = 720
    strokes: int = 4

    def __post_init__(self):
        if self.strokes not in (2, 4):
            raise SpecError(f"strokes = {self.strokes!r}: must be 2 or 4")
        # numpy integers -> int (CasADi slicing needs int)
        object.__setattr__(self, "n_samples", check_count(self.n_samples, "n_samples", 8, SpecError))

    @property
    def period(self) -> float:
        """Cycle length Θ [rad]: 4π for a 4-stroke, 2π for a 2-stroke."""
        return 2.0 * math.pi * self.strokes / 2

    @property
    def step(self) -> float:
        """Grid step Δα [rad]."""
        return self.period / self.n_samples

    @property
    def alpha(self) -> np.ndarray:
        """Crank angles α_k [rad], shape (n_samples,)."""
        return np.arange(self.n_samples) * self.step

    @property
    def cam_ratio(self) -> float:
        """Cam to crank speed ratio: 1/2 for a 4-stroke, 1 for a 2-stroke [T18 App. A.2]."""
        return 2.0 / self.strokes

    def mean(self, values):
        """Cycle average (1/Θ)∮ y dα of samples along the first axis (numpy or CasADi column)."""
        if isinstance(values, ca.SX | ca.MX | ca.DM):
            return ca.sum1(values) / self.n_samples
        return np.mean(np.asarray(values), axis=0)

    def firing_angles(self, firing_order: tuple[int, ...]) -> np.ndarray:
        """Firing TDC angle [rad] of each cylinder (1-based order), evenly spaced over the cycle."""
        z = len(firing_order)
        if z == 0 or sorted(firing_order) != list(range(1, z + 1)):
            raise SpecError(f"firing_order = {list(firing_order)}: must be a permutation of 1..{z}")
        angles = np.empty(z)
        for slot, cylinder in enumerate(firing_order):
            angles[cylinder - 1] = slot * self.period / z
        return angles

    def shift_samples(self, angle: float) -> int:
        """Number of grid samples equal to ``angle`` [rad]; raises unless it is a whole number."""
        k = angle / self.step
        if abs(k - round(k)) > 1e-9:
            raise SpecError(f"angle {math.degrees(angle):.6g} deg is not a multiple of the grid step "
                            f"{math.degrees(self.step):.6g} deg; choose n_samples so that it is")
        return int(np.rint(k)) % self.n_samples

    def own_frame(self, traces, angles, inverse: bool = False):
        """Engine-frame traces, column k of a cylinder firing ``angles[k]`` [rad] after cylinder 1, as each
        cylinder's own frame (its firing TDC at α = 0: y_k(α + angles[k])), or back with ``inverse``; numpy
        (..., n, z) with the samples on the second-last axis, or CasADi (n, z)."""
        sign = 1.0 if inverse else -1.0
        if isinstance(traces, ca.SX | ca.MX | ca.DM):
            return ca.horzcat(*[self.delay(traces[:, k], sign * float(a)) for k, a in enumerate(angles)])
        arr = np.asarray(traces)
        return np.stack([np.roll(arr[..., k], self.shift_samples(sign * float(a)), axis=-1)
                         for k, a in enumerate(angles)], axis=-1)

    def delay(self, values, angle: float):
        """Trace of a cylinder that fires ``angle`` [rad] after cylinder 1: y_k(α) = y_1(α − angle)."""
        k = self.shift_samples(angle)
        if k == 0:
            return values
        if isinstance(values, ca.SX | ca.MX | ca.DM):
            n = self.n_samples
            return ca.vertcat(values[n - k:, :], values[: n - k, :])
        return np.roll(np.asarray(values), k, axis=0)
