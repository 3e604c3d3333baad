"""Journal bearings (connecting-rod big ends and crankshaft mains): friction after [T18 §4.2].

Quasi-steady short-bearing model: at every crank angle the journal sits at the Ocvirk equilibrium
eccentricity ε for the instantaneous load [T18 Eq. 21], with attitude angle φ [T18 Eq. 22]; the friction
force is the shear (Petroff) term plus the pressure couple [T18 Eqs. 18–19, v_o = 0] and the power is its
cycle average [T18 Eq. 23, read as (1/Θ)∮ F·|ω_rel|·D/2 dα, docs/errata.md #1].

Resolutions of the paper's ambiguities (docs/errata.md):

- item 2: Eq 20 is 4× Eq 18 with Eq 19 substituted. Default ``"eqs18_19"``; ``"eq20_literal"`` keeps the
  printed form.
- item 9: the radial clearance c follows Table 4 (0.0018·B rod, 0.0015·B main) by default, although this is
  3–5× a typical engine clearance (c/r ≈ 0.5–1.0 ‰, e.g. 13–26 µm on a 52.5 mm pin; Taylor 1997, Engine
  Tribology, ch. 4). Because the shear term is ∝ 1/c, this alone makes the printed rule predict 3–5× less
  bearing friction, consistent with the paper's calibrated k_bear = 3.9 (Table 7). The ratio is a
  parameter (``rod_clearance_ratio_1``/``main_clearance_ratio_1``) and absolute values override it.
  Table 4's e row (0.0005·B, 0.0004·B) is not used: e = ε·c is an output of Eq 21.
- item 10: ω in Eqs 18, 21 and 23 is the journal speed relative to the bearing: the crank speed ω for the
  mains; for the big end ω_rel = ω + dφ/dt (see `rod_bearing_speed`), or ω alone as an option.
- item 11: Eq 21's 0.62 is 16/π² − 1, used exactly (`OCVIRK_K`).

Eccentricity is solved in v = log(−log(1 − ε²)) (so ε = √(1 − exp(−eᵛ)) ∈ (0, 1) for every real v) by
Newton steps unrolled in the graph (exact derivatives, code-generatable, no rootfinder; docs/design.md §4).
Every function runs on numpy arrays (numpy in → numpy out) and CasADi SX/MX symbols.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from .. import backend
from ..acausal import Component, Flange
from ..cycle import CycleGrid
from ..errors import DataError, SpecError, check_count
from ..schema import Section, param

#: 16/π² − 1 of Ocvirk's load capacity, printed as 0.62 in [T18 Eq. 21] (docs/errata.md #11)
OCVIRK_K = 16.0 / math.pi**2 - 1.0
#: load-number regularisation: W is floored at W_MIN (zero load, ε ≈ 3e-13) and capped at W_MAX
#: (ε = 1 − 4e-7, h_min = 4e-7·c: far beyond metal contact), so ε, h_min and the friction stay finite
W_MIN = 1e-12
W_MAX = 1e12
#: Newton steps on [T18 Eq. 21] (`ocvirk_residual` from `ocvirk_start`) that reach machine precision for every W
#: in [W_MIN, W_MAX]: the largest residual is 9e-8 after 3 steps, 1e-14 after 4 (tests/test_bearings.py)
OCVIRK_NEWTON_STEPS = 4
FRICTION_LAWS = ("eqs18_19", "eq20_literal")
#: largest relative clearance c/r of a fluid-film journal bearing (beyond, not one)
MAX_CLEARANCE_RATIO = 0.02
#: largest L/D of Ocvirk's short-bearing theory [T18 Eq. 21] (≲ 1 in theory; 1.5 allowed)
MAX_LENGTH_RATIO = 1.5

Array = Any  # numpy array, float, or CasADi SX/MX


# ---------------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class JournalGeometry:
    """Resolved SI geometry of one bearing kind: diameter D, length L, radial clearance c [m]."""

    diameter: float
    length: float
    clearance: float

    def kwargs(self) -> dict[str, float]:
        """``diameter``, ``length``, ``clearance`` as keyword arguments of the functions below."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ResolvedBearings:
    """SI geometry of the rod and main bearings and their numbers (from `Bearings.resolved`)."""

    rod: JournalGeometry
    main: JournalGeometry
    n_rod: int
    n_main: int


