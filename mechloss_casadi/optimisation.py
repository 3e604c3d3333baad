"""Loss minimisation over the operating parameters, the joint calibrate-and-optimise NLP, shadow prices.

Decision variables (SI inside; `VARIABLES`): oil temperature ``T_oil`` [K], rail pressure ``p_rail`` [Pa]
and coolant flow ``coolant_flow`` [m³/s] of a variable (electric) coolant pump, each per operating point
or shared over a weighted set of points (one oil-thermostat temperature for a drive cycle). Objective: the
weighted total N_fr + N_a [T18 Eqs. 2–4, 65]. Constraints (`OptimisationLimits`, each a named limit with
a default and its source): minimum film thickness of rod and main bearings at every crank-angle sample,
cam film parameter λ at every sample, coolant temperature rise, the injection system's rail-pressure
requirement, oil-temperature limits.

Each film/λ group (one trace of one point, n·z samples) is one smooth-minimum row
−(1/ρ)·log Σ exp(−ρ·q) ≥ 1 of the ratios q = trace/limit (`smooth.soft_minimum`, ρ = `AGGREGATION_SHARPNESS`)
instead of n·z rows: the NLP shrinks from ~10⁴ rows per point to a handful. The soft minimum is below the
true minimum by at most ln(n·z)/ρ, so the aggregate is conservative; after the solve the true per-sample
minima are computed, and where an aggregated row is active its bound is lowered by the measured gap and
the problem re-solved from the optimum (`REFINEMENTS` at most) until the true minimum sits on the limit to
`REFINE_TOL`. The constraints table reports the true minima.

The cylinder-pressure and inter-ring traces stay at each point's nominal trace (the rail pressure moves
the synthetic heat release only weakly), so the decision variables enter the symbolic model directly:
T_oil → viscosity of every component, p_rail → fuel pump [T18 Eqs. 60–64], coolant flow → pump
[T18 Eqs. 48–49]. A mechanical coolant pump is put on a variable drive
(`EngineLossModel.with_variable_coolant_drive`: the same pump on the same circuit, its flow the decision
variable instead of its own V̇ = k₂n [T18 Eq. 50]); an electric pump takes the flow as it is.

Ipopt solves every problem with exact first derivatives through the symbolic model and a limited-memory
Hessian (the exact one on request); variables are scaled to order one (temperature with an offset), constraints
are ratios to their limits. Ipopt's status is always checked: a failure raises `SolverError` naming the violated limits.

Joint NLP (docs/design.md §5): the calibration misfit of [T18 Eq. 65] is a quadratic in the free factors
(the raw component powers at the bench points do not depend on them), so the ε-constraint
misfit(k) ≤ (1 + δ)·misfit* is the ellipsoid k = k* + √(δ·misfit*)·R⁻¹u, ‖u‖ ≤ 1 with R from the QR
factorisation of the weighted design matrix; u is the decision variable of the calibration block.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pandas as pd

from . import backend, parameters, solver_calls
from . import compiled as compiled_mod
from .acausal import rootfinder_calls
from .channels import file_range
from .components.auxiliaries import AUXILIARIES
from .engine.factors import FACTOR_NAMES
from .errors import DataError, SolverError, SpecError
from .model import COMPONENTS, EngineLossModel
from .schema import Section, param
from .smooth import soft_minimum
from .spec_checks import spec_checks
from .units import from_si

#: Decision variables in vector order.
VARIABLES: tuple[str, ...] = ("T_oil", "p_rail", "coolant_flow")
#: offset, scale [SI] of each variable: x_SI = offset + scale·x_scaled.
SCALING: dict[str, tuple[float, float]] = {"T_oil": (373.15, 10.0), "p_rail": (0.0, 1e8),
                                           "coolant_flow": (0.0, 1e-3)}
#: engineering unit of each variable (shadow prices are reported in W per this unit).
ENGINEERING_UNITS: dict[str, str] = {"T_oil": "K", "p_rail": "bar", "coolant_flow": "lpm"}
#: Free factors of the Eq 65 calibration block by default [T18 §5, Table 7].
CALIBRATED_FACTORS: tuple[str, ...] = ("k1_pis", "k2_pis", "k_bear", "k_valv")
#: A constraint or bound is active if its scaled slack is below ACTIVE_SLACK (Ipopt stops at an acceptable
#: level, see ACCEPTABLE_TOL, a little inside the bound) and its multiplier is above ACTIVE_MULTIPLIER.
ACTIVE_SLACK = 1e-3
ACTIVE_MULTIPLIER = 1e-6
#: ρ of the smooth minimum of each film/λ group (ratios to the limit): the aggregate is at most ln(n)/ρ below
#: the true minimum — 1.6 % of the limit for 2880 samples (720 × 4 cylinders), 1.2 % for 360 — before the
#: refinement removes it; large enough that the softmax weights concentrate on the few samples near the
#: minimum, small enough that the row stays well scaled for Ipopt (its curvature is ~ρ).
AGGREGATION_SHARPNESS = 500.0
#: Re-solves that move an active aggregated bound by the measured gap, and the tolerance on the true minimum.
REFINEMENTS = 4
REFINE_TOL = 1e-5
#: Ipopt's acceptable level (scaled NLP error). The ring Stribeck law [T18 Eqs. 10–11] has a kink at S_cr at
#: every crank-angle sample, so N_pis(T_oil) is piecewise concave with many small convex kinks (spacing
#: ≈ 1 K at 180 samples); the optimum sits on a kink and the dual infeasibility cannot fall below the
#: jump of the gradient there (≈ 1e-3 scaled).
ACCEPTABLE_TOL = 1e-3
#: ... but the barrier must be gone: thousands of per-sample film constraints, each with a barrier term
#: μ/slack, otherwise push the acceptable point away from them (seen: T_oil stopped at its lower limit with
#: dN/dT = −14 W/K at μ ≈ 1.6e-4 with the exact Hessian).
ACCEPTABLE_COMPLEMENTARITY = 1e-7


@dataclass(frozen=True)
class OptimisationLimits(Section):
    """The limits that make the optimum physical (TOML table ``[limits]`` of a problem file)."""

    table = "limits"

    T_oil_min: float = param("T_oil_min_degC", 80.0, gt=-40.0, lt=180.0, plausible=file_range("T_oil", "degC"),
                             doc="lowest oil temperature",
                             source="assumption: below ~80 °C sump oil accumulates water and fuel from "
                                    "blow-by condensate (thermostat opening of current oil coolers 80-90 °C)")
    T_oil_max: float = param("T_oil_max_degC", 130.0, gt=-40.0, lt=180.0, plausible=file_range("T_oil", "degC"),
                             doc="highest oil temperature",
                             source="assumption: sustained sump limit of ACEA C-class 5W-30 oils (oxidation "
                                    "rate doubles per ~10 K); T18 Table 3 runs up to 120 °C")
    rod_film_min: float = param("rod_film_min_um", 0.5, gt=0.0, doc="minimum rod-bearing film h(α)",
                                source="assumption: ≈ 2.5× the composite roughness of a fine-bored bearing "
                                       "and ground pin (Ra ≈ 0.2 µm); design limits 0.3-1 µm are usual")
    main_film_min: float = param("main_film_min_um", 0.5, gt=0.0, doc="minimum main-bearing film h(α)",
                                 source="assumption: as rod_film_min_um")
    cam_lambda_min: float = param("cam_lambda_min_1", 0.05, gt=0.0, doc="minimum cam film parameter λ(α)",
                                  source="assumption: the flat-tappet contact runs in boundary lubrication "
                                         "(λ ≈ 0.1-0.2 on the lobe at 100-120 °C in this model); 0.05 keeps "
                                         "the film from collapsing further")
    coolant_rise_max: float = param("coolant_rise_max_K", 10.0, gt=0.0, doc="allowed coolant rise "
                                    "ΔT = Q/(ρ c_p V̇) across the engine",
                                    source="assumption: engine outlet-inlet difference of 5-10 K in current "
                                           "passenger-car cooling systems")
    coolant_heat_fraction: float = param("coolant_heat_fraction_1", 0.25, gt=0.0, lt=1.0,
                                         doc="heat to coolant as a fraction of fuel power ṁ_f·H_v",
                                         source="Heywood 1988, ICE Fundamentals, §12.1: 16-35 % for diesels")
    coolant_density: float = param("coolant_density_kg_per_m3", 1040.0, gt=0.0, doc="coolant density ρ",
                                   source="50 % ethylene glycol at 85 °C, ASHRAE Handbook Fundamentals 2017 "
                                          "ch. 31")
    coolant_cp: float = param("coolant_cp_J_per_kg_K", 3500.0, gt=0.0, doc="coolant heat capacity c_p "
                              "[J/(kg K)]", source="50 % ethylene glycol at 85 °C, ASHRAE Handbook "
                                                   "Fundamentals 2017 ch. 31")
    coolant_flow_min: float = param("coolant_flow_min_lpm", 2.0, gt=0.0, plausible=file_range("coolant_flow", "lpm"),
                                    doc="lowest pump flow",
                                    source="assumption: electric pump minimum speed")
    coolant_flow_max: float = param("coolant_flow_max_lpm", 200.0, gt=0.0, plausible=file_range("coolant_flow", "lpm"),
                                    doc="highest pump flow",
                                    source="assumption: 1.6 l engine mechanical pump at 4000 rpm ≈ 220 l/min "
                                           "(T18 Table 6 k2)")
    p_rail_max: float = param("p_rail_max_bar", 1800.0, gt=0.0, plausible=file_range("p_rail", "bar"),
                              doc="highest rail pressure",
                              source="assumption: Bosch CRS2 pump rating for the DV6 family")
    rail_speeds: tuple[float, ...] | None = param("rail_table_speeds_rpm", None, gt=0.0,
                                                  plausible=file_range("speed", "rpm"),
                                                  doc="speeds of a user rail-requirement table (optional)")
    rail_loads: tuple[float, ...] | None = param("rail_table_loads_pct", None, ge=0.0,
                                                 doc="loads of the rail-requirement table")
    rail_table: tuple[float, ...] | None = param("rail_table_bar", None, gt=0.0, plausible=file_range("p_rail", "bar"),
                                                 doc="requirement, row-major speeds × loads; absent: "
                                                     "operation.rail_pressure of the engine spec")

    def __post_init__(self):
        for low, high in (("T_oil_min", "T_oil_max"), ("coolant_flow_min", "coolant_flow_max")):
            if getattr(self, low) >= getattr(self, high):
                raise SpecError(f"limits.{low}: {getattr(self, low):g} (SI) must be below {high} = "
                                f"{getattr(self, high):g} (SI)")
        given = [v is not None for v in (self.rail_speeds, self.rail_loads, self.rail_table)]
        if any(given) and not all(given):
            raise SpecError("limits.rail_table_bar: give rail_table_speeds_rpm, rail_table_loads_pct and "
                            "rail_table_bar together")
        if all(given):
            shape = (len(self.rail_speeds), len(self.rail_loads))
            if len(self.rail_table) != shape[0] * shape[1]:
                raise SpecError(f"limits.rail_table_bar: {len(self.rail_table)} values; expected speeds × loads "
                                f"= {shape[0]} × {shape[1]}")
            for name in ("rail_speeds", "rail_loads"):
                axis = np.asarray(getattr(self, name))
                if axis.size > 1 and np.any(np.diff(axis) <= 0):
                    raise SpecError(f"limits.{name}: must increase strictly, got {list(axis)}")

    def rail_requirement(self, spec, speed, load) -> np.ndarray:
        """Rail-pressure requirement [Pa] at speed [rad/s] and load [-]: the user table (bilinear, held
        constant outside its range) or the engine's rule `Operation.rail_pressure`."""
        speed, load = np.atleast_1d(np.asarray(speed, float)), np.atleast_1d(np.asarray(load, float))
        if self.rail_table is None:
            return np.asarray(spec.operation.rail_pressure(speed, load), float)
        table = np.asarray(self.rail_table).reshape(len(self.rail_speeds), len(self.rail_loads))
        by_load = np.array([np.interp(speed, self.rail_speeds, table[:, j]) for j in range(table.shape[1])])
        return np.array([np.interp(lo, self.rail_loads, by_load[:, i]) for i, lo in enumerate(load)])


