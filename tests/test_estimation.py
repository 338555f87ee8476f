"""Odometry and wheel-rate estimators on quantised encoder counts."""

import math

import numpy as np
import pytest

from controller.model import RobotModel
from controller.odometry import Odometry
from controller.state_estimation import EncoderStateEstimator
from controller.velocity_estimation import FiniteDifference, TrackingLoop, make_estimator
from plant_emulator.disturbances import Zero
from plant_emulator.encoder import IncrementalEncoder
from plant_emulator.robot import InitialState, RobotParameters, RobotPlant

N = 4096
K = 2 * math.pi / N


def test_odometry_straight_and_turn_in_place():
    odo = Odometry(RobotModel(), N, 0.0, 0.0, 0.0)
    # both wheels one revolution: 2πR forward
    assert odo.update(N, N) == pytest.approx((2 * math.pi * 0.1, 0.0, 0.0))
    # right +n, left −n: turn in place by R·2Δφ/(2B)
    x, y, th = odo.update(N + 1000, N - 1000)
    assert (x, y) == pytest.approx((2 * math.pi * 0.1, 0.0))
    assert th == pytest.approx(0.1 * 1000 * K / 0.3)


def test_odometry_follows_the_plant_on_a_circle():
    p = RobotPlant(RobotParameters(), InitialState((0, 0, 0), (1.0, 1.0)), Zero(), 1e-3)
    enc = IncrementalEncoder(N)
    odo = Odometry(RobotModel(), N, 0.0, 0.0, 0.0)
    for _ in range(2000):  # 2 s at 1 kHz
        p.advance(0.0, 0.0, 1e-3)
        odo.update(*(enc.count(a) for a in p.wheel_angles()))
    # one count of a wheel is 0.153 mm; after 2 s the pose agrees to sub-millimetre
    assert math.hypot(odo.x - p.x, odo.y - p.y) < 1e-3
    assert abs(odo.theta - p.theta) < 2e-3


def _rate_errors(est, rate, accel=0.0, n=3000, dt=1e-3, feed=False):
    errs = []
    angle = 0.37
    for k in range(1, n):
        angle += rate * dt + 0.5 * accel * dt * dt
        rate += accel * dt
        est_rate = est.update(math.floor(angle / K), dt, accel if feed else 0.0)
        if k > n // 2:
            errs.append(est_rate - rate)
    return np.array(errs)


def test_tracking_loop_beats_finite_difference_at_constant_speed():
    fd = _rate_errors(FiniteDifference(N), 10.3)
    tl = _rate_errors(TrackingLoop(N, 40.0), 10.3)
    rms_fd, rms_tl = np.sqrt(np.mean(fd ** 2)), np.sqrt(np.mean(tl ** 2))
    # measured: 0.69 rad/s vs 0.019 rad/s (one count per ms is 1.53 rad/s)
    assert rms_fd == pytest.approx(0.69, rel=0.05)
    assert rms_tl < rms_fd / 20
    assert abs(np.mean(tl)) < 0.01  # type-2 loop: no steady-state bias at constant speed


def test_feedforward_removes_acceleration_lag():
    lag = _rate_errors(TrackingLoop(N, 10.0), 0.0, accel=20.0)
    ff = _rate_errors(TrackingLoop(N, 10.0), 0.0, accel=20.0, feed=True)
    # without feed-forward a critically damped type-2 loop lags 2a/ω_n·(…); with it, no lag
    assert np.mean(lag) < -0.1
    assert abs(np.mean(ff)) < 0.01


def test_tracking_loop_is_stable_at_any_bandwidth():
    errs = _rate_errors(TrackingLoop(N, 2000.0), 5.0)
    assert np.all(np.isfinite(errs)) and np.max(np.abs(errs)) < 10.0


def test_finite_difference_hand_value():
    fd = FiniteDifference(N)
    assert fd.update(7, 1e-3) == pytest.approx(7 * K / 1e-3)


def test_make_estimator_refuses_unknown_kind():
    with pytest.raises(ValueError, match="velocity estimator"):
        make_estimator("kalman", N, 10.0)


def test_state_estimator_gives_body_velocity():
    est = EncoderStateEstimator(RobotModel(), N, "finite_difference", 40.0, (0, 0, 0))
    # right wheel 10 counts, left 4 in 1 ms
    _x, _y, _th, v, w = est.update(10, 4, 1e-3)
    rate_r, rate_l = 10 * K / 1e-3, 4 * K / 1e-3
    assert v == pytest.approx(0.05 * (rate_r + rate_l))
    assert w == pytest.approx(0.05 * (rate_r - rate_l) / 0.3)
