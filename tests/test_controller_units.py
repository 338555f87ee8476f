"""Unit checks of the controller's pieces whose details the broader tests leave open: the cubic
spline's defining conditions (interpolation, C² at the knots, natural or periodic ends), the
configuration plumbing (``setting``, ``build_reference``, ``check``), quantisation, the
observer's per-channel poles and measured interval, the estimators' start and first steps, and
edge values of ġ, the projection and the wrapping. Expected values are derived in each test.
"""

import dataclasses
import math

import pytest

from controller.gain_tuner import GainTuner, activation_slope, gain_rates, project
from controller.kanayama import kinematic_lyapunov
from controller.model import RobotModel
from controller.observer import DisturbanceObserver
from controller.posture import posture_error, wrap_angle
from controller.quantisation import quantise
from controller.reference import Lemniscate, StraightLine
from controller.reference_config import ReferenceConfig, build_reference
from controller.settings import setting
from controller.state_estimation import EncoderStateEstimator
from controller.torque_law import switching, torque_printed
from controller.velocity_estimation import FiniteDifference, TrackingLoop, make_estimator

N = 4096
K = 2 * math.pi / N


def test_build_reference_uses_every_field():
    r = build_reference(ReferenceConfig(kind="circle", v=0.5, omega=-0.25, start=(1.0, 2.0, 0.7))).sample(0.0)
    assert (r.x, r.y, r.theta, r.v, r.omega) == pytest.approx((1.0, 2.0, 0.7, 0.5, -0.25))
    r = build_reference(ReferenceConfig(kind="line", v=0.4, omega=3.0, start=(1.0, 2.0, 0.7))).sample(1.0)
    assert (r.x, r.y, r.theta, r.omega) == pytest.approx((1 + 0.4 * math.cos(0.7), 2 + 0.4 * math.sin(0.7), 0.7, 0))
    lem = build_reference(ReferenceConfig(kind="lemniscate", amplitude=3.0, angular_rate=0.5, centre=(1.0, -2.0)))
    r = lem.sample(math.pi)  # a quarter period: X at the centre + A, Y back at the centre
    assert (r.x, r.y) == pytest.approx((4.0, -2.0))
    wp = ((0.0, 0.0), (3.0, 0.0), (3.0, 4.0))
    open_ = build_reference(ReferenceConfig(kind="waypoints", waypoints=wp, speed=2.0, closed=False))
    assert open_.duration == pytest.approx(3.5) and open_.sample(10.0)[:2] == (3.0, 4.0)
    loop = build_reference(ReferenceConfig(kind="waypoints", waypoints=wp, speed=2.0, closed=True))
    assert loop.duration == pytest.approx(6.0)


# --- configuration ---------------------------------------------------------------------------

def test_setting_declares_default_range_and_doc():
    @dataclasses.dataclass(frozen=True)
    class Demo:
        gain: float = setting(2.0, "a gain [1/s]", 0.5, 9.0)
        pose: tuple = setting([1.0, 2.0], "a pair [m]", -1.0, 5.0, length=2)
        mode: str = setting("a", "a choice", choices=("a", "b"))

    fields = {f.name: f for f in dataclasses.fields(Demo)}
    assert fields["gain"].metadata == {"doc": "a gain [1/s]", "lo": 0.5, "hi": 9.0, "choices": None, "length": None}
    assert fields["pose"].metadata["length"] == 2 and fields["mode"].metadata["choices"] == ("a", "b")
    assert fields["mode"].metadata["lo"] is None and fields["mode"].metadata["hi"] is None
    demo = Demo()
    assert (demo.gain, demo.pose, demo.mode) == (2.0, (1.0, 2.0), "a")  # a list default → a tuple


def test_quantise_clips_then_rounds():
    assert quantise(7.3, 0.5, 5.0) == 5.0
    assert quantise(-7.3, 0.5, 5.0) == -5.0
    assert quantise(5.0, 0.0, 5.0) == 5.0 and quantise(-5.0, 0.0, 5.0) == -5.0
    assert quantise(1.26, 0.5, 5.0) == 1.5 and quantise(-1.24, 0.5, 5.0) == -1.0
    assert quantise(1.2345, 0.0, 5.0) == 1.2345


# --- observer ----------------------------------------------------------------------------------

