"""The whole-engine loss model: every sub-model as an acausal component on one crankshaft flange.

`EngineLossModel(spec)` builds, once per engine and grid, the `acausal.System` of the crank mechanism,
the lubricant (shared medium: oil temperature in, viscosity to every component), the piston pack, the
journal bearings (Ocvirk's eccentricity as implicit equations), the valve train and the coolant, oil
(pump + gallery + relief valve, connected by fluid ports) and fuel pumps, and translates it into one
`casadi.Function` ``cycle_losses``:

inputs (per operating point, SI): ``speed`` [rad/s], ``fuel`` [kg/s], ``T_oil`` [K], ``T_coolant`` [K],
``p_rail`` [Pa], ``coolant_flow`` [m³/s] (an electric pump's flow; a mechanical pump derives its own from
the speed, [T18 Eq. 50]), ``p_cyl``, ``p_v2``, ``p_v3``
(n × z) [Pa] absolute cylinder and inter-ring pressures, ``factors`` (7) of [T18 Eq. 65] in
`FACTOR_NAMES` order;

outputs: ``raw`` (11) component powers before the factors [W], ``power`` (11) after them [W] in
`COMPONENTS` order (friction, [T18]'s three pumps, then the optional auxiliaries of
`components.auxiliaries`, 0 W where absent), ``N_fr``, ``N_a``, ``N_total`` [W], ``fmep`` (11) [Pa],
``fuel_share`` (11) [-] of ṁ_f·H_v (0 at a motoring point, ṁ_f = 0, where `evaluate` reports it empty),
diagnostics (``rod_film``, ``main_film`` minimum film traces [m], ``cam_lambda`` film parameter
traces [-], ``oil_dp`` [Pa], ``coolant_flow_used`` [m³/s]) and ``residual_norm``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pandas as pd

from . import backend, parameters
from . import compiled as compiled_mod
from .acausal import Component, Flange, System, connect
from .channels import MODEL_INPUTS, check_si
from .components.auxiliaries import AUXILIARIES, auxiliary_component
from .components.bearings import bearing_component
from .components.coolant_pump import coolant_pump_component, mechanical_flow
from .components.fuel_pump import fuel_pump_component
from .components.oil_pump import oil_circuit_components
from .components.piston import piston_component
from .components.valvetrain import valvetrain_component
from .cycle import CycleGrid, cycles_per_second
from .engine import traces as engine_traces
from .engine.dynamics import main_bearing_loads
from .engine.factors import FACTOR_NAMES
from .engine.spec import EngineSpec
from .engine.traces import TRACE_NAMES
from .errors import DataError, SolverError, SpecError, check_count
from .split_point import SplitPoint, split_plan
from .zero_copy import ZeroCopy

#: Loss components in the order of the model's power vectors ([T18 Eqs. 2–3]): friction, pumps, auxiliaries.
COMPONENTS: tuple[str, ...] = ("piston", "bearings", "valvetrain", "coolant_pump", "oil_pump", "fuel_pump",
                               *AUXILIARIES)
FRICTION: tuple[str, ...] = COMPONENTS[:3]
#: Operating inputs in the order of the C API's point vector (the channels of `channels.CHANNELS`).
POINT_INPUTS: tuple[str, ...] = MODEL_INPUTS
#: Points per evaluated chunk: bounds the memory of long maps (traces ≈ 70 kB per point at 720 × 4 samples; with
#: the blow-by shooting's work arrays ≈ 1.3 MB per point of a chunk). Measured at 720 × 4 (512 points, compiled):
#: peak RSS 593 MB with 256, 440 MB with 128, 378 MB with 64; CPU per point 24.5, 21.4, 22.9 ms.
CHUNK_POINTS = 128
#: Largest accepted scaled residual of the implicit equations after the Newton solve.
RESIDUAL_TOL = 1e-8


@dataclass(frozen=True)
class ModelOptions:
    """Numerical options: grid size and how the implicit equations (Ocvirk [T18 Eq. 21], oil circuit) are solved.

    ``solver="fast_newton"`` (default): the equations declared elementwise (Ocvirk's:
    `bearings.OCVIRK_NEWTON_STEPS` steps) by their unrolled steps, the coupled rest (the oil circuit) by CasADi's
    code-generatable Newton rootfinder, at most ``newton_steps`` steps, derivatives by the implicit-function
    theorem (`acausal.System`; docs/design.md §4). ``"unrolled"``: exactly ``newton_steps`` Newton steps of the
    whole system written into the graph. Either way ``residual_norm`` is an output and `evaluate` refuses an
    answer above `RESIDUAL_TOL`.
    """

    n_samples: int = 720
    newton_steps: int = 10
    solver: str = "fast_newton"

    def __post_init__(self):
        if self.solver not in ("fast_newton", "unrolled"):
            raise SpecError(f"ModelOptions.solver = {self.solver!r}: must be 'fast_newton' or 'unrolled'")
        check_count(self.newton_steps, "ModelOptions.newton_steps", 1, SpecError)


def component_factors(k, speed) -> list:
    """The [T18 Eq. 65] factor of each component in `COMPONENTS` order from the factors ``k`` (a mapping by
    `FACTOR_NAMES`; floats, numpy or CasADi) at crank speed ``speed`` [rad/s]: k_pis = k1 + k2·n, k_bear,
    k_valv, k_cool, k_oil, k_f, and 1 for the auxiliaries (pre-calibrated from supplier data, as the
    pumps are in [T18 §5])."""
    return [k["k1_pis"] + k["k2_pis"] * speed, k["k_bear"], k["k_valv"], k["k_cool"], k["k_oil"], k["k_f"],
            *[1.0] * len(AUXILIARIES)]


def active_components(spec: EngineSpec) -> tuple[str, ...]:
    """The components that exist on this engine (no coolant pump with mode 'none', only the auxiliaries it
    has): the rows of breakdown tables and plots. The others are 0 W in every result."""
    absent = {"coolant_pump"} if spec.coolant_pump.mode == "none" else set()
    absent |= {name for name in AUXILIARIES if spec.auxiliaries.section(name).mode == "none"}
    return tuple(c for c in COMPONENTS if c not in absent)


class EngineLossModel:
    """The symbolic whole-engine model of one `EngineSpec` on one crank-angle grid (built once)."""

    def __init__(self, spec: EngineSpec, options: ModelOptions | None = None, free: tuple[str, ...] = (),
                 compiled: str | bool = "auto"):
        """``free``: TOML key paths of engine parameters that become the ``params`` input (SI values, in
        this order) of ``cycle_losses`` instead of constants; see `parameters.inventory`. ``compiled``:
        "auto" (default; off with ``MECHLOSS_COMPILED=0``), True or False — whether evaluation and the NLPs
        run ``cycle_losses`` as cached generated C (`compiled`, built on first use) or in CasADi's VM, and the
        blow-by labyrinth cycle of `complete_traces` as generated C or a numpy loop."""
        self._build(spec, options, free)
        idle = self._inactive()
        if idle:
            raise SpecError(f"free parameter(s) {idle}: {parameters.INACTIVE}")
        self.compiled = compiled
        compiled_mod.wanted(compiled)   # a bad value is refused here, not at first use

    def _build(self, spec: EngineSpec, options: ModelOptions | None, free, driven_coolant_pump: bool = False) -> None:
        self.spec = spec
        self.driven_coolant_pump = driven_coolant_pump and spec.coolant_pump.mode == "mechanical"
        self._variable_drive: EngineLossModel | None = None
        self.options = options or ModelOptions()
        self.grid = CycleGrid(self.options.n_samples, spec.geometry.strokes)
        self.free = tuple(parameters.select(spec, free))
        self.params_nominal = np.array(parameters.nominal_vector(list(self.free)))
        holder = Component("parameters")
        theta = holder.input("values", (max(len(self.free), 1), 1), unit="SI",
                             description="free engine parameters (SI), in EngineLossModel.free order")
        self._theta = theta
        self._symbolic = parameters.symbolic_spec(spec, list(self.free), theta) if self.free else spec
        self.system, self._links = _build_system(self._symbolic, self.grid, self.driven_coolant_pump)
        if self.free:
            self.system.components.append(holder)
        self.function = self._translate()

    def _inactive(self) -> list[str]:
        """Free keys with no structural path to the component powers (Jacobian sparsity)."""
        if not self.free:
            return []
        sp = self.function.sparsity_jac("params", "raw")
        col = sp.colind()
        return [p.key for i, p in enumerate(self.free) if col[i + 1] == col[i]]

    @property
    def symbolic_spec(self) -> tuple[ca.MX, EngineSpec]:
        """The ``params`` symbol (SI, `free` order) and the spec written in it, as the model was built (the spec
        itself when nothing is free)."""
        return self._theta, self._symbolic

    @property
    def parameters(self) -> pd.DataFrame:
        """Every leaf of the spec: key path, units, nominal (key unit and SI), SI bounds, whether it can be
        freed and why not (structural, trace-only, inactive in this engine, ...), whether it is free in this
        model, meaning and source."""
        return parameters.inventory_table(self.spec, [p.key for p in self.free], _inactive_keys(self.spec))

    @functools.cached_property
    def fast(self) -> ca.Function:
        """``cycle_losses`` as the numeric evaluations call it: compiled C (the value only; the NLPs differentiate
        ``function``) or, without a compiler or with ``compiled=False``, ``function`` itself (CasADi's VM). Same
        inputs and outputs."""
        return compiled_mod.fast_function(self.function, self.compiled)

    @property
    def n_cylinders(self) -> int:
        return self.spec.geometry.cylinders

    @property
    def takes_coolant_flow(self) -> bool:
        """Whether the ``coolant_flow`` input reaches the coolant pump: an electric pump, or a mechanical one on a
        variable drive (`with_variable_coolant_drive`); a mechanical pump on its own drive delivers k₂·n
        itself [T18 Eq. 50] and an air-cooled engine has no pump."""
        return self.spec.coolant_pump.mode == "electric" or self.driven_coolant_pump

    def with_variable_coolant_drive(self) -> EngineLossModel:
        """This model with its mechanical coolant pump on a variable drive: the pump takes its flow from the
        ``coolant_flow`` input ([T18 Eqs 48–49] at the chosen flow) instead of k₂·n — the optimiser's
        coolant-flow variable. Same free parameters (their vector is this model's); built once. Other pumps:
        the model itself."""
        if self.spec.coolant_pump.mode != "mechanical" or self.driven_coolant_pump:
            return self
        if self._variable_drive is None:
            driven = object.__new__(EngineLossModel)
            driven._build(self.spec, self.options, [p.key for p in self.free], driven_coolant_pump=True)
            driven.compiled = self.compiled
            self._variable_drive = driven
        return self._variable_drive

    # ------------------------------------------------------------------------------------ translation
    def _translate(self) -> ca.Function:
        opt = self.options
        if opt.solver == "fast_newton":
            raw = self.system.to_function("engine_system", solver="rootfinder", rootfinder_method="fast_newton",
                                          max_iter=opt.newton_steps, tol=1e-12)
        else:
            raw = self.system.to_function("engine_system", newton_steps=opt.newton_steps)
        n, z = self.grid.n_samples, self.n_cylinders
        point = {name: ca.MX.sym(name) for name in POINT_INPUTS}
        traces = {name: ca.MX.sym(name, n, z) for name in TRACE_NAMES}
        factors = ca.MX.sym("factors", len(FACTOR_NAMES))
        k = dict(zip(FACTOR_NAMES, ca.vertsplit(factors), strict=True))
        params = ca.MX.sym("params", len(self.free))
        fed = set(raw.name_in())
        args = {name: link(point, traces) for name, link in self._links.items() if name in fed}
        if self.free:
            args["parameters__values"] = params
        out = self._outside(raw.call(args, True, False), params)   # inlined: derivatives see one flat graph
        raw_power = ca.vertcat(*[out[f"{c}__power"] for c in COMPONENTS])
        power = ca.vertcat(*component_factors(k, point["speed"])) * raw_power
        n_fr = ca.sum1(power[:len(FRICTION)])
        n_a = ca.sum1(power[len(FRICTION):])
        geom = self._symbolic.geometry
        cycles_per_s = cycles_per_second(point["speed"], geom.strokes)
        fmep = power / (self._outside(geom.displacement, params) * cycles_per_s)
        fuel_power = point["fuel"] * self.spec.lower_heating_value
        outputs = {
            "raw": raw_power, "power": power, "N_fr": n_fr, "N_a": n_a, "N_total": n_fr + n_a,
            "fmep": fmep, "fuel_share": ca.if_else(fuel_power > 0, power / fuel_power, 0.0),
            "rod_film": out["bearings__rod_film"], "main_film": out["bearings__main_film"],
            "cam_lambda": out["valvetrain__film_parameter"],
            "oil_dp": out["oil_pump__dp"], "coolant_flow_used": out["coolant_pump__flow_used"],
            "residual_norm": out["residual_norm"],
        }
        inputs = [*point.values(), *traces.values(), factors, *([params] if self.free else [])]
        names = [*point, *traces, "factors", *(["params"] if self.free else [])]
        return ca.Function("cycle_losses", inputs, list(outputs.values()), names, list(outputs))

    def _outside(self, expr, params: ca.MX):
        """An expression built from the symbolic spec, in terms of the ``params`` input (dict or MX)."""
        if not self.free:
            return expr
        if isinstance(expr, dict):
            return dict(zip(expr, ca.substitute(list(map(ca.MX, expr.values())), [self._theta], [params]),
                            strict=True))
        return ca.substitute(ca.MX(expr), self._theta, params)

    # ------------------------------------------------------------------------------------ evaluation
    def traces(self, points: pd.DataFrame) -> dict[str, np.ndarray]:
        """Synthetic cylinder pressure traces p_cyl (points, n, z) [Pa] for an SI points table."""
        return engine_traces.synthetic_traces(self.spec, self.grid, points)

    def evaluate(self, points: pd.DataFrame, traces: dict[str, np.ndarray] | None = None,
                 factors=None, params=None, threads: int = 2, chunk_size: int = CHUNK_POINTS,
                 progress: Callable[[str], None] | None = None) -> pd.DataFrame:
        """Evaluate SI operating points (from `points.points_from_frame`) → one row per point (SI, W).

        ``traces``: dict with ``p_cyl`` (points, n, z) [Pa] and optionally ``p_v2``, ``p_v3``; synthetic
        traces when None. ``factors``: 7 values of [T18 Eq. 65] (default: the spec's calibration), or one
        row of 7 per point. ``params``: SI values of the free parameters (`free` order; default: the spec's),
        or one row per point. ``threads``: threads of the map over points (1: serial, e.g. inside a worker);
        one point with ``threads`` ≥ 2 runs as the two halves of `split` (a process-wide worker thread; three
        more libraries built on first use). Long maps are evaluated ``chunk_size`` points at a time (traces
        made per chunk, memory bounded by the chunk; a one-point last chunk on one thread, so it builds no
        split); ``progress`` gets one line per chunk. The inputs are checked against the channel vocabulary
        (`channels.CHANNELS`: physical range; fuel = 0 is a motored point) and by `input_row`.
        """
        check_si(points, POINT_INPUTS, "model input")
        m = len(points)
        if m <= chunk_size:
            return self._evaluate_chunk(points, traces, factors, params, threads)
        parts = []
        for start in range(0, m, chunk_size):
            rows = slice(start, min(start + chunk_size, m))
            parts.append(self._evaluate_chunk(points.iloc[rows], _rows_of(traces, rows, m),
                                              _rows_of(factors, rows, m), _rows_of(params, rows, m),
                                              threads if rows.stop - start > 1 else 1))
            if progress is not None:
                progress(f"evaluated {rows.stop}/{m} points")
        return pd.concat(parts, ignore_index=True)

    def _evaluate_chunk(self, points: pd.DataFrame, traces, factors, params, threads: int) -> pd.DataFrame:
        points = points.reset_index(drop=True)
        args, traces = self.arguments(points, traces, factors, params)
        self._check_piston_factor(points, args)
        out = self.numeric(len(points), threads)(**args)
        residual = np.asarray(out["residual_norm"]).ravel()
        if np.any(~(residual <= RESIDUAL_TOL)):
            worst = int(np.nanargmax(np.where(np.isfinite(residual), residual, np.inf)))
            raise SolverError(f"implicit equations not converged at point {points['point_id'].iloc[worst]}: "
                              f"scaled residual {residual[worst]:.3g} > {RESIDUAL_TOL:g}",
                              status="newton_not_converged")
        table = self._table(points, out)
        table["p_max"] = traces["p_cyl"].max(axis=(1, 2))
        if "blowby" in traces:
            table["blowby"] = traces["blowby"]
        return table

    def _check_piston_factor(self, points: pd.DataFrame, args: dict) -> None:
        """Refuse a point where k_pis = k1 + k2·n ≤ 0 ([T18 Eq. 65]): a speed the linear piston factor was not
        fitted for would give a negative piston friction."""
        factors, speed = np.asarray(args["factors"], float), np.asarray(args["speed"], float).ravel()
        k_pis = factors[0] + factors[1] * speed
        bad = np.flatnonzero(~(k_pis > 0.0))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"point {points['point_id'].iloc[i]}: piston factor k_pis = k1_pis + k2_pis·n = "
                            f"{k_pis[i]:.4g} <= 0 at {speed[i] * 30 / math.pi:.0f} rpm (calibration: "
                            f"{self.spec.calibration.source}); the constants do not hold at this speed: "
                            f"re-calibrate over it or give other factors")

    def arguments(self, points: pd.DataFrame, traces: dict | None = None, factors=None, params=None,
                  **settings) -> tuple[dict, dict[str, np.ndarray]]:
        """Named inputs of `mapped` for the m rows of ``points`` (SI table of `points.points_from_frame`),
        and the completed traces (`complete_traces`).

        Each operating input is a 1 × m row: from ``settings`` when given there (numeric or CasADi, e.g. an
        optimiser's decision variables), else from ``points`` (`input_row`). Traces (points, n, z) [Pa] go
        side by side as n × (m·z). ``factors``: 7
        values of [T18 Eq. 65], ``params``: the free parameters (SI, `free` order), each numeric or CasADi
        (default: the spec's), repeated to one column per point — or, numeric, one row per point.
        """
        traces = self.complete_traces(points, traces)
        m = len(points)
        args = {}
        for name in POINT_INPUTS:
            args[name] = settings[name] if name in settings else self.input_row(points, name)[None, :]
        for name in TRACE_NAMES:
            args[name] = np.concatenate(list(traces[name]), axis=1)
        factors = self.spec.calibration.vector() if factors is None else factors
        args["factors"] = ca.repmat(factors, 1, m) if backend.is_symbolic(factors) else \
            _per_point(factors, m, len(FACTOR_NAMES), f"factors ({', '.join(FACTOR_NAMES)})")
        if self.free:
            params = self.params_nominal if params is None else params
            args["params"] = ca.repmat(params, 1, m) if backend.is_symbolic(params) else \
                _per_point(params, m, len(self.free), f"params ({', '.join(p.key for p in self.free)}; SI)")
        return args, traces

    def input_row(self, points: pd.DataFrame, name: str) -> np.ndarray:
        """Operating input ``name`` per point [SI] as the model takes it from an SI points table.

        An input the engine does not have (`EngineSpec.absent_inputs`: no coolant, no rail) is not read and is 0
        (unused, as the C API documents it); the coolant flow of a mechanical pump on its own drive is not read
        either: it is the pump's delivery (`coolant_pump.mechanical_flow`, [T18 Eq. 50]; the pump derives it
        from the speed itself). Every other input must be a finite number in ``points``.
        """
        if name in self.spec.absent_inputs():
            return np.zeros(len(points))
        if name == "coolant_flow" and not self.takes_coolant_flow:
            return self.own_coolant_flow(points)
        values = points[name].to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(f"model input {name!r} of point {points['point_id'].iloc[int(bad[0])]!r}: "
                            f"{values[bad[0]]} is not a finite number")
        return values

    def own_coolant_flow(self, points: pd.DataFrame) -> np.ndarray:
        """The coolant pump's own delivery per point [m³/s]: k₂·n [T18 Eq. 50] (`coolant_pump.mechanical_flow`);
        0 without a coolant pump."""
        if self.spec.coolant_pump.mode == "none":
            return np.zeros(len(points))
        return mechanical_flow(points["speed"].to_numpy(float), self.spec.coolant_pump.k2)

    def coolant_flow(self, points: pd.DataFrame) -> np.ndarray:
        """Coolant flow per point [m³/s] through the pump: the points' own where given, else the pump's own
        delivery (`own_coolant_flow`)."""
        given = points["coolant_flow"].to_numpy(float)
        return np.where(np.isnan(given), self.own_coolant_flow(points), given)

    @functools.lru_cache(maxsize=4)  # noqa: B019 - one model object lives as long as its maps
    def mapped(self, m: int, threads: int = 2, symbolic: bool = False) -> ca.Function:
        """``cycle_losses`` mapped over ``m`` points (``threads`` threads; 1 = serial): `fast` for numeric
        calls, the symbolic ``function`` (differentiable: NLPs) with ``symbolic=True``."""
        f = self.function if symbolic else self.fast
        if m == 1:
            return f
        return f.map(m, "thread", threads) if threads > 1 else f.map(m)

    @functools.lru_cache(maxsize=4)  # noqa: B019 - one model object lives as long as its maps
    def numeric(self, m: int, threads: int = 2) -> ZeroCopy | SplitPoint:
        """`mapped` (the `fast` function over ``m`` points) called with numpy arrays by name, returning numpy
        arrays by name without CasADi's DM conversions (`zero_copy.ZeroCopy`; same numbers). One point on
        ``threads`` ≥ 2 with the compiled `fast`: the two halves of `split_point` on two threads (`split`)."""
        if m == 1 and threads > 1 and self.split is not None:
            return self.split
        return ZeroCopy(self.mapped(m, threads))

    @functools.cached_property
    def split(self) -> SplitPoint | None:
        """One point of the compiled `fast` as two concurrent halves and their combination
        (`split_point.SplitPoint`, the same numbers), built on first use: three more libraries, ≈ 6 s of gcc at
        720 × 4 samples, then cached on disk. None in CasADi's VM (``compiled=False`` or no compiler: one
        call there is not slower), when no split halves the work (`split_point.split_plan`) or when a half failed to
        build."""
        if self.fast is self.function:
            return None
        plan = split_plan(self.function)
        if plan is None:
            return None
        point = SplitPoint(self.function, plan, self.compiled)
        return point if point.compiled else None     # a half left in the VM: one compiled call is faster

    def complete_traces(self, points: pd.DataFrame, traces: dict | None) -> dict[str, np.ndarray]:
        """Check given traces (points, n, z) and fill what is missing (synthetic p_cyl, blow-by p_v2/p_v3)."""
        return engine_traces.complete_traces(self.spec, self.grid, points, traces, self.compiled)

    def _table(self, points: pd.DataFrame, out: dict) -> pd.DataFrame:
        """The points with one column per output (built at once: one frame, not a column insert each)."""
        m, n = len(points), self.grid.n_samples
        arrays = {k: np.asarray(v) for k, v in out.items()}
        columns: dict[str, np.ndarray] = {}
        for i, c in enumerate(COMPONENTS):
            columns |= {f"{c}_raw": arrays["raw"][i], c: arrays["power"][i], f"{c}_fmep": arrays["fmep"][i],
                        f"{c}_fuel_share": arrays["fuel_share"][i]}
        for name in ("N_fr", "N_a", "N_total", "oil_dp", "coolant_flow_used", "residual_norm"):
            columns[name] = arrays[name]
        for name in ("rod_film", "main_film", "cam_lambda"):
            columns[f"{name}_min"] = arrays[name].reshape(n, m, -1).min(axis=(0, 2))
        for name, values in columns.items():
            columns[name] = backend.finite(values.reshape(m), f"model output {name!r}")
        motoring = points["fuel"].to_numpy(float) == 0.0
        for c in COMPONENTS:       # undefined (empty) without fuel
            columns[f"{c}_fuel_share"] = pd.array(np.where(motoring, np.nan, columns[f"{c}_fuel_share"]),
                                                  dtype="Float64")
        given = points.reset_index(drop=True).drop(columns=[c for c in columns if c in points])  # outputs win
        return pd.concat([given, pd.DataFrame(columns)], axis=1)


@functools.cache
def _inactive_keys(spec: EngineSpec) -> tuple[str, ...]:
    """Freeable keys of ``spec`` that do not reach its losses (one symbolic build with all of them free)."""
    probe = object.__new__(EngineLossModel)
    probe._build(spec, ModelOptions(n_samples=180), [p.key for p in parameters.inventory(spec) if p.freeable])
    return tuple(probe._inactive())



def _rows_of(values, rows: slice, m: int):
    """The ``rows`` of per-point inputs: every entry of a traces dict (points first), an (m, k) factors or
    params array; None or one vector for all points as it is."""
    if isinstance(values, dict):
        return {k: np.asarray(v)[rows] for k, v in values.items()}
    if values is not None and not backend.is_symbolic(values) and np.ndim(values) == 2 and len(values) == m:
        return np.asarray(values)[rows]
    return values


def _per_point(values, m: int, n: int, name: str) -> np.ndarray:
    """One vector of ``n`` values for all ``m`` points, or one row per point → (n, m) finite floats."""
    arr = np.asarray(values, dtype=float)
    if arr.shape == (n,):
        arr = np.broadcast_to(arr[None, :], (m, n))
    if arr.shape != (m, n) or not np.all(np.isfinite(arr)):
        raise DataError(f"{name}: {arr.shape} values; expected {n} finite values, or {m} rows of {n} (one per point)")
    return np.ascontiguousarray(arr.T)

# ------------------------------------------------------------------------------------------ system
def _build_system(spec: EngineSpec, grid: CycleGrid, driven_coolant_pump: bool = False):
    """The engine as an acausal System, and how each system input is fed from the model's inputs
    (``driven_coolant_pump``: a mechanical coolant pump takes its flow from the ``coolant_flow`` input)."""
    n, z = grid.n_samples, spec.geometry.cylinders
    geom = spec.geometry
    oil = spec.lubricant.get_oil()

    mech = Component("mechanism")
    crank = mech.add_port(Flange("crank"))
    p_cyl = mech.input("p_cyl", (n, z), unit="Pa", nominal=1e6, description="absolute cylinder pressures")
    loads = main_bearing_loads(geom, spec.masses, grid.alpha, crank.speed, p_cyl)
    crank.power = ca.MX(0.0)   # the ideal mechanism loses nothing; every loss has its own component

    lube = Component("lubricant")
    T_oil = lube.input("T_oil", unit="K", nominal=373.15, description="oil temperature (shared medium)")
    mu = oil.viscosity(T_oil)
    lube.output("viscosity", mu, unit="Pa s", description="oil dynamic viscosity [Vogel]")

    cyl = loads.cylinders
    piston = piston_component(spec.piston, grid, geom.bore, spec.blowby.crankcase_pressure, mu,
                              cyl.kinematics.velocity, cyl.side_force, p_cyl)
    bearings = bearing_component(spec.bearings, grid, geom.bore, mu, cyl.crank_pin_load,
                                 cyl.kinematics.rod_angular_velocity, loads.main_load)
    valves = valvetrain_component(spec.valvetrain, grid, mu, oil.pressure_viscosity, p_cyl,
                                  geom.firing_angles)
    coolant = coolant_pump_component(spec.coolant_pump, name="coolant_pump", driven=driven_coolant_pump)
    fuel = fuel_pump_component(spec.fuel_pump, name="fuel_pump")
    oil_parts, oil_links = oil_circuit_components(spec.oil_pump, prefix="oil")
    auxiliaries = [auxiliary_component(spec.auxiliaries, name) for name in AUXILIARIES]
    components = [mech, lube, piston, bearings, valves, coolant, fuel, *oil_parts, *auxiliaries]
    flanges = [c.port(name) for c in components for name, p in c.ports.items() if isinstance(p, Flange)]
    system = System("engine", components, [connect(*flanges), *oil_links])
    links = {   # system input <- model input (the signals between components; parameters keep their defaults)
        "mechanism__crank__speed": lambda pt, tr: pt["speed"],
        "mechanism__p_cyl": lambda pt, tr: tr["p_cyl"],
        "lubricant__T_oil": lambda pt, tr: pt["T_oil"],
        "piston__p_v2": lambda pt, tr: tr["p_v2"],
        "piston__p_v3": lambda pt, tr: tr["p_v3"],
        "oil_gallery__viscosity": lambda pt, tr: oil.viscosity(pt["T_oil"]),
        "coolant_pump__flow": lambda pt, tr: pt["coolant_flow"],
        "fuel_pump__p_rail": lambda pt, tr: pt["p_rail"],
        "fuel_pump__fuel_mass_flow": lambda pt, tr: pt["fuel"],
    }
    return system, links
