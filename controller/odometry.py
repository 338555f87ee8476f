"""Dead-reckoning pose from wheel-encoder counts."""

from __future__ import annotations

import math

from controller.model import RobotModel


class Odometry:
    """Pose (X [m], Y [m], θ [rad]) integrated from increments of two absolute encoder counts.

    Per sample: Δφ = 2π Δn / N, Δs = R (Δφ_R + Δφ_L)/2, Δθ = R (Δφ_R − Δφ_L)/(2B), and the
    position advances along the mid-sample heading θ + Δθ/2 (second-order; exact for arcs up to
    the chord/arc ratio). θ is kept unwrapped.
    """

    __slots__ = ("_b", "_n_l", "_n_r", "_r", "_rad_per_count", "theta", "x", "y")

    def __init__(self, model: RobotModel, counts_per_rev: int, x: float, y: float,
                 theta: float, count_r: int = 0, count_l: int = 0) -> None:
        self.x, self.y, self.theta = x, y, theta
        self._n_r, self._n_l = count_r, count_l
        self._rad_per_count = 2.0 * math.pi / counts_per_rev
        self._r, self._b = model.wheel_radius, model.half_track

    def update(self, count_r: int, count_l: int) -> tuple[float, float, float]:
        """Advance to the new absolute counts; returns the pose."""
        dphi_r = (count_r - self._n_r) * self._rad_per_count
        dphi_l = (count_l - self._n_l) * self._rad_per_count
        self._n_r, self._n_l = count_r, count_l
        ds = 0.5 * self._r * (dphi_r + dphi_l)
        dth = 0.5 * self._r * (dphi_r - dphi_l) / self._b
        mid = self.theta + 0.5 * dth
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.theta += dth
        return self.x, self.y, self.theta
