"""Supervision of the drives: one small ``DriveHealth`` per drive (statusword, heartbeat, the gap
in its samples, the CiA 402 enable walk), faults reported to the safety machine.

Supervision is in time, not in cycles (docs/supervision.md): a drive whose samples are missing
is predicted through, and FAULT comes only when the loss — the time from the SYNC of its last
fresh (or late) answer to this cycle's SYNC — exceeds ``tpdo_loss_ms``. Every gap (a run of
cycles predicted through for lack of a drive's fresh sample) is reported when it ends, with its
start, length and cycles, to ``on_gap``. Time is the SYNC time of each cycle: the master's
monotonic clock in real time, the bench's own time (cycle × period) in lockstep, where the
wall clock says nothing about the robot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from bus import cia402
from bus.cia301 import heartbeat_expired
from bus.cia402 import State, decode_state
from firmware_sim.intake import Sample
from firmware_sim.safety import Mode, SafetyMachine

MISSING, STALE, LATE = "missing", "stale", "late"  # a gap's cause: what its first cycle lacked


@dataclass(frozen=True)
class Gap:
    """Cycles in a row that one drive gave no fresh sample, predicted through.

    ``t_ns``: SYNC time of its first cycle (monotonic, the cycle records' clock); ``length_us``:
    from the SYNC of the last sample before it to the SYNC of its last cycle (supervision time);
    ``cause``: MISSING (nothing came), STALE (a repeated sample stamp) or LATE (answers to earlier
    SYNCs only); ``ended``: the samples came back (False: open at a fault or the end of the run).
    """

    node: int
    t_ns: int
    length_us: int
    cycles_predicted: int
    cause: str
    ended: bool = True

    def record(self) -> dict:
        """The ``/firmware/gap`` message."""
        return {"t_ns": self.t_ns, "node": self.node, "length_us": self.length_us,
                "cycles_predicted": self.cycles_predicted, "cause": self.cause}


@dataclass
class DriveHealth:
    """What the master knows of one drive, and what it commands it."""

    node: int
    statusword: int = 0
    controlword: int = 0
    torque_permille: int = 0
    last_heartbeat_ns: int = 0
    last_heartbeat_bench_ns: int | None = None  # lockstep: the bench time of that heartbeat
    last_answer_t: int | None = None   # supervision time [ns] of the last cycle it answered
    gap_wall_ns: int = 0               # monotonic SYNC time of the gap's first cycle
    gap_cycles: int = 0
    gap_length_ns: int = 0
    gap_cause: str = MISSING
    gaps: list[Gap] = field(default_factory=list)

    def loss_ns(self, t: int) -> int:
        """Time since its last answer at supervision time ``t`` [ns] (0 before the first)."""
        return 0 if self.last_answer_t is None else t - self.last_answer_t

    def answered(self, t: int) -> None:
        self.last_answer_t = t

    def predicted(self, t: int, wall_ns: int, cause: str) -> None:
        """This cycle had no fresh sample: one more cycle predicted through."""
        if self.gap_cycles == 0:
            self.gap_wall_ns, self.gap_cause = wall_ns, cause
        self.gap_cycles += 1
        self.gap_length_ns = self.loss_ns(t)

    def close_gap(self, ended: bool = True) -> Gap | None:
        if not self.gap_cycles:
            return None
        gap = Gap(self.node, self.gap_wall_ns, self.gap_length_ns // 1000, self.gap_cycles, self.gap_cause, ended)
        self.gaps.append(gap)
        self.gap_cycles = self.gap_length_ns = 0
        return gap

    def enable_step(self, sample: Sample | None) -> bool:
        """READY: set the controlword that moves the drive on towards OPERATION ENABLED; returns
        whether it is there."""
        if sample is None:  # no answer this cycle: keep the command; judge by the last statusword seen
            self.torque_permille = 0
            return self.last_answer_t is not None and decode_state(self.statusword) == State.OPERATION_ENABLED
        state = decode_state(sample.statusword)
        if state == State.FAULT and self.controlword & cia402.CW_FAULT_RESET:
            self.controlword = 0x0000  # fault reset acts on a rising edge: drop the bit first
        else:
            self.controlword = cia402.NEXT_COMMAND_TO_ENABLE.get(state, cia402.CMD_SHUTDOWN)
        self.torque_permille = 0
        return state == State.OPERATION_ENABLED


class Supervisor:
    """The drives' health; faults go to ``safety`` with the cycle they were found in."""

    def __init__(self, nodes: tuple[int, ...], safety: SafetyMachine, tpdo_loss_ms: float,
                 heartbeat_timeout_ms: float, missing_tpdo_limit: int = 0,
                 on_gap: Callable[[Gap], None] | None = None) -> None:
        self.nodes = nodes
        self.safety = safety
        self.drives = {n: DriveHealth(n) for n in nodes}
        self.tpdo_loss_ns = round(tpdo_loss_ms * 1e6)
        self.heartbeat_timeout_ns = round(heartbeat_timeout_ms * 1e6)
        self.missing_tpdo_limit = missing_tpdo_limit
        self.on_gap = on_gap
        self.pending_fault: str | None = None
        self.counters = {"missing_tpdo": 0}

    def report(self, cause: str) -> None:
        """A fault found while receiving (EMCY, a drive's boot-up): raised at the next check."""
        self.pending_fault = self.pending_fault or cause

    def heartbeat(self, node: int, now_ns: int, bench_ns: int | None = None) -> None:
        """A heartbeat of ``node`` at monotonic ``now_ns`` (lockstep: and at bench time ``bench_ns``)."""
        d = self.drives[node]
        d.last_heartbeat_ns, d.last_heartbeat_bench_ns = now_ns, bench_ns

    def start_heartbeats(self, now_ns: int, bench_ns: int | None = None) -> None:
        for d in self.drives.values():
            d.last_heartbeat_ns, d.last_heartbeat_bench_ns = now_ns, bench_ns

    def reset(self) -> None:
        """After a FAULT reset: no pending fault, no loss, no open gap."""
        self.pending_fault = None
        for d in self.drives.values():
            d.last_answer_t = None
            d.gap_cycles = d.gap_length_ns = 0

    def _gap_closed(self, gap: Gap | None) -> None:
        if gap is not None and self.on_gap is not None:
            self.on_gap(gap)

    def check(self, fresh: dict[int, Sample], late: set[int], stale: set[int], t: int, wall_ns: int, cycle: int,
              now_ns: int, late_fault: set[int] = frozenset(), bench_ns: int | None = None) -> None:
        """One cycle's supervision. ``t`` [ns]: this cycle's SYNC in supervision time; ``wall_ns``:
        its monotonic SYNC time; ``now_ns``: the monotonic clock (heartbeats); ``bench_ns``: in
        lockstep, the bench time, on which a heartbeat must be late too (``heartbeat_lost``)."""
        running = self.safety.mode == Mode.RUNNING
        for n in self.nodes:
            d = self.drives[n]
            if running and n in late_fault:
                # a fault a late answer reports is a fault all the same, also when the drive's answer
                # to this SYNC (without the bit) came too: CiA 402 leaves FAULT only on a fault reset
                self.safety.fault(f"drive {n} statusword fault bit set (in a late TPDO)", cycle)
            sample = fresh.get(n)
            if sample is not None:
                d.answered(t)
                self._gap_closed(d.close_gap())
                d.statusword = sample.statusword
                if running and sample.statusword & cia402.SW_FAULT:
                    self.safety.fault(f"drive {n} statusword 0x{sample.statusword:04X}: fault bit set", cycle)
                continue
            if n in late:
                # a late answer is not a sample: predicted through, and the loss goes on growing, so a
                # drive that only ever answers late faults after the window like a silent one
                cause = LATE
            else:
                self.counters["missing_tpdo"] += 1
                cause = STALE if n in stale else MISSING
            if not running or d.last_answer_t is None:
                continue
            d.predicted(t, wall_ns, cause)
            loss = d.loss_ns(t)
            what = {STALE: "stale TPDO (sample time stamp repeated)", LATE: "no TPDO in time (late ones only)"}.get(
                cause, "no TPDO")
            if loss > self.tpdo_loss_ns:
                self.safety.fault(f"drive {n}: {what} for {loss / 1e6:.1f} ms ({d.gap_cycles} cycles "
                                  f"predicted; limit {self.tpdo_loss_ns / 1e6:g} ms)", cycle)
            elif self.missing_tpdo_limit and cause != LATE and d.gap_cycles >= self.missing_tpdo_limit:
                self.safety.fault(f"drive {n}: {what} for {d.gap_cycles} consecutive cycles", cycle)
        if self.pending_fault:
            self.safety.fault(self.pending_fault, cycle)
            self.pending_fault = None
        for n, d in self.drives.items():
            if self.heartbeat_lost(d, now_ns, bench_ns) and self.safety.mode in (Mode.READY, Mode.RUNNING):
                self.safety.fault(f"drive {n} heartbeat lost ({(now_ns - d.last_heartbeat_ns) / 1e6:.0f} ms)", cycle)

    def heartbeat_lost(self, d: DriveHealth, now_ns: int, bench_ns: int | None) -> bool:
        """Whether ``d``'s last heartbeat is older than the timeout on the monotonic clock and, in
        lockstep (``bench_ns`` given), in bench time as well (``bus.cia301.heartbeat_expired``)."""
        return bool(d.last_heartbeat_ns) and heartbeat_expired(now_ns, d.last_heartbeat_ns, self.heartbeat_timeout_ns,
                                                               bench_ns, d.last_heartbeat_bench_ns)

    def close_all(self) -> None:
        """The run ends (or faulted): report the gaps still open."""
        for d in self.drives.values():
            self._gap_closed(d.close_gap(ended=False))

    def walk_to_enabled(self, fresh: dict[int, Sample]) -> bool:
        """READY: every drive one step on towards OPERATION ENABLED; True when all are there."""
        enabled = True
        for n in self.nodes:
            enabled &= self.drives[n].enable_step(fresh.get(n))
        return enabled

    def zero_torque(self, controlword: int | None = None) -> None:
        for d in self.drives.values():
            d.torque_permille = 0
            if controlword is not None:
                d.controlword = controlword

    def gaps(self) -> list[Gap]:
        return sorted((g for d in self.drives.values() for g in d.gaps), key=lambda g: g.t_ns)
