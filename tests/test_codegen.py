"""C export: gcc -Wall -Werror builds it, the compiled library equals the Python model over the whole reference
map, its Jacobian equals central differences of itself, the C API refuses bad input, the example program runs,
and a constants file that does not match the engine is refused."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mechloss_casadi import COMPONENTS, EngineLossModel, ModelOptions, SpecError, load_engine
from mechloss_casadi.cli import main
from mechloss_casadi.codegen import (
    STATUS,
    CompiledModel,
    build_shared,
    export_c,
    input_ports,
    jacobian_ports,
    load_constants,
    loss_ports,
)
from mechloss_casadi.model import POINT_INPUTS
from mechloss_casadi.points import reference_map

N = 180
ROOT = Path(__file__).resolve().parent.parent
GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not on PATH: the C export cannot be compiled here")
STATUS_CODE = {name: value for name, value, _ in STATUS}
CONSTANTS = """name = "tormos2018"
[calibration]
k1_pis = 0.9
k2_pis_per_rpm = 2e-4
k_bear = 1.3
k_valv = 0.8
k_cool = 1.1
k_oil = 0.95
k_f = 1.05
source = "test constants"
"""


@pytest.fixture(scope="module")
def spec():
    return load_engine("tormos2018")


@pytest.fixture(scope="module")
def export(spec, tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    constants = folder / "constants.toml"
    constants.write_text(CONSTANTS)
    return export_c(folder / "c", spec, constants=constants, n_samples=N)


@pytest.fixture(scope="module")
def compiled(export, tmp_path_factory):
    if GCC is None:
        pytest.skip("gcc not on PATH: the C export cannot be compiled here")
    build = tmp_path_factory.mktemp("build")
    return CompiledModel(build_shared(export, build, opt="-O0"), export), build


@pytest.fixture(scope="module")
def reference(spec, export):
    """The in-Python model over the whole reference map, with the constants file's factors."""
    model = EngineLossModel(spec, ModelOptions(n_samples=N))
    points = reference_map(spec)
    traces = model.complete_traces(points, None)
    return points, traces, model.evaluate(points, traces, np.array(export.factors))


def _point(points, i) -> np.ndarray:
    return np.nan_to_num(points.loc[i, list(POINT_INPUTS)].to_numpy(float), nan=0.0)


def _inputs(points, traces, i):
    return _point(points, i), traces["p_cyl"][i], traces["p_v2"][i], traces["p_v3"][i]


def _constants(text: str, folder: Path):
    path = folder / "constants.toml"
    path.write_text(text)
    return load_constants(path, load_engine("tormos2018"))


def test_constants_become_documented_defaults(export, tmp_path):
    k = _constants(CONSTANTS, tmp_path)
    assert export.factors == tuple(k.vector())
    assert k.k2_pis == pytest.approx(2e-4 * 60 / (2 * np.pi), rel=1e-12)   # per rpm → per rad/s
    header = export.files["api_h"].read_text()
    assert f"#define MECHLOSS_FACTORS_DEFAULT {{{', '.join(repr(v) for v in export.factors)}}}" in header
    assert "source: test constants" in header


@pytest.mark.parametrize(("text", "message"), [
    (CONSTANTS.replace("k_f = 1.05\n", ""), r"missing \['k_f'\]"),
    (CONSTANTS.replace("k_f = 1.05\n", "k_f = 1.05\nk_extra = 2.0\n"), r"8 factor\(s\).*unknown \['k_extra'\]"),
    (CONSTANTS.replace("k_oil = 0.95\nk_f = 1.05\n", ""), r"5 factor\(s\), the engine needs 7"),
    (CONSTANTS.replace('name = "tormos2018"', 'name = "other_engine"'), "other_engine"),
    ("[calib]\nk1_pis = 1.0\n", r"no \[calibration\] table"),
    (CONSTANTS.replace("k_bear = 1.3", "k_bear = -1.0"), "k_bear"),
], ids=["missing", "unknown", "count", "engine", "no-table", "bounds"])
def test_mismatching_constants_are_refused(text, message, tmp_path):
    with pytest.raises(SpecError, match=message):
        _constants(text, tmp_path)


def test_cli_refuses_a_mismatching_constants_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(CONSTANTS.replace("k_valv = 0.8\n", ""))
    assert main(["export-c", "--out", str(tmp_path / "c"), "--constants", str(bad), "--samples", "36"]) == 2
    assert "missing ['k_valv']" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_header_documents_every_port_with_unit_and_shape(export):
    header = export.files["api_h"].read_text()
    for port in (*input_ports(N, 4), *loss_ports(N, 4), *jacobian_ports()):
        row = re.search(rf"^ \*   \d+\s+{port.name}\s+(\d+) x (\d+)\s+(\S+)", header, re.MULTILINE)
        assert row, port.name
        assert (int(row[1]), int(row[2])) == port.shape and row[3] == port.unit.split()[0], port.name
    for name, value, _ in STATUS:
        assert f"#define MECHLOSS_{name} {value}" in header


