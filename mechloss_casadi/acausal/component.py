"""A component declares inputs, parameters, unknown variables, ports, residual equations and outputs.

All symbols are CasADi MX. Names are local C identifiers; the system prefixes them with the component
name (``oil_pump__k1``). Balance rule (checked by `System.check`): a component supplies one scalar
equation per scalar unknown variable **plus one per fluid port** (a fluid port brings two unknowns,
``p`` and ``q``, and its connection or boundary supplies the other equation). Flanges bring no unknowns:
the component assigns ``flange.power`` explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ModelError, check_count
from .ports import FluidPort, Port, check_identifier


@dataclass
class Symbol:
    """One declared symbol with its metadata (SI unit, nominal scale, bounds, start, description)."""

    name: str
    sym: ca.MX
    role: str                      # "input" | "parameter" | "variable"
    unit: str = "-"
    nominal: float = 1.0
    value: np.ndarray | None = None  # parameters: default value
    start: object = 0.0              # variables: float, array or MX expression of inputs/parameters
    lower: float | None = None
    upper: float | None = None
    description: str = ""


@dataclass
class Equation:
    """Residual ``expr = 0`` (any shape), divided by ``scale`` for solvers.

    ``newton_steps``: declared for an elementwise equation — entry i involves only entry i of one unknown,
    and that many Newton steps from the unknown's start reach machine precision. The system then solves it
    on its own by unrolled elementwise steps instead of in the coupled rootfinder (`System.to_function`).
    """

    name: str
    expr: ca.MX
    scale: float = 1.0
    newton_steps: int | None = None


@dataclass
class Output:
    name: str
    expr: ca.MX
    unit: str = "-"
    description: str = ""


def _shape(shape) -> tuple[int, int]:
    shape = tuple(int(s) for s in (shape if isinstance(shape, tuple | list) else (shape, 1)))
    if len(shape) == 1:
        shape = (shape[0], 1)
    if len(shape) != 2 or min(shape) < 1:
        raise ModelError(f"shape {shape!r} must be (rows, cols) with rows, cols >= 1")
    return shape


def _positive(value: float, what: str) -> float:
    if not (np.isfinite(value) and value > 0):
        raise ModelError(f"{what} = {value!r}: must be a finite number > 0")
    return float(value)


@dataclass
class Component:
    """Container of one component's declarations (see module docstring for the balance rule)."""

    name: str
    symbols: dict[str, Symbol] = field(default_factory=dict)
    equations: list[Equation] = field(default_factory=list)
    outputs: dict[str, Output] = field(default_factory=dict)
    ports: dict[str, Port] = field(default_factory=dict)

    def __post_init__(self):
        check_identifier(self.name, "component")

    def _declare(self, name: str, shape, role: str, **meta) -> ca.MX:
        check_identifier(name, f"{self.name}: {role}")
        if name in self.symbols or name in self.ports:
            raise ModelError(f"component {self.name!r}: name {name!r} declared twice")
        sym = ca.MX.sym(f"{self.name}__{name}", *_shape(shape))
        self.symbols[name] = Symbol(name=name, sym=sym, role=role, **meta)
        return sym

    def input(self, name: str, shape=(1, 1), *, unit: str = "-", nominal: float = 1.0,
              description: str = "") -> ca.MX:
        """Operating input (a Function input that callers set per point)."""
        return self._declare(name, shape, "input", unit=unit, nominal=_positive(nominal, f"{name}.nominal"),
                             description=description)

    def parameter(self, name: str, value, *, unit: str = "-", lower: float | None = None,
                  upper: float | None = None, nominal: float | None = None, description: str = "") -> ca.MX:
        """Model constant with a default ``value`` (SI); a Function input with that default. A symbolic
        ``value`` (an expression of the system's inputs, e.g. a free engine parameter) is returned as is."""
        if isinstance(value, ca.MX):
            return value
        arr = np.atleast_2d(np.asarray(value, dtype=float))
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"{self.name}.{name}: parameter value {value!r} is not finite")
        if (lower is not None and np.any(arr < lower)) or (upper is not None and np.any(arr > upper)):
            raise ModelError(f"{self.name}.{name} = {value!r}: outside its bounds [{lower}, {upper}]")
        if nominal is None:
            nominal = float(np.max(np.abs(arr))) or 1.0
        return self._declare(name, arr.shape, "parameter", unit=unit,
                             nominal=_positive(nominal, f"{name}.nominal"), value=arr,
                             lower=lower, upper=upper, description=description)

    def variable(self, name: str, shape=(1, 1), *, nominal: float = 1.0, start=0.0,
                 lower: float | None = None, upper: float | None = None, unit: str = "-",
                 description: str = "") -> ca.MX:
        """Unknown determined by the equations; ``start`` may be an expression of inputs/parameters."""
        return self._declare(name, shape, "variable", unit=unit,
                             nominal=_positive(nominal, f"{name}.nominal"), start=start,
                             lower=lower, upper=upper, description=description)

    def equation(self, residual, *, name: str, scale: float = 1.0, newton_steps: int | None = None) -> None:
        """Add the residual equation ``residual = 0`` (every entry counts as one scalar equation).

        ``newton_steps``: see `Equation` (elementwise equations whose Newton iteration from the start is known
        to converge in that many steps; checked by the system's ``residual_norm`` like every equation)."""
        check_identifier(name, f"{self.name}: equation")
        if newton_steps is not None:
            check_count(newton_steps, f"{self.name}.{name}: newton_steps", 1, ModelError)
            if ca.MX(residual).numel() == 0:
                raise ModelError(f"{self.name}.{name}: newton_steps declared for an empty equation")
        self.equations.append(Equation(name, ca.MX(residual), _positive(scale, f"{name}.scale"), newton_steps))

    def output(self, name: str, expr, *, unit: str = "-", description: str = "") -> ca.MX:
        """Declare an output (explicit expression); returns it as MX."""
        check_identifier(name, f"{self.name}: output")
        if name in self.outputs or (name in self.symbols and self.symbols[name].role != "variable"):
            raise ModelError(f"component {self.name!r}: output {name!r} declared twice or named like an "
                             f"input/parameter (Function IO names must be unique)")
        self.outputs[name] = Output(name, ca.MX(expr), unit, description)
        return self.outputs[name].expr

    def add_port(self, port: Port) -> Port:
        """Attach ``port`` (creates its symbols) and return it."""
        if port.name in self.ports or port.name in self.symbols:
            raise ModelError(f"component {self.name!r}: port name {port.name!r} used twice")
        port._attach(self)
        self.ports[port.name] = port
        return port

    def port(self, name: str) -> Port:
        """The port called ``name``."""
        try:
            return self.ports[name]
        except KeyError:
            raise ModelError(f"component {self.name!r} has no port {name!r}; "
                             f"ports: {sorted(self.ports)}") from None

    def of_role(self, role: str) -> list[Symbol]:
        return [s for s in self.symbols.values() if s.role == role]

    def balance(self) -> tuple[int, int]:
        """(number of scalar equations, number required = scalar variables + fluid ports)."""
        n_eq = sum(e.expr.numel() for e in self.equations)
        n_req = sum(s.sym.numel() for s in self.of_role("variable"))
        n_req += sum(1 for p in self.ports.values() if isinstance(p, FluidPort))
        return n_eq, n_req
