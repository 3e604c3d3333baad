"""Numeric calls of a `casadi.Function` without DM conversion: numpy memory bound once with `Function.buffer`.

``f(**args)`` converts every numpy input to a DM and every output back (for a 720 × 4-sample point that is
≈ 0.7 ms beside ≈ 2 ms of compiled model, benchmarks/README.md). `ZeroCopy(f)` binds one numpy array per
input and output to the Function's buffer instead: a call copies the given inputs into the bound memory,
runs the Function and returns copies of the outputs — the same numbers as ``f(**args)``, as numpy arrays of
the outputs' (rows, columns). CasADi stores matrices column-major, so an (r, c) matrix is bound as a
C-contiguous (c, r) array. One call at a time (`lock`): the bound memory is shared; `load`, `run` and `read`
are the call's three steps. A forked child gets fresh locks (`renew_after_fork`: a lock held by another thread
at the fork would never be released there).
"""

from __future__ import annotations

import os
import threading
import weakref

import casadi as ca
import numpy as np

from .errors import DataError, ModelError


class ZeroCopy:
    """``f`` called with numpy inputs by name → dict of numpy outputs by name (dense inputs and outputs)."""

    def __init__(self, f: ca.Function):
        for kind, n, sparsity in (("input", f.n_in(), f.sparsity_in), ("output", f.n_out(), f.sparsity_out)):
            sparse = [i for i in range(n) if not sparsity(i).is_dense()]
            if sparse:
                raise ModelError(f"ZeroCopy({f.name()}): {kind} {sparse[0]} is sparse; only dense ones bind")
        self.function = f
        self._buffer, self._eval = f.buffer()     # the buffer holds raw pointers into the arrays below
        self._ins = [np.zeros((f.size2_in(i), f.size1_in(i))) for i in range(f.n_in())]
        self._outs = [np.zeros((f.size2_out(i), f.size1_out(i))) for i in range(f.n_out())]
        for i, a in enumerate(self._ins):
            self._buffer.set_arg(i, memoryview(a))
        for i, o in enumerate(self._outs):
            self._buffer.set_res(i, memoryview(o))
        self._defaults = [float(f.default_in(i)) for i in range(f.n_in())]
        self.lock = threading.Lock()
        renew_after_fork(self)

    def __call__(self, **args) -> dict[str, np.ndarray]:
        with self.lock:
            self.load(args)
            self.run()
            return self.read()

    def load(self, args: dict) -> None:
        """Copy the inputs ``args`` (by name) into the bound memory, defaults where not given; `run` then
        evaluates ``f`` on them (without the GIL) and `read` returns the outputs. Hold `lock` around the three (or
        serialise the calls otherwise, as `split_point.SplitPoint` does for its private halves)."""
        f = self.function
        unknown = sorted(set(args) - set(f.name_in()))
        if unknown:
            raise DataError(f"{f.name()}: no input(s) {unknown}; inputs are {f.name_in()}")
        for i, (name, bound) in enumerate(zip(f.name_in(), self._ins, strict=True)):
            if name not in args:
                bound[...] = self._defaults[i]
                continue
            value = np.asarray(args[name], dtype=float)
            rows, cols = bound.shape[::-1]
            vector = min(rows, cols) == 1 and value.size == rows * cols and value.ndim <= 2
            if value.size == 1:                                  # a scalar fills the input, as in f(**args)
                bound[...] = value.reshape(())
            elif value.shape == (rows, cols):
                bound[...] = value.T
            elif vector:                                         # a vector given as row, column or 1-D
                bound[...] = value.reshape(cols, rows)
            else:
                raise DataError(f"{f.name()}: input {name!r} has shape {value.shape}; expected ({rows}, {cols})")

    def run(self) -> None:
        """Evaluate ``f`` on the loaded inputs (the GIL released); a failed evaluation raises, naming ``f``."""
        self._eval()
        if self._buffer.ret() != 0:
            raise ModelError(f"{self.function.name()}: evaluation failed (return code {self._buffer.ret()})")

    def read(self) -> dict[str, np.ndarray]:
        """Copies of the outputs of the last `run` by name, as (rows, columns) arrays."""
        return {name: o.T.copy() for name, o in zip(self.function.name_out(), self._outs, strict=True)}

    def _after_fork(self) -> None:
        self.lock = threading.Lock()


#: The live objects whose ``_after_fork`` a forked child calls (`renew_after_fork`).
_RENEWED: weakref.WeakSet = weakref.WeakSet()


def renew_after_fork(obj: object) -> None:
    """Have a forked child call ``obj._after_fork()`` while ``obj`` lives: the child's copies of the parent's
    locks (possibly held by a thread that does not exist there) and threads are replaced by fresh ones."""
    _RENEWED.add(obj)


def _renew_all() -> None:
    for obj in list(_RENEWED):
        obj._after_fork()


os.register_at_fork(after_in_child=_renew_all)
