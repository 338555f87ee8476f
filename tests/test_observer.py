"""Disturbance observer (11): V-driven converges to δ, η-driven to F = M̄V̇_c + δ."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.observer import DisturbanceObserver

M = (1.0, 2.0)


def run_velocity_driven(delta, tau_force, gains, dt=1e-3, steps=3000):
    obs = DisturbanceObserver(gains, M, "velocity")
    v = [0.3, -0.2]
    obs.reset(*v)
    for k in range(steps):
        f = (tau_force[0] * math.sin(0.01 * k), tau_force[1] * math.cos(0.02 * k))
        obs.advance(v[0], v[1], f[0], f[1], dt)
        for i in range(2):  # exact plant step for held force: M v̇ = f − δ
            v[i] += (f[i] - delta[i]) / M[i] * dt
    return obs.estimate(*v)


@given(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
       st.tuples(st.floats(20, 200), st.floats(20, 200)))
def test_velocity_driven_observer_converges_to_delta(delta, force, gains):
    est = run_velocity_driven(delta, force, gains)
    # exact for held force and constant δ: 3 s is > 30 time constants for L ≥ 20
    assert est == pytest.approx(delta, abs=1e-6)


@given(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), st.tuples(st.floats(-2, 2), st.floats(-2, 2)))
def test_eta_driven_observer_converges_to_total_disturbance(delta, vc_rate):
    obs = DisturbanceObserver((50.0, 50.0), M, "eta")
    dt = 1e-3
    v = [0.0, 0.0]
    obs.reset(0.0, 0.0)
    force = (0.7, -0.4)
    for k in range(3000):
        t = k * dt
        eta = (v[0] - vc_rate[0] * t, v[1] - vc_rate[1] * t)
        obs.advance(eta[0], eta[1], force[0], force[1], dt)
        for i in range(2):
            v[i] += (force[i] - delta[i]) / M[i] * dt
    t = 3000 * dt
    est = obs.estimate(v[0] - vc_rate[0] * t, v[1] - vc_rate[1] * t)
    total = (M[0] * vc_rate[0] + delta[0], M[1] * vc_rate[1] + delta[1])
    assert est == pytest.approx(total, abs=1e-6)


def test_exact_discretisation_is_stable_where_euler_is_not():
    # pole L/M = 5000 1/s at T = 1 ms: explicit Euler would multiply the error by −4 per step
    obs = DisturbanceObserver((5000.0, 5000.0), (1.0, 1.0))
    obs.reset(0.0, 0.0, 10.0, 10.0)
    obs.advance(0.0, 0.0, 1.0, 1.0, 1e-3)
    for _ in range(100):
        obs.advance(0.0, 0.0, 1.0, 1.0, 1e-3)
    assert obs.estimate(0.0, 0.0) == pytest.approx((1.0, 1.0))


def test_first_order_response_hand_value():
    # F̂ starts at 0; B̄τ = (1, 1) held and V stays 0, so the momentum balance says δ = (1, 1):
    # after one step F̂ = 1 − e^{−(L/M) T}
    obs = DisturbanceObserver((50.0, 50.0), (1.0, 2.0))
    obs.reset(0.0, 0.0)
    obs.advance(0.0, 0.0, 1.0, 1.0, 0.01)
    assert obs.estimate(0.0, 0.0) == pytest.approx((1 - math.exp(-0.5), 1 - math.exp(-0.25)))
    # V rose by 0.01 m/s in that step: δ_meas,1 = 1 − 1·0.01/0.01 = 0
    assert obs.estimate(0.01, 0.0)[0] == pytest.approx(0.0)


def test_estimate_does_not_change_state():
    obs = DisturbanceObserver((50.0, 50.0), (1.0, 2.0))
    obs.advance(0.0, 0.0, 1.0, 1.0, 0.01)
    assert obs.estimate(0.3, 0.1) == obs.estimate(0.3, 0.1)


def test_bad_input_kind_refused():
    with pytest.raises(ValueError, match="observer input"):
        DisturbanceObserver((1, 1), (1, 1), "acceleration")
