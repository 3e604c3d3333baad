"""Checks of the engine spec that become NLP constraints when their parameters are free.

A loaded spec is validated on numbers; a design NLP that moves a free parameter (`EngineLossModel(spec,
free=...)`) must keep those checks true at every iterate. `spec_checks` returns every check whose quantity
depends on the model's free parameters, as a ratio q(θ) ≤ 1 (value / allowed maximum), written in terms
of the ``params`` input of ``cycle_losses``:

- bearings, rod and main: relative clearance c/r ≤ `MAX_CLEARANCE_RATIO` (beyond, not a fluid-film journal
  bearing) and L/D ≤ `MAX_LENGTH_RATIO` (Ocvirk's short-bearing theory [T18 Eq. 21]) — `components.bearings`;
- ring Stribeck curve: f_cr = B·S_cr^m < f₀, the mixed branch falls from the dry value to f_cr
  [T18 Eqs. 10–11] — `components.piston.StribeckConstants`.

The cam checks (flat-tappet convexity R_c > 0 and contact on the tappet face, roller undercut R′ > 0)
depend on the base radius, the lift laws and the follower dimensions, none of which is freeable (the lift
law and contact geometry are tabulated in numpy at load), so they stay load-time checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .components.bearings import MAX_CLEARANCE_RATIO, MAX_LENGTH_RATIO
from .model import EngineLossModel


@dataclass(frozen=True)
class SpecCheck:
    """One check as a ratio to its allowed maximum (≤ 1 is valid), a function of the free parameters."""

    name: str
    ratio: ca.Function       # params (SI, model.free order) -> value / maximum
    maximum: float
    source: str


def spec_checks(model: EngineLossModel) -> list[SpecCheck]:
    """The checks of ``model.spec`` that depend on ``model.free`` (empty when nothing free touches them)."""
    if not model.free:
        return []
    theta, sym = model.symbolic_spec
    bearings = sym.bearings.resolved(sym.geometry.bore, model.spec.geometry.cylinders)
    candidates = []
    for kind in ("rod", "main"):
        g = getattr(bearings, kind)
        candidates += [(f"{kind}_bearing_clearance_ratio", g.clearance / (0.5 * g.diameter), MAX_CLEARANCE_RATIO,
                        f"fluid-film journal bearing: relative clearance c/r below {MAX_CLEARANCE_RATIO:g} "
                        "(components.bearings)"),
                       (f"{kind}_bearing_length_ratio", g.length / g.diameter, MAX_LENGTH_RATIO,
                        f"short-bearing theory of Ocvirk [T18 Eq. 21]: L/D at most {MAX_LENGTH_RATIO:g} "
                        "(components.bearings)")]
    stribeck = sym.piston.stribeck
    candidates.append(("stribeck_f_cr_below_f0", stribeck.f_cr / stribeck.f0, 1.0,
                       "[T18 Eqs. 10-11]: the mixed branch falls from f0 to f_cr = B·S_cr^m"))
    checks = []
    for name, value, maximum, source in candidates:
        ratio = ca.MX(value) / maximum
        if not ca.depends_on(ratio, theta):
            continue
        at = ca.Function("at", [theta], [ratio, ca.gradient(ratio, theta)])
        value0, slope = (np.asarray(v, float).ravel() for v in at(model.params_nominal))
        elasticity = np.abs(slope * model.params_nominal) / abs(value0[0])
        if np.any(elasticity > 1e-9):     # L/D by the Table 4 rules is (a·bore)/(b·bore): the bore does not move it
            checks.append(SpecCheck(name, ca.Function(name, [theta], [ratio]), maximum, source))
    return checks