_T4 = "Tormos et al. 2018, Table 4"
#: Table 4 ratios to the bore: (diameter, length) of the rod and main bearings [T18 Table 4]
_TABLE4 = {"rod": (0.7, 0.28), "main": (0.6, 0.24)}


@dataclass(frozen=True)
class Bearings(Section):
    """Journal-bearing geometry and options; absent dimensions follow the Table 4 rules (ratios to bore)."""

    table: ClassVar[str] = "bearings"

    rod_diameter: float | None = param(
        "rod_diameter_mm", None, gt=0, plausible=(15.0, 400.0),
        doc="crank-pin (big-end) diameter; default 0.7·bore", source=_T4)
    rod_length: float | None = param(
        "rod_length_mm", None, gt=0, plausible=(5.0, 250.0),
        doc="big-end bearing length; default 0.28·bore", source=_T4)
    rod_clearance: float | None = param(
        "rod_clearance_um", None, gt=0, plausible=(5.0, 500.0),
        doc="big-end radial clearance; default rod_clearance_ratio·bore",
        source=_T4)
    rod_clearance_ratio: float = param(
        "rod_clearance_ratio_1", 0.0018, gt=0, lt=0.01,
        plausible=(2e-4, 5e-3), option=True,
        doc="big-end radial clearance / bore (used when rod_clearance_um is absent)",
        source=_T4 + " (c row); 3-5x a typical clearance, docs/errata.md #9")
    main_diameter: float | None = param(
        "main_diameter_mm", None, gt=0, plausible=(20.0, 450.0),
        doc="main journal diameter; default 0.6·bore", source=_T4)
    main_length: float | None = param(
        "main_length_mm", None, gt=0, plausible=(5.0, 250.0), doc="main bearing length; default 0.24·bore", source=_T4)
    main_clearance: float | None = param(
        "main_clearance_um", None, gt=0, plausible=(5.0, 500.0),
        doc="main radial clearance; default main_clearance_ratio·bore",
        source=_T4)
    main_clearance_ratio: float = param(
        "main_clearance_ratio_1", 0.0015, gt=0, lt=0.01,
        plausible=(2e-4, 5e-3), option=True, doc="main radial clearance / bore (used when main_clearance_um is absent)",
        source=_T4 + " (c row); 3-5x a typical clearance, docs/errata.md #9")
    n_main_bearings: int | None = param(
        "n_main_bearings", None, ge=2, plausible=(2, 17),
        doc="number of main bearings; default crank throws + 1 (cylinders + 1 inline, z/2 + 1 for a V)",
        source="assumption: a main bearing between every crank throw (T18 Fig. 6)")
    friction_law: str = param(
        "friction_law", "eqs18_19", choices=FRICTION_LAWS,
        option=True, doc="'eqs18_19': Eq 18 with Eq 19 (Petroff at ε = 0); 'eq20_literal': Eq 20 as printed (4x shear)",
        source="docs/errata.md #2")
    include_rod_rotation: bool = param(
        "include_rod_rotation", True,
        option=True, doc="big-end relative speed ω + dφ/dt (true) or the crank speed ω (false)",
        source="docs/errata.md #10; kinematics of the crank-slider")
    eps_max: float = param(
        "eps_max_1", 0.95, gt=0, lt=1, option=True,
        doc="eccentricity ratio above which a bearing is flagged 'near metal "
        "contact'", source="assumption: h_min = 0.05·c, a few µm, is of the order of the combined roughness")

    def __post_init__(self):
        for kind in ("rod", "main"):
            d, c = getattr(self, f"{kind}_diameter"), getattr(self, f"{kind}_clearance")
            if d is not None and c is not None:
                _check_clearance(kind, c, d)
            length = getattr(self, f"{kind}_length")
            if d is not None and length is not None:
                _check_aspect(kind, length, d)

    def resolved(self, bore: float, cylinders: int = 4, throws: int | None = None) -> ResolvedBearings:
        """SI geometry for a bore [m], number of cylinders and of crank throws (default: one per cylinder);
        Table 4 rules fill absent values. With symbolic values (free parameters) the checks ran on the numeric
        spec and are skipped here."""
        numeric = not backend.is_symbolic(bore, *(getattr(self, f.name) for f in self.fields()))
        if numeric and not (isinstance(bore, float | int) and 0.0 < bore < 1.0):
            raise SpecError(f"bore = {bore!r} m: must be a number in (0, 1) m")
        if isinstance(cylinders, bool) or not isinstance(cylinders, int) or cylinders < 1:
            raise SpecError(f"cylinders = {cylinders!r}: must be a positive integer")
        geoms = {}
        for kind, (d_ratio, l_ratio) in _TABLE4.items():
            d = _default_if_none(getattr(self, f"{kind}_diameter"), d_ratio * bore)
            length = _default_if_none(getattr(self, f"{kind}_length"), l_ratio * bore)
            c = _default_if_none(getattr(self, f"{kind}_clearance"), getattr(self, f"{kind}_clearance_ratio") * bore)
            if numeric:
                try:
                    _check_clearance(kind, c, d)
                    _check_aspect(kind, length, d)
                except SpecError as exc:
                    raise SpecError(f"{exc}{self._derived_note(kind, bore)}") from None
            geoms[kind] = JournalGeometry(diameter=d, length=length, clearance=c)
        n_main = _default_if_none(self.n_main_bearings, (cylinders if throws is None else throws) + 1)
        return ResolvedBearings(rod=geoms["rod"], main=geoms["main"], n_rod=cylinders, n_main=n_main)


    def _derived_note(self, kind: str, bore: float) -> str:
        """Which dimensions of the ``kind`` bearing the Table 4 rules derived from the bore (for messages)."""
        d_ratio, l_ratio = _TABLE4[kind]
        rules = ((f"{kind}_diameter_mm", getattr(self, f"{kind}_diameter"), f"{d_ratio:g}·bore"),
                 (f"{kind}_length_mm", getattr(self, f"{kind}_length"), f"{l_ratio:g}·bore"),
                 (f"{kind}_clearance_um", getattr(self, f"{kind}_clearance"),
                  f"{kind}_clearance_ratio_1 {getattr(self, f'{kind}_clearance_ratio'):g}·bore"))
        notes = [f"{key} absent: {rule}" for key, value, rule in rules if value is None]
        return f" ({'; '.join(notes)}; geometry.bore_mm = {bore * 1e3:g})" if notes else ""


