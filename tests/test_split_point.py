"""One point on two threads (`split_point`): the two compiled halves and their combination give `fast`'s numbers
on the reference engine and at a motoring point; the split's plan gives the model's numbers and covers every
output once on several engines (in CasADi's VM: no gcc); a worker's exception reaches the caller; concurrent
callers get their own answers; no thread per model; a forked child works; without a compiler the single call is
kept. The compiled model and its halves go to the on-disk cache (built once, ≈ 30 s of gcc)."""

import dataclasses
import os
import select
import signal
import threading
import warnings

import casadi as ca
import numpy as np
import pytest

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine, reference_map
from mechloss_casadi import compiled as cm
from mechloss_casadi import split_point as sp
from mechloss_casadi.errors import DataError
from mechloss_casadi.zero_copy import ZeroCopy

N = 180
#: engines whose split is checked in CasADi's VM (no gcc): 4, 3 and 1 cylinders, a V6, flat tappets and rollers,
#: water- and air-cooled, with and without auxiliaries
ENGINES = ("tormos2018", "tormos2018_roller", "inline3", "lombardini15ld500", "v6")


def _spec(name: str):
    if name.endswith("_roller"):
        spec = load_engine(name.removesuffix("_roller"))
        return dataclasses.replace(spec, valvetrain=dataclasses.replace(spec.valvetrain, follower="roller",
                                                                        roller_slip=True))
    return load_engine(name)


@pytest.fixture(scope="module")
def vm_models():
    return {name: EngineLossModel(_spec(name), ModelOptions(n_samples=N), compiled=False) for name in ENGINES}


@pytest.fixture(scope="module")
def compiled_model():
    """The reference engine compiled (the model and its halves built once into the on-disk cache)."""
    if cm.compiler() is None:
        pytest.skip("no C compiler")
    return EngineLossModel(load_engine("tormos2018"), ModelOptions(n_samples=N), compiled=True)


def _point_args(model, row: int = 5, motoring: bool = False) -> dict:
    points = reference_map(model.spec).iloc[[row]].reset_index(drop=True)
    if motoring:
        points.loc[0, "fuel"] = 0.0
    return model.arguments(points)[0]


def _assert_same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for key in a:
        assert a[key].shape == b[key].shape, key
        scale = np.max(np.abs(a[key]))
        assert np.max(np.abs(a[key] - b[key])) <= 1e-12 * scale, key


@pytest.mark.parametrize("name", ENGINES)
def test_split_gives_the_function_on_every_engine(vm_models, name):
    model = vm_models[name]
    split = sp.SplitPoint(model.function, sp.split_plan(model.function), False)
    for args in (_point_args(model), _point_args(model, row=0, motoring=True)):
        _assert_same(ZeroCopy(model.function)(**args), split(**args))


@pytest.mark.parametrize("name", ENGINES)
def test_plan_covers_every_output_once(vm_models, name):
    f = vm_models[name].function
    plan = sp.split_plan(f)
    rows = sorted(i for half in plan.raw_rows for i in half)
    assert rows == list(range(f.size1_out("raw")))
    leaves = [n for half in plan.leaves for n in half]
    combined = plan.combination.name_out()
    assert sorted([*leaves, *combined, "raw"]) == sorted(f.name_out())
    assert "residual_norm" in leaves and "raw" in plan.combination.name_in()
    assert plan.costs[1] <= sp.MAX_SHARE * plan.total and 0.0 < plan.costs[0] <= plan.costs[1]


def test_compiled_two_threads_give_the_single_call(compiled_model):
    model = compiled_model
    assert isinstance(model.numeric(1, 2), sp.SplitPoint)
    assert isinstance(model.numeric(1, 1), ZeroCopy) and model.numeric(1, 1).function is model.fast
    for args in (_point_args(model), _point_args(model, row=0, motoring=True)):
        _assert_same(model.numeric(1, 1)(**args), model.numeric(1, 2)(**args))
    out = model.numeric(1, 2)(**_point_args(model, motoring=True))
    assert np.all(out["fuel_share"] == 0.0) and np.all(out["power"][:3] > 0.0)


def test_evaluate_of_one_point_is_that_of_one_thread(compiled_model):
    points = reference_map(compiled_model.spec).iloc[[3]]
    a, b = compiled_model.evaluate(points, threads=1), compiled_model.evaluate(points, threads=2)
    assert a.equals(b)


def _toy() -> ca.Function:
    """raw = (a(x), b(y), 0) of two independent inputs, power = k₀·raw, total and a trace of y."""
    x, y, k = ca.MX.sym("x", 40), ca.MX.sym("y", 40), ca.MX.sym("k", 2)
    raw = ca.vertcat(ca.sum1(ca.exp(ca.sin(x) * ca.cos(x))), ca.sum1(ca.log(1 + y**2) * ca.exp(y)), 0)
    return ca.Function("toy", [x, y, k], [raw, k[0] * raw, ca.sum1(raw), ca.sqrt(y)], ["x", "y", "k"],
                       ["raw", "power", "total", "trace"])


def _toy_args(shift: float = 0.0) -> dict:
    return {"x": np.linspace(0, 1, 40) + shift, "y": np.linspace(1, 2, 40) + shift, "k": [2.0, 3.0]}


