"""Calibration of any parameter set: Eq-65 factors and physical engine parameters in one least-squares fit.

The free set mixes factors of [T18 Eq. 65] (``calibration.k_bear``, ``calibration.k2_pis_per_rpm``, ...)
and freeable engine parameters (``bearings.rod_clearance_ratio_1``, ``piston.top.tangential_force_N``, see
`EngineLossModel.parameters`). The data are any of the channels ``N_total`` (= N_fr + N_a) and the
component powers ``piston``, ``bearings``, ``valvetrain``, ``coolant_pump``, ``oil_pump``, ``fuel_pump``
[W], each with its 1-sigma, as a strip-down or motoring test gives them. Least squares with the same
statistics as `calibration` (scaled variables x = θ/|θ₀|, exact derivatives through ``cycle_losses`` by
AD, Gauss-Newton Hessian, bounds = the schema's plausible ranges), plus what total-loss data need. Solver: with
physical parameters free, scipy's trust-region reflective least squares on one sweep per iterate that gives the
residual and its exact Jacobian together (`_sweep`: the model inlined, so value and derivative share the Newton
solve; `CalibrationOptions.solver`); factors only, an Ipopt NLP on the component powers evaluated once. The
identifiability report:

- the singular values of the scaled Fisher matrix F = J_xᵀJ_x (J_x = ∂r/∂x): a small one is a
  direction of the parameters the data cannot see;
- collinearity of the columns of J_x (|cos| of the angle between ∂r/∂x_i and ∂r/∂x_j): 0.99 means the
  two parameters act on the data in nearly the same way and only a combination is determined;
- intervals are refused (NaN, with the reason) for every parameter that takes part (|v_i| > 0.1) in a
  direction whose singular value is below 1/√condition_limit of the largest.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pandas as pd

from . import parameters
from .calibration import DEFAULT_BOUNDS, CalibrationOptions, FitResult, _fit, _Problem
from .engine.factors import FACTOR_NAMES, CalibrationFactors
from .engine.spec import EngineSpec, spec_to_toml
from .errors import DataError, SpecError
from .model import COMPONENTS, RESIDUAL_TOL, EngineLossModel, ModelOptions, component_factors
from .units import to_si
from .zero_copy import ZeroCopy

#: Data channels a fit can use: the total loss and each component's power [W].
CHANNELS: tuple[str, ...] = ("N_total", *COMPONENTS)
_FACTOR_KEYS = {f"calibration.{f.metadata['key']}": f.name for f in CalibrationFactors.fields()
                if f.name in FACTOR_NAMES}
#: Collinearity of two parameters' effects on the data above which the pair is reported as confounded.
COLLINEARITY_LIMIT = 0.99


@dataclass(frozen=True)
class Observations:
    """Operating points (SI, `points.points_from_frame` layout), their traces (p_cyl [, p_v2, p_v3]
    (points, n, z) [Pa]) and measured channels ``{channel: (values [W], sigma [W])}``."""

    points: pd.DataFrame
    traces: Mapping[str, np.ndarray]
    channels: Mapping[str, tuple[np.ndarray, np.ndarray]]

    def __post_init__(self):
        m = len(self.points)
        unknown = sorted(set(self.channels) - set(CHANNELS))
        if unknown or not self.channels:
            raise DataError(f"observations: channels {unknown or '(none)'}; known channels: {list(CHANNELS)}")
        for name, (y, s) in self.channels.items():
            y, s = np.asarray(y, float), np.asarray(s, float)
            if y.shape != (m,) or s.shape != (m,):
                raise DataError(f"observations[{name!r}]: values {y.shape} and sigma {s.shape}; expected ({m},)")
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(s)) and np.all(s > 0)):
                raise DataError(f"observations[{name!r}]: values and sigma must be finite, sigma > 0")


@dataclass(frozen=True)
class ParameterFit:
    """A fit of free keys (TOML key paths): the least-squares `FitResult` (values in SI) plus the
    identifiability report."""

    keys: tuple[str, ...]
    si_per_key: np.ndarray               # SI value of one unit of each key as written in TOML
    fit: FitResult
    singular_values: np.ndarray          # of the scaled Fisher matrix J_xᵀJ_x, descending
    collinear: tuple[tuple[str, str, float], ...]
    most_collinear: tuple[str, str, float] | None
    refused: Mapping[str, str]           # key -> why its interval is not reported
    base: EngineSpec                     # the engine the fit started from
    physical: tuple[parameters.Parameter, ...] = ()   # the free keys that are engine parameters

    @functools.cached_property
    def spec(self) -> EngineSpec:
        """The engine with the fitted values, validated like a loaded file (built when first asked for)."""
        values = dict(zip(self.keys, self.fit.values, strict=True))
        fitted = self.base.with_calibration(self.base.calibration.replace(
            source=f"fitted with {list(self.keys)} by mechloss_casadi.identification",
            **{_FACTOR_KEYS[k]: float(v) for k, v in values.items() if k in _FACTOR_KEYS}))
        fitted = parameters.with_values(fitted, {p.attrs: float(values[p.key]) for p in self.physical})
        return parameters.edited_spec(fitted, {})

    def table(self) -> pd.DataFrame:
        """One row per key: value, standard error and 95 % interval in the key's TOML unit, or the reason."""
        rows = []
        for i, key in enumerate(self.keys):
            unit = self.si_per_key[i]
            shown = np.nan if key in self.refused else 1.0
            rows.append({"key": key, "value": self.fit.values[i] / unit,
                         "std_error": shown * self.fit.std_error[i] / unit,
                         "ci95_low": shown * self.fit.ci95[i, 0] / unit,
                         "ci95_high": shown * self.fit.ci95[i, 1] / unit,
                         "note": self.refused.get(key, "")})
        return pd.DataFrame(rows)

    def report(self) -> str:
        """Identifiability in words: singular values, confounded pairs, refused intervals."""
        s = self.singular_values
        lines = [f"scaled Fisher matrix singular values: {', '.join(f'{v:.3g}' for v in s)} "
                 f"(condition {s[0] / s[-1]:.3g})" if s[-1] > 0 else "scaled Fisher matrix is singular"]
        lines += [f"{a} and {b} are collinear: {c:.3f} (only a combination is determined)"
                  for a, b, c in self.collinear]
        if not self.collinear and len(self.keys) > 1:
            a, b, c = self.most_collinear
            lines.append(f"most collinear pair: {a} and {b}, {c:.3f} (limit {COLLINEARITY_LIMIT})")
        lines += [f"{k}: no interval ({why})" for k, why in self.refused.items()]
        return "\n".join(lines)

    def to_toml(self) -> str:
        """The fitted engine as TOML, with a header stating what was fitted and how well."""
        head = [f"# {k} = {v:.6g} fitted by mechloss_casadi.identification ({len(self.fit.residuals)} "
                f"observations, R2 = {self.fit.r_squared:.5f}){'; ' + self.refused[k] if k in self.refused else ''}"
                for k, v in zip(self.keys, self.table()["value"], strict=True)]
        return "\n".join(head) + "\n" + spec_to_toml(self.spec)