def _default_if_none(value, default):
    """``value`` unless it is None (an absent TOML key), else ``default``."""
    return default if value is None else value


def _check_clearance(kind: str, c: float, d: float) -> None:
    """Relative clearance c/r must lie in (0, `MAX_CLEARANCE_RATIO`): beyond, not a fluid-film bearing."""
    if not 0.0 < c / (0.5 * d) < MAX_CLEARANCE_RATIO:
        raise SpecError(f"bearings.{kind}_clearance_um = {c * 1e6:g} with {kind}_diameter_mm = {d * 1e3:g}: "
                        f"relative clearance c/r = {c / (0.5 * d):.3g} must lie in (0, {MAX_CLEARANCE_RATIO:g})")


def _check_aspect(kind: str, length: float, d: float) -> None:
    """Ocvirk's short-bearing theory [T18 Eq. 21] needs L/D ≲ 1; allow up to `MAX_LENGTH_RATIO`."""
    if not 0.0 < length / d <= MAX_LENGTH_RATIO:
        raise SpecError(f"bearings.{kind}_length_mm = {length * 1e3:g} with {kind}_diameter_mm = {d * 1e3:g}:"
                        f" L/D = {length / d:.3g} must lie in (0, {MAX_LENGTH_RATIO:g}] (short-bearing theory)")


# ---------------------------------------------------------------------------------------------------
# Option checks (numeric inputs: `backend.check_input`; symbols pass through)
# ---------------------------------------------------------------------------------------------------

def _check_law(law: str) -> None:
    if law not in FRICTION_LAWS:
        raise SpecError(f"friction law = {law!r}: must be one of {list(FRICTION_LAWS)}")


# ---------------------------------------------------------------------------------------------------
# Ocvirk short bearing: load number and eccentricity
# ---------------------------------------------------------------------------------------------------

