"""The emulated drive's CiA 402 power state machine against the standard (CiA 402-2 / IEC
61800-7-201, Figure "State machine", Table "Device control commands", Table "Statusword").

The expected tables below are written here from the standard, in its own words (state names,
command names, transition numbers) — not imported from ``bus.cia402`` — so that the code's table
and this one are two independent readings that must agree. The drive runs in process (its frames
go to a list), one SYNC per controlword, as the cyclic phase of the bench drives it.
"""

from __future__ import annotations

import pytest
from canopen.sdo import SdoAbortedError
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from bus import cia402
from bus.canopen_link import network_on
from bus.cia301 import NMT_START
from bus.codecs import codecs_from_od
from bus.object_dictionary import load_od
from plant_emulator.drive import EmulatedDrive

SOD, RTSO, SO, OE, QSA, FRA, FAULT = ("SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON",
                                      "OPERATION ENABLED", "QUICK STOP ACTIVE", "FAULT REACTION ACTIVE",
                                      "FAULT")


def standard_command(cw: int) -> str:
    """Table "Device control commands": bits 3..0 (bit 7 = 0) → the command."""
    b0, b1, b2, b3 = (cw >> 0) & 1, (cw >> 1) & 1, (cw >> 2) & 1, (cw >> 3) & 1
    if b1 == 0:
        return "disable voltage"                     # 0bxxxx xx0x
    if b2 == 0:
        return "quick stop"                          # 0bxxxx x01x
    if b0 == 0:
        return "shutdown"                            # 0bxxxx x110
    return "enable operation" if b3 else "switch on"  # 0bxxxx 1111 / 0bxxxx 0111 (= disable operation)


# Figure "State machine": (state, command) → (transition, next state); every pair not listed leaves
# the state as it is. "switch on" in OPERATION ENABLED is "disable operation" (5); "enable
# operation" in READY TO SWITCH ON is "switch on + enable operation": 3, then 4 once SWITCHED ON
# has been executed — this drive takes 4 at the next SYNC that carries the command again.
STANDARD = {
    (SOD, "shutdown"): (2, RTSO),
    (RTSO, "switch on"): (3, SO),
    (RTSO, "enable operation"): (3, SO),
    (SO, "enable operation"): (4, OE),
    (OE, "switch on"): (5, SO),
    (SO, "shutdown"): (6, RTSO),
    (RTSO, "disable voltage"): (7, SOD),
    (RTSO, "quick stop"): (7, SOD),
    (OE, "shutdown"): (8, RTSO),
    (OE, "disable voltage"): (9, SOD),
    (SO, "disable voltage"): (10, SOD),
    (SO, "quick stop"): (10, SOD),
    (OE, "quick stop"): (11, QSA),
    (QSA, "disable voltage"): (12, SOD),
    (QSA, "enable operation"): (16, OE),
}

# Table "Statusword": bits 6, 5, 3, 2, 1, 0 of each state (x = don't care → masked out)
STATUS = {
    "NOT READY TO SWITCH ON": (0b0100_1111, 0b0000_0000),
    SOD: (0b0100_1111, 0b0100_0000),
    RTSO: (0b0110_1111, 0b0010_0001),
    SO: (0b0110_1111, 0b0010_0011),
    OE: (0b0110_1111, 0b0010_0111),
    QSA: (0b0110_1111, 0b0000_0111),
    FRA: (0b0100_1111, 0b0000_1111),
    FAULT: (0b0100_1111, 0b0000_1000),
}
VOLTAGE_ON = {SO, OE, QSA}   # bit 4 "voltage enabled": high voltage applied to the power stage
REMOTE = 1 << 9              # bit 9: the controlword is obeyed (this drive always is remote)

# Quick stop option code 0x605A: 0–4 end in SWITCH ON DISABLED (transition 12 by itself), 5–8 stay
# in QUICK STOP ACTIVE
STAY_IN_QUICK_STOP = {0: False, 1: False, 2: False, 3: False, 4: False, 5: True, 6: True, 7: True, 8: True}

# how to reach each state from SWITCH ON DISABLED with the standard's commands (quick stop with an
# option code that stays)
PATH = {SOD: [], RTSO: [0x06], SO: [0x06, 0x07], OE: [0x06, 0x07, 0x0F], QSA: [0x06, 0x07, 0x0F, 0x0B]}