@dataclass(frozen=True)
class FreeSet:
    """A free set of keys (Eq-65 factors first, then physical parameters), with SI start values, search
    bounds and the SI size of one unit of each key as written in TOML."""

    keys: tuple[str, ...]
    factor_keys: tuple[str, ...]
    physical: tuple[parameters.Parameter, ...]
    factor_index: tuple[int, ...]     # position of each factor key in FACTOR_NAMES
    theta0: np.ndarray                # the spec's values [SI]
    lower: np.ndarray
    upper: np.ndarray
    si_per_key: np.ndarray

    @property
    def physical_keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.physical)

    def scale(self) -> np.ndarray:
        """Scale of each key for the scaled variables x = θ/scale: |θ₀|, or a tenth of the search range
        where θ₀ = 0."""
        return parameters.variable_scale(self.theta0, self.lower, self.upper)


def free_set(spec: EngineSpec, free: Sequence[str]) -> FreeSet:
    """The keys ``free`` (TOML key paths: ``calibration.<factor>`` or freeable parameters) of ``spec``,
    ordered factors first; clear errors for unknown, repeated or non-freeable keys."""
    keys = list(free)
    if len(set(keys)) != len(keys) or not keys:
        raise SpecError(f"free keys {keys}: give at least one, each once")
    factor_keys = tuple(k for k in keys if k in _FACTOR_KEYS)
    physical = tuple(parameters.select(spec, [k for k in keys if k not in _FACTOR_KEYS]))
    fidx = tuple(FACTOR_NAMES.index(_FACTOR_KEYS[k]) for k in factor_keys)
    base = np.asarray(spec.calibration.vector(), float)
    bounds = [DEFAULT_BOUNDS.get(_FACTOR_KEYS[k], (1e-3, 20.0)) for k in factor_keys]
    bounds += [p.search_bounds for p in physical]
    per_key = [float(to_si(1.0, "per_rpm")) if _FACTOR_KEYS[k] == "k2_pis" else 1.0 for k in factor_keys]
    per_key += [p.si_per_key_unit for p in physical]
    return FreeSet(keys=factor_keys + tuple(p.key for p in physical), factor_keys=factor_keys, physical=physical,
                   factor_index=fidx, theta0=np.array([base[i] for i in fidx] + [p.nominal for p in physical], float),
                   lower=np.array([b[0] for b in bounds], float), upper=np.array([b[1] for b in bounds], float),
                   si_per_key=np.array(per_key, float))


