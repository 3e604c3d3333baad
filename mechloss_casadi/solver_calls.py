"""What the solver drivers share: a signal's exception inside a Python callback, the stats of an Ipopt solve, and
an answer kept for the last arguments.

A Python `casadi.Callback` runs inside CasADi's C++: an exception raised in its ``eval`` is printed as a
Python traceback and reaches Ipopt as a failed evaluation, which Ipopt steps around and goes on from. A
KeyboardInterrupt, or the CLI's exception for SIGTERM (a BaseException that is not an Exception), raised there
by the signal handler would be lost and the solve would finish as if nothing had happened. `guarded` keeps it
instead and answers NaN from then on, at which Ipopt stops; `raise_kept` raises it once the solver has returned.
`stats` is the solver's stats with an iteration count that is always the number of iterations made. `LastCall`
keeps a function's answer for its last numeric arguments: a solver asks for the residual and then the Jacobian,
or the rows and then their Jacobian, at the same point, and one sweep answers both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

_kept: list[BaseException] = []


def guarded(evaluate: Callable[[], list], outputs: Sequence[ca.Sparsity]) -> list:
    """``evaluate()`` (a callback's outputs), unless a signal's exception was kept: then, or when ``evaluate``
    raises one (kept), NaN of the sparsities ``outputs``. An ordinary Exception propagates as it is."""
    if not _kept:
        try:
            return evaluate()
        except Exception:
            raise
        except BaseException as exc:     # KeyboardInterrupt, SIGTERM's exception: keep, do not hand to CasADi
            _kept.append(exc)
    return [ca.DM(sp, math.nan) for sp in outputs]


def raise_kept() -> None:
    """Raise the signal's exception kept during the solve that just returned, if any (and forget it)."""
    if _kept:
        exc = _kept[0]
        _kept.clear()
        raise exc


def stats(solver: ca.Function) -> dict:
    """``solver.stats()`` of an Ipopt ``nlpsol``; ``iter_count`` 0 when Ipopt stopped before its first iteration
    (an invalid option, a missing linear solver: CasADi then leaves the count uninitialised, e.g. 545700672)."""
    st = dict(solver.stats())
    if "iterations" not in st:
        st["iter_count"] = 0
    return st


class LastCall:
    """``f(*arrays)``, computed once per distinct numeric arguments in a row: asked again with equal arguments
    (bit for bit), the kept answer; `forget` drops it."""

    def __init__(self, f: Callable):
        self.f, self._key, self._value = f, None, None

    def __call__(self, *arrays):
        key = tuple(np.asarray(a, float).tobytes() for a in arrays)
        if key != self._key:
            self._value, self._key = self.f(*arrays), key
        return self._value

    def forget(self) -> None:
        self._key = self._value = None
