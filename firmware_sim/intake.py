"""Sample intake: which received TPDO1 is this cycle's sample of a drive.

A TPDO is this cycle's sample if it is *fresh* (its sample time stamp 0x2001 does not repeat the
last one used: a repeat is a stale latch) and, in real time, not *late* (an answer to an earlier
SYNC, judged by its latch offset, ``LateGate``). Frames taken before this cycle's SYNC went out
(``early``) can never be a sample of it; a TPDO among them is counted late. No bus here: the
executive hands in decoded TPDOs with their arrival time, so every rule is unit-testable.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from bus.cia402 import SW_FAULT

LATCH_WINDOW = 64      # samples per drive whose latch offsets judge whether a TPDO is late (real time)
LATCH_MARGIN_US = 50   # a fresh sample is latched after its SYNC: at most this below the low recent offsets
LATE_RELEARN_CYCLES = 3  # cycles in a row with a drive's only TPDO judged late → relearn its latch offsets

FRESH, DUPLICATE, STALE, LATE = "fresh", "duplicate", "stale", "late"


@dataclass
class Sample:
    """One drive's fresh TPDO of this cycle."""

    statusword: int
    position: int
    stamp_us: int | None
    arrival_ns: int


class LateGate:
    """Per drive, the latch offsets (sample stamp − SYNC sent [µs]) of the recent samples used."""

    def __init__(self, period_us: int) -> None:
        self.period_us = period_us
        self.recent: deque[int] = deque(maxlen=LATCH_WINDOW)
        self._ref: int | None = None

    def offset(self, stamp_us: int, sync_us: int) -> int:
        """Sample stamp − the SYNC's send time [µs], relative to the drive's first such offset
        (signed; the drive's clock need not agree with the master's, only run at its rate)."""
        raw = (stamp_us - sync_us) & 0xFFFF
        if self._ref is None:
            self._ref = raw
        return ((raw - self._ref + 0x8000) & 0xFFFF) - 0x8000

    def is_late(self, offset: int) -> bool:
        """Whether a TPDO whose latch offset is ``offset`` [µs] answers an earlier SYNC.

        An answer to this SYNC is latched a latency after the SYNC went out; an answer to the SYNC
        before lies about a period lower. Judged against the recent samples used: late if more than
        a quarter period below their median (which the few late answers taken by mistake cannot
        move), or more than ``LATCH_MARGIN_US`` below their lowest tenth (a few such mistakes cannot
        move that either) — a drive cannot latch before it received the SYNC, which also catches an
        answer whose own latch came ¾ period late. Until 4 samples are in nothing is judged late.
        """
        recent = self.recent
        if len(recent) < 4:
            return False
        ordered = sorted(recent)
        median, low = ordered[len(ordered) // 2], ordered[len(ordered) // 10]
        return offset < median - self.period_us // 4 or offset < low - LATCH_MARGIN_US

    def relearn(self) -> None:
        self.recent.clear()


class SampleIntake:
    """This cycle's fresh samples, and what else the drives sent (late, stale).

    ``begin(sync_us)`` when SYNC goes out, ``offer(...)`` per TPDO, ``end()`` after the cycle's
    supervision. ``last_stamp`` is the stamp of the sample last *used* by the control step
    (``mark_used``); a TPDO repeating it is stale. In lockstep the stamps count the SYNCs the plant
    saw and nothing is late short of the timeout, after which the frames already in are taken
    early (late) before the next SYNC goes out.
    """

    def __init__(self, nodes: tuple[int, ...], period_us: int, realtime: bool) -> None:
        self.nodes = nodes
        self.period_us = period_us
        self.realtime = realtime
        self.counters = {"stale_tpdo": 0, "late_tpdo": 0, "latch_relearn": 0}
        self.reset()

    def reset(self) -> None:
        """Forget every drive's history (after a FAULT reset)."""
        self.gates = {n: LateGate(self.period_us) for n in self.nodes}
        self.last_stamp: dict[int, int | None] = {n: None for n in self.nodes}
        self.fresh: dict[int, Sample] = {}
        self.late_seen: set[int] = set()    # answered this cycle, but late
        self.late_fault: set[int] = set()   # ... and that late answer had the statusword's fault bit
        self.stale_seen: set[int] = set()   # a stale TPDO since its last fresh sample
        self._judged_late: set[int] = set()  # this cycle, by the latch-offset gate
        self._judged_late_run = {n: 0 for n in self.nodes}
        self._sync_us = 0
        self._early: set[int] = set()
        # every TPDO judged late since the last ``end``: (node, read [ns], python-can receive stamp [s], stamp [µs])
        self.late_taken: list[tuple[int, int, float, int | None]] = []

    def begin_early(self) -> None:
        """Frames taken before a SYNC goes out follow: a drive's late TPDO among them counts once."""
        self._early = set()

    def begin(self, sync_us: int) -> None:
        """This cycle's SYNC went out at ``sync_us`` [µs, master clock]."""
        self._sync_us = sync_us
        self.fresh = {}

    @property
    def complete(self) -> bool:
        return len(self.fresh) == len(self.nodes)

    def offer(self, node: int, statusword: int, position: int, stamp_us: int | None, arrival_ns: int,
              running: bool, early: bool = False, rx_stamp_s: float = 0.0) -> str:
        """One TPDO1 of ``node``; returns FRESH (taken as this cycle's sample), DUPLICATE, STALE or LATE.
        ``rx_stamp_s``: the frame's receive time stamp (python-can's, 0: none), kept for a late one."""
        if early:
            self.late_taken.append((node, arrival_ns, rx_stamp_s, stamp_us))
            if node not in self._early:
                self._early.add(node)
                self.counters["late_tpdo"] += 1
                self.late_seen.add(node)
            self._late_status(node, statusword)
            return LATE
        if node in self.fresh:
            return DUPLICATE
        if running and stamp_us is not None and stamp_us == self.last_stamp[node]:
            self.counters["stale_tpdo"] += 1
            self.stale_seen.add(node)
            return STALE
        if self.realtime and stamp_us is not None:
            gate = self.gates[node]
            offset = gate.offset(stamp_us, self._sync_us)
            if running and gate.is_late(offset):
                self.late_taken.append((node, arrival_ns, rx_stamp_s, stamp_us))
                self.counters["late_tpdo"] += 1
                self.late_seen.add(node)  # not a sample of this cycle: predicted through
                self._judged_late.add(node)
                self._late_status(node, statusword)
                return LATE
            gate.recent.append(offset)  # also while walking to enabled: judged from the start
        self.fresh[node] = Sample(statusword, position, stamp_us, arrival_ns)
        self.stale_seen.discard(node)
        return FRESH

    def _late_status(self, node: int, statusword: int) -> None:
        """A late answer is no sample, but a fault it reports is a fault all the same."""
        if statusword & SW_FAULT:
            self.late_fault.add(node)

    def end(self) -> None:
        """After the cycle's supervision: relearn a drive judged late ``LATE_RELEARN_CYCLES`` cycles
        in a row (its latency itself changed — a load burst ended, say — rather than judge every
        fresh sample late for good); forget this cycle's late answers."""
        for n in self.nodes:
            judged_late = n in self._judged_late and n not in self.fresh
            self._judged_late_run[n] = self._judged_late_run[n] + 1 if judged_late else 0
            if self._judged_late_run[n] >= LATE_RELEARN_CYCLES:
                self.gates[n].relearn()
                self._judged_late_run[n] = 0
                self.counters["latch_relearn"] += 1
        self.late_seen.clear()
        self.late_fault.clear()
        self._judged_late.clear()
        self.late_taken = []

    def mark_used(self, samples: dict[int, Sample]) -> None:
        """The control step used these samples: their stamps are the ones a stale TPDO repeats."""
        for n, s in samples.items():
            self.last_stamp[n] = s.stamp_us
