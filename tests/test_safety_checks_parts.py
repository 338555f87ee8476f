"""The safety checks of the firmware's parts and the controller's guards, one guarded value at a
time (issue 26): each case makes one value bad and leaves the others good, so a check that
dropped that value fails that case alone (docs/supervision.md, "Every safety check")."""

import itertools
import math

import pytest

from controller.config import ControllerConfig
from controller.gain_tuner import SIGN_GRADIENT, SIGN_PRINTED, GainTuner, activation_slope
from controller.model import RobotModel
from controller.quantisation import quantise
from controller.tracking_controller import TrackingController
from firmware_sim.bring_up import DriveScaling
from firmware_sim.intake import FRESH, LATCH_MARGIN_US, LATE, STALE, LateGate, Sample, SampleIntake
from firmware_sim.safety import Mode, SafetyMachine
from firmware_sim.supervisor import Supervisor

NODES = (1, 2)
SW_ENABLED = 0x0237
SW_FAULT = 0x0208
MS = 1_000_000


def _safety(mode: Mode) -> SafetyMachine:
    safety = SafetyMachine()
    for step in {Mode.INIT: (), Mode.READY: (Mode.READY,), Mode.RUNNING: (Mode.READY, Mode.RUNNING),
                 Mode.STOPPING: (Mode.STOPPING,)}[mode]:
        assert safety.go(step)
    return safety


def _check(sup, k, answer=NODES, late=(), stale=(), late_fault=(), now_ns=None):
    t = k * MS
    sup.check({n: Sample(SW_ENABLED, 0, 0, 0) for n in answer}, set(late), set(stale), t, t, k,
              t if now_ns is None else now_ns, late_fault=set(late_fault))


# ----------------------------------------------------------------- TPDO loss, per drive and cause
LOSS_TEXT = {"missing": "no TPDO for", "stale": "stale TPDO (sample time stamp repeated) for",
             "late": "no TPDO in time (late ones only) for"}


@pytest.mark.parametrize(("node", "cause"), list(itertools.product(NODES, LOSS_TEXT)))
def test_each_drives_loss_faults_after_the_window_whatever_its_cause(node, cause):
    safety = _safety(Mode.RUNNING)
    sup = Supervisor(NODES, safety, 5.0, 400.0)
    for k in range(3):
        _check(sup, k)
    other = (3 - node,)
    lacks = {"late": {"late": (node,)}, "stale": {"stale": (node,)}, "missing": {}}[cause]
    for k in range(3, 8):   # a loss of 1 … 5 ms: the window itself is predicted through
        _check(sup, k, answer=other, **lacks)
    assert safety.mode == Mode.RUNNING
    _check(sup, 8, answer=other, **lacks)
    assert safety.mode == Mode.FAULT and safety.fault_cycle == 8
    assert safety.cause == f"drive {node}: {LOSS_TEXT[cause]} 6.0 ms (6 cycles predicted; limit 5 ms)"


@pytest.mark.parametrize(("node", "cause"), list(itertools.product(NODES, LOSS_TEXT)))
def test_the_cycle_limit_counts_missing_and_stale_cycles_of_each_drive_not_late_ones(node, cause):
    safety = _safety(Mode.RUNNING)
    sup = Supervisor(NODES, safety, 1000.0, 400.0, missing_tpdo_limit=3)
    _check(sup, 0)
    lacks = {"late": {"late": (node,)}, "stale": {"stale": (node,)}, "missing": {}}[cause]
    for k in range(1, 3):
        _check(sup, k, answer=(3 - node,), **lacks)
    assert safety.mode == Mode.RUNNING
    _check(sup, 3, answer=(3 - node,), **lacks)
    if cause == "late":   # a late answer is the loss window's to judge (it is an answer, only late)
        assert safety.mode == Mode.RUNNING
    else:
        assert safety.cause == f"drive {node}: {LOSS_TEXT[cause]} 3 consecutive cycles"


# ----------------------------------------------------------------- heartbeat, per drive and mode
@pytest.mark.parametrize(("node", "mode"), list(itertools.product(NODES, (Mode.READY, Mode.RUNNING))))
def test_each_drives_heartbeat_is_supervised_in_ready_and_running(node, mode):
    safety = _safety(mode)
    sup = Supervisor(NODES, safety, 20.0, 400.0)
    sup.start_heartbeats(1)
    sup.heartbeat(3 - node, 300 * MS)
    _check(sup, 0, now_ns=400 * MS + 1)   # 400 ms: the timeout itself is not yet lost
    assert safety.mode == mode
    _check(sup, 1, now_ns=400 * MS + 2)
    assert safety.mode == Mode.FAULT and safety.cause.startswith(f"drive {node} heartbeat lost")