def test_observer_channels_have_their_own_pole():
    # L = (30, 64), M̄ = (1.5, 4): unequal poles L/M̄ = 20 and 16 1/s
    obs = DisturbanceObserver((30.0, 64.0), (1.5, 4.0))
    obs.reset(0.2, -0.1, 1.0, -2.0)
    assert obs.estimate(5.0, 5.0) == (1.0, -2.0)  # no interval yet: the reset's F̂
    obs.advance(0.2, -0.1, 0.9, 0.4, 0.01)
    # held B̄τ = (0.9, 0.4), x moved by (0.03, −0.02) over 10 ms
    meas = (0.9 - 1.5 * 0.03 / 0.01, 0.4 - 4.0 * (-0.02) / 0.01)
    d = (math.exp(-20 * 0.01), math.exp(-16 * 0.01))
    expected = (d[0] * 1.0 + (1 - d[0]) * meas[0], d[1] * -2.0 + (1 - d[1]) * meas[1])
    assert obs.estimate(0.23, -0.12) == pytest.approx(expected, rel=1e-12)


def test_observer_measured_interval():
    obs = DisturbanceObserver((50.0, 50.0), (1.0, 2.0))
    obs.reset(0.0, 0.0)
    obs.set_interval(0.02)  # before the first sample there is no held torque: ignored
    assert obs.dt == 0.0
    obs.advance(0.0, 0.0, 1.0, 1.0, 0.01)
    obs.set_interval(-1.0)
    assert obs.dt == 0.01
    obs.set_interval(0.02)
    # the held B̄τ = (1, 1) with x constant for 20 ms: F̂ = 1 − e^{−(L/M) 0.02}
    assert obs.estimate(0.0, 0.0) == pytest.approx((1 - math.exp(-1.0), 1 - math.exp(-0.5)), rel=1e-12)
    obs.advance(0.0, 0.0, 1.0, 1.0, 0.02)  # the same interval announced: poles kept
    assert (obs.d1, obs.d2) == pytest.approx((math.exp(-1.0), math.exp(-0.5)))


# --- estimators --------------------------------------------------------------------------------

def test_tracking_loop_start_and_first_steps():
    bw, dt = 25.0, 1e-3
    loop = TrackingLoop(N, bw, count0=100, rate0=3.0)
    assert loop.angle == pytest.approx((100 + 0.5) * K)  # mid-count
    assert loop.rate == 3.0
    assert loop.update(105, 0.0) == 3.0  # no interval: unchanged
    z = math.exp(-2 * math.pi * bw * dt)
    alpha, beta = 1 - z * z, (1 - z) ** 2
    angle, rate = (100.5) * K, 3.0
    for count, acc in ((104, 0.0), (109, 50.0), (113, -20.0)):
        pred = angle + rate * dt + 0.5 * acc * dt * dt
        err = (count + 0.5) * K - pred
        angle, rate = pred + alpha * err, rate + acc * dt + beta / dt * err
        assert loop.update(count, dt, acc) == pytest.approx(rate, rel=1e-12)
        assert loop.angle == pytest.approx(angle, rel=1e-12)


def test_finite_difference_start_and_zero_interval():
    fd = FiniteDifference(N, count0=50, rate0=-2.0)
    assert fd.rate == -2.0
    assert fd.update(60, 0.0) == -2.0  # no interval: the old rate, but the count is taken
    assert fd.update(63, 2e-3) == pytest.approx(3 * K / 2e-3)


def test_make_estimator_passes_its_arguments():
    fd = make_estimator("finite_difference", 1000, 7.0, count0=20, rate0=1.5)
    assert isinstance(fd, FiniteDifference) and fd.rate == 1.5
    assert fd.update(21, 1e-3) == pytest.approx(2 * math.pi / 1000 / 1e-3)
    loop = make_estimator("tracking_loop", 1000, 7.0, count0=20, rate0=1.5)
    assert isinstance(loop, TrackingLoop) and loop.rate == 1.5
    assert loop.angle == pytest.approx(20.5 * 2 * math.pi / 1000)
    z = math.exp(-2 * math.pi * 7.0 * 1e-3)
    err = 2 * math.pi / 1000 * 20.5 - (loop.angle + 1.5e-3)
    assert loop.update(20, 1e-3) == pytest.approx(1.5 + (1 - z) ** 2 / 1e-3 * err)


