"""Torque law (12): the consistent form makes V̇ of (14) negative; the printed form does not."""

import math
import random

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.kanayama import kanayama_velocity
from controller.model import RobotModel
from controller.torque_law import switching, torque_consistent, torque_printed

MODEL = RobotModel()


def lyapunov_rate(law, e1, e2, e3, eta1, eta2, v_r, w_r, k, f1, f2, eps=0.0):
    """V̇ of eq. (14) with fixed gains and exact compensation F̂ = F."""
    k1, k2, k3, k4, k5 = k
    v_c, w_c = kanayama_velocity(e1, e2, e3, v_r, w_r, k1, k2, k3)
    v, w = v_c + eta1, w_c + eta2
    de1 = -v + w * e2 + v_r * math.cos(e3)  # eq. (5)
    de2 = -w * e1 + v_r * math.sin(e3)
    de3 = w_r - w
    tau = law(MODEL, eta1, eta2, e1, e3, k2, k4, k5, f1, f2, eps)
    bt1, bt2 = MODEL.generalised_force(*tau)
    m_deta1, m_deta2 = bt1 - f1, bt2 - f2  # M̄ η̇ = B̄τ − F, eq. (10)
    return e1 * de1 + e2 * de2 + de3 * math.sin(e3) / k2 + eta1 * m_deta1 + eta2 * m_deta2


small = st.floats(-3, 3, allow_nan=False)
gain = st.floats(0.1, 20)


@given(small, small, st.floats(-math.pi, math.pi), small, small, st.floats(0, 2), small,
       st.tuples(gain, gain, gain, gain, gain), st.floats(-10, 10), st.floats(-10, 10))
def test_consistent_law_gives_the_derived_negative_rate(e1, e2, e3, eta1, eta2, v_r, w_r, k, f1, f2):
    rate = lyapunov_rate(torque_consistent, e1, e2, e3, eta1, eta2, v_r, w_r, k, f1, f2)
    k1, k2, k3, k4, k5 = k
    expected = (-k1 * e1 ** 2 - v_r * k3 / k2 * math.sin(e3) ** 2 - k4 * (eta1 ** 2 + eta2 ** 2)
                - k5 * (abs(eta1) + abs(eta2)))
    assert rate == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert rate <= 1e-9


def printed_minus_consistent(e1, e3, eta1, eta2, k2, f1, f2):
    """V̇(printed) − V̇(consistent), derived: with c = (e1, sin e3 / k2) + F̂ the printed law gives
    B̄τ = −k4η − k5s(η) + B̄c instead of ... + c, so the difference is ηᵀ(B̄c − c)."""
    c1, c2 = e1 + f1, math.sin(e3) / k2 + f2
    bc1, bc2 = MODEL.generalised_force(c1, c2)
    return eta1 * (bc1 - c1) + eta2 * (bc2 - c2)


def test_printed_law_violates_the_lyapunov_decrease():
    """On 2000 random states (seed 12) the printed law makes V̇ > 0 exactly where the derived
    rate −k1e1² − v_r(k3/k2)sin²e3 − k4|η|² − k5(|η1|+|η2|) + ηᵀ(B̄c − c) is positive."""
    rng = random.Random(12)
    positive = derived = 0
    n = 2000
    k = (5, 5, 5, 5, 5)
    for _ in range(n):
        args = [rng.uniform(-3, 3) for _ in range(2)] + [rng.uniform(-math.pi, math.pi)]
        args += [rng.uniform(-3, 3) for _ in range(2)] + [rng.uniform(0, 2), rng.uniform(-3, 3)]
        f1, f2 = rng.uniform(-5, 5), rng.uniform(-5, 5)
        rate = lyapunov_rate(torque_printed, *args, k, f1, f2)
        positive += rate > 0
        e1, _e2, e3, eta1, eta2, v_r, _w_r = args
        consistent = (-5 * e1 ** 2 - v_r * math.sin(e3) ** 2 - 5 * (eta1 ** 2 + eta2 ** 2)
                      - 5 * (abs(eta1) + abs(eta2)))
        derived += consistent + printed_minus_consistent(e1, e3, eta1, eta2, 5, f1, f2) > 0
    assert positive == derived
    assert positive > n // 10                 # not a corner case: a fifth of the states
    REGRESSION_POSITIVE_SEED_12 = 426         # copied from a run (same draws): a regression value
    assert positive == REGRESSION_POSITIVE_SEED_12


def test_printed_law_counterexample():
    # e = 0, η = (0.1, 0), F = (5, 0): the printed law adds F̂ outside B̄⁻¹, so B̄τ carries
    # B̄F̂ = (50, 15) instead of F̂ = (5, 0): V̇ = 0.1(−0.5 − 5 + 45) = 3.95 > 0
    args = (0.0, 0.0, 0.0, 0.1, 0.0, 1.0, 1.0, (5, 5, 5, 5, 5), 5.0, 0.0)
    assert lyapunov_rate(torque_consistent, *args) == pytest.approx(-0.55)
    assert lyapunov_rate(torque_printed, *args) == pytest.approx(3.95)


def test_consistent_law_hand_value():
    # η = 0, e1 = 1, e3 = 0, F̂ = 0: u = (1, 0) → τ = B̄⁻¹(1, 0) = (R/2)(1, 1) = (0.05, 0.05)
    assert torque_consistent(MODEL, 0, 0, 1.0, 0.0, 5, 5, 5, 0, 0, 0) == pytest.approx((0.05, 0.05))
    # η = (0, 0.2) with sign: u2 = −5·0.2 − 5 = −6 → τ = (R/2)(±u2/B) = ∓0.05·20
    assert torque_consistent(MODEL, 0, 0.2, 0.0, 0.0, 5, 5, 5, 0, 0, 0) == pytest.approx((-1.0, 1.0))


def test_switching_sign_and_boundary_layer():
    assert (switching(2.0, 0), switching(-1e-9, 0), switching(0.0, 0)) == (1, -1, 0)
    assert switching(0.05, 0.05) == pytest.approx(math.tanh(1.0))