# ------------------------------------------------------------------------------------ calibration block
@dataclass(frozen=True)
class CalibrationBlock:
    """The misfit of [T18 Eq. 65] as a quadratic in the free factors: Σᵢ((Σ_c k_c raw_ci − Nᵢ)/σᵢ)².

    ``raw`` (m, 6) component powers before the factors at the bench points [W], ``speed`` (m,) [rad/s],
    ``measured`` (m,) experimental N_fr + N_a [W], ``sigma`` (m,) its 1-sigma [W]; the factors not in
    ``free`` keep the values of ``base`` (7, `FACTOR_NAMES` order, SI).
    """

    raw: np.ndarray
    speed: np.ndarray
    measured: np.ndarray
    sigma: np.ndarray
    free: tuple[str, ...] = CALIBRATED_FACTORS
    base: tuple[float, ...] = (1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    design: np.ndarray = field(init=False, repr=False)
    target: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        raw = backend.finite(self.raw, "CalibrationBlock.raw")
        m = raw.shape[0]
        if raw.shape != (m, len(COMPONENTS)):
            raise DataError(f"CalibrationBlock.raw: shape {raw.shape}; expected (points, {len(COMPONENTS)})")
        arrays = {name: backend.finite(getattr(self, name), f"CalibrationBlock.{name}").reshape(-1)
                  for name in ("speed", "measured", "sigma")}
        for name, arr in arrays.items():
            if arr.shape != (m,):
                raise DataError(f"CalibrationBlock.{name}: {arr.size} values for {m} points")
        if np.any(arrays["sigma"] <= 0.0):
            raise DataError("CalibrationBlock.sigma: every 1-sigma must be > 0 W")
        unknown = sorted(set(self.free) - set(FACTOR_NAMES))
        if unknown or not self.free:
            raise SpecError(f"calibration free factors {list(self.free)}: unknown {unknown}; choose from "
                            f"{list(FACTOR_NAMES)}")
        columns = _factor_columns(raw, arrays["speed"])
        base = np.asarray(self.base, float)
        fixed = [name for name in FACTOR_NAMES if name not in self.free]
        unfactored = raw[:, COMPONENTS.index(AUXILIARIES[0]):].sum(axis=1)   # auxiliaries: factor 1
        offset = sum((base[FACTOR_NAMES.index(n)] * columns[n] for n in fixed), unfactored)
        design = np.column_stack([columns[n] for n in self.free]) / arrays["sigma"][:, None]
        if np.linalg.matrix_rank(design) < len(self.free):
            raise DataError(f"calibration: the bench points cannot separate the factors {list(self.free)} "
                            "(rank-deficient design matrix)")
        for name, arr in arrays.items():
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "raw", raw)
        object.__setattr__(self, "design", design)
        object.__setattr__(self, "target", (arrays["measured"] - offset) / arrays["sigma"])

    @classmethod
    def from_bench(cls, model: EngineLossModel, bench, free: Sequence[str] = CALIBRATED_FACTORS,
                   base: Sequence[float] | None = None) -> CalibrationBlock:
        """The misfit of `calibration.calibrate` on a `bench.BenchData` (loaded on the model's grid): raw powers
        on the measured channels and traces, measured N_i,net − N_e, σ² = σ²(bench channels) + σ²(model
        inputs) — the same residuals as the calibration module, so k* is its answer."""
        from .calibration import input_sigma, model_components, model_traces

        traces = model_traces(bench, model)
        raw = model_components(bench, model, traces)[[f"{c}_raw" for c in COMPONENTS]].to_numpy()
        sigma = np.sqrt(bench.experimental_loss_sigma() ** 2 + input_sigma(bench, model, traces) ** 2)
        base = tuple(model.spec.calibration.vector()) if base is None else tuple(base)
        return cls(raw, bench.omega, bench.experimental_loss_power(), sigma, tuple(free), base)

    def factors(self, k_free):
        """All 7 factors (numpy or CasADi column) with ``k_free`` in the free slots."""
        parts = dict(zip(self.free, ca.vertsplit(ca.vec(k_free)) if backend.is_symbolic(k_free)
                         else np.asarray(k_free, float).ravel(), strict=True))
        values = [parts.get(name, self.base[i]) for i, name in enumerate(FACTOR_NAMES)]
        return ca.vertcat(*values) if backend.is_symbolic(k_free) else np.asarray(values, float)

    def misfit(self, k_free):
        """Σ((Σ_c k_c raw_c − N)/σ)² [-] of [T18 Eq. 65] (numpy or CasADi)."""
        r = ca.mtimes(ca.DM(self.design), k_free) - self.target if backend.is_symbolic(k_free) else \
            self.design @ np.asarray(k_free, float).ravel() - self.target
        return ca.sumsqr(r) if backend.is_symbolic(k_free) else float(r @ r)

    def solve(self) -> tuple[np.ndarray, float, np.ndarray]:
        """Least-squares optimum → (k*, misfit*, R) with design = Q R (closed form; Ipopt not needed)."""
        q, r = np.linalg.qr(self.design)
        k_star = np.linalg.solve(r, q.T @ self.target)
        return k_star, self.misfit(k_star), r