def load_number(load: Array, mu: Array, omega: Array, diameter: Array, length: Array,
                clearance: Array) -> Array:
    """Ocvirk load number W = (2F/L)/(ωμD)·(2c/D)²·(D/L)² = 8 F c²/(μ ω D L³) [-], LHS of [T18 Eq. 21].

    load F [N] (magnitude, ≥ 0), mu [Pa·s], omega = journal speed relative to the bearing [rad/s],
    diameter D, length L, radial clearance c [m]. With U = ωD/2, W/4 = F c²/(μ U L³) is the short-bearing
    load in the form of Hamrock et al. 2004 (Fundamentals of Fluid Film Lubrication, Eq. 13.31 family).
    """
    backend.check_input(load, "load (bearing load magnitude) [N]", rule="nonnegative")
    backend.check_input(mu, "mu (oil viscosity) [Pa s]")
    backend.check_input(omega, "omega (journal speed relative to bearing) [rad/s]")
    backend.check_input(diameter, "diameter [m]")
    backend.check_input(length, "length [m]")
    backend.check_input(clearance, "clearance (radial) [m]")
    return 8.0 * load * clearance**2 / (mu * omega * diameter * length**3)


def ocvirk_rhs(eps: Array) -> Array:
    """Right side of [T18 Eq. 21]: π ε √(1 + (16/π² − 1) ε²) / (1 − ε²)², ε ∈ [0, 1)."""
    xp = backend.namespace(eps)
    return math.pi * eps * xp.sqrt(1.0 + OCVIRK_K * eps**2) / (1.0 - eps**2) ** 2


def eccentricity_from_v(v: Array) -> Array:
    """ε = √(1 − exp(−eᵛ)) ∈ (0, 1) for every real v (inverse of v = log(−log(1 − ε²)))."""
    xp = backend.namespace(v)
    return xp.sqrt(-xp.expm1(-xp.exp(v)))


def _log_rhs(v: Array) -> tuple[Array, Array]:
    """log of [T18 Eq. 21]'s right side as a function of v, and its derivative d/dv (exact).

    With u = eᵛ, ε² = 1 − e^(−u): log RHS = log π + ½ log ε² + ½ log(1 + K ε²) + 2u.
    """
    xp = backend.namespace(v)
    u = xp.exp(v)
    e2 = -xp.expm1(-u)                     # ε², exact for small u
    de2 = xp.exp(-u)                    # dε²/du
    value = math.log(math.pi) + 0.5 * xp.log(e2) + 0.5 * xp.log1p(OCVIRK_K * e2) + 2.0 * u
    slope = u * (0.5 * de2 / e2 + 0.5 * OCVIRK_K * de2 / (1.0 + OCVIRK_K * e2) + 2.0)
    return value, slope


def _regularised(W: Array) -> Array:
    """W floored smoothly at W_MIN (zero load) and capped at W_MAX (see the constants)."""
    xp = backend.namespace(W)
    return xp.fmin(xp.sqrt(W**2 + W_MIN**2), W_MAX)


def ocvirk_residual(v: Array, W: Array) -> Array:
    """Residual of [T18 Eq. 21] in log space: log RHS(ε(v)) − log W (W regularised, see `W_MIN`).

    Order one for any W, and zero at the equilibrium; usable as an implicit equation in v.
    """
    xp = backend.namespace(v, W)
    return _log_rhs(v)[0] - xp.log(_regularised(W))


def ocvirk_start(W: Array) -> Array:
    """Explicit start v₀ = log u₀, u₀ = ¼·log(1 + 4W²/π²), for u = eᵛ = −log(1 − ε²).

    Exact in both limits' slopes: W → 0 gives u₀ → W²/π² (Eq 21: W ≈ πε, u ≈ ε²); W → ∞ gives
    u₀ = ½ log W + ½ log(2/π) against the exact ½ log W − log 2 (Eq 21: W → 4 e^(2u)), an offset that
    vanishes in v = log u. Four Newton steps then reach machine precision (docs/design.md §4).
    """
    xp = backend.namespace(W)
    Wr = _regularised(W)
    return xp.log(0.25 * xp.log1p(4.0 * Wr**2 / math.pi**2))


def solve_ocvirk_v(W: Array, newton_steps: int = OCVIRK_NEWTON_STEPS) -> Array:
    """v = log(−log(1 − ε²)) solving [T18 Eq. 21] for load number W by unrolled Newton steps, elementwise."""
    check_count(newton_steps, "newton_steps", 0, SpecError)
    backend.check_input(W, "W (load number)", rule="nonnegative")
    xp = backend.namespace(W)
    log_W = xp.log(_regularised(W))
    v = ocvirk_start(W)
    for _ in range(newton_steps):  # Newton steps (a handful), not a loop over crank angles
        value, slope = _log_rhs(v)
        v = v - (value - log_W) / slope
    return v


