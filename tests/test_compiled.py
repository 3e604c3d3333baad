"""Compiled fast path: the generated C of ``cycle_losses`` gives CasADi's VM numbers (reference map, 1- and
3-cylinder engines), the NLPs differentiate the function that is evaluated (central differences of the
compiled values), and the on-disk cache is hit, rebuilt when corrupt and bypassed without a compiler."""

import os

import casadi as ca
import numpy as np
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine, reference_map
from mechloss_casadi import compiled as cm
from mechloss_casadi.errors import CompilerError, SpecError
from mechloss_casadi.optimisation import LossOptimiser

N = 180


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mechloss_cache")
    old = os.environ.get(cm.CACHE_ENV)
    os.environ[cm.CACHE_ENV] = str(folder)
    yield folder
    os.environ.pop(cm.CACHE_ENV) if old is None else os.environ.__setitem__(cm.CACHE_ENV, old)


@pytest.fixture(scope="module")
def models(cache):
    """One compiled model per built-in engine (4, 1 and 3 cylinders), each library built once."""
    out = {}
    for name in ("tormos2018", "lombardini15ld500", "inline3"):
        model = EngineLossModel(load_engine(name), ModelOptions(n_samples=N), compiled=True)
        assert model.fast.class_name() == "External"
        out[name] = model
    return out


