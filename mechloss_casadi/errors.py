"""Project exceptions: every message names the field, the value and what was expected."""

import operator


class MechlossError(Exception):
    """Base class of the project's errors."""


class SpecError(MechlossError, ValueError):
    """An engine specification, problem file or unit is invalid."""


class DataError(MechlossError, ValueError):
    """Bench data, operating points or a pressure trace is invalid."""


class ModelError(MechlossError, ValueError):
    """A model is ill-posed: unbalanced system, unconnected port, unknown component."""


class SolverError(MechlossError, RuntimeError):
    """A solver (Ipopt, Newton) did not converge; carries the solver's status."""

    def __init__(self, message: str, status: str | None = None, stats: dict | None = None):
        super().__init__(message if status is None else f"{message} (status: {status})")
        self.status = status
        self.stats = stats or {}


class CompilerError(MechlossError, RuntimeError):
    """No C compiler for the compiled fast path, or compiling the generated model failed."""


class OutputError(MechlossError, OSError):
    """Writing a results folder or file would destroy data mechloss did not write, or the target is unusable."""


class MissingExtraError(MechlossError, ImportError):
    """An optional feature's package is not installed; the message names the extra to install."""


def check_count(value: object, what: str, minimum: int, error: type[MechlossError]) -> int:
    """``value`` as an int if it is an integer (Python or numpy, not a bool) of at least ``minimum``, else
    ``error`` naming ``what``."""
    try:
        n = None if isinstance(value, bool) else operator.index(value)
    except TypeError:
        n = None
    if n is None or n < minimum:
        raise error(f"{what} = {value!r}: must be an integer >= {minimum}")
    return n