@pytest.mark.parametrize("feedforward", [True, False])
def test_state_estimator_start_counts_velocity_and_feedforward(feedforward):
    model = RobotModel()
    est = EncoderStateEstimator(model, N, "tracking_loop", 30.0, (1.0, 2.0, 0.5), counts=(400, -300),
                                velocity=(0.6, 0.2), feedforward=feedforward)
    # the loops start at the wheel rates of V = (0.6, 0.2): (v ± Bω)/R
    assert (est.right.rate, est.left.rate) == pytest.approx(((0.6 + 0.06) / 0.1, (0.6 - 0.06) / 0.1))
    assert est.right.angle == pytest.approx(400.5 * K) and est.left.angle == pytest.approx(-299.5 * K)
    x, y, th, v, w = est.update(400, -300, 1e-3, accel=(2.0, -1.0))
    assert (x, y, th) == (1.0, 2.0, 0.5)  # counts unchanged: the odometry has not moved
    ref_r = TrackingLoop(N, 30.0, 400, (0.6 + 0.06) / 0.1)
    ref_l = TrackingLoop(N, 30.0, -300, (0.6 - 0.06) / 0.1)
    acc = ((2.0 - 0.3) / 0.1, (2.0 + 0.3) / 0.1) if feedforward else (0.0, 0.0)
    rr, rl = ref_r.update(400, 1e-3, acc[0]), ref_l.update(-300, 1e-3, acc[1])
    assert (v, w) == pytest.approx((0.05 * (rr + rl), 0.05 * (rr - rl) / 0.3), rel=1e-12)


# --- gains, switching, kinematics edges ----------------------------------------------------------

def test_activation_slope_is_even_and_safe_for_large_negative_arguments():
    assert activation_slope(-1e6, 1.0) == activation_slope(1e6, 1.0)
    assert activation_slope(-0.7, 2.0) == pytest.approx(1 / math.cosh(1.4) ** 2)


def test_gain_rates_default_to_the_printed_sign_with_separate_slopes():
    lam, a = (2.0, 3.0, 5.0), 0.8
    d = gain_rates(0.5, -0.4, 0.9, 1.3, 0.7, -1.1, lam, a)
    gv, gw = 1 / math.cosh(a * 0.7) ** 2, 1 / math.cosh(a * 1.1) ** 2
    assert d == pytest.approx((-2.0 * 0.25 * gv, -3.0 * 0.16 * gw, 5.0 * -0.4 * math.sin(0.9) * 1.3 * gw))


def test_gradient_tuner_step_and_attributes():
    g = GainTuner((5, 5, 5), (20, 1, 1), 1.0, ((0.1, 50),) * 3, "gradient")
    assert g.sign == -1.0 and g.adaptive and g.lambdas == (20, 1, 1) and g.a == 1.0
    g.update(-1.2, 1.0, 0.3, 1.0, 0.0, 0.0, 0.01)
    assert (g.k1, g.k2, g.k3) == pytest.approx((5 + 0.288, 5 + 0.01, 5 - 0.01 * math.sin(0.3)))
    assert GainTuner((5, 5, 5), (1, 1, 1), 1.0, ((1, 50),) * 3).sign == 1.0


def test_projection_each_gain_onto_its_own_bounds():
    g = GainTuner((5, 5, 5), (1e4, 1e4, 1e4), 1.0, ((1.0, 9.0), (2.0, 8.0), (3.0, 7.0)))
    g.update(3.0, 3.0, 1.0, 1.0, 0.0, 0.0, 1.0)  # k1, k2 fall far, k3 rises far
    assert (g.k1, g.k2, g.k3) == (1.0, 2.0, 7.0)
    g.update(0.0, -3.0, 1.0, 1.0, 0.0, 0.0, 1.0)  # k3 falls far
    assert g.k3 == 3.0
    assert (project(0.5, 1.0, 2.0), project(2.5, 1.0, 2.0), project(1.5, 1.0, 2.0)) == (1.0, 2.0, 1.5)