def test_generated_files_need_only_the_c_library(export, compiled):
    allowed = {"math.h", "stddef.h", "string.h", "stdlib.h", "stdio.h", "mechloss.h", "mechloss_model.h"}
    for path in export.directory.glob("*.[ch]"):
        includes = set(re.findall(r'#include [<"]([^>"]+)[>"]', path.read_text()))
        assert includes <= allowed, (path.name, includes - allowed)
    _, build = compiled
    linked = subprocess.run(["ldd", str(build / "libmechloss.so")], capture_output=True, text=True).stdout
    assert "python" not in linked.lower() and "casadi" not in linked.lower()


@needs_gcc
def test_compiled_library_equals_python_model_on_the_whole_map(compiled, reference):
    model_c, _ = compiled
    points, traces, res = reference
    assert len(points) == 28
    n, z = N, 4
    for i in range(len(points)):
        out = model_c.evaluate(*_inputs(points, traces, i))    # factors NULL → the constants file's defaults
        for j, c in enumerate(COMPONENTS):
            for suffix, name in (("_raw", "raw"), ("", "power"), ("_fmep", "fmep"), ("_fuel_share", "fuel_share")):
                assert out[name][j, 0] == pytest.approx(res[f"{c}{suffix}"].iloc[i], rel=1e-10), (i, c, name)
        for name in ("N_fr", "N_a", "N_total", "oil_dp", "coolant_flow_used"):
            assert out[name][0, 0] == pytest.approx(res[name].iloc[i], rel=1e-10), (i, name)
        for name in ("rod_film", "main_film", "cam_lambda"):
            assert out[name].shape[0] == n
            assert out[name].min() == pytest.approx(res[f"{name}_min"].iloc[i], rel=1e-10), (i, name)
        assert out["rod_film"].shape == (n, z) and out["residual_norm"][0, 0] <= 1e-8


@needs_gcc
def test_explicit_factors_override_the_defaults(compiled, reference, spec):
    model_c, _ = compiled
    points, traces, res = reference
    other = np.array([1.2, 0.0, 0.7, 1.4, 1.0, 1.0, 2.0])
    out = model_c.evaluate(*_inputs(points, traces, 5), factors=other)
    k_pis = other[0] + other[1] * points["speed"].iloc[5]
    scale = np.array([k_pis, *other[2:], *np.ones(len(COMPONENTS) - 6)])   # auxiliaries carry no factor
    raw = np.array([res[f"{c}_raw"].iloc[5] for c in COMPONENTS])
    np.testing.assert_allclose(out["power"][:, 0], scale * raw, rtol=1e-10)


@needs_gcc
def test_jacobian_equals_central_differences_of_the_compiled_function(compiled, reference):
    model_c, _ = compiled
    points, traces, _ = reference
    for i in (13,):                              # n2500_l50, mid-map
        point, *tr = _inputs(points, traces, i)
        point[5] = 1.6e-3                        # coolant flow > 0 so that both difference sides are valid
        jac = model_c.evaluate(point, *tr, jacobian=True)
        value = model_c.evaluate(point, *tr)
        nominal = np.array([300.0, 2e-3, 370.0, 360.0, 1e8, 1.6e-3])
        for j in range(len(POINT_INPUTS)):
            h = 1e-5 * nominal[j]
            up, down = point.copy(), point.copy()
            up[j] += h
            down[j] -= h
            f_up, f_down = model_c.evaluate(up, *tr), model_c.evaluate(down, *tr)
            for name in ("power", "N_fr", "N_a", "N_total", "fmep"):
                fd = (f_up[name][:, 0] - f_down[name][:, 0]) / (2 * h)
                exact = jac[f"d_{name}"].reshape(-1, len(POINT_INPUTS))[:, j]
                # scaled by the output's size and the input's nominal value: dimensionless sensitivities
                scale = np.maximum(np.abs(value[name][:, 0]), 1e-300) / nominal[j]   # absent ones: 0 W
                np.testing.assert_allclose(exact / scale, fd / scale, atol=1e-6, err_msg=f"{i} d{name}/d{j}")


