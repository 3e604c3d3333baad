"""The command drivers and their reports: the main job (engine-map and rolling-follower studies), the
evaluation of a user's points file, the calibrations on bench data (Eq 65 factors; any parameter set), the
design sensitivities and the virtual bench, each written to a results folder. The numerics live in their
modules (`studies`, `calibration`, `identification`, `sensitivity`, `virtual_bench`); this module only drives
them and formats what they return."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .baselines import chen_flynn_table
from .bench import load_bench
from .calibration import FREE, CalibrationOptions, CalibrationResult, CalibrationWarning, calibrate
from .cycle import CycleGrid
from .engine.point_traces import TraceOptions, point_traces
from .engine.pressure import map_summary
from .engine.spec import EngineSpec, key_rows
from .errors import DataError, SolverError
from .identification import bench_observations, fit_parameters, profile_interval
from .model import EngineLossModel, ModelOptions
from .points import read_points
from .report import check_target, markdown_table, results_folder, save_figure, si_column_names, write_csv
from .sensitivity import ranked, sensitivity
from .studies import (
    baseline_comparison,
    chen_flynn_of_map,
    follower_study,
    map_study,
    point_diagnostics,
    pure_physics,
    share_summary,
    tidy_results,
)
from .units import from_si


def _quiet(_message: str) -> None:
    return None


def _degrees_text(angles) -> str:
    return "-".join(f"{math.degrees(a):g}" for a in angles)


def describe_engine(spec: EngineSpec, origins: dict[str, str] | None = None) -> str:
    """A short markdown description of the engine's main data (units at this edge); with ``origins`` (from
    `load_engine_with_origins`) also every key with its value, unit and where the value came from."""
    g = spec.geometry
    b = spec.bearings.resolved(g.bore, g.cylinders, g.crank_throws)
    layout = "inline" if g.layout == "inline" else (f"{math.degrees(g.bank_angle):g}° V, {g.crank_pins} crank pins, "
                                                    f"pin angles {_degrees_text(g.crank_pin_angles)}°")
    rows = [
        ("engine", spec.name), ("bore × stroke [mm]", f"{g.bore * 1e3:g} × {g.stroke * 1e3:g}"),
        ("rod length [mm]", f"{g.rod_length * 1e3:g}"), ("compression ratio", f"{g.compression_ratio:g}"),
        ("cylinders / firing order", f"{g.cylinders} / {'-'.join(map(str, g.firing_order))}"),
        ("layout / firing angles [°CA]", f"{layout} / {_degrees_text(g.firing_angles)}"),
        ("displacement [cm³]", f"{g.displacement * 1e6:.0f}"),
        ("rod bearing D × L × c", f"{b.rod.diameter * 1e3:.1f} mm × {b.rod.length * 1e3:.1f} mm × "
                                  f"{b.rod.clearance * 1e6:.0f} µm"),
        ("main bearing D × L × c", f"{b.main.diameter * 1e3:.1f} mm × {b.main.length * 1e3:.1f} mm × "
                                   f"{b.main.clearance * 1e6:.0f} µm ({b.n_main} bearings)"),
        ("follower", spec.valvetrain.follower), ("oil", spec.lubricant.oil),
        ("calibration", spec.calibration.source),
    ]
    text = markdown_table(pd.DataFrame(rows, columns=["item", "value"]), index=False)
    if origins is None:
        return text
    keys = pd.DataFrame(key_rows(spec, origins))
    keys["value"] = keys["value"].map(_key_value_text)
    return f"{text}\n\n## Every key (value in the key's unit; from: file, inherited engine or default)\n\n" + \
        markdown_table(keys.rename(columns={"origin": "from"}), index=False)


def _key_value_text(value) -> str:
    if value is None:
        return "(derived)"
    if isinstance(value, list | tuple):
        return ", ".join(_key_value_text(v) for v in value)
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _write_map_outputs(folder: Path, wide: pd.DataFrame, tidy: pd.DataFrame, spec: EngineSpec) -> None:
    """CSVs and plots of the map study; the plots say which Eq 65 factors their values include."""
    from .plots.maps import plot_breakdown, plot_component_map

    write_csv(tidy, folder / "map_components.csv")
    write_csv(si_column_names(wide), folder / "map_points_SI.csv")
    factors = f"with the engine's Eq 65 factors: {spec.calibration.source}"
    for c in tidy["component"].unique():   # the components this engine has
        for quantity in ("power_kW", "fuel_energy_pct"):
            save_figure(plot_component_map(tidy, c, quantity, factors=factors), folder / f"map_{c}_{quantity}.png")
    save_figure(plot_breakdown(tidy, factors="with the engine's Eq 65 factors"), folder / "breakdown.png")


def _write_diagnostic_plots(folder: Path, spec: EngineSpec, n_samples: int) -> None:
    """Stribeck curve, bearing film and orbit, cam forces at 2000 rpm full load ([T18 Figs 1, 19])."""
    from .plots.bearing import plot_bearing_orbit, plot_eccentricity_film
    from .plots.cam import plot_cam_traces
    from .plots.stribeck import plot_stribeck

    d = point_diagnostics(spec, 2000.0, 1.0, n_samples)
    top = d["piston"].rings["top"]
    save_figure(plot_stribeck(spec.piston, top.duty[:, 0], top.friction_coefficient[:, 0],
                              label="top ring, cylinder 1, 2000 rpm full load"), folder / "stribeck_top_ring.png")
    rod = spec.bearings.resolved(spec.geometry.bore, spec.geometry.cylinders).rod
    point = f"{spec.name}, 2000 rpm, full load"
    axes = plot_eccentricity_film(d["grid"].alpha, d["rod"], labels=[f"rod {k + 1}" for k in range(
        spec.geometry.cylinders)], eps_max=spec.bearings.eps_max, clearance=rod.clearance,
        title=f"connecting-rod bearings: {point}")
    save_figure(axes[0], folder / "bearing_film_rod.png")
    save_figure(plot_bearing_orbit(d["rod"].eps[:, 0], d["rod_load_angle"][:, 0], d["rod"].attitude[:, 0],
                                   eps_max=spec.bearings.eps_max, label="rod bearing 1",
                                   title=f"rod bearing 1 journal orbit (radius ε): {point}"),
                folder / "bearing_orbit_rod1.png")
    save_figure(plot_cam_traces(d["valvetrain"], "exhaust", 0), folder / "cam_exhaust_forces.png")


def _totals(wide: pd.DataFrame, spec: EngineSpec) -> pd.DataFrame:
    g = spec.geometry
    cycles = wide["speed"] / (2.0 * math.pi) * 2.0 / g.strokes
    return pd.DataFrame({
        "speed_rpm": from_si(wide["speed"].to_numpy(), "rpm"), "load_pct": 100.0 * wide["load"],
        "T_oil_degC": from_si(wide["T_oil"].to_numpy(), "degC"), "N_fr_kW": wide["N_fr"] / 1e3,
        "N_a_kW": wide["N_a"] / 1e3, "total_kW": wide["N_total"] / 1e3,
        "total_fmep_bar": wide["N_total"] / (g.displacement * cycles) / 1e5,
        "total_fuel_pct": 100.0 * wide["N_total"] / (wide["fuel"] * spec.lower_heating_value),
    })


def run_reference_study(spec: EngineSpec, out: Path, n_samples: int = 720,
                        progress: Callable[[str], None] = _quiet, force: bool = False) -> str:
    """Run both studies of [T18 §6] on ``spec`` and write ``out`` (CSV, PNG, summary.md); return the summary.
    ``force``: see `report.check_target` (checked before the studies run, and again when writing)."""
    check_target(out, force)
    progress(f"engine {spec.name}: {spec.geometry.cylinders} cylinders, {spec.geometry.displacement * 1e6:.0f} cm³")
    op = spec.operation
    traces = map_summary(spec.geometry, spec.combustion, spec.full_load, from_si(np.asarray(op.map_speeds), "rpm"),
                         np.asarray(op.map_loads))
    progress(f"synthetic pressure traces: p_max {traces['p_max_bar'].min():.0f}-{traces['p_max_bar'].max():.0f} "
             f"bar, IMEP {traces['imep_bar'].min():.1f}-{traces['imep_bar'].max():.1f} bar")
    progress(f"building the symbolic model ({n_samples} samples per cycle)")
    model = EngineLossModel(spec, ModelOptions(n_samples=n_samples))
    progress(f"evaluating the engine map ({len(op.map_speeds) * len(op.map_loads)} points)")
    wide, tidy = map_study(spec, model)
    progress("rolling-follower study")
    follower = follower_study(spec, n_samples=n_samples)
    shares = share_summary(tidy)
    shares_physics = share_summary(tidy_results(pure_physics(wide), spec))
    baseline = baseline_comparison(spec, wide)
    chen_flynn = chen_flynn_of_map(spec, wide)
    cf_table = chen_flynn_table(chen_flynn, from_si(np.asarray(op.map_speeds), "rpm"),
                                np.arange(40.0, 181.0, 20.0), spec.geometry.stroke)
    cf_text = (f"FMEP = {chen_flynn.a / 1e5:.4g} bar + {chen_flynn.b:.4g}·p_max + {chen_flynn.c / 1e5:.4g} bar·s/m·c_m "
               f"+ {chen_flynn.d / 1e5:.4g} bar·s²/m²·c_m² (R² = {chen_flynn.r_squared:.4f}, RMSE "
               f"{chen_flynn.rmse / 1e5:.3g} bar)")
    summary = "\n\n".join([
        f"# mechloss results: {spec.name}", describe_engine(spec),
        "## Synthetic cylinder pressure over the map", markdown_table(traces, index=False),
        "## Share of N_fr + N_a per component over the map (paper bands from [T18 §5])",
        f"With the engine's calibration factors ({spec.calibration.source}):", markdown_table(shares),
        "Pure physics (every factor of Eq 65 = 1):", markdown_table(shares_physics),
        "## Totals per point", markdown_table(_totals(wide, spec), index=False),
        "## Rolling follower vs flat tappet at full load ([T18 Fig 19]: about -50 % low speed, -70 % high)",
        markdown_table(follower, index=False),
        "## Total FMEP beside the Patton-Nitschke-Heywood / Sandoval-Heywood correlation (SAE 890836, "
        f"2003-01-0725), same geometry, viscosity and boost: ratio {baseline['fmep_ratio_1'].min():.2f}-"
        f"{baseline['fmep_ratio_1'].max():.2f} (mean {baseline['fmep_ratio_1'].mean():.2f})",
        markdown_table(baseline, index=False),
        "## Chen-Flynn fit of the map (for 1-D engine codes: chen_flynn_fmep_table.csv)", cf_text,
    ])
    with results_folder(out, force) as folder:
        progress(f"writing {out}")
        _write_map_outputs(folder, wide, tidy, spec)
        _write_diagnostic_plots(folder, spec, n_samples)
        write_csv(traces, folder / "pressure_traces_summary.csv")
        write_csv(follower, folder / "follower_study.csv")
        write_csv(baseline, folder / "baseline_pnh_comparison.csv")
        write_csv(cf_table, folder / "chen_flynn_fmep_table.csv")
        from .plots.maps import plot_follower_study

        save_figure(plot_follower_study(follower), folder / "follower_study.png")
        (folder / "summary.md").write_text(summary + "\n", encoding="utf-8")
    progress("done")
    return summary


def evaluate_points_file(spec: EngineSpec, points_path: Path, out: Path, n_samples: int = 720,
                         progress: Callable[[str], None] = _quiet, traces: TraceOptions | None = None,
                         force: bool = False) -> str:
    """Evaluate a user's points CSV (units in column names) → ``out`` with tidy and wide CSVs and summary.md.

    ``traces``: measured cylinder pressure, one file per point (`engine.point_traces`); its table is written
    as ``traces.csv`` and into the summary. None: synthetic traces for every point. ``force``: see
    `report.check_target`.
    """
    check_target(out, force)
    points = read_points(points_path, spec)
    model = EngineLossModel(spec, ModelOptions(n_samples=n_samples))
    sections = [f"# mechloss evaluation: {spec.name}, {points_path.name}"]
    given = None
    if traces is None:
        progress(f"evaluating {len(points)} point(s) with synthetic pressure traces")
    else:
        p_cyl, table = point_traces(spec, model.grid, points, traces)
        given = {"p_cyl": p_cyl}
        progress(f"evaluating {len(points)} point(s) with the traces of {traces.directory}")
        for note in (w for w in table["warnings"] if w):
            progress(f"warning: {note}")
        sections += ["## Cylinder pressure per point", markdown_table(table, index=False)]
    wide = model.evaluate(points, given, progress=progress)
    tidy = tidy_results(wide, spec)
    summary = "\n\n".join([*sections[:1], markdown_table(_totals(wide, spec), index=False), *sections[1:]])
    with results_folder(out, force) as folder:
        write_csv(tidy, folder / "components.csv")
        write_csv(si_column_names(wide), folder / "points_SI.csv")
        if traces is not None:
            write_csv(table, folder / "traces.csv")
        (folder / "summary.md").write_text(summary + "\n", encoding="utf-8")
    return summary


# ------------------------------------------------------------------------------------------ calibration
def report_markdown(result: CalibrationResult, meta: Mapping | None = None) -> str:
    """A markdown report of an Eq 65 calibration: constants, statistics, correlations, residuals."""
    table = result.table()[["name", "toml_key", "value_toml", "std_error_toml", "ci95_low_toml",
                            "ci95_high_toml"]]
    corr = pd.DataFrame(result.correlation, index=list(result.names), columns=list(result.names))
    lines = ["# Calibration of [T18 Eq. 65]", "",
             f"- Ipopt status: {result.status}, {result.iterations} iterations, Hessian {result.hessian}, "
             f"solve time {result.wall_time:.3g} s",
             f"- points: {len(result.residuals)}, dof {result.dof}, R² = {result.r_squared:.5f}, RMSE = "
             f"{result.rmse:.4g} W, s² = {result.s2:.4g}, cond(JᵀJ) = {result.condition_number:.3g}",
             "- intervals: θ ± t(0.975, m−p)·√diag(s²(JᵀJ)⁻¹), J = ∂r/∂θ of r = (ŷ − y)/σ", "",
             "## Constants (TOML units: k2_pis per rpm)", "", markdown_table(table, ".5g", index=False), "",
             "## Correlation", "", markdown_table(corr, ".4f"), "",
             "## Residuals", "", markdown_table(result.residuals, ".5g", index=False), ""]
    if result.warnings:
        lines += ["## Warnings", "", *[f"- {w}" for w in result.warnings], ""]
    if meta:
        lines += ["## Data", "", *[f"- {k}: {v}" for k, v in meta.items()], ""]
    return "\n".join(lines)


#: units of the Eq 65 residual table's columns in residuals.csv (the fit is on N_fr + N_a [W])
_RESIDUAL_UNITS = {"speed": "speed_rad_per_s", "measured": "measured_W", "modelled": "modelled_W",
                   "residual": "residual_W", "sigma": "sigma_W", "weighted_residual": "weighted_residual_1",
                   "relative_error": "relative_error_1"}


def run_calibration(data_dir, spec: EngineSpec, out, *, hessian: str = "gauss-newton", n_samples: int = 720,
                    progress: Callable[[str], None] | None = None, force: bool = False, fit: str = "auto") -> str:
    """Calibrate ``spec`` on the bench data directory ``data_dir`` and write a results folder ``out``:
    ``engine.toml`` (the engine with the fitted [calibration], readable by `load_engine`), ``report.md``,
    ``constants.csv``, ``covariance.csv``, ``residuals.csv``, ``parity.png``, ``residuals.png``, ``constants.png``.
    ``fit``: what to fit (`calibration.FITS`; "auto" fits one overall factor when the points cannot carry
    all four constants). Returns a one-paragraph summary."""
    from .plots.calibration import plot_constants, plot_parity, plot_residual_map

    check_target(out, force)
    say = progress or (lambda _msg: None)
    bench, meta = load_bench(data_dir, spec.geometry, CycleGrid(n_samples, spec.geometry.strokes),
                             absent=spec.absent_inputs())
    say(f"building the model ({n_samples} samples)")
    model = EngineLossModel(spec, ModelOptions(n_samples=n_samples))
    say(f"{meta['n_points_kept']} of {meta['n_points_read']} points kept; evaluating the model "
        f"(blow-by labyrinth for all points in one call)")
    with warnings.catch_warnings():    # the few-point note goes into the report and the summary
        warnings.simplefilter("ignore", CalibrationWarning)
        result = calibrate(bench, model, options=CalibrationOptions(hessian=hessian), drops=meta["dropped"],
                           fit=fit)
    source = f"calibrated on {Path(data_dir).name} ({len(result.residuals)} points) by mechloss calibrate"
    with results_folder(out, force) as folder:
        (folder / "engine.toml").write_text(result.to_toml(spec, source), encoding="utf-8")
        info = {"data": str(data_dir), "engine": spec.name, "points kept": meta["n_points_kept"],
                "points read": meta["n_points_read"], "samples per cycle": n_samples}
        (folder / "report.md").write_text(report_markdown(result, info), encoding="utf-8")
        per_rpm = np.array([n == "k2_pis" for n in result.names])
        constants = result.table()
        constants.insert(2, "unit_SI", np.where(per_rpm, "s_per_rad", "1"))
        constants.insert(3, "unit_toml", np.where(per_rpm, "per_rpm", "1"))
        write_csv(constants, folder / "constants.csv")
        result.covariance_table().to_csv(folder / "covariance.csv", float_format="%.12g")
        write_csv(result.residuals.rename(columns=_RESIDUAL_UNITS), folder / "residuals.csv")
        save_figure(plot_parity(result), folder / "parity.png")
        load = bench.points.get("load")
        save_figure(plot_residual_map(result, load), folder / "residuals.png")
        save_figure(plot_constants(result), folder / "constants.png")
    values = ", ".join(f"{row.toml_key} = {row.value_toml:.4g} [{row.ci95_low_toml:.3g}, {row.ci95_high_toml:.3g}]"
                       for row in result.table().itertuples())
    held = f"; held: {result.held_text()}" if result.names != FREE else ""
    return (f"{values}; R² = {result.r_squared:.4f}, RMSE = {result.rmse:.4g} W, Ipopt {result.status} in "
            f"{result.iterations} iterations{held}; results in {out}")


def run_parameter_calibration(data_dir, spec: EngineSpec, free: Sequence[str], out, *, channels: str = "all",
                              n_samples: int = 720, profile: bool = True,
                              progress: Callable[[str], None] = _quiet) -> str:
    """`mechloss calibrate DATA_DIR --free KEYS`: fit ``free`` on a bench directory → ``out`` with
    ``engine_fitted.toml``, ``parameters.csv``, ``residuals.csv`` and ``summary.md`` (with the
    profile-likelihood interval of the worst-determined key when ``profile``); returns the summary."""
    bench, meta = load_bench(Path(data_dir), spec.geometry, CycleGrid(n_samples, spec.geometry.strokes),
                             absent=spec.absent_inputs())
    data = bench_observations(bench, EngineLossModel(spec, ModelOptions(n_samples=n_samples)), channels)
    progress(f"fitting {list(free)} on {len(bench.point_ids)} points, channels {list(data.channels)}")
    fit = fit_parameters(spec, free, data, n_samples=n_samples)
    profiled = []
    if profile and any(k not in fit.refused for k in fit.keys):
        progress("profile likelihood of the worst-determined key")
        try:
            key, lo, hi = profile_interval(spec, fit, data, n_samples=n_samples)
        except (SolverError, DataError) as exc:   # the fit stands; its profile is reported as not available
            profiled = [f"Profile-likelihood interval not available: {exc}"]
        else:
            i = fit.keys.index(key)
            unit = fit.si_per_key[i]
            profiled = [f"Profile-likelihood 95 % interval of the worst-determined key {key}: [{lo / unit:.6g}, "
                        f"{hi / unit:.6g}] (Fisher: [{fit.fit.ci95[i, 0] / unit:.6g}, "
                        f"{fit.fit.ci95[i, 1] / unit:.6g}])"]
    summary = "\n\n".join([
        f"# mechloss calibration of {list(fit.keys)}: {spec.name} on {Path(data_dir).name}",
        f"{len(fit.fit.residuals)} observations ({', '.join(data.channels)}), {fit.fit.solver} {fit.fit.status} in "
        f"{fit.fit.iterations} iterations, R2 = {fit.fit.r_squared:.5f}, RMSE = {fit.fit.rmse:.4g} W, "
        f"s2 = {fit.fit.s2:.3g}",
        markdown_table(fit.table(), index=False), *profiled, "## Identifiability",
        fit.report().replace("\n", "\n\n"),
        *(["## Warnings", *fit.fit.warnings] if fit.fit.warnings else []),
        *([f"dropped points: {[d['point_id'] for d in meta['dropped']]}"] if meta.get("dropped") else []),
    ])
    with results_folder(out) as folder:
        (folder / "engine_fitted.toml").write_text(fit.to_toml(), encoding="utf-8")
        fit.table().to_csv(folder / "parameters.csv", index=False)
        fit.fit.residuals.to_csv(folder / "residuals.csv", index=False)
        (folder / "summary.md").write_text(summary + "\n", encoding="utf-8")
    return summary


# ------------------------------------------------------------------------------------------ sensitivities
def run_sensitivity(spec: EngineSpec, points: pd.DataFrame, out: Path, *, components: bool = False,
                    n_samples: int = 720, free: tuple[str, ...] | None = None, top: int = 15,
                    progress: Callable[[str], None] = _quiet) -> str:
    """Sensitivities of every freeable parameter (or ``free``) at ``points`` → ``out`` with
    ``sensitivities.csv``, ``summary.md`` (ranked table) and one tornado plot per point; returns the summary."""
    from .plots.sensitivity import plot_tornado

    if free is None:
        table = EngineLossModel(spec, ModelOptions(n_samples=n_samples)).parameters
        free = tuple(table.loc[table["freeable"], "key"])
    progress(f"building the model with {len(free)} free parameters ({n_samples} samples per cycle)")
    model = EngineLossModel(spec, ModelOptions(n_samples=n_samples), free=free)
    progress(f"reverse-mode derivatives at {len(points)} point(s)")
    table = sensitivity(model, points, components=components)
    top_rows = ranked(table).head(top)
    summary = "\n\n".join([
        f"# mechloss sensitivities: {spec.name}, {len(points)} point(s), {len(free)} parameters",
        "Exact derivatives of N_total (reverse AD, traces fixed); derivative in W per unit of the key as written "
        "in the TOML; elasticity = θ/N·∂N/∂θ (θ in SI). Ranked by the largest |elasticity| over the points:",
        markdown_table(top_rows, index=False),
    ])
    with results_folder(out) as folder:
        table.to_csv(folder / "sensitivities.csv", index=False)
        ranked(table).to_csv(folder / "ranking_N_total.csv", index=False)
        for pid, rows in table[table["output"] == "N_total"].groupby("point_id", sort=False):
            save_figure(plot_tornado(rows, top=top, title=f"{spec.name} {pid}: N_total = "
                                     f"{from_si(rows['output_value'].iloc[0], 'kW'):.3g} kW"),
                        folder / f"tornado_{pid}.png")
        (folder / "summary.md").write_text(summary + "\n", encoding="utf-8")
    return summary


# ------------------------------------------------------------------------------------------ virtual bench
def write_virtual_bench(spec: EngineSpec, out: Path, *, settings: Mapping[str, object] | None = None,
                        truth: str = "model", noise: str = "table2", components: bool = False, seed: int = 2018,
                        n_samples: int = 720, seal_torque_per_speed: float = 0.0, points: Path | None = None,
                        command: str | None = None, progress: Callable[[str], None] = _quiet) -> list[Path]:
    """`mechloss virtual-bench`: a synthetic bench data set of ``spec`` with the TOML keys ``settings`` set to
    their true values (key units, validated by the schema), written to ``out`` in the `bench` layout.

    truth: "model" (this model with the true engine's factors, plus ``seal_torque_per_speed`` [N·m·s/rad]
    unmodelled seal friction) or "pnh" (Patton-Nitschke-Heywood friction, `virtual_bench.correlation_truth`);
    noise: "none" (exact readings, Table 2 1-sigma stated) or "table2" ([T18 Table 2] errors drawn with
    ``seed``); components: also the per-component channels N_<component>_W with their 1-sigma (for "pnh" the
    PNH terms mapped onto the components, `virtual_bench.PNH_COMPONENTS`); points: a
    points CSV (default: the engine map). Returns the files written (with ``engine_true.toml``)."""
    from .parameters import edited_spec
    from .virtual_bench import NOISES, TRUTHS, Noise, measure, write_dataset

    if truth not in TRUTHS:
        raise DataError(f"virtual bench truth {truth!r}: must be one of {sorted(TRUTHS)}")
    if noise not in NOISES:
        raise DataError(f"virtual bench noise {noise!r}: must be one of {list(NOISES)}")
    true_spec = edited_spec(spec, dict(settings or {}))
    progress(f"building the model of the true engine ({n_samples} samples)")
    model = EngineLossModel(true_spec, ModelOptions(n_samples=n_samples))
    table = read_points(points, true_spec) if points is not None else None
    progress(f"true losses ({truth})")
    made = (TRUTHS[truth](model, table, factors=true_spec.calibration, seal_torque_per_speed=seal_torque_per_speed)
            if truth == "model" else TRUTHS[truth](model, table))
    drawn = Noise() if noise == "table2" else Noise.off()
    bench = measure(made, model, drawn, seed=seed, components=components, stated=Noise())
    return write_dataset(out, made, bench, command=command or f"mechloss virtual-bench --out {out}", seed=seed,
                         noise=drawn, spec=true_spec, settings=settings)
