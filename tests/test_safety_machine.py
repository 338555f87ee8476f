"""The firmware's safety state machine (``firmware_sim.safety``): every allowed and every
forbidden transition, and its two promises as properties — no silent recovery (FAULT is left only
through ``reset()`` to INIT, or by stopping) and reset semantics (the first cause is kept until a
reset, also through FAULT → STOPPING → FAULT; the reset clears it and sends bring-up round again).

The expected table is written here from the module's specification (its docstring diagram and
the README's safety section), not read from ``_ALLOWED``:

    INIT ──bring-up ok──▶ READY ──start──▶ RUNNING ──end / signal──▶ STOPPING ──▶ STOPPED
      └───────────────────┴──────────────────┴── any fault ──▶ FAULT ──reset()──▶ INIT
    (and a signal stops from INIT, READY and FAULT too)
"""

from __future__ import annotations

import itertools

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from firmware_sim.safety import Mode, SafetyMachine

INIT, READY, RUNNING, STOPPING, STOPPED, FAULT = ("INIT", "READY", "RUNNING", "STOPPING", "STOPPED", "FAULT")
ALL = (INIT, READY, RUNNING, STOPPING, STOPPED, FAULT)
GO = {(INIT, READY), (INIT, STOPPING), (READY, RUNNING), (READY, STOPPING), (RUNNING, STOPPING),
      (STOPPING, STOPPED), (FAULT, STOPPING)}       # what go() may do
FAULT_FROM = {INIT, READY, RUNNING, STOPPING}      # fault(): every mode but FAULT itself and STOPPED
PATH = {INIT: [], READY: [READY], RUNNING: [READY, RUNNING], STOPPING: [STOPPING], STOPPED: [STOPPING, STOPPED]}


def machine_in(mode: str) -> tuple[SafetyMachine, list[tuple[str, str, str]]]:
    """A machine brought to ``mode`` by allowed steps; its change log."""
    log: list[tuple[str, str, str]] = []
    m = SafetyMachine(lambda old, new, why: log.append((old.value, new.value, why)))
    if mode == FAULT:
        assert m.go(Mode.READY) and m.fault("drive 1: TPDO missing", cycle=7)
    for step in PATH.get(mode, []):
        assert m.go(Mode(step))
    assert m.mode.value == mode
    log.clear()
    return m, log


@pytest.mark.parametrize(("old", "new"), list(itertools.product(ALL, ALL)))
def test_every_go_transition(old, new):
    """go(): the 7 allowed pairs move and report once; the other 29 return False, stay, report
    nothing and touch no cause."""
    m, log = machine_in(old)
    cause = m.cause
    moved = m.go(Mode(new), "why")
    assert moved == ((old, new) in GO)
    assert m.mode.value == (new if moved else old)
    assert log == ([(old, new, "why")] if moved else [])
    assert m.cause == cause


@pytest.mark.parametrize("mode", ALL)
def test_fault_from_every_mode(mode):
    m, log = machine_in(mode)
    entered = m.fault("EMCY 0x8130 from drive 2", cycle=42)
    assert entered == (mode in FAULT_FROM)
    if entered:
        assert m.mode == Mode.FAULT and m.cause == "EMCY 0x8130 from drive 2" and m.fault_cycle == 42
        assert log == [(mode, FAULT, "EMCY 0x8130 from drive 2")]
    else:
        assert m.mode.value == mode and log == []


@pytest.mark.parametrize("mode", ALL)
def test_reset_only_from_fault_clears_the_cause_and_returns_to_init(mode):
    m, log = machine_in(mode)
    reset = m.reset()
    assert reset == (mode == FAULT)
    if reset:
        assert m.mode == Mode.INIT and m.cause is None and m.fault_cycle is None
        assert log == [(FAULT, INIT, "reset")]
        assert m.go(Mode.READY)           # bring-up must run again: READY, not RUNNING, is next
    else:
        assert m.mode.value == mode and log == []


def test_first_cause_kept():
    m, _ = machine_in(RUNNING)
    m.fault("first", 1)
    assert not m.fault("second", 2)
    assert (m.cause, m.fault_cycle) == ("first", 1)


def test_first_cause_kept_through_stopping():
    """A fault while stopping after a fault is a consequence: the run ends with the first cause."""
    m, _ = machine_in(FAULT)
    assert m.go(Mode.STOPPING)
    assert m.fault("drive 2: heartbeat lost", 99)
    assert (m.mode, m.cause, m.fault_cycle) == (Mode.FAULT, "drive 1: TPDO missing", 7)


def test_a_second_fault_after_reset_is_its_own_cause():
    m, _ = machine_in(FAULT)
    m.reset()
    m.go(Mode.READY)
    m.fault("second", 9)
    assert (m.cause, m.fault_cycle) == ("second", 9)


class SafetyProperties(RuleBasedStateMachine):
    """Any sequence of go / fault / reset: the machine follows the table above, never leaves
    FAULT except by reset() (to INIT) or by stopping, keeps the first cause while in FAULT, and
    reports every change exactly once."""

    def __init__(self):
        super().__init__()
        self.log: list[tuple[str, str, str]] = []
        self.m = SafetyMachine(lambda old, new, why: self.log.append((old.value, new.value, why)))
        self.model, self.cause = INIT, None

    @rule(new=st.sampled_from(ALL))
    def go(self, new):
        before = len(self.log)
        moved = self.m.go(Mode(new))
        assert moved == ((self.model, new) in GO)
        if moved:
            assert self.log[before:] == [(self.model, new, "")]
            if self.model == FAULT:
                assert new == STOPPING        # no silent recovery: FAULT → READY/RUNNING never
            self.model = new
        else:
            assert len(self.log) == before

    @rule(cause=st.text(min_size=1, max_size=8), cycle=st.none() | st.integers(0, 10**6))
    def fault(self, cause, cycle):
        entered = self.m.fault(cause, cycle)
        assert entered == (self.model in FAULT_FROM)
        if entered:
            self.model, self.cause = FAULT, self.cause or (cause, cycle)  # the first since the last reset

    @rule()
    def reset(self):
        was_fault = self.model == FAULT
        assert self.m.reset() == was_fault
        if was_fault:
            self.model, self.cause = INIT, None

    @invariant()
    def follows_the_table(self):
        assert self.m.mode.value == self.model
        if self.model == FAULT:
            assert (self.m.cause, self.m.fault_cycle) == self.cause
        elif self.model in (INIT, READY, RUNNING):
            assert self.m.cause is None and self.m.fault_cycle is None  # a cause only after a fault

    @invariant()
    def every_change_logged_once(self):
        for (_, new, _), (old, _, _) in itertools.pairwise(self.log):
            assert new == old
        if self.log:
            assert self.log[-1][1] == self.model


TestSafetyProperties = SafetyProperties.TestCase
TestSafetyProperties.settings = settings(settings.default, max_examples=min(100, settings.default.max_examples),
                                         stateful_step_count=40)  # fewer with the mutation profile
