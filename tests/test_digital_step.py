"""The digital control step shared by the firmware and ``simulate --mode digital``: counter
unwrapping across the 32-bit wrap, prediction through a missing sample by the model."""

import math

from hypothesis import given
from hypothesis import strategies as st

from controller.config import ControllerConfig
from controller.digital_step import CountUnwrapper, DigitalControlStep
from controller.model import RobotModel
from controller.reference import Circle


def _wrap32(n: int) -> int:
    """An unbounded count as the drive's signed 32-bit 0x6064 shows it."""
    return ((n + 2**31) % 2**32) - 2**31


@given(st.integers(-2**31, 2**31 - 1), st.lists(st.integers(-2**30, 2**30), max_size=50))
def test_unwrapper_recovers_the_unbounded_count(start, steps):
    u = CountUnwrapper(_wrap32(start))
    n = start
    for d in steps:
        n += d
        assert u.update(_wrap32(n)) - _wrap32(start) == n - start


def _step(pose=(0.0, 0.0, 0.0)):
    return DigitalControlStep(ControllerConfig(), RobotModel(), Circle(1.0, 1.0, 0.0, 0.0, 0.0), 4096, 1e-3,
                              pose, (0, 0), signs=(1, -1))


def test_signs_turn_raw_positions_into_forward_counts():
    s = _step()
    assert s.counts(100, 100) == (100, -100)


def test_prediction_moves_by_velocity_and_model_acceleration():
    s = _step()
    s.state = (1.0, 2.0, 0.5, 0.8, 0.4)   # a state the estimator gave
    a, b = s.controller.predicted_acceleration()
    t0 = s.t
    x, y, th, v, w = s.predict()
    dt = 1e-3
    mid = 0.5 + 0.5 * 0.4 * dt
    assert (x, y) == (1.0 + 0.8 * dt * math.cos(mid), 2.0 + 0.8 * dt * math.sin(mid))
    assert (th, v, w) == (0.5 + 0.4 * dt, 0.8 + a * dt, 0.4 + b * dt)
    assert s.t == t0 + dt and s.predicted == 1


def test_control_samples_the_reference_at_the_control_time():
    s = _step()
    s.measure(0, 0, 0.25, 0.25)
    out = s.control(s.state)
    ref = Circle(1.0, 1.0, 0.0, 0.0, 0.0).sample(0.25)
    assert s.reference() == ref and out.v_r == ref.v