@pytest.mark.parametrize("mode", (Mode.INIT, Mode.STOPPING))
def test_no_heartbeat_fault_before_ready_or_while_stopping(mode):
    # before READY no heartbeat was asked for; STOPPING sends zero torque already and ends anyway
    safety = _safety(mode)
    sup = Supervisor(NODES, safety, 20.0, 400.0)
    sup.start_heartbeats(1)
    _check(sup, 0, now_ns=10_000 * MS)
    assert safety.mode == mode


@pytest.mark.parametrize(("clock_late", "bench_late"), list(itertools.product((False, True), repeat=2)))
def test_lockstep_heartbeat_needs_both_clocks_late(clock_late, bench_late):
    safety = _safety(Mode.RUNNING)
    sup = Supervisor(NODES, safety, 20.0, 400.0)
    sup.start_heartbeats(1, 0)
    sup.heartbeat(1, 10_000 * MS, 10_000 * MS)
    now, bench = (900 if clock_late else 100) * MS, (900 if bench_late else 100) * MS
    sup.check({n: Sample(SW_ENABLED, 0, 0, 0) for n in NODES}, set(), set(), 0, 0, 0, now, bench_ns=bench)
    lost = clock_late and bench_late
    assert safety.mode == (Mode.FAULT if lost else Mode.RUNNING)
    if lost:
        assert safety.cause.startswith("drive 2 heartbeat lost")


# ----------------------------------------------------------------- statusword fault bit
@pytest.mark.parametrize("node", NODES)
def test_a_fault_bit_is_a_fault_only_while_running(node):
    # in READY the enable walk answers a drive in FAULT with the fault-reset edge instead
    for mode in (Mode.READY, Mode.RUNNING):
        safety = _safety(mode)
        sup = Supervisor(NODES, safety, 20.0, 400.0)
        sup.check({n: Sample(SW_FAULT if n == node else SW_ENABLED, 0, 0, 0) for n in NODES}, set(), set(),
                  0, 0, 4, 0)
        if mode == Mode.RUNNING:
            assert safety.cause == f"drive {node} statusword 0x0208: fault bit set" and safety.fault_cycle == 4
        else:
            assert safety.mode == Mode.READY


# ----------------------------------------------------------------- intake: stale and late
def _intake_cycle(intake, k, latency_us=(300, 320), statusword=SW_ENABLED, stamps=None):
    sync = 10_000 + k * 1000
    intake.begin(sync)
    out = {}
    for n, lat in zip(NODES, latency_us):
        stamp = (sync + lat) & 0xFFFF if stamps is None else stamps[n]
        out[n] = intake.offer(n, statusword, 0, stamp, 0, running=True)
    return out


@pytest.mark.parametrize("node", NODES)
def test_each_drives_repeated_stamp_is_stale(node):
    intake = SampleIntake(NODES, 1000, realtime=False)
    first = _intake_cycle(intake, 0)
    intake.mark_used(intake.fresh)
    assert first == {1: FRESH, 2: FRESH}
    stamps = {n: (11_000 + 300) & 0xFFFF for n in NODES}
    stamps[node] = (10_000 + (300 if node == 1 else 320)) & 0xFFFF   # the stamp of its sample just used
    verdicts = _intake_cycle(intake, 1, stamps=stamps)
    assert verdicts == {node: STALE, 3 - node: FRESH}
    assert intake.stale_seen == {node} and intake.counters["stale_tpdo"] == 1


def test_the_late_gate_median_rule_alone():
    # the lowest tenth far below the median (a few early latches): only the median rule sees an
    # answer 300 µs below the usual 600 µs latch (period 1000 µs: late if more than 250 below)
    gate = LateGate(1000)
    gate.recent.extend([0] * 7 + [600] * 53)
    assert gate.is_late(600 - 251) and not gate.is_late(600 - 249)
    assert 600 - 251 > 0 - LATCH_MARGIN_US   # the low-tenth rule would let it through


def test_the_late_gate_low_tenth_rule_alone():
    # every latch at 300 µs: 200 µs below is not a quarter period below the median, but it is more
    # than the margin below the lowest tenth (a drive cannot latch before it received the SYNC)
    gate = LateGate(1000)
    gate.recent.extend([300] * 60)
    assert gate.is_late(300 - LATCH_MARGIN_US - 1) and not gate.is_late(300 - LATCH_MARGIN_US)
    assert 300 - LATCH_MARGIN_US - 1 > 300 - 1000 // 4   # the median rule would let it through


