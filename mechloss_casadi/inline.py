"""A Function's outputs as one MX graph: every nested call of an MX Function inlined, other calls kept.

Why: the derivative of an MX call node is the callee's ``forward``/``reverse`` Function, and that Function
recomputes the callee's whole primal (here the model's Newton solve of its implicit equations) before its
tangents. ``cycle_losses`` calls ``engine_system``, which calls its rootfinder and ``engine_system_outputs``:
differentiating the call evaluates the model two or three times. In one flat graph the value and the
derivative share every intermediate, and the rootfinder's forward derivative linearises at the root the
value already found (implicit function theorem; no second solve). Measured (tormos2018, one point, 180
samples, 3 free parameters, benchmarks/README.md): value + Jacobian 4.1 ms through the call, 1.6 ms flat,
the value alone 1.1 ms; the numbers are identical.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca


def inlined_outputs(f: ca.Function, args: Mapping[str, ca.MX]) -> dict[str, ca.MX]:
    """Outputs of ``f`` at the MX ``args`` (by input name; an omitted input takes ``f``'s default) with every
    call of an MX Function inside ``f`` inlined, recursively; calls of other Functions (rootfinders, maps,
    compiled code) stay call nodes."""
    outs = f.call(dict(args), True, False)
    names = list(outs)
    exprs = [outs[n] for n in names]
    while True:
        node = _first_mx_call(exprs)
        if node is None:
            return dict(zip(names, exprs, strict=True))
        callee = node.which_function()
        body = callee.call([node.dep(i) for i in range(node.n_dep())], True, False)
        old = [node.get_output(i) for i in range(callee.n_out())]
        exprs = ca.graph_substitute(exprs, old, body)


def _first_mx_call(exprs: list[ca.MX]) -> ca.MX | None:
    """The first call node of an MX Function in the graph of ``exprs`` (None when there is none)."""
    graph = ca.Function("inline_scan", ca.symvar(ca.veccat(*exprs)), exprs, {"allow_free": True})
    for k in range(graph.n_instructions()):
        if graph.instruction_id(k) == ca.OP_CALL:
            node = graph.instruction_MX(k)
            if node.which_function().class_name() == "MXFunction":
                return node
    return None