class Bench:
    """One emulated drive, NMT operational, its frames and events recorded, time in SYNCs."""

    codec = codecs_from_od(load_od(1), (1,))

    def __init__(self, quick_stop_option: int = 6) -> None:
        self.frames: list[tuple[int, bytes]] = []
        self.events: list[tuple[str, str]] = []
        self.drive = EmulatedDrive(1, self.codec, network_on(None),
                                   lambda i, d: self.frames.append((i, bytes(d))),
                                   lambda k, t: self.events.append((k, t)))
        self.now_ns = 0
        self.drive.boot(self.now_ns)
        self.drive.on_nmt(NMT_START, self.now_ns)
        self.drive.node.set_data(0x6060, 0, (10).to_bytes(1, "little", signed=True))  # CST
        self.write_option(quick_stop_option)

    def write_option(self, option: int) -> None:
        """0x605A over the drive's SDO server path (the write callback)."""
        self.drive.node.set_data(0x605A, 0, option.to_bytes(2, "little", signed=True))

    def cycle(self, cw: int, torque: int = 0) -> int:
        """RPDO (controlword, torque) then SYNC; returns the statusword of that SYNC's TPDO."""
        self.now_ns += 2_000_000
        self.drive.on_rpdo(cw, torque)
        self.drive.on_sync(self.now_ns)
        return self.drive.statusword()

    def state(self) -> str:
        return self.drive.state.value

    def reach(self, state: str) -> None:
        if state == FAULT:
            self.reach(OE)
            self.drive.fault(0x5000, "test: device hardware")
        for cw in PATH.get(state, []):
            self.cycle(cw)
        assert self.state() == state


def test_the_code_table_has_the_standard_transition_numbers():
    """Every (state, command) → (number, state) of ``bus.cia402.DRIVE_TRANSITIONS`` is the
    standard's, and it lists every commanded transition of the standard (2–12, 16)."""
    code = {(s.value, standard_command(int(c))): (n, t.value) for (s, c), (n, t) in cia402.DRIVE_TRANSITIONS.items()}
    assert code == STANDARD
    assert {n for n, _ in STANDARD.values()} == {2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 16}
    assert cia402.TRANSITION_FAULT_RESET == (15, cia402.State.SWITCH_ON_DISABLED)
    assert cia402.TRANSITION_QUICK_STOP_DONE == (12, cia402.State.SWITCH_ON_DISABLED)


@pytest.mark.parametrize("cw", range(16))
def test_command_decoding_is_the_standard_table(cw):
    assert standard_command(int(cia402.command_of(cw))) == standard_command(cw)
    assert cia402.command_of(cw | 0xFF70) == cia402.command_of(cw)  # only bits 3..0 select it


@pytest.mark.parametrize("state", [SOD, RTSO, SO, OE, QSA])
@pytest.mark.parametrize("cw", range(16))
def test_every_command_in_every_state(state, cw):
    """All 16 patterns of bits 3..0 in each state a controlword can leave: the standard's next
    state, an event naming both states when it changed, and the statusword of the new state."""
    bench = Bench(quick_stop_option=6)
    bench.reach(state)
    bench.events.clear()
    sw = bench.cycle(cw)
    number, expected = STANDARD.get((state, standard_command(cw)), (None, state))
    assert bench.state() == expected
    assert bench.events == ([] if number is None else [("cia402", f"drive 1: {state} -> {expected}")])
    mask, value = STATUS[expected]
    assert sw & mask == value
    assert bool(sw & (1 << 4)) == (expected in VOLTAGE_ON)
    assert sw & REMOTE


@pytest.mark.parametrize("cw", range(16))
def test_fault_leaves_only_on_the_rising_edge_of_bit_7(cw):
    """In FAULT no command of bits 3..0 acts (the drive stays, torque zero); bit 7 going 0 → 1
    is fault reset, transition 15, to SWITCH ON DISABLED, whatever bits 3..0 say."""
    bench = Bench()
    bench.reach(FAULT)
    assert bench.cycle(cw, 500) & 0x4F == 0x08 and bench.state() == FAULT
    assert bench.drive.applied_permille == 0
    bench.cycle(cw | 0x80)
    assert bench.state() == SOD
    assert bench.drive.fault_code == 0 and bench.drive.error_register == 0
    assert bench.frames[-1] == (0x81, bytes(8))  # EMCY "error reset / no error"


def test_fault_reset_is_the_edge_not_the_level():
    """Bit 7 held at 1 through a new fault does not reset it again: the level is no command."""
    bench = Bench()
    bench.reach(FAULT)
    bench.cycle(0x80)
    assert bench.state() == SOD
    bench.drive.fault(0x5000, "test: second fault")
    for _ in range(3):
        bench.cycle(0x80)             # bit 7 still 1: no edge
        assert bench.state() == FAULT
    bench.cycle(0x00)
    assert bench.state() == FAULT      # bit 7 dropped: nothing yet
    bench.cycle(0x80)
    assert bench.state() == SOD        # 0 → 1: reset


@pytest.mark.parametrize("state", [SOD, RTSO, SO, OE, QSA])
def test_a_fault_in_any_state_ends_in_fault(state):
    """Transitions 13 + 14: from any state to FAULT, torque zero, one EMCY with the code."""
    bench = Bench()
    bench.reach(state)
    bench.frames.clear()
    bench.drive.fault(0x8130, "test: heartbeat")
    assert bench.state() == FAULT and bench.drive.statusword() & 0x4F == 0x08
    assert [(i, d[:2]) for i, d in bench.frames] == [(0x81, (0x8130).to_bytes(2, "little"))]
    bench.drive.fault(0x5000, "test: a second cause")
    assert len(bench.frames) == 1 and bench.drive.fault_code == 0x8130  # the first cause is kept


