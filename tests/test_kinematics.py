"""Posture error (4), Kanayama law (6)/(8), B̄ and B̄⁻¹ of (3), against hand-computed values."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.kanayama import kanayama_velocity, kinematic_lyapunov
from controller.model import RobotModel
from controller.posture import posture_error, wrap_angle

angles = st.floats(-50, 50, allow_nan=False)
coords = st.floats(-100, 100, allow_nan=False)


def test_posture_error_paper_start():
    # robot at (1.2, −1, 0), reference at (0, 0, 0): the error is the reference in the robot frame
    assert posture_error(0, 0, 0, 1.2, -1, 0) == pytest.approx((-1.2, 1.0, 0.0))


def test_posture_error_rotated_robot():
    # robot at the origin facing +Y; reference 1 m ahead of it and turned by +π/4
    e1, e2, e3 = posture_error(0, 1, math.pi / 2 + math.pi / 4, 0, 0, math.pi / 2)
    assert (e1, e2, e3) == pytest.approx((1.0, 0.0, math.pi / 4))


def test_posture_error_wraps_heading():
    _, _, e3 = posture_error(0, 0, math.pi - 0.1, 0, 0, -math.pi + 0.1)
    assert e3 == pytest.approx(-0.2)


@given(angles)
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_wrap_angle_pi_maps_to_pi():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)


@given(coords, coords, angles, coords, coords, angles)
def test_posture_error_preserves_distance(xr, yr, thr, x, y, th):
    e1, e2, _ = posture_error(xr, yr, thr, x, y, th)
    assert math.hypot(e1, e2) == pytest.approx(math.hypot(xr - x, yr - y), rel=1e-9, abs=1e-9)


def test_kanayama_hand_values():
    # e = (−1.2, 1, 0.3), v_r = 1, ω_r = 1, k = (5, 5, 5)
    v_c, w_c = kanayama_velocity(-1.2, 1.0, 0.3, 1.0, 1.0, 5, 5, 5)
    assert v_c == pytest.approx(-6.0 + math.cos(0.3))
    assert w_c == pytest.approx(1.0 + 5.0 + 5.0 * math.sin(0.3))


def test_kanayama_zero_error_gives_reference():
    assert kanayama_velocity(0, 0, 0, 0.7, -0.2, 3, 4, 5) == pytest.approx((0.7, -0.2))


def test_kinematic_lyapunov_value():
    assert kinematic_lyapunov(1.0, 2.0, math.pi / 2, 4.0) == pytest.approx(2.5 + 0.25)


def test_input_matrix_and_inverse():
    m = RobotModel()
    # B̄ (1, 0) = (1/R)(1, B) = (10, 3)
    assert m.generalised_force(1.0, 0.0) == pytest.approx((10.0, 3.0))
    # B̄⁻¹ (10, 3) = (1, 0)
    assert m.wheel_torques(10.0, 3.0) == pytest.approx((1.0, 0.0))


@given(st.floats(-50, 50), st.floats(-50, 50))
def test_wheel_rates_round_trip(v, w):
    m = RobotModel()
    assert m.body_rates(*m.wheel_rates(v, w)) == pytest.approx((v, w), abs=1e-9)
    right, left = m.wheel_rates(v, w)
    assert right == pytest.approx((v + 0.3 * w) / 0.1)
    assert left == pytest.approx((v - 0.3 * w) / 0.1)
