"""Crank-angle grid: periods, spectral accuracy of the cycle mean, firing angles, cylinder phase shifts."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy import integrate, special

from mechloss_casadi.cycle import CycleGrid
from mechloss_casadi.errors import SpecError


def test_periods_and_steps_of_two_and_four_strokes():
    four, two = CycleGrid(720, 4), CycleGrid(360, 2)
    assert four.period == pytest.approx(4 * math.pi) and two.period == pytest.approx(2 * math.pi)
    assert four.step == pytest.approx(math.radians(1.0)) and two.step == pytest.approx(math.radians(1.0))
    assert four.cam_ratio == 0.5 and two.cam_ratio == 1.0
    a = four.alpha
    assert a.shape == (720,) and a[0] == 0.0 and a[-1] == pytest.approx(4 * math.pi - four.step)


@pytest.mark.parametrize("n", [24, 48, 720])
def test_mean_is_spectrally_accurate(n):
    # exp(sin(α/2)) has period 4π; its cycle mean is the modified Bessel function I0(1) (Abramowitz &
    # Stegun 9.6.19). The periodic rectangle rule converges geometrically: 24 points already reach 1e-14.
    grid = CycleGrid(n, 4)
    y = np.exp(np.sin(grid.alpha / 2))
    assert grid.mean(y) == pytest.approx(special.i0(1.0), rel=1e-13)


def test_mean_matches_quadrature_and_works_on_columns_and_casadi():
    grid = CycleGrid(64, 2)
    f = lambda a: 1.0 / (2.0 + np.cos(a)) + np.sin(3 * a) ** 2  # noqa: E731
    exact = integrate.quad(f, 0.0, 2 * math.pi, epsabs=1e-13)[0] / (2 * math.pi)
    y = f(grid.alpha)
    assert grid.mean(y) == pytest.approx(exact, rel=1e-12)
    two = np.column_stack([y, 2 * y])
    np.testing.assert_allclose(grid.mean(two), [exact, 2 * exact], rtol=1e-12)
    x = ca.SX.sym("x", grid.n_samples)
    fun = ca.Function("m", [x], [grid.mean(x)])
    assert float(fun(y)) == pytest.approx(exact, rel=1e-12)
    assert float(grid.mean(ca.DM(y))) == pytest.approx(exact, rel=1e-12)


@pytest.mark.parametrize(("order", "strokes", "expected_deg"), [
    ((1, 3, 4, 2), 4, [0, 540, 180, 360]),              # inline 4: cylinder 3 fires 180° after 1
    ((1, 5, 3, 6, 2, 4), 4, [0, 480, 240, 600, 120, 360]),  # inline 6, 120° apart
    ((1, 3, 2), 2, [0, 240, 120]),                      # 2-stroke 3-cylinder, 120° apart
    ((1,), 4, [0]),
])
def test_firing_angles(order, strokes, expected_deg):
    angles = CycleGrid(720, strokes).firing_angles(order)
    np.testing.assert_allclose(np.degrees(angles), expected_deg, atol=1e-12)


@pytest.mark.parametrize("order", [(1, 2, 2, 4), (0, 1, 2, 3), (1, 2, 4), ()])
def test_bad_firing_orders(order):
    with pytest.raises(SpecError, match="firing_order"):
        CycleGrid().firing_angles(order)


def test_delay_has_roll_semantics_and_shifts_the_trace():
    grid = CycleGrid(72, 4)  # 10° steps
    f = lambda a: np.exp(np.sin(a / 2)) + np.cos(a)  # noqa: E731, period 4π
    y = f(grid.alpha)
    for angle in grid.firing_angles((1, 3, 4, 2)):
        delayed = grid.delay(y, angle)
        k = grid.shift_samples(angle)
        np.testing.assert_array_equal(delayed, np.roll(y, k))
        np.testing.assert_allclose(delayed, f(grid.alpha - angle), rtol=1e-12)  # y_k(α) = y_1(α − φ)


@pytest.mark.parametrize("kind", ["SX", "MX", "DM"])
def test_delay_casadi_equals_numpy(kind):
    grid = CycleGrid(36, 4)
    y = np.random.default_rng(1).normal(size=(36, 2))
    angle = math.radians(140.0)
    expected = np.roll(y, 7, axis=0)
    if kind == "DM":
        got = grid.delay(ca.DM(y), angle).full()
    else:
        sym = getattr(ca, kind).sym("y", 36, 2)
        got = ca.Function("d", [sym], [grid.delay(sym, angle)])(y).full()
    np.testing.assert_array_equal(got, expected)


def test_delay_by_zero_or_full_cycle_is_identity_and_negative_angles_wrap():
    grid = CycleGrid(36, 4)
    y = np.arange(36.0)
    assert grid.delay(y, 0.0) is y
    np.testing.assert_array_equal(grid.delay(y, grid.period), y)
    np.testing.assert_array_equal(grid.delay(y, -grid.step), np.roll(y, -1))


def test_angle_off_grid_is_rejected():
    with pytest.raises(SpecError, match="not a multiple of the grid step"):
        CycleGrid(720, 4).shift_samples(math.radians(0.5))


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"strokes": 3}, "strokes"),
    ({"n_samples": 4}, "n_samples"),
    ({"n_samples": 720.5}, "n_samples"),
    ({"n_samples": 720.0}, "n_samples"),
    ({"n_samples": "720"}, "n_samples"),
    ({"n_samples": None}, "n_samples"),
    ({"n_samples": True}, "n_samples"),
])
def test_bad_grids(kwargs, field):
    with pytest.raises(SpecError, match=field):
        CycleGrid(**kwargs)


def test_numpy_integer_sample_count_is_normalised():
    grid = CycleGrid(np.int64(48))
    assert type(grid.n_samples) is int
    x = ca.MX.sym("x", 48)
    assert grid.delay(x, grid.period / 4).shape == (48, 1)


def test_cycles_per_second_counts_two_revolutions_per_four_stroke_cycle():
    from mechloss_casadi.cycle import cycles_per_second

    omega = 3000.0 * math.pi / 30.0                # 3000 rpm = 50 rev/s
    assert cycles_per_second(omega, 4) == pytest.approx(25.0, rel=1e-15)
    assert cycles_per_second(omega, 2) == pytest.approx(50.0, rel=1e-15)
    with pytest.raises(SpecError, match="strokes = 3"):
        cycles_per_second(omega, 3)
