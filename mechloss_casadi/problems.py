"""Declarative problem files (TOML) and their runner: ``mechloss solve FILE [--out DIR]``.

A problem file has a ``[problem]`` table (``kind``, engine, grid, Hessian) and, depending on the kind,
``[points]`` (reference-map point ids or speeds × loads, optional weights and the weighting's source),
``[variables]`` (free and shared decision variables; ``design``: engine parameters optimised with them),
``[limits]`` (`optimisation.OptimisationLimits`),
``[bench]`` (data set for calibration and the joint problem) and ``[joint]`` (δ of the ε-constraint),
``[follower]`` (load of the tappet → roller prediction). Every table is a `schema.Section`: unknown keys and
out-of-range values raise `SpecError` naming the key. Kinds:

- ``calibrate``: [T18 Eq. 65] on bench data (`run.run_calibration`).
- ``optimise``: minimise N_fr + N_a at the points (per-point or shared variables).
- ``joint``: calibrate + optimise in one NLP, with the savings band for δ > 0.
- ``follower``: the flat tappet → roller follower prediction of [T18 §6.2, Fig 19] with the spec's constants.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from .channels import file_range
from .errors import SpecError
from .files import read_toml
from .optimisation import VARIABLES, OptimisationLimits
from .schema import Section, param
from .units import from_si

KINDS = ("calibrate", "optimise", "joint", "follower")


@dataclass(frozen=True)
class ProblemHeader(Section):
    """``[problem]``: what to solve, on which engine and grid."""

    table = "problem"

    kind: str = param("kind", choices=KINDS, doc="problem kind")
    title: str = param("title", "", doc="free text for the report")
    engine: str = param("engine", "tormos2018", doc="built-in engine name or engine TOML path (relative to the "
                                                    "problem file)")
    samples: int = param("samples", 360, ge=36, le=2880, doc="crank-angle samples per cycle",
                         source="360 (2 °CA): the optimum moves < 0.5 K against 720 samples, half the cost")
    hessian: str | None = param("hessian", None, choices=("exact", "limited-memory", "gauss-newton"),
                                doc="Ipopt Hessian (exact: through the symbolic model; gauss-newton: calibrate "
                                    "only). Default: gauss-newton for calibrate, limited-memory otherwise")

    def __post_init__(self):
        if self.hessian == "gauss-newton" and self.kind != "calibrate":
            raise SpecError(f"[problem] hessian = 'gauss-newton' is for kind = 'calibrate' (a least-squares fit), "
                            f"not {self.kind!r}: use 'exact' or 'limited-memory'")

    @property
    def solver_hessian(self) -> str:
        """The Hessian Ipopt uses for this kind: the given one or the kind's default."""
        return self.hessian or ("gauss-newton" if self.kind == "calibrate" else "limited-memory")
    coolant_pump: str = param("coolant_pump", "spec", choices=("spec", "electric"),
                              doc="'electric': set coolant_pump.mode = 'electric' for this problem")


@dataclass(frozen=True)
class PointsSection(Section):
    """``[points]``: operating points, either reference-map ids or speeds × loads lists, with weights."""

    table = "points"

    ids: tuple[str, ...] | None = param("ids", None, doc="point ids of the reference map (e.g. 'n2500_l25'); "
                                        "['all'] for the whole map")
    speeds: tuple[float, ...] | None = param("speeds_rpm", None, gt=0.0, plausible=file_range("speed", "rpm"),
                                        doc="speeds of explicit points")
    loads: tuple[float, ...] | None = param("loads_pct", None, gt=0.0, le=100.0, doc="loads of explicit points")
    weights: tuple[float, ...] | None = param("weights", None, ge=0.0, doc="objective weights (default 1)")
    weighting_source: str = param("weighting_source", "", doc="where the weights come from")

    def __post_init__(self):
        if self.ids is not None and self.speeds is not None:
            raise SpecError("[points]: give either ids or speeds_rpm + loads_pct, not both")
        if self.ids is None and self.speeds is None:
            return
        if self.speeds is not None and (self.loads is None or len(self.loads) != len(self.speeds)):
            raise SpecError(f"[points].loads_pct: need one load per speed ({len(self.speeds)})")
        n = len(self.ids if self.ids is not None else self.speeds)
        if self.weights is not None and len(self.weights) != n and self.ids != ("all",):
            raise SpecError(f"[points].weights: {len(self.weights)} values for {n} points")