def test_switching_and_printed_law_hand_values():
    assert (switching(0.0, 0.0), switching(1e-300, 0.0), switching(-1e-300, 0.0)) == (0.0, 1.0, -1.0)
    assert switching(0.1, 0.2) == pytest.approx(math.tanh(0.5))
    model = RobotModel()  # R = 0.1, B = 0.3: B̄⁻¹(u1, u2) = 0.05 (u1 + u2/0.3, u1 − u2/0.3)
    tr, tl = torque_printed(model, 0.2, -0.1, 0.5, 0.4, 2.0, 3.0, 1.0, 0.7, -0.6, 0.0)
    u1, u2 = -3.0 * 0.2 - 1.0, -3.0 * -0.1 + 1.0
    assert tr == pytest.approx(0.05 * (u1 + u2 / 0.3) + 0.5 + 0.7)
    assert tl == pytest.approx(0.05 * (u1 - u2 / 0.3) + math.sin(0.4) / 2.0 - 0.6)


def test_kinematic_lyapunov_and_wrapping_edges():
    # J1 = (9 + 4)/2 + (1 − cos(π/3))/4 = 6.5 + 0.125
    assert kinematic_lyapunov(3.0, -2.0, math.pi / 3, 4.0) == pytest.approx(6.625)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-3.0) == pytest.approx(-3.0) and wrap_angle(2 * math.pi - 0.5) == pytest.approx(-0.5)
    assert posture_error(1.0, 1.0, 0.0, 0.0, 0.0, 2 * math.pi)[2] == pytest.approx(0.0, abs=1e-12)


def test_defaults_of_the_small_constructors():
    r = StraightLine(0.5).sample(2.0)                 # from the origin along +X
    assert (r.x, r.y, r.theta) == (1.0, 0.0, 0.0)
    r = Lemniscate(2.0, 0.3).sample(0.0)              # centred at the origin
    assert (r.x, r.y) == (0.0, 0.0)
    fd = make_estimator("finite_difference", N, 7.0)
    assert fd.rate == 0.0 and fd.update(3, 1e-3) == pytest.approx(3 * K / 1e-3)  # from count 0
    loop = make_estimator("tracking_loop", N, 7.0)
    assert loop.rate == 0.0 and loop.angle == pytest.approx(0.5 * K)
    assert FiniteDifference(N).rate == 0.0
    est = EncoderStateEstimator(RobotModel(), N, "tracking_loop", 30.0, (0.0, 0.0, 0.0))
    assert est.feedforward  # the model's acceleration is fed forward unless switched off


def test_a_zero_interval_after_running_changes_nothing():
    loop = TrackingLoop(N, 25.0)
    rate = loop.update(4, 1e-3)
    assert loop.update(9, 0.0) == rate
    obs = DisturbanceObserver((50.0, 50.0), (1.0, 2.0))
    obs.advance(0.0, 0.0, 1.0, 1.0, 0.01)
    obs.set_interval(0.0)
    assert obs.dt == 0.01


def test_wheel_order_in_the_state_estimator():
    # right wheel 8 counts, left 2: v from the sum, ω from the difference (right minus left)
    est = EncoderStateEstimator(RobotModel(), N, "finite_difference", 30.0, (0.0, 0.0, 0.0), counts=(0, 0))
    _, _, th, v, w = est.update(8, 2, 1e-3)
    assert w > 0 and th > 0 and v == pytest.approx(0.05 * 10 * K / 1e-3)


def test_tracking_loop_defaults_and_a_one_second_sample():
    loop = TrackingLoop(N, 0.5)
    assert loop.rate == 0.0 and loop.angle == pytest.approx(0.5 * K)   # count 0, at rest
    z = math.exp(-2 * math.pi * 0.5 * 1.0)
    err = 10 * K                               # 10 counts on after 1 s, nothing predicted
    assert loop.update(10, 1.0) == pytest.approx((1 - z) ** 2 / 1.0 * err, rel=1e-12)
    assert loop.angle == pytest.approx(0.5 * K + (1 - z * z) * err, rel=1e-12)


def test_printed_law_with_the_boundary_layer():
    model = RobotModel()
    tr, tl = torque_printed(model, 0.02, -0.01, 0.0, 0.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.05)
    u1, u2 = -3.0 * 0.02 - math.tanh(0.4), -3.0 * -0.01 - math.tanh(-0.2)
    assert (tr, tl) == pytest.approx((0.05 * (u1 + u2 / 0.3), 0.05 * (u1 - u2 / 0.3)))
