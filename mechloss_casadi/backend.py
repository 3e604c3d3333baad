"""One math vocabulary for numpy arrays and CasADi symbols, so each formula is written once.

Physics functions call ``xp = backend.namespace(*inputs)`` and then ``xp.sqrt``, ``xp.exp``, ...; with
numpy inputs they run as vectorised numpy (fast, numpy in → numpy out), with CasADi inputs (SX/MX) they
build the symbolic graph. Shape convention: per-angle quantities are columns (n,) / (n, 1); per-cylinder
traces are (n, z). CasADi does not broadcast a column against a matrix — use `tile_columns`, or
`align_traces` to bring a model's traces to one shape. `check_input` guards numeric inputs (symbols pass).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np

from .errors import DataError, ModelError

_erf_ufunc = np.frompyfunc(math.erf, 1, 1)
_erfc_ufunc = np.frompyfunc(math.erfc, 1, 1)


def _erf_np(x) -> np.ndarray:
    """erf(x) elementwise on floats or arrays (numpy has no erf; math.erf is exact to 1 ulp)."""
    return np.asarray(_erf_ufunc(np.asarray(x, dtype=float)), dtype=float)


def _erfc_np(x) -> np.ndarray:
    """erfc(x) elementwise, without the cancellation of 1 − erf(x) for large x."""
    return np.asarray(_erfc_ufunc(np.asarray(x, dtype=float)), dtype=float)


def is_symbolic(*xs) -> bool:
    """True if any argument is a CasADi SX or MX expression."""
    return any(isinstance(x, ca.SX | ca.MX) for x in xs)


NP = SimpleNamespace(
    name="numpy",
    sqrt=np.sqrt, exp=np.exp, log=np.log, sin=np.sin, cos=np.cos, tan=np.tan, tanh=np.tanh,
    asin=np.arcsin, acos=np.arccos, atan=np.arctan, atan2=np.arctan2, fabs=np.abs,
    fmax=np.maximum, fmin=np.minimum, if_else=np.where, power=np.power, sign=np.sign,
    erf=_erf_np, erfc=_erfc_np, expm1=np.expm1, log1p=np.log1p,
    sum_rows=lambda x: np.sum(x, axis=0), sum_cols=lambda x: np.sum(x, axis=-1, keepdims=True),
    hstack=lambda xs: np.column_stack(xs), vstack=lambda xs: np.concatenate(xs, axis=0),
)

CA = SimpleNamespace(
    name="casadi",
    sqrt=ca.sqrt, exp=ca.exp, log=ca.log, sin=ca.sin, cos=ca.cos, tan=ca.tan, tanh=ca.tanh,
    asin=ca.asin, acos=ca.acos, atan=ca.atan, atan2=ca.atan2, fabs=ca.fabs,
    fmax=ca.fmax, fmin=ca.fmin, if_else=ca.if_else, power=ca.power, sign=ca.sign,
    erf=ca.erf, erfc=lambda x: 1.0 - ca.erf(x), expm1=ca.expm1, log1p=ca.log1p,
    sum_rows=ca.sum1, sum_cols=ca.sum2,
    hstack=lambda xs: ca.horzcat(*xs), vstack=lambda xs: ca.vertcat(*xs),
)


def namespace(*xs) -> SimpleNamespace:
    """`CA` if any input is a CasADi value (SX, MX or DM: numpy ufuncs on DM are deprecated), else `NP`."""
    return CA if any(isinstance(x, ca.SX | ca.MX | ca.DM) for x in xs) else NP


def tile_columns(column, z: int):
    """Repeat an (n, 1) column ``z`` times side by side → (n, z) (numpy broadcasting or CasADi repmat)."""
    if is_symbolic(column) or isinstance(column, ca.DM):
        return ca.repmat(column, 1, z)
    col = np.asarray(column, dtype=float)
    return np.repeat(col.reshape(-1, 1), z, axis=1)


def to_numpy(values) -> np.ndarray:
    """A numeric value (float, list, numpy array or CasADi DM) as a float numpy array."""
    return np.asarray(values.full() if isinstance(values, ca.DM) else values, dtype=float)


def _first_bad(bad: np.ndarray) -> tuple[int, ...]:
    """Index of the first True of ``bad`` (a tuple, one entry per axis)."""
    return tuple(int(i[0]) for i in np.nonzero(np.atleast_1d(bad)))


def finite(values, name: str) -> np.ndarray:
    """Return ``values`` as a float numpy array; raise `ModelError` naming ``name`` if any is not finite."""
    arr = to_numpy(values)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ModelError(f"{name}: {int(bad.sum())} non-finite value(s), first at index {_first_bad(bad)}")
    return arr


#: Rules of `check_input`: the bound a finite numeric input must satisfy, and the test for breaking it.
_RULES = {"positive": ("> 0", lambda a: a <= 0), "nonnegative": (">= 0", lambda a: a < 0), "finite": (None, None)}


def check_input(value, name: str, *, rule: str = "positive") -> None:
    """Raise `DataError` if a numeric input breaks ``rule``: "positive", "nonnegative" or "finite".

    The message names ``name``, the first bad value and its index, how many values are bad, and the rule.
    CasADi symbols (SX/MX) pass unchecked; floats, arrays and DM are checked elementwise.
    """
    bound, breaks = _RULES[rule]
    if is_symbolic(value):
        return
    arr = np.atleast_1d(to_numpy(value))
    nonfinite = ~np.isfinite(arr)
    outside = np.zeros_like(nonfinite) if breaks is None else breaks(np.where(nonfinite, 1.0, arr))
    bad = nonfinite | outside
    if bad.any():
        idx = _first_bad(bad)
        counts = [f"{int(n.sum())} {what}" for n, what in ((nonfinite, "non-finite"), (outside, f"not {bound}"))
                  if n.any()]
        requirement = "finite" if bound is None else f"finite and {bound}"
        raise DataError(f"{name} = {float(arr[idx])!r} (first bad value, index {idx}; {', '.join(counts)}): "
                        f"must be {requirement}")


def shape2(x) -> tuple[int, int]:
    """(rows, columns) of a scalar (1, 1), an (n,) column (n, 1), or an (n, k) numpy or CasADi value."""
    shape = tuple(x.shape) if is_symbolic(x) or isinstance(x, ca.DM) else np.shape(x)
    return (*shape, 1, 1)[:2] if len(shape) < 2 else shape


def align_traces(**traces) -> tuple:
    """Bring per-angle traces to one shape; returns them in argument order.

    Numeric inputs become floats (0-d) or float arrays; scalars and single values (size 1) broadcast.
    Traces (n,), (n, 1) and (n, k) must agree in n (rows, samples per cycle) and have 1 or k columns.
    Numeric only: an (n,) trace becomes an (n, 1) column when any input is 2-D (numpy broadcasting).
    With any symbolic input, numeric arrays become DM and (n, 1) columns are tiled to (n, k)
    (CasADi does not broadcast). Raises `DataError` naming the input.
    """
    symbolic = is_symbolic(*traces.values())
    values = {}
    for name, x in traces.items():
        if not is_symbolic(x):
            x = to_numpy(x)
            if x.ndim > 2:
                raise DataError(f"{name}: shape {x.shape}; must be a scalar, (n,) or (n, k)")
            x = float(x) if x.ndim == 0 else x
        values[name] = x
    shapes = {name: shape2(x) for name, x in values.items()}
    rows = {name: r for name, (r, c) in shapes.items() if r * c > 1}
    if len(set(rows.values())) > 1:
        raise DataError(f"traces differ in length (rows = samples per cycle): {rows}")
    k = max((c for _, c in shapes.values()), default=1)
    any_2d = not symbolic and any(np.ndim(x) == 2 for x in values.values())
    out = []
    for name, x in values.items():
        r, c = shapes[name]
        if r * c > 1 and c not in (1, k):
            raise DataError(f"{name}: {c} columns; expected 1 or {k} (the columns of the other traces)")
        if symbolic and not isinstance(x, float):
            x = x if is_symbolic(x) else ca.DM(x.reshape(r, c))
            if r > 1 and c == 1 and k > 1:
                x = tile_columns(x, k)
        elif any_2d and np.ndim(x) == 1:
            x = x.reshape(-1, 1)
        out.append(x)
    return tuple(out)
