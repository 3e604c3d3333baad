"""Inter-ring pressures and blow-by: a labyrinth of two volumes and three ring-gap orifices.

Gas leaks from the cylinder through the top-ring gap into the volume V₂ (second land, between top and
second ring), through the second-ring gap into V₃ (third land) and through the oil-ring gap into the
crankcase (Namazian & Heywood 1982, SAE 820088, "Flow in the piston-cylinder-ring crevices of a
spark-ignition engine"). As there, the gas in the crevices is isothermal at the piston/liner temperature
and each gap is an isentropic compressible orifice (choked or unchoked, Heywood 1988, "Internal
Combustion Engine Fundamentals", App. C, Eqs C.8–C.9), flow area = ring end gap × radial clearance:

    dp₂/dt = R T/V₂ (ṁ₁ − ṁ₂),   dp₃/dt = R T/V₃ (ṁ₂ − ṁ₃).

This is a pre-processor of a measured or synthetic cylinder-pressure trace: it gives p_v2, p_v3 for
the ring normal forces [T18 Eq. 6] (the paper takes them from "a blow-by model", its ref. [36], which
it does not state — docs/errata.md #22). The periodic steady state is found by quasi-Newton shooting on the
start pressures, not by running many cycles until they settle: each iteration integrates one cycle with
classical RK4 at the grid step, and the Jacobian of the cycle map is updated by Broyden's rule from −I (the
start pressures are nearly forgotten within one cycle, so no finite differences are needed); a column leaves
the shooting once it is periodic. 128 map points: 7 cycles, 2 394 column-cycles instead of 4 096 with
finite differences in the first cycle and every column to the end (6.7 → 5.6 ms per point).
The orifice root is linearised for pressure ratios within 0.1 % of 1 (see `orifice_mass_flow`).
The cycle integration runs as generated C (`compiled`, `CYCLE_BLOCK` columns per call, cached on disk) where
a C compiler is present and ``MECHLOSS_COMPILED`` does not switch it off, else as a numpy loop over the
crank angles; the two agree to rounding (tests/test_blowby.py). 128 map points (one column each, `engine.traces`):
numpy 3.7 ms per point, generated C 1.1 ms (the library builds in about a second).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .. import backend
from .. import compiled as compiled_mod
from ..components.piston import PistonPack
from ..cycle import CycleGrid
from ..errors import CompilerError, DataError, SolverError
from ..schema import Section, param
from ..units import m3_per_s_to_lpm
from ..zero_copy import ZeroCopy

#: specific gas constant of the crevice gas [J/(kg K)]: air (8.314/0.02897); lean diesel combustion
#: products have a molar mass within ~1 % of air's, so R differs by about as much.
R_GAS = 287.0

_CLEARANCE_SRC = ("assumption: land-liner clearance under the ring gap, chosen so that the reference engine's "
                  "full-load blow-by is ≈ 18 l/min at 2000 rpm (the paper measured blow-by, Table 2, but gives no "
                  "ring-pack geometry)")


@dataclass(frozen=True)
class BlowBy(Section):
    """Ring-pack labyrinth (Namazian & Heywood 1982): volumes, gap clearances, gas state, crankcase."""

    table = "blowby"

    top_gap_clearance: float = param("top_gap_clearance_um", 600.0, gt=0, le=2000,
                                     plausible=(20.0, 1500.0),
                                     doc="radial clearance under the top-ring gap (flow area = top end gap × "
                                         "this)", source=_CLEARANCE_SRC)
    second_gap_clearance: float = param("second_gap_clearance_um", 250.0, gt=0, le=2000,
                                        plausible=(20.0, 1500.0),
                                        doc="radial clearance under the second-ring gap", source=_CLEARANCE_SRC)
    oil_gap_clearance: float = param("oil_gap_clearance_um", 300.0, gt=0, le=2000,
                                     plausible=(20.0, 1500.0),
                                     doc="radial clearance under the oil-ring gap", source=_CLEARANCE_SRC)
    volume_2: float = param("volume_2_cm3", 0.35, gt=0, plausible=(0.02, 50.0),
                            doc="volume between top and second ring V₂",
                            source="assumption: second land π D h_land c_land (4 mm × 0.25 mm, 0.24 cm³) + "
                                   "top-groove back volume (0.11 cm³), D = 75 mm")
    volume_3: float = param("volume_3_cm3", 0.50, gt=0, plausible=(0.02, 50.0),
                            doc="volume between second and oil ring V₃",
                            source="assumption: third land + second-groove back volume, D = 75 mm")
    discharge_coefficient: float = param("discharge_coefficient", 0.65, gt=0, le=1,
                                         plausible=(0.4, 1.0), option=True,
                                         doc="orifice discharge coefficient C_d of each gap",
                                         source="assumption: short sharp-edged slot")
    heat_capacity_ratio: float = param("heat_capacity_ratio", 1.4, gt=1, lt=1.7,
                                       plausible=(1.25, 1.45), option=True,
                                       doc="γ of the crevice gas (isentropic orifice)",
                                       source="air at 300–450 K (Heywood 1988 App. D)")
    gas_temperature: float = param("gas_temperature_degC", 150.0, gt=-273.15,
                                   plausible=(20.0, 400.0),
                                   doc="crevice gas temperature = piston/liner temperature (isothermal)",
                                   source="Namazian & Heywood 1982 (gas at wall temperature); 150 °C assumed "
                                          "for the ring zone of a diesel liner")
    crankcase_pressure: float = param("crankcase_pressure_bar", 1.0, gt=0,
                                      plausible=(0.5, 1.5),
                                      doc="absolute crankcase pressure", source="assumption: ventilated "
                                      "crankcase at ambient pressure")
    crankcase_temperature: float = param("crankcase_temperature_degC", 90.0, gt=-273.15,
                                         plausible=(20.0, 150.0),
                                         doc="crankcase gas temperature for the blow-by volume flow",
                                         source="assumption: ≈ oil sump temperature")

    def gap_areas(self, pack: PistonPack) -> tuple[float, float, float]:
        """Flow areas of the top, second and oil-ring gaps: end gap × radial clearance [m²]."""
        return (pack.top.end_gap * self.top_gap_clearance, pack.second.end_gap * self.second_gap_clearance,
                pack.oil.end_gap * self.oil_gap_clearance)


def orifice_mass_flow(p_a, p_b, area, temperature: float, discharge_coefficient: float,
                      gamma: float, gas_constant: float = R_GAS, linear_band: float = 1e-3):
    """Signed mass flow from a to b [kg/s] through an isentropic orifice (Heywood 1988 App. C, C.8–C.9).

    ṁ = C_d A p_up/√(R T) · ψ(r), ψ = √(2γ/(γ−1)·(r^(2/γ) − r^((γ+1)/γ))), r = p_down/p_up limited below by
    the critical ratio (2/(γ+1))^(γ/(γ−1)) (choked flow). For 1 − r < ``linear_band`` ψ is continued
    linearly to 0 at r = 1 (removes the infinite slope of the root, so the ODE is Lipschitz; it changes the
    flow only for pressure differences below 0.1 % of p_up). p [Pa] absolute arrays (numpy or CasADi), area
    [m²] (broadcasts), T [K] upstream temperature.
    """
    xp = backend.namespace(p_a, p_b)
    p_up, p_down = xp.fmax(p_a, p_b), xp.fmin(p_a, p_b)
    r_crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    ratio = p_down / p_up
    r = xp.fmax(xp.fmin(ratio, 1.0 - linear_band), r_crit)
    q = r ** (1.0 / gamma)                      # r^(2/γ) − r^((γ+1)/γ) = q (q − r)
    psi = xp.sqrt(2.0 * gamma / (gamma - 1.0) * q * (q - r))
    if linear_band > 0:
        psi = psi * xp.fmin((1.0 - ratio) / linear_band, 1.0)
    flow = (discharge_coefficient / math.sqrt(gas_constant * temperature)) * area * p_up * psi
    return flow * xp.sign(p_a - p_b)


@dataclass(frozen=True)
class BlowByResult:
    """Periodic steady state of the labyrinth (all per cylinder unless named total)."""

    p_v2: Any                  #: pressure between top and second ring [Pa], shape of p_cyl
    p_v3: Any                  #: pressure between second and oil ring [Pa], shape of p_cyl
    crankcase_mass_flow: Any   #: instantaneous ṁ₃ into the crankcase [kg/s], shape of p_cyl
    mass_flow: Any             #: cycle-mean blow-by ṁ₃ per cylinder [kg/s], (z,) or scalar
    top_ring_mass_flow: Any    #: cycle-mean ṁ₁ past the top ring per cylinder [kg/s] (= mass_flow at steady state)
    mass_flow_total: float     #: blow-by of the engine [kg/s]
    volume_flow_total: float   #: blow-by at crankcase p and T [m³/s]
    cycles: int                #: number of cycle integrations (quasi-Newton shooting iterations)
    periodicity_error: float   #: max |p(Θ) − p(0)| of the final cycle [Pa]

    @property
    def volume_flow_total_lpm(self) -> float:
        """Blow-by at crankcase conditions [l/min] (the unit of blow-by meters, [T18] Table 2)."""
        return float(m3_per_s_to_lpm(self.volume_flow_total))


def inter_ring_pressures(blowby: BlowBy, pack: PistonPack, p_cyl, omega, grid: CycleGrid,
                         tol: float = 1e-8, max_iterations: int = 20, compiled: str | bool = "auto") -> BlowByResult:
    """Inter-ring pressures p_v2, p_v3 and blow-by from a cylinder-pressure trace (periodic steady state).

    p_cyl [Pa] absolute, shape (n,) or (n, z) on ``grid``; omega crank speed [rad/s], a scalar or one per
    column (so several operating points can be stacked as columns); ``tol``: periodicity of the start
    pressures relative to each column's max p_cyl; ``compiled``: whether the cycle runs as generated C ("auto",
    True, False, as `EngineLossModel`'s; see `_compiled_cycle`). Raises `SolverError` if shooting does not converge.
    """
    p = _check_trace(p_cyl, grid)
    n, z = p.shape
    w = np.broadcast_to(np.asarray(omega, dtype=float), (z,)) if np.ndim(omega) <= 1 else None
    if w is None or w.shape != (z,) or not (np.isfinite(w).all() and (w > 0).all()):
        raise DataError(f"omega = {omega!r}: must be crank speed(s) > 0 rad/s, a scalar or one per column")
    scale = p.max(axis=0)
    p_cc = blowby.crankcase_pressure
    x = np.vstack([p_cc + 0.2 * (p.mean(axis=0) - p_cc), p_cc + 0.05 * (p.mean(axis=0) - p_cc)])  # (2, z)
    # jac (z, 2, 2) ≈ dΦ/dx − I of the cycle map Φ: −I to start (the start pressures are forgotten within a
    # cycle, |dΦ/dx| ≤ 0.2 on the reference map, so the first step is Φ(x)), then Broyden's updates
    jac = np.tile(-np.eye(2), (z, 1, 1))
    todo = np.arange(z)        # columns not yet periodic: only they are integrated again
    residual, step = np.zeros((2, z)), None
    traces, masses = [np.empty((n, z)) for _ in range(3)], np.empty((3, z))
    cycles = 0
    for _ in range(max_iterations):
        end, cycle_traces, masses[:, todo] = _cycle(blowby, pack, p[:, todo], w[todo], grid, x[:, todo], compiled)
        cycles += 1
        for whole, part in zip(traces, cycle_traces, strict=True):
            whole[:, todo] = part
        last, residual[:, todo] = residual[:, todo], end - x[:, todo]
        if step is not None:   # Broyden per column: J += (Δr − J Δx) Δxᵀ / (Δxᵀ Δx) (Dennis & Schnabel 1996, §8.1)
            dx, dr = step.T, (residual[:, todo] - last).T                                      # (k, 2)
            size = np.sum(dx * dx, axis=1)
            moved = size > (1e-12 * scale[todo]) ** 2
            change = (dr - np.einsum("zij,zj->zi", jac[todo], dx)) / np.where(moved, size, 1.0)[:, None]
            jac[todo] += np.where(moved[:, None, None], change[:, :, None] * dx[:, None, :], 0.0)
        todo = todo[~(np.abs(residual[:, todo]) < tol * scale[todo]).all(axis=0)]
        if todo.size == 0:
            break
        r = residual[:, todo]
        new = np.clip(x[:, todo] - np.linalg.solve(jac[todo], r.T[..., None])[..., 0].T, 0.5 * p_cc, scale[todo])
        step, x[:, todo] = new - x[:, todo], new
    else:
        raise SolverError(f"blow-by shooting did not reach a periodic state in {max_iterations} iterations "
                          f"(residual {np.abs(residual).max():.3g} Pa)", status="max_iterations")
    period = grid.period / w
    mean_out, mean_in = masses[2] / period, masses[0] / period
    rho_cc = p_cc / (R_GAS * blowby.crankcase_temperature)
    one = np.ndim(p_cyl) == 1
    trace = (lambda a: a[:, 0]) if one else (lambda a: a)
    mean = (lambda a: float(a[0])) if one else (lambda a: a)
    return BlowByResult(
        p_v2=trace(traces[0]), p_v3=trace(traces[1]), crankcase_mass_flow=trace(traces[2]),
        mass_flow=mean(mean_out), top_ring_mass_flow=mean(mean_in),
        mass_flow_total=float(mean_out.sum()), volume_flow_total=float(mean_out.sum() / rho_cc),
        cycles=cycles, periodicity_error=float(np.abs(residual).max()))


#: Columns (distinct traces of cylinders × points) of one compiled cycle call; the last block is padded.
CYCLE_BLOCK = 64


def _gains(blowby: BlowBy, inv_omega):
    """(5, k) factors of (ṁ₁ − ṁ₂, ṁ₂ − ṁ₃, ṁ₁, ṁ₂, ṁ₃) in d/dα of y: R T/V₂, R T/V₃, 1, 1, 1 over ω; ``inv_omega``
    1/ω [s/rad] row (numpy or CasADi)."""
    xp = backend.namespace(inv_omega)
    rt = R_GAS * blowby.gas_temperature
    return xp.vstack([rt / blowby.volume_2 * inv_omega, rt / blowby.volume_3 * inv_omega, *[inv_omega] * 3])


def _rate(blowby: BlowBy, pc, y, gains, area):
    """d/dα of y = (p₂, p₃, M₁, M₂, M₃) (5 rows, one column per trace; numpy or CasADi) with ṁ₁ (cylinder →
    V₂), ṁ₂ (V₂ → V₃), ṁ₃ (V₃ → crankcase) through the gaps ``area`` (3 rows like y's) [m²]; ``pc`` the cylinder
    pressure row [Pa], ``gains`` of `_gains`."""
    xp = backend.namespace(pc, y)
    up = xp.vstack([pc, y[0:2, :]])
    down = xp.vstack([y[0:2, :], 0.0 * pc + blowby.crankcase_pressure])
    m = orifice_mass_flow(up, down, area, blowby.gas_temperature, blowby.discharge_coefficient,
                          blowby.heat_capacity_ratio)
    return gains * xp.vstack([m[0:2, :] - m[1:3, :], m])


def _rk4_step(blowby: BlowBy, y, pa, pb, gains, area, h: float):
    """One classical RK4 step of `_rate` over the crank-angle step ``h`` [rad], p_cyl linear from ``pa`` to ``pb``."""
    pm = 0.5 * (pa + pb)
    k1 = _rate(blowby, pa, y, gains, area)
    k2 = _rate(blowby, pm, y + 0.5 * h * k1, gains, area)
    k3 = _rate(blowby, pm, y + 0.5 * h * k2, gains, area)
    k4 = _rate(blowby, pb, y + h * k3, gains, area)
    return y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _gap_columns(blowby: BlowBy, pack: PistonPack, k: int) -> np.ndarray:
    """The three gap areas [m²] as a (3, k) array, one column per trace."""
    return backend.tile_columns(np.array(blowby.gap_areas(pack)), k)


@functools.lru_cache(maxsize=8)
def _compiled_cycle(blowby: BlowBy, pack: PistonPack, grid: CycleGrid, mode: str | bool = "auto") -> ZeroCopy | None:
    """One cycle of `CYCLE_BLOCK` columns as generated C (`compiled`): start (5, K), cylinder pressure at the
    step starts and ends and 1/ω per step (1, n·K each, step-major) → the states after each step (5, n·K).
    None where ``mode`` turns the compiled path off (False, or "auto" with ``MECHLOSS_COMPILED=0``) or no compiler
    works (the numpy loop runs instead); ``mode=True`` raises `CompilerError` then."""
    if not compiled_mod.wanted(mode):
        return None
    cc = compiled_mod.compiler()
    if cc is None and mode is True:
        raise CompilerError("no C compiler found ($CC, gcc or cc on PATH) for the blow-by cycle")
    if cc is None:              # the model's own fallback says so
        return None
    k = CYCLE_BLOCK
    y, pa, pb, w = ca.MX.sym("y", 5, k), ca.MX.sym("pa", 1, k), ca.MX.sym("pb", 1, k), ca.MX.sym("w", 1, k)
    area = ca.DM(_gap_columns(blowby, pack, k))
    step = ca.Function("labyrinth_step", [y, pa, pb, w],
                       [_rk4_step(blowby, y, pa, pb, _gains(blowby, w), area, grid.step)])
    cycle = step.mapaccum("labyrinth_cycle", grid.n_samples)
    try:
        return ZeroCopy(compiled_mod.compiled_function(cycle, cc))
    except CompilerError as err:
        if mode is True:
            raise
        warnings.warn(f"mechloss_casadi: {err}; the blow-by cycle runs as a numpy loop (slower, same numbers)",
                      RuntimeWarning, stacklevel=2)
        return None


def _cycle(blowby: BlowBy, pack: PistonPack, p: np.ndarray, omega: np.ndarray, grid: CycleGrid,
           start: np.ndarray, compiled: str | bool = "auto"):
    """One cycle from the start pressures ``start`` (2, k) for the k columns of ``p`` (n, k), classical RK4
    in crank angle at the grid step (p_cyl linear in between), ``omega`` (k,) [rad/s].

    Returns (end pressures (2, k), [p₂, p₃, ṁ₃] traces on the grid, cycle masses (3, k) [kg]).
    """
    n, k = p.shape
    y0 = np.vstack([start, np.zeros((3, k))])
    fast = _compiled_cycle(blowby, pack, grid, compiled)
    if fast is None:
        y, history = y0, np.empty((n, 2, k))
        gains, area = _gains(blowby, (1.0 / omega)[None, :]), _gap_columns(blowby, pack, k)
        for i in range(n):  # time stepping of a pre-processor (numpy ODE loop where no compiler is present)
            history[i] = y[:2]
            y = _rk4_step(blowby, y, p[i][None, :], p[(i + 1) % n][None, :], gains, area, grid.step)
    else:
        y, history = _blocks(fast, y0, p, omega)
    p2, p3 = history[:, 0], history[:, 1]
    m3 = orifice_mass_flow(p3, blowby.crankcase_pressure, blowby.gap_areas(pack)[2], blowby.gas_temperature,
                           blowby.discharge_coefficient, blowby.heat_capacity_ratio)
    return y[:2], [p2, p3, m3], y[2:]


def _blocks(fast: ZeroCopy, y0: np.ndarray, p: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The compiled cycle over the columns in blocks of `CYCLE_BLOCK` (the last padded with its first column):
    (end state (5, k), p₂ and p₃ at each step start (n, 2, k))."""
    n, k = p.shape
    end, history = np.empty((5, k)), np.empty((n, 2, k))
    for lo in range(0, k, CYCLE_BLOCK):
        cols = np.arange(lo, min(lo + CYCLE_BLOCK, k))
        take = np.concatenate([cols, np.full(CYCLE_BLOCK - len(cols), cols[0])])
        pb = p[:, take]
        states = fast(i0=y0[:, take], i1=pb.reshape(1, -1), i2=np.roll(pb, -1, axis=0).reshape(1, -1),
                      i3=np.tile(1.0 / omega[take], n)[None, :])["o0"].reshape(5, n, CYCLE_BLOCK)
        end[:, cols] = states[:, -1, :len(cols)]
        history[0][:, cols] = y0[:2, cols]
        history[1:, :, cols] = np.moveaxis(states[:2, :-1, :len(cols)], 0, 1)
    return end, history


def _check_trace(p_cyl, grid: CycleGrid) -> np.ndarray:
    """p_cyl as a finite, positive (n, z) float array on ``grid``."""
    arr = np.asarray(p_cyl, dtype=float)
    if arr.ndim not in (1, 2):
        raise DataError(f"p_cyl: shape {arr.shape}; must be (n,) or (n, z)")
    arr = arr.reshape(arr.shape[0], -1)
    if arr.shape[0] != grid.n_samples:
        raise DataError(f"p_cyl: {arr.shape[0]} samples per cycle; the grid has {grid.n_samples}")
    backend.check_input(arr, "p_cyl (absolute pressure) [Pa]")
    return arr