@pytest.mark.parametrize(("node", "path"), list(itertools.product(NODES, ("early", "gate"))))
def test_a_fault_bit_in_each_drives_late_answer_is_kept_on_either_path(node, path):
    intake = SampleIntake(NODES, 1000, realtime=True)
    for k in range(10):
        _intake_cycle(intake, k)
        intake.end()
    if path == "early":
        intake.begin_early()
        assert intake.offer(node, SW_FAULT, 0, 5, 0, running=True, early=True) == LATE
    else:   # latched at the SYNC before this one: judged late by its latch offset
        intake.begin(10_000 + 10 * 1000)
        assert intake.offer(node, SW_FAULT, 0, (10_000 + 9 * 1000 + 300) & 0xFFFF, 0, running=True) == LATE
    assert intake.late_fault == {node} and intake.late_seen == {node}


# ----------------------------------------------------------------- the controller's guards
def _controller():
    return TrackingController(ControllerConfig(), RobotModel(), actuation_delay_samples=0)


@pytest.mark.parametrize(("channel", "bad"), list(itertools.product((0, 1), (math.nan, math.inf))))
def test_a_non_finite_predicted_acceleration_of_either_channel_is_not_used(channel, bad):
    ctrl = _controller()
    estimate = [0.0, 0.0]
    estimate[channel] = bad
    ctrl._last_estimate = tuple(estimate)
    assert ctrl.predicted_acceleration() == (0.0, 0.0)
    ctrl._last_estimate = (0.0, 0.0)
    ctrl._applied = (2.0, 1.0)
    m, inertia = RobotModel().mass, RobotModel().inertia
    assert ctrl.predicted_acceleration() == (2.0 / m, 1.0 / inertia)


BOUNDS = ((1.0, 10.0), (2.0, 20.0), (3.0, 30.0))


@pytest.mark.parametrize(("gain", "side"), list(itertools.product(range(3), ("lo", "hi"))))
def test_each_gain_is_projected_onto_each_of_its_bounds(gain, side):
    # start: only that gain outside its bound
    k0 = [5.0, 10.0, 15.0]
    k0[gain] = -1e3 if side == "lo" else 1e3
    tuner = GainTuner(tuple(k0), (0.0, 0.0, 0.0), 1.0, BOUNDS)
    expected = [5.0, 10.0, 15.0]
    expected[gain] = BOUNDS[gain][0 if side == "lo" else 1]
    assert (tuner.k1, tuner.k2, tuner.k3) == tuple(expected)
    # update: a huge rate on that gain alone drives it through the bound
    lambdas = [0.0, 0.0, 0.0]
    lambdas[gain] = 1e9
    e1, e2, e3, v_r = 1.0, 1.0, 1.0, 1.0   # k̇1 = −λ e1² ġ, k̇2 = −λ e2² ġ, k̇3 = +λ e2 sin e3 v_r ġ
    rises = gain == 2   # with the printed sign only k3 rises; the gradient sign turns all three
    sign = SIGN_PRINTED if rises == (side == "hi") else SIGN_GRADIENT
    tuner = GainTuner((5.0, 10.0, 15.0), tuple(lambdas), 1.0, BOUNDS, sign)
    tuner.update(e1, e2, e3, v_r, 0.0, 0.0, 1.0)
    assert (tuner.k1, tuner.k2, tuner.k3) == tuple(expected)


@pytest.mark.parametrize("sign", (1, -1))
def test_quantise_clips_each_way(sign):
    assert quantise(sign * 7.3, 0.5, 2.0) == sign * 2.0
    assert quantise(sign * 1.3, 0.5, 2.0) == sign * 1.5


@pytest.mark.parametrize("sign", (1, -1))
def test_the_activation_slope_stays_finite_each_way(sign):
    # cosh overflows a float past |x| ≈ 710 (OverflowError): ġ = sech²(ax) must come out finite, and
    # sech²(10⁶) is 0 to double precision (4e^(−2·10⁶)); where the clamp sits is no claim of this test
    for a in (1.0, 1e3):
        slope = activation_slope(sign * 1e6, a)
        assert math.isfinite(slope) and 0.0 <= slope < 1e-300


@pytest.mark.parametrize(("polarity", "sign"), list(itertools.product((1, -1), (1, -1))))
def test_the_target_torque_saturates_each_way_for_either_polarity(polarity, sign):
    s = DriveScaling(1, rated_nm=0.5, gear=2.0, counts_per_wheel_rev=4096, max_permille=3000, polarity=polarity)
    # 1 N·m at the wheel = 0.5 N·m at the motor = 1000 ‰ of 0.5 N·m rated; the limit 3000 ‰ = 3 N·m
    assert s.permille(sign * 1.0) == polarity * sign * 1000
    assert s.permille(sign * 100.0) == polarity * sign * 3000
    assert s.wheel_torque(s.permille(sign * 100.0)) == pytest.approx(sign * 3.0)
