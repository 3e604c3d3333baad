"""A signal's exception inside a CasADi callback stops the solve instead of being stepped around."""

import casadi as ca
import numpy as np
import pytest

from mechloss_casadi import solver_calls


class _Quadratic(ca.Callback):
    """f(x) = |x − (1, 2)|² through `solver_calls.guarded`; raises ``exc`` at evaluation ``at``."""

    def __init__(self, at: int, exc: BaseException):
        ca.Callback.__init__(self)
        self.calls, self.at, self.exc = 0, at, exc
        self.construct("quadratic", {"enable_fd": True})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(2, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, args):
        return solver_calls.guarded(lambda: self._value(args[0]), [ca.Sparsity.dense(1, 1)])

    def _value(self, x):
        self.calls += 1
        if self.calls == self.at:
            raise self.exc
        x = np.asarray(x).ravel()
        return [ca.DM((x[0] - 1.0) ** 2 + (x[1] - 2.0) ** 2)]


def _solve(f: _Quadratic) -> dict:
    x = ca.MX.sym("x", 2)
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": f(x)}, {"ipopt.print_level": 0, "ipopt.sb": "yes",
                                                          "print_time": False,
                                                          "ipopt.hessian_approximation": "limited-memory"})
    sol = solver(x0=[0.0, 0.0])
    solver_calls.raise_kept()
    return {"x": np.asarray(sol["x"]).ravel(), "success": solver.stats()["success"]}


def test_a_signal_inside_a_callback_is_raised_after_the_solve_and_nothing_is_printed(capfd):
    f = _Quadratic(at=5, exc=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        _solve(f)
    assert f.calls == 5                                        # nothing evaluated after the signal
    assert "Traceback" not in capfd.readouterr().err
    # nothing is kept for the next solve
    assert _solve(_Quadratic(at=0, exc=KeyboardInterrupt()))["x"] == pytest.approx([1.0, 2.0], abs=1e-6)


def test_an_ordinary_error_inside_a_callback_is_not_kept():
    def bug():
        raise ValueError("bug")

    with pytest.raises(ValueError):
        solver_calls.guarded(bug, [ca.Sparsity.dense(1, 1)])
    solver_calls.raise_kept()                                     # nothing kept: returns


def test_last_call_computes_once_per_distinct_arguments():
    calls = []
    kept = solver_calls.LastCall(lambda x, k: calls.append(1) or np.asarray(x) * k)
    x = np.array([1.0, 2.0])
    assert np.array_equal(kept(x, 3.0), [3.0, 6.0]) and np.array_equal(kept(x.copy(), 3.0), [3.0, 6.0])
    assert len(calls) == 1                                        # equal arguments: the kept answer
    assert np.array_equal(kept(x, 4.0), [4.0, 8.0]) and len(calls) == 2
    kept.forget()
    kept(x, 4.0)
    assert len(calls) == 3


def test_stats_of_a_solve_that_never_iterated_count_no_iterations():
    """Ipopt stops before its first iteration when its linear solver cannot be loaded (HSL's MA57, not part of
    the pip wheels); CasADi's count is then uninitialised."""
    x = ca.MX.sym("x")
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": x**2}, {"ipopt.print_level": 0, "ipopt.sb": "yes",
                                                          "print_time": False, "ipopt.linear_solver": "ma57"})
    solver(x0=1.0)
    st = solver_calls.stats(solver)
    if st["success"]:
        pytest.skip("this Ipopt has HSL's MA57")
    assert st["return_status"] == "Invalid_Option" and st["iter_count"] == 0
    solver = ca.nlpsol("t", "ipopt", {"x": x, "f": (x - 1.0)**2}, {"ipopt.print_level": 0, "ipopt.sb": "yes",
                                                                  "print_time": False})
    solver(x0=0.0)
    assert solver_calls.stats(solver)["iter_count"] == solver.stats()["iter_count"] >= 1