def test_switch_on_and_enable_operation_passes_through_switched_on():
    """Switch on + enable operation (0x0F) in READY TO SWITCH ON: transition 3, the statusword of
    that SYNC shows SWITCHED ON, and 4 follows at the next SYNC; torque only once enabled."""
    bench = Bench()
    bench.reach(RTSO)
    assert bench.cycle(0x0F, 300) & 0x6F == 0x23
    assert bench.drive.applied_permille == 0
    assert bench.cycle(0x0F, 300) & 0x6F == 0x27
    assert bench.drive.applied_permille == 300


@pytest.mark.parametrize("option", range(9))
def test_quick_stop_option_codes(option):
    """Transition 11 from OPERATION ENABLED; with 0x605A = 0–4 the drive stops and goes on to
    SWITCH ON DISABLED by itself (12); with 5–8 it stays in QUICK STOP ACTIVE (torque zero) until
    enable operation (16) or disable voltage (12)."""
    bench = Bench(quick_stop_option=option)
    bench.reach(OE)
    sw = bench.cycle(0x0B, 500)
    assert bench.drive.applied_permille == 0
    if not STAY_IN_QUICK_STOP[option]:
        assert bench.state() == SOD and sw & 0x4F == 0x40
        return
    assert bench.state() == QSA and sw & 0x6F == 0x07
    for cw in (0x0B, 0x06, 0x07):            # quick stop again, shutdown, switch on: no transition
        bench.cycle(cw, 500)
        assert bench.state() == QSA and bench.drive.applied_permille == 0
    bench.cycle(0x0F, 500)                   # 16
    assert bench.state() == OE and bench.drive.applied_permille == 500
    bench.cycle(0x0B)
    bench.cycle(0x0D)                        # disable voltage (bit 1 = 0): 12
    assert bench.state() == SOD


@pytest.mark.parametrize("option", [-1, 9, 0x7FFF])
def test_quick_stop_option_outside_the_standard_codes_is_refused(option):
    bench = Bench(quick_stop_option=2)
    with pytest.raises(SdoAbortedError) as e:
        bench.write_option(option)
    assert e.value.code == 0x06090030               # value range exceeded
    bench.reach(OE)
    bench.cycle(0x02)
    assert bench.state() == SOD             # still option 2


@given(st.integers(0, 0xFFFF))
def test_statusword_decoding_is_the_standard_table(sw):
    """decode_state gives the one state whose pattern the statusword shows, or None."""
    matching = [s for s, (mask, value) in STATUS.items() if sw & mask == value]
    decoded = cia402.decode_state(sw)
    assert (decoded.value if decoded else None) == (matching[0] if matching else None)
    assert len(matching) <= 1


class DriveAgainstTheStandard(RuleBasedStateMachine):
    """Any sequence of controlwords, faults and option writes: the drive's state is the one the
    standard's table gives, step by step (the model lives here: state, last bit 7, option)."""

    @initialize(option=st.integers(0, 8))
    def start(self, option):
        self.bench = Bench(quick_stop_option=option)
        self.model, self.last_cw, self.option = SOD, 0, option

    @rule(cw=st.integers(0, 0xFFFF), torque=st.integers(-3000, 3000))
    def controlword(self, cw, torque):
        self.bench.cycle(cw, torque)
        if self.model == FAULT:
            if cw & 0x80 and not self.last_cw & 0x80:
                self.model = SOD                                          # 15
        else:
            _, self.model = STANDARD.get((self.model, standard_command(cw)), (None, self.model))
            if self.model == QSA and not STAY_IN_QUICK_STOP[self.option]:
                self.model = SOD                                          # 12 by itself
        self.last_cw = cw
        assert self.bench.drive.applied_permille == (torque if self.model == OE else 0)

    @rule(code=st.sampled_from([0x5000, 0x8130, 0x8250, 0x8700]))
    def fault(self, code):
        self.bench.drive.fault(code, "test")
        self.model = FAULT                                                # 13, 14

    @precondition(lambda self: self.model != QSA)
    @rule(option=st.integers(0, 8))
    def option_code(self, option):
        self.bench.write_option(option)
        self.option = option

    @invariant()
    def same_state(self):
        assert self.bench.state() == self.model
        mask, value = STATUS[self.model]
        assert self.bench.drive.statusword() & mask == value


TestDriveAgainstTheStandard = DriveAgainstTheStandard.TestCase
TestDriveAgainstTheStandard.settings = settings(settings.default, max_examples=min(100, settings.default.max_examples),
                                                stateful_step_count=25)  # fewer with the mutation profile
