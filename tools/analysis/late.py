"""Late streaks of a real-time run, each attributed to where the time went.

A *late streak* is a run of consecutive cycles in which one drive gave late answers only (answers
to earlier SYNCs, as the firmware judged them: a drive in a cycle record's ``late_tpdo`` and in its
``missing_tpdo``); a cycle with a fresh sample of the drive, or with nothing of it at all, ends it.
Each late TPDO of a streak is followed on its way back to the SYNC it answered, in legs that add up
to what the firmware saw (its SYNC sent → that TPDO read, ``response``):

* ``sync_transport`` — the firmware sent the SYNC → it was in the plant's socket (kernel stamp);
* ``injected_delay`` — the SYNC held by the plant's wire (an injected latency, jitter or wire time:
  the plant's frame record's ``held_ns``), between its socket and its handling;
* ``plant_wake_up`` — in the plant's socket → the plant handled it (and latched the sample), less
  the injected delay;
* ``plant_compute`` — the plant handled it → it sent the drive's TPDO;
* ``transport`` — the TPDO sent → in the firmware's socket (kernel stamp);
* ``firmware_read`` — in the firmware's socket → the firmware read it.

What joins them: the TPDO's sample stamp (0x2001) is the plant's SYNC handling time in µs mod 2¹⁶
(``plant_emulator/process.py``), which is also its ``/can/frames`` record time of the SYNC and its
truth's ``sample_time_ns``; the plant's frames give the SYNC's kernel time (``kernel_rx_ns``) and
the TPDO's send time; the truth gives the SYNC counter (cycle k's SYNC carries k mod 240 + 1) and
the kernel time for logs from before ``kernel_rx_ns``; the cycle record gives the late TPDO's read
and kernel times. A leg whose ends are not both in the log is left out (never null).

Streamed like :class:`tools.analysis.timing.RunTiming`: the plant's events are kept about a second
behind the oldest late TPDO not yet attributed and the newest cycle record, streaks are summarised
once their TPDOs are attributed; memory does not grow with the run.
"""

from __future__ import annotations

import re
from bisect import bisect_left, bisect_right, insort
from collections import deque
from itertools import repeat

import numpy as np

from tools.analysis.histogram import StreamHistogram

LEGS = ("sync_transport", "injected_delay", "plant_wake_up", "plant_compute", "transport", "firmware_read")
LEG_NAMES = {"sync_transport": "SYNC transport", "injected_delay": "injected delay", "plant_wake_up": "plant wake-up",
             "plant_compute": "plant compute",
             "transport": "transport", "firmware_read": "firmware read"}
# the legs that are the host's scheduling and its kernel, not the plant's work or an injected delay
# (which falls in the plant's compute leg): a fault's late streak dominated by one of them is the host's
HOST_LEGS = ("sync_transport", "plant_wake_up", "transport", "firmware_read")
SYNC_ID = 0x080
TPDO1_BASE = 0x180          # TPDO1 of node n: 0x180 + n (the predefined connection set)
STREAKS_LISTED = 20         # the first streaks listed in full (all are counted)
LAST_KEPT = 4               # per drive, its last streaks kept too
LONGEST_KEPT = 4            # per drive, its longest streaks kept too: a fault's (the first to outlast the
                            # loss window while running) is among them, however many short ones follow
KEEP_NS = 1_000_000_000     # plant events kept behind what may still need them
STAMP_WRAP_NS = 65_536_000  # the 16-bit µs sample stamp wraps
SYNC_MATCH_SLACK_NS = 200_000  # a plant kernel stamp may read a little before the firmware's send (two clocks' offsets)
PRUNE_AT = 20_000
LATCH_SLACK_NS = 200_000   # the latch (stamp, truth's sample time) may come this long after the SYNC's frame record
ABSENT_AFTER_NS = 10_000_000_000   # a plant topic not seen 10 s into the other's: not in the log


def _int(v) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) else None


