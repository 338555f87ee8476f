"""Posture error of eq. (4) and angle wrapping."""

from __future__ import annotations

import math

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Wrap an angle [rad] into (−π, π]."""
    wrapped = math.fmod(angle + math.pi, _TWO_PI)
    if wrapped <= 0.0:
        wrapped += _TWO_PI
    return wrapped - math.pi


def posture_error(x_r: float, y_r: float, theta_r: float, x: float, y: float,
                  theta: float) -> tuple[float, float, float]:
    """Eq. (4): the reference pose expressed in the robot frame.

    e1 = cos θ (X_r − X) + sin θ (Y_r − Y)   [m, along the robot's heading]
    e2 = −sin θ (X_r − X) + cos θ (Y_r − Y)  [m, to the robot's left]
    e3 = θ_r − θ wrapped to (−π, π]          [rad]
    """
    dx, dy = x_r - x, y_r - y
    c, s = math.cos(theta), math.sin(theta)
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(theta_r - theta)
