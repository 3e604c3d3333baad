"""Command line: ``mechloss run | evaluate | tdc | describe | calibrate | sensitivity | design-experiment | solve |
sweep | virtual-bench | export-c | export-fmu``."""

from __future__ import annotations

import argparse
import signal
import sys
import time
import warnings
from pathlib import Path

from .errors import MechlossError


def _progress(message: str) -> None:
    print(f"[mechloss {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def _cmd_run(args: argparse.Namespace) -> None:
    from .engine.spec import load_engine
    from .run import run_reference_study

    spec = load_engine(args.engine)
    summary = run_reference_study(spec, Path(args.out), n_samples=args.samples, progress=_progress, force=args.force)
    print(summary)


def _cmd_evaluate(args: argparse.Namespace) -> None:
    from .engine.spec import load_engine
    from .run import evaluate_points_file

    spec = load_engine(args.engine)
    traces = None
    if args.traces is not None:
        from .engine.point_traces import TraceOptions

        tdc = None
        if args.tdc_from is not None:
            from .engine.tdc import tdc_recorded_from
            from .units import to_si

            speed = None if args.tdc_speed_rpm is None else to_si(args.tdc_speed_rpm, "rpm")
            tdc = tdc_recorded_from(args.tdc_from, spec.geometry, speed, layout=args.trace_layout,
                                    pressure_unit=args.pressure_unit)
        traces = TraceOptions(Path(args.traces), layout=args.trace_layout, pressure_unit=args.pressure_unit,
                              pegging=args.pegging, synthetic_missing=args.synthetic_missing, tdc_recorded_deg=tdc,
                              tdc_source=f"--tdc-from {Path(args.tdc_from).name}" if tdc is not None else "option")
    elif args.synthetic_missing or args.tdc_from:
        raise MechlossError("--synthetic-missing and --tdc-from go with --traces DIR")
    summary = evaluate_points_file(spec, Path(args.points), Path(args.out), n_samples=args.samples,
                                   progress=_progress, traces=traces, force=args.force)
    print(summary)


def _cmd_tdc(args: argparse.Namespace) -> None:
    import json

    from .engine.spec import load_engine
    from .engine.tdc import tdc_of_file
    from .units import to_si

    result = tdc_of_file(Path(args.trace), load_engine(args.engine).geometry, to_si(args.speed_rpm, "rpm"),
                         layout=args.layout, pressure_unit=args.pressure_unit)
    print(json.dumps(result.to_dict(), indent=2) if args.json else result.text())


def _cmd_export_c(args: argparse.Namespace) -> None:
    from .codegen import export_c
    from .engine.spec import load_engine

    result = export_c(Path(args.out), load_engine(args.engine), constants=args.constants, n_samples=args.samples,
                      force=args.force)
    print(f"C export of {result.n_samples} samples x {result.n_cylinders} cylinders in {result.directory}:")
    print("\n".join(f"  {path.name}" for path in result.files.values()))
    print(f"build: gcc -O1 -Wall -Werror -c {result.files['model_c'].name} {result.files['api_c'].name} "
          f"(API and units: {result.files['api_h'].name})")


def _cmd_export_fmu(args: argparse.Namespace) -> None:
    from .codegen import export_fmu
    from .engine.spec import load_engine

    path = export_fmu(Path(args.out), load_engine(args.engine), constants=args.constants, n_samples=args.samples)
    print(f"FMI 3.0 model-exchange FMU ({args.samples} samples per trace): {path}")


def _cmd_describe(args: argparse.Namespace) -> None:
    from .engine.spec import load_engine_with_origins
    from .run import describe_engine

    print(describe_engine(*load_engine_with_origins(args.engine)))


def _cmd_calibrate(args: argparse.Namespace) -> None:
    from .engine.spec import load_engine
    from .run import run_calibration

    if args.free:
        from .run import run_parameter_calibration

        if args.fit != "auto":
            raise MechlossError("--fit chooses among the Eq 65 constants; with --free the keys say what is fitted")

        free = [k.strip() for k in args.free.split(",") if k.strip()]
        print(run_parameter_calibration(Path(args.data_dir), load_engine(args.engine), free, Path(args.out),
                                        channels=args.channels, n_samples=args.samples,
                                        profile=not args.no_profile, progress=_progress))
        return
    print(run_calibration(Path(args.data_dir), load_engine(args.engine), Path(args.out), hessian=args.hessian,
                          n_samples=args.samples, progress=_progress, force=args.force, fit=args.fit))


def _cmd_virtual_bench(args: argparse.Namespace) -> None:
    import shlex

    from .engine.spec import load_engine
    from .parameters import assignments
    from .run import write_virtual_bench

    words = ["mechloss", "virtual-bench", "--engine", args.engine, *[w for s in args.set for w in ("--set", s)],
             "--truth", args.truth, "--noise", args.noise, *(["--components"] if args.components else []),
             "--seed", str(args.seed), "--samples", str(args.samples), "--seal-torque-Nms", f"{args.seal_torque_Nms:g}",
             *(["--points", args.points] if args.points else []), "--out", args.out]
    for path in write_virtual_bench(load_engine(args.engine), Path(args.out), settings=assignments(args.set),
                                    truth=args.truth, noise=args.noise, components=args.components, seed=args.seed,
                                    n_samples=args.samples, seal_torque_per_speed=args.seal_torque_Nms,
                                    points=Path(args.points) if args.points else None,
                                    command=" ".join(shlex.quote(w) for w in words), progress=_progress):
        print(path)


def _cmd_solve(args: argparse.Namespace) -> None:
    from .problems import run_problem

    out = args.out or f"mechloss_{Path(args.file).stem}"
    print(run_problem(Path(args.file), Path(out), progress=_progress, force=args.force))


def _cmd_sensitivity(args: argparse.Namespace) -> None:
    from .engine.spec import load_engine
    from .points import read_points, reference_map
    from .run import run_sensitivity

    spec = load_engine(args.engine)
    points = read_points(Path(args.points), spec) if args.points else reference_map(spec)
    free = tuple(k.strip() for k in args.free.split(",") if k.strip()) if args.free else None
    print(run_sensitivity(spec, points, Path(args.out), components=args.components, n_samples=args.samples,
                          free=free, progress=_progress))


def _cmd_design_experiment(args: argparse.Namespace) -> None:
    from .design import run_design
    from .engine.spec import load_engine

    free = [k.strip() for k in args.free.split(",") if k.strip()]
    print(run_design(load_engine(args.engine), free, Path(args.candidates), args.n, Path(args.out),
                     channels=args.channels, reference_csv=Path(args.reference) if args.reference else None,
                     n_samples=args.samples, progress=_progress, force=args.force))


def _cmd_sweep(args: argparse.Namespace) -> None:
    from .sweeps import sweep

    result = sweep(Path(args.file), Path(args.out), scheduler=args.scheduler, workers=args.workers,
                   progress=_progress)
    print(result.summary)


def _command(sub, name: str, func, help: str, *, engine_required: bool = False, samples: int | None = 720,
             samples_help: str = "crank-angle samples per cycle") -> argparse.ArgumentParser:
    """A subcommand with the options every engine command shares (--engine, --samples)."""
    cmd = sub.add_parser(name, help=help)
    engine_help = "built-in engine name or engine TOML file"
    if engine_required:
        cmd.add_argument("--engine", required=True, help=engine_help)
    else:
        cmd.add_argument("--engine", default="tormos2018", help=engine_help)
    if samples is not None:
        cmd.add_argument("--samples", type=int, default=samples, help=samples_help)
    cmd.set_defaults(func=func)
    return cmd


def _out(cmd: argparse.ArgumentParser, default: str | None, required: bool = False) -> None:
    """``--out`` and ``--force`` of a command that writes a results folder."""
    cmd.add_argument("--out", default=default, required=required,
                     help="results folder: written when complete; replaces only a folder mechloss wrote")
    cmd.add_argument("--force", action="store_true",
                     help="also replace a mechloss results folder that holds files mechloss did not write")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mechloss", description="Mechanical losses and auxiliary consumption "
                                     "of reciprocating engines (Tormos et al. 2018), as one CasADi model.")
    sub = parser.add_subparsers(dest="command", required=True)

    run = _command(sub, "run", _cmd_run, "the engine-map and rolling-follower studies on an engine")
    _out(run, "mechloss_results")

    ev = _command(sub, "evaluate", _cmd_evaluate, "evaluate a user's operating points", engine_required=True)
    ev.add_argument("--points", required=True, help="points CSV (units in the column names)")
    _out(ev, "mechloss_evaluation")
    ev.add_argument("--traces", metavar="DIR", help="measured cylinder pressure: one <point_id>.csv|.txt|.dat|"
                    ".parquet per point (docs/measured_traces.md)")
    ev.add_argument("--synthetic-missing", action="store_true", help="points without a trace file get synthetic "
                    "traces (otherwise an error names them)")
    ev.add_argument("--trace-layout", default="auto", choices=("auto", "long", "wide"),
                    help="trace file layout: long (angle runs on over cycles) or wide (one column per cycle)")
    ev.add_argument("--pressure-unit", choices=("bar", "kPa", "MPa", "Pa"), help="pressure unit of header-less "
                    "trace files")
    ev.add_argument("--pegging", default="auto", choices=("auto", "none", "intake", "polytropic"),
                    help="per-cycle pegging: intake (to the points' p_boost), polytropic, none; auto = intake "
                    "if p_boost is given, else polytropic")

    ev.add_argument("--tdc-from", metavar="FILE", help="true TDC for points without a tdc_recorded_deg column: "
                    "a motoring trace (with --tdc-speed-rpm) or the JSON of `mechloss tdc --json`")
    ev.add_argument("--tdc-speed-rpm", type=float, help="speed of the --tdc-from motoring trace")

    td = _command(sub, "tdc", _cmd_tdc, "true TDC from a motoring trace: the recorded crank angle at which it lies",
                  engine_required=True, samples=None)
    td.add_argument("trace", help="motoring trace file of one cylinder (docs/measured_traces.md)")
    td.add_argument("--speed-rpm", type=float, required=True, help="engine speed of the motoring trace")
    td.add_argument("--json", action="store_true", help="print one JSON object (key tdc_recorded_deg)")
    td.add_argument("--layout", default="auto", choices=("auto", "long", "wide"), help="trace file layout")
    td.add_argument("--pressure-unit", choices=("bar", "kPa", "MPa", "Pa"), help="unit of a header-less file")

    ex = _command(sub, "export-c", _cmd_export_c, "export the model as C source + documented header "
                  "(docs/export.md)")
    _out(ex, None, required=True)
    ex.add_argument("--constants", help="TOML with a [calibration] table: defaults of the factors input")

    fmu = _command(sub, "export-fmu", _cmd_export_fmu, "export the model as an FMI 3.0 FMU (needs fmpy's FMI "
                   "headers)", samples=180, samples_help="crank-angle samples per trace (scalar inputs)")
    fmu.add_argument("--out", required=True, help="FMU file to write (.fmu); replaces only an FMU mechloss wrote")
    fmu.add_argument("--constants", help="TOML with a [calibration] table: start values of the factors")

    _command(sub, "describe", _cmd_describe, "print an engine specification with units and sources", samples=None)

    cal = _command(sub, "calibrate", _cmd_calibrate, "calibrate the Eq 65 constants on a bench data directory")
    cal.add_argument("data_dir", help="bench data directory (points.csv, traces, metadata.toml)")
    _out(cal, "mechloss_calibration")
    cal.add_argument("--hessian", default="gauss-newton", choices=("gauss-newton", "exact", "limited-memory"))
    cal.add_argument("--fit", default="auto", choices=("auto", "all", "overall", "k_pis"),
                     help="Eq 65 constants to fit: all four (needs 5 points), one overall friction factor, k1_pis "
                     "alone; auto = all when the points allow it, else overall (the held constants are named)")
    cal.add_argument("--free", help="comma-separated TOML keys to fit instead of the Eq 65 constants: any mix of "
                     "calibration.<factor> and freeable engine parameters (Gauss-Newton, schema bounds)")
    cal.add_argument("--channels", default="all", choices=("all", "total", "components"),
                     help="with --free: which bench channels to fit (total loss, component channels, or both)")
    cal.add_argument("--no-profile", action="store_true",
                     help="with --free: skip the profile-likelihood interval of the worst-determined key")

    se = _command(sub, "sensitivity", _cmd_sensitivity, "exact derivatives of the losses w.r.t. every freeable "
                  "engine parameter (reverse AD)")
    se.add_argument("--points", help="points CSV (default: the engine map)")
    se.add_argument("--components", action="store_true", help="also each component's power and FMEP")
    se.add_argument("--free", help="comma-separated TOML keys (default: every freeable parameter)")
    se.add_argument("--out", default="mechloss_sensitivity", help="results folder (replaced when complete)")

    de = _command(sub, "design-experiment", _cmd_design_experiment, "choose the bench points that determine free "
                  "keys best (D-optimal: greedy + Fedorov exchange on the exact Fisher information)",
                  engine_required=True, samples=180)
    de.add_argument("--free", required=True, help="comma-separated TOML keys to calibrate (calibration.<factor> "
                    "and/or freeable engine parameters)")
    de.add_argument("--candidates", required=True, help="points CSV of the candidate points (units in the names)")
    de.add_argument("--n", type=int, required=True, help="number of points to choose (>= number of free keys)")
    de.add_argument("--channels", default="total", choices=("total", "components"),
                    help="what the bench measures: the total loss, or each component's power (strip-down)")
    de.add_argument("--reference", help="points CSV of the reference design (default: the engine map, T18 Table 3)")
    _out(de, "mechloss_design")

    so = sub.add_parser("solve", help="solve a declarative problem file (problems/*.toml)")
    so.add_argument("file", help="problem TOML file")
    _out(so, None)
    so.set_defaults(func=_cmd_solve)

    sw = sub.add_parser("sweep", help="design sweep or uncertainty study on Dask (problems/*sweep*.toml; "
                        "docs/scaling.md)")
    sw.add_argument("file", help="sweep TOML file")
    sw.add_argument("--out", required=True, help="results folder (an interrupted sweep resumes in it)")
    sw.add_argument("--scheduler", help="address of a running Dask scheduler, e.g. tcp://host:8786 (default: a "
                    "local cluster on this machine's cores)")
    sw.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per core; "
                    "0: run in this process, no Dask)")
    sw.set_defaults(func=_cmd_sweep)

    vb = _command(sub, "virtual-bench", _cmd_virtual_bench, "write a synthetic bench data set of an engine with "
                  "chosen true values (docs/bench_data.md)")
    vb.add_argument("--out", required=True, help="data directory to write")
    vb.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="true value of a TOML key of "
                    "the engine, in the key's unit (piston.top.tangential_force_N=25, calibration.k_bear=1.3); "
                    "repeat for more")
    vb.add_argument("--truth", default="model", choices=("model", "pnh"), help="true losses: this model with the "
                    "engine's values, or the Patton-Nitschke-Heywood correlation (friction) + the model's pumps")
    vb.add_argument("--noise", default="table2", choices=("none", "table2"), help="measurement errors: none "
                    "(exact readings; the Table 2 1-sigma are still stated) or the accuracies of [T18 Table 2]")
    vb.add_argument("--components", action="store_true", help="also write the per-component channels "
                    "N_<component>_W with their 1-sigma (strip-down test, 2 %% assumed)")
    vb.add_argument("--seed", type=int, default=2018, help="seed of the measurement errors")
    vb.add_argument("--seal-torque-Nms", type=float, default=0.0, help="unmodelled seal friction torque per crank "
                    "speed [N·m·s/rad] added to the model truth")
    vb.add_argument("--points", help="points CSV (default: the engine map)")
    return parser


