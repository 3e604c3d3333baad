"""Calibration of the model constants against bench data: [T18 Eq. 65] and the auxiliary laws.

Eq 65 reads (N_fr + N_a)_exp = k_pis·N_pis + k_bear·N_bear + k_valv·N_valv + k_cool·N_cool + k_oil·N_oil +
k_f·N_f with k_pis = k1 + k2·n [T18 Eq. 65, §5]. The model is linear in the factors, so the component powers
of every point (``raw`` of `model.EngineLossModel`, factors = 1) are evaluated once from the measured
channels and traces, and the Ipopt NLP over all points is built on them (exact derivatives; nothing that
does not depend on the constants is recomputed inside the solver).

Least squares, all fits of this module::

    r_i(θ) = (ŷ_i(θ) − y_i)/σ_i,   min_x  f = ½·Σ r_i² / m,   θ = x ⊙ θ_nom  (x of order one)

σ_i is the 1-sigma of y_i: ``weighting="uncertainty"`` propagates the channel uncertainties
(`bench.BenchData.experimental_loss_sigma`: speed, torque, cylinder pressure; plus, first order with exact
CasADi forward derivatives, the measured model inputs speed, fuel, T_oil, T_coolant, p_rail, Table 2 of
[T18]); ``weighting="relative"`` uses σ_i = |y_i| (the relative errors of docs/design.md §5).

Uncertainty of the constants (linearised, Bates & Watts 1988, "Nonlinear regression analysis", §2.3):
with J = ∂r/∂θ at the optimum, s² = Σ r_i²/(m − p) and W = diag(1/σ_i²),

    Cov(θ) = s²·(JᵀJ)⁻¹ = s²·(Aᵀ W A)⁻¹,   CI95 = θ ± t_{0.975, m−p}·√diag Cov,

A = ∂ŷ/∂θ. s² absorbs a wrong overall level of σ (s² ≈ 1 when the σ_i are right and the model fits). With as
many observations as constants (m = p, e.g. one point for one factor) there is no residual to estimate s²
from: when the σ_i are stated uncertainties (``weighting="uncertainty"``) s² = 1 and the normal quantile
1.96 replace s² and t (the interval rests on the stated σ_i alone); with ``weighting="relative"`` σ_i = |y_i|
is no uncertainty and the interval is refused (NaN, with the reason in the warnings).

Fewer points than constants (`calibrate`'s ``fit``): the Eq 65 fit of the four constants needs five
distinct points (four plus one degree of freedom). With fewer, ``fit="auto"`` fits what one point can
carry: one overall friction factor s on k1_pis, k2_pis, k_bear, k_valv (their ratios held at the engine's
values, ŷ = s·(k_pis N_pis + k_bear N_bear + k_valv N_valv)_engine + N_aux), or ``fit="k_pis"`` k1_pis
alone; the result names every constant it held and its value.
The Gauss-Newton Hessian (default) is ``hess_lag = λ_f·triu(JᵀJ)/m`` (docs/design.md §5).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pandas as pd
from scipy import stats

from . import solver_calls
from .bench import BenchData, distinct_points, validate_for_calibration
from .channels import MODEL_INPUTS
from .components.coolant_pump import CoolantPump
from .components.fuel_pump import FuelPump, fuel_volume_flow_volume_control
from .components.oil_pump import OilPump, gallery_pressure_drop, oil_flow
from .engine.factors import FACTOR_NAMES, CalibrationFactors
from .engine.spec import EngineSpec, spec_to_toml
from .errors import DataError, SolverError, SpecError
from .model import COMPONENTS, FRICTION, EngineLossModel, component_factors
from .units import from_si, to_si
from .zero_copy import ZeroCopy

HESSIANS: tuple[str, ...] = ("gauss-newton", "exact", "limited-memory")
#: "auto": scipy's trust-region reflective least squares (`_solve_trf`) for the fits that give one residual and
#: Jacobian sweep per iterate (`_Problem.numeric`: physical parameters free) and need nothing of Ipopt (no
#: constraint, the Gauss-Newton Hessian, no Ipopt options); Ipopt for every other fit. "ipopt": Ipopt always.
SOLVERS: tuple[str, ...] = ("auto", "ipopt")
WEIGHTINGS: tuple[str, ...] = ("uncertainty", "relative")
#: the constants of [T18 Eq. 65] that the map calibration fits (k_cool, k_oil, k_f stay fixed)
FREE: tuple[str, ...] = ("k1_pis", "k2_pis", "k_bear", "k_valv")
#: what `calibrate` fits: "all" = `FREE` (needs len(FREE) + 1 distinct points; fewer is an error), "overall" =
#: one factor on all of `FREE` (ratios held), "k_pis" = k1_pis alone (the rest held), "auto" = "all" when the
#: points allow it, else "overall"
FITS: tuple[str, ...] = ("auto", "all", "overall", "k_pis")
#: name of the one overall friction factor of the "overall" fit
OVERALL = "friction_scale"
#: measured point channels that are also model inputs (their uncertainty enters through ∂ŷ/∂u)
MODEL_INPUT_CHANNELS: tuple[str, ...] = tuple(n for n in MODEL_INPUTS if n != "coolant_flow")  # not a bench channel


class CalibrationWarning(UserWarning):
    """Base category of the calibration's warnings."""


class IdentifiabilityWarning(CalibrationWarning):
    """Two constants cannot be separated by the data (near-singular JᵀJ, |correlation| close to 1)."""


class BoundWarning(CalibrationWarning):
    """A constant ended at a bound: its linearised interval ignores the bound and is not reliable."""


@dataclass(frozen=True)
class CalibrationOptions:
    """Options of every fit: Hessian, weighting, bounds [SI], separability limits, solver and Ipopt options.

    solver: one of `SOLVERS`; bounds: ``{name: (lower, upper)}`` in SI (k2_pis per rad/s), overriding `DEFAULT_BOUNDS`;
    condition_limit / correlation_limit: `IdentifiabilityWarning` when cond(JᵀJ) of the scaled variables
    or an off-diagonal |correlation| exceeds them; ipopt: extra Ipopt options (``{"max_iter": 50}``).
    """

    hessian: str = "gauss-newton"
    weighting: str = "uncertainty"
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    propagate_inputs: bool = True
    condition_limit: float = 1e8
    correlation_limit: float = 0.995
    ipopt: Mapping[str, object] = field(default_factory=dict)
    solver: str = "auto"

    def __post_init__(self):
        if self.hessian not in HESSIANS:
            raise SpecError(f"hessian = {self.hessian!r}: must be one of {list(HESSIANS)}")
        if self.solver not in SOLVERS:
            raise SpecError(f"solver = {self.solver!r}: must be one of {list(SOLVERS)}")
        if self.weighting not in WEIGHTINGS:
            raise SpecError(f"weighting = {self.weighting!r}: must be one of {list(WEIGHTINGS)}")
        for name, (lo, hi) in self.bounds.items():
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise SpecError(f"bounds[{name!r}] = ({lo}, {hi}): must be finite numbers")
        for name, value in (("condition_limit", self.condition_limit),
                            ("correlation_limit", self.correlation_limit)):
            if not value > 0:
                raise SpecError(f"{name} = {value}: must be > 0")