@dataclass(frozen=True)
class VariablesSection(Section):
    """``[variables]``: decision variables and those shared by all points."""

    table = "variables"

    free: tuple[str, ...] = param("free", VARIABLES, choices=None, doc=f"subset of {list(VARIABLES)}")
    shared: tuple[str, ...] | None = param("shared", None, doc="free variables with one value for all points")
    design: tuple[str, ...] | None = param("design", None, doc="engine parameters (TOML key paths, e.g. "
                                    "'bearings.rod_clearance_ratio_1') optimised with the operating variables, "
                                    "one value for all points (EngineLossModel.parameters lists the freeable keys)")
    design_lower: tuple[float, ...] | None = param("design_lower", None, doc="lower bound of each design "
                                                   "parameter in its key's TOML unit (default: schema range)")
    design_upper: tuple[float, ...] | None = param("design_upper", None, doc="upper bound of each design "
                                                   "parameter in its key's TOML unit (default: schema range)")

    def __post_init__(self):
        bad = sorted(set(self.free) - set(VARIABLES)) + sorted(set(self.shared or ()) - set(self.free))
        if bad:
            raise SpecError(f"[variables]: {bad} not allowed; free ⊆ {list(VARIABLES)}, shared ⊆ free")
        for name in ("design_lower", "design_upper"):
            given = getattr(self, name)
            if given is not None and len(given) != len(self.design or ()):
                raise SpecError(f"[variables].{name}: {len(given)} values for {len(self.design or ())} design "
                                "parameters")

    def design_bounds(self, spec) -> dict[str, tuple[float, float]]:
        """SI bounds of the design parameters given in the file ({} for the schema's plausible range)."""
        from .parameters import select

        out = {}
        for i, p in enumerate(select(spec, self.design or ())):
            lo, hi = p.search_bounds
            if self.design_lower is not None:
                lo = p.from_key_unit(self.design_lower[i])
            if self.design_upper is not None:
                hi = p.from_key_unit(self.design_upper[i])
            out[p.key] = (lo, hi)
        return out


@dataclass(frozen=True)
class BenchSection(Section):
    """``[bench]``: bench data of the calibration (a shipped data set name or a directory path)."""

    table = "bench"

    data: str = param("data", "virtual_pnh_b", doc="shipped data set (mechloss_casadi/data/bench/) or a path")


@dataclass(frozen=True)
class JointSection(Section):
    """``[joint]``: tolerance of the ε-constraint misfit(k) ≤ (1 + δ)·misfit* (docs/design.md §5)."""

    table = "joint"

    delta: float = param("delta", 0.05, ge=0.0, le=10.0, doc="relative misfit tolerance δ")


@dataclass(frozen=True)
class FollowerSection(Section):
    """``[follower]``: load of the tappet → roller prediction."""

    table = "follower"

    load: float = param("load_pct", 100.0, gt=0.0, le=100.0, doc="load of the map row compared")


@dataclass(frozen=True)
class ProblemFile(Section):
    """A whole problem file."""

    table = "problem_file"

    problem: ProblemHeader = param("problem", doc="[problem]")
    points: PointsSection = param("points", {}, doc="[points]")
    variables: VariablesSection = param("variables", {}, doc="[variables]")
    limits: OptimisationLimits = param("limits", {}, doc="[limits]")
    bench: BenchSection = param("bench", {}, doc="[bench]")
    joint: JointSection = param("joint", {}, doc="[joint]")
    follower: FollowerSection = param("follower", {}, doc="[follower]")

    def __post_init__(self):
        if self.problem.kind in ("optimise", "joint") and self.points.ids is None and self.points.speeds is None:
            raise SpecError(f"[points]: ids or speeds_rpm + loads_pct required for kind = {self.problem.kind!r}")