def _deviation(a, b) -> float:
    """max |a − b| / max |a| of one output (0 where both are 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(a))
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(b)))


@pytest.mark.parametrize("name", ["tormos2018", "lombardini15ld500", "inline3"])
def test_compiled_equals_vm_on_the_reference_map(models, name):
    model = models[name]
    points = reference_map(model.spec)
    args, _ = model.arguments(points)
    m = len(points)
    vm = model.function.map(m)(**args)
    c = model.mapped(m)(**args)
    assert c.keys() == vm.keys()
    for key in vm:
        if key == "residual_norm":   # rounding-level values: both below the acceptance limit
            assert np.all(np.asarray(c[key]) < 1e-12) and np.all(np.asarray(vm[key]) < 1e-12)
        else:
            assert _deviation(vm[key], c[key]) <= 1e-12, key


def test_evaluate_uses_the_compiled_function(models):
    model = models["tormos2018"]
    points = reference_map(model.spec).iloc[:3]
    vm = EngineLossModel(model.spec, ModelOptions(n_samples=N), compiled=False)
    assert vm.fast is vm.function
    a, b = vm.evaluate(points), model.evaluate(points)
    for column in ("N_fr", "N_a", "N_total", "piston", "bearings", "valvetrain", "oil_pump", "rod_film_min"):
        assert _deviation(a[column], b[column]) <= 1e-12, column


def test_nlp_derivatives_are_those_of_the_compiled_values(models):
    """dN_total/dT_oil of the symbolic graph (what Ipopt gets) = central difference of the compiled values."""
    model = models["tormos2018"]
    points = reference_map(model.spec).iloc[[5]]
    args, _ = model.arguments(points)
    T = ca.MX.sym("T")
    total = model.mapped(1, symbolic=True).call({**args, "T_oil": T})["N_total"]
    slope = float(ca.Function("slope", [T], [ca.jacobian(total, T)])(args["T_oil"]))
    h = 1e-3   # K: the cycle-sampled powers have curvature on a 0.01 K scale (benchmarks/README.md)
    up, down = (float(model.fast(**{**args, "T_oil": args["T_oil"] + s})["N_total"]) for s in (h, -h))
    assert (up - down) / (2 * h) == pytest.approx(slope, rel=1e-6)


def _toy() -> ca.Function:
    x = ca.MX.sym("x", 3)
    return ca.Function("toy", [x], [ca.sum1(ca.exp(x) * ca.sin(x))], ["x"], ["y"])


def _compiled(f) -> ca.Function:
    return cm.compiled_function(f, cm.compiler())


def test_second_build_is_a_cache_hit(cache, monkeypatch):
    f = _toy()
    first = _compiled(f)
    libraries = sorted(cache.glob("*.so"))

    def refuse(*args, **kwargs):
        raise AssertionError("recompiled although the library is cached")

    monkeypatch.setattr(cm, "_build", refuse)
    again = _compiled(f)
    assert sorted(cache.glob("*.so")) == libraries
    x = [0.1, 0.7, -1.3]
    assert float(again(x)) == float(first(x)) == pytest.approx(float(f(x)), rel=1e-15)


def test_corrupt_library_is_rebuilt(cache):
    f = _toy()
    _compiled(f)
    key = cm.cache_key(f, cm.compiler(), cm.FLAGS)
    library = cache / f"{key}.so"
    library.write_bytes(b"not a shared library")
    rebuilt = _compiled(f)
    assert library.read_bytes()[:4] == b"\x7fELF"
    assert float(rebuilt([0.3, 0.2, 0.1])) == pytest.approx(float(f([0.3, 0.2, 0.1])), rel=1e-15)


def test_key_changes_with_the_model_and_the_flags():
    f, cc = _toy(), cm.compiler()
    x = ca.MX.sym("x", 3)
    g = ca.Function("toy", [x], [ca.sum1(ca.exp(x) * ca.cos(x))], ["x"], ["y"])
    keys = {cm.cache_key(f, cc, cm.FLAGS), cm.cache_key(g, cc, cm.FLAGS), cm.cache_key(f, cc, ("-O1",))}
    assert len(keys) == 3


def test_without_a_compiler_auto_falls_back_and_true_refuses(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv(cm.SWITCH_ENV, "1")
    f = _toy()
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert cm.fast_function(f, "auto") is f
    with pytest.raises(CompilerError, match="no C compiler"):
        cm.fast_function(f, True)
    assert cm.fast_function(f, False) is f


def test_switch_values(monkeypatch):
    monkeypatch.setenv(cm.SWITCH_ENV, "0")
    assert not cm.wanted("auto") and cm.wanted(True) and not cm.wanted(False)
    monkeypatch.setenv(cm.SWITCH_ENV, "1")
    assert cm.wanted("auto")
    with pytest.raises(SpecError, match="compiled = 'yes'"):
        EngineLossModel(load_engine("tormos2018"), ModelOptions(n_samples=N), compiled="yes")


def test_cache_folder_default_and_override(monkeypatch, tmp_path):
    monkeypatch.delenv(cm.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cm.cache_dir() == tmp_path / "mechloss_casadi"
    monkeypatch.setenv(cm.CACHE_ENV, str(tmp_path / "elsewhere"))
    assert cm.cache_dir() == tmp_path / "elsewhere"


def _elementwise() -> ca.Function:
    """Loops of the kinds the model has: transcendental functions, fmin/fmax (with NaN) over 64 elements."""
    x, y = ca.MX.sym("x", 64), ca.MX.sym("y", 64)
    out = [ca.exp(x) * ca.log1p(ca.fabs(y)), ca.expm1(-x) + ca.erf(y) + ca.power(ca.fabs(x) + 1, y),
           ca.fmin(x, y), ca.fmax(x, y), ca.cos(x) * ca.log(ca.fabs(y) + 0.5)]
    return ca.Function("loops", [x, y], [ca.vertcat(*out)], ["x", "y"], ["r"])


def _loop_inputs():
    rng = np.random.default_rng(7)
    x, y = rng.uniform(-3, 3, 64), rng.uniform(-3, 3, 64)
    x[[3, 10]], y[[5, 10]] = np.nan, np.nan      # fmin/fmax return the other argument of a NaN, as C's do
    return x, y


@pytest.mark.parametrize("vector", [True, False])
def test_vectorised_and_scalar_builds_give_the_vm_numbers(cache, monkeypatch, vector):
    if not vector:
        monkeypatch.setattr(cm, "vector_functions", lambda: ())
    elif not cm.vector_functions():
        pytest.skip("no libmvec on this machine")
    f = _elementwise()
    x, y = _loop_inputs()
    vm, c = np.asarray(f(x, y)).ravel(), np.asarray(_compiled(f)(x, y)).ravel()
    np.testing.assert_array_equal(np.isnan(c), np.isnan(vm))
    np.testing.assert_allclose(c, vm, rtol=1e-14, atol=1e-300)   # libmvec: ≤ 4 ulp
    library = cache / f"{cm.cache_key(f, cm.compiler(), cm.FLAGS)}.so"
    assert (b"_ZGV" in library.read_bytes()) is vector         # the loops call libmvec's vector variants


def test_compiled_nlp_sweep_gives_the_vm_optimum(cache, monkeypatch):
    """``LossOptimiser(compiled=True)``: the point solves' one sweep (rows and Jacobian) is a library of the cache,
    and the optimum, its multipliers and shadow prices are those of CasADi's VM."""
    monkeypatch.setattr(cm, "FLAGS", ("-O0", *cm.FLAGS[1:]))    # the wiring, not gcc's optimiser: a 1 s build
    model = EngineLossModel(load_engine("tormos2018"), ModelOptions(n_samples=N), compiled=False)
    point = reference_map(model.spec).query("point_id == 'n2500_l25'").reset_index(drop=True)
    before = set(cache.glob("*.so"))
    compiled = LossOptimiser(model, point, compiled=True).solve()
    assert len(set(cache.glob("*.so")) - before) == 1
    vm = LossOptimiser(model, point).solve()
    assert compiled.objective == pytest.approx(vm.objective, rel=1e-12)
    assert np.allclose(compiled.x, vm.x, rtol=0, atol=1e-10)
    for table in ("constraints", "bounds"):
        a, b = getattr(compiled, table)["shadow_price"], getattr(vm, table)["shadow_price"]
        assert np.allclose(a, b, rtol=1e-8, atol=1e-12 * np.abs(b).max())
    with pytest.raises(SpecError, match="compiled"):
        LossOptimiser(model, point, compiled="yes")