#: default bounds [SI] of the Eq 65 constants: factors of order one, k2_pis up to ±5e-3 per rpm (Table 7 of
#: [T18] prints 2.28e-3 per rpm); k_pis = k1 + k2·n must also stay > 0 over the map (a constraint)
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "k1_pis": (1e-3, 20.0),
    "k2_pis": (float(to_si(-5e-3, "per_rpm")), float(to_si(5e-3, "per_rpm"))),
    "k_bear": (1e-3, 20.0),
    "k_valv": (1e-3, 20.0),
    OVERALL: (1e-3, 20.0),
}


@dataclass(frozen=True)
class FitResult:
    """A least-squares fit (see the module docstring for the formulas); values in SI.

    names, values, std_error, ci95 (p × 2, 95 % interval), covariance, correlation (p × p),
    condition_number (cond JᵀJ in the scaled variables), r_squared (of y, unweighted), rmse [unit of y],
    s2 (residual variance factor), dof = m − p, residuals (one row per observation: ``id``, ``measured``,
    ``modelled``, ``residual`` = modelled − measured, ``sigma``, ``weighted_residual``, ``relative_error``),
    the ``solver`` ("Ipopt" or "scipy trf"), its ``status`` and ``iterations`` (trf: residual-and-Jacobian
    sweeps of the model), ``wall_time`` [s] of the solve, ``hessian``, ``warnings``.
    """

    names: tuple[str, ...]
    values: np.ndarray
    std_error: np.ndarray
    ci95: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    condition_number: float
    r_squared: float
    rmse: float
    s2: float
    dof: int
    residuals: pd.DataFrame
    status: str
    iterations: int
    wall_time: float
    hessian: str
    warnings: tuple[str, ...] = ()
    jacobian_x: np.ndarray | None = field(default=None, repr=False)   # ∂r/∂x at the optimum (scaled x)
    solver: str = "Ipopt"

    def value(self, name: str) -> float:
        """Fitted value of constant ``name`` [SI]."""
        return float(self.values[self._index(name)])

    def interval(self, name: str) -> tuple[float, float]:
        """95 % confidence interval of ``name`` [SI]."""
        lo, hi = self.ci95[self._index(name)]
        return float(lo), float(hi)

    def _index(self, name: str) -> int:
        if name not in self.names:
            raise DataError(f"no fitted constant {name!r}; fitted: {list(self.names)}")
        return self.names.index(name)

    def table(self) -> pd.DataFrame:
        """Constants with standard errors and intervals [SI], one row each."""
        return pd.DataFrame({"name": self.names, "value": self.values, "std_error": self.std_error,
                             "ci95_low": self.ci95[:, 0], "ci95_high": self.ci95[:, 1]})


@dataclass(frozen=True)
class CalibrationResult(FitResult):
    """Eq 65 fit; ``base`` holds the factors kept fixed, ``held`` each constant not fitted with its value [SI],
    ``scaled`` the constants a fitted `OVERALL` factor multiplies (their base values)."""

    base: CalibrationFactors = field(default_factory=lambda: CalibrationFactors.from_table({}))
    held: Mapping[str, float] = field(default_factory=dict)
    scaled: tuple[str, ...] = ()

    def to_factors(self, source: str | None = None) -> CalibrationFactors:
        """The fitted constants as `CalibrationFactors` (fixed ones from ``base``; a fitted `OVERALL` factor
        multiplies the base values of ``scaled``)."""
        text = source or (f"calibrated by mechloss_casadi.calibration ([T18 Eq. 65], {len(self.residuals)} "
                          f"points, R2 = {self.r_squared:.4f}, RMSE = {self.rmse:.4g} W)")
        values = dict(zip(self.names, map(float, self.values), strict=True))
        scale = values.pop(OVERALL, None)
        if scale is not None:
            values.update({n: scale * getattr(self.base, n) for n in self.scaled})
        return self.base.replace(source=text, **values)

    def to_toml(self, spec: EngineSpec, source: str | None = None) -> str:
        """``spec`` with the fitted constants as an engine TOML that `load_engine` reads back."""
        return spec_to_toml(spec.with_calibration(self.to_factors(source)))

    def table(self) -> pd.DataFrame:
        """Constants with intervals in SI and in TOML units (``k2_pis`` also per rpm)."""
        frame = super().table()
        frame.insert(1, "toml_key", [_toml_key(n) for n in self.names])
        per_rpm = np.array([n == "k2_pis" for n in self.names])
        for column in ("value", "std_error", "ci95_low", "ci95_high"):
            frame[f"{column}_toml"] = np.where(per_rpm, from_si(frame[column].to_numpy(), "per_rpm"),
                                               frame[column].to_numpy())
        return frame


    def covariance_table(self) -> pd.DataFrame:
        """The covariance of the fitted constants in TOML units, rows and columns named by their TOML key paths
        (``calibration.k2_pis_per_rpm``): what `mechloss sweep`'s uncertainty kind samples."""
        names, cov = list(self.names), self.covariance
        if OVERALL in names:        # k_i = s·k_i,base: Cov(k) = v vᵀ·Var(s), rank one
            v = np.array([getattr(self.base, n) for n in self.scaled])
            names, cov = list(self.scaled), np.outer(v, v) * cov[names.index(OVERALL), names.index(OVERALL)]
        keys = [f"calibration.{_toml_key(n)}" for n in names]
        scale = np.array([float(from_si(1.0, "per_rpm")) if n == "k2_pis" else 1.0 for n in names])
        return pd.DataFrame(cov * np.outer(scale, scale), index=keys, columns=keys)

    def held_text(self) -> str:
        """The constants held in the fit and their values in TOML units (``k_cool = 1, ...``)."""
        return ", ".join(f"{_toml_key(n)} = {from_si(v, 'per_rpm') if n == 'k2_pis' else v:.4g}"
                         for n, v in self.held.items())