def load_problem(path: str | Path) -> ProblemFile:
    """Parse and validate a problem file."""
    path = Path(path)
    table = read_toml(path, "problem file", SpecError)
    if "sweep" in table and "problem" not in table:
        raise SpecError(f"{path.name}: a sweep file (it has a [sweep] table); run it with "
                        f"`mechloss sweep {path} --out DIR`")
    return ProblemFile.from_table(table, path.name)


def _engine(problem: ProblemFile, base: Path):
    from .engine.spec import BUILTIN_ENGINES, load_engine

    name = problem.problem.engine
    spec = load_engine(name if name in BUILTIN_ENGINES else base / name)
    if problem.problem.coolant_pump == "electric":
        spec = spec.replace(coolant_pump=spec.coolant_pump.replace(mode="electric"))
    return spec


def _points(section: PointsSection, spec) -> tuple[pd.DataFrame, np.ndarray]:
    from .points import points_from_frame, reference_map

    if section.ids is not None:
        ref = reference_map(spec).set_index("point_id")
        if section.ids == ("all",):
            section = section.replace(ids=tuple(ref.index))
        missing = [i for i in section.ids if i not in ref.index]
        if missing:
            raise SpecError(f"[points].ids: {missing} not in the reference map ({list(ref.index)})")
        points = ref.loc[list(section.ids)].reset_index()
    else:
        frame = pd.DataFrame({"speed_rpm": from_si(np.asarray(section.speeds), "rpm"),
                              "load_pct": 100.0 * np.asarray(section.loads)})      # the section holds SI
        frame.insert(0, "point_id", [f"n{s:.0f}_l{lo:.0f}" for s, lo in zip(frame["speed_rpm"], frame["load_pct"],
                                                                            strict=True)])
        points = points_from_frame(frame, spec)
    weights = np.ones(len(points)) if section.weights is None else np.asarray(section.weights, float)
    return points, weights


def bench_path(name: str, base: Path) -> Path:
    """A shipped bench data set by name, else a directory relative to the problem file."""
    shipped = Path(str(resources.files("mechloss_casadi").joinpath("data", "bench", name)))
    path = shipped if shipped.is_dir() else (base / name)
    if not path.is_dir():
        raise SpecError(f"[bench].data = {name!r}: neither a shipped data set nor a directory")
    return path


def run_problem(path: str | Path, out: str | Path, progress: Callable[[str], None] | None = None,
                force: bool = False) -> str:
    """Solve the problem file ``path`` and write the results folder ``out``; returns a one-line summary."""
    from .report import check_target, results_folder

    check_target(out, force)
    say = progress or (lambda _m: None)
    path = Path(path)
    problem = load_problem(path)
    spec = _engine(problem, path.parent)
    kind = problem.problem.kind
    if kind == "calibrate":
        from .run import run_calibration

        return run_calibration(bench_path(problem.bench.data, path.parent), spec, out,
                               hessian=problem.problem.solver_hessian, n_samples=problem.problem.samples,
                               progress=say, force=force)
    with results_folder(out, force) as folder:
        (folder / "problem.toml").write_text(path.read_text("utf-8"), encoding="utf-8")
        runner = {"optimise": _run_optimise, "joint": _run_joint, "follower": _run_follower}[kind]
        summary, sections = runner(problem, spec, path.parent, folder, say)
        title = problem.problem.title or path.stem
        (folder / "report.md").write_text(f"# {title}\n\nProblem file: `{path.name}` (kind `{kind}`, engine "
                                          f"`{spec.name}`, {problem.problem.samples} samples per cycle)\n\n"
                                          f"{summary}\n\n" + "\n\n".join(sections) + "\n", encoding="utf-8")
    return summary


