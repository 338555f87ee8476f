"""Every safety check of the firmware's cycle, one guarded value at a time (issue 26).

The firmware runs in process on a python-can virtual bus: its own frame handling (``_on_frame``:
TPDO1, EMCY, heartbeat), supervision, update by mode and RPDO write, cycle by cycle, on a clock
the test sets (no sleep, no wall-clock timing). The test is the drives: it hands the firmware
their frames and reads what the firmware sends back on a second endpoint of the same virtual
bus, decoding the RPDOs itself (controlword u16, target torque i16, little-endian: the EDS's
RPDO1). Each case makes exactly one guarded value bad and leaves every other one good, so a check
that dropped that value fails that case alone (docs/supervision.md, "Every safety check").
"""

import itertools
import math
import struct

import can
import pytest

from bus import cob_id
from bus.cia301 import HB_BOOTUP, HB_OPERATIONAL
from bus.codecs import encode_emcy, encode_heartbeat
from firmware_sim.bring_up import DriveScaling
from firmware_sim.firmware import Firmware
from firmware_sim.safety import Mode
from tools.bench.firmware import firmware_setup
from tools.scenario import apply_override, scenario_from_dict

NODES = (1, 2)
SW_ENABLED = 0x0237      # CiA 402: operation enabled (voltage enabled, quick stop off)
SW_SWITCHED_ON = 0x0233  # switched on, not yet enabled
SW_FAULT = 0x0208        # fault (bit 3)
QUICK_STOP = 0x0002      # CiA 402 controlword "quick stop"
ENABLE_OPERATION = 0x000F
MAX_PERMILLE = 5000      # the scaling below: 5 N·m wheel limit of a 1 N·m rated, gear-1 drive
_channels = itertools.count()


