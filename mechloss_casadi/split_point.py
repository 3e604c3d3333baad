"""One operating point of ``cycle_losses`` on two threads: two compiled halves run concurrently, then a combination.

`split_plan(f)` cuts the model Function ``f`` (one point, flat graph) at its leaves — each row of ``raw`` (the
component powers before the calibration factors) and every output that does not use ``raw`` (film and
film-parameter traces, oil pressure rise, coolant flow, ``residual_norm``) — and assigns them to two halves so
that the larger half's estimated cost (`graph_cost`: element operations of the nodes a half needs, shared
nodes counted in both) is smallest. Each half is a Function of the point inputs that contains only the nodes
its leaves need; the outputs computed from ``raw`` (``power``, the sums, ``fmep``, ``fuel_share``) are a third,
small Function of ``raw`` and the inputs they read. ``residual_norm`` is one leaf, so the half that has it
evaluates every implicit equation's residual (and every solve it needs): it covers them all, as in ``f``.

`SplitPoint(f, plan)` evaluates the plan: one half on the process's worker thread (`Worker`: one daemon thread
for every model, restarted in a forked child, where the locks are fresh too), the other on the calling thread —
the compiled calls release the GIL (`zero_copy.ZeroCopy`) — and the combination after both. Same inputs, outputs
and numbers as ``f`` (each node is the same generated C); one call at a time per object (a lock), and an
exception of the worker's half is raised in the caller. Building the halves compiles two more libraries and the
combination a third (gcc, seconds each; cached on disk like the model: `compiled`).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import compiled as compiled_mod
from .acausal import ROOTFINDER_CLASSES
from .errors import DataError, ModelError
from .zero_copy import ZeroCopy, renew_after_fork

#: The model output that is cut into its rows (one leaf per component); the outputs built from it are combined.
SPLIT_OUTPUT = "raw"
#: Cost (per output element) of a transcendental operation relative to an add or a multiply; of a copy.
TRANSCENDENTAL = 3.0
COPY = 0.5
#: Iterations assumed of an embedded rootfinder (its Jacobian evaluated and factorised each time).
ROOT_ITERATIONS = 5
#: A split is used only when its larger half and the combination cost at most this share of the whole graph.
MAX_SHARE = 0.85

#: Most leaves `split_plan` assigns (every one of the 2^(n−1) assignments is costed); the model has 17.
MAX_LEAVES = 22
#: Assignments costed at once by `_balanced`.
_BATCH = 1 << 14
#: Name of a half's output holding its rows of `SPLIT_OUTPUT`, stacked.
ROWS_OUTPUT = "raw_rows"

_ARITHMETIC = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV, ca.OP_NEG, ca.OP_SQ, ca.OP_TWICE, ca.OP_FABS,
               ca.OP_FMIN, ca.OP_FMAX, ca.OP_IF_ELSE_ZERO, ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT,
               ca.OP_AND, ca.OP_OR, ca.OP_SIGN, ca.OP_COPYSIGN, ca.OP_INV, ca.OP_FLOOR, ca.OP_CEIL, ca.OP_FMOD,
               ca.OP_REMAINDER, ca.OP_ADDNONZEROS}
_REDUCTIONS = {ca.OP_MMAX, ca.OP_MMIN, ca.OP_DOT, ca.OP_NORM1, ca.OP_NORM2, ca.OP_NORMF, ca.OP_NORMINF,
               ca.OP_HORZREPSUM}
_COPIES = {ca.OP_CONST, ca.OP_GETNONZEROS, ca.OP_SETNONZEROS, ca.OP_VERTCAT, ca.OP_HORZCAT, ca.OP_HORZREPMAT,
           ca.OP_TRANSPOSE, ca.OP_VERTSPLIT, ca.OP_HORZSPLIT, ca.OP_DIAGCAT, ca.OP_DIAGSPLIT, ca.OP_SUBREF,
           ca.OP_SUBASSIGN, ca.OP_GETNONZEROS_PARAM, ca.OP_SETNONZEROS_PARAM, ca.OP_ASSIGN}
_FREE = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_PARAMETER, ca.OP_RESHAPE, ca.OP_SPARSITY_CAST}


@dataclass(frozen=True)
class SplitPlan:
    """Two half Functions, the combination Function and how their outputs make ``f``'s outputs.

    ``halves[h]`` outputs ``raw_rows[h]`` (the rows of ``raw`` it computes, stacked, as its first output) and
    then the leaf outputs ``leaves[h]`` by name, the cheaper half first (`SplitPoint` runs it on the worker);
    ``combination`` takes the inputs it reads and ``raw``; ``costs`` are the halves' estimated costs and
    ``total`` that of all the leaves (``f`` without the combination) [element operations]."""

    halves: tuple[ca.Function, ca.Function]
    raw_rows: tuple[tuple[int, ...], tuple[int, ...]]
    leaves: tuple[tuple[str, ...], tuple[str, ...]]
    combination: ca.Function
    costs: tuple[float, float]
    total: float


def split_plan(f: ca.Function) -> SplitPlan | None:
    """The balanced two-half split of the one-point model Function ``f`` (see the module docstring); None when
    the larger half and the combination together cost more than `MAX_SHARE` of the whole graph (nothing to
    gain from a second thread)."""
    if f.size2_out(SPLIT_OUTPUT) != 1:
        raise ModelError(f"split_plan({f.name()}): output {SPLIT_OUTPUT!r} must be a column (one point)")
    syms = f.mx_in()
    out = dict(zip(f.name_out(), f.call(syms, True, False), strict=True))
    raw = out[SPLIT_OUTPUT]
    raw_in = ca.MX.sym(SPLIT_OUTPUT, raw.sparsity())
    derived = dict(zip(out, ca.graph_substitute(list(out.values()), [raw], [raw_in]), strict=True))
    combined = [name for name in out if name != SPLIT_OUTPUT and ca.depends_on(derived[name], raw_in)]
    leaf_names = [name for name in out if name != SPLIT_OUTPUT and name not in combined]
    n_raw = raw.numel()
    leaves = [raw[i] for i in range(n_raw)] + [out[name] for name in leaf_names]
    weights, masks = _leaf_costs(ca.Function("leaves", syms, leaves, {"live_variables": False}))
    ones = _balanced(weights, masks, len(leaves))
    halves = [[i for i in range(len(leaves)) if (ones >> i) & 1 == h] for h in (0, 1)]
    costs = tuple(_cost_of(weights, masks, sum(1 << i for i in half)) for half in halves)
    if costs[0] > costs[1]:   # half 0, the worker's, starts a thread wake-up later: the cheaper one
        halves, costs = halves[::-1], costs[::-1]
    combination = _function_of_used(f"{f.name()}_combined", f, [*syms, raw_in], [derived[n] for n in combined],
                                    combined)
    total = float(weights.sum())
    if max(costs) + graph_cost(combination) > MAX_SHARE * total:
        return None
    rows = tuple(tuple(i for i in half if i < n_raw) for half in halves)
    names = tuple(tuple(leaf_names[i - n_raw] for i in half if i >= n_raw) for half in halves)
    functions = tuple(_function_of_used(f"{f.name()}_half{h}", f, syms,
                                        [ca.vertcat(*(raw[i] for i in rows[h])), *(out[n] for n in names[h])],
                                        [ROWS_OUTPUT, *names[h]]) for h in (0, 1))
    return SplitPlan(functions, rows, names, combination, costs, total)


def _function_of_used(name: str, f: ca.Function, candidates: list[ca.MX], outputs: list[ca.MX],
                      out_names: list[str]) -> ca.Function:
    """Function of those of ``candidates`` (``f``'s inputs, then `SPLIT_OUTPUT`) that occur in ``outputs``, with
    ``f``'s input names and defaults."""
    present = {v.name() for v in ca.symvar(ca.vertcat(*map(ca.vec, outputs)))}
    used = [i for i, s in enumerate(candidates) if s.name() in present]
    names = [*f.name_in(), SPLIT_OUTPUT]
    defaults = [float(f.default_in(i)) if i < f.n_in() else 0.0 for i in used]
    return ca.Function(name, [candidates[i] for i in used], outputs, [names[i] for i in used], out_names,
                       {"default_in": defaults})


def _leaf_costs(g: ca.Function) -> tuple[np.ndarray, np.ndarray]:
    """Estimated cost of the nodes of ``g`` (built with ``live_variables`` off: one work entry per node) grouped
    by the set of outputs that need them: (costs, bit masks of outputs), one entry per distinct set."""
    need: dict[int, int] = {}
    by_mask: dict[int, float] = {}
    for k in reversed(range(g.n_instructions())):
        op = g.instruction_id(k)
        if op == ca.OP_OUTPUT:
            w = g.instruction_input(k)[0]
            need[w] = need.get(w, 0) | (1 << g.instruction_output(k)[0])
            continue
        mask = 0
        for w in g.instruction_output(k):
            mask |= need.get(w, 0)
        if op != ca.OP_INPUT:
            for w in g.instruction_input(k):
                if w >= 0:
                    need[w] = need.get(w, 0) | mask
        by_mask[mask] = by_mask.get(mask, 0.0) + _instruction_cost(g, k)
    masks = np.array(list(by_mask), dtype=np.int64)
    return np.array(list(by_mask.values())), masks


def _balanced(weights: np.ndarray, masks: np.ndarray, n: int) -> int:
    """Bit mask of the leaves of half 1 (leaf n−1 is in half 0) that makes the larger half cheapest, then the
    two together (least duplicated work); every assignment is tried, `_BATCH` at a time (bounded memory)."""
    if n > MAX_LEAVES:
        raise ModelError(f"split_plan: {n} leaves; at most {MAX_LEAVES} are split exhaustively")
    best = (np.inf, np.inf, 0)
    for start in range(0, 1 << (n - 1), _BATCH):
        ones = np.arange(start, min(start + _BATCH, 1 << (n - 1)), dtype=np.int64)
        zeros = ~ones & ((1 << n) - 1)
        cost1 = ((ones[:, None] & masks[None, :]) != 0) @ weights
        cost0 = ((zeros[:, None] & masks[None, :]) != 0) @ weights
        k = np.lexsort((cost0 + cost1, np.maximum(cost0, cost1)))[0]
        best = min(best, (max(cost0[k], cost1[k]), cost0[k] + cost1[k], int(ones[k])))
    return best[2]


def _cost_of(weights: np.ndarray, masks: np.ndarray, leaves: int) -> float:
    """Estimated cost of the nodes the leaves in the bit mask ``leaves`` need."""
    return float(weights[(masks & leaves) != 0].sum())


def graph_cost(f: ca.Function) -> float:
    """Estimated cost of one evaluation of ``f`` [element operations]: `_instruction_cost` summed over an MX
    Function, the instruction count of an SX one, the output size of any other."""
    if f.is_a("MXFunction"):
        return float(sum(_instruction_cost(f, k) for k in range(f.n_instructions())))
    return float(f.n_instructions() if f.is_a("SXFunction") else f.nnz_out())


def _instruction_cost(f: ca.Function, k: int) -> float:
    """Element operations of instruction ``k`` of the MX Function ``f``: arithmetic 1, transcendental
    `TRANSCENDENTAL`, copies `COPY` per output element (reductions per input element); a matrix product
    nnz(A)·cols(B); a call the cost of the called Function, a rootfinder `ROOT_ITERATIONS` times its Jacobian
    and that Jacobian's factorisation (its nonzeros)."""
    op = f.instruction_id(k)
    if op in _FREE:
        return 0.0
    node = f.instruction_MX(k)
    if op == ca.OP_CALL:
        callee = node.which_function()
        inner = [callee.get_function(name) for name in callee.get_function()]
        if callee.class_name() in ROOTFINDER_CLASSES:
            return ROOT_ITERATIONS * sum(graph_cost(j) + j.nnz_out() for j in inner)
        if callee.class_name() == "Map":   # n copies of its one Function
            return graph_cost(inner[0]) * callee.nnz_out() / inner[0].nnz_out()
        return graph_cost(callee)
    if op == ca.OP_MTIMES:
        return float(node.dep(1).nnz() * node.dep(2).size2())
    if op in _REDUCTIONS:
        return float(node.dep(0).nnz())
    if op in _ARITHMETIC:
        return float(node.nnz())
    if op in _COPIES:
        return COPY * node.nnz()
    return TRANSCENDENTAL * node.nnz()


class Worker:
    """One daemon thread that runs submitted calls in order (`submit` → `Job`); started on first use and, in a
    forked child (where the parent's threads do not exist), on the first use there."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._jobs: queue.SimpleQueue | None = None
        renew_after_fork(self)

    def submit(self, call: Callable[[], None]) -> Job:
        """Run ``call`` on the worker thread; `Job.wait` waits for it."""
        with self._lock:
            if self._jobs is None:
                self._jobs = queue.SimpleQueue()
                threading.Thread(target=_serve, args=(self._jobs,), name="mechloss-split-point", daemon=True).start()
            job = Job(call)
            self._jobs.put(job)
        return job

    def _after_fork(self) -> None:   # a forked child's copies: the next `submit` starts a new thread
        self._lock = threading.Lock()
        self._jobs = None


class Job:
    """A call to run on the `Worker` and its exception, if it raised one."""

    def __init__(self, call: Callable[[], None]):
        self.call = call
        self.done = threading.Event()
        self.error: BaseException | None = None

    def wait(self) -> None:
        """Return once the call has run; its exception raised here if it raised one."""
        self.done.wait()
        if self.error is not None:
            raise self.error


def _serve(jobs: queue.SimpleQueue) -> None:
    while True:
        job = jobs.get()
        try:
            job.call()
        except BaseException as err:   # handed to the caller, which raises it
            job.error = err
        job.done.set()


#: The worker of every `SplitPoint` of this process (one thread, however many models).
WORKER = Worker()


class SplitPoint:
    """The one-point model Function ``f`` evaluated as the two halves of ``plan`` (`split_plan`) on two threads
    and their combination; called like `zero_copy.ZeroCopy` of ``f`` (numpy inputs by name → numpy outputs by
    name, the same numbers). ``mode``: how the halves and the combination are built (`compiled.fast_function`).
    One call at a time (a lock: the halves' bound memory is shared); the calling thread copies the inputs into
    both halves (`ZeroCopy.load`), so the worker only runs its compiled half (without the GIL)."""

    def __init__(self, f: ca.Function, plan: SplitPlan, mode: str | bool = "auto") -> None:
        self.function = f
        self.plan = plan
        #: the two halves as called (`ZeroCopy` of their compiled Functions); half 0 runs on the worker
        self.halves = tuple(ZeroCopy(compiled_mod.fast_function(g, mode)) for g in plan.halves)
        self._combination = ZeroCopy(compiled_mod.fast_function(plan.combination, mode))
        self._inputs = [set(g.name_in()) for g in (*plan.halves, plan.combination)]
        self._rows = [list(rows) for rows in plan.raw_rows]
        self._n_raw = f.size1_out(SPLIT_OUTPUT)
        self._lock = threading.Lock()
        renew_after_fork(self)

    def _after_fork(self) -> None:
        self._lock = threading.Lock()

    @property
    def compiled(self) -> bool:
        """Whether both halves and the combination run as generated C (`compiled.fast_function` may keep the
        VM Function where a build failed)."""
        return all(call.function is not g for call, g in zip((*self.halves, self._combination),
                                                              (*self.plan.halves, self.plan.combination),
                                                              strict=True))

    def __call__(self, **args) -> dict[str, np.ndarray]:
        f = self.function
        unknown = sorted(set(args) - set(f.name_in()))
        if unknown:
            raise DataError(f"{f.name()}: no input(s) {unknown}; inputs are {f.name_in()}")
        first, second, last = ({k: v for k, v in args.items() if k in names} for names in self._inputs)
        with self._lock:           # the halves' bound memory is this object's
            self.halves[0].load(first)   # inputs copied here: the worker only runs the compiled half
            self.halves[1].load(second)
            job = WORKER.submit(self.halves[0].run)
            try:
                self.halves[1].run()
            finally:
                job.wait()
            there, here = (half.read() for half in self.halves)
        raw = np.empty((self._n_raw, 1))
        for rows, part in zip(self._rows, (there, here), strict=True):
            if rows:
                raw[rows, 0] = part[ROWS_OUTPUT][:, 0]
        found = {SPLIT_OUTPUT: raw, **there, **here, **self._combination(**last, raw=raw)}
        return {name: found[name] for name in f.name_out()}