def _toml_key(name: str) -> str:
    return next((f.metadata["key"] for f in CalibrationFactors.fields() if f.name == name), name)


# ------------------------------------------------------------------------------------------ the generic NLP
@dataclass(frozen=True)
class _Problem:
    """r(x) = (ŷ(θ) − y)/σ over SX variables x, θ = x ⊙ nominal; optional linear constraints g(θ) ≥ 0."""

    names: tuple[str, ...]
    model: Callable[[ca.SX], ca.SX]         # θ (p) → ŷ (m)
    measured: np.ndarray
    sigma: np.ndarray
    nominal: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    ids: Sequence[str]
    constraints: Callable[[ca.SX], ca.SX] | None = None
    key: bytes | None = None                 # identifies model + constraints for the solver cache
    offset: np.ndarray | float = 0.0         # known part of y, added back to measured/modelled in reports
    symbolic: str = "SX"                     # "MX" when the model calls MX-only Functions (rootfinder)
    #: θ [SI] → (ŷ (m,), ∂ŷ/∂θ (m, p)) from one numeric sweep, NaN where the model has no value; None: the
    #: graph of ``model`` only
    numeric: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None


_SOLVERS: dict[tuple, tuple[ca.Function, ca.Function]] = {}
#: Ipopt options of the fits through the whole model (physical parameters free, MX): ∇f of such residuals has a
#: roundoff floor near 1e-11 (measured: below it the line search backtracks 5-15 times per iteration and gains
#: nothing), so one iterate within 1e-10 ends the solve (status Solved_To_Acceptable_Level); tol stays 1e-12.
#: Measured on 4 free keys (28 points, 180 samples): 20 → 11 iterations, 109 → 17 objective evaluations, the
#: same optimum to 1e-8
_THROUGH_MODEL = {"ipopt.acceptable_tol": 1e-10, "ipopt.acceptable_iter": 1}
#: barrier updates tried in turn on the fits through the whole model (unless ``options.ipopt`` names one): the
#: adaptive update first (4 free keys, 28 points: 8 iterations, was 11 with the monotone update), then Ipopt's
#: monotone default when the adaptive one has not converged in 50 iterations (it does not on rank-deficient
#: fits such as the coolant product k1·k2³/η, which the monotone update solves in 21)
_BARRIERS: tuple[dict, ...] = ({"ipopt.mu_strategy": "adaptive", "ipopt.max_iter": 50}, {})
_SOLVER_CACHE_SIZE = 16