def _factor_columns(raw: np.ndarray, speed: np.ndarray) -> dict[str, np.ndarray]:
    """∂(N_fr + N_a)/∂k for each factor of [T18 Eq. 65] (k_pis = k1 + k2·n)."""
    cols = {"k1_pis": raw[:, 0], "k2_pis": raw[:, 0] * speed}
    cols.update({name: raw[:, i] for i, name in enumerate(FACTOR_NAMES[2:], start=1)})
    return cols


# ------------------------------------------------------------------------------------ results
@dataclass
class OptimisationResult:
    """Optimum of an operating-parameter NLP.

    settings: point_id, weight and per variable the optimum and the baseline (SI) and in engineering units.
    losses: point_id, N_opt, N_base, saving [W], saving_pct.
    constraints: one row per constraint group (and point): name, point_id, limit (SI), unit, active, the true
        per-sample extreme (``true_extreme``, display unit) and its margin to the limit (``min_margin``, ratio),
        shadow price dN*/d(limit) [W per unit] (positive: raising the limit raises the optimal losses).
    bounds: one row per variable bound: variable, side, value, active, shadow price [W per unit].
    design: one row per design parameter: key, unit and value, nominal, bounds as written in TOML.
    status, iterations: Ipopt's of the final solve (a map solved point by point: Solve_Succeeded if every point
        was, else Solved_To_Acceptable_Level, and the iterations summed over the points' final solves);
        solve_time: wall time of every solve, refinements included [s].
    """

    settings: pd.DataFrame
    losses: pd.DataFrame
    constraints: pd.DataFrame
    bounds: pd.DataFrame
    objective: float
    baseline: float
    status: str
    iterations: int
    solve_time: float
    factors: np.ndarray
    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    g: np.ndarray
    design: pd.DataFrame = field(default_factory=pd.DataFrame)   # key, unit, value, nominal, lower, upper (TOML unit)

    @property
    def active_set(self) -> list[str]:
        """Names of the active constraints and bounds (``name@point``)."""
        rows = [f"{r.name}@{r.point_id}" for r in self.constraints.itertuples() if r.active]
        return rows + [f"{r.variable}.{r.side}@{r.point_id}" for r in self.bounds.itertuples() if r.active]


@dataclass(frozen=True)
class _Group:
    """One named constraint group of one point: slice of g, limit, sense and display unit."""

    name: str
    point: int | None            # None: one row for the whole design (a spec check of the design parameters)
    rows: slice
    limit: float
    unit: str
    upper: bool


