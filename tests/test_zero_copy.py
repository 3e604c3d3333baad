"""`ZeroCopy` gives the numbers of ``f(**args)`` (matrices, row and column vectors, scalars, defaults), reuses
its memory safely between calls and refuses what ``f`` would not take."""

import casadi as ca
import numpy as np
import pytest

from mechloss_casadi.errors import DataError, ModelError
from mechloss_casadi.zero_copy import ZeroCopy


def _function() -> ca.Function:
    a, b, c = ca.MX.sym("a", 3, 2), ca.MX.sym("b", 1, 4), ca.MX.sym("c")
    return ca.Function("f", [a, b, c], [ca.mtimes(a, ca.DM([[1.0], [2.0]])) * c, ca.sum2(b) + c, a.T * c],
                       ["a", "b", "c"], ["col", "s", "mat"], {"default_in": [0.0, 0.0, 2.5]})


def test_same_numbers_as_a_plain_call():
    f = _function()
    call = ZeroCopy(f)
    rng = np.random.default_rng(1)
    for _ in range(3):            # the bound memory is reused: each call sees only its own inputs
        args = {"a": rng.normal(size=(3, 2)), "b": rng.normal(size=4), "c": rng.normal()}
        out, ref = call(**args), f(**args)
        for name in f.name_out():
            np.testing.assert_array_equal(out[name], np.asarray(ref[name]))
            assert out[name].shape == np.asarray(ref[name]).shape
    assert call(a=np.ones((3, 2)), b=np.ones((4, 1)))["s"][0, 0] == 4.0 + 2.5      # default c, column b


def test_outputs_are_copies():
    call = ZeroCopy(_function())
    first = call(a=np.ones((3, 2)), b=np.zeros(4), c=1.0)["col"]
    call(a=np.zeros((3, 2)), b=np.zeros(4), c=1.0)
    np.testing.assert_array_equal(first, [[3.0], [3.0], [3.0]])


def test_refuses_unknown_names_wrong_shapes_and_sparse_functions():
    call = ZeroCopy(_function())
    with pytest.raises(DataError, match="no input"):
        call(x=1.0)
    with pytest.raises(DataError, match=r"input 'a' has shape \(2, 3\)"):
        call(a=np.ones((2, 3)))
    x = ca.MX.sym("x", ca.Sparsity.diag(3))
    with pytest.raises(ModelError, match="sparse"):
        ZeroCopy(ca.Function("g", [x], [x]))


def test_a_failed_evaluation_raises_naming_the_function():
    """A nonzero return code of the buffer's call (generated C reports a failure so) is never read as outputs."""
    call = ZeroCopy(_function())

    class Failed:
        def ret(self) -> int:
            return 1

    call._buffer, call._eval = Failed(), lambda: None
    with pytest.raises(ModelError, match=r"f: evaluation failed \(return code 1\)"):
        call(a=np.ones((3, 2)), b=np.zeros(4), c=1.0)