def solve_eccentricity(W: Array, newton_steps: int = OCVIRK_NEWTON_STEPS) -> Array:
    """Ocvirk equilibrium eccentricity ratio ε(W) ∈ (0, 1) [T18 Eq. 21]; see `solve_ocvirk_v`."""
    return eccentricity_from_v(solve_ocvirk_v(W, newton_steps))


def attitude_angle(eps: Array) -> Array:
    """Attitude angle φ = atan(π√(1 − ε²)/(4ε)) [rad] between load and line of centres [T18 Eq. 22].

    Written as atan2(π√(1 − ε²), 4ε): π/2 at ε = 0, → 0 as ε → 1.
    """
    xp = backend.namespace(eps)
    return xp.atan2(math.pi * xp.sqrt(1.0 - eps**2), 4.0 * eps)


def minimum_film_thickness(eps: Array, clearance: Array) -> Array:
    """Minimum oil-film thickness h_min = c(1 − ε) [m] (h₀ of [T18 §4.2], Fig. 5)."""
    return clearance * (1.0 - eps)


# ---------------------------------------------------------------------------------------------------
# Friction force and power
# ---------------------------------------------------------------------------------------------------

def film_integral_j(eps: Array) -> Array:
    """Taylor's film integral J₁⁰⁰ = ∫₀^{2π} dθ/(1 + ε cos θ) = 2π/√(1 − ε²) [-] [T18 Eq. 19]."""
    xp = backend.namespace(eps)
    return 2.0 * math.pi / xp.sqrt(1.0 - eps**2)


def bearing_friction_force(mu: Array, omega: Array, diameter: Array, length: Array, clearance: Array,
                           eps: Array, load: Array, law: str = "eqs18_19") -> Array:
    """Friction force at the journal surface F_fr [N] [T18 Eqs. 18–19] with v_o = 0 (quasi-steady).

    ``"eqs18_19"``: F_fr = μD²ωL·J/(4c) + (cεF/D)·sin φ with J = 2π/√(1 − ε²) (Petroff at ε = 0);
    ``"eq20_literal"``: shear term 2πμD²ωL/(c√(1 − ε²)) as printed in [T18 Eq. 20] (4×, docs/errata.md #2).
    ε sin φ = πε√(1 − ε²)/√(π²(1 − ε²) + 16ε²) from [T18 Eq. 22], finite at ε = 0.
    mu [Pa·s], omega relative speed [rad/s], D, L, c [m], eps [-], load F [N].
    """
    _check_law(law)
    for name, value in (("mu (oil viscosity) [Pa s]", mu), ("omega [rad/s]", omega),
                        ("diameter [m]", diameter), ("length [m]", length), ("clearance [m]", clearance)):
        backend.check_input(value, name)
    backend.check_input(load, "load [N]", rule="nonnegative")
    xp = backend.namespace(mu, omega, diameter, length, clearance, eps, load)
    factor = 0.25 if law == "eqs18_19" else 1.0      # J/4 → J·1 gives Eq 20's 2π/√(1−ε²)
    shear = factor * mu * diameter**2 * omega * length * film_integral_j(eps) / clearance
    s = xp.sqrt(1.0 - eps**2)
    eps_sin_phi = math.pi * eps * s / xp.sqrt(math.pi**2 * s**2 + 16.0 * eps**2)
    return shear + clearance * load * eps_sin_phi / diameter


def friction_power(friction_force: Array, omega: Array, diameter: Array) -> Array:
    """Instantaneous friction power F_fr·|ω_rel|·D/2 [W] ≥ 0 (integrand of [T18 Eq. 23], docs/errata.md #1)."""
    xp = backend.namespace(friction_force, omega, diameter)
    return friction_force * xp.fabs(omega) * diameter / 2.0


def rod_bearing_speed(omega: Array, rod_angular_velocity: Array, include_rod_rotation: bool = True) -> Array:
    """Big-end journal speed relative to the rod eye, ω_rel = ω + dφ/dt [rad/s] (docs/errata.md #10).

    Convention of `engine.kinematics`: the crank turns at +ω (from +y toward −x), the rod angle φ is
    measured from the cylinder axis with sin φ = (e + r sin θ_a)/l, which turns the rod the other way
    (absolute rate −dφ/dt). Hence ω_rel = ω − (−dφ/dt) = ω(1 + λ cos θ_a/cos φ) for e = 0, between
    ω(1 − λ) and ω(1 + λ) (λ = r/l), always > 0. ``include_rod_rotation=False`` returns ω, shaped like
    the trace.
    """
    return omega + rod_angular_velocity if include_rod_rotation else omega + 0.0 * rod_angular_velocity


