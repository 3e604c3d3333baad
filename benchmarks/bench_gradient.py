"""Cost of the full design gradient: ∂N_total/∂θ w.r.t. every freeable engine parameter by reverse AD.

- ``gradient_all_params_1pt_720``, ``gradient_all_params_map_28_720``: baseline one evaluation of
  ``cycle_losses`` (N_total) of the model with every freeable parameter free, candidate the same call that
  also returns the whole gradient (one reverse sweep, `Function.factory` ``jac:N_total:params``); compared
  on N_total. The ratio is what the gradient costs in evaluations (target ≤ 5).
- ``gradient_vs_central_differences_1pt_720``: baseline the gradient by central differences (2 evaluations
  per parameter, relative step 1e-5, what a user without AD computes), candidate reverse AD; compared on
  the elasticity θ/N·∂N/∂θ of each parameter, each on its own scale.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import Case  # noqa: E402
from mechloss_casadi.engine.spec import load_engine  # noqa: E402
from mechloss_casadi.model import EngineLossModel, ModelOptions  # noqa: E402
from mechloss_casadi.points import reference_map  # noqa: E402

#: relative step of the central differences (absolute 1e-5·scale where a parameter is 0)
FD_STEP = 1e-5


class _Setup:
    """The model with every freeable parameter free and its Functions, built in the first (untimed) call."""

    def __init__(self):
        self._built = None

    def __call__(self):
        if self._built is None:
            spec = load_engine("tormos2018")
            table = EngineLossModel(spec, ModelOptions(n_samples=720)).parameters
            free = tuple(table.loc[table["freeable"], "key"])
            model = EngineLossModel(spec, ModelOptions(n_samples=720), free=free)
            f = model.function
            grad = f.factory("gradient", f.name_in(), ["N_total", "jac:N_total:params"])
            grid = reference_map(spec)
            one = grid[grid["point_id"] == "n2000_l100"].reset_index(drop=True)
            self._built = {"model": model, "f": f, "grad": grad, "theta": model.params_nominal.copy(),
                           "one": model.arguments(one)[0], "map": model.arguments(grid)[0], "k": len(free)}
        return self._built


SETUP = _Setup()


def _value(where: str):
    def run():
        s = SETUP()
        f = s["f"] if where == "one" else s["model"].mapped(28)
        return np.asarray(f(**s[where])["N_total"]).ravel()
    return run


def _value_and_gradient(where: str):
    def run():
        s = SETUP()
        g = s["grad"] if where == "one" else s["grad"].map(28, "thread", 2)
        return np.asarray(g(**s[where])["N_total"]).ravel()
    return run


def _elasticities_ad():
    s = SETUP()
    out = s["grad"](**s["one"])
    n = float(out["N_total"])
    return s["theta"] * np.asarray(out["jac_N_total_params"]).ravel() / n


def _elasticities_fd():
    s = SETUP()
    args, theta = dict(s["one"]), s["theta"]
    n = float(s["f"](**args)["N_total"])
    steps = FD_STEP * np.where(theta != 0.0, np.abs(theta), 1e-3)
    grad = np.empty(len(theta))
    for i, h in enumerate(steps):
        up, down = theta.copy(), theta.copy()
        up[i] += h
        down[i] -= h
        grad[i] = (float(s["f"](**{**args, "params": up})["N_total"]) -
                   float(s["f"](**{**args, "params": down})["N_total"])) / (2 * h)
    return theta * grad / n


def cases() -> list[Case]:
    return [
        Case("gradient_all_params_1pt_720", "N_total and its gradient w.r.t. every freeable parameter at "
             "n2000_l100 (720 samples, 4 cylinders)", _value("one"),
             {"reverse AD: value + full gradient": _value_and_gradient("one")},
             baseline_name="one evaluation of cycle_losses", rtol=1e-12),
        Case("gradient_all_params_map_28_720", "the same over the 28 map points (thread map, 2 threads)",
             _value("map"), {"reverse AD: value + full gradient": _value_and_gradient("map")},
             baseline_name="one evaluation of the mapped cycle_losses", rtol=1e-12),
        Case("gradient_vs_central_differences_1pt_720", "elasticities θ/N·∂N/∂θ of every freeable parameter at "
             "n2000_l100", _elasticities_fd, {"reverse AD (one sweep)": _elasticities_ad},
             baseline_name=f"central differences, relative step {FD_STEP:g}", rtol=1e-5,
             notes=["each parameter's elasticity is one output, checked on its own scale"]),
    ]
