"""Reference trajectories obey the reference kinematics and give consistent derivatives; the
waypoint spline meets its defining conditions (interpolation, C² at the knots, natural or periodic
ends), which determine a cubic spline uniquely."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.posture import wrap_angle
from controller.reference import Circle, Lemniscate, StraightLine, WaypointSpline

# built inside each test (not at import), so that mutation testing maps the constructors to it
TRAJECTORIES = {
    "circle": lambda: Circle(1.0, 1.0),
    "offset-circle": lambda: Circle(0.5, -0.25, 1.0, 2.0, 0.7),
    "line": lambda: StraightLine(0.8, 1.0, -1.0, 0.3),
    "lemniscate": lambda: Lemniscate(2.0, 0.3, 0.5, -0.5),
    "spline-closed": lambda: WaypointSpline([(0, 0), (2, 1), (4, 0), (2, -1)], 0.6, closed=True),
    "spline-open": lambda: WaypointSpline([(0, 0), (1, 1), (3, 1), (4, 3)], 0.5, closed=False),
}


def _num_derivative(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2 * h)


@pytest.mark.parametrize("name", TRAJECTORIES)
@given(t=st.floats(0.05, 25.0))
def test_reference_kinematics(name, t):
    traj = TRAJECTORIES[name]()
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
    with pytest.raises(ValueError, match=r"^a waypoint spline needs at least 3 waypoints$"):
        WaypointSpline([(0, 0), (1, 1)], 1.0)
    with pytest.raises(ValueError, match=r"^consecutive waypoints must differ$"):
        WaypointSpline([(0, 0), (0, 0), (1, 1)], 1.0, closed=False)
    short = WaypointSpline([(0, 0), (0.3, 0), (0.3, 0.2)], 1.0, closed=False)  # chords under 1 m are fine
    assert short.duration == pytest.approx(0.5)


# --- reference trajectories ---------------------------------------------------------------

def _derivs(r):
    """(ẋ, ẏ, ẍ, ÿ) of the curve from a sample: ṗ = v(cos θ, sin θ), p̈ = v̇(cos, sin) + vω(−sin, cos)."""
    c, s = math.cos(r.theta), math.sin(r.theta)
    return (r.v * c, r.v * s, r.v_dot * c - r.v * r.omega * s, r.v_dot * s + r.v * r.omega * c)


# uneven chords so that every knot interval differs
PTS = [(0.0, 0.0), (1.0, 2.0), (3.5, 2.5), (4.0, 0.0), (2.0, -1.5)]


@pytest.mark.parametrize("closed", [True, False])
def test_spline_is_the_interpolating_c2_cubic(closed):
    s = WaypointSpline(PTS, 0.7, closed=closed)
    pts = [*PTS, PTS[0]] if closed else PTS
    chords = [math.dist(a, b) for a, b in zip(pts, pts[1:])]
    assert s.knots == pytest.approx([sum(chords[:i]) / 0.7 for i in range(len(pts))])
    assert s.duration == pytest.approx(sum(chords) / 0.7)
    for knot, p in zip(s.knots[:-1], pts):
        r = s.sample(knot)
        assert (r.x, r.y) == pytest.approx(p, abs=1e-12)
    h = 1e-9
    for knot in s.knots[1:-1]:  # first and second derivative continuous across each inner knot
        assert _derivs(s.sample(knot - h)) == pytest.approx(_derivs(s.sample(knot + h)), abs=1e-6)
    start, end = _derivs(s.sample(0.0)), _derivs(s.sample(s.duration * (1 - 1e-13)))
    if closed:  # periodic: the loop closes with the same velocity and acceleration
        assert start == pytest.approx(end, abs=1e-6)
    else:  # natural: no acceleration at either end
        assert start[2:] == pytest.approx((0.0, 0.0), abs=1e-9)
        assert end[2:] == pytest.approx((0.0, 0.0), abs=1e-6)


def test_spline_third_derivative_is_piecewise_constant():
    s = WaypointSpline(PTS, 0.7, closed=False)
    # inside one segment p̈ is linear in t: its central second difference vanishes
    t0, h = 0.5 * (s.knots[1] + s.knots[2]), 1e-3
    acc = [_derivs(s.sample(t0 + k * h))[2] for k in (-1, 0, 1)]
    assert acc[0] - 2 * acc[1] + acc[2] == pytest.approx(0.0, abs=1e-9)
    r = s.sample(t0)
    # ω̇ from finite differences of ω, which the segment's third derivative feeds
    dw = (s.sample(t0 + 1e-6).omega - s.sample(t0 - 1e-6).omega) / 2e-6
    assert r.omega_dot == pytest.approx(dw, rel=1e-5, abs=1e-6)


def test_open_spline_holds_before_and_after():
    s = WaypointSpline(PTS, 0.7, closed=False)
    assert s.sample(-3.0) == s.sample(0.0)
    end = s.sample(s.duration + 2.0)
    heading = s.sample(s.duration - 1e-9).theta
    assert (end.x, end.y) == PTS[-1]
    assert end.theta == pytest.approx(heading, abs=1e-6)
    assert (end.v, end.omega, end.v_dot, end.omega_dot) == (0.0, 0.0, 0.0, 0.0)
    assert s.sample(s.duration).v == 0.0  # the hold starts at the last knot itself


def test_closed_spline_already_closed_is_not_doubled():
    s = WaypointSpline([*PTS, PTS[0]], 0.7, closed=True)
    assert len(s.knots) == len(PTS) + 1
    assert s.sample(s.duration + 0.4).x == pytest.approx(s.sample(0.4).x, abs=1e-12)


@given(st.floats(-2, 2).filter(lambda v: abs(v) > 0.05), st.floats(-2, 2).filter(lambda w: abs(w) > 1e-3),
       st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 20))
def test_circle_stays_on_its_circle(v, w, x0, y0, th0, t):
    r = Circle(v, w, x0, y0, th0).sample(t)
    rho = v / w
    cx, cy = x0 - rho * math.sin(th0), y0 + rho * math.cos(th0)  # centre: ρ to the left of the start
    assert math.hypot(r.x - cx, r.y - cy) == pytest.approx(abs(rho), rel=1e-9, abs=1e-9)
    assert (r.theta, r.v, r.omega, r.v_dot, r.omega_dot) == pytest.approx((th0 + w * t, v, w, 0.0, 0.0))


def test_line_and_lemniscate_closed_forms():
    r = StraightLine(0.8, 1.0, -1.0, 0.3).sample(2.5)
    assert (r.x, r.y, r.theta, r.v, r.omega) == pytest.approx(
        (1.0 + 2.0 * math.cos(0.3), -1.0 + 2.0 * math.sin(0.3), 0.3, 0.8, 0.0))
    lem = Lemniscate(2.0, 0.3, 0.5, -0.5)
    t = 1.7
    r = lem.sample(t)
    assert (r.x, r.y) == pytest.approx((0.5 + 2.0 * math.sin(0.3 * t), -0.5 + math.sin(0.6 * t)))
    dx, dy = 2.0 * 0.3 * math.cos(0.3 * t), 0.6 * math.cos(0.6 * t)
    assert (r.v, r.theta) == pytest.approx((math.hypot(dx, dy), math.atan2(dy, dx)))