# ---------------------------------------------------------------------------------------------------
# Traces and cycle power
# ---------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BearingTraces:
    """Per-angle diagnostics of one set of bearings, each (n,) or (n, k) like the load."""

    load_number: Array       #: W of [T18 Eq. 21] [-]
    eps: Array               #: eccentricity ratio ε [-]
    min_film: Array          #: h_min = c(1 − ε) [m]
    attitude: Array          #: φ [rad], [T18 Eq. 22]
    friction_force: Array    #: F_fr [N], [T18 Eqs. 18–19]
    friction_power: Array    #: F_fr·ω_rel·D/2 [W]


@dataclass(frozen=True)
class BearingPower:
    """Cycle-averaged friction power of k bearings and its diagnostics."""

    per_bearing: Array       #: (k,) numpy / (1, k) CasADi [W]
    total: Array             #: sum over the bearings [W], [T18 Eq. 23]
    peak_eps: Array          #: largest ε over the cycle per bearing [-]
    min_film: Array          #: smallest h_min over the cycle per bearing [m]
    near_contact: Array      #: peak ε > eps_max: bool (k,) numpy / 0-1 (1, k) CasADi
    traces: BearingTraces


def bearing_traces(load: Array, mu: Array, omega: Array, diameter: Array, length: Array, clearance: Array,
                   law: str = "eqs18_19", newton_steps: int = OCVIRK_NEWTON_STEPS) -> BearingTraces:
    """Per-angle ε, h_min, φ, friction force and power of bearings under ``load`` (n,) or (n, k) [N].

    ``load``: load magnitude, e.g. ``crank_pin_load`` / ``main_load`` of `engine.dynamics` (mains shared
    per [T18] Fig. 6 there).
    mu [Pa·s] and omega [rad/s] are scalars or traces like the load; omega is the journal speed relative
    to the bearing (`rod_bearing_speed` for big ends) and enters Eqs 18, 21 and 23 alike. D, L, c [m].
    ε by `newton_steps` unrolled Newton steps on [T18 Eq. 21]; the rest by `traces_at_eccentricity`.
    """
    load, mu, omega = backend.align_traces(load=load, mu=mu, omega=omega)
    W = load_number(load, mu, omega, diameter, length, clearance)
    eps = solve_eccentricity(W, newton_steps)
    return traces_at_eccentricity(eps, W, load, mu, omega, diameter, length, clearance, law)


def traces_at_eccentricity(eps: Array, W: Array, load: Array, mu: Array, omega: Array, diameter: Array,
                           length: Array, clearance: Array, law: str = "eqs18_19") -> BearingTraces:
    """`BearingTraces` at a given eccentricity trace ε (solved by `solve_eccentricity` or as an implicit
    equation) and load number W [T18 Eqs. 18–22]; other inputs as `bearing_traces`."""
    force = bearing_friction_force(mu, omega, diameter, length, clearance, eps, load, law)
    return BearingTraces(load_number=W, eps=eps, min_film=minimum_film_thickness(eps, clearance),
                         attitude=attitude_angle(eps), friction_force=force,
                         friction_power=friction_power(force, omega, diameter))


def _column_extrema(x) -> tuple[Array, Array]:
    """(max, min) over the cycle per column."""
    if backend.is_symbolic(x):
        cols = range(x.shape[1])          # loop over bearings, not crank angles
        return (ca.horzcat(*[ca.mmax(x[:, j]) for j in cols]), ca.horzcat(*[ca.mmin(x[:, j]) for j in cols]))
    return np.max(x, axis=0), np.min(x, axis=0)


def bearing_power(load: Array, mu: Array, omega: Array, diameter: Array, length: Array, clearance: Array,
                  grid: CycleGrid, law: str = "eqs18_19", eps_max: float = 0.95,
                  newton_steps: int = OCVIRK_NEWTON_STEPS) -> BearingPower:
    """Cycle-averaged friction power (1/Θ)∮ F_fr·ω_rel·D/2 dα [W] per bearing and in total [T18 Eq. 23].

    Inputs as in `bearing_traces`; traces must have ``grid.n_samples`` rows. Heavy loads at low viscosity
    push ε → 1: the results stay finite (see `W_MAX`) and ``near_contact`` flags peak ε > ``eps_max``.
    """
    if not 0.0 < eps_max < 1.0:
        raise SpecError(f"eps_max = {eps_max!r}: must lie in (0, 1)")
    return cycle_power(bearing_traces(load, mu, omega, diameter, length, clearance, law, newton_steps), grid,
                       eps_max)


