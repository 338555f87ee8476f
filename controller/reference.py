"""Reference trajectories q_r(t) = (X_r, Y_r, θ_r) with v_r, ω_r and their time derivatives.

Every trajectory satisfies the reference kinematics Ẋ_r = v_r cos θ_r, Ẏ_r = v_r sin θ_r,
θ̇_r = ω_r (the printed matrix of the paper has a spurious column; see docs/errata.md).
Units: metres, radians, seconds.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol


class ReferenceSample(NamedTuple):
    """The reference at one instant: pose, body velocities and their derivatives (SI)."""

    x: float
    y: float
    theta: float
    v: float
    omega: float
    v_dot: float
    omega_dot: float


class Trajectory(Protocol):
    def sample(self, t: float) -> ReferenceSample:
        """The reference at time ``t`` [s]."""


class Circle:
    """Constant v_r [m/s] and ω_r [rad/s] from a start pose: the paper's unit circle.

    θ_r = θ0 + ω_r t, X_r = X0 + (v_r/ω_r)(sin θ_r − sin θ0), Y_r = Y0 − (v_r/ω_r)(cos θ_r − cos θ0).
    With ω_r = 0 it is a straight line.
    """

    def __init__(self, v: float, omega: float, x0: float = 0.0, y0: float = 0.0,
                 theta0: float = 0.0) -> None:
        self.v, self.omega = v, omega
        self.x0, self.y0, self.theta0 = x0, y0, theta0

    def sample(self, t: float) -> ReferenceSample:
        v, w, th0 = self.v, self.omega, self.theta0
        th = th0 + w * t
        if abs(w) < 1e-12:
            return ReferenceSample(self.x0 + v * t * math.cos(th0), self.y0 + v * t * math.sin(th0),
                                   th0, v, 0.0, 0.0, 0.0)
        rho = v / w
        return ReferenceSample(self.x0 + rho * (math.sin(th) - math.sin(th0)),
                               self.y0 - rho * (math.cos(th) - math.cos(th0)),
                               th, v, w, 0.0, 0.0)


class StraightLine(Circle):
    """Constant speed v_r [m/s] along heading θ0 from (X0, Y0)."""

    def __init__(self, v: float, x0: float = 0.0, y0: float = 0.0, theta0: float = 0.0) -> None:
        super().__init__(v, 0.0, x0, y0, theta0)


def sample_from_derivatives(x: float, y: float, dx: float, dy: float, ddx: float, ddy: float,
                            dddx: float, dddy: float) -> ReferenceSample:
    """Reference from a planar curve p(t) and its first three time derivatives.

    v = |ṗ|, θ = atan2(ẏ, ẋ), ω = (ẋÿ − ẏẍ)/v², v̇ = (ẋẍ + ẏÿ)/v,
    ω̇ = ((ẋy⃛ − ẏx⃛) v² − 2 (ẋÿ − ẏẍ)(ẋẍ + ẏÿ)) / v⁴.  Needs v > 0.
    """
    v2 = dx * dx + dy * dy
    v = math.sqrt(v2)
    cross = dx * ddy - dy * ddx
    dot = dx * ddx + dy * ddy
    omega = cross / v2
    omega_dot = ((dx * dddy - dy * dddx) * v2 - 2.0 * cross * dot) / (v2 * v2)
    return ReferenceSample(x, y, math.atan2(dy, dx), v, omega, dot / v, omega_dot)


class Lemniscate:
    """Figure-eight of Gerono: X = X0 + A sin(Ωt), Y = Y0 + (A/2) sin(2Ωt).

    ``amplitude`` A [m], ``angular_rate`` Ω [rad/s]; the speed never reaches zero.
    """

    def __init__(self, amplitude: float, angular_rate: float, x0: float = 0.0,
                 y0: float = 0.0) -> None:
        self.a, self.w, self.x0, self.y0 = amplitude, angular_rate, x0, y0

    def sample(self, t: float) -> ReferenceSample:
        a, w = self.a, self.w
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        return sample_from_derivatives(
            self.x0 + a * s1, self.y0 + 0.5 * a * s2,
            a * w * c1, a * w * c2,
            -a * w * w * s1, -2 * a * w * w * s2,
            -a * w ** 3 * c1, -4 * a * w ** 3 * c2)


def _spline_second_derivatives(knots: Sequence[float], values: Sequence[float],
                               closed: bool) -> list[float]:
    """Second derivatives at the knots of a natural (open) or periodic (closed) cubic spline."""
    import numpy as np  # set-up only, never on the control path

    n = len(knots)
    h = [knots[i + 1] - knots[i] for i in range(n - 1)]
    a = np.zeros((n, n))
    rhs = np.zeros(n)
    if closed:  # values[-1] == values[0]; unknowns M_0..M_{n-2}, M_{n-1} = M_0
        m = n - 1
        a = np.zeros((m, m))
        rhs = np.zeros(m)
        for i in range(m):
            hp, hn = h[i - 1], h[i]
            a[i, (i - 1) % m] += hp
            a[i, i] += 2 * (hp + hn)
            a[i, (i + 1) % m] += hn
            # the point before waypoint 0 is waypoint n−2 (values[n−1] is waypoint 0 again)
            rhs[i] = 6 * ((values[i + 1] - values[i]) / hn - (values[i] - values[(i - 1) % m]) / hp)
        sol = list(np.linalg.solve(a, rhs))
        return [*sol, sol[0]]
    a[0, 0] = a[-1, -1] = 1.0
    for i in range(1, n - 1):
        a[i, i - 1], a[i, i], a[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
        rhs[i] = 6 * ((values[i + 1] - values[i]) / h[i] - (values[i] - values[i - 1]) / h[i - 1])
    return list(np.linalg.solve(a, rhs))


class WaypointSpline:
    """Smooth path through waypoints: a cubic spline in time for X(t) and Y(t).

    Knot times are chord lengths divided by ``speed`` [m/s] (the mean speed). ``closed`` makes
    the path a periodic loop (the first waypoint is appended at the end); an open path stops at
    its last waypoint, after which the reference holds that pose with v_r = ω_r = 0.
    """

    def __init__(self, waypoints: Sequence[tuple[float, float]], speed: float,
                 closed: bool = True) -> None:
        pts = [tuple(map(float, p)) for p in waypoints]
        if len(pts) < 3:
            raise ValueError("a waypoint spline needs at least 3 waypoints")
        if closed and pts[0] != pts[-1]:
            pts.append(pts[0])
        knots = [0.0]
        for (x0, y0), (x1, y1) in itertools.pairwise(pts):
            d = math.hypot(x1 - x0, y1 - y0)
            if d <= 0.0:
                raise ValueError("consecutive waypoints must differ")
            knots.append(knots[-1] + d / speed)
        self.closed = closed
        self.knots = knots
        self.duration = knots[-1]
        self.xs = [p[0] for p in pts]
        self.ys = [p[1] for p in pts]
        self.mx = _spline_second_derivatives(knots, self.xs, closed)
        self.my = _spline_second_derivatives(knots, self.ys, closed)

    @staticmethod
    def _segment(u: float, h: float, p0: float, p1: float, m0: float,
                 m1: float) -> tuple[float, float, float, float]:
        """Value and three derivatives of one cubic segment at local time u ∈ [0, h]."""
        w = h - u
        val = (m0 * w ** 3 + m1 * u ** 3) / (6 * h) + (p0 / h - m0 * h / 6) * w + (p1 / h - m1 * h / 6) * u
        d1 = (-m0 * w * w + m1 * u * u) / (2 * h) - (p0 / h - m0 * h / 6) + (p1 / h - m1 * h / 6)
        d2 = (m0 * w + m1 * u) / h
        d3 = (m1 - m0) / h
        return val, d1, d2, d3

    def sample(self, t: float) -> ReferenceSample:
        if self.closed:
            t = t % self.duration
        elif t >= self.duration:
            end = self.sample(self.duration * (1 - 1e-12))
            return ReferenceSample(self.xs[-1], self.ys[-1], end.theta, 0.0, 0.0, 0.0, 0.0)
        t = max(t, 0.0)
        i = 0
        while i < len(self.knots) - 2 and t > self.knots[i + 1]:
            i += 1
        h = self.knots[i + 1] - self.knots[i]
        u = t - self.knots[i]
        x = self._segment(u, h, self.xs[i], self.xs[i + 1], self.mx[i], self.mx[i + 1])
        y = self._segment(u, h, self.ys[i], self.ys[i + 1], self.my[i], self.my[i + 1])
        return sample_from_derivatives(x[0], y[0], x[1], y[1], x[2], y[2], x[3], y[3])