class ParameterProblem:
    """The least-squares problem of `fit_parameters` for one engine, free set, points, traces and channel names,
    built once (model, its flat value + Jacobian sweep mapped over the points, or the Ipopt NLP); `fit` solves it
    for new measured values and sigmas (y and σ are data, not part of what is built), e.g. a Monte Carlo over
    noise draws."""

    _count = itertools.count()

    def __init__(self, spec: EngineSpec, free: Sequence[str], points: pd.DataFrame,
                 traces: Mapping[str, np.ndarray], channels: Sequence[str], *, n_samples: int = 180,
                 options: CalibrationOptions | None = None):
        self.spec, self.points, self.traces = spec, points, traces
        self.channels = tuple(channels)
        self.options = options or CalibrationOptions()
        self.free_set = fs = free_set(spec, free)
        self.factor_keys, self.physical, self.keys = fs.factor_keys, fs.physical, fs.keys
        model = EngineLossModel(spec, ModelOptions(n_samples=n_samples), free=fs.physical_keys)
        m = len(points)
        base = np.asarray(spec.calibration.vector(), float)
        fidx = fs.factor_index
        physical, channels = self.physical, self.channels
        self._symbolic = "MX" if physical else "SX"
        if not physical:       # factors only: the powers are linear in them ([T18 Eq. 65]), evaluate once
            table = model.evaluate(points, dict(traces))
            raw = [ca.DM(table[f"{c}_raw"].to_numpy(float)) for c in COMPONENTS]
            speed = ca.DM(points["speed"].to_numpy(float))

            def linear(theta: ca.SX) -> ca.SX:
                k = dict(zip(FACTOR_NAMES, map(float, base), strict=True))
                k.update({_FACTOR_KEYS[key]: theta[j] for j, key in enumerate(self.factor_keys)})
                power = [f * r for f, r in zip(component_factors(k, speed), raw, strict=True)]
                return ca.vertcat(*[sum(power) if c == "N_total" else power[COMPONENTS.index(c)] for c in channels])

        args, _ = model.arguments(points, dict(traces))
        mapped = model.mapped(m, symbolic=True)

        def predict(theta: ca.MX) -> ca.MX:
            call = {n: ca.MX(ca.DM(v)) for n, v in args.items() if n not in ("factors", "params")}
            call["factors"] = ca.repmat(_factors(base, fidx, theta), 1, m)
            call["params"] = ca.repmat(theta[len(fidx):], 1, m)
            return ca.vec(_channels(mapped.call(call), channels).T)   # channel-major: all points of channel 1, ...

        self._predict = predict if physical else linear
        self._numeric = _sweep(model, fs, args, channels) if physical else None
        self.theta0, self.lower, self.upper, self.nominal = fs.theta0, fs.lower, fs.upper, fs.scale()
        self.ids = [f"{pid}:{c}" for c in channels for pid in points["point_id"]]
        self._key = f"parameter-problem-{next(self._count)}-{id(self)}".encode()

    def fit(self, channels: Mapping[str, tuple[np.ndarray, np.ndarray]],
            start: Mapping[str, float] | None = None) -> ParameterFit:
        """Fit to ``{channel: (values [W], sigma [W])}`` (the channels this problem was built for); ``start``
        in SI (default: the spec's values)."""
        if tuple(channels) != self.channels:
            raise DataError(f"channels {list(channels)}: this problem was built for {list(self.channels)}")
        Observations(self.points, self.traces, channels)          # validates shapes and sigmas
        theta0 = self.theta0
        if start:
            unknown = sorted(set(start) - set(self.keys))
            if unknown:
                raise SpecError(f"start values for {unknown}: not free; free keys: {list(self.keys)}")
            theta0 = np.array([start.get(k, v) for k, v in zip(self.keys, theta0, strict=True)])
        y = np.concatenate([np.asarray(channels[c][0], float) for c in self.channels])
        sigma = np.concatenate([np.asarray(channels[c][1], float) for c in self.channels])
        problem = _Problem(names=self.keys, model=self._predict, measured=y, sigma=sigma, nominal=self.nominal,
                           lower=self.lower, upper=self.upper, ids=self.ids, symbolic=self._symbolic, key=self._key,
                           numeric=self._numeric)
        fit = _fit(problem, self.options, theta0)
        return _report(self.spec, self.free_set, fit, problem, self.options)