def _optimiser(problem: ProblemFile, spec, say):
    from .model import EngineLossModel, ModelOptions
    from .optimisation import LossOptimiser

    points, weights = _points(problem.points, spec)
    say(f"building the model ({problem.problem.samples} samples) and traces of {len(points)} point(s)")
    v = problem.variables
    model = EngineLossModel(spec, ModelOptions(n_samples=problem.problem.samples), free=v.design or ())
    return LossOptimiser(model, points, limits=problem.limits, free=v.free, shared=v.shared or (), weights=weights,
                         design=v.design or (), design_bounds=v.design_bounds(spec))


#: SI units of the optimal-settings table's SI columns in settings.csv (beside their engineering-unit twins)
_SETTINGS_UNITS = {f"{name}{base}": f"{name}{base}_{unit}" for name, unit in
                   (("T_oil", "K"), ("p_rail", "Pa"), ("coolant_flow", "m3_per_s")) for base in ("", "_base")}


def _result_sections(res, opt, folder: Path, weighting: str) -> list[str]:
    """CSV/TOML files, plots and report sections of one optimisation result."""
    from .plots.optimisation import plot_oil_curve, plot_savings_map, plot_settings_map
    from .report import markdown_table, save_figure, write_csv

    write_csv(res.settings.rename(columns=_SETTINGS_UNITS), folder / "settings.csv")
    write_csv(res.losses.rename(columns={"N_opt": "N_opt_W", "N_base": "N_base_W", "saving": "saving_W"}),
              folder / "losses.csv")
    write_csv(res.constraints, folder / "constraints.csv")
    write_csv(res.bounds, folder / "bounds.csv")
    if len(res.design):
        write_csv(res.design, folder / "design.csv")
    lines = [f"objective_W = {res.objective!r}", f"baseline_W = {res.baseline!r}", f'status = "{res.status}"',
             f"iterations = {res.iterations}", f"solve_time_s = {res.solve_time!r}",
             "active_set = [" + ", ".join(f'"{a}"' for a in res.active_set) + "]"]
    (folder / "results.toml").write_text("[optimum]\n" + "\n".join(lines) + "\n", encoding="utf-8")
    points = opt.points.assign(speed_rpm=opt.points["speed"] * 30 / np.pi, load_pct=100 * opt.points["load"])
    save_figure(plot_settings_map(res, points), folder / "settings.png")
    save_figure(plot_savings_map(res, points), folder / "savings.png")
    if "T_oil" in opt.free:
        save_figure(plot_oil_curve(opt, res), folder / "oil_temperature_curve.png")
    prices = res.constraints[res.constraints["active"]][["name", "point_id", "limit_display", "unit",
                                                          "shadow_price", "shadow_unit"]]
    bounds = res.bounds[res.bounds["active"]][["variable", "point_id", "side", "shadow_price", "shadow_unit"]]
    settings = res.settings[["point_id", "weight", "T_oil_degC", "p_rail_bar", "coolant_flow_lpm"]]
    return [f"Ipopt: {res.status}, {res.iterations} iterations, {res.solve_time:.2f} s. Weighted losses "
            f"{res.baseline:.1f} W → {res.objective:.1f} W (saving {res.baseline - res.objective:.1f} W, "
            f"{100 * (1 - res.objective / res.baseline):.2f} %).",
            (f"Weights: {weighting}" if weighting else ""),
            "## Optimal settings\n\n" + markdown_table(settings, ".4g", index=False),
            *(["## Design parameters (one value for all points; unit as in the TOML)\n\n" +
               markdown_table(res.design, ".5g", index=False)] if len(res.design) else []),
            "## Losses\n\n" + markdown_table(res.losses, ".4g", index=False),
            "## Shadow prices of the active constraints (dN*/d limit of the weighted objective)\n\n" +
            (markdown_table(prices, ".4g", index=False) if len(prices) else "none active"),
            "## Active bounds\n\n" + (markdown_table(bounds, ".4g", index=False) if len(bounds) else "none"),
            "Traces: each point's nominal synthetic cylinder pressure (rail pressure moves it only weakly)."]


