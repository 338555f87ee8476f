"""The master's walk of the CiA 402 state machine (``bus.cia402.MASTER_PATH``,
``master_controlword``) against the standard, and both sides together: the master's
controlwords drive the emulated drive from every state to OPERATION ENABLED.

The standard's reading (which command leaves which state towards OPERATION ENABLED, with which
transition number) is written here, not imported; the drive-side table it is checked against
lives in ``test_cia402_drive`` (``STANDARD``), the drive-side test's own reading.
"""

from __future__ import annotations

import pytest
from test_cia402_drive import FAULT, OE, QSA, RTSO, SO, SOD, STANDARD, Bench, standard_command

from bus import cia402
from bus.cia402 import State

# the way to OPERATION ENABLED, per the Figure "State machine": (command, transition)
TOWARDS_ENABLED = {
    SOD: ("shutdown", 2),
    RTSO: ("switch on", 3),
    SO: ("enable operation", 4),
    OE: ("enable operation", None),        # stay: the command that holds the state
    QSA: ("disable voltage", 12),          # works with every quick stop option code; 16 only with 5–8
    FAULT: ("fault reset", 15),
}


def test_master_path_is_the_standard_way():
    got = {s.value: ("fault reset" if c == cia402.Command.FAULT_RESET else standard_command(int(c)), n)
           for s, (c, n) in cia402.MASTER_PATH.items()}
    assert got == TOWARDS_ENABLED
    assert cia402.NEXT_COMMAND_TO_ENABLE == {s: int(c) for s, (c, _) in cia402.MASTER_PATH.items()}


@pytest.mark.parametrize("state", [SOD, RTSO, SO, QSA])
def test_each_master_step_is_the_numbered_transition_of_the_drive_table(state):
    command, number = TOWARDS_ENABLED[state]
    assert STANDARD[(state, command)][0] == number


def test_fault_reset_drops_bit_7_first_when_it_is_still_set():
    cw = cia402.master_controlword(State.FAULT, previous=0x0F)
    assert cw == 0x80
    assert cia402.master_controlword(State.FAULT, previous=cw) & 0x80 == 0   # no edge without a 0
    assert cia402.master_controlword(State.FAULT, previous=0x00) == 0x80


def test_master_passes_over_states_that_end_by_themselves_and_keeps_an_unknown_one():
    for state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
        assert cia402.command_of(cia402.master_controlword(state, 0x0F)) == cia402.Command.SHUTDOWN
    assert cia402.master_controlword(None, 0x1234) == 0x1234


@pytest.mark.parametrize("option", [2, 6])
@pytest.mark.parametrize("start", [SOD, RTSO, SO, OE, QSA, FAULT])
def test_master_walks_the_drive_to_operation_enabled(start, option):
    """Both sides: the master reads the drive's statusword each SYNC and sends the next
    controlword; from every state the drive reaches OPERATION ENABLED in at most five SYNCs, and
    every step it took is one of the standard's transitions."""
    bench = Bench(quick_stop_option=option)
    if start == QSA and option == 2:
        start = SOD  # with option 0–4 quick stop ends in SWITCH ON DISABLED by itself
    bench.reach(start)
    cw = 0x0F if start != FAULT else 0x80   # a fault during fault reset held: the hardest start
    bench.events.clear()
    for _ in range(5):
        state = cia402.decode_state(bench.drive.statusword())
        if state == State.OPERATION_ENABLED:
            break
        cw = cia402.master_controlword(state, cw)
        bench.cycle(cw)
    assert bench.state() == OE
    legal = {(a, b) for (a, _), (_, b) in STANDARD.items()} | {(FAULT, SOD)}
    for kind, text in bench.events:
        a, b = text.removeprefix("drive 1: ").split(" -> ")
        assert kind == "cia402" and (a, b) in legal