def _factors(base: np.ndarray, index: Sequence[int], theta: ca.MX) -> ca.MX:
    """The factor vector of [T18 Eq. 65]: ``base`` with entries ``index`` taken from the first entries of theta."""
    k = ca.MX(ca.DM(base))
    for j, i in enumerate(index):
        k[i] = theta[j]
    return k


def _channels(out: Mapping[str, ca.MX], channels: Sequence[str]) -> ca.MX:
    """The rows of ``channels`` in model outputs ``out`` (N_total, component powers), one row per channel."""
    return ca.vertcat(*[out["N_total"] if c == "N_total" else out["power"][COMPONENTS.index(c), :] for c in channels])


def _sweep(model: EngineLossModel, fs: FreeSet, args: Mapping[str, np.ndarray], channels: Sequence[str]
           ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """θ [SI] → (ŷ, ∂ŷ/∂θ), channel-major as the residuals: per point one flat graph (``cycle_losses`` inlined, not
    called: the derivative of a call is a Function that evaluates the called graph and its Newton solve again),
    so value and forward Jacobian share every intermediate; mapped over the points on 2 threads. ŷ is NaN at a
    point whose implicit equations did not converge (``residual_norm`` > `model.RESIDUAL_TOL` or not finite)."""
    f, m, p, c = model.function, args["speed"].shape[1], len(fs.keys), len(channels)
    fixed = {n: v for n, v in args.items() if n not in ("factors", "params")}
    sym = {n: ca.MX.sym(n, *f.size_in(n)) for n in fixed}
    theta = ca.MX.sym("theta", p)
    k = len(fs.factor_keys)
    base = np.asarray(model.spec.calibration.vector(), float)
    out = f.call({**sym, "factors": _factors(base, fs.factor_index, theta), "params": theta[k:]}, True, False)
    y = _channels(out, channels)
    point = ca.Function("fit_sweep", [*sym.values(), theta], [y, ca.densify(ca.jacobian(y, theta)),
                                                              out["residual_norm"]],
                        [*sym, "theta"], ["y", "jac", "residual_norm"])
    run = ZeroCopy(point.map(m, "thread", 2) if m > 1 else point)

    def numeric(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = run(**fixed, theta=np.repeat(np.asarray(values, float)[:, None], m, axis=1))
        y_hat = np.where(res["residual_norm"] <= RESIDUAL_TOL, res["y"], np.nan)
        return y_hat.ravel(), res["jac"].reshape(c, m, p).reshape(c * m, p)

    return numeric


def fit_parameters(spec: EngineSpec, free: Sequence[str], data: Observations, *,
                   options: CalibrationOptions | None = None, n_samples: int = 180,
                   start: Mapping[str, float] | None = None) -> ParameterFit:
    """Fit the ``free`` keys to ``data`` (bounded least squares, exact derivatives); ``start`` in SI (default: the
    spec's values). The model is built on ``n_samples`` crank-angle samples (the traces' grid); to re-fit
    the same design to other values, build a `ParameterProblem` once."""
    problem = ParameterProblem(spec, free, data.points, data.traces, tuple(data.channels), n_samples=n_samples,
                               options=options)
    return problem.fit(data.channels, start=start)


def _report(spec, fs: FreeSet, fit: FitResult, problem: _Problem, options: CalibrationOptions) -> ParameterFit:
    keys = fs.keys
    j_x = fit.jacobian_x
    sv_j = np.linalg.svd(j_x, compute_uv=False)
    _, _, vt = np.linalg.svd(j_x, full_matrices=False)
    fisher_sv = sv_j**2
    norms = np.linalg.norm(j_x, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = (j_x.T @ j_x) / np.outer(norms, norms)
    pairs = sorted(((keys[i], keys[j], float(abs(cosine[i, j]))) for i in range(len(keys))
                    for j in range(i + 1, len(keys))), key=lambda t: -t[2])
    collinear = tuple(t for t in pairs if t[2] > COLLINEARITY_LIMIT)
    refused = {}
    limit = fisher_sv[0] / options.condition_limit
    for s, v in zip(fisher_sv, vt, strict=True):
        if s <= limit:
            for i in np.flatnonzero(np.abs(v) > 0.1):
                refused.setdefault(keys[i], f"not identifiable from these data: direction with Fisher singular "
                                            f"value {s:.3g} < {limit:.3g} (largest / {options.condition_limit:g})")
    for i, key in enumerate(keys):
        lo, hi = fit.ci95[i]
        if key in refused:
            continue
        if not np.isfinite(fit.std_error[i]):
            refused[key] = "no interval: the Fisher matrix cannot be inverted"
        elif lo < problem.lower[i] or hi > problem.upper[i]:
            refused[key] = (f"the linearised interval [{lo:.4g}, {hi:.4g}] (SI) leaves the allowed range "
                            f"[{problem.lower[i]:.4g}, {problem.upper[i]:.4g}]: the data do not support it")
    return ParameterFit(keys=keys, si_per_key=fs.si_per_key, fit=fit, singular_values=fisher_sv,
                        collinear=collinear, most_collinear=pairs[0] if pairs else None, refused=refused,
                        base=spec, physical=fs.physical)


# ------------------------------------------------------------------------------------------ bench data
#: which bench channels a fit uses: the total loss, the component channels, or every channel present
CHANNEL_SETS: tuple[str, ...] = ("all", "total", "components")


def bench_observations(bench, model: EngineLossModel, channels: str = "all") -> Observations:
    """`Observations` of a bench data set (`bench.load_bench`): ``N_total`` = N_i,net − N_e with its
    propagated 1-sigma, and every component channel the points table carries: ``N_<component>_<unit>``
    (power) or ``fmep_<component>_<unit>`` (FMEP), each with its 1-sigma column ``sigma_N_<component>_<unit>``
    / ``sigma_fmep_<component>_<unit>`` (docs/bench_data.md)."""
    from .calibration import model_points, model_traces

    if channels not in CHANNEL_SETS:
        raise DataError(f"channels = {channels!r}: must be one of {list(CHANNEL_SETS)}")
    table = bench.points
    geom = model.spec.geometry
    per_fmep = geom.displacement * bench.omega / (2.0 * np.pi) * 2.0 / geom.strokes   # W per Pa of FMEP
    found = {}
    for c in COMPONENTS:
        given = [(stem, scale) for stem, scale in ((f"N_{c}", 1.0), (f"fmep_{c}", per_fmep)) if stem in table]
        if len(given) > 1:
            raise DataError(f"bench points: component {c!r} given both as N_{c} and fmep_{c}; keep one")
        for stem, scale in given:
            if f"sigma_{stem}" not in table:
                raise DataError(f"bench points: channel {stem!r} needs its 1-sigma column 'sigma_{stem}_<unit>'")
            values, sigma = table[stem].to_numpy(float) * scale, table[f"sigma_{stem}"].to_numpy(float) * scale
            bad = ~(np.isfinite(values) & np.isfinite(sigma) & (sigma > 0))
            if bad.any():
                raise DataError(f"bench points: {stem} / sigma_{stem} missing, non-finite or sigma <= 0 at "
                                f"{list(np.asarray(bench.point_ids)[bad])}")
            found[c] = (values, sigma)
    chosen = {}
    if channels in ("all", "total"):
        chosen["N_total"] = (bench.experimental_loss_power(), bench.experimental_loss_sigma())
    if channels in ("all", "components"):
        if not found:
            raise DataError("bench points: no component channels (N_<component>_W or fmep_<component>_bar)")
        chosen.update(found)
    return Observations(model_points(bench, model), model_traces(bench, model), chosen)


# ------------------------------------------------------------------------------------------ profile likelihood
def _with_key(spec: EngineSpec, key: str, value: float) -> EngineSpec:
    """``spec`` with one free key (factor or physical parameter) set to an SI value."""
    if key in _FACTOR_KEYS:
        return spec.with_calibration(spec.calibration.replace(**{_FACTOR_KEYS[key]: float(value)}))
    return parameters.with_values(spec, {parameters.select(spec, [key])[0].attrs: float(value)})


def profile_interval(spec: EngineSpec, fit: ParameterFit, data: Observations, key: str | None = None, *,
                     level: float = 0.95, n_samples: int = 180, options: CalibrationOptions | None = None,
                     steps: int = 30) -> tuple[str, float, float]:
    """Profile-likelihood interval [SI] of ``key`` (default: the worst-determined key, largest relative
    standard error among those with an interval): the values θ_k at which the least-squares cost, minimised
    over the other keys, exceeds its minimum by s²·F(1, m − p; level) (Bates & Watts 1988 §6.1). Unlike the
    Fisher interval it follows the nonlinearity. Returns (key, low, high); bisection on each side."""
    from scipy import stats

    candidates = [k for k in fit.keys if k not in fit.refused]
    if key is None:
        if not candidates:
            raise DataError("profile_interval: no key has an interval to refine (all refused)")
        rel = {k: fit.fit.std_error[fit.keys.index(k)] / max(abs(fit.fit.values[fit.keys.index(k)]), 1e-300)
               for k in candidates}
        key = max(rel, key=rel.get)
    if key not in fit.keys:
        raise DataError(f"profile_interval: {key!r} was not fitted; fitted: {list(fit.keys)}")
    i = fit.keys.index(key)
    others = [k for k in fit.keys if k != key]
    best = float(fit.fit.values[i])
    start = {k: float(v) for k, v in zip(fit.keys, fit.fit.values, strict=True) if k != key}
    r = fit.fit.residuals["weighted_residual"].to_numpy()
    s_min = float(r @ r)
    limit = s_min + fit.fit.s2 * stats.f.ppf(level, 1, fit.fit.dof)

    single = None if others else EngineLossModel(spec, ModelOptions(n_samples=n_samples),
                                                 free=() if key in _FACTOR_KEYS else (key,))

    def cost(value: float) -> float:
        if single is not None:     # nothing else to minimise over: one evaluation of the model
            factors = np.asarray(spec.calibration.vector(), float)
            if key in _FACTOR_KEYS:
                factors[FACTOR_NAMES.index(_FACTOR_KEYS[key])] = value
            y = single.evaluate(data.points, dict(data.traces), factors=factors,
                                params=None if key in _FACTOR_KEYS else [value])
            return float(sum(np.sum(((y[c].to_numpy() - v) / s) ** 2) for c, (v, s) in data.channels.items()))
        sub = fit_parameters(_with_key(spec, key, value), others, data, options=options, n_samples=n_samples,
                             start=start)
        w = sub.fit.residuals["weighted_residual"].to_numpy()
        return float(w @ w)

    se = float(fit.fit.std_error[i]) if np.isfinite(fit.fit.std_error[i]) else 0.1 * abs(best)
    bounds = []
    for sign in (-1.0, 1.0):
        inner, outer = best, best + sign * 2.0 * se
        while cost(outer) <= limit:                  # widen until the cost crosses the limit
            inner, outer = outer, best + 2.0 * (outer - best)
            if abs(outer - best) > 1e3 * max(se, abs(best)):
                raise DataError(f"profile of {key}: the cost does not reach its limit on the "
                                f"{'low' if sign < 0 else 'high'} side (not identifiable on that side)")
        for _ in range(steps):
            mid = 0.5 * (inner + outer)
            inner, outer = (mid, outer) if cost(mid) <= limit else (inner, mid)
            if abs(outer - inner) <= 1e-4 * max(se, 1e-300):
                break
        bounds.append(0.5 * (inner + outer))
    return key, bounds[0], bounds[1]
