"""Operating-parameter NLPs: Ipopt with the exact Hessian (through the symbolic model) vs limited-memory BFGS.

``cases()`` (for ``benchmarks/run.py``): one point, oil temperature only, 180 samples — baseline the
limited-memory solve, candidate the exact-Hessian solve, same start, results compared on the optimal loss;
one point with all three variables against scipy SLSQP + finite differences (of the NLP value in CasADi's VM;
rows with it memoised and compiled), Ipopt with the sweep in the VM or compiled (`LossOptimiser(compiled=True)`:
the first run builds the library, ≈ 11-25 s); the 28-point reference map (84 variables, aggregated film/λ rows)
as one joint NLP against the point-by-point solve of the separable map, each Hessian and the compiled sweep
(run it with ``--repeat 1``: one solve takes seconds).

``python benchmarks/bench_optimisation.py [--samples N]`` solves every optimise/joint problem file of
``problems/`` once with each Hessian in the same run and prints solve time and iterations (an NLP solve
takes seconds, so one solve per variant, not the auto-ranged repeats of run.py).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import Case  # noqa: E402
from mechloss_casadi.compiled import fast_function  # noqa: E402
from mechloss_casadi.engine.spec import load_engine  # noqa: E402
from mechloss_casadi.errors import SolverError  # noqa: E402
from mechloss_casadi.model import EngineLossModel, ModelOptions  # noqa: E402
from mechloss_casadi.optimisation import CalibrationBlock, JointProblem, LossOptimiser  # noqa: E402
from mechloss_casadi.points import reference_map  # noqa: E402

HESSIANS = ("limited-memory", "exact")


def cases() -> list[Case]:
    spec = load_engine("tormos2018")
    model = EngineLossModel(spec, ModelOptions(n_samples=180))
    point = reference_map(spec).query("point_id == 'n2500_l25'").reset_index(drop=True)
    opt = LossOptimiser(model, point, free=("T_oil",))

    def solve(hessian):
        return lambda: np.array([opt.solve(hessian=hessian).objective])

    full = LossOptimiser(model, point)
    full_compiled = LossOptimiser(model, point, compiled=True)     # the first solve builds the sweep (≈ 25 s)
    rows = LossOptimiser(model, point, sharpness=None)

    compiled_value = fast_function(full.function, True)     # the NLP's value as generated C (built once, cached)

    def slsqp(memoised: bool = False, function=full.function):
        """What a competent scipy user writes: SLSQP with finite-difference gradients on the same scaled
        objective and the same aggregated constraints (g − lbg ≥ 0, ubg − g ≥ 0), same bounds and start; one
        model call per objective and per constraint evaluation, or (``memoised``) one per x, shared by both;
        ``function``: the NLP's value (x, factors) → (objective, g), CasADi's VM or compiled."""
        from scipy.optimize import minimize

        k = spec.calibration.vector()
        lower, upper = np.isfinite(full.lbg), np.isfinite(full.ubg)

        def model_call(x: tuple):
            out = function(np.array(x), k)
            return float(out[0]) / full.f_scale, np.asarray(out[1]).ravel()

        fg = functools.lru_cache(maxsize=4)(model_call) if memoised else model_call

        def constraints(x):
            g = fg(tuple(x))[1]
            return np.r_[g[lower] - full.lbg[lower], full.ubg[upper] - g[upper]]

        cons = [{"type": "ineq", "fun": constraints}]
        lbx, ubx = full.variable_bounds()
        res = minimize(lambda x: fg(tuple(x))[0], full.scaled(full.baseline_settings), method="SLSQP",
                       bounds=list(zip(lbx, ubx, strict=True)), constraints=cons, options={"ftol": 1e-10})
        return np.array([res.fun * full.f_scale])

    whole_map = LossOptimiser(model, reference_map(spec))
    map_compiled = LossOptimiser(model, reference_map(spec), compiled=True)   # the one-point case's library

    def map_solve(hessian, joint=False, opt=whole_map):
        return lambda: np.array([opt.solve(hessian=hessian, joint=joint).objective])

    return [Case("nlp_oil_1pt_180", "minimise N_fr + N_a over T_oil at n2500_l25 (180 samples, 3 aggregated "
                 "film/λ rows)", solve("limited-memory"), {"exact Hessian": solve("exact")},
                 baseline_name="limited-memory", rtol=1e-4,
                 notes=["optimum on a Stribeck kink: both stop at Ipopt's acceptable level (ACCEPTABLE_TOL)"]),
            Case("nlp_3var_1pt_180", "minimise N_fr + N_a over T_oil, p_rail, coolant flow at n2500_l25 (180 "
                 "samples)", slsqp, {"scipy SLSQP + finite differences, model call memoised per x": lambda: slsqp(True),
                     "scipy SLSQP + finite differences, compiled NLP value": lambda: slsqp(False, compiled_value),
                     "scipy SLSQP + finite differences, compiled NLP value memoised per x": lambda: slsqp(
                         True, compiled_value),
                     "Ipopt limited-memory Hessian (default), aggregated rows": lambda: np.array(
                     [full.solve().objective]),
                     "Ipopt limited-memory Hessian, aggregated rows, compiled sweep": lambda: np.array(
                     [full_compiled.solve().objective]),
                     "Ipopt exact Hessian, aggregated rows": lambda: np.array(
                     [full.solve(hessian="exact").objective]),
                     "Ipopt exact Hessian, one row per sample (3060)": lambda: np.array(
                     [rows.solve(hessian="exact").objective])},
                 baseline_name="scipy SLSQP + finite differences", rtol=1e-5,
                 notes=["same objective, constraints, bounds and start; SLSQP's gradients by forward differences "
                        "of the numeric model (what scipy does without a jac), one model call per objective and "
                        "per constraint evaluation (memoised: one per x, 2.3x fewer calls)"]),
            Case("nlp_map_28pts_180", "minimise the weighted map loss over T_oil, p_rail, coolant flow at each of "
                 "the 28 reference points (180 samples, 84 variables)", map_solve("limited-memory", joint=True),
                 {"point by point (separable), limited-memory Hessian (default)": map_solve("limited-memory"),
                  "point by point (separable), limited-memory Hessian, compiled sweep": map_solve(
                      "limited-memory", opt=map_compiled),
                  "point by point (separable), exact Hessian": map_solve("exact")},
                 baseline_name="one joint NLP, limited-memory Hessian", rtol=1e-4,
                 notes=["the absolute time of each row is the figure of issue 15 (target: ≤ 10 s)"])]


def _solve_problem(path: Path, samples: int | None, hessian: str) -> dict:
    from mechloss_casadi.bench import load_bench
    from mechloss_casadi.problems import _engine, _optimiser, bench_path, load_problem

    problem = load_problem(path)
    if samples:
        problem = problem.replace(problem=problem.problem.replace(samples=samples))
    spec = _engine(problem, path.parent)
    opt = _optimiser(problem, spec, lambda _m: None)
    start = time.perf_counter()
    try:
        if problem.problem.kind == "joint":
            bench, _ = load_bench(bench_path(problem.bench.data, path.parent), spec.geometry, opt.model.grid)
            joint = JointProblem(opt, CalibrationBlock.from_bench(opt.model, bench))
            res = joint.solve(problem.joint.delta, hessian).low
        else:
            res = opt.solve(hessian=hessian)
        iterations, status, objective = res.iterations, res.status, res.objective
    except SolverError as exc:       # reported as a row: the exact Hessian can fail on the kinked objective
        iterations, status, objective = exc.stats.get("iter_count", -1), f"FAILED {exc.status}", float("nan")
    return {"problem": path.name, "hessian": hessian, "wall_s": time.perf_counter() - start,
            "iterations": iterations, "status": status, "objective_W": objective}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=None, help="override the problem files' samples")
    args = parser.parse_args(argv)
    from mechloss_casadi.problems import load_problem

    print("| problem | hessian | wall [s] | iterations | status | optimum [W] |")
    print("|---|---|---|---|---|---|")
    for path in sorted((ROOT / "problems").glob("*.toml")):
        if "sweep" in tomllib.loads(path.read_text()) or load_problem(path).problem.kind not in ("optimise", "joint"):
            continue
        for hessian in HESSIANS:
            r = _solve_problem(path, args.samples, hessian)
            print(f"| {r['problem']} | {r['hessian']} | {r['wall_s']:.1f} | {r['iterations']} | {r['status']} | "
                  f"{r['objective_W']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