class _Terminated(BaseException):
    """SIGTERM, raised where Python runs next, so results folders are cleaned up as for Ctrl-C."""


#: the signals received during this command (a solver that catches the exception reports a failure instead)
_received: list[int] = []


def _on_signal(signum, _frame) -> None:
    _received.append(signum)
    raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated


def _interrupted(signum: int) -> int:
    name = signal.Signals(signum).name
    print(f"mechloss: interrupted ({name}); nothing partial was written", file=sys.stderr)
    return 128 + signum


def _os_error(exc: OSError) -> str:
    """One line naming the file(s) and the cause of an OS error."""
    files = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
    return f"{files}: {exc.strerror or exc}" if files else str(exc)


def _warning_line(message, category, _filename, _lineno, file=None, _line=None) -> None:
    """A warning as one line on stderr (no source line): ``mechloss: warning: ...``."""
    print(f"mechloss: warning: {message} ({category.__name__})", file=file or sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mechloss`` console script; returns the exit status: 0, 1 (an OS error), 2 (a
    project error or bad usage), 130 (SIGINT) or 143 (SIGTERM). Errors are one line on stderr."""
    args = build_parser().parse_args(argv)
    _received.clear()
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)
                if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _warning_line
            args.func(args)
    except KeyboardInterrupt:
        return _interrupted(signal.SIGINT)
    except _Terminated:
        return _interrupted(signal.SIGTERM)
    except (MechlossError, OSError) as exc:
        if _received:                     # e.g. Ipopt stopped by the signal and reported a failed solve
            return _interrupted(_received[0])
        text = str(exc) if isinstance(exc, MechlossError) else _os_error(exc)
        print(f"mechloss: error: {text}", file=sys.stderr)
        return 2 if isinstance(exc, MechlossError) else 1
    except Exception:
        if _received:                     # CasADi re-raises the signal's exception as its own RuntimeError
            return _interrupted(_received[0])
        raise
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


if __name__ == "__main__":
    sys.exit(main())