def test_toy_split_equals_the_function():
    f = _toy()
    plan = sp.split_plan(f)
    assert plan.raw_rows == ((0, 2), (1,)) and plan.leaves == ((), ("trace",))     # the cheaper half first
    assert plan.halves[0].name_in() == ["x"] and plan.halves[1].name_in() == ["y"]
    _assert_same(ZeroCopy(f)(**_toy_args()), sp.SplitPoint(f, plan, False)(**_toy_args()))


def test_an_exception_of_the_worker_half_reaches_the_caller(monkeypatch):
    f = _toy()
    split = sp.SplitPoint(f, sp.split_plan(f), False)

    def broken():
        raise RuntimeError("half 0 failed")

    monkeypatch.setattr(split.halves[0], "run", broken)     # the half the worker runs
    with pytest.raises(RuntimeError, match="half 0 failed"):
        split(**_toy_args())
    monkeypatch.undo()
    with pytest.raises(DataError, match="'y' has shape"):
        split(**{**_toy_args(), "y": np.ones(3)})
    with pytest.raises(DataError, match="no input"):
        split(**_toy_args(), z=1.0)
    _assert_same(ZeroCopy(f)(**_toy_args()), split(**_toy_args()))   # the worker still serves


def test_concurrent_callers_get_their_own_answers(compiled_model):
    model = compiled_model
    split = model.numeric(1, 2)
    cases = [_point_args(model, row) for row in (2, 20)]
    expected = [model.numeric(1, 1)(**args) for args in cases]
    failures = []

    def caller(i: int) -> None:
        try:
            for _ in range(25):
                out = split(**cases[i])
                if any(not np.array_equal(out[k], expected[i][k]) for k in out):
                    failures.append(i)
        except BaseException as err:      # a thread's exception would otherwise only be printed
            failures.append(err)

    threads = [threading.Thread(target=caller, args=(i,)) for i in (0, 1, 0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []


def test_one_worker_thread_for_any_number_of_models():
    f = _toy()
    _assert_same(ZeroCopy(f)(**_toy_args()), sp.SplitPoint(f, sp.split_plan(f), False)(**_toy_args()))
    before = threading.active_count()
    for shift in range(20):
        split = sp.SplitPoint(f, sp.split_plan(f), False)
        _assert_same(ZeroCopy(f)(**_toy_args(shift)), split(**_toy_args(shift)))
    assert threading.active_count() == before


def test_a_forked_child_starts_its_own_worker_with_fresh_locks():
    """Forked while another thread holds every lock of a call (the split's, the worker's, a half's): the child's
    own worker thread and fresh locks still answer (a held copy of a lock would never be released there)."""
    f = _toy()
    split = sp.SplitPoint(f, sp.split_plan(f), False)
    expected = ZeroCopy(f)(**_toy_args())["total"]
    split(**_toy_args())                                   # the parent's worker runs
    locks = [split._lock, sp.WORKER._lock, split.halves[0].lock]
    for lock in locks:
        lock.acquire()
    read, write = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)   # fork of a process with threads (Python 3.12+)
        pid = os.fork()
    if pid == 0:
        try:
            with split.halves[0].lock:
                ok = np.array_equal(split(**_toy_args())["total"], expected)
            os.write(write, b"1" if ok else b"0")
        finally:
            os._exit(0)
    for lock in locks:
        lock.release()
    os.close(write)
    ready, _, _ = select.select([read], [], [], 60.0)
    answer = os.read(read, 1) if ready else b"timeout"
    if not ready:
        os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    assert answer == b"1"
    _assert_same(ZeroCopy(f)(**_toy_args()), split(**_toy_args()))   # the parent's split still serves


def test_without_a_compiler_one_point_is_one_call(monkeypatch):
    monkeypatch.setattr(cm, "compiler", lambda: None)
    model = EngineLossModel(load_engine("tormos2018"), ModelOptions(n_samples=36), compiled="auto")
    monkeypatch.setenv(cm.SWITCH_ENV, "1")
    with pytest.warns(RuntimeWarning, match="virtual machine"):
        assert model.split is None
    assert isinstance(model.numeric(1, 2), ZeroCopy) and model.numeric(1, 2).function is model.function
    vm = EngineLossModel(load_engine("tormos2018"), ModelOptions(n_samples=36), compiled=False)
    assert vm.split is None and vm.numeric(1, 2).function is vm.function


def test_a_half_left_in_the_vm_keeps_the_single_compiled_call(compiled_model, monkeypatch):
    """"auto" keeps a half whose build failed in the VM: the split would then be slower than the one call."""
    monkeypatch.setenv(cm.SWITCH_ENV, "1")
    model = EngineLossModel(compiled_model.spec, ModelOptions(n_samples=N), compiled="auto")
    assert model.fast is not model.function                          # the model itself is compiled (cache hit)
    monkeypatch.setattr(sp.compiled_mod, "fast_function", lambda g, mode="auto": g)
    assert model.split is None and model.numeric(1, 2).function is model.fast


def test_a_one_point_last_chunk_builds_no_split(vm_models, monkeypatch):
    model = vm_models["tormos2018"]
    points = reference_map(model.spec).iloc[:3].reset_index(drop=True)
    calls, numeric = [], model.numeric

    def spy(m: int, threads: int = 2):
        calls.append((m, threads))
        return numeric(m, threads)

    monkeypatch.setattr(model, "numeric", spy)
    chunked = model.evaluate(points, chunk_size=2)
    assert calls == [(2, 2), (1, 1)]
    whole = model.evaluate(points)
    np.testing.assert_array_equal(chunked["N_total"].to_numpy(), whole["N_total"].to_numpy())