class Drives:
    """The firmware in process, and the drives' side of its bus."""

    def __init__(self, *overrides: str) -> None:
        data: dict = {}
        for item in overrides:
            apply_override(data, item)
        sc = scenario_from_dict(data)
        channel = f"safety-checks-{next(_channels)}"
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.wire = can.Bus(interface="virtual", channel=channel)
        self.now_ns = 0
        self.fw = Firmware(firmware_setup(sc), self.bus, clock=lambda: self.now_ns)
        self.period_ns = self.fw.cfg.period_ns
        self.fw.scaling = {n: DriveScaling(n, 1.0, 1.0, 4096, MAX_PERMILLE, 1) for n in NODES}
        self.k = 0
        self.position = {n: 0 for n in NODES}

    def close(self) -> None:
        self.bus.shutdown()
        self.wire.shutdown()

    def bring_up_done(self) -> None:
        """What ``Firmware.run`` does after a good bring-up."""
        self.fw.supervisor.start_heartbeats(self.now_ns, self.fw._bench_time())
        self.fw.safety.go(Mode.READY, "drives configured (test)")

    def frame(self, can_id: int, data: bytes, early: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        self.fw._on_frame(msg, self.now_ns, self.fw.safety.mode == Mode.RUNNING, early)

    def tpdo(self, node: int, statusword: int = SW_ENABLED, stamp_us: int | None = None, early: bool = False) -> None:
        stamp = (self.k * self.period_ns // 1000) & 0xFFFF if stamp_us is None else stamp_us
        self.frame(cob_id.tpdo1(node), self.fw.codec.encode_tpdo(statusword, self.position[node], stamp), early)

    def cycle(self, answer=NODES, statusword=None, heartbeats=NODES, before=None, early=None
              ) -> dict[int, tuple[int, int]]:
        """One cycle: ``early(self)`` hands in the frames taken before SYNC k goes out; SYNC k at k
        periods; the drives in ``answer`` send their TPDO1 (``statusword``: node → statusword,
        enabled otherwise), those in ``heartbeats`` a heartbeat; ``before(self)`` runs once those
        frames are in. Returns the RPDOs the firmware sent: node → (controlword, torque ‰)."""
        fw = self.fw
        self.now_ns = self.k * self.period_ns
        fw._bench_ns = self.now_ns
        if early is not None:
            fw.intake.begin_early()
            early(self)
        fw.intake.begin(self.now_ns // 1000)
        for n in heartbeats:
            self.frame(cob_id.heartbeat(n), encode_heartbeat(HB_OPERATIONAL))
        for n in answer:
            self.position[n] += 3
            self.tpdo(n, (statusword or {}).get(n, SW_ENABLED))
        if before is not None:
            before(self)
        samples = dict(fw.intake.fresh)
        fw._supervise(samples, self.k, self.now_ns)
        fw._update(samples, self.k)
        fw._write()
        self.k += 1
        return self.rpdos()

    def rpdos(self) -> dict[int, tuple[int, int]]:
        out = {}
        while (msg := self.wire.recv(1.0)) is not None:
            node = {cob_id.rpdo1(n): n for n in NODES}.get(msg.arbitration_id)
            if node is not None:
                out[node] = struct.unpack_from("<Hh", msg.data)
                if len(out) == len(NODES):
                    break
        return out

    def running(self, cycles: int = 3) -> dict[int, tuple[int, int]]:
        """Brought up, walked to enabled (the drives answer enabled at once), ``cycles`` in RUNNING."""
        self.bring_up_done()
        rpdos = self.cycle()
        assert self.fw.safety.mode == Mode.RUNNING, self.fw.safety.cause
        for _ in range(cycles - 1):
            rpdos = self.cycle()
        assert self.fw.safety.mode == Mode.RUNNING, self.fw.safety.cause
        return rpdos


@pytest.fixture
def drives(request):
    made = []

    def make(*overrides):
        d = Drives(*overrides)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


def _faulted_with_zero_torque(d: Drives, rpdos, cause_part: str, cycle: int) -> None:
    fw = d.fw
    assert fw.safety.mode == Mode.FAULT and cause_part in fw.safety.cause, fw.safety.cause
    assert fw.safety.fault_cycle == cycle
    assert rpdos == {1: (QUICK_STOP, 0), 2: (QUICK_STOP, 0)}


# ----------------------------------------------------------------- the non-finite check
# (firmware.Firmware._control): every value it reads, bad alone; the controller's other outputs good
OUTPUT_VALUES = ("tau_r", "tau_l", "e1", "e2", "e3")
STATE_VALUES = {"v": 3, "w": 4}   # the velocity the control step is fed (state index)
BAD = {"nan": math.nan, "+inf": math.inf, "-inf": -math.inf}


def _bad_output(name: str, bad: float):
    def install(d: Drives) -> None:
        step = d.fw.step
        real = step.control
        step.control = lambda state: real(state)._replace(**{name: bad})
    return install


def _bad_state(name: str, bad: float):
    """The estimator's velocity ``name`` is bad; the controller computes from a good one, so that
    only the check on that velocity itself can see it."""
    i = STATE_VALUES[name]

    def install(d: Drives) -> None:
        step = d.fw.step
        measure, control = step.measure, step.control

        def bad_measure(*args):
            state = list(measure(*args))
            state[i] = bad
            return tuple(state)

        step.measure = bad_measure
        step.control = lambda state: control(tuple(0.0 if not math.isfinite(q) else q for q in state))
    return install


CASES = [(name, b) for name in OUTPUT_VALUES + tuple(STATE_VALUES) for b in BAD]


@pytest.mark.parametrize(("value", "bad"), CASES, ids=[f"{v}={b}" for v, b in CASES])
def test_a_non_finite_value_alone_faults_with_zero_torque(drives, value, bad):
    d = drives()
    before = d.running()
    assert any(torque != 0 for _, torque in before.values())  # the controller was driving
    install = _bad_output(value, BAD[bad]) if value in OUTPUT_VALUES else _bad_state(value, BAD[bad])
    install(d)
    k = d.k
    rpdos = d.cycle()
    _faulted_with_zero_torque(d, rpdos, "non-finite value in the control path", k)
    assert d.fw.counters["predicted"] == 0


def test_the_same_run_without_a_bad_value_keeps_running(drives):
    # the control for the cases above: the replaced controller with nothing bad in it drives on
    d = drives()
    d.running()
    _bad_state("v", 0.5)(d)   # a finite "bad" value is no fault
    _bad_output("tau_r", 0.25)(d)
    for _ in range(5):
        rpdos = d.cycle()
    assert d.fw.safety.mode == Mode.RUNNING
    assert rpdos[1] == (ENABLE_OPERATION, 250)   # 0.25 N·m of a 1 N·m rated drive


UPSTREAM = ("k1", "k2", "k3", "f1", "f2", "x", "y", "theta", "ref.v", "ref.omega", "ref.x", "ref.theta")


def _bad_upstream(d: Drives, name: str) -> None:
    """A value the check does not read itself, made NaN inside the real controller or estimator."""
    step = d.fw.step
    ctrl = step.controller
    if name in ("k1", "k2", "k3"):
        setattr(ctrl.gains, name, math.nan)
    elif name in ("f1", "f2"):
        setattr(ctrl.observer, name, math.nan)
    elif name.startswith("ref."):   # e.g. a waypoint loop A, B, A: zero speed at its knots, ω_r = 0/0
        trajectory = step.trajectory
        real = trajectory.sample
        field = name.removeprefix("ref.")
        step.trajectory = type("Bad", (), {"sample": staticmethod(lambda t: real(t)._replace(**{field: math.nan}))})()
    else:
        i = ("x", "y", "theta").index(name)
        measure = step.measure

        def bad_measure(*args):
            state = list(measure(*args))
            state[i] = math.nan
            return tuple(state)

        step.measure = bad_measure


@pytest.mark.parametrize("value", UPSTREAM)
def test_a_non_finite_gain_estimate_pose_or_reference_reaches_the_check_through_the_torque_law(drives, value):
    # gains, observer estimate, pose and reference are read by the check through what they make (τ, e):
    # the real controller, nothing replaced, carries a NaN in any of them into the checked values
    d = drives()
    d.running()
    _bad_upstream(d, value)
    k = d.k
    rpdos = d.cycle()
    _faulted_with_zero_torque(d, rpdos, "non-finite value in the control path", k)


def test_a_predicted_cycle_is_checked_too(drives):
    # drive 2 silent for a cycle: the step is predicted (no sample); a NaN there faults all the same
    d = drives()
    d.running()
    _bad_output("tau_l", math.nan)(d)
    k = d.k
    rpdos = d.cycle(answer=(1,))
    assert d.fw.counters["predicted"] == 1
    _faulted_with_zero_torque(d, rpdos, "non-finite value in the control path", k)


# ----------------------------------------------------------------- torque limit on the wire
@pytest.mark.parametrize(("node", "sign"), list(itertools.product(NODES, (1, -1))))
def test_each_drives_torque_saturates_at_its_limit_each_way(drives, node, sign):
    d = drives()
    d.running()
    step = d.fw.step
    real = step.control
    field = "tau_r" if node == 1 else "tau_l"
    other = "tau_l" if node == 1 else "tau_r"
    step.control = lambda state: real(state)._replace(**{field: sign * 1e6, other: 0.125})
    rpdos = d.cycle()
    assert d.fw.safety.mode == Mode.RUNNING
    assert rpdos[node] == (ENABLE_OPERATION, sign * MAX_PERMILLE)
    assert rpdos[3 - node] == (ENABLE_OPERATION, 125)


# ----------------------------------------------------------------- drive faults, per drive
@pytest.mark.parametrize("node", NODES)
def test_a_fault_bit_in_either_drives_tpdo_faults(drives, node):
    d = drives()
    d.running()
    k = d.k
    rpdos = d.cycle(statusword={node: SW_FAULT})
    _faulted_with_zero_torque(d, rpdos, f"drive {node} statusword 0x0208: fault bit set", k)


@pytest.mark.parametrize(("node", "fresh_too"), list(itertools.product(NODES, (False, True))))
def test_a_fault_bit_in_either_drives_late_tpdo_faults(drives, node, fresh_too):
    # a TPDO taken before this cycle's SYNC (an answer to an earlier one) with the fault bit: a
    # fault all the same, also when the drive's answer to this SYNC (no fault bit) came as well
    d = drives()
    d.running()
    k = d.k
    answer = NODES if fresh_too else (3 - node,)
    rpdos = d.cycle(answer=answer, early=lambda d: d.tpdo(node, SW_FAULT, stamp_us=7, early=True))
    _faulted_with_zero_torque(d, rpdos, f"drive {node} statusword fault bit set (in a late TPDO)", k)


@pytest.mark.parametrize(("node", "mode"), list(itertools.product(NODES, ("READY", "RUNNING"))))
def test_an_emcy_of_either_drive_faults_in_ready_and_running(drives, node, mode):
    d = drives("firmware.require_arm=true")  # READY waits for an arm, so it can be held there
    d.bring_up_done()
    if mode == "RUNNING":
        d.fw.armed = d.fw._start_requested = True
        d.cycle()
    d.cycle()
    assert d.fw.safety.mode.value == mode
    k = d.k
    rpdos = d.cycle(before=lambda d: d.frame(cob_id.emcy(node), encode_emcy(0x2310, 0x03)))
    _faulted_with_zero_torque(d, rpdos, f"EMCY 0x2310 from drive {node}", k)
    assert d.fw.counters["emcy"] == 1


@pytest.mark.parametrize("node", NODES)
def test_an_emcy_without_an_error_code_is_no_fault(drives, node):
    # error code 0000: "error reset or no error" (CiA 301 §7.2.7.1)
    d = drives()
    d.running()
    d.cycle(before=lambda d: d.frame(cob_id.emcy(node), encode_emcy(0x0000, 0x00)))
    assert d.fw.safety.mode == Mode.RUNNING and d.fw.counters["emcy"] == 0


@pytest.mark.parametrize("node", NODES)
def test_a_boot_up_message_of_either_drive_while_running_faults(drives, node):
    d = drives()
    d.running()
    k = d.k
    rpdos = d.cycle(before=lambda d: d.frame(cob_id.heartbeat(node), encode_heartbeat(HB_BOOTUP)))
    _faulted_with_zero_torque(d, rpdos, f"drive {node} rebooted (boot-up message)", k)


@pytest.mark.parametrize("node", NODES)
def test_either_drives_lost_heartbeat_faults(drives, node):
    d = drives()
    d.running()
    timeout_cycles = d.fw.cfg.drive_heartbeat_timeout_ms * 1_000_000 // d.period_ns
    other = (3 - node,)
    for _ in range(timeout_cycles):   # the last heartbeat exactly the timeout old: not yet lost
        d.cycle(heartbeats=other)
    assert d.fw.safety.mode == Mode.RUNNING
    k = d.k
    rpdos = d.cycle(heartbeats=other)
    _faulted_with_zero_torque(d, rpdos, f"drive {node} heartbeat lost", k)


# ----------------------------------------------------------------- the start and the enable walk
START_CONDITIONS = ("drive 1 enabled", "drive 2 enabled", "drive 1 sample", "drive 2 sample", "armed",
                    "start requested")


@pytest.mark.parametrize("missing", START_CONDITIONS)
def test_running_starts_only_with_every_condition(drives, missing):
    d = drives("firmware.require_arm=true")
    d.bring_up_done()
    d.cycle()   # both drives answer enabled: the walk is done, but no arm yet
    assert d.fw.safety.mode == Mode.READY
    d.fw.armed = missing != "armed"
    d.fw._start_requested = missing != "start requested"
    node = int(missing.split()[1]) if missing.startswith("drive") else None
    statusword = {node: SW_SWITCHED_ON} if missing.endswith("enabled") else None
    answer = tuple(n for n in NODES if not (missing.endswith("sample") and n == node))
    for _ in range(3):
        rpdos = d.cycle(answer=answer, statusword=statusword)
        assert d.fw.safety.mode == Mode.READY
        assert all(torque == 0 for _, torque in rpdos.values())
    d.fw.armed = d.fw._start_requested = True
    d.cycle()
    assert d.fw.safety.mode == Mode.RUNNING


@pytest.mark.parametrize("node", NODES)
def test_either_drive_not_enabled_in_time_faults(drives, node):
    d = drives("firmware.enable_cycles=3")
    d.bring_up_done()
    stuck = {node: SW_SWITCHED_ON}
    for _ in range(3):  # cycles 1…3 of READY are allowed (the walk's own cycles)
        d.cycle(statusword=stuck)
    assert d.fw.safety.mode == Mode.READY
    k = d.k
    rpdos = d.cycle(statusword=stuck)
    _faulted_with_zero_torque(d, rpdos, "drives not enabled after 3 cycles", k)


# ----------------------------------------------------------------- bring-up (its steps: tests/test_bring_up_checks.py)
def test_a_failed_bring_up_is_a_fault_and_no_drive_is_enabled(drives, monkeypatch):
    import firmware_sim.firmware as firmware_module
    from firmware_sim.bring_up import BringUpError

    def failing(*args):
        raise BringUpError("drive 2: 0x6061 does not show mode 10 after writing 0x6060")

    monkeypatch.setattr(firmware_module, "bring_up", failing)
    d = drives()
    assert d.fw.run(lambda: False) == 1
    assert d.fw.safety.mode == Mode.FAULT
    assert d.fw.safety.cause == "bring-up: drive 2: 0x6061 does not show mode 10 after writing 0x6060"
    assert d.rpdos() == {}   # not one RPDO (let alone an enable) went out
