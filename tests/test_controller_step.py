"""One step of the tracking controller, ``TrackingController.compute`` / ``advance``, against the
paper's equations written out here independently: posture error (4), Kanayama law (8), η of (9),
the exactly discretised observer (11) (see controller/observer.py's derivation), the torque law
(12) with B̄⁻¹ inverted numerically from B̄ of (3), and the printed gain rules with projection.
A short closed loop (3 s simulated, ~30 ms) against a rigid-body plant written here checks that the errors shrink.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.config import ControllerConfig
from controller.digital_step import CountUnwrapper, DigitalControlStep
from controller.model import RobotModel
from controller.reference import Circle, ReferenceSample
from controller.state_estimation import EncoderStateEstimator
from controller.tracking_controller import TrackingController

MODEL = RobotModel(mass=1.3, inertia=2.2, wheel_radius=0.12, half_track=0.28)
B_BAR = np.array([[1.0, 1.0], [MODEL.half_track, -MODEL.half_track]]) / MODEL.wheel_radius
B_INV = np.linalg.inv(B_BAR)
M_BAR = np.array([MODEL.mass, MODEL.inertia])
T = 2e-3


def error4(ref, x, y, th):
    """Eq. (4), e3 wrapped to (−π, π] by atan2."""
    dx, dy = ref.x - x, ref.y - y
    return (math.cos(th) * dx + math.sin(th) * dy, -math.sin(th) * dx + math.cos(th) * dy,
            math.atan2(math.sin(ref.theta - th), math.cos(ref.theta - th)))


def kanayama8(e, ref, k):
    return (k[0] * e[0] + ref.v * math.cos(e[2]),
            ref.omega + ref.v * (k[1] * e[1] + k[2] * math.sin(e[2])))


def sign(x):
    return float(np.sign(x))


def torque12(eta, e, k2, k4, k5, f, s=sign, printed=False):
    """τ = B̄⁻¹(−k4η − k5 s(η) + (e1, sin e3/k2) + F̂); printed: the last two terms outside B̄⁻¹."""
    damp = np.array([-k4 * eta[0] - k5 * s(eta[0]), -k4 * eta[1] - k5 * s(eta[1])])
    extra = np.array([e[0], math.sin(e[2]) / k2]) + np.array(f)
    return B_INV @ damp + extra if printed else B_INV @ (damp + extra)


def sech2(x, a):
    return 1.0 / math.cosh(a * x) ** 2


def gains_after(k, e, v_r, v_in, w_in, lam, a, bounds, dt, sgn=1.0):
    """k + T k̇ of the printed rules (sgn −1: the gradient sign), clipped to the bounds."""
    rates = (-sgn * lam[0] * e[0] ** 2 * sech2(v_in, a), -sgn * lam[1] * e[1] ** 2 * sech2(w_in, a),
             sgn * lam[2] * e[1] * math.sin(e[2]) * v_r * sech2(w_in, a))
    return tuple(min(max(ki + ri * dt, lo), hi) for ki, ri, (lo, hi) in zip(k, rates, bounds))


def observer_next(f, u, x0, x1, gains, dt):
    """F̂_{k+1} = d F̂_k + (1 − d)(B̄τ − M̄ (x_{k+1} − x_k)/T), d = e^{−L T / M̄} per channel."""
    d = np.exp(-np.array(gains) / M_BAR * dt)
    return d * np.array(f) + (1 - d) * (np.array(u) - M_BAR * (np.array(x1) - np.array(x0)) / dt)


REF0 = ReferenceSample(0.3, -0.2, 0.4, 0.9, 0.6, 0.0, 0.0)
REF1 = ReferenceSample(0.31, -0.19, 0.41, 0.92, 0.58, 0.0, 0.0)
CFG = ControllerConfig(k_initial=(4.0, 3.0, 6.0), k4=2.5, k5=1.5, learning_rates=(7.0, 2.0, 3.0),
                       activation_a=0.7, k_min=(0.5, 0.5, 0.5), k_max=(40.0, 40.0, 40.0),
                       observer_gain=(30.0, 45.0))

pose = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-7, 7))
vel = st.tuples(st.floats(-2, 2), st.floats(-3, 3))


@given(pose, vel, st.tuples(st.floats(1, 30), st.floats(1, 30), st.floats(1, 30)))
def test_first_compute_is_the_paper_law_with_no_disturbance_estimate(p, v, k):
    cfg = ControllerConfig(k_initial=k, k4=2.5, k5=1.5)
    ctrl = TrackingController(cfg, MODEL)
    ctrl.start(*v)
    out = ctrl.compute(REF0, *p, *v)
    e = error4(REF0, *p)
    vc = kanayama8(e, REF0, k)
    eta = (v[0] - vc[0], v[1] - vc[1])
    assert (out.e1, out.e2, out.e3) == pytest.approx(e, abs=1e-9)
    assert (out.k1, out.k2, out.k3) == k
    assert (out.v_c, out.omega_c) == pytest.approx(vc, abs=1e-9)
    assert (out.eta1, out.eta2) == pytest.approx(eta, abs=1e-9)
    assert (out.f1, out.f2) == (0.0, 0.0)  # no sample yet: F̂ starts at 0
    assert (out.v_r, out.v, out.omega) == (REF0.v, v[0], v[1])
    tau = torque12(eta, e, k[1], 2.5, 1.5, (0.0, 0.0))
    assert (out.tau_r, out.tau_l) == pytest.approx(tuple(tau), abs=1e-9)


def _two_steps(cfg, v0, v1, tau, p0=(0.0, 0.1, 0.2), p1=(0.002, 0.1, 0.201), delay=0, dt1=None):
    ctrl = TrackingController(cfg, MODEL, actuation_delay_samples=delay)
    ctrl.start(*v0)
    out0 = ctrl.compute(REF0, *p0, *v0)
    ctrl.advance(out0, *tau, T)
    out1 = ctrl.compute(REF1, *p1, *v1, dt=dt1)
    return ctrl, out0, out1


def test_second_step_velocity_observer_gains_and_torque():
    v0, v1, tau = (0.4, -0.3), (0.41, -0.28), (0.7, -0.2)
    ctrl, out0, out1 = _two_steps(CFG, v0, v1, tau)
    e0 = (out0.e1, out0.e2, out0.e3)
    k = gains_after(CFG.k_initial, e0, REF0.v, *v0, CFG.learning_rates, CFG.activation_a,
                    tuple(zip(CFG.k_min, CFG.k_max)), T)  # ġ fed the measured V (the default)
    assert (out1.k1, out1.k2, out1.k3) == pytest.approx(k, rel=1e-12)
    f = observer_next((0.0, 0.0), B_BAR @ np.array(tau), v0, v1, CFG.observer_gain, T)
    assert (out1.f1, out1.f2) == pytest.approx(tuple(f), rel=1e-9)
    e1 = error4(REF1, 0.002, 0.1, 0.201)
    vc = kanayama8(e1, REF1, k)
    eta = (v1[0] - vc[0], v1[1] - vc[1])
    expected = torque12(eta, e1, k[1], CFG.k4, CFG.k5, f)
    assert (out1.tau_r, out1.tau_l) == pytest.approx(tuple(expected), rel=1e-9)
    # the model's acceleration over the sample just ended: M̄⁻¹(B̄τ − F̂) with the F̂ of step 0
    a = (B_BAR @ np.array(tau) - np.array([out0.f1, out0.f2])) / M_BAR
    assert ctrl.predicted_acceleration() == pytest.approx(tuple(a), rel=1e-12)


def test_commanded_gain_input_feeds_the_virtual_velocity_to_the_slope():
    cfg = ControllerConfig(**{**CFG.__dict__, "gain_input": "commanded"})
    v0 = (0.4, -0.3)
    _, out0, out1 = _two_steps(cfg, v0, (0.41, -0.28), (0.7, -0.2))
    k = gains_after(cfg.k_initial, (out0.e1, out0.e2, out0.e3), REF0.v, out0.v_c, out0.omega_c,
                    cfg.learning_rates, cfg.activation_a, tuple(zip(cfg.k_min, cfg.k_max)), T)
    assert (out1.k1, out1.k2, out1.k3) == pytest.approx(k, rel=1e-12)
    # and not the measured one: ġ differs between V and V_c here
    k_measured = gains_after(cfg.k_initial, (out0.e1, out0.e2, out0.e3), REF0.v, *v0,
                             cfg.learning_rates, cfg.activation_a, tuple(zip(cfg.k_min, cfg.k_max)), T)
    assert (out1.k1, out1.k2) != pytest.approx(k_measured[:2], rel=1e-9)


def test_gradient_sign_and_fixed_gains_through_the_controller():
    cfg = ControllerConfig(**{**CFG.__dict__, "gain_sign": "gradient"})
    v0 = (0.4, -0.3)
    _, out0, out1 = _two_steps(cfg, v0, (0.41, -0.28), (0.7, -0.2))
    k = gains_after(cfg.k_initial, (out0.e1, out0.e2, out0.e3), REF0.v, *v0, cfg.learning_rates,
                    cfg.activation_a, tuple(zip(cfg.k_min, cfg.k_max)), T, sgn=-1.0)
    assert (out1.k1, out1.k2, out1.k3) == pytest.approx(k, rel=1e-12)
    assert out1.k1 > cfg.k_initial[0]  # the gradient sign raises k1 where the printed one lowers it
    fixed = ControllerConfig(**{**CFG.__dict__, "adaptive": False})
    _, _, out1 = _two_steps(fixed, v0, (0.41, -0.28), (0.7, -0.2))
    assert (out1.k1, out1.k2, out1.k3) == fixed.k_initial


def test_eta_driven_observer_and_its_predicted_acceleration():
    cfg = ControllerConfig(**{**CFG.__dict__, "observer_input": "eta"})
    v0, v1, tau = (0.4, -0.3), (0.41, -0.28), (0.7, -0.2)
    ctrl, out0, out1 = _two_steps(cfg, v0, v1, tau)
    f = observer_next((0.0, 0.0), B_BAR @ np.array(tau), (out0.eta1, out0.eta2),
                      (out1.eta1, out1.eta2), cfg.observer_gain, T)
    assert (out1.f1, out1.f2) == pytest.approx(tuple(f), rel=1e-9)
    # one V_c sample only: no rate yet, the prediction is M̄⁻¹(B̄τ − F̂)
    a0 = (B_BAR @ np.array(tau) - np.array([out0.f1, out0.f2])) / M_BAR
    assert ctrl.predicted_acceleration() == pytest.approx(tuple(a0), rel=1e-12)
    tau2 = (-0.3, 0.5)
    ctrl.advance(out1, *tau2, T)
    # δ̂ = F̂ − M̄ V̇_c, with V̇_c the difference of the two virtual velocities over T
    vc_rate = np.array([out1.v_c - out0.v_c, out1.omega_c - out0.omega_c]) / T
    a1 = (B_BAR @ np.array(tau2) - (np.array([out1.f1, out1.f2]) - M_BAR * vc_rate)) / M_BAR
    assert ctrl.predicted_acceleration() == pytest.approx(tuple(a1), rel=1e-9)


def test_one_sample_actuation_delay_holds_the_previous_command():
    v0, v1, tau = (0.4, -0.3), (0.41, -0.28), (0.7, -0.2)
    ctrl, out0, out1 = _two_steps(CFG, v0, v1, tau, delay=1)
    # over the first sample nothing was applied yet: B̄τ = 0 in the momentum balance
    f = observer_next((0.0, 0.0), (0.0, 0.0), v0, v1, CFG.observer_gain, T)
    assert (out1.f1, out1.f2) == pytest.approx(tuple(f), rel=1e-9)
    assert ctrl.predicted_acceleration() == pytest.approx(
        (-out0.f1 / MODEL.mass, -out0.f2 / MODEL.inertia), rel=1e-12, abs=1e-15)
    v2 = (0.43, -0.27)
    ctrl.advance(out1, -0.3, 0.5, T)
    out2 = ctrl.compute(REF1, 0.004, 0.1, 0.202, *v2)
    f2 = observer_next(f, B_BAR @ np.array(tau), v1, v2, CFG.observer_gain, T)  # now the first command
    assert (out2.f1, out2.f2) == pytest.approx(tuple(f2), rel=1e-9)


def test_measured_interval_replaces_the_announced_period():
    v0, v1, tau = (0.4, -0.3), (0.41, -0.28), (0.7, -0.2)
    _, _, out1 = _two_steps(CFG, v0, v1, tau, dt1=3.1e-3)
    f = observer_next((0.0, 0.0), B_BAR @ np.array(tau), v0, v1, CFG.observer_gain, 3.1e-3)
    assert (out1.f1, out1.f2) == pytest.approx(tuple(f), rel=1e-9)


def test_printed_law_and_boundary_layer_through_the_controller():
    v = (0.4, -0.3)
    p = (0.0, 0.1, 0.2)
    e = error4(REF0, *p)
    for law, switching, s in (("printed", "sign", sign), ("consistent", "tanh", lambda x: math.tanh(x / 0.2))):
        cfg = ControllerConfig(**{**CFG.__dict__, "torque_law": law, "switching": switching,
                                  "boundary_layer": 0.2})
        ctrl = TrackingController(cfg, MODEL)
        ctrl.start(*v)
        out = ctrl.compute(REF0, *p, *v)
        vc = kanayama8(e, REF0, cfg.k_initial)
        eta = (v[0] - vc[0], v[1] - vc[1])
        expected = torque12(eta, e, cfg.k_initial[1], cfg.k4, cfg.k5, (0.0, 0.0), s=s,
                            printed=law == "printed")
        assert (out.tau_r, out.tau_l) == pytest.approx(tuple(expected), rel=1e-9)


def test_retune_takes_the_tunables_and_keeps_the_state():
    v0 = (0.4, -0.3)
    ctrl = TrackingController(CFG, MODEL)
    ctrl.start(*v0)
    out0 = ctrl.compute(REF0, 0.0, 0.1, 0.2, *v0)
    new = ControllerConfig(**{**CFG.__dict__, "k4": 7.0, "k5": 0.5, "switching": "tanh",
                              "boundary_layer": 0.3, "learning_rates": (11.0, 5.0, 4.0),
                              "activation_a": 1.9, "k_min": (0.2, 0.2, 0.2), "k_max": (5.5, 5.5, 5.5),
                              "k_initial": (9.0, 9.0, 9.0)})
    ctrl.retune(new)
    ctrl.advance(out0, 0.7, -0.2, T)
    k = gains_after(CFG.k_initial, (out0.e1, out0.e2, out0.e3), REF0.v, *v0, new.learning_rates,
                    new.activation_a, tuple(zip(new.k_min, new.k_max)), T)
    assert (ctrl.gains.k1, ctrl.gains.k2, ctrl.gains.k3) == pytest.approx(k, rel=1e-12)
    v1 = (0.41, -0.28)
    out1 = ctrl.compute(REF1, 0.002, 0.1, 0.201, *v1)
    eta = (out1.eta1, out1.eta2)
    expected = torque12(eta, (out1.e1, out1.e2, out1.e3), k[1], 7.0, 0.5, (out1.f1, out1.f2),
                        s=lambda x: math.tanh(x / 0.3))
    assert (out1.tau_r, out1.tau_l) == pytest.approx(tuple(expected), rel=1e-9)
    with pytest.raises(ValueError, match=r"k_min\[1\]"):
        ctrl.retune(ControllerConfig(k_min=(1.0, 9.0, 1.0), k_max=(5.0, 5.0, 5.0)))


def test_defaults_apply_at_once_and_predict_nothing_before_the_first_step():
    ctrl = TrackingController(CFG, MODEL)
    assert ctrl.predicted_acceleration() == (0.0, 0.0)   # nothing applied, nothing estimated yet
    ctrl.start(0.0, 0.0)
    out = ctrl.compute(REF0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ctrl.advance(out, 0.7, -0.2, T)
    # no actuation delay by default: the torque just sent is the one held over the sample
    a = (B_BAR @ np.array([0.7, -0.2]) - np.array([out.f1, out.f2])) / M_BAR
    assert ctrl.predicted_acceleration() == pytest.approx(tuple(a), rel=1e-12)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match=r"^actuation_delay_samples must be >= 0$"):
        TrackingController(CFG, MODEL, actuation_delay_samples=-1)
    with pytest.raises(ValueError, match=r"controller.k_min\[2\] = 6.0 exceeds controller.k_max\[2\] = 5.0"):
        TrackingController(ControllerConfig(k_min=(1.0, 1.0, 6.0), k_max=(5.0, 5.0, 5.0)), MODEL)
    ControllerConfig(k_min=(5.0, 5.0, 5.0), k_max=(5.0, 5.0, 5.0)).check()  # lo == hi is allowed


def test_non_finite_prediction_is_zero():
    ctrl = TrackingController(CFG, MODEL)
    ctrl.start(0.0, 0.0)
    out = ctrl.compute(REF0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ctrl.advance(out, math.inf, 0.0, T)
    assert ctrl.predicted_acceleration() == (0.0, 0.0)


def _closed_loop(cfg, seconds=3.0, dt=2e-3, delta=(0.3, -0.2)):
    """The paper's start (1.2, −1, 0) at rest on the unit circle; rigid body M̄V̇ + δ = B̄τ,
    Euler kinematics Ẋ = v cos θ, Ẏ = v sin θ, θ̇ = ω."""
    ref = Circle(1.0, 1.0)
    x, y, th, v, w = 1.2, -1.0, 0.0, 0.0, 0.0
    ctrl = TrackingController(cfg, MODEL)
    ctrl.start(v, w)
    outs = []
    for k in range(round(seconds / dt)):
        out = ctrl.compute(ref.sample(k * dt), x, y, th, v, w)
        outs.append(out)
        ctrl.advance(out, out.tau_r, out.tau_l, dt)
        force, moment = B_BAR @ np.array([out.tau_r, out.tau_l])
        x, y, th = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + w * dt
        v, w = v + (force - delta[0]) / MODEL.mass * dt, w + (moment - delta[1]) / MODEL.inertia * dt
    return outs


def test_closed_loop_reduces_the_tracking_error_and_learns_the_disturbance():
    cfg = ControllerConfig(switching="tanh", adaptive=False, observer_gain=(20.0, 20.0))
    outs = _closed_loop(cfg)
    first, last = outs[0], outs[-1]
    # the paper's theorem: e → 0 (3 s, 1500 steps, ~30 ms); 1.56 m at the start
    assert math.hypot(last.e1, last.e2) < 0.02 * math.hypot(first.e1, first.e2)
    assert abs(last.e3) < 0.05
    # V-driven observer: F̂ → δ (time constant M̄/L ≤ 0.11 s)
    assert (last.f1, last.f2) == pytest.approx((0.3, -0.2), abs=1e-3)


def test_digital_step_wires_estimator_controller_and_period():
    period = 1e-3
    ref = Circle(1.0, 1.0)
    step = DigitalControlStep(CFG, MODEL, ref, 4096, period, (0.1, 0.0, 0.0), (0, 0), delay_samples=0)
    out = step.control(step.state)
    assert (out.f1, out.f2) == (0.0, 0.0) and step.reference() == ref.sample(0.0)
    step.advance(out, 0.5, 0.5)
    # 10 counts per wheel in 1 ms: the finite part of the estimate moves forward, pose by odometry
    state = step.measure(10, 10, period, period)
    ds = MODEL.wheel_radius * 10 * 2 * math.pi / 4096
    assert state[:3] == pytest.approx((0.1 + ds, 0.0, 0.0))
    assert step.t == period
    out1 = step.control(state)
    # observer over the measured interval (here = the period) with the applied B̄τ
    f = observer_next((0.0, 0.0), B_BAR @ np.array([0.5, 0.5]), (0.0, 0.0), state[3:], CFG.observer_gain,
                      period)
    assert (out1.f1, out1.f2) == pytest.approx(tuple(f), rel=1e-9)


def test_digital_step_defaults_unwrap_each_wheel_and_delay_one_sample():
    step = DigitalControlStep(CFG, MODEL, Circle(1.0, 1.0), 4096, 1e-3, (0.0, 0.0, 0.0), (100, -50))
    assert step.counts(101, -48) == (101, -48)     # signs (1, 1); each wheel from its own start
    out0 = step.control(step.state)
    step.advance(out0, 0.5, 0.5)
    # CiA 402 synchronous RPDO (the default one-sample delay): nothing applied over the first sample
    assert step.controller.predicted_acceleration() == (0.0, 0.0)
    out1 = step.control(step.state)
    step.advance(out1, -0.2, 0.1)
    a = (B_BAR @ np.array([0.5, 0.5]) - np.array([out1.f1, out1.f2])) / M_BAR
    assert step.controller.predicted_acceleration() == pytest.approx(tuple(a), rel=1e-12)


def test_digital_step_starts_the_estimator_at_the_signed_counts_and_at_rest():
    step = DigitalControlStep(CFG, MODEL, Circle(1.0, 1.0), 4096, 1e-3, (0.5, 0.2, 0.1), (100, 200),
                              signs=(1, -1))
    x, y, th, v, w = step.measure(100, -200, 1e-3, 1e-3)   # the start counts again: no motion
    assert (x, y, th, v, w) == (0.5, 0.2, 0.1, 0.0, 0.0)


@pytest.mark.parametrize("feedforward", [True, False])
def test_digital_step_feeds_the_predicted_acceleration_to_the_estimator(feedforward):
    cfg = ControllerConfig(**{**CFG.__dict__, "estimator_feedforward": feedforward})
    step = DigitalControlStep(cfg, MODEL, Circle(1.0, 1.0), 4096, 1e-3, (0.0, 0.0, 0.0), (0, 0), delay_samples=0)
    step.advance(step.control(step.state), 0.8, 0.3)
    accel = step.controller.predicted_acceleration()
    assert accel != (0.0, 0.0)
    # the same estimator fed by hand: the model's wheel accelerations (v̇ ± B ω̇)/R, or none
    ref = EncoderStateEstimator(MODEL, 4096, cfg.velocity_estimator, cfg.estimator_bandwidth_hz, (0.0, 0.0, 0.0))
    expected = ref.update(3, 1, 1e-3, accel if feedforward else (0.0, 0.0))
    assert step.measure(3, 1, 1e-3, 1e-3) == pytest.approx(expected, rel=1e-12)


def test_digital_step_late_sample_and_prediction():
    period = 1e-3
    step = DigitalControlStep(CFG, MODEL, Circle(1.0, 1.0), 4096, period, (0.0, 0.0, 0.0), (0, 0), delay_samples=0)
    step.advance(step.control(step.state), 0.5, 0.5)
    step.measure(5, 5, period, period)
    prev = step.control(step.state)
    step.advance(prev, 0.5, 0.5)
    v_before = step.state[3:]
    state = step.measure(12, 12, 2.5e-3, 1.5e-3)    # 1.5 ms late: the observer uses 1.5 ms
    out = step.control(state)
    f = observer_next((prev.f1, prev.f2), B_BAR @ np.array([0.5, 0.5]), v_before, state[3:], CFG.observer_gain, 1.5e-3)
    assert (out.f1, out.f2) == pytest.approx(tuple(f), rel=1e-9)
    assert out.v_r == step.trajectory.sample(2.5e-3).v and step.t == 2.5e-3
    step.advance(out, 0.4, -0.4)
    a, b = step.controller.predicted_acceleration()
    _, _, _, v, w = step.state
    step.predict()
    *_, v2, w2 = step.predict()                     # two periods with no sample
    assert step.predicted == 2 and step.t == pytest.approx(2.5e-3 + 2 * period)
    assert (v2, w2) == pytest.approx((v + 2 * a * period, w + 2 * b * period), rel=1e-12)


def test_count_unwrapper_across_the_32_bit_wrap():
    u = CountUnwrapper(2**31 - 2)
    assert u.update(-2**31) == 2**31        # +2 counts through the wrap
    assert u.update(2**31 - 1) == 2**31 - 1  # and back by one
    assert u.update(-2**31 + 5) == 2**31 + 5


def test_one_non_finite_channel_is_enough_to_drop_the_prediction():
    ctrl = TrackingController(CFG, MODEL)
    ctrl.start(0.0, 0.0)
    out = ctrl.compute(REF0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ctrl.advance(out._replace(f1=math.inf), 0.1, 0.1, T)  # force channel infinite, moment finite
    assert ctrl.predicted_acceleration() == (0.0, 0.0)


def test_a_zero_interval_keeps_the_virtual_velocity_rate():
    cfg = ControllerConfig(**{**CFG.__dict__, "observer_input": "eta"})
    ctrl = TrackingController(cfg, MODEL)
    ctrl.start(0.0, 0.0)
    out0 = ctrl.compute(REF0, 0.0, 0.1, 0.2, 0.4, -0.3)
    ctrl.advance(out0, 0.7, -0.2, T)
    out1 = ctrl.compute(REF1, 0.002, 0.1, 0.201, 0.41, -0.28)
    ctrl.advance(out1, 0.7, -0.2, T)
    before = ctrl.predicted_acceleration()
    ctrl.advance(out1, 0.7, -0.2, 0.0)     # no time passed: V̇_c cannot be measured, it is kept
    assert ctrl.predicted_acceleration() == pytest.approx(before, rel=1e-12)


def test_each_wheel_unwraps_from_its_own_start_position():
    # the two wheels start at opposite ends of the 32-bit range: an unwrapper that took the other
    # wheel's start (or the other wheel's counter) would see a jump of about 2³² and wrap wrongly
    step = DigitalControlStep(CFG, MODEL, Circle(1.0, 1.0), 4096, 1e-3, (0.0, 0.0, 0.0),
                              (2**31 - 10, -2**31 + 10))
    assert step.counts(2**31 - 5, -2**31 + 12) == (2**31 - 5, -2**31 + 12)
    assert step.counts(-2**31 + 3, 2**31 - 1) == (2**31 + 3, -2**31 - 1)   # both through the wrap