def _pieces(problem: _Problem, options: CalibrationOptions) -> tuple[dict, dict, ca.Function]:
    """The NLP, its solver options but the barrier attempt's, and the residual/Jacobian function; y and σ are NLP
    parameters, so they serve new data on the same design, e.g. Monte Carlo over noise seeds."""
    p, m = len(problem.names), len(problem.measured)
    sym = ca.MX if problem.symbolic == "MX" else ca.SX
    x = sym.sym("x", p)
    data = sym.sym("data", 2 * m)                # [y; 1/σ]
    theta = x * ca.DM(problem.nominal)
    r = (problem.model(theta) - data[:m]) * data[m:]
    f = 0.5 * ca.sumsqr(r) / m
    g = problem.constraints(theta) if problem.constraints is not None else sym(0, 1)
    nlp = {"x": x, "p": data, "f": f, "g": g}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
            **(_THROUGH_MODEL if problem.symbolic == "MX" else {})}
    jac = ca.jacobian(r, x)
    r_jac = ca.Function("r_jac", [x, data], [r, jac])
    if problem.symbolic == "MX":                  # one sweep through the model per point for ∇f, JᵀJ and the report
        r_jac = _OncePerPoint(r_jac)
        r, jac = r_jac(x, data)
        opts["grad_f"] = ca.Function("nlp_grad_f", [x, data], [0.5 * ca.sumsqr(r) / m, jac.T @ r / m], ["x", "p"],
                                     ["f", "grad_f_x"])
    if options.hessian == "limited-memory":
        opts["ipopt.hessian_approximation"] = "limited-memory"
    elif options.hessian == "gauss-newton":
        lam_f, lam_g = sym.sym("lam_f"), sym.sym("lam_g", g.shape[0])
        opts["hess_lag"] = ca.Function("nlp_hess_l", {"x": x, "p": data, "lam_f": lam_f, "lam_g": lam_g,
                                                      "hess_gamma_x_x": lam_f * ca.triu(jac.T @ jac) / m},
                                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    return nlp, opts, r_jac


class _OncePerPoint(ca.Callback):
    """``r_jac`` (x, data) → (r, ∂r/∂x), evaluated once per distinct (x, data): Ipopt asks for ∇f = Jᵀr/m and for
    the Gauss-Newton Hessian JᵀJ/m at the same iterate, and the report for J at the optimum; for a fit through the
    whole model (one forward sweep per free parameter) that is one Jacobian per iterate instead of two or three."""

    def __init__(self, r_jac: ca.Function):
        ca.Callback.__init__(self)
        self._f, self._once = r_jac, solver_calls.LastCall(r_jac)
        self.construct("r_jac_once", {})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 2

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self._f.sparsity_in(i)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self._f.sparsity_out(i)

    def eval(self, arg: list) -> list:
        return solver_calls.guarded(lambda: self._once(*arg), [self._f.sparsity_out(i) for i in range(2)])


def _solver(problem: _Problem, options: CalibrationOptions, attempt: Mapping[str, object], pieces: dict
            ) -> tuple[ca.Function, ca.Function]:
    """The Ipopt solver of ``problem`` with the barrier options ``attempt`` (the options' own Ipopt settings
    win), and the residual/Jacobian function; cached by ``problem.key``. ``pieces``: the `_pieces` of this
    solve, built at most once for all its attempts."""
    key = None if problem.key is None else (problem.key, repr(options.hessian), repr(sorted(options.ipopt.items())),
                                            repr(sorted(attempt.items())))
    built = _SOLVERS.get(key) if key is not None else None
    if built is None:
        if not pieces:
            pieces["nlp"], pieces["opts"], pieces["r_jac"] = _pieces(problem, options)
        opts = {**pieces["opts"], **attempt, **{f"ipopt.{k}": v for k, v in options.ipopt.items()}}
        built = ca.nlpsol("calibration", "ipopt", pieces["nlp"], opts), pieces["r_jac"]
        if key is not None:
            if len(_SOLVERS) >= _SOLVER_CACHE_SIZE:
                _SOLVERS.pop(next(iter(_SOLVERS)))
            _SOLVERS[key] = built
    return built


def _solve(problem: _Problem, options: CalibrationOptions, start: np.ndarray | None) -> dict:
    """Solve the least-squares NLP with Ipopt; raise `SolverError` with Ipopt's status on failure."""
    p = len(problem.names)
    for name, arr in (("measured", problem.measured), ("sigma", problem.sigma)):
        if not np.all(np.isfinite(arr)):
            bad = [problem.ids[i] for i in np.flatnonzero(~np.isfinite(arr))]
            raise DataError(f"{name}: non-finite values at {bad}")
    if np.any(problem.sigma <= 0):
        bad = [problem.ids[i] for i in np.flatnonzero(problem.sigma <= 0)]
        raise DataError(f"sigma <= 0 at {bad}: every observation needs a positive uncertainty")
    bad = [n for n, lo, hi in zip(problem.names, problem.lower, problem.upper, strict=True) if not lo <= hi]
    if bad:
        raise SpecError(f"bounds of {bad}: lower > upper")
    data = np.concatenate([problem.measured, 1.0 / problem.sigma])
    lbx, ubx = problem.lower / problem.nominal, problem.upper / problem.nominal
    x0 = np.clip(np.ones(p) if start is None else np.asarray(start, float) / problem.nominal, lbx, ubx)
    if (problem.numeric is not None and problem.constraints is None and options.solver == "auto"
            and options.hessian == "gauss-newton" and not options.ipopt):
        return _solve_trf(problem, x0, lbx, ubx)
    attempts = _BARRIERS if problem.symbolic == "MX" and "mu_strategy" not in options.ipopt else ({},)
    wall, iterations, pieces = 0.0, 0, {}
    for attempt in attempts:
        solver, r_jac = _solver(problem, options, attempt, pieces)
        t0 = time.perf_counter()
        try:
            sol = solver(x0=x0, p=data, lbx=lbx, ubx=ubx, lbg=0.0, ubg=np.inf)
            solver_calls.raise_kept()     # a signal inside the callback stops the fit here
        except RuntimeError as exc:
            raise SolverError(f"Ipopt failed on the calibration NLP ({exc})", status="casadi_error") from None
        wall += time.perf_counter() - t0
        st = solver_calls.stats(solver)
        iterations += int(st["iter_count"])
        if st["success"]:
            break
    else:
        raise SolverError(f"Ipopt did not solve the calibration NLP of {list(problem.names)} after "
                          f"{st.get('iter_count')} iterations", status=st["return_status"],
                          stats={k: st[k] for k in ("return_status", "iter_count") if k in st})
    r_opt, j_x = (np.asarray(v, float) for v in r_jac(sol["x"], data))
    return {"x": np.asarray(sol["x"], float).ravel(), "r": r_opt.ravel(), "J_x": j_x, "wall": wall,
            "status": st["return_status"], "iterations": iterations, "solver": "Ipopt"}


#: step, cost-decrease and gradient tolerances of `_solve_trf` (scipy's xtol, ftol, gtol; Ipopt's tol is 1e-12)
TRF_TOL = 1e-12
#: trf's gtol stop (status 1) is stationary by construction; its ftol and xtol stops (2-4) count only where the
#: first-order optimality (`_first_order`) is at most this fraction of max column |J|·|r| (its size where r is
#: not orthogonal to J) or the fit is exact (`TRF_EXACT`): trial points without a model value shrink the trust
#: region, and the tiny steps that follow also meet ftol and xtol. At the optimum of the 4-key fit of
#: benchmarks/bench_calibration.py the fraction is 1.6e-9
TRF_STATIONARITY = 1e-6
#: weighted residuals |r_i| below this (data matched to 1e-8 σ: the model's own roundoff and Newton tolerance)
#: make a fit exact, whatever the direction of its roundoff gradient
TRF_EXACT = 1e-8


def _first_order(x: np.ndarray, gradient: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """First-order optimality of min ½|r|², lower ≤ x ≤ upper: |v ⊙ g|_∞ with g = Jᵀr and v_i the distance to the
    bound that g_i points to (1 where that bound is infinite) — Coleman & Li's scaling, scipy's ``optimality``."""
    toward = np.where(gradient < 0, upper - x, x - lower)
    return float(np.max(np.abs(np.where(np.isfinite(toward), toward, 1.0) * gradient), initial=0.0))


def _solve_trf(problem: _Problem, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> dict:
    """The bounded least squares min ½‖r(x)‖², lbx ≤ x ≤ ubx, by scipy's trust-region reflective method (Branch,
    Coleman & Li 1999, SIAM J. Sci. Comput. 21(1)) on r and ∂r/∂x of one `_Problem.numeric` sweep per iterate:
    the residual of a trial point and, when the step is accepted, its Jacobian come from the same sweep. A
    trial point where the model has no finite value shrinks the trust region; raise `SolverError` with the
    solver's status at a start without a value, when it stops without meeting a tolerance, or at a point that is
    not stationary (`TRF_STATIONARITY`)."""
    from scipy.optimize import least_squares

    inv_sigma, nominal = 1.0 / problem.sigma, problem.nominal

    def residual_jacobian(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y_hat, d_y = problem.numeric(x * nominal)
        r, j = (y_hat - problem.measured) * inv_sigma, d_y * nominal[None, :] * inv_sigma[:, None]
        return (r if np.all(np.isfinite(r)) and np.all(np.isfinite(j)) else np.full_like(r, np.nan)), j

    sweep = solver_calls.LastCall(residual_jacobian)
    t0 = time.perf_counter()
    if not np.all(np.isfinite(sweep(x0)[0])):
        raise SolverError(f"least squares of {list(problem.names)}: the model has no finite value at the start "
                          f"(implicit equations not converged or non-finite outputs)", status="start_not_finite")
    sol = least_squares(lambda x: sweep(x)[0], x0, jac=lambda x: sweep(x)[1], bounds=(lbx, ubx),
                        method="trf", xtol=TRF_TOL, ftol=TRF_TOL, gtol=TRF_TOL)
    wall = time.perf_counter() - t0
    first = _first_order(sol.x, sol.jac.T @ sol.fun, lbx, ubx)
    limit = TRF_STATIONARITY * float(np.max(np.linalg.norm(sol.jac, axis=0)) * np.linalg.norm(sol.fun))
    exact = float(np.max(np.abs(sol.fun), initial=0.0)) <= TRF_EXACT
    if sol.status <= 0 or (sol.status > 1 and first > limit and not exact):
        why = sol.message if sol.status <= 0 else (f"{sol.message}, but at a point that is not stationary "
                                                   f"(first-order optimality {first:.3g} > {limit:.3g})")
        raise SolverError(f"least squares (scipy trf) did not solve the fit of {list(problem.names)} after "
                          f"{sol.nfev} sweeps: {why}",
                          status=f"trf_status_{sol.status}" if sol.status <= 0 else "trf_not_stationary",
                          stats={"message": sol.message, "nfev": sol.nfev, "njev": sol.njev, "optimality": first})
    return {"x": sol.x, "r": sol.fun, "J_x": sol.jac, "wall": wall, "status": sol.message.rstrip("."),
            "iterations": int(sol.nfev), "solver": "scipy trf"}


def _fit(problem: _Problem, options: CalibrationOptions, start, cls=FitResult, strict: bool = False,
         stated_sigma: bool = False, **extra) -> FitResult:
    """Solve, then the linearised statistics of the module docstring. Where the data cannot give them (no degree
    of freedom, or a singular JᵀJ: constants the points do not separate) ``strict`` raises `DataError`; otherwise
    the intervals are NaN and the caller reports the collinear pair (`IdentifiabilityWarning`). With no degree
    of freedom, ``stated_sigma`` (the σ_i are stated uncertainties) takes s² = 1 and the normal quantile."""
    p, m = len(problem.names), len(problem.measured)
    if m < p + strict:
        raise DataError(f"{m} observation(s) for {p} constants {list(problem.names)}: need at least {p + strict}"
                        + (" (the confidence intervals need one more)" if strict else ""))
    sol = _solve(problem, options, start)
    theta = sol["x"] * problem.nominal
    j_theta = sol["J_x"] / problem.nominal[None, :]                   # ∂r/∂θ
    jtj_x = sol["J_x"].T @ sol["J_x"]
    dof = m - p
    r = sol["r"]
    s2 = float(r @ r / dof) if dof > 0 else 1.0 if stated_sigma else float("nan")
    cond = float(np.linalg.cond(jtj_x))
    singular = not cond < 1e14
    if strict and singular:
        d = np.sqrt(np.diag(jtj_x))
        _, vectors = np.linalg.eigh(jtj_x / np.outer(d, d))
        i, j = np.argsort(np.abs(vectors[:, 0]))[::-1][:2]
        raise DataError(f"the data cannot identify {problem.names[i]} and {problem.names[j]} separately "
                        f"(cond(JᵀJ) = {cond:.3g}): the points do not vary them independently (e.g. all at one "
                        f"speed); add points at other speeds and loads, or fit fewer constants "
                        f"(calibrate --fit overall or --fit k_pis)")
    cov = s2 * np.linalg.inv(j_theta.T @ j_theta) if np.isfinite(s2) and not singular else np.full((p, p), np.nan)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    half = stats.t.ppf(0.975, dof) * std if dof > 0 else stats.norm.ppf(0.975) * std
    y = problem.measured + problem.offset
    modelled = y + r * problem.sigma
    resid = modelled - y
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    table = pd.DataFrame({"id": list(problem.ids), "measured": y, "modelled": modelled, "residual": resid,
                          "sigma": problem.sigma, "weighted_residual": r, "relative_error": resid / y})
    notes = _separability(problem.names, corr, jtj_x, options) + _at_bounds(problem, theta)
    if dof == 0:
        notes.append(f"{m} observation(s) for {p} constant(s): no residual degree of freedom; " + (
            "the interval rests on the stated 1-sigma uncertainties alone (s² = 1, normal quantile)" if stated_sigma
            else "no interval (s² cannot be estimated and the weights are no stated uncertainties)"))
    return cls(names=problem.names, values=theta, std_error=std, ci95=np.column_stack([theta - half, theta + half]),
               covariance=cov, correlation=corr, condition_number=cond,
               r_squared=1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else 1.0,
               rmse=float(np.sqrt(np.mean(resid**2))), s2=s2, dof=dof, residuals=table, status=sol["status"],
               iterations=sol["iterations"], wall_time=sol["wall"], hessian=options.hessian,
               warnings=tuple(notes), jacobian_x=sol["J_x"], solver=sol["solver"], **extra)


def _separability(names, corr: np.ndarray, jtj_x: np.ndarray, options: CalibrationOptions) -> list[str]:
    """`IdentifiabilityWarning` naming the pair that cannot be separated: the most correlated pair, or
    when JᵀJ is near-singular the two largest entries of its eigenvector of the smallest eigenvalue."""
    p = len(names)
    if p < 2:
        return []
    cond = float(np.linalg.cond(jtj_x))
    off = np.where(np.eye(p, dtype=bool), 0.0, np.abs(np.nan_to_num(corr, nan=0.0)))
    i, j = np.unravel_index(int(np.argmax(off)), off.shape)
    if cond > options.condition_limit:
        d = np.sqrt(np.diag(jtj_x))
        _, vectors = np.linalg.eigh(jtj_x / np.outer(d, d))
        i, j = np.argsort(np.abs(vectors[:, 0]))[::-1][:2]
    elif off[i, j] <= options.correlation_limit:
        return []
    text = (f"constants {names[i]} and {names[j]} cannot be separated by these data: correlation "
            f"{corr[i, j]:+.4f}, cond(JᵀJ) = {cond:.3g} (limits {options.correlation_limit}, "
            f"{options.condition_limit:g}); add points that vary them independently or fix one")
    warnings.warn(text, IdentifiabilityWarning, stacklevel=3)
    return [text]


def _at_bounds(problem: _Problem, theta: np.ndarray) -> list[str]:
    """`BoundWarning` for each constant within 1e-6 (relative to its bound range) of a bound."""
    notes = []
    tol = 1e-6 * (problem.upper - problem.lower)
    for name, value, lo, hi, t in zip(problem.names, theta, problem.lower, problem.upper, tol, strict=True):
        side = "lower" if value - lo <= t else "upper" if hi - value <= t else None
        if side is not None:
            text = (f"{name} = {value:.6g} is at its {side} bound: the data push it out of the allowed range, "
                    f"its interval ignores the bound")
            warnings.warn(text, BoundWarning, stacklevel=3)
            notes.append(text)
    return notes


def _bounds(names: Sequence[str], defaults: Mapping[str, tuple[float, float]],
            options: CalibrationOptions) -> tuple[np.ndarray, np.ndarray]:
    unknown = sorted(set(options.bounds) - set(names))
    if unknown:
        raise SpecError(f"bounds for {unknown}: not fitted here; fitted constants: {list(names)}")
    merged = {**defaults, **options.bounds}
    return (np.array([merged[n][0] for n in names], float), np.array([merged[n][1] for n in names], float))


# ------------------------------------------------------------------------------------------------ Eq 65
def fit_factors(raw: np.ndarray, speed: np.ndarray, measured: np.ndarray, sigma: np.ndarray, *,
                point_ids: Sequence[str] | None = None, base: CalibrationFactors | None = None,
                options: CalibrationOptions | None = None, start: Mapping[str, float] | None = None,
                fit: str = "all") -> CalibrationResult:
    """[T18 Eq. 65] fit of k1_pis, k2_pis, k_bear, k_valv on precomputed component powers.

    raw (m, len(COMPONENTS)) [W]: component powers at factors 1 in `model.COMPONENTS` order; speed (m,) [rad/s];
    measured (m,) (N_fr + N_a)_exp [W]; sigma (m,) its 1-sigma [W] (ignored for ``weighting="relative"``);
    base: factors for k_cool, k_oil, k_f (fixed) and the start; start: ``{name: value}`` [SI] overriding it;
    fit: "all" (`FREE`, needs m >= 5), "overall" or "k_pis" (one constant, m >= 1; see the module docstring);
    the result's ``held`` lists every constant not fitted with its value.
    """
    if fit not in FITS[1:]:
        raise SpecError(f"fit = {fit!r}: fit_factors takes one of {list(FITS[1:])}")
    options = options or CalibrationOptions()
    base = base or CalibrationFactors.from_table({})
    raw = np.asarray(raw, float)
    speed, measured = np.asarray(speed, float).ravel(), np.asarray(measured, float).ravel()
    m = len(measured)
    if raw.shape != (m, len(COMPONENTS)) or speed.shape != (m,):
        raise DataError(f"fit_factors: raw {raw.shape}, speed {speed.shape}, measured {measured.shape}: "
                        f"need raw (m, {len(COMPONENTS)}) and m values each")
    ids = list(point_ids) if point_ids is not None else [str(i) for i in range(m)]
    if not np.all(np.isfinite(raw)):
        raise DataError(f"fit_factors: non-finite component powers at points "
                        f"{[ids[i] for i in np.flatnonzero(~np.isfinite(raw).all(axis=1))]}")
    if np.any(measured <= 0):
        raise DataError(f"fit_factors: measured N_fr + N_a <= 0 at {[ids[i] for i in np.flatnonzero(measured <= 0)]}")
    if options.weighting == "relative":
        sigma = np.abs(measured)
    sigma = np.broadcast_to(np.asarray(sigma, float), (m,))
    factors = component_factors(dict(zip(FACTOR_NAMES, base.vector(), strict=True)), speed)
    fixed = sum(raw[:, i] * factors[i] for i in range(len(FRICTION), len(COMPONENTS)))   # pumps, auxiliaries
    design = np.column_stack([raw[:, 0], raw[:, 0] * speed, raw[:, 1], raw[:, 2]])   # ∂ŷ/∂θ
    w_ends = ca.DM([float(speed.min()), float(speed.max())])
    theta_base = np.array([getattr(base, n) for n in FREE])
    held = {n: getattr(base, n) for n in FACTOR_NAMES if n not in FREE}
    known = np.zeros(m)                                   # friction held at the engine's factors [W]
    if fit == "all":
        names, columns, nominal = FREE, design, np.array([1.0, 1.0 / float(speed.max()), 1.0, 1.0])
        k_pis_ends = lambda th: th[0] + th[1] * w_ends    # noqa: E731  (k_pis > 0 over the speeds)
    elif fit == "overall":                                # ŷ = s·(A θ_base): the ratios of FREE held
        names, columns, nominal = (OVERALL,), (design @ theta_base)[:, None], np.ones(1)
        k_pis_ends = None                                 # s > 0 by its bounds keeps k_pis's sign
    else:                                                 # k1_pis alone, k2_pis, k_bear, k_valv held
        names, columns, nominal = ("k1_pis",), design[:, :1], np.ones(1)
        known = design[:, 1:] @ theta_base[1:]
        held = {**{n: getattr(base, n) for n in FREE[1:]}, **held}
        k_pis_ends = lambda th: th[0] + base.k2_pis * w_ends    # noqa: E731
    lower, upper = _bounds(names, DEFAULT_BOUNDS, options)
    problem = _Problem(names, lambda th: ca.DM(columns) @ th, measured - fixed - known, sigma, nominal, lower,
                       upper, ids, constraints=k_pis_ends, offset=fixed + known,
                       key=f"eq65-{fit}".encode() + columns.tobytes() + np.asarray(w_ends).tobytes()
                       + theta_base.tobytes())
    x0 = {**{n: getattr(base, n) for n in FREE}, OVERALL: 1.0, **(start or {})}
    result = _fit(problem, options, np.array([x0[n] for n in names]), CalibrationResult, strict=fit == "all",
                  stated_sigma=options.weighting == "uncertainty", base=base, held=held,
                  scaled=FREE if fit == "overall" else ())
    result.residuals.insert(1, "speed", speed)
    return result


def model_traces(bench: BenchData, model: EngineLossModel, interring: Mapping[str, np.ndarray] | None = None
                 ) -> dict[str, np.ndarray]:
    """The model's trace inputs for the bench points: measured p_cyl, and p_v2/p_v3 from ``interring``
    (points, n, z) [Pa] or else from the model's blow-by labyrinth on the measured traces."""
    return _traces(bench, model, model_points(bench, model), interring)


def _traces(bench: BenchData, model: EngineLossModel, points: pd.DataFrame,
            interring: Mapping[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    if bench.grid.n_samples != model.grid.n_samples or bench.geometry != model.spec.geometry:
        raise DataError(f"bench data on {bench.grid.n_samples} samples / its geometry does not match the model "
                        f"({model.grid.n_samples} samples); load the bench with the model's grid and geometry")
    full = model.complete_traces(points, {"p_cyl": np.asarray(bench.traces), **dict(interring or {})})
    return {k: full[k] for k in ("p_cyl", "p_v2", "p_v3")}


def model_components(bench: BenchData, model: EngineLossModel, traces: Mapping[str, np.ndarray] | None = None
                     ) -> pd.DataFrame:
    """Model evaluation of the bench points on the measured channels (factors of the spec); traces from
    `model_traces` (computed when None)."""
    points = model_points(bench, model)
    traces = _traces(bench, model, points, None) if traces is None else traces
    return model.evaluate(points, dict(traces))


def model_points(bench: BenchData, model: EngineLossModel) -> pd.DataFrame:
    """The model's SI points table of the bench points (measured speed, fuel, T_oil, T_coolant, p_rail;
    NaN for a channel the engine does not have, `BenchData.absent`; coolant_flow for an electric pump, NaN
    otherwise)."""
    table = bench.points
    out = pd.DataFrame({"point_id": table["point_id"]})
    for name in MODEL_INPUT_CHANNELS:
        out[name] = np.nan if name in bench.absent else table[name].to_numpy(float)
    electric = model.spec.coolant_pump.mode == "electric"
    if electric and "coolant_flow" not in table:
        raise DataError("the engine's coolant pump is electric: the bench data needs a coolant_flow channel")
    out["coolant_flow"] = table["coolant_flow"].to_numpy(float) if electric else np.nan
    return out


def input_sigma(bench: BenchData, model: EngineLossModel, traces: Mapping[str, np.ndarray],
                factors: Sequence[float] | None = None) -> np.ndarray:
    """1-sigma [W] of the modelled N_fr + N_a from the uncertainty of its measured inputs (speed, fuel,
    T_oil, T_coolant, p_rail), first order: √Σ_u (∂N/∂u·σ_u)² with exact CasADi derivatives (AD) at
    ``factors`` (default: the spec's). traces: p_cyl [+ p_v2, p_v3] (points, n, z) [Pa]."""
    return _input_sigma(bench, model, model_points(bench, model), traces, factors)


def _input_sigma(bench: BenchData, model: EngineLossModel, points: pd.DataFrame, traces: Mapping[str, np.ndarray],
                 factors: Sequence[float] | None = None) -> np.ndarray:
    m = len(points)
    args, _ = model.arguments(points, dict(traces), factors)
    g = np.asarray(_input_gradient(model, m)(**args)["grad"], float).reshape(m, len(MODEL_INPUT_CHANNELS))
    sig = np.column_stack([np.zeros(m) if n in bench.absent else bench.sigma(n) for n in MODEL_INPUT_CHANNELS])
    return np.sqrt(np.sum((g * sig) ** 2, axis=1))


@functools.lru_cache(maxsize=4)
def _input_gradient(model: EngineLossModel, m: int) -> ZeroCopy:
    """∂N_total/∂u of the measured model inputs u (`MODEL_INPUT_CHANNELS`, one reverse sweep through the model
    inlined: no second Newton solve) mapped over ``m`` points (2 threads), built once per model and m; called on
    numpy memory (`zero_copy.ZeroCopy`)."""
    f = model.function
    sym = {name: ca.MX.sym(name, *f.size_in(name)) for name in f.name_in()}
    total = f.call(sym, True, False)["N_total"]
    u = [sym[n] for n in MODEL_INPUT_CHANNELS]
    grad = ca.Function("loss_input_gradient", list(sym.values()), [ca.densify(ca.jacobian(total, ca.vertcat(*u)))],
                       list(sym), ["grad"])
    return ZeroCopy(grad.map(m, "thread", 2) if m > 1 else grad)


def calibrate(bench: BenchData, model: EngineLossModel, *, options: CalibrationOptions | None = None,
              interring: Mapping[str, np.ndarray] | None = None, start: Mapping[str, float] | None = None,
              drops: Sequence[Mapping] = (), fit: str = "auto") -> CalibrationResult:
    """[T18 Eq. 65] calibration of k1_pis, k2_pis, k_bear, k_valv on bench data (one Ipopt NLP).

    bench: from `bench.load_bench` on the model's grid; model: the engine (its calibration holds the fixed
    k_cool, k_oil, k_f and the start); interring: see `model_traces`; drops: the loader's dropped points
    (``metadata["dropped"]``), listed in the result's warnings; fit: one of `FITS` ("auto": all four when
    the bench has more distinct points than `FREE`, else one overall friction factor, with a
    `CalibrationWarning` naming the held constants). Raises `DataError` for too few points for ``fit`` or
    non-positive experimental losses, `SolverError` (Ipopt status) when Ipopt fails.
    """
    options = options or CalibrationOptions()
    if fit not in FITS:
        raise SpecError(f"fit = {fit!r}: must be one of {list(FITS)}")
    if fit == "auto":
        fit = "all" if distinct_points(bench) > len(FREE) else "overall"
    validate_for_calibration(bench, len(FREE) if fit == "all" else 1, min_dof=1 if fit == "all" else 0)
    points = model_points(bench, model)
    traces = _traces(bench, model, points, interring)
    raw = model.evaluate(points, dict(traces))[[f"{c}_raw" for c in COMPONENTS]].to_numpy(float)
    sigma = bench.experimental_loss_sigma()
    if options.propagate_inputs and options.weighting == "uncertainty":
        sigma = np.sqrt(sigma**2 + _input_sigma(bench, model, points, traces) ** 2)
    result = fit_factors(raw, bench.omega, bench.experimental_loss_power(), sigma, point_ids=bench.point_ids,
                         base=model.spec.calibration, options=options, start=start, fit=fit)
    if fit != "all":
        fitted = (f"one factor {OVERALL} on {', '.join(FREE)} (their ratios held)" if fit == "overall"
                  else "k1_pis alone")
        note = (f"{len(bench.points)} point(s) ({distinct_points(bench)} distinct) for the {len(FREE)} constants "
                f"of the full fit (which needs {len(FREE) + 1}): fitted {fitted}; held: {result.held_text()}")
        warnings.warn(note, CalibrationWarning, stacklevel=2)
        result = dataclasses.replace(result, warnings=(*result.warnings, note))
    if drops:
        notes = tuple(f"dropped point {d['point_id']} ({d['column']}): {d['reason']}" for d in drops)
        result = dataclasses.replace(result, warnings=result.warnings + notes)
    return result


# ------------------------------------------------------------------------------------ auxiliary laws
def _column(name: str, values, m: int | None = None) -> np.ndarray:
    arr = np.asarray(values, float).ravel()
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{name}: {int((~np.isfinite(arr)).sum())} non-finite value(s)")
    if m is not None and arr.shape != (m,):
        raise DataError(f"{name}: {arr.size} values, expected {m}")
    return arr


def calibrate_coolant_pump(speed, flow, dp, spec: CoolantPump | None = None, *, sigma_flow=None,
                           sigma_dp=None, options: CalibrationOptions | None = None) -> tuple[FitResult, CoolantPump]:
    """Coolant circuit k1 [Pa/(m³/s)²] (Δp = k1·V̇², [T18 Eq. 49]) and pump k2 [m³/rad] (V̇ = k2·n,
    [T18 Eq. 50]) from a flow/pressure campaign: speed [rad/s], flow [m³/s], dp [Pa] per point, 1-sigma
    default 2 % of the readings. Returns the fit and the `CoolantPump` section with the fitted constants."""
    spec = spec or CoolantPump.from_table({})
    options = options or CalibrationOptions()
    w = _column("speed", speed)
    q, p = _column("flow", flow, len(w)), _column("dp", dp, len(w))
    s_q = np.broadcast_to(0.02 * np.abs(q) if sigma_flow is None else np.asarray(sigma_flow, float), q.shape)
    s_p = np.broadcast_to(0.02 * np.abs(p) if sigma_dp is None else np.asarray(sigma_dp, float), p.shape)
    names = ("k1", "k2")
    nominal = np.array([spec.k1, spec.k2])
    lower, upper = _bounds(names, {"k1": (1e-3 * spec.k1, 1e3 * spec.k1), "k2": (1e-3 * spec.k2, 1e3 * spec.k2)},
                           options)
    ids = [f"dp_{i}" for i in range(len(w))] + [f"flow_{i}" for i in range(len(w))]
    problem = _Problem(names, lambda th: ca.vertcat(th[0] * ca.DM(q) ** 2, th[1] * ca.DM(w)),
                       np.concatenate([p, q]), np.concatenate([s_p, s_q]), nominal, lower, upper, ids)
    fit = _fit(problem, options, nominal)
    k1, k2 = fit.values
    return fit, spec.replace(circuit_dp=float(k1 * spec.circuit_flow**2), k2=float(k2))


def calibrate_oil_pump(speed, viscosity, dp, spec: OilPump | None = None, *, flow=None, sigma_dp=None,
                       relief_margin: float = 0.95, options: CalibrationOptions | None = None
                       ) -> tuple[FitResult, OilPump, list[int]]:
    """Oil circuit constants from gallery pressure data ([T18 Eqs. 53, 57], docs/errata.md #7 units).

    speed [rad/s], viscosity [Pa·s], dp [Pa] gauge per point; flow [m³/s] optional. Δp = (k2 μ)^k3·V̇^(2−k3)
    with V̇ = k1·n depends on k1 and k2 only through k2^k3·k1^(2−k3): pressure data alone fit k2, k3 with k1
    fixed; with ``flow`` k1 is fitted too. Points at or above ``relief_margin``·relief pressure are capped by
    the relief valve ([T18 Eq. 58]) and dropped (their indices are returned). 1-sigma default 0.02 bar
    ([T18] Table 2 transmitter). Returns (fit, `OilPump` with the constants, dropped indices).
    """
    spec = spec or OilPump.from_table({})
    options = options or CalibrationOptions()
    w = _column("speed", speed)
    mu, p = _column("viscosity", viscosity, len(w)), _column("dp", dp, len(w))
    s_p = np.broadcast_to(float(to_si(0.02, "bar")) if sigma_dp is None else np.asarray(sigma_dp, float), p.shape)
    keep = np.flatnonzero(p < relief_margin * spec.relief_pressure)
    dropped = sorted(set(range(len(w))) - set(keep.tolist()))
    q = None if flow is None else _column("flow", flow, len(w))
    names = ("k1", "k2", "k3") if q is not None else ("k2", "k3")
    nominal = np.array(([spec.k1] if q is not None else []) + [spec.k2, spec.k3])
    defaults = {"k1": (1e-2 * spec.k1, 1e2 * spec.k1), "k2": (1e-3 * spec.k2, 1e3 * spec.k2), "k3": (0.05, 1.95)}
    lower, upper = _bounds(names, defaults, options)
    wk, muk = ca.SX(ca.DM(w[keep])), ca.SX(ca.DM(mu[keep]))   # SX: the exponent k3 is symbolic

    def model(th):
        k1 = th[0] if q is not None else spec.k1
        k2, k3 = th[-2], th[-1]
        dp_model = gallery_pressure_drop(oil_flow(wk, k1), muk, k2, k3)
        return ca.vertcat(dp_model, oil_flow(ca.SX(ca.DM(w)), k1)) if q is not None else dp_model

    measured, sigma = p[keep], s_p[keep]
    ids = [f"dp_{i}" for i in keep]
    if q is not None:
        measured, sigma = np.concatenate([measured, q]), np.concatenate([sigma, 0.02 * np.abs(q)])
        ids += [f"flow_{i}" for i in range(len(w))]
    fit = _fit(_Problem(names, model, measured, sigma, nominal, lower, upper, ids), options, nominal)
    return fit, spec.replace(**dict(zip(names, map(float, fit.values), strict=True))), dropped


def calibrate_fuel_pump(mass_flow, volume_flow, spec: FuelPump | None = None, *, sigma_relative: float = 0.01,
                        options: CalibrationOptions | None = None) -> tuple[FitResult, FuelPump]:
    """Volume-controlled fuel pump k1f, k2f of V̇_f = k1f·(ṁ_f/unit)^k2f [T18 Eq. 63] from a pump campaign:
    mass_flow ṁ_f [kg/s], volume_flow V̇_f [m³/s] delivered, 1-sigma ``sigma_relative`` of V̇_f. Returns the
    fit and the `FuelPump` section (unit reading of ``spec.mass_flow_unit``, docs/errata.md #6)."""
    spec = spec or FuelPump.from_table({})
    options = options or CalibrationOptions()
    mf = _column("mass_flow", mass_flow)
    q = _column("volume_flow", volume_flow, len(mf))
    if np.any(mf <= 0) or np.any(q <= 0):
        raise DataError("calibrate_fuel_pump: mass and volume flows must be > 0")
    names = ("k1", "k2")
    nominal = np.array([spec.k1, spec.k2])
    lower, upper = _bounds(names, {"k1": (1e-3 * spec.k1, 1e3 * spec.k1), "k2": (0.05, 1.5)}, options)
    mfk = ca.SX(ca.DM(mf))   # SX: the exponent k2 is symbolic

    def model(th):
        return fuel_volume_flow_volume_control(mfk, th[0], th[1], spec.mass_flow_scale)

    problem = _Problem(names, model, q, sigma_relative * q, nominal, lower, upper,
                       [f"pump_{i}" for i in range(len(mf))])
    fit = _fit(problem, options, nominal)
    return fit, spec.replace(k1=float(fit.values[0]), k2=float(fit.values[1]))
