"""Gain rules of the online tuner, ġ, and the projection."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.gain_tuner import GainTuner, activation_slope, gain_rates


@given(st.floats(-20, 20), st.floats(0.01, 8))
def test_activation_slope_is_the_printed_formula(x, a):
    e = math.exp(-2 * a * x)
    printed = 4 * e / (e + 1) ** 2
    assert activation_slope(x, a) == pytest.approx(printed, rel=1e-9, abs=1e-300)


@given(st.floats(-5, 5), st.floats(0.1, 5))
def test_printed_g_derivative_is_minus_slope(x, a):
    # g(x) = (e^{−2ax} − 1) / (a (e^{−2ax} + 1)) = −tanh(ax)/a, so dg/dx = −ġ (errata E4)
    g = lambda u: (math.exp(-2 * a * u) - 1) / (a * (math.exp(-2 * a * u) + 1))  # noqa: E731
    h = 1e-6
    assert (g(x + h) - g(x - h)) / (2 * h) == pytest.approx(-activation_slope(x, a), rel=1e-5, abs=1e-8)


def test_activation_slope_no_overflow():
    assert 0.0 <= activation_slope(1e6, 1.0) < 1e-300
    assert activation_slope(0.0, 3.0) == 1.0


def test_gain_rates_hand_values():
    # e = (−1.2, 1, 0.3), v_r = 1, measured V = (0, 0): ġ = 1 for both
    d1, d2, d3 = gain_rates(-1.2, 1.0, 0.3, 1.0, 0.0, 0.0, (20, 1, 1), 1.0)
    assert d1 == pytest.approx(-20 * 1.44)
    assert d2 == pytest.approx(-1.0)
    assert d3 == pytest.approx(math.sin(0.3))
    assert gain_rates(-1.2, 1.0, 0.3, 1.0, 0.0, 0.0, (20, 1, 1), 1.0, sign=-1.0) == pytest.approx(
        (20 * 1.44, 1.0, -math.sin(0.3)))


def test_fixed_gains_do_not_move():
    g = GainTuner((5, 5, 5), (20, 1, 1), 1.0, ((1, 50),) * 3, adaptive=False)
    g.update(-1.2, 1.0, 0.3, 1.0, 0.0, 0.0, 0.001)
    assert (g.k1, g.k2, g.k3) == (5, 5, 5)


def test_one_euler_step():
    g = GainTuner((5, 5, 5), (20, 1, 1), 1.0, ((0.1, 50),) * 3)
    g.update(-1.2, 1.0, 0.3, 1.0, 0.0, 0.0, 0.01)
    assert (g.k1, g.k2, g.k3) == pytest.approx((5 - 0.288, 5 - 0.01, 5 + 0.01 * math.sin(0.3)))


errs = st.floats(-100, 100, allow_nan=False)


@given(st.lists(st.tuples(errs, errs, errs, st.floats(-5, 5), st.floats(-20, 20), st.floats(-20, 20)),
                min_size=1, max_size=50),
       st.sampled_from(["printed", "gradient"]), st.floats(0.0, 1e4))
def test_projection_keeps_every_gain_in_bounds(steps, sign, lam):
    bounds = ((0.5, 8.0), (1.0, 9.0), (0.2, 7.0))
    g = GainTuner((5, 5, 5), (lam, lam, lam), 1.0, bounds, sign)
    for e1, e2, e3, vr, v, w in steps:
        g.update(e1, e2, e3, vr, v, w, 0.01)
        for k, (lo, hi) in zip((g.k1, g.k2, g.k3), bounds):
            assert lo <= k <= hi


def test_initial_gains_are_projected():
    g = GainTuner((0.0, 100.0, 5.0), (1, 1, 1), 1.0, ((1, 50),) * 3)
    assert (g.k1, g.k2, g.k3) == (1, 50, 5.0)


def test_bad_sign_is_refused():
    with pytest.raises(ValueError, match="gain sign"):
        GainTuner((5, 5, 5), (1, 1, 1), 1.0, ((1, 50),) * 3, sign="up")
