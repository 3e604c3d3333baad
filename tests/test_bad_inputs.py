"""A catalogue of bad inputs, each run through an entry point (the CLI commands and the Python API).

Every entry must be refused: a non-zero exit status (CLI) or a project exception (API), one error line that
names the file/key/row/column and the cause (the words of ``Case.words``), no traceback, nothing written
(no results folder, no hidden temporary folder, no other new file) and no NaN/inf printed as a result.
Entries whose check belongs to the engine-spec plausibility work and has not landed yet are marked
``pending`` (strict xfail: they flip to a failure, to be unmarked, as soon as the check exists).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import mechloss_casadi as ml
from mechloss_casadi.cli import main

REFERENCE = resources.files("mechloss_casadi").joinpath("data", "tormos2018.toml").read_text("utf-8")
BENCH = Path(str(resources.files("mechloss_casadi").joinpath("data", "bench", "virtual_model_a")))
BENCH_IDS = ["n1000_l50", "n1000_l100", "n2000_l25", "n2000_l75", "n3000_l50", "n4000_l100"]
SAMPLES = ("--samples", "36")
LATIN1 = "name = \"motor_für_prüfstand\"\n".encode("latin-1")   # a file saved in Latin-1, not UTF-8


@dataclass(frozen=True)
class Case:
    """``files``: name → text or bytes written into the test folder; ``call``: CLI arguments (``{d}`` is the
    folder) or, for the API, a function of the folder; ``words``: what the error line must contain."""

    name: str
    files: dict[str, str | bytes]
    call: tuple[str, ...] | Callable[[Path], object]
    words: tuple[str, ...]
    pending: bool = False


# ------------------------------------------------------------------------------------------ file makers
def engine(changes: dict[str, str | None] | None = None, drop_table: str | None = None) -> str:
    """The reference engine file with ``table.key`` lines replaced (TOML value text) or removed (None)."""
    text, table = [], ""
    for line in REFERENCE.splitlines():
        header = re.fullmatch(r"\[([\w.]+)\]", line.strip())
        if header:
            table = header.group(1)
        if drop_table is not None and (table == drop_table or table.startswith(drop_table + ".")):
            continue
        key = re.match(r"(\w+) = ", line)
        path = f"{table}.{key.group(1)}" if key and table else (key.group(1) if key else None)
        if changes and path in changes:
            if changes[path] is not None:
                text.append(f"{key.group(1)} = {changes[path]}")
            continue
        text.append(line)
    return "\n".join(text) + "\n"


def bench_frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    points = pd.read_csv(BENCH / "points.csv", dtype={"point_id": str})
    traces = pd.read_csv(BENCH / "traces.csv", dtype={"point_id": str})
    return (points[points["point_id"].isin(BENCH_IDS)].reset_index(drop=True),
            traces[traces["point_id"].isin(BENCH_IDS)].reset_index(drop=True))


_POINTS, _TRACES = bench_frames()


def bench(points: Callable[[pd.DataFrame], pd.DataFrame] = lambda p: p,
          traces: Callable[[pd.DataFrame], pd.DataFrame] = lambda t: t, metadata: str | bytes | None = None,
          drop: tuple[str, ...] = ()) -> dict[str, str | bytes]:
    """A small bench data folder ``bench/`` (six points of the shipped virtual bench), edited."""
    files = {"bench/points.csv": points(_POINTS.copy()).to_csv(index=False),
             "bench/traces.csv": traces(_TRACES.copy()).to_csv(index=False)}
    if metadata is not None:
        files["bench/metadata.toml"] = metadata
    return {k: v for k, v in files.items() if k.split("/")[-1] not in drop}


POINTS_OK = "point_id,speed_rpm,load_pct\na,2000,50\nb,3000,75\n"


def problem(body: str) -> dict[str, str]:
    return {"problem.toml": body}


def constants(body: str) -> dict[str, str]:
    return {"cal.toml": body}


CAL_TABLE = ("[calibration]\nk1_pis = 0.9\nk2_pis_per_rpm = 0.0001\nk_bear = 1.2\nk_valv = 1.0\nk_cool = 1.0\n"
             "k_oil = 1.0\nk_f = 1.0\n")

DESCRIBE = ("describe", "--engine", "{d}/engine.toml")
EVALUATE = ("evaluate", "--engine", "tormos2018", "--points", "{d}/points.csv", "--out", "{d}/out", *SAMPLES)
CALIBRATE = ("calibrate", "{d}/bench", "--out", "{d}/out", *SAMPLES)
SOLVE = ("solve", "{d}/problem.toml", "--out", "{d}/out")
EXPORT_C = ("export-c", "--out", "{d}/out", "--constants", "{d}/cal.toml", *SAMPLES)
EXPORT_FMU = ("export-fmu", "--out", "{d}/out.fmu", "--constants", "{d}/cal.toml", *SAMPLES)


def engine_case(name, changes=None, words=(), command=DESCRIBE, drop_table=None, pending=False) -> Case:
    return Case(name, {"engine.toml": engine(changes, drop_table)}, command, words, pending)


def points_case(name, text, words, pending=False) -> Case:
    return Case(name, {"points.csv": text}, EVALUATE, words, pending)


def _api_points(frame: pd.DataFrame) -> Callable[[Path], object]:
    return lambda _d: ml.points_from_frame(frame, ml.load_engine("tormos2018"))


RUN_ENGINE = ("run", "--engine", "{d}/engine.toml", "--out", "{d}/out", *SAMPLES)
EXPORT_C_ENGINE = ("export-c", "--engine", "{d}/engine.toml", "--out", "{d}/out", *SAMPLES)
EXPORT_FMU_ENGINE = ("export-fmu", "--engine", "{d}/engine.toml", "--out", "{d}/out.fmu")
CAL_ENGINE = ("calibrate", str(BENCH), "--engine", "{d}/engine.toml", "--out", "{d}/out", *SAMPLES)
EVAL_ENGINE = ("evaluate", "--engine", "{d}/engine.toml", "--points", "{d}/points.csv", "--out", "{d}/out",
               *SAMPLES)

CATALOGUE: list[Case] = [
    # ---------------------------------------------------------------- engine specs: files
    Case("engine-not-utf8", {"engine.toml": LATIN1}, DESCRIBE, ("engine.toml", "line 1", "not UTF-8")),
    Case("engine-empty", {"engine.toml": ""}, RUN_ENGINE, ("engine.toml", "empty")),
    Case("engine-bad-toml", {"engine.toml": "[geometry\nbore_mm = 75\n"}, DESCRIBE, ("engine.toml", "TOML")),
    Case("engine-missing-file", {}, RUN_ENGINE, ("engine.toml", "neither a built-in engine", "nor a file")),
    Case("engine-is-a-folder", {"engine.toml/x": ""}, DESCRIBE, ("engine.toml",)),
    # ---------------------------------------------------------------- engine specs: keys and values
    engine_case("engine-unknown-table", {"geometry.bore_mm": "75.0\n[geometrie]\nbore_mm = 75.0"},
                ("geometrie",)),
    engine_case("engine-unknown-key", {"geometry.bore_mm": "75.0\nbore = 75.0"}, ("geometry", "bore")),
    engine_case("engine-bore-string", {"geometry.bore_mm": '"75"'}, ("bore_mm",), EXPORT_C_ENGINE),
    engine_case("engine-bore-negative", {"geometry.bore_mm": "-75.0"}, ("bore_mm",), RUN_ENGINE),
    engine_case("engine-bore-nan", {"geometry.bore_mm": "nan"}, ("bore_mm",)),
    engine_case("engine-bore-inf", {"geometry.bore_mm": "inf"}, ("bore_mm",), EXPORT_FMU_ENGINE),
    engine_case("engine-cylinders-zero", {"geometry.cylinders": "0"}, ("cylinders",)),
    engine_case("engine-cylinders-float", {"geometry.cylinders": "4.5"}, ("cylinders",), CAL_ENGINE),
    engine_case("engine-firing-order-mismatch", {"geometry.firing_order": "[1, 3, 2]"}, ("firing_order",)),
    engine_case("engine-stroke-zero", {"geometry.stroke_mm": "0.0"}, ("stroke_mm",), EVAL_ENGINE),
    engine_case("engine-unknown-oil", {"lubricant.oil": '"SAE 99W-99"'}, ("oil", "99W-99")),
    engine_case("engine-follower-choice", {"valvetrain.follower": '"rocker_arm_x"'}, ("follower",)),
    engine_case("engine-negative-factor", {"calibration.k_bear": "-1.0"}, ("k_bear",)),
    engine_case("engine-strokes-three", {"geometry.strokes": "3"}, ("strokes",)),
    # ---------------------------------------------------------------- engine specs: plausibility (spec's checks)
    engine_case("engine-bore-in-metres", {"geometry.bore_mm": "0.075"}, ("bore_mm", "metres")),
    engine_case("engine-bore-900mm", {"geometry.bore_mm": "900.0"}, ("bore_mm",)),
    engine_case("engine-compression-ratio-200", {"geometry.compression_ratio": "200.0"}, ("compression_ratio",)),
    engine_case("engine-missing-bore", {"geometry.bore_mm": None}, ("bore_mm", "extends")),
    engine_case("engine-missing-geometry", drop_table="geometry", words=("geometry", "extends")),
    engine_case("engine-rod-shorter-than-crank", {"geometry.rod_length_mm": "30.0"}, ("rod_length_mm",)),
    engine_case("engine-piston-mass-kg", {"masses.piston_g": "0.38"}, ("piston_g", "kg")),
    engine_case("engine-ring-height-metres", {"piston.top.height_mm": "0.0015"}, ("height_mm",)),
    # ---------------------------------------------------------------- operating points
    points_case("points-not-utf8", "point_id,speed_rpm,load_pct\nmünchen,2000,50\n".encode("latin-1"),
                ("points.csv", "line 2", "not UTF-8")),
    points_case("points-empty", "", ("points.csv", "empty")),
    points_case("points-header-only", "point_id,speed_rpm,load_pct\n", ("points.csv", "no rows")),
    points_case("points-ragged", "speed_rpm,load_pct\n2000,50\n3000,75,9,9\n", ("points.csv", "CSV")),
    points_case("points-duplicate-id", "point_id,speed_rpm,load_pct\na,2000,50\na,3000,75\n",
                ("point_id", "'a'")),
    points_case("points-speed-bar", "speed_bar,load_pct\n2000,50\n", ("speed_bar", "bar", "rotational speed")),
    points_case("points-unknown-unit", "speed_furlongs,load_pct\n2000,50\n", ("speed_furlongs",)),
    points_case("points-no-speed", "load_pct\n50\n", ("speed_rpm",)),
    points_case("points-no-load", "speed_rpm\n2000\n", ("load_pct",)),
    points_case("points-speed-text", "speed_rpm,load_pct\n2000,50\nfast,75\n", ("row 1", "speed_rpm", "fast")),
    points_case("points-speed-zero", "speed_rpm,load_pct\n0,50\n", ("speed",)),
    points_case("points-speed-huge", "speed_rpm,load_pct\n100000,50\n", ("speed",)),
    points_case("points-load-150", "speed_rpm,load_pct\n2000,150\n", ("load",)),
    points_case("points-oil-hot", "speed_rpm,load_pct,T_oil_degC\n2000,50,500\n", ("T_oil",)),
    points_case("points-oil-kelvin-slip", "speed_rpm,load_pct,T_oil_K\n2000,50,90\n", ("T_oil",)),
    points_case("points-rail-huge", "speed_rpm,load_pct,p_rail_bar\n2000,50,50000\n", ("p_rail",)),
    points_case("points-coolant-negative", "speed_rpm,load_pct,coolant_flow_lpm\n2000,50,-5\n", ("coolant_flow",)),
    points_case("points-unknown-column", "speed_rpm,load_pct,torque_Nm\n2000,50,100\n", ("torque_Nm",)),
    points_case("points-twice", "speed_rpm,load_pct,load_1\n2000,50,0.5\n", ("load", "twice")),
    Case("points-missing-file", {}, EVALUATE, ("points.csv", "not found")),
    Case("points-api-nan", {}, _api_points(pd.DataFrame({"speed_rpm": [2000, np.nan], "load_pct": [50, 50]})),
         ("row 1", "speed_rpm")),
    Case("points-api-empty", {}, _api_points(pd.DataFrame({"speed_rpm": [], "load_pct": []})), ("no rows",)),
    Case("points-api-duplicate-id", {}, _api_points(pd.DataFrame({"point_id": ["x", "x"], "speed_rpm": [2000, 3000],
                                                                  "load_pct": [50, 50]})), ("point_id", "'x'")),
    # ---------------------------------------------------------------- bench data and traces
    Case("bench-missing-folder", {}, CALIBRATE, ("bench", "not found")),
    Case("bench-no-points", bench(drop=("points.csv",)), CALIBRATE, ("points.csv",)),
    Case("bench-no-traces", bench(drop=("traces.csv",)), CALIBRATE, ("traces",)),
    Case("bench-duplicate-id", bench(points=lambda p: p.assign(point_id=["a", "a", "b", "c", "d", "e"])),
         CALIBRATE, ("duplicate", "'a'")),
    Case("bench-identical-points", bench(points=lambda p: p.iloc[[0] * 6].assign(point_id=BENCH_IDS),
                                         traces=lambda t: pd.concat([t[t.point_id == BENCH_IDS[0]].assign(
                                             point_id=i) for i in BENCH_IDS])),
         CALIBRATE, ("distinct", "6 bench points")),
    Case("bench-one-speed", bench(points=lambda p: p.assign(speed_rpm=2000.0)), CALIBRATE,
         ("k1_pis", "k2_pis", "cannot identify")),
    Case("bench-too-few-points", bench(points=lambda p: p.iloc[:3]), (*CALIBRATE, "--fit", "all"),
         ("needs at least 5", "has 3")),
    Case("bench-points-not-utf8", {**bench(), "bench/points.csv": b"point_id,speed_rpm\n" + "\xe9t\xe9,1\n".encode(
        "latin-1")}, CALIBRATE, ("points.csv", "not UTF-8")),
    Case("bench-traces-empty", {**bench(), "bench/traces.csv": ""}, CALIBRATE, ("traces.csv", "empty")),
    Case("bench-torque-text", bench(points=lambda p: p.astype({"torque_Nm": object}).assign(
        torque_Nm=["x", *p.torque_Nm.iloc[1:]])), CALIBRATE, ("torque_Nm", "'x'")),
    Case("bench-no-torque", bench(points=lambda p: p.drop(columns="torque_Nm")), CALIBRATE, ("missing", "torque")),
    Case("bench-pressure-kpa-in-bar", bench(traces=lambda t: t.assign(p_cyl_bar=t.p_cyl_bar * 100.0)), CALIBRATE,
         ("p_cyl_bar", "kPa")),
    Case("bench-pressure-unit-wrong", bench(traces=lambda t: t.rename(columns={"p_cyl_bar": "p_cyl_rpm"})),
         CALIBRATE, ("p_cyl_rpm",)),
    Case("bench-metadata-bad-toml", bench(metadata="[uncertainty\n"), CALIBRATE, ("metadata.toml", "TOML")),
    Case("bench-metadata-unknown-table", bench(metadata="[whatever]\na = 1\n"), CALIBRATE,
         ("metadata.toml", "whatever")),
    Case("bench-metadata-not-utf8", bench(metadata=LATIN1), CALIBRATE, ("metadata.toml", "not UTF-8")),
    # ---------------------------------------------------------------- problem files
    Case("problem-missing", {}, SOLVE, ("problem.toml", "not found")),
    Case("problem-not-utf8", problem(LATIN1), SOLVE, ("problem.toml", "not UTF-8")),
    Case("problem-empty", problem(""), SOLVE, ("problem.toml", "empty")),
    Case("problem-bad-toml", problem("[problem\nkind = 1"), SOLVE, ("problem.toml", "TOML")),
    Case("problem-unknown-kind", problem('[problem]\nkind = "maximise"\n'), SOLVE, ("kind", "maximise")),
    Case("problem-unknown-point", problem('[problem]\nkind = "optimise"\n[points]\nids = ["n9999_l5"]\n'), SOLVE,
         ("n9999_l5",)),
    Case("problem-unknown-variable", problem('[problem]\nkind = "optimise"\n[points]\nids = ["n2000_l50"]\n'
                                             '[variables]\nfree = ["boost"]\n'), SOLVE, ("boost",)),
    Case("problem-samples-zero", problem('[problem]\nkind = "follower"\nsamples = 0\n'), SOLVE, ("samples",)),
    Case("problem-engine-missing", problem('[problem]\nkind = "follower"\nengine = "nowhere.toml"\n'), SOLVE,
         ("nowhere.toml",)),
    Case("problem-load-over-100", problem('[problem]\nkind = "follower"\n[follower]\nload_pct = 150.0\n'), SOLVE,
         ("load_pct",)),
    Case("problem-no-points", problem('[problem]\nkind = "optimise"\n'), SOLVE, ("[points]",)),
    Case("problem-weights-count", problem('[problem]\nkind = "optimise"\n[points]\nids = ["n2000_l50"]\n'
                                          'weights = [1.0, 2.0]\n'), SOLVE, ("weights",)),
    # ---------------------------------------------------------------- constants files
    Case("constants-missing", {}, EXPORT_C, ("cal.toml",)),
    Case("constants-not-utf8", constants(LATIN1), EXPORT_C, ("cal.toml", "not UTF-8")),
    Case("constants-empty", constants(""), EXPORT_FMU, ("cal.toml", "empty")),
    Case("constants-no-table", constants("k_bear = 1.0\n"), EXPORT_C, ("cal.toml", "[calibration]")),
    Case("constants-other-engine", constants('name = "v8_truck"\n' + CAL_TABLE), EXPORT_C, ("v8_truck",)),
    Case("constants-missing-factor", constants(CAL_TABLE.replace("k_f = 1.0\n", "")), EXPORT_FMU, ("k_f",)),
    Case("constants-unknown-factor", constants(CAL_TABLE + "k_turbo = 1.0\n"), EXPORT_C, ("k_turbo",)),
    Case("constants-negative", constants(CAL_TABLE.replace("k_bear = 1.2", "k_bear = -1.2")), EXPORT_C,
         ("k_bear",)),
    Case("constants-nan", constants(CAL_TABLE.replace("k_valv = 1.0", "k_valv = nan")), EXPORT_C, ("k_valv",)),
    # ---------------------------------------------------------------- results targets
    Case("out-is-a-file", {"points.csv": POINTS_OK, "out": "mine"}, EVALUATE, ("out", "existing file")),
    Case("out-has-user-files", {"points.csv": POINTS_OK, "out/notes.txt": "mine"}, EVALUATE,
         ("notes.txt", "did not write")),
    Case("fmu-out-is-users-file", {"cal.toml": CAL_TABLE, "out.fmu": "mine"}, EXPORT_FMU, ("out.fmu",)),
    # ---------------------------------------------------------------- Python API
    Case("api-unknown-engine", {}, lambda _d: ml.load_engine("tormos2019"), ("tormos2019",)),
    Case("api-export-c-prefix", {}, lambda d: ml.export_c(d / "out", ml.load_engine("tormos2018"), prefix="9x",
                                                          n_samples=36), ("prefix", "9x")),
    Case("api-samples-too-few", {}, lambda _d: ml.EngineLossModel(ml.load_engine("tormos2018"),
                                                                  ml.ModelOptions(n_samples=2)), ("n_samples",)),
    Case("api-newton-steps-bool", {}, lambda _d: ml.ModelOptions(newton_steps=True),
         ("ModelOptions.newton_steps", "True", "integer >= 1")),
]


def _inputs(folder: Path, files: dict[str, str | bytes]) -> None:
    for name, content in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


_RESULT_NUMBER = re.compile(r"\b(nan|inf)\b", re.I)


def _check_refused(case: Case, folder: Path, capsys) -> str:
    before = _tree(folder)
    if callable(case.call):
        with pytest.raises(ml.MechlossError) as info:
            case.call(folder)
        lines = str(info.value).splitlines()
    else:
        status = main([arg.replace("{d}", str(folder)) for arg in case.call])
        out, err = capsys.readouterr()
        assert status != 0, f"{case.name}: accepted (exit 0)\n{out[-500:]}"
        assert "Traceback" not in err, err
        lines = [line for line in err.splitlines() if not line.startswith("[mechloss ")]   # progress lines
        assert not _RESULT_NUMBER.search(out), out
        assert len(lines) == 1 and lines[0].startswith("mechloss: error: "), err
    assert len(lines) == 1, lines
    message = lines[0]
    for word in case.words:
        assert word in message, f"{case.name}: {word!r} not in {message!r}"
    assert _tree(folder) == before, f"{case.name}: wrote {sorted(set(_tree(folder)) - set(before))}"
    return message


def _marks(case: Case):
    return [pytest.mark.xfail(strict=True, reason="awaiting spec checks")] if case.pending else []


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name, marks=_marks(c)) for c in CATALOGUE])
def test_bad_input_is_refused_clearly(case, tmp_path, capsys):
    _inputs(tmp_path, case.files)
    _check_refused(case, tmp_path, capsys)


def test_the_catalogue_covers_every_entry_point_and_class():
    assert len(CATALOGUE) >= 60 and len({c.name for c in CATALOGUE}) == len(CATALOGUE)
    commands = {c.call[0] for c in CATALOGUE if not callable(c.call)}
    assert commands == {"run", "evaluate", "describe", "calibrate", "solve", "export-c", "export-fmu"}
    assert any(callable(c.call) for c in CATALOGUE)
    classes = {c.name.split("-")[0] for c in CATALOGUE}
    assert {"engine", "points", "bench", "problem", "constants", "out", "api"} <= classes