class LossOptimiser:
    """Operating-parameter NLP of one model over a set of points (traces fixed at the nominal ones).

    ``points``: SI points table (`points.points_from_frame`); their T_oil, p_rail and coolant_flow are the
    baseline and the start. ``free``: decision variables (subset of `VARIABLES`), ``shared``: those of them
    that take one value for all points; ``weights`` (points,) of the objective (default all 1);
    ``traces``: optional measured p_cyl (points, n, z) [Pa]. ``sharpness``: ρ of the aggregated film/λ rows
    (None: one row per crank-angle sample, the unaggregated NLP).

    ``design``: engine parameters (TOML key paths, free in ``model``: `EngineLossModel(spec, free=...)`) that
    are decision variables too, one value for all points, within ``design_bounds`` ({key: (low, high)} SI;
    default the schema's plausible range). With design parameters the film/λ limits hold at every point and
    the spec's checks that depend on them (`spec_checks`: bearing c/r and L/D, Stribeck f_cr < f₀) are
    constraints. Settings dicts carry the design values (SI) under their keys.

    ``compiled``: whether the point-by-point solves (`_solve_points`) with the limited-memory Hessian run their
    one sweep (rows and Jacobian, `IpoptSolver`) as generated C (`compiled.fast_function`: False, True or
    "auto"), built once per engine, grid, decision variables and limits and cached on disk. Off by default: the
    first build takes ≈ 25 s of gcc at 180 samples and pays for itself only over hundreds of point solves.
    """

    def __init__(self, model: EngineLossModel, points: pd.DataFrame, *, limits: OptimisationLimits | None = None,
                 free: Sequence[str] = VARIABLES, shared: Sequence[str] = (), weights=None, traces=None,
                 sharpness: float | None = AGGREGATION_SHARPNESS, design: Sequence[str] = (),
                 design_bounds: Mapping[str, tuple[float, float]] | None = None, compiled: str | bool = False):
        compiled_mod.wanted(compiled)        # a bad value is refused here, not at the first solve
        self.compiled = compiled
        self.model, self.limits = model, limits or OptimisationLimits.from_table({})
        self.sharpness = sharpness
        self.points = points.reset_index(drop=True)
        self.free, self.shared = tuple(free), tuple(shared)
        bad = sorted(set(self.free) - set(VARIABLES)) + sorted(set(self.shared) - set(self.free))
        if bad or not (self.free or design):
            raise SpecError(f"decision variables {list(self.free)} / shared {list(self.shared)}: {bad} not allowed;"
                            f" free ⊆ {list(VARIABLES)}, shared ⊆ free, at least one free or a design parameter")
        self.design, self._design_index, self.design_range = _design_variables(model, design, design_bounds or {})
        self.design_scale = parameters.variable_scale(model.params_nominal[self._design_index],
                                                      *self.design_range.T)          # x = θ/scale
        m = len(self.points)
        self.weights = np.ones(m) if weights is None else backend.finite(weights, "weights").reshape(-1)
        if self.weights.shape != (m,) or np.any(self.weights < 0) or not self.weights.sum() > 0:
            raise DataError(f"weights: need {m} non-negative values with a positive sum, got {self.weights}")
        self.traces = model.complete_traces(self.points, traces)
        spec = model.spec
        self._driven = model.with_variable_coolant_drive()     # the coolant flow reaches the pump in every mode
        speed = self.points["speed"].to_numpy(float)
        self.baseline_settings = {
            "T_oil": self.points["T_oil"].to_numpy(float), "p_rail": self.points["p_rail"].to_numpy(float),
            "coolant_flow": model.coolant_flow(self.points),       # given, else the pump's own k₂n [T18 Eq. 50]
            **{p.key: np.full(len(self.points), p.nominal) for p in self.design}}
        self.rail_requirement = self.limits.rail_requirement(spec, speed, self.points["load"].to_numpy(float))
        lim = self.limits
        self.coolant_heat = lim.coolant_heat_fraction * self.points["fuel"].to_numpy(float) * spec.lower_heating_value
        self.sizes = {v: (1 if v in self.shared else m) for v in self.free}
        self.n_x = sum(self.sizes.values()) + len(self.design)
        self._x = ca.MX.sym("x", self.n_x)
        self._k = ca.MX.sym("k", len(FACTOR_NAMES))
        objective, g, true_min, self.groups = self._graph(self._x, self._k)
        self.lbg, self.ubg = self._constraint_bounds()
        self._base_losses = self._point_losses_numeric(self.baseline_settings)
        self.f_scale = max(float(self.weights @ self._base_losses), 1.0)
        self.function = ca.Function("operating_block", [self._x, self._k], [objective, g], ["x", "factors"],
                                    ["objective", "g"])
        self.true_minima = ca.Function("true_minima", [self._x, self._k], [true_min], ["x", "factors"],
                                       ["ratio"])
        self._solvers: dict[tuple, IpoptSolver] = {}
        # what the last `_refine` and `_result` ask at the same point, and the baseline at the same factors
        self._true_minima_kept = solver_calls.LastCall(lambda x, k: np.asarray(self.true_minima(x, k)).ravel())
        self._baseline_kept = solver_calls.LastCall(lambda k: self.point_losses(self.baseline_settings, k))

    # ------------------------------------------------------------------------------ graph
    def settings_of(self, x) -> dict:
        """Per-point SI settings (1 × m rows, CasADi or numpy) from the scaled decision vector."""
        m, out, i = len(self.points), {}, 0
        for v in VARIABLES:
            if v not in self.free:
                out[v] = ca.DM(self.baseline_settings[v][None, :]) if backend.is_symbolic(x) else \
                    self.baseline_settings[v][None, :]
                continue
            offset, scale = SCALING[v]
            part = x[i:i + self.sizes[v]]
            i += self.sizes[v]
            value = offset + scale * part
            out[v] = (ca.repmat(value, 1, m) if self.sizes[v] == 1 else value.T) if backend.is_symbolic(x) else \
                np.broadcast_to(np.asarray(value, float).reshape(1, -1), (1, m)).copy()
        return out

    def params_of(self, x):
        """The model's ``params`` input (SI, `model.free` order; None without free parameters): the design
        parameters from the scaled decision vector, every other free parameter at its nominal value (numeric
        when no design parameter is decided)."""
        if not self.model.free:
            return None
        values = list(self.model.params_nominal)
        start = self.n_x - len(self.design)
        for j, i in enumerate(self._design_index):
            values[i] = self.design_scale[j] * x[start + j]
        return ca.vertcat(*values) if backend.is_symbolic(x) and self.design else np.asarray(values, float)

    def _params_of_settings(self, settings: dict):
        """``params`` of a settings dict: its design values (scalar or one per point, all equal) or nominal."""
        values = np.array(self.model.params_nominal, float)
        for j, p in enumerate(self.design):
            if p.key in settings:
                values[self._design_index[j]] = float(np.mean(settings[p.key]))
        return values if self.model.free else None

    def _model_call(self, settings: dict, factors, params=None):
        operating = {v: settings[v] for v in VARIABLES}
        args, _ = self._driven.arguments(self.points, self.traces, factors, params, **operating)
        m = len(self.points)
        if backend.is_symbolic(factors, params, *operating.values()):
            return self._symbolic_model(m, {k: v if backend.is_symbolic(v) else ca.MX(ca.DM(v))
                                            for k, v in args.items()})
        return self._driven.numeric(m)(**args)

    def _symbolic_model(self, m: int, args: dict) -> dict:
        """The model's outputs over ``m`` points in the NLP graph. One point is inlined (the graph of
        ``cycle_losses``, not a call of it; the model itself inlines its system's outputs): the NLP's Jacobian is
        then one forward sweep through the flat graph in which the rail pressure and the coolant flow reach only
        their pumps, instead of the derivative Function of a call, which evaluates the called graph again
        (measured at one point, 180 samples: value + Jacobian 1.9 ms instead of 6.3 ms; the same numbers to
        3e-16). Several points stay a map call."""
        return self._driven.mapped(m, symbolic=True).call(args, m == 1, False)

    def _graph(self, x, factors):
        settings = self.settings_of(x)
        params = self.params_of(x)
        out = self._model_call(settings, factors, params)
        objective = ca.mtimes(ca.sum1(out["power"]), ca.DM(self.weights))
        g, groups, true, row = [], [], [], 0          # true: per group the true extreme ratio (numeric check)
        for i in range(len(self.points)):
            for name, expr, extreme, limit, unit, upper in self._point_rows(out, i, settings, self.coolant_heat[i],
                                                                            self.rail_requirement[i]):
                g.append(expr)
                true.append(extreme)
                groups.append(_Group(name, i, slice(row, row + expr.numel()), float(limit), unit, upper))
                row += expr.numel()
        for check in spec_checks(self.model) if self.design else ():
            ratio = check.ratio(params)
            if ca.depends_on(ratio, x):             # moved by a design parameter, not only by other free ones
                g.append(ratio)
                true.append(ratio)
                groups.append(_Group(check.name, None, slice(row, row + 1), check.maximum, "1", True))
                row += 1
        return objective, ca.vertcat(*g), ca.vertcat(*true), groups

    def _point_rows(self, out: dict, i: int, settings: dict, heat, rail_requirement) -> list[tuple]:
        """Constraint rows of point ``i`` (column i of the model outputs ``out`` and of ``settings``), each as
        (name, g rows, true extreme, limit, unit, upper): the film/λ groups (one smooth-minimum row, or one row
        per sample without aggregation), the coolant rise at the heat to coolant ``heat`` [W], the rail
        pressure against ``rail_requirement`` [Pa] (numbers, or symbols of a point's data)."""
        z = self.model.n_cylinders
        lim = self.limits
        rows = []
        if "T_oil" in self.free or self.design:
            for name, width, limit, unit in (("rod_film", z, lim.rod_film_min, "um"),
                                             ("main_film", z + 1, lim.main_film_min, "um"),
                                             ("cam_lambda", 2 * z, lim.cam_lambda_min, "1")):
                ratio = ca.vec(out[name][:, i * width:(i + 1) * width]) / limit
                expr = soft_minimum(ratio, self.sharpness) if self.sharpness else ratio
                rows.append((name, expr, ca.mmin(ratio), limit, unit, False))
        if "coolant_flow" in self.free:
            rise = heat / (lim.coolant_density * lim.coolant_cp * settings["coolant_flow"][0, i])
            rows.append(("coolant_rise", rise / lim.coolant_rise_max, rise / lim.coolant_rise_max,
                         lim.coolant_rise_max, "K", True))
        if "p_rail" in self.free:
            ratio = settings["p_rail"][0, i] / rail_requirement
            rows.append(("rail_requirement", ratio, ratio, rail_requirement, "bar", False))
        return rows

    def _constraint_bounds(self):
        size = self.groups[-1].rows.stop if self.groups else 0
        lbg, ubg = np.full(size, -np.inf), np.full(size, np.inf)
        for grp in self.groups:
            (ubg if grp.upper else lbg)[grp.rows] = 1.0
        return lbg, ubg

    def variable_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Scaled bounds of the decision vector (oil temperature limits, pump and rail ranges)."""
        lim = self.limits
        ranges = {"T_oil": (lim.T_oil_min, lim.T_oil_max), "p_rail": (1e5, lim.p_rail_max),
                  "coolant_flow": (lim.coolant_flow_min, lim.coolant_flow_max)}
        lo, hi = [], []
        for v in self.free:
            offset, scale = SCALING[v]
            lo += [(ranges[v][0] - offset) / scale] * self.sizes[v]
            hi += [(ranges[v][1] - offset) / scale] * self.sizes[v]
        lo += list(self.design_range[:, 0] / self.design_scale)
        hi += list(self.design_range[:, 1] / self.design_scale)
        return np.array(lo), np.array(hi)

    def scaled(self, settings: dict) -> np.ndarray:
        """Scaled decision vector of per-point SI settings (shared variables: weighted mean)."""
        parts = []
        for v in self.free:
            offset, scale = SCALING[v]
            value = np.asarray(settings[v], float).reshape(-1)
            if self.sizes[v] == 1:
                value = np.array([value @ self.weights / self.weights.sum()])
            parts.append((value - offset) / scale)
        design = self._params_of_settings(settings)
        if self.design:
            values = np.clip(design[self._design_index], self.design_range[:, 0], self.design_range[:, 1])
            parts.append(values / self.design_scale)
        return np.concatenate(parts)

    # ------------------------------------------------------------------------------ numeric evaluation
    def _point_losses_numeric(self, settings: dict, factors=None) -> np.ndarray:
        factors = self.model.spec.calibration.vector() if factors is None else factors
        rows = {v: np.asarray(settings[v], float).reshape(1, -1) for v in VARIABLES}
        out = self._model_call(rows, np.asarray(factors, float), self._params_of_settings(settings))
        return backend.finite(np.sum(out["power"], axis=0).ravel(), "point losses")

    def point_losses(self, settings: dict, factors=None) -> np.ndarray:
        """N_fr + N_a [W] per point at per-point SI ``settings`` (dict of (points,) arrays; design parameters
        under their keys, default nominal), numeric model."""
        return self._point_losses_numeric(settings, factors)

    # ------------------------------------------------------------------------------ solve
    def nlp(self, factors) -> dict:
        """The NLP dict (x scaled, f scaled, g) at numeric or symbolic ``factors`` (7), the graph of `function`
        inlined (`_symbolic_model`)."""
        objective, g = self.function.call([self._x, factors], True, False)
        return {"x": self._x, "f": objective / self.f_scale, "g": g}

    def _solver(self, hessian: str, ipopt: dict | None) -> IpoptSolver:
        """The NLP with the factors as parameter p, built once per Hessian choice and Ipopt options."""
        key = (hessian, repr(sorted((ipopt or {}).items())))
        if key not in self._solvers:
            self._solvers[key] = IpoptSolver({**self.nlp(self._k), "p": self._k}, hessian, ipopt)
        return self._solvers[key]

    @property
    def separable(self) -> bool:
        """Whether the NLP falls apart into one NLP per point: several points, no shared variable and no design
        parameter, so each point's variables enter only its own objective term and constraint rows."""
        return len(self.points) > 1 and self._pointwise

    @property
    def _pointwise(self) -> bool:
        """Whether `solve` goes point by point (`_solve_points`): no shared variable and no design parameter. A
        single point too: its NLP then takes the point's data as parameters, so one solver (and one compiled
        sweep) serves every point of the engine and grid."""
        return not self.shared and not self.design

    def solve(self, factors=None, hessian: str = "limited-memory", x0=None, ipopt: dict | None = None,
              joint: bool = False, progress: Callable[[str], None] | None = None) -> OptimisationResult:
        """Minimise the weighted N_fr + N_a at ``factors`` (default: the spec's calibration). Without shared
        variables and design parameters (`separable` maps and single points) the problem is solved point by point
        (`_solve_points`; the same optimum as the joint NLP, ``joint=True``); ``progress`` then gets one line per
        point solved (none for a single point: its result says it)."""
        factors = np.asarray(self.model.spec.calibration.vector() if factors is None else factors, float)
        x = np.array(self.scaled(self.baseline_settings) if x0 is None else x0, float).ravel()
        lbx, ubx = self.variable_bounds()
        lbg, moved = self.lbg.copy(), np.ones(len(self.points), bool)
        by_point = self._pointwise and not joint
        sol, point_stats, total = {"x": x}, [None] * len(self.points), 0.0
        for _ in range(1 + (REFINEMENTS if self.sharpness else 0)):
            if by_point:
                stats, elapsed = self._solve_points(hessian, ipopt, sol, lbx, ubx, lbg, factors, moved, point_stats,
                                                    progress)
            else:
                sol, stats, elapsed = run_ipopt(self._solver(hessian, ipopt), sol["x"], lbx, ubx, lbg, self.ubg,
                                                factors)
                if not stats["success"]:
                    raise SolverError(self._failure_message(stats, sol["x"], sol["g"], lbx, ubx),
                                      status=stats["return_status"], stats=stats)
            total += elapsed
            before = lbg.copy()
            if not self._refine(lbg, sol["x"], sol["g"], sol["lam_g"], factors):
                break
            moved = np.array([np.any(lbg[rows] != before[rows]) for _, rows in self._point_blocks])
        return self._result(sol["x"], sol["g"], sol["lam_g"], sol["lam_x"], factors, stats, total)

    @functools.cached_property
    def _point_blocks(self) -> list[tuple[np.ndarray, slice]]:
        """Per point of a separable problem: its entries of the decision vector and its rows of g."""
        m, blocks = len(self.points), []
        for i in range(m):
            rows = [grp.rows for grp in self.groups if grp.point == i]
            blocks.append((np.arange(len(self.free)) * m + i, slice(rows[0].start, rows[-1].stop) if rows else
                           slice(0, 0)))
        return blocks

    def _solve_points(self, hessian: str, ipopt: dict | None, sol: dict, lbx, ubx, lbg, factors, todo,
                      point_stats: list, progress: Callable[[str], None] | None) -> tuple[dict, float]:
        """Solve the points flagged in ``todo`` one by one with one cached one-point solver (`_point_nlp`),
        from and into the whole-problem solution ``sol`` (x, g, lam_g, lam_x; filled in place) and the
        per-point Ipopt stats. Point i minimises w_i·N_i/s_i with s_i = max(w_i·N_i,base, 1 W), so its
        multipliers are the joint ones times F/s_i (F = `f_scale`). → (summary stats, wall time [s])."""
        key = ("point", hessian, repr(sorted((ipopt or {}).items())))
        if key not in self._solvers:
            self._solvers[key] = IpoptSolver(self._point_nlp(), hessian, ipopt, self.compiled)
        solver, data = self._solvers[key], self._point_data
        for name, size in (("g", self.lbg.size), ("lam_g", self.lbg.size), ("lam_x", self.n_x)):
            sol.setdefault(name, np.zeros(size))
        total = 0.0
        for i, (cols, rows) in enumerate(self._point_blocks):
            if not todo[i]:
                continue
            part, stats, elapsed = run_ipopt(solver, sol["x"][cols], lbx[cols], ubx[cols], lbg[rows], self.ubg[rows],
                                             np.r_[factors, data[i]])
            total += elapsed
            again, point_stats[i] = point_stats[i] is not None, stats
            sol["x"][cols], sol["g"][rows] = part["x"], part["g"]
            to_joint = self._point_scale[i] / self.f_scale
            sol["lam_g"][rows], sol["lam_x"][cols] = part["lam_g"] * to_joint, part["lam_x"] * to_joint
            if not stats["success"]:
                raise SolverError(self._failure_message(stats, sol["x"], sol["g"], lbx, ubx, point=i),
                                  status=stats["return_status"], stats=stats)
            if progress is not None and len(todo) > 1:      # a single point's solve is the result's own line
                progress(f"point {self.points['point_id'].iloc[i]} ({i + 1}/{len(todo)}"
                         f"{', re-solved with its refined film bounds' if again else ''}): {stats['return_status']}, "
                         f"{stats['iter_count']} iterations, {elapsed:.2f} s")
        statuses = {s["return_status"] for s in point_stats}
        status = "Solve_Succeeded" if statuses == {"Solve_Succeeded"} else "Solved_To_Acceptable_Level"
        return {"return_status": status, "iter_count": sum(s["iter_count"] for s in point_stats),
                "success": True}, total

    @functools.cached_property
    def _point_scale(self) -> np.ndarray:
        """s_i of `_solve_points`: the objective scale of each point's NLP [W]."""
        return np.maximum(self.weights * self._base_losses, 1.0)

    @functools.cached_property
    def _point_inputs(self) -> list[dict]:
        """The model's inputs of each point alone at the baseline settings, factors and params left out (columns
        i·w … (i+1)·w − 1 of each n × (m·w) input of `EngineLossModel.arguments`)."""
        args, _ = self._driven.arguments(self.points, self.traces, self.model.spec.calibration.vector(),
                                         **{v: self.baseline_settings[v][None, :] for v in VARIABLES})
        m = len(self.points)
        return [{k: np.asarray(v)[:, i * (v.shape[1] // m):(i + 1) * (v.shape[1] // m)] for k, v in args.items()
                 if k not in ("factors", "params")} for i in range(m)]

    @functools.cached_property
    def _point_data(self) -> np.ndarray:
        """Parameters of each point's NLP after the factors (points, k): the model inputs not decided
        (`_point_inputs`, column-major), heat to coolant [W], rail requirement [Pa], objective weight w_i/s_i."""
        return np.array([np.concatenate([*(v.ravel(order="F") for k, v in inputs.items() if k not in self.free),
                                         [self.coolant_heat[i], self.rail_requirement[i],
                                          self.weights[i] / self._point_scale[i]]])
                         for i, inputs in enumerate(self._point_inputs)])

    def _point_nlp(self) -> dict:
        """The NLP of one point of a separable problem (scaled x of its free variables, f = w_i·N_i/s_i, g its rows
        as in `_graph`), the point's data as parameter p = [factors (7), `_point_data` row]."""
        x = ca.MX.sym("x", len(self.free))
        args = {k: ca.MX.sym(k, *v.shape) for k, v in self._point_inputs[0].items()}
        data = [ca.vec(v) for k, v in args.items() if k not in self.free]
        for j, v in enumerate(self.free):
            offset, scale = SCALING[v]
            args[v] = offset + scale * x[j]
        heat, rail, weight = ca.MX.sym("heat"), ca.MX.sym("rail"), ca.MX.sym("weight")
        if self.model.free:
            args["params"] = ca.DM(self.model.params_nominal)
        out = self._symbolic_model(1, {**args, "factors": self._k})
        rows = self._point_rows(out, 0, {v: args[v] for v in VARIABLES}, heat, rail)
        return {"x": x, "p": ca.vertcat(self._k, *data, heat, rail, weight), "f": weight * ca.sum1(out["power"]),
                "g": ca.vertcat(*(r[1] for r in rows))}

    def _true_minima_at(self, x, factors) -> np.ndarray:
        """`true_minima` at (x, factors) as numbers (the last `_refine` and `_result` ask at the same point)."""
        return self._true_minima_kept(x, factors)

    def _baseline_losses(self, factors) -> np.ndarray:
        """`point_losses` at the baseline settings (the same for every solve at these factors)."""
        return self._baseline_kept(factors).copy()

    def _refine(self, lbg: np.ndarray, x, g, lam_g, factors) -> bool:
        """Lower each active aggregated film/λ bound by its gap (true minimum − soft minimum) so that the
        true minimum sits on the limit; True if any bound moved by more than `REFINE_TOL`."""
        true = self._true_minima_at(x, factors)
        moved = False
        for j, grp in enumerate(self.groups):
            if grp.upper or grp.rows.stop - grp.rows.start != 1 or lbg[grp.rows.start] == -np.inf:
                continue
            k = grp.rows.start
            active = abs(lam_g[k]) > ACTIVE_MULTIPLIER
            if (active and abs(true[j] - 1.0) > REFINE_TOL) or true[j] < 1.0 - REFINE_TOL:
                lbg[k] = 1.0 - (true[j] - g[k])
                moved = True
        return moved

    def _failure_message(self, stats: dict, x, g, lbx, ubx, point: int | None = None) -> str:
        """What failed: the violated groups and the variables at a bound (of point ``point`` only, if given)."""
        viol = []
        for grp in self.groups if point is None else [grp for grp in self.groups if grp.point == point]:
            values = g[grp.rows]
            worst = float(values.max() - 1.0) if grp.upper else float(1.0 - values.min())
            if worst > 1e-6:
                pid = "all" if grp.point is None else self.points["point_id"].iloc[grp.point]
                viol.append(f"{grp.name}@{pid} (limit {_display(grp.limit, grp.unit):g} {grp.unit}, violated by "
                            f"{100 * worst:.3g} %)")
        names = self._names()
        at_bound = [f"{names[j]} at its {'lower' if abs(x[j] - lbx[j]) < 1e-6 else 'upper'} limit"
                    for j in (range(self.n_x) if point is None else self._point_blocks[point][0])
                    if min(abs(x[j] - lbx[j]), abs(x[j] - ubx[j])) < 1e-6]
        where = "" if point is None else f" of point {self.points['point_id'].iloc[point]} (solved on its own)"
        return (f"operating-parameter NLP{where} failed after {stats.get('iter_count', '?')} iterations; conflicting "
                f"constraints: {', '.join(viol) or 'none violated at the last iterate'}; "
                f"bounds reached: {', '.join(at_bound) or 'none'}")

    def _names(self) -> list[str]:
        ids = self.points["point_id"].tolist()
        return [f"{v}@{'all' if v in self.shared else ids[i]}" for v in self.free for i in range(self.sizes[v])] + \
            [f"{p.key}@all" for p in self.design]

    def _variable_scaling(self, name: str) -> tuple[float, float, str, float]:
        """(offset, scale, engineering unit, SI per unit) of the decision variable named ``name``."""
        if name in SCALING:
            return (*SCALING[name], ENGINEERING_UNITS[name], _per_unit(ENGINEERING_UNITS[name]))
        j = [p.key for p in self.design].index(name)
        return 0.0, float(self.design_scale[j]), self.design[j].unit, self.design[j].si_per_key_unit

    def _result(self, x, g, lam_g, lam_x, factors, stats, elapsed) -> OptimisationResult:
        settings = {k: np.asarray(v, float).ravel() for k, v in self.settings_of(x).items()}
        design = self.params_of(x)
        settings.update({p.key: np.full(len(self.points), design[i]) for p, i in zip(self.design, self._design_index,
                                                                                      strict=True)})
        n_opt = self.point_losses(settings, factors)
        n_base = self._baseline_losses(factors)
        ids = self.points["point_id"].tolist()
        columns = {"point_id": ids, "weight": self.weights}
        for v in VARIABLES:
            unit = ENGINEERING_UNITS[v] if v != "T_oil" else "degC"
            columns.update({v: settings[v], f"{v}_base": self.baseline_settings[v],
                            f"{v}_{unit}": from_si(settings[v], unit)})
        columns.update({p.key: settings[p.key] for p in self.design})
        table = pd.DataFrame(columns)
        losses = pd.DataFrame({"point_id": ids, "N_opt": n_opt, "N_base": n_base, "saving": n_base - n_opt,
                               "saving_pct": 100.0 * (n_base - n_opt) / n_base})
        true = self._true_minima_at(x, factors)
        rows = []
        for j, grp in enumerate(self.groups):
            lam = lam_g[grp.rows]
            slack = true[j] - 1.0
            # dN*/dL of c(q(x)/L) ≥ 1 (or ≤ 1): ∂c/∂L = −(Σ ∂c/∂qᵢ·qᵢ)/L ≈ −c/L for the soft minimum and the rows
            price = -float(lam @ g[grp.rows]) * self.f_scale / grp.limit
            active = abs(slack) < ACTIVE_SLACK and np.any(np.abs(lam) > ACTIVE_MULTIPLIER)
            rows.append({"name": grp.name, "point_id": "all" if grp.point is None else ids[grp.point],
                         "limit": grp.limit, "unit": grp.unit,
                         "limit_display": _display(grp.limit, grp.unit), "min_margin": abs(slack),
                         "true_extreme": _display(true[j] * grp.limit, grp.unit), "active": bool(active),
                         "shadow_price": price * _per_unit(grp.unit), "shadow_unit": f"W per {grp.unit}"})
        lbx, ubx = self.variable_bounds()
        bounds = []
        for j, name in enumerate(self._names()):
            var, pid = name.rsplit("@", 1)
            offset, scale, unit, per_unit = self._variable_scaling(var)
            for side, b in (("lower", lbx[j]), ("upper", ubx[j])):
                on_side = lam_x[j] < 0 if side == "lower" else lam_x[j] > 0
                active = abs(x[j] - b) < ACTIVE_SLACK and abs(lam_x[j]) > ACTIVE_MULTIPLIER and on_side
                price = -lam_x[j] * self.f_scale / scale if on_side else 0.0   # dN*/d(bound)
                bounds.append({"variable": var, "point_id": pid, "side": side, "value": offset + scale * b,
                               "active": bool(active), "shadow_price": price * per_unit,
                               "shadow_unit": f"W per {unit}"})
        designed = pd.DataFrame([{"key": p.key, "unit": p.unit, "value": p.to_key_unit(settings[p.key][0]),
                                  "nominal": p.to_key_unit(p.nominal), "lower": p.to_key_unit(lo),
                                  "upper": p.to_key_unit(hi)}
                                 for p, (lo, hi) in zip(self.design, self.design_range, strict=True)])
        return OptimisationResult(table, losses, pd.DataFrame(rows), pd.DataFrame(bounds),
                                  float(self.weights @ n_opt), float(self.weights @ n_base), stats["return_status"],
                                  int(stats["iter_count"]), elapsed, factors, x, lam_g, lam_x, g, designed)


def _design_variables(model: EngineLossModel, keys: Sequence[str], bounds: Mapping[str, tuple[float, float]]):
    """Design parameters among ``model.free``: (parameters, their positions in ``params``, SI ranges (k, 2))."""
    free = [p.key for p in model.free]
    missing = [k for k in keys if k not in free]
    if missing:
        raise SpecError(f"design parameters {missing}: not free in the model; build it with "
                        f"EngineLossModel(spec, free=({', '.join(repr(k) for k in keys)},))")
    if len(set(keys)) != len(keys):
        raise SpecError(f"design parameters {list(keys)}: each once")
    unknown = sorted(set(bounds) - set(keys))
    if unknown:
        raise SpecError(f"design bounds for {unknown}: not design parameters {list(keys)}")
    params = [model.free[free.index(k)] for k in keys]
    ranges = []
    for p in params:
        lo, hi = bounds.get(p.key, p.search_bounds)
        allowed = p.allowed
        if not (allowed[0] <= lo < hi <= allowed[1] and math.isfinite(lo) and math.isfinite(hi)):
            raise SpecError(f"design bounds of {p.key}: [{lo:g}, {hi:g}] (SI) must be finite, increasing and "
                            f"inside the schema's allowed range [{allowed[0]:g}, {allowed[1]:g}] (SI)")
        ranges.append((float(lo), float(hi)))
    return tuple(params), [free.index(k) for k in keys], np.array(ranges, float).reshape(-1, 2)


def _per_unit(unit: str) -> float:
    """SI size of one engineering unit (W per SI unit × this = W per engineering unit)."""
    return {"K": 1.0, "bar": 1e5, "lpm": 1e-3 / 60.0, "um": 1e-6, "1": 1.0}[unit]


def _display(value: float, unit: str) -> float:
    return value / _per_unit(unit)


class IpoptSolver:
    """Ipopt on the epigraph form of ``nlp`` (x, f, g and optionally p): min t s.t. f(x) − t = 0 and g(x).

    CasADi's Ipopt interface evaluates f, g, ∇f and ∂g/∂x as four Functions, each a sweep through the whole
    model; with the objective as one more constraint row, one evaluation gives f and g and one Jacobian sweep
    gives ∇f with ∂g/∂x (measured at one point, 180 samples: 1.3 ms instead of 2.6 ms, 5.2 ms instead of
    8.9 ms). t enters linearly, its row's multiplier is 1 at every step after the first, so the KKT system and
    the Hessian of the Lagrangian are the original ones. With the limited-memory Hessian the rows and their
    Jacobian come from one sweep per iterate (`_OneSweep`): Ipopt asks for g at a trial point and then, once it
    is accepted, for ∂g/∂x at the same point; ``compiled`` (`compiled.fast_function`'s mode) runs that sweep as
    cached generated C. Called like the ``nlpsol`` Function (x0, lbx, ubx, lbg, ubg, p); answers x, f, g, lam_g,
    lam_x of the original NLP."""

    def __init__(self, nlp: dict, hessian: str = "limited-memory", ipopt: dict | None = None,
                 compiled: str | bool = False):
        if hessian not in ("exact", "limited-memory"):
            raise SpecError(f"hessian = {hessian!r}: must be 'exact' or 'limited-memory'")
        x, f, g = nlp["x"], nlp["f"], nlp["g"]
        p = nlp.get("p", ca.MX.sym("p", 0, 1))
        fg = ca.vertcat(f, g)
        opts = {"print_level": 0, "sb": "yes", "tol": 1e-8, "acceptable_tol": ACCEPTABLE_TOL, "acceptable_iter": 3,
                "acceptable_compl_inf_tol": ACCEPTABLE_COMPLEMENTARITY, "acceptable_constr_viol_tol": 1e-8,
                "max_iter": 200, "hessian_approximation": hessian, **(ipopt or {})}
        if hessian == "exact":              # second derivatives through the graph: Ipopt's Functions of (x, p)
            self._sweep, self._value = None, ca.Function("nlp_rows", [x, p], [fg])
        else:                               # first derivatives only: the one sweep, p bound per solve
            sweep, start = _warm_started(x, p, fg)
            self._sweep = _OneSweep(compiled_mod.fast_function(sweep, compiled, compiled_mod.FLAGS), start)
            x, p = ca.MX.sym("x", x.numel()), ca.MX.sym("p", 0, 1)
            fg = self._sweep(x)
        t = ca.MX.sym("t")
        self.nlpsol = ca.nlpsol("loss_nlp", "ipopt", {"x": ca.vertcat(x, t), "p": p, "f": t,
                                                      "g": ca.vertcat(fg[1:], fg[0] - t)},
                                {"ipopt": opts, "print_time": False})

    def __call__(self, x0, lbx, ubx, lbg, ubg, p=()) -> dict:
        x0, p = np.asarray(x0, float).ravel(), np.asarray(p, float).ravel()
        if self._sweep is None:
            t0 = float(self._value(x0, p)[0])
        else:
            self._sweep.bind(p)
            t0, p = float(self._sweep.at(x0)[0][0]), np.zeros(0)
        sol = self.nlpsol(x0=np.r_[x0, t0], lbx=np.r_[lbx, -np.inf], ubx=np.r_[ubx, np.inf], lbg=np.r_[lbg, 0.0],
                          ubg=np.r_[ubg, 0.0], p=p)
        solver_calls.raise_kept()         # a signal inside the one-sweep callbacks stops the solve here
        out = {k: np.asarray(sol[k]).ravel()[:-1] for k in ("x", "g", "lam_g", "lam_x")}
        return {**out, "f": float(sol["f"])}

    def stats(self) -> dict:
        return solver_calls.stats(self.nlpsol)


def _warm_started(x, p, fg) -> tuple[ca.Function, ca.Function]:
    """The one sweep (x, p, z₀) → ([f; g], ∂[f; g]/∂x, z) of an NLP's rows with every rootfinder of their graph
    (the model's coupled implicit equations: the oil circuit; Ocvirk's [T18 Eq. 21] are unrolled elementwise steps,
    docs/design.md §4) started at its part of z₀ instead of its explicit start, z the solutions; and (x, p) → the
    explicit starts. The solutions and their implicit-function derivatives do not depend on the start."""
    roots = rootfinder_calls(ca.Function("nlp_rows", [x, p], [fg]))
    starts = [c.dep(0) for c in roots]
    z0 = ca.MX.sym("z0", sum(s.numel() for s in starts))
    parts = ca.vertsplit(z0, np.cumsum([0, *(s.numel() for s in starts)]).tolist()) if roots else []
    fg, *solutions = ca.graph_substitute([fg, *(c.get_output(0) for c in roots)], starts,
                                         [ca.reshape(z, s.shape) for z, s in zip(parts, starts, strict=True)])
    solved = ca.vertcat(*(ca.vec(z) for z in solutions)) if roots else ca.MX(0, 1)
    explicit = ca.vertcat(*(ca.vec(s) for s in starts)) if roots else ca.MX(0, 1)
    return (ca.Function("nlp_sweep", [x, p, z0], [fg, ca.jacobian(fg, x), solved]),
            ca.Function("nlp_start", [x, p], [explicit]))


class _OneSweep(ca.Callback):
    """x → [f; g] of an NLP from ``sweep`` (x, p, z₀) → ([f; g], ∂[f; g]/∂x, z) (`_warm_started`), one call per
    point: the answer at the last x is kept, so the Jacobian after the rows at an accepted trial point costs no
    second sweep (one point, 180 samples: 1.9 ms per iterate instead of 1.3 + 1.9 ms), and each sweep's
    rootfinders start from the last sweep's finite solutions (the first, and any after a non-finite one, from
    ``start``). ``p`` is fixed per solve (`bind`)."""

    def __init__(self, sweep: ca.Function, start: ca.Function):
        ca.Callback.__init__(self)
        self.sweep, self.start, self._p, self._z = sweep, start, ca.DM.zeros(sweep.nnz_in(1)), None
        self._swept, self._jacobian = solver_calls.LastCall(self._sweep_at), None
        self.construct("nlp_one_sweep", {"enable_fd": False})

    def bind(self, p: np.ndarray) -> None:
        """Parameters of the next solve; its first sweep starts the rootfinders at their explicit start."""
        self._p, self._z = ca.DM(np.asarray(p, float).ravel()), None    # converted once per solve
        self._swept.forget()

    def at(self, x) -> tuple[ca.DM, ca.DM]:
        """([f; g], ∂[f; g]/∂x) at x, swept once per x."""
        return self._swept(np.asarray(x, float).ravel())

    def _sweep_at(self, x: np.ndarray) -> list:
        z = self.start(x, self._p) if self._z is None else self._z
        *out, z = self.sweep(x, self._p, z)
        # a failed solve (NaN at an absurd trial point) must not become the start of every later sweep
        self._z = z if np.all(np.isfinite(np.asarray(z))) else None
        return out

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i) -> ca.Sparsity:
        return self.sweep.sparsity_in(0)

    def get_sparsity_out(self, i) -> ca.Sparsity:
        return self.sweep.sparsity_out(0)

    def eval(self, args):
        return solver_calls.guarded(lambda: [self.at(args[0])[0]], [self.sweep.sparsity_out(0)])

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = _SweepJacobian(self, name, opts)      # CasADi holds no reference to a Python callback
        return self._jacobian


class _SweepJacobian(ca.Callback):
    """(x, [f; g]) → ∂[f; g]/∂x of a `_OneSweep` (its kept answer at x)."""

    def __init__(self, rows: _OneSweep, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.rows = rows
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i) -> ca.Sparsity:
        return self.rows.sweep.sparsity_in(0) if i == 0 else self.rows.sweep.sparsity_out(0)

    def get_sparsity_out(self, i) -> ca.Sparsity:
        return self.rows.sweep.sparsity_out(1)

    def eval(self, args):
        return solver_calls.guarded(lambda: [self.rows.at(args[0])[1]], [self.rows.sweep.sparsity_out(1)])


def run_ipopt(solver: IpoptSolver, x0, lbx, ubx, lbg, ubg, p=None):
    """One solve → (solution dict, stats, wall time [s]); the caller checks ``stats["success"]``."""
    start = time.perf_counter()
    sol = solver(x0, lbx, ubx, lbg, ubg, () if p is None else p)
    return sol, solver.stats(), time.perf_counter() - start


# ------------------------------------------------------------------------------------ joint NLP
@dataclass
class JointResult:
    """Joint calibrate-and-optimise answer: the sequential reference (k*, x*(k*)), the lowest optimised
    loss over constants with misfit ≤ (1+δ)·misfit* and the highest one (with an upper bound)."""

    delta: float
    misfit_star: float
    k_star: np.ndarray
    sequential: OptimisationResult
    low: OptimisationResult
    high: OptimisationResult
    high_upper_bound: float
    k_low: np.ndarray
    k_high: np.ndarray
    misfit_low: float
    misfit_high: float

    def band(self) -> pd.DataFrame:
        """Optimised losses and savings (W, %) at k*, the lowest and the highest end of the band."""
        rows = []
        for name, res in (("sequential", self.sequential), ("low", self.low), ("high", self.high)):
            rows.append({"case": name, "objective_W": res.objective, "baseline_W": res.baseline,
                         "saving_W": res.baseline - res.objective,
                         "saving_pct": 100.0 * (res.baseline - res.objective) / res.baseline})
        return pd.DataFrame(rows)


class JointProblem:
    """The calibration block (free factors of [T18 Eq. 65]) and the operating block over one model."""

    def __init__(self, optimiser: LossOptimiser, calibration: CalibrationBlock):
        self.optimiser, self.calibration = optimiser, calibration
        self.k_star, self.misfit_star, self._r = calibration.solve()

    def factors_of(self, u, delta: float):
        """Free factors on the misfit ellipsoid: k = k* + √(δ·misfit*)·R⁻¹u (numpy or CasADi)."""
        radius = math.sqrt(max(delta, 0.0) * self.misfit_star)
        r_inv = np.linalg.inv(self._r)
        return self.k_star + radius * (ca.mtimes(ca.DM(r_inv), u) if backend.is_symbolic(u) else r_inv @ u)

    def solve(self, delta: float = 0.0, hessian: str = "limited-memory", max_high_iter: int = 5,
              sequential: OptimisationResult | None = None) -> JointResult:
        """Sequential reference (calibrate, then optimise at k*; pass it if already solved), the lowest
        (one joint NLP) and the highest (concave max-min, see `_highest`) optimised loss."""
        if not (delta >= 0.0 and math.isfinite(delta)):
            raise SpecError(f"joint delta = {delta!r}: must be a finite number >= 0")
        opt, cal = self.optimiser, self.calibration
        sequential = sequential or opt.solve(cal.factors(self.k_star), hessian)
        p = len(cal.free)
        u = ca.MX.sym("u", p)
        base = opt.nlp(cal.factors(self.factors_of(u, delta)))
        lbx, ubx = opt.variable_bounds()
        lbg_op, ubg = opt.lbg.copy(), opt.ubg
        g = base["g"]
        if delta > 0.0:   # at δ = 0 the set misfit ≤ misfit* is the point k* (u fixed at 0 by its bounds)
            g = ca.vertcat(g, cal.misfit(self.factors_of(u, delta)) / self.misfit_star)
            ubg = np.r_[ubg, 1.0 + delta]
        nlp = {"x": ca.vertcat(base["x"], u), "f": base["f"], "g": g}
        u_bound = 1.0 if delta > 0.0 else 0.0
        lbx, ubx = np.r_[lbx, -u_bound * np.ones(p)], np.r_[ubx, u_bound * np.ones(p)]
        x0 = np.r_[opt.scaled(opt.baseline_settings), np.zeros(p)]      # the sequential solve's start
        solver, n_g, elapsed = IpoptSolver(nlp, hessian), opt.lbg.size, 0.0
        for _ in range(1 + (REFINEMENTS if opt.sharpness else 0)):     # as LossOptimiser.solve: true minima on
            lbg = np.r_[lbg_op, -np.inf] if delta > 0.0 else lbg_op     # the limits of active aggregated rows
            sol, stats, seconds = run_ipopt(solver, x0, lbx, ubx, lbg, ubg)
            elapsed += seconds
            x = np.asarray(sol["x"]).ravel()
            g_all, lam_g = np.asarray(sol["g"]).ravel(), np.asarray(sol["lam_g"]).ravel()
            if not stats["success"]:
                raise SolverError("joint calibrate-and-optimise NLP failed: " +
                                  opt._failure_message(stats, x[:-p], g_all[:n_g], lbx[:-p], ubx[:-p]),
                                  status=stats["return_status"], stats=stats)
            k_low = np.asarray(self.factors_of(x[-p:], delta), float).ravel()
            if not opt._refine(lbg_op, x[:-p], g_all[:n_g], lam_g[:n_g], cal.factors(k_low)):
                break
            x0 = x
        low = opt._result(x[:-p], g_all[:n_g], lam_g[:n_g], np.asarray(sol["lam_x"]).ravel()[:-p],
                          cal.factors(k_low), stats, elapsed)
        high, bound, k_high = self._highest(delta, sequential, hessian, max_high_iter)
        return JointResult(delta, self.misfit_star, self.k_star, sequential, low, high, bound, k_low, k_high,
                           cal.misfit(k_low), cal.misfit(k_high))

    def _highest(self, delta: float, start: OptimisationResult, hessian: str, max_iter: int):
        """max over the ellipsoid of V(u) = min_x L(k(u), x). L is linear in u at fixed x, so V is concave and
        ∂V/∂u = ∂L/∂u at x*(u) (envelope theorem): step to the maximiser of the linearisation on ‖u‖ ≤ 1,
        re-solve x, repeat. Returns (best result, upper bound V(u_j) + ‖∇V‖ − ∇Vᵀu_j, k)."""
        opt, cal = self.optimiser, self.calibration
        best, best_k = start, self.k_star
        if delta == 0.0:
            return best, start.objective, best_k
        p = len(cal.free)
        u_sym = ca.MX.sym("u", p)
        x_sym = ca.MX.sym("x", opt.n_x)
        objective, _ = opt.function(x_sym, cal.factors(self.factors_of(u_sym, delta)))
        grad_u = ca.Function("dL_du", [x_sym, u_sym], [ca.gradient(objective, u_sym)])
        u, res, bound = np.zeros(p), start, np.inf
        for _ in range(max_iter):
            grad = np.asarray(grad_u(res.x, u)).ravel()
            bound = min(bound, res.objective + np.linalg.norm(grad) - grad @ u)
            u_new = grad / max(np.linalg.norm(grad), 1e-300)
            if np.linalg.norm(u_new - u) < 1e-4 or bound - best.objective <= 1e-6 * abs(best.objective):
                break
            u = u_new
            k = np.asarray(self.factors_of(u, delta), float).ravel()
            res = opt.solve(cal.factors(k), hessian, x0=res.x)
            if res.objective > best.objective:
                best, best_k = res, k
        return best, max(bound, best.objective), best_k