#: Ipopt options that print one iteration line (iteration, objective, primal and dual infeasibility) at most
#: every 2 s, so a long solve shows its progress
IPOPT_PROGRESS = {"print_level": 5, "print_frequency_time": 2.0}


def _run_optimise(problem, spec, base, folder, say):
    opt = _optimiser(problem, spec, say)
    if opt.separable:
        say(f"solving the operating-parameter NLP point by point ({len(opt.points)} independent points)")
    else:
        say("solving the operating-parameter NLP (Ipopt's iteration line at most every 2 s: iter, objective "
            "(scaled), inf_pr = constraint violation, inf_du = dual infeasibility)")
    res = opt.solve(hessian=problem.problem.solver_hessian, ipopt=None if opt.separable else IPOPT_PROGRESS,
                    progress=say)
    summary = (f"optimum {res.objective:.1f} W vs baseline {res.baseline:.1f} W ({res.status}, {res.iterations} "
               f"iterations); active: {', '.join(res.active_set) or 'none'}")
    return summary, _result_sections(res, opt, folder, problem.points.weighting_source)


def _run_joint(problem, spec, base, folder, say):
    from .bench import load_bench
    from .optimisation import JointProblem
    from .report import markdown_table, write_csv

    opt = _optimiser(problem, spec, say)
    say("loading the bench data and evaluating the model at the bench points")
    bench, _meta = load_bench(bench_path(problem.bench.data, base), spec.geometry, opt.model.grid,
                              absent=spec.absent_inputs())
    from .optimisation import CalibrationBlock

    block = CalibrationBlock.from_bench(opt.model, bench)
    say(f"joint NLP, δ = {problem.joint.delta:g}")
    res = JointProblem(opt, block).solve(problem.joint.delta, hessian=problem.problem.solver_hessian)
    band = res.band()
    write_csv(band, folder / "band.csv")
    from .calibration import fit_factors

    fit = fit_factors(block.raw, block.speed, block.measured, block.sigma, base=spec.calibration)
    constants = pd.DataFrame({"factor": list(block.free), "k_star": res.k_star,
                              "calibration_module": [fit.value(n) for n in block.free], "k_low": res.k_low,
                              "k_high": res.k_high})
    write_csv(constants, folder / "constants.csv")
    sections = _result_sections(res.sequential, opt, folder, problem.points.weighting_source)
    sections.insert(0, "## Savings band\n\n" + markdown_table(band, ".5g", index=False) +
                    f"\n\nmisfit* = {res.misfit_star:.6g}; misfit at low/high ends = {res.misfit_low:.6g} / "
                    f"{res.misfit_high:.6g} (limit {(1 + res.delta) * res.misfit_star:.6g}); upper bound of the "
                    f"highest optimised loss {res.high_upper_bound:.2f} W. k_star: closed-form least squares of the "
                    f"ε-constraint; calibration_module: `calibration.fit_factors` (Ipopt, {fit.status}).\n\n" +
                    markdown_table(constants, ".5g", index=False))
    summary = (f"sequential optimum {res.sequential.objective:.1f} W; band over constants with misfit ≤ "
               f"(1+{res.delta:g})·misfit*: {res.low.objective:.1f} … {res.high.objective:.1f} W")
    return summary, sections


def _run_follower(problem, spec, base, folder, say):
    from .report import markdown_table, write_csv
    from .studies import follower_study

    say("tappet → roller prediction over the map row")
    table = follower_study(spec, load=problem.follower.load, n_samples=problem.problem.samples)  # SI: fraction
    write_csv(table, folder / "follower.csv")
    summary = (f"roller follower reduces valve-train friction by {table['reduction_pct'].min():.1f}–"
               f"{table['reduction_pct'].max():.1f} % at {100 * problem.follower.load:g} % load "
               f"(constants: {spec.calibration.source})")
    return summary, ["## Flat tappet → roller follower [T18 §6.2, Fig 19]\n\n" +
                     markdown_table(table, ".4g", index=False)]