def cycle_power(traces: BearingTraces, grid: CycleGrid, eps_max: float = 0.95) -> BearingPower:
    """Cycle average of `BearingTraces` (1/Θ)∮ F_fr·ω_rel·D/2 dα [W] per bearing and in total [T18 Eq. 23],
    with the peak ε, smallest h_min and the near-contact flag (peak ε > ``eps_max``) per bearing."""
    n_rows = backend.shape2(traces.friction_power)[0]
    if n_rows != grid.n_samples:
        raise DataError(f"bearing traces have {n_rows} rows, the cycle grid {grid.n_samples} samples")
    per_bearing = grid.mean(traces.friction_power)
    peak_eps, _ = _column_extrema(traces.eps)
    _, min_film = _column_extrema(traces.min_film)
    if backend.is_symbolic(per_bearing):
        return BearingPower(per_bearing=per_bearing, total=ca.sum2(per_bearing), peak_eps=peak_eps,
                            min_film=min_film, near_contact=ca.if_else(peak_eps > eps_max, 1, 0),
                            traces=traces)
    per_bearing = backend.finite(per_bearing, "bearing friction power")
    return BearingPower(per_bearing=per_bearing, total=float(np.sum(per_bearing)), peak_eps=peak_eps,
                        min_film=min_film, near_contact=np.asarray(peak_eps > eps_max), traces=traces)


# ---------------------------------------------------------------------------------------------------
# Acausal component
# ---------------------------------------------------------------------------------------------------

def bearing_component(section: Bearings, grid: CycleGrid, bore: float, mu: Array, crank_pin_load: Array,
                      rod_angular_velocity: Array, main_load: Array, name: str = "bearings") -> Component:
    """Rod and main bearings with Ocvirk's eccentricity as implicit equations [T18 Eqs. 18–23].

    Flange ``shaft`` (its speed is the crank speed ω); per kind (``rod``, ``main``) the unknown
    v = log(−log(1 − ε²)) per sample and bearing, the residual of [T18 Eq. 21] (`ocvirk_residual`; elementwise,
    declared solved by `OCVIRK_NEWTON_STEPS` Newton steps from `ocvirk_start`) and the
    output ``<kind>_film`` h_min traces [m]; output ``power`` [W] = N_fr,bear. mu [Pa·s]; loads (n, z) rod and
    (n, throws + 1) main [N] and the rod angular velocity (n, z) [rad/s] are symbols of the mechanism; bore [m].
    """
    geom = section.resolved(bore, backend.shape2(crank_pin_load)[1], backend.shape2(main_load)[1] - 1)
    c = Component(name)
    shaft = c.add_port(Flange("shaft"))
    omega = shaft.speed
    rod_speed = rod_bearing_speed(omega, rod_angular_velocity, section.include_rod_rotation)
    cases = {"rod": (crank_pin_load, rod_speed, geom.rod), "main": (main_load, omega, geom.main)}
    total = 0
    for kind, (load, speed, g) in cases.items():
        W = load_number(load, mu, speed, **g.kwargs())
        v = c.variable(f"{kind}_v", load.shape, nominal=1.0, start=ocvirk_start(W),
                       description="v = log(-log(1 - eps^2)) of Ocvirk's eccentricity")
        c.equation(ocvirk_residual(v, W), name=f"{kind}_ocvirk",                # [T18 Eq. 21]
                   newton_steps=OCVIRK_NEWTON_STEPS)
        traces = traces_at_eccentricity(eccentricity_from_v(v), W, load, mu, speed, **g.kwargs(),
                                        law=section.friction_law)
        total = total + cycle_power(traces, grid, section.eps_max).total
        c.output(f"{kind}_film", traces.min_film, unit="m", description=f"{kind} bearing minimum film thickness trace")
    shaft.power = total                                                         # [T18 Eq. 23]
    c.output("power", total, unit="W", description="bearing friction power N_fr,bear")
    return c
