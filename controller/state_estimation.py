"""Robot state from wheel-encoder counts: odometry pose and body velocity."""

from __future__ import annotations

from controller.model import RobotModel
from controller.odometry import Odometry
from controller.velocity_estimation import make_estimator


class EncoderStateEstimator:
    """(X, Y, θ, v, ω) from the two absolute encoder counts of one sample.

    Pose by ``Odometry``; wheel rates by the configured ``RateEstimator``; body velocity by the
    inverse wheel kinematics. ``accel`` is the body acceleration (v̇, ω̇) predicted over the
    sample just ended, converted to wheel accelerations for the estimator's feed-forward.
    """

    def __init__(self, model: RobotModel, counts_per_rev: int, kind: str, bandwidth_hz: float,
                 pose: tuple[float, float, float], counts: tuple[int, int] = (0, 0),
                 velocity: tuple[float, float] = (0.0, 0.0), feedforward: bool = True) -> None:
        self.model = model
        self.odometry = Odometry(model, counts_per_rev, *pose, *counts)
        rate_r, rate_l = model.wheel_rates(*velocity)
        self.right = make_estimator(kind, counts_per_rev, bandwidth_hz, counts[0], rate_r)
        self.left = make_estimator(kind, counts_per_rev, bandwidth_hz, counts[1], rate_l)
        self.feedforward = feedforward

    def update(self, count_r: int, count_l: int, dt: float,
               accel: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float, float, float, float]:
        """New counts after ``dt`` [s] → (X [m], Y [m], θ [rad], v [m/s], ω [rad/s])."""
        x, y, theta = self.odometry.update(count_r, count_l)
        if self.feedforward:
            acc_r, acc_l = self.model.wheel_rates(*accel)
        else:
            acc_r = acc_l = 0.0
        rate_r = self.right.update(count_r, dt, acc_r)
        rate_l = self.left.update(count_l, dt, acc_l)
        v, omega = self.model.body_rates(rate_r, rate_l)
        return x, y, theta, v, omega
