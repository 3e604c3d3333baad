"""System: connect components, flatten to unknowns + residuals + outputs, translate to CasADi.

Flat model. Unknowns are the components' variables and every fluid port's ``p`` and ``q``; each is
scaled by its nominal (x = nominal · x̃), each residual by its equation's scale. Connection equations
of a fluid node of k ports: p_i − p_1 = 0 (i = 2..k) and Σ q_i = 0; an open port with a boundary:
p − p_b = 0. Flanges of one node share one speed input; their loss powers sum to a node output.

Translation: ``newton_unrolled`` runs a fixed number of Newton steps inside the graph (exact derivatives
through the solve, code-generatable); if the Jacobian is diagonal (elementwise equations) the step is an
elementwise division by ∂r_i/∂x_i (one forward sweep), otherwise a linear solve. ``rootfinder`` first splits
the system into its independent blocks (connected components of equations and unknowns in the Jacobian's
sparsity): a block that is one equation declared elementwise (``Equation.newton_steps``) with a diagonal
Jacobian is solved by its declared number of unrolled elementwise Newton steps; every other block goes to one
``casadi.rootfinder`` ('newton' or 'fast_newton'), which then never iterates (nor factorises) the elementwise
ones. Every Function also returns ``residual_norm`` = max |scaled residual| of every equation at the answer, so
callers can refuse a non-converged solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import ModelError, check_count
from .component import Component, Symbol
from .ports import Flange, FluidPort, Port, check_identifier


@dataclass(frozen=True)
class Unknown:
    name: str
    sym: ca.MX
    nominal: float
    start: object
    lower: float | None
    upper: float | None


@dataclass(frozen=True)
class Residual:
    """One equation's scaled residual vector (in the scaled unknowns ``x``), its name and its declared
    elementwise Newton steps (`component.Equation.newton_steps`; None for connection equations)."""

    name: str
    expr: ca.MX
    newton_steps: int | None = None


@dataclass(frozen=True)
class NlpPieces:
    """Everything an NLP needs from the system (all MX in ``x`` and the input/parameter symbols).

    ``x`` is the scaled unknown vector (physical = ``x_nominal * x``), ``x_start`` its start (expression
    of inputs/parameters), ``lbx``/``ubx`` scaled bounds (±inf if none), ``g`` the scaled residuals (= 0):
    the vertcat of ``residuals`` (one per equation, in order); ``x_blocks`` the slice of ``x`` of each unknown.
    """

    x: ca.MX
    x_names: list[str]
    x_nominal: np.ndarray
    x_start: ca.MX
    lbx: np.ndarray
    ubx: np.ndarray
    g: ca.MX
    residuals: list[Residual]
    x_blocks: list[slice]
    inputs: dict[str, ca.MX]
    parameters: dict[str, ca.MX]
    parameter_values: dict[str, np.ndarray]
    outputs: dict[str, ca.MX]


def _full(value, shape) -> ca.MX:
    """``value`` (float, array or MX; a scalar is repeated) as an MX of ``shape``."""
    if isinstance(value, ca.MX):
        if value.shape == shape:
            return value
        if value.shape == (1, 1):
            return ca.repmat(value, *shape)
        raise ModelError(f"start of shape {value.shape} does not fit the variable's shape {shape}")
    arr = np.asarray(value, dtype=float)
    arr = arr.reshape(-1, 1) if arr.ndim == 1 else arr
    try:
        return ca.MX(ca.DM(np.broadcast_to(arr, shape)))
    except ValueError:
        raise ModelError(f"start of shape {arr.shape} does not fit the variable's shape {shape}") from None


class System:
    """Components plus connections; see module docstring."""

    def __init__(self, name: str, components: list[Component], connections: list[tuple[Port, ...]] = ()):
        self.name = check_identifier(name, "system")
        self.components = list(components)
        self.connections = [tuple(c) for c in connections]
        names = [c.name for c in self.components]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ModelError(f"system {name!r}: component name(s) {dupes} used more than once")

    # ---------------------------------------------------------------- structure
    def _nodes(self) -> tuple[list[tuple[Port, ...]], list[Port]]:
        """(connected nodes, open ports); a port may appear in one connection only."""
        owned = {id(p) for c in self.components for p in c.ports.values()}
        seen: dict[int, tuple] = {}
        for node in self.connections:
            for p in node:
                if id(p) not in owned:
                    raise ModelError(f"system {self.name!r}: {p!r} is connected but its component is not in "
                                     f"the system")
                if id(p) in seen:
                    raise ModelError(f"system {self.name!r}: {p!r} appears in two connections; "
                                     f"list all ports of a node in one connect(...)")
                seen[id(p)] = node
        open_ports = [p for c in self.components for p in c.ports.values() if id(p) not in seen]
        return self.connections, open_ports

    def check(self) -> None:
        """Raise `ModelError` unless every component is balanced and every port is closed."""
        bad = []
        for c in self.components:
            n_eq, n_req = c.balance()
            if n_eq != n_req:
                bad.append(f"{c.name!r} has {n_eq} scalar equation(s) but needs {n_req} "
                           f"(= scalar variables + fluid ports)")
        if bad:
            raise ModelError(f"system {self.name!r} is unbalanced: " + "; ".join(bad))
        _, open_ports = self._nodes()
        for p in open_ports:
            if isinstance(p, FluidPort) and p.boundary_pressure is None:
                raise ModelError(f"system {self.name!r}: fluid port {p.path} is not connected and has no "
                                 f"boundary_pressure; connect it or declare it with boundary_pressure=...")
        for c in self.components:
            for p in c.ports.values():
                if isinstance(p, Flange) and not p.has_power:
                    raise ModelError(f"system {self.name!r}: component {c.name!r} never assigns "
                                     f"{p.path}.power")

    # ---------------------------------------------------------------- flattening
    def _flatten(self):
        self.check()
        nodes, open_ports = self._nodes()
        speed_map = {}  # flange -> node speed symbol
        for node in nodes:
            if isinstance(node[0], Flange):
                for f in node:
                    speed_map[id(f)] = node[0]
        for p in open_ports:
            if isinstance(p, Flange):
                speed_map[id(p)] = p
        flanges = [p for c in self.components for p in c.ports.values() if isinstance(p, Flange)]
        old = [f.speed for f in flanges if speed_map[id(f)] is not f]
        new = [speed_map[id(f)].speed for f in flanges if speed_map[id(f)] is not f]

        def sub(exprs: list) -> list:
            return ca.substitute(exprs, old, new) if old and exprs else list(exprs)

        inputs: dict[str, ca.MX] = {}
        params: dict[str, Symbol] = {}
        unknowns: list[Unknown] = []
        residuals, outputs = [], {}
        for c in self.components:
            for s in c.symbols.values():
                key = f"{c.name}__{s.name}"
                if s.role == "input":
                    inputs[key] = s.sym
                elif s.role == "parameter":
                    params[key] = s
                else:
                    unknowns.append(Unknown(key, s.sym, s.nominal, s.start, s.lower, s.upper))
            for p in c.ports.values():
                if isinstance(p, FluidPort):
                    unknowns.append(Unknown(f"{p.path}__p", p.p, p.p_nominal, p.p_start, None, None))
                    unknowns.append(Unknown(f"{p.path}__q", p.q, p.q_nominal, p.q_start, None, None))
                elif speed_map[id(p)] is p:
                    inputs[f"{p.path}__speed"] = p.speed
            residuals += [Residual(f"{c.name}__{e.name}", ca.vec(e.expr) / e.scale, e.newton_steps)
                          for e in c.equations]
            outputs.update({f"{c.name}__{o.name}": o.expr for o in c.outputs.values()})
        for node in nodes:
            if isinstance(node[0], FluidPort):
                residuals += [Residual(f"{p.path}__p", (p.p - node[0].p) / node[0].p_nominal) for p in node[1:]]
                residuals.append(Residual(f"{node[0].path}__q", sum(p.q for p in node) / node[0].q_nominal))
            else:
                outputs[f"{node[0].path}__power"] = sum(f.power for f in node)
        for p in open_ports:
            if isinstance(p, FluidPort):
                residuals.append(Residual(f"{p.path}__p", (p.p - p.boundary_pressure) / p.p_nominal))
            else:
                outputs[f"{p.path}__power"] = p.power
        names = list(outputs)
        flat = sub([r.expr for r in residuals] + [outputs[k] for k in names])
        residuals = [replace(r, expr=e) for r, e in zip(residuals, flat[:len(residuals)], strict=True)]
        outputs = dict(zip(names, flat[len(residuals):], strict=True))
        return inputs, params, unknowns, residuals, outputs, sub

    def nlp_pieces(self) -> NlpPieces:
        """The flat model in scaled unknowns for NLPs (see `NlpPieces`)."""
        inputs, params, unknowns, residuals, outputs, sub = self._flatten()
        n = sum(u.sym.numel() for u in unknowns)
        x = ca.MX.sym("x", n)
        reps, starts, lo, up, nom, xnames, blocks, off = [], [], [], [], [], [], [], 0
        for u in unknowns:
            k = u.sym.numel()
            reps.append(u.nominal * ca.reshape(x[off:off + k], *u.sym.shape))
            starts.append(ca.vec(_full(u.start, u.sym.shape)) / u.nominal)
            lo += [-np.inf if u.lower is None else u.lower / u.nominal] * k
            up += [np.inf if u.upper is None else u.upper / u.nominal] * k
            nom += [u.nominal] * k
            xnames += [u.name] if k == 1 else [f"{u.name}[{i}]" for i in range(k)]
            blocks.append(slice(off, off + k))
            off += k
        syms = [u.sym for u in unknowns]
        x_start = ca.vertcat(*sub(starts)) if starts else ca.MX(0, 1)
        given = {a.name() for a in [*inputs.values(), *(p.sym for p in params.values())]}
        self._no_free(x_start, given, "start values", "a start may use inputs and parameters only")
        g = ca.vertcat(*(r.expr for r in residuals)) if residuals else ca.MX(0, 1)
        self._no_free(ca.vertcat(g, *[ca.vec(o) for o in outputs.values()]), given | {s.name() for s in syms},
                      "equations/outputs", "is a component missing from the system?")
        flat = [*(r.expr for r in residuals), *outputs.values()]
        flat = ca.substitute(flat, syms, reps) if syms else flat
        scaled = [replace(r, expr=e) for r, e in zip(residuals, flat[:len(residuals)], strict=True)]
        return NlpPieces(x=x, x_names=xnames, x_nominal=np.array(nom), x_start=x_start, lbx=np.array(lo),
                         ubx=np.array(up), g=ca.vertcat(*(r.expr for r in scaled)) if scaled else ca.MX(0, 1),
                         residuals=scaled, x_blocks=blocks, inputs=inputs,
                         parameters={k: p.sym for k, p in params.items()},
                         parameter_values={k: p.value for k, p in params.items()},
                         outputs=dict(zip(outputs, flat[len(residuals):], strict=True)))

    def _no_free(self, expr: ca.MX, allowed: set[str], what: str, hint: str) -> None:
        free = sorted({v.name() for v in ca.symvar(expr)} - allowed)
        if free:
            raise ModelError(f"system {self.name!r}: {what} depend on symbols {free} that are not in the "
                             f"system; {hint}")

    # ---------------------------------------------------------------- translation
    def to_function(self, name: str, *, solver: str = "newton_unrolled", newton_steps: int = 8,
                    rootfinder_method: str = "fast_newton", tol: float = 1e-10,
                    max_iter: int = 50) -> ca.Function:
        """casadi.Function(inputs..., parameters...) → (outputs..., residual_norm).

        Input names ``<component>__<name>``; a flange node's speed is ``<component>__<port>__speed`` of its
        first port and its summed loss power the output ``<component>__<port>__power``. Parameters
        default to their values, inputs to NaN (so a forgotten input cannot pass as 0).
        ``solver``: "newton_unrolled" (``newton_steps`` fixed Newton steps of the whole system; equations
        declared elementwise get no special treatment) or "rootfinder": every block declared elementwise
        (`component.Equation.newton_steps`) by its own unrolled steps, the coupled rest by one casadi.rootfinder
        with ``rootfinder_method`` 'newton' or 'fast_newton'.
        """
        check_identifier(name, "function")
        if solver not in ("newton_unrolled", "rootfinder"):
            raise ModelError(f"solver = {solver!r}: must be 'newton_unrolled' or 'rootfinder'")
        pieces = self.nlp_pieces()
        ins = [*pieces.inputs.values(), *pieces.parameters.values()]
        in_names = [*pieces.inputs, *pieces.parameters]
        x, g, n = pieces.x, pieces.g, pieces.x.numel()
        if n:
            sp = ca.jacobian_sparsity(g, x)
            if ca.sprank(sp) < n:
                raise ModelError(f"system {self.name!r} is structurally singular: Jacobian rank "
                                 f"{ca.sprank(sp)} < {n} unknowns (an equation does not involve the unknowns "
                                 f"it should determine)")
            res = ca.Function(f"{name}_residual", [x, *ins], [g])
            if solver == "rootfinder":
                x_sol = self._solve_blocks(name, pieces, sp, ins, rootfinder_method, tol, max_iter)
            else:
                x_sol = self._solve_unrolled(name, g, x, sp, ins, pieces.x_start, newton_steps)
            norm = ca.mmax(ca.fabs(res(x_sol, *ins)))
        else:
            x_sol, norm = x, ca.MX(0.0)
        out = ca.Function(f"{name}_outputs", [x, *ins], list(pieces.outputs.values()))
        # inlined, not a call: a call's derivative is a Function that evaluates the whole output graph again
        outs = out.call([x_sol, *ins], True, False) if pieces.outputs else []
        # a forgotten input (or a non-uniform array parameter left out) gives NaN, never a silent 0
        defaults = [math.nan] * len(pieces.inputs) + [float(v.flat[0]) if np.all(v == v.flat[0]) else math.nan
                                                      for v in pieces.parameter_values.values()]
        return ca.Function(name, ins, [*outs, norm], in_names, [*pieces.outputs, "residual_norm"],
                           {"default_in": defaults})

    @staticmethod
    def _solve_unrolled(name, g, x, sp, ins, x0, steps) -> ca.MX:
        """The unknowns (scaled) after ``steps`` Newton steps of the whole system from ``x0``."""
        check_count(steps, "newton_steps", 1, ModelError)
        # elementwise equations (diagonal Jacobian): dr_i/dx_i from one forward sweep, no linear solve
        diagonal = sp.is_diag()
        step = g / ca.jtimes(g, x, ca.DM.ones(x.numel())) if diagonal else ca.solve(ca.jacobian(g, x), g)
        newton = ca.Function(f"{name}_newton_step", [x, *ins], [x - step])
        for _ in range(steps):
            x0 = newton(x0, *ins)
        return x0

    @staticmethod
    def _solve_blocks(name, pieces: NlpPieces, sp: ca.Sparsity, ins, method, tol, max_iter) -> ca.MX:
        """The unknowns (scaled) at the solution: declared elementwise blocks by their unrolled Newton steps,
        the rest by one rootfinder (see the module docstring)."""
        if method not in ("newton", "fast_newton"):
            raise ModelError(f"rootfinder_method = {method!r}: must be 'newton' or 'fast_newton'")
        x, blocks, residuals = pieces.x, pieces.x_blocks, pieces.residuals
        solved: dict[int, ca.MX] = {}
        coupled: list[tuple[list[int], list[int]]] = []
        for eqs, unknowns in independent_blocks(sp, residuals, blocks):
            declared = [residuals[i] for i in eqs if residuals[i].newton_steps is not None]
            if not declared:
                coupled.append((eqs, unknowns))
                continue
            r = declared[0]
            if len(eqs) > 1 or len(unknowns) > 1:
                others = [residuals[i].name for i in eqs if residuals[i] is not r]
                raise ModelError(f"equation {r.name!r} is declared elementwise (newton_steps) but is coupled "
                                 f"to the equations {others} through the unknowns "
                                 f"{[pieces.x_names[blocks[j].start] for j in unknowns]}")
            j = unknowns[0]
            xj = ca.MX.sym(f"{name}_x{j}", blocks[j].stop - blocks[j].start)
            expr = _restricted(r.expr, x, {j: xj}, blocks)
            if not ca.jacobian_sparsity(expr, xj).is_diag():
                raise ModelError(f"equation {r.name!r} is declared elementwise (newton_steps) but entry i "
                                 f"involves other entries of its unknown than entry i")
            step = ca.Function(f"{name}_newton_step{j}", [xj, *ins],
                               [xj - expr / ca.jtimes(expr, xj, ca.DM.ones(xj.numel()))])
            value = pieces.x_start[blocks[j]]
            for _ in range(r.newton_steps):   # inlined: derivatives see one flat graph
                value = step.call([value, *ins], True, False)[0]
            solved[j] = value
        if coupled:
            eqs = sorted(i for e, _ in coupled for i in e)
            unknowns = sorted(j for _, u in coupled for j in u)
            sizes = [blocks[j].stop - blocks[j].start for j in unknowns]
            xc = ca.MX.sym(f"{name}_xc", sum(sizes))
            parts = dict(zip(unknowns, ca.vertsplit(xc, np.cumsum([0, *sizes]).tolist()), strict=True))
            expr = _restricted(ca.vertcat(*(residuals[i].expr for i in eqs)), x, parts, blocks)
            residual = ca.Function(f"{name}_residual_coupled", [xc, *ins], [expr])
            # a failed solve is reported through the residual_norm output, never raised mid-map
            opts = {"abstol": tol, "max_iter": max_iter, "error_on_fail": False}
            start = ca.vertcat(*(pieces.x_start[blocks[j]] for j in unknowns))
            answer = ca.rootfinder(f"{name}_rootfinder", method, residual, opts)(start, *ins)
            solved |= dict(zip(unknowns, ca.vertsplit(answer, np.cumsum([0, *sizes]).tolist()), strict=True))
        return ca.vertcat(*(solved[j] for j in range(len(blocks))))


#: Class names of the CasADi rootfinders `System.to_function` builds ('newton', 'fast_newton').
ROOTFINDER_CLASSES = ("Newton", "FastNewton")


def rootfinder_calls(f: ca.Function) -> list[ca.MX]:
    """The call nodes of rootfinders (`ROOTFINDER_CLASSES`) in the graph of the MX Function ``f``, in order."""
    calls = [f.instruction_MX(k) for k in range(f.n_instructions()) if f.instruction_id(k) == ca.OP_CALL]
    return [c for c in calls if c.which_function().class_name() in ROOTFINDER_CLASSES]


def independent_blocks(sp: ca.Sparsity, residuals: list[Residual],
                       blocks: list[slice]) -> list[tuple[list[int], list[int]]]:
    """The system's independent blocks: connected components of the graph of equations and unknowns in the
    Jacobian sparsity ``sp`` (rows in ``residuals`` order, columns in ``blocks``), as (equation indices,
    unknown indices) pairs, in order of their first equation."""
    n_eq = len(residuals)
    eq_of_row = np.repeat(np.arange(n_eq), [r.expr.numel() for r in residuals])
    x_of_col = np.repeat(np.arange(len(blocks)), [b.stop - b.start for b in blocks])
    rows, cols = np.array(sp.row(), dtype=int), np.array(sp.get_col(), dtype=int)
    edges = np.unique(np.stack([eq_of_row[rows], n_eq + x_of_col[cols]]), axis=1)
    size = n_eq + len(blocks)
    graph = coo_matrix((np.ones(edges.shape[1]), (edges[0], edges[1])), shape=(size, size))
    _, label = connected_components(graph, directed=False)
    order = list(dict.fromkeys(label[:n_eq]))
    return [([i for i in range(n_eq) if label[i] == c], [j for j in range(len(blocks)) if label[n_eq + j] == c])
            for c in order]


def _restricted(expr: ca.MX, x: ca.MX, parts: dict[int, ca.MX], blocks: list[slice]) -> ca.MX:
    """``expr`` with the unknown blocks ``parts`` (index → symbol) in place of their slices of ``x``; the other
    blocks, which ``expr`` does not depend on, become zeros."""
    return ca.substitute(expr, x, ca.vertcat(*(parts.get(j, ca.MX.zeros(b.stop - b.start))
                                               for j, b in enumerate(blocks))))