def _median_max(values: list[int]) -> dict:
    v = sorted(values)
    return {"p50": v[len(v) // 2] / 1e3, "max": v[-1] / 1e3, "n": len(v)}


class _Streak:
    __slots__ = ("busy_max", "cycle", "cycles", "ended", "entries", "last_cycle", "last_t", "next_t", "node", "t_ns",
                 "wake_max")

    def __init__(self, node: int, cycle: int, t_ns: int) -> None:
        self.node, self.cycle, self.t_ns = node, cycle, t_ns
        self.cycles, self.last_cycle, self.last_t = 0, cycle, t_ns
        self.next_t: int | None = None   # the SYNC of the cycle that ended it
        self.ended = True
        self.entries: list[dict] = []
        self.wake_max: int | None = None
        self.busy_max: int | None = None   # the firmware's SYNC sent → RPDOs sent (held past its budget: stalled)


class LateStreaks:
    """Fed the plant's SYNC/TPDO frames, its truth and the firmware's cycle records in log order."""

    def __init__(self) -> None:
        self._sync: dict[int, list] = {}      # plant SYNC handling time → [kernel arrival | None, counter | None]
        self._held: dict[int, int] = {}       # plant SYNC handling time → how long its wire held it [ns]
        self._sync_keys: list[int] = []
        self._tx: dict[int, list[int]] = {}   # node → the plant's TPDO1 send times
        self._tx_held: dict[int, dict[int, int]] = {}   # node → TPDO1 send time → how long the wire held it [ns]
        self._fw_t: list[int] = []            # firmware SYNC send times, with their cycles
        self._fw_cycle: list[int] = []
        self._fw_wait_end: list[int | None] = []   # when the cycle stopped waiting for TPDOs (RPDO sent − compute)
        self._fw_missing: list[frozenset[int]] = []  # the drives without a fresh sample in the cycle
        self._open: dict[int, _Streak] = {}
        self._closing: list[_Streak] = []
        self._pending: deque[dict] = deque()  # late TPDOs not yet attributed, in order
        self._frames_t: int | None = None     # the newest plant frame / truth record seen
        self._truth_t: int | None = None
        self._cycle_t: int | None = None
        self._prev_cycle: int | None = None
        self._prev_host: tuple[int | None, int | None] = (None, None)   # the cycle before: wake latency, SYNC → RPDO
        self._period_ns: float | None = None
        self.origin_ns: int | None = None     # the first cycle's SYNC
        self.count = 0
        self.late_cycles: dict[int, int] = {}
        self.by_dominant: dict[str, int] = {}
        self.first: list[dict] = []
        self.longest: dict | None = None
        self.last: dict[int, deque] = {}
        self.longest_by_drive: dict[int, list[dict]] = {}
        # every late TPDO, in a streak or not (a late answer beside a fresh one, say): its legs
        self.tpdos = 0
        self.tpdo_legs = {leg: StreamHistogram() for leg in LEGS}
        self.tpdo_dominant: dict[str, int] = {}
        # every late TPDO that missed its cycle (its drive had no fresh sample of that SYNC and it was
        # read after the cycle's wait) whose SYNC and send the log follows: its modelled time (the
        # SYNC's and the TPDO's injected holds, the modelled bus's own) — its response on an ideal host
        self.tpdo_modelled = StreamHistogram()

    # --------------------------------------------------------------- the plant's side
    def add_plant_frames(self, t, can_id, rx, kernel, held=None) -> None:
        """Plant ``/can/frames`` columns (sequences): time, id, received (bool), kernel stamp, time
        the wire held it (None or a negative number for none; ``held`` None: no such column)."""
        tx, held_of = self._tx, self._held
        for ti, ci, ri, ki, hi in zip(t, can_id, rx, kernel, held if held is not None else repeat(None)):
            ti, ci = int(ti), int(ci)
            if ci == SYNC_ID and ri:
                entry = self._sync_entry(ti)
                if ki is not None and ki >= 0:
                    entry[0] = int(ki)
                if hi is not None and hi >= 0:
                    held_of[ti] = int(hi)
            elif TPDO1_BASE < ci < TPDO1_BASE + 0x80 and not ri:
                times = tx.setdefault(ci - TPDO1_BASE, [])
                if not times or ti >= times[-1]:
                    times.append(ti)
                else:
                    insort(times, ti)
                if hi is not None and hi >= 0:
                    self._tx_held.setdefault(ci - TPDO1_BASE, {})[ti] = int(hi)
            if self._frames_t is None or ti > self._frames_t:
                self._frames_t = ti
        self._progress()

    def _sync_entry(self, h: int) -> list:
        """The entry of the SYNC the plant handled at ``h`` [ns], made (and its key kept in order) if new."""
        entry = self._sync.get(h)
        if entry is None:
            entry = self._sync[h] = [None, None]
            keys = self._sync_keys
            if not keys or h > keys[-1]:
                keys.append(h)
            else:
                insort(keys, h)
        return entry

    def add_truth(self, truth: list[dict]) -> None:
        """``/plant/truth``: its ``sample_time_ns`` is the SYNC's handling time (the plant latches at
        it), ``sync_arrival_ns`` its kernel time (equal to it where the transport has no stamp:
        unknown), ``sync_counter`` the SYNC's counter."""
        sync, keys = self._sync, self._sync_keys
        for r in truth:
            h = _int(r.get("sample_time_ns"))
            if h is None:
                continue
            entry = sync.get(h)
            if entry is None:   # the SYNC's frame record, if the latch came a little after it
                i = bisect_right(keys, h) - 1
                if i >= 0 and h - keys[i] <= LATCH_SLACK_NS:
                    h = keys[i]
                    entry = sync[h]
            if entry is None:
                entry = self._sync_entry(h)
            arrival = _int(r.get("sync_arrival_ns"))
            if entry[0] is None and arrival is not None and arrival != h:
                entry[0] = arrival
            counter = _int(r.get("sync_counter"))
            if counter is not None:
                entry[1] = counter
            if self._truth_t is None or h > self._truth_t:
                self._truth_t = h
        self._progress()

    # --------------------------------------------------------------- the firmware's side
    def add_cycles(self, cycles: list[dict]) -> None:
        """``/firmware/cycle`` records in cycle order."""
        for c in cycles:
            k, s = _int(c.get("cycle")), _int(c.get("sync_sent_ns"))
            if k is None or s is None:
                continue
            if self.origin_ns is None:
                self.origin_ns = s
            if self._prev_cycle is not None and k != self._prev_cycle + 1:
                for n in list(self._open):   # cycles not in the log (or outside the window): no streak across
                    self._close(n, None)
            elif self._fw_t and s > self._fw_t[-1]:
                d = s - self._fw_t[-1]
                self._period_ns = d if self._period_ns is None else 0.99 * self._period_ns + 0.01 * d
            self._prev_cycle, self._cycle_t = k, s
            self._fw_t.append(s)
            self._fw_cycle.append(k)
            compute = _int(c.get("compute_ns"))
            rpdo = _int(c.get("rpdo_sent_ns"))
            self._fw_wait_end.append(rpdo - compute if rpdo is not None and compute is not None else None)
            self._fw_missing.append(frozenset(n for n in (c.get("missing_tpdo") or ()) if isinstance(n, int)))
            late = [e for e in (c.get("late_tpdo") or ()) if isinstance(e, dict)
                    and _int(e.get("node")) is not None and _int(e.get("rx_ns")) is not None]
            missing = set(c.get("missing_tpdo") or ())
            only = {e["node"] for e in late} & missing
            wake, rpdo = _int(c.get("wake_latency_ns")), _int(c.get("rpdo_sent_ns"))
            host = (wake, rpdo - s if rpdo is not None else None)
            for n in [n for n in self._open if n not in only]:
                self._close(n, s)
            entries = {}
            for e in late:
                entry = {"node": e["node"], "rx": e["rx_ns"], "krx": _int(e.get("kernel_rx_ns")),
                         "stamp": _int(e.get("stamp_us")), "legs": None, "response": None}
                entries.setdefault(e["node"], []).append(entry)
                self._pending.append(entry)
            for n in sorted(only):
                st = self._open.get(n)
                if st is None:   # the host then: from the cycle before (whose SYNC the first late answer answers)
                    st = self._open[n] = _Streak(n, k, s)
                    st.wake_max, st.busy_max = self._prev_host
                st.cycles += 1
                st.last_cycle, st.last_t = k, s
                if host[0] is not None:
                    st.wake_max = host[0] if st.wake_max is None else max(st.wake_max, host[0])
                if host[1] is not None:
                    st.busy_max = host[1] if st.busy_max is None else max(st.busy_max, host[1])
                self.late_cycles[n] = self.late_cycles.get(n, 0) + 1
                st.entries.extend(entries[n])
            self._prev_host = host
        self._progress()

    def _close(self, node: int, next_t: int | None, ended: bool = True) -> None:
        st = self._open.pop(node)
        st.next_t, st.ended = next_t, ended
        self._closing.append(st)

    # --------------------------------------------------------------- attribution
    def _horizon(self) -> int | None:
        """Up to when the plant's side is in: its frames' and its truth's (each fed in log order, but
        one topic's block may come before the other's); a topic not seen by ABSENT_AFTER_NS after
        the other's is taken as absent from the log."""
        seen = [t for t in (self._frames_t, self._truth_t) if t is not None]
        if not seen:
            return None
        if len(seen) == 1:
            return seen[0] - ABSENT_AFTER_NS
        return min(seen)

    def _progress(self, final: bool = False) -> None:
        horizon = self._horizon()
        pending = self._pending
        while pending and (final or (horizon is not None and pending[0]["rx"] <= horizon)):
            self._attribute(pending.popleft())
        if self._closing:
            still = []
            for st in self._closing:
                if all(e["legs"] is not None for e in st.entries):
                    self._summarise(st)
                else:
                    still.append(st)
            self._closing = still
        if not final and len(self._sync_keys) + len(self._fw_t) > PRUNE_AT:
            self._prune()

    def _prune(self) -> None:
        if self._cycle_t is not None:   # later cycle records are newer: their late TPDOs answer SYNCs after it
            marks = [self._cycle_t]
        else:                           # no cycle record yet: whatever comes is of about the plant's time
            marks = [t - 9 * KEEP_NS for t in (self._frames_t, self._truth_t) if t is not None]
        if self._pending:
            marks.append(self._pending[0]["rx"])
        if not marks:
            return
        limit = min(marks) - KEEP_NS
        i = bisect_left(self._sync_keys, limit)
        for h in self._sync_keys[:i]:
            del self._sync[h]
            self._held.pop(h, None)
        del self._sync_keys[:i]
        for node, times in self._tx.items():
            i = bisect_left(times, limit)
            held = self._tx_held.get(node)
            if held:
                for t in times[:i]:
                    held.pop(t, None)
            del times[:i]
        j = bisect_left(self._fw_t, limit)
        del self._fw_t[:j]
        del self._fw_cycle[:j]
        del self._fw_wait_end[:j]
        del self._fw_missing[:j]

    def _sync_for(self, e: dict) -> int | None:
        """The plant's handling time of the SYNC the late TPDO ``e`` answered."""
        keys, rx = self._sync_keys, e["rx"]
        if e["stamp"] is not None:   # the latest SYNC handled at most LATCH_SLACK_NS before the stamp
            slack = LATCH_SLACK_NS // 1000
            i = bisect_right(keys, rx) - 1
            while i >= 0 and keys[i] >= rx - STAMP_WRAP_NS:
                if (e["stamp"] - keys[i] // 1000) & 0xFFFF <= slack:
                    return keys[i]
                i -= 1
            return None
        times = self._tx.get(e["node"], [])   # no stamp: the drive's last TPDO sent before it came in
        j = bisect_right(times, e["krx"] if e["krx"] is not None else rx) - 1
        if j < 0:
            return None
        i = bisect_right(keys, times[j]) - 1
        return keys[i] if i >= 0 else None

    def _fw_sync(self, ref: int, counter: int | None) -> int | None:
        """The index of the firmware's SYNC that the plant took in at ``ref`` (with ``counter``)."""
        ts, cs = self._fw_t, self._fw_cycle
        i = bisect_right(ts, ref + (SYNC_MATCH_SLACK_NS if counter is not None else 0)) - 1
        if counter is None:
            return i if i >= 0 else None
        for j in range(i, max(-1, i - 480), -1):
            if cs[j] % 240 + 1 == counter:
                return j
        return None

    def _attribute(self, e: dict) -> None:
        legs: dict[str, int] = {}
        rx, krx = e["rx"], e["krx"]
        sent = None
        h = self._sync_for(e)
        if h is not None:
            arrival, counter = self._sync[h]
            times = self._tx.get(e["node"], [])
            j = bisect_left(times, h)
            # on loopback the frame may be in the firmware's socket before the plant's send returned (its
            # logged send time): the transport leg then reads a few µs below zero
            tx = times[j] if j < len(times) and times[j] <= rx else None
            j = self._fw_sync(arrival if arrival is not None else h, counter)
            missed = False
            if j is not None:
                sent, e["sync_cycle"] = self._fw_t[j], self._fw_cycle[j]
                wait_end = self._fw_wait_end[j]
                if krx is not None and wait_end is not None:
                    e["in_wait"] = krx <= wait_end   # in the socket while its cycle still waited for it
                # it missed its cycle: its drive had no fresh sample of that SYNC and it was read after
                # the wait (not a second copy of a sample used, nor one read in time that the latch
                # gate judged late: neither is late on the wire)
                missed = e["node"] in self._fw_missing[j] and wait_end is not None and rx > wait_end
            if arrival is not None:
                held = self._held.get(h)
                if held is not None:
                    legs["injected_delay"] = held
                legs["plant_wake_up"] = h - arrival - (held or 0)
                if sent is not None:
                    legs["sync_transport"] = arrival - sent
            if tx is not None:
                legs["plant_compute"] = tx - h
                if krx is not None:
                    legs["transport"] = krx - tx
                if missed:   # what an ideal host adds nothing to: the holds the bus model made
                    e["modelled"] = self._held.get(h, 0) + self._tx_held.get(e["node"], {}).get(tx, 0)
        if krx is not None:
            legs["firmware_read"] = rx - krx
        e["legs"] = legs
        if sent is not None:
            e["response"] = rx - sent
        self.tpdos += 1
        for leg, v in legs.items():
            self.tpdo_legs[leg].add(np.array([v], np.int64))
        if "modelled" in e:
            self.tpdo_modelled.add(np.array([e["modelled"]], np.int64))
        cause = _cause(e)
        if cause is not None:
            e["cause"] = cause
            self.tpdo_dominant[LEG_NAMES[cause]] = self.tpdo_dominant.get(LEG_NAMES[cause], 0) + 1

    # --------------------------------------------------------------- summaries
    def _summarise(self, st: _Streak) -> None:
        self.count += 1
        per_leg: dict[str, list[int]] = {}
        for e in st.entries:
            for leg, v in e["legs"].items():
                per_leg.setdefault(leg, []).append(v)
        legs = {leg: _median_max(per_leg[leg]) for leg in LEGS if leg in per_leg}
        resp = [e["response"] for e in st.entries if e["response"] is not None]
        if st.next_t is not None:
            length_ns = st.next_t - st.t_ns
        else:
            length_ns = st.last_t - st.t_ns + (self._period_ns or 0)
        rec = {"drive": st.node, "cycle": st.cycle, "t_ns": st.t_ns,
               "t_s": (st.t_ns - self.origin_ns) / 1e9 if self.origin_ns is not None else 0.0,
               "cycles": st.cycles, "length_ms": length_ns / 1e6, "ended": st.ended, "late_tpdos": len(st.entries),
               "legs_us": legs}
        if resp:
            rec["response_us"] = _median_max(resp)
        if st.entries and "sync_cycle" in st.entries[0]:
            rec["answers_from_cycle"] = st.entries[0]["sync_cycle"]   # the SYNC its first late answer answered
        causes: dict[str, int] = {}
        for e in st.entries:
            if "cause" in e:
                causes[e["cause"]] = causes.get(e["cause"], 0) + 1
        if causes:   # the commonest cause among its late TPDOs, ties to the leg with the larger median
            dominant = max(causes, key=lambda leg: (causes[leg], legs[leg]["p50"]))
            rec["dominant"] = LEG_NAMES[dominant]
            self.by_dominant[rec["dominant"]] = self.by_dominant.get(rec["dominant"], 0) + 1
        if st.wake_max is not None:
            rec["firmware_wake_max_us"] = st.wake_max / 1e3
        if st.busy_max is not None:
            rec["firmware_sync_to_rpdo_max_us"] = st.busy_max / 1e3
        if len(self.first) < STREAKS_LISTED:
            self.first.append(rec)
        if self.longest is None or rec["cycles"] > self.longest["cycles"]:
            self.longest = rec
        self.last.setdefault(st.node, deque(maxlen=LAST_KEPT)).append(rec)
        longest = self.longest_by_drive.setdefault(st.node, [])
        longest.append(rec)
        longest.sort(key=lambda r: -r["cycles"])   # stable: of equal length, the earlier first
        del longest[LONGEST_KEPT:]

    def finish(self) -> None:
        """The end of the log: open streaks close (``ended`` False), every late TPDO is attributed."""
        for n in list(self._open):
            self._close(n, None, ended=False)
        self._progress(final=True)

    def streak_at(self, node: int, cycle: int) -> dict | None:
        """The streak of ``node`` that holds ``cycle`` (among those kept: the first and each drive's last)."""
        for rec in [*self.first, *self.last.get(node, ()), *self.longest_by_drive.get(node, ())]:
            if rec["drive"] == node and rec["cycle"] <= cycle < rec["cycle"] + rec["cycles"]:
                return rec
        return None

    def report(self, stall_budget_ns: float | None = None, tpdo_budget_ns: float | None = None) -> dict:
        """``count``, late-only cycles (total and by drive), streaks by dominant leg, the first
        :data:`STREAKS_LISTED` (``streaks``, sorted by start), each drive's last (``last_by_drive``)
        and the ``longest`` (absent without streaks), every late TPDO's legs (``late_tpdos``); with
        ``stall_budget_ns``, each streak says whether the host stalled past it then
        (the firmware's wake-up or the plant's, the summary's ``host`` figures); with ``tpdo_budget_ns``
        the late TPDOs say how many of them were late only by the host's share (``tpdo_report``)."""
        first = sorted(self.first, key=lambda r: r["t_ns"])
        last = {str(n): d[-1] for n, d in sorted(self.last.items())}
        longest = {str(n): sorted(recs, key=lambda r: r["t_ns"]) for n, recs in sorted(self.longest_by_drive.items())}
        if stall_budget_ns is not None:
            for rec in [*first, *last.values(), *([self.longest] if self.longest else []),
                        *(r for recs in longest.values() for r in recs)]:
                _host(rec, stall_budget_ns)
        return {"count": self.count, "late_cycles": sum(self.late_cycles.values()),
                "late_cycles_by_drive": {str(n): c for n, c in sorted(self.late_cycles.items())},
                "by_dominant_leg": dict(self.by_dominant), "listed": len(first), "streaks": first,
                "last_by_drive": last, "longest_by_drive": longest,
                **({"longest": self.longest} if self.longest else {}),
                "late_tpdos": self.tpdo_report(tpdo_budget_ns)}

    def tpdo_report(self, tpdo_budget_ns: float | None = None) -> dict:
        """Every late TPDO of the run (in a streak or not): how many, by its longest leg, the legs'
        figures, and the modelled times of those that missed their cycle (``modelled_us``: the
        injected holds of the SYNC and of the TPDO, the bus model's wire time — what the response
        would have been on an ideal host; a copy of a sample used, or a TPDO read in time that the
        latch gate judged late, did not miss its cycle).
        With ``tpdo_budget_ns`` (the firmware's wait for the TPDOs after its SYNC), ``host_late``:
        how many had a modelled time within it (to the histogram's bin, 0.25 µs) — on the modelled
        bus they were on time, so they were late by the host's share alone (its scheduling, its
        kernel, the plant's Python)."""
        legs = {}
        for leg in LEGS:
            st = self.tpdo_legs[leg].stats()
            if st is not None:
                legs[leg] = {k: st[k] for k in ("n", "p50", "p99", "max")}
        out = {"count": self.tpdos, "by_leg": dict(self.tpdo_dominant), "legs_us": legs}
        modelled = self.tpdo_modelled.stats()
        if modelled is not None:
            out["modelled_us"] = {k: modelled[k] for k in ("n", "p50", "max")}
            if tpdo_budget_ns is not None:
                out["budget_us"] = tpdo_budget_ns / 1e3
                out["host_late"] = modelled["n"] - self.tpdo_modelled.count_above(tpdo_budget_ns)
        elif tpdo_budget_ns is not None and self.tpdos == 0:
            out["host_late"] = 0
        return out


UPSTREAM = LEGS[:5]   # the legs before the firmware's socket


def _cause(e: dict) -> str | None:
    """Where a late TPDO's time went: the firmware's read if it was in the firmware's socket while its
    cycle still waited for it (the firmware looked too late); else, when it came in after that wait,
    the longest leg on its way there (the firmware read is then only the wait for its next look);
    the longest leg of all when the log cannot tell which."""
    legs = e["legs"]
    if not legs:
        return None
    if e.get("in_wait") is True:
        return "firmware_read"
    up = {leg: v for leg, v in legs.items() if leg in UPSTREAM}
    if e.get("in_wait") is False and up:
        return max(up, key=up.get)
    return max(legs, key=legs.get)


def _host(rec: dict, budget_ns: float) -> None:
    """The host's condition over a streak: stalled if the firmware woke up, or the plant took a SYNC
    in, later than the supervision's stall budget (``tools.bench.run.host_condition``'s figures)."""
    named = []
    wake = rec.get("firmware_wake_max_us")
    if wake is not None and wake * 1e3 > budget_ns:
        named.append(f"the firmware woke up {wake / 1e3:.1f} ms late")
    busy = rec.get("firmware_sync_to_rpdo_max_us")
    if busy is not None and busy * 1e3 > budget_ns:
        named.append(f"the firmware was held {busy / 1e3:.1f} ms in a cycle (SYNC → RPDO)")
    plant = rec["legs_us"].get("plant_wake_up")
    if plant is not None and plant["max"] * 1e3 > budget_ns:
        named.append(f"the plant took a SYNC in {plant['max'] / 1e3:.1f} ms after it arrived")
    rec["host_stalled"] = bool(named)
    if named:
        rec["host_stall"] = "; ".join(named)


def streak_line(rec: dict) -> str:
    """One streak in one line (the bench's text summary)."""
    legs = rec["legs_us"]
    parts = [f"{LEG_NAMES[leg]} {legs[leg]['p50']:.0f}/{legs[leg]['max']:.0f}" for leg in LEGS if leg in legs]
    resp = rec.get("response_us")
    head = (f"late streak: drive {rec['drive']} at {rec['t_s']:.3f} s, {rec['cycles']} cycle(s) "
            f"({rec['length_ms']:.1f} ms)" + ("" if rec.get("ended", True) else ", open at the end"))
    body = (f"{rec['dominant']}" if "dominant" in rec else "not attributable (legs not in the log)")
    detail = f"  legs p50/max µs: {', '.join(parts)}" if parts else ""
    if resp:
        detail += f"  (response {resp['p50']:.0f}/{resp['max']:.0f})"
    host = ""
    if "host_stalled" in rec:
        host = f"  host: {rec['host_stall']}" if rec["host_stalled"] else "  host: no stall"
    return f"{head}: {body}{detail}{host}"


_LATE_FAULT = re.compile(r"drive (\d+): no TPDO in time \(late ones only\)")


def fault_streak(report: dict, cause: str | None, fault_cycle: int | None) -> dict | None:
    """The late streak a firmware fault ``cause`` (its summary's ``cause``, ``fault_cycle``) came
    from: ``{"drive", "cycle", "leg", "streak"}`` (``leg`` the streak's dominant one, left out
    when it is not attributable); None for another cause or a streak not in ``report``."""
    m = _LATE_FAULT.search(cause or "")
    if not m or not isinstance(fault_cycle, int):
        return None
    node = int(m.group(1))
    for rec in [*report.get("streaks", ()), *report.get("last_by_drive", {}).values(),
                *(r for recs in report.get("longest_by_drive", {}).values() for r in recs)]:
        if rec["drive"] == node and rec["cycle"] <= fault_cycle < rec["cycle"] + rec["cycles"]:
            out = {"drive": node, "cycle": fault_cycle, "streak": rec}
            if "dominant" in rec:
                out["leg"] = rec["dominant"]
            return out
    return None


def host_made(fault: dict | None) -> bool:
    """Whether the late streak of a fault (:func:`fault_streak`) was dominated by a host leg."""
    return fault is not None and fault.get("leg") in {LEG_NAMES[leg] for leg in HOST_LEGS}
