"""Rigid-body differential-drive robot: kinematics (1) and dynamics (3), integrated by RK4.

State: pose (X, Y, θ) [m, m, rad], body velocity (v, ω) [m/s, rad/s] and the arc length s [m].
    Ẋ = v cos θ,  Ẏ = v sin θ,  θ̇ = ω,  ṡ = v,
    m v̇ = (τ_R + τ_L)/R − δ_1(t),   I ω̇ = B (τ_R − τ_L)/R − δ_2(t)       (eq. 3, C̄ = 0)
Wheels roll without slipping, so the wheel angles follow from the state:
    φ_R = (s + B(θ − θ0))/R,  φ_L = (s − B(θ − θ0))/R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_emulator.disturbances import Disturbance
from plant_emulator.settings import setting


@dataclass(frozen=True)
class RobotParameters:
    """True physical parameters of the emulated robot (the controller has its own nominal ones)."""

    mass: float = setting(1.0, "m, true robot mass [kg]", 1e-6, 1e6)
    inertia: float = setting(2.0, "I, true yaw moment of inertia [kg·m²]", 1e-6, 1e6)
    wheel_radius: float = setting(0.1, "R, true wheel radius [m]", 1e-4, 10.0)
    half_track: float = setting(0.3, "B, true half track width [m]", 1e-4, 10.0)


@dataclass(frozen=True)
class InitialState:
    """Initial pose and body velocity of the robot."""

    pose: tuple[float, float, float] = setting((1.2, -1.0, 0.0), "initial (X [m], Y [m], θ [rad])",
                                               -1e6, 1e6, length=3)
    velocity: tuple[float, float] = setting((0.0, 0.0), "initial (v [m/s], ω [rad/s])",
                                            -1e3, 1e3, length=2)


class RobotPlant:
    """Fixed-step RK4 integration of the robot with wheel torques held over each ``advance``."""

    __slots__ = (
        "_b",
        "_inv_i",
        "_inv_m",
        "_inv_r",
        "disturbance",
        "max_step",
        "omega",
        "params",
        "s",
        "t",
        "theta",
        "theta0",
        "v",
        "x",
        "y",
    )

    def __init__(self, params: RobotParameters, initial: InitialState, disturbance: Disturbance,
                 max_step: float, t0: float = 0.0) -> None:
        self.params, self.disturbance, self.max_step = params, disturbance, max_step
        self.t = t0
        self.x, self.y, self.theta = initial.pose
        self.v, self.omega = initial.velocity
        self.s = 0.0
        self.theta0 = self.theta
        self._inv_m, self._inv_i = 1.0 / params.mass, 1.0 / params.inertia
        self._inv_r, self._b = 1.0 / params.wheel_radius, params.half_track

    def wheel_angles(self) -> tuple[float, float]:
        """(φ_R, φ_L) [rad] since the start."""
        turn = self._b * (self.theta - self.theta0)
        return (self.s + turn) * self._inv_r, (self.s - turn) * self._inv_r

    def wheel_rates(self) -> tuple[float, float]:
        """(φ̇_R, φ̇_L) [rad/s]."""
        return (self.v + self._b * self.omega) * self._inv_r, (self.v - self._b * self.omega) * self._inv_r

    def advance(self, tau_r: float, tau_l: float, duration: float) -> None:
        """Integrate ``duration`` [s] in equal RK4 steps no longer than ``max_step``.

        Classical RK4 on the full state. δ depends on t only, so the stages need δ at t, t + h/2
        and t + h; the value at the end of one step is reused at the start of the next.
        """
        if duration <= 0.0:
            return
        n = max(1, math.ceil(duration / self.max_step - 1e-9))
        h = duration / n
        half, k6 = 0.5 * h, h / 6.0
        force = (tau_r + tau_l) * self._inv_r
        moment = self._b * (tau_r - tau_l) * self._inv_r
        im, ii = self._inv_m, self._inv_i
        dist = self.disturbance.value
        cos, sin = math.cos, math.sin
        t, x, y, th, s = self.t, self.x, self.y, self.theta, self.s
        v1, w1 = self.v, self.omega
        d0 = dist(t)
        for i in range(1, n + 1):
            dm = dist(t + half)
            t = self.t + i * h
            d1 = dist(t)
            a0, b0 = (force - d0[0]) * im, (moment - d0[1]) * ii   # (v̇, ω̇), stage 1
            am, bm = (force - dm[0]) * im, (moment - dm[1]) * ii   # stages 2 and 3
            a1, b1 = (force - d1[0]) * im, (moment - d1[1]) * ii   # stage 4
            v2, w2 = v1 + half * a0, w1 + half * b0
            v3, w3 = v1 + half * am, w1 + half * bm
            v4, w4 = v1 + h * am, w1 + h * bm
            th2, th3, th4 = th + half * w1, th + half * w2, th + h * w3
            c1, c2, c3, c4 = cos(th), cos(th2), cos(th3), cos(th4)
            s1, s2, s3, s4 = sin(th), sin(th2), sin(th3), sin(th4)
            x += k6 * (v1 * c1 + 2.0 * (v2 * c2 + v3 * c3) + v4 * c4)
            y += k6 * (v1 * s1 + 2.0 * (v2 * s2 + v3 * s3) + v4 * s4)
            th += k6 * (w1 + 2.0 * (w2 + w3) + w4)
            s += k6 * (v1 + 2.0 * (v2 + v3) + v4)
            v1 += k6 * (a0 + 4.0 * am + a1)
            w1 += k6 * (b0 + 4.0 * bm + b1)
            d0 = d1
        self.t, self.x, self.y, self.theta, self.s, self.v, self.omega = t, x, y, th, s, v1, w1

    def advance_drivetrain(self, drivetrain, duration: float) -> None:
        """Integrate ``duration`` [s] with wheel torques from ``drivetrain`` (state-dependent:
        torque lag, friction). Classical RK4 with the torques evaluated at every stage."""
        if drivetrain.p.is_ideal:
            self.advance(drivetrain.cmd_r, drivetrain.cmd_l, duration)
            return
        if duration <= 0.0:
            return
        n = max(1, math.ceil(duration / self.max_step - 1e-9))
        h = duration / n
        half = 0.5 * h
        dist = self.disturbance.value
        for i in range(n):
            s0 = i * h
            t0 = self.t
            d0, dm, d1 = dist(t0), dist(t0 + half), dist(t0 + h)
            v1, w1, th1 = self.v, self.omega, self.theta
            a0, b0 = self._accel(drivetrain, s0, v1, w1, d0)
            v2, w2 = v1 + half * a0, w1 + half * b0
            a1, b1 = self._accel(drivetrain, s0 + half, v2, w2, dm)
            v3, w3 = v1 + half * a1, w1 + half * b1
            a2, b2 = self._accel(drivetrain, s0 + half, v3, w3, dm)
            v4, w4 = v1 + h * a2, w1 + h * b2
            a3, b3 = self._accel(drivetrain, s0 + h, v4, w4, d1)
            th2, th3, th4 = th1 + half * w1, th1 + half * w2, th1 + h * w3
            k6 = h / 6.0
            cos, sin = math.cos, math.sin
            self.x += k6 * (v1 * cos(th1) + 2.0 * (v2 * cos(th2) + v3 * cos(th3)) + v4 * cos(th4))
            self.y += k6 * (v1 * sin(th1) + 2.0 * (v2 * sin(th2) + v3 * sin(th3)) + v4 * sin(th4))
            self.theta += k6 * (w1 + 2.0 * (w2 + w3) + w4)
            self.s += k6 * (v1 + 2.0 * (v2 + v3) + v4)
            self.v = v1 + k6 * (a0 + 2.0 * (a1 + a2) + a3)
            self.omega = w1 + k6 * (b0 + 2.0 * (b1 + b2) + b3)
            self.t = t0 + h
        drivetrain.finish(duration)

    def _accel(self, drivetrain, s: float, v: float, w: float, d: tuple[float, float]) -> tuple[float, float]:
        """(v̇, ω̇) of eq. (3) for wheel torques from ``drivetrain`` at the stage state (v, ω)."""
        inv_r, b = self._inv_r, self._b
        tr, tl = drivetrain.wheel_torques(s, (v + b * w) * inv_r, (v - b * w) * inv_r)
        return ((tr + tl) * inv_r - d[0]) * self._inv_m, (b * (tr - tl) * inv_r - d[1]) * self._inv_i
