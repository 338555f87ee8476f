"""Reference trajectories obey the reference kinematics and give consistent derivatives."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.posture import wrap_angle
from controller.reference import Circle, Lemniscate, StraightLine, WaypointSpline

TRAJECTORIES = {
    "circle": Circle(1.0, 1.0),
    "offset-circle": Circle(0.5, -0.25, 1.0, 2.0, 0.7),
    "line": StraightLine(0.8, 1.0, -1.0, 0.3),
    "lemniscate": Lemniscate(2.0, 0.3, 0.5, -0.5),
    "spline-closed": WaypointSpline([(0, 0), (2, 1), (4, 0), (2, -1)], 0.6, closed=True),
    "spline-open": WaypointSpline([(0, 0), (1, 1), (3, 1), (4, 3)], 0.5, closed=False),
}


def _num_derivative(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2 * h)


@pytest.mark.parametrize("name", TRAJECTORIES)
@given(t=st.floats(0.05, 25.0))
def test_reference_kinematics(name, t):
    traj = TRAJECTORIES[name]
    if name == "spline-open" and t > traj.duration - 0.01:
        return
    if name.startswith("spline") and any(abs(t % traj.duration - k) < 1e-3 for k in traj.knots):
        return  # the third derivative jumps at knots
    r = traj.sample(t)
    dx = _num_derivative(lambda u: traj.sample(u).x, t)
    dy = _num_derivative(lambda u: traj.sample(u).y, t)
    dth = wrap_angle(traj.sample(t + 1e-5).theta - traj.sample(t - 1e-5).theta) / 2e-5
    assert dx == pytest.approx(r.v * math.cos(r.theta), abs=1e-5)
    assert dy == pytest.approx(r.v * math.sin(r.theta), abs=1e-5)
    assert dth == pytest.approx(r.omega, abs=1e-4)
    assert _num_derivative(lambda u: traj.sample(u).v, t) == pytest.approx(r.v_dot, abs=1e-4)
    assert _num_derivative(lambda u: traj.sample(u).omega, t) == pytest.approx(r.omega_dot, abs=1e-3)


def test_paper_circle_values():
    r = Circle(1.0, 1.0).sample(math.pi / 2)
    # unit circle centred at (0, 1) from the origin: a quarter turn later at (1, 1) heading +Y
    assert (r.x, r.y, r.theta, r.v, r.omega) == pytest.approx((1.0, 1.0, math.pi / 2, 1.0, 1.0))


def test_spline_passes_through_waypoints():
    pts = [(0, 0), (2, 1), (4, 0), (2, -1)]
    s = WaypointSpline(pts, 0.6)
    for knot, (x, y) in zip(s.knots, pts):
        r = s.sample(knot)
        assert (r.x, r.y) == pytest.approx((x, y), abs=1e-9)
    assert s.sample(s.duration + 0.3).x == pytest.approx(s.sample(0.3).x)


def test_open_spline_stops_at_the_end():
    s = WaypointSpline([(0, 0), (1, 1), (3, 1)], 0.5, closed=False)
    r = s.sample(s.duration + 5)
    assert (r.x, r.y, r.v, r.omega) == (3.0, 1.0, 0.0, 0.0)


def test_spline_refuses_too_few_or_repeated_points():
    with pytest.raises(ValueError, match="at least 3"):
        WaypointSpline([(0, 0), (1, 1)], 1.0)
    with pytest.raises(ValueError, match="differ"):
        WaypointSpline([(0, 0), (0, 0), (1, 1)], 1.0, closed=False)