@needs_gcc
@pytest.mark.parametrize("entry", ["evaluate", "evaluate_jacobian"])
def test_c_api_refuses_bad_input_with_documented_status(entry, compiled, reference):
    model_c, _ = compiled
    points, traces, _ = reference
    good = list(_inputs(points, traces, 3))
    sizes = model_c.export.sizes

    def status(*args, **work) -> str:
        code = model_c.call(entry, *args, **work)[0]
        return next(name for name, value in STATUS_CODE.items() if value == code)

    for k in range(4):
        assert status(*good[:k], None, *good[k + 1:]) == "ERR_NULL", k
    assert status(*good, n_w=sizes["W"] - 1) == "ERR_WORK"
    assert status(*good, n_iw=sizes["IW"] - 1) == "ERR_WORK"
    for j, bad in ((0, -1.0), (0, 1e-3), (1, -1e-6), (2, np.inf), (3, np.nan), (4, -1.0), (5, -1e-3)):
        point = good[0].copy()
        point[j] = bad                  # outside the channel vocabulary's range (channels.CHANNELS) or not finite
        assert status(point, *good[1:]) == "ERR_INPUT", j
    motored = good[0].copy()
    motored[1] = 0.0                    # fuel = 0: a motored point, inside the vocabulary's range
    assert status(motored, *good[1:]) == "OK"
    for k in (1, 2, 3):
        trace = good[k].copy()
        trace[7, k] = np.nan if k == 1 else 0.0
        assert status(*good[:k], trace, *good[k + 1:]) == "ERR_INPUT", k
    assert status(*good, np.full(7, np.nan)) == "ERR_INPUT"
    if entry == "evaluate":   # (the Jacobian entry runs the same check after each tangent)
        huge = good[1] * 1e300  # finite and positive, passes the check, but the powers overflow: refused
        assert status(good[0], huge, *good[2:]) == "ERR_NONFINITE"
        assert "NaN" in model_c.status_message(STATUS_CODE["ERR_NONFINITE"])


@needs_gcc
def test_example_program_prints_the_breakdown(compiled, export, reference):
    model_c, build = compiled
    exe = build / "example"
    subprocess.run([GCC, "-O0", "-Wall", "-Werror", f"-I{export.directory}", str(ROOT / "examples/c_api/main.c"),
                    str(build / "mechloss_model.o"), str(build / "mechloss.o"), "-lm", "-o", str(exe)], check=True)
    done = subprocess.run([str(exe), str(export.files["example_point"]), str(export.files["example_traces"])],
                          capture_output=True, text=True, check=True)
    point = pd.read_csv(export.files["example_point"]).to_numpy()[0]
    traces = pd.read_csv(export.files["example_traces"]).to_numpy()[:, 1:]
    z = export.n_cylinders
    out = model_c.evaluate(point, traces[:, :z], traces[:, z:2 * z], traces[:, 2 * z:])
    printed = float(re.search(r"N_total = (\S+) W", done.stdout)[1])
    assert printed == pytest.approx(out["N_total"][0, 0], rel=1e-15)
    points, _, res = reference
    i = int(np.flatnonzero(points["point_id"] == "n2000_l50")[0])
    assert printed == pytest.approx(res["N_total"].iloc[i], rel=1e-10)
    for c in COMPONENTS:
        assert re.search(rf"^{c}\s+[\d.]+", done.stdout, re.MULTILINE), c


def test_export_rejects_a_bad_prefix(spec, tmp_path):
    with pytest.raises(SpecError, match="prefix"):
        export_c(tmp_path / "x", spec, prefix="Bad__name", n_samples=36)


def test_fmu_runs_in_fmpy_and_equals_the_python_model(spec, tmp_path):
    """The FMU (FMI 3.0 model exchange, CasADi DaeBuilder) opened, validated and run by FMPy, a client we did
    not write; outputs at its start point and at changed inputs equal the Python model."""
    fmpy = pytest.importorskip("fmpy", reason="fmpy not installed: the FMU cannot be run here")
    from fmpy.validation import validate_fmu
    if GCC is None:
        pytest.skip("gcc not on PATH: the FMU cannot be compiled here")
    n = 36
    path = tmp_path / "mechloss.fmu"
    assert main(["export-fmu", "--out", str(path), "--samples", str(n)]) == 0
    assert validate_fmu(str(path)) == []
    model = EngineLossModel(spec, ModelOptions(n_samples=n))
    points = reference_map(spec)
    points = points[points["point_id"] == "n2000_l50"].reset_index(drop=True)
    traces = model.complete_traces(points, None)
    names = ["power_piston", "power_oil_pump", "N_fr", "N_a", "N_total", "fmep_bearings", "residual_norm"]
    for change in ({}, {"speed": 300.0, "T_oil": 390.0, "p_cyl_5_2": 3e6, "k_bear": 1.7}):
        result = fmpy.simulate_fmu(str(path), start_values=change, stop_time=1e-3, output=names)
        pts = points.assign(**{k: v for k, v in change.items() if k in POINT_INPUTS})
        tr = {k: v.copy() for k, v in traces.items()}
        tr["p_cyl"][0, 5, 2] = change.get("p_cyl_5_2", tr["p_cyl"][0, 5, 2])
        factors = np.array(spec.calibration.vector())
        factors[2] = change.get("k_bear", factors[2])
        res = model.evaluate(pts, {k: tr[k] for k in ("p_cyl", "p_v2", "p_v3")}, factors)
        expected = {"power_piston": res["piston"], "power_oil_pump": res["oil_pump"], "N_fr": res["N_fr"],
                    "N_a": res["N_a"], "N_total": res["N_total"], "fmep_bearings": res["bearings_fmep"]}
        for name, value in expected.items():
            assert result[name][-1] == pytest.approx(float(value.iloc[0]), rel=1e-10), (change, name)
        assert result["residual_norm"][-1] <= 1e-8
