"""Timing, jitter, latency, quantisation and bus-load analysis of a run or of a CAN log.

``wire_timing`` derives what the wire alone tells from (time, id, dlc) triples — SYNC period and
jitter, per-node TPDO response times, RPDO timing relative to the next SYNC, bus load, unknown
ids, error frames — and so works on any CiA 402 bus's candump/ASC/BLF log as well as on a run's
``/can/frames``. ``RunTiming`` adds what only the firmware's cycle records know. Both stream:
records are added in blocks, percentiles come from fixed-resolution histograms
(:mod:`tools.analysis.histogram`: within 0.125 µs of the exact order statistic below 65 ms).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from tools.analysis.formats.frames import ERR, EXT, RTR, FrameBatch
from tools.analysis.histogram import ERROR_US, StreamHistogram
from tools.analysis.late import LateStreaks
from tools.analysis.wire import WireAccumulator, WireAnalysis


class WireFrame(NamedTuple):
    t_ns: int
    can_id: int
    dlc: int
    is_error: bool = False
    is_extended: bool = False


def stats(values: Iterable[float]) -> dict | None:
    v = sorted(x for x in values if x is not None and math.isfinite(x))
    if not v:
        return None
    n = len(v)
    return {"n": n, "mean": sum(v) / n, "p50": v[n // 2], "p99": v[min(n - 1, int(n * 0.99))],
            "p999": v[min(n - 1, int(n * 0.999))], "min": v[0], "max": v[-1]}


def histogram(values: list[float], bins: int = 50) -> dict:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"edges": [], "counts": []}
    lo, hi = min(v), max(v)
    width = (hi - lo) / bins or 1.0
    counts = [0] * bins
    for x in v:
        counts[min(bins - 1, int((x - lo) / width))] += 1
    return {"edges": [lo + i * width for i in range(bins + 1)], "counts": counts}


def _batch(frames: list[WireFrame]) -> FrameBatch:
    frames = sorted(frames, key=lambda f: f.t_ns)
    n = len(frames)
    kind = np.array([EXT * f.is_extended | ERR * f.is_error for f in frames], np.uint8)
    return FrameBatch(np.array([f.t_ns for f in frames], np.int64), np.array([f.can_id for f in frames], np.uint32),
                      np.array([f.dlc for f in frames], np.int16), kind, np.zeros(n, np.int16))


def wire_timing(frames: list[WireFrame], bitrate: float = 1e6, window_s: float = 0.1,
                sync_period_s: float | None = None) -> dict:
    """Everything the frame time stamps say (µs figures, load as a fraction of ``bitrate``), via
    the streaming :class:`tools.analysis.wire.WireAccumulator` (``window_s`` is kept for callers;
    the load maximum is over 0.1 s windows).

    ``sync_period_s``: for a lockstep run, whose wall-clock pace is not the bus's, the load is
    taken per SYNC period of that nominal length instead of per wall-clock window.
    """
    wa = WireAnalysis(sync_period_s=sync_period_s)
    if frames:
        wa.add(_batch(frames))
    accs = wa.finish()
    if not accs:
        return WireAccumulator(0).report(bitrate)
    return accs[0].report(bitrate)


def frames_from_topic(records: list[dict], source: str | None = "plant") -> list[WireFrame]:
    """WireFrames from ``/can/frames`` records; by default the plant's view (every frame on its
    bus passes it), each frame once."""
    out = []
    for r in records:
        if source is not None and r.get("source") != source:
            continue
        st = r["header"]["stamp"]
        out.append(WireFrame(st["sec"] * 1_000_000_000 + st["nsec"], r["id"], r["dlc"], r.get("is_error", False),
                             r.get("is_extended", False)))
    return out


class _Grow:
    """A growing numpy column (amortised doubling), for the few per-cycle values kept whole."""

    def __init__(self, dtype) -> None:
        self.a = np.zeros(1024, dtype)
        self.n = 0

    def extend(self, values) -> None:
        v = np.asarray(values, self.a.dtype)
        while self.n + len(v) > len(self.a):
            self.a = np.concatenate((self.a, np.zeros(len(self.a), self.a.dtype)))
        self.a[self.n:self.n + len(v)] = v
        self.n += len(v)

    def view(self) -> np.ndarray:
        return self.a[:self.n]


RUN_TOPICS = ("/can/frames", "/firmware/cycle", "/plant/truth", "/controller/state", "/firmware/gap")
FRAME_BLOCK = 100_000
JOIN_KEEP = 20_000   # truth / controller samples waiting for their partner in the µs join


class RunTiming:
    """The ``timing`` object of a run, accumulated from its records in log order, in bounded
    memory: wire timing of the plant's ``/can/frames`` (one interface, named by the frames'
    ``frame_id``) plus the firmware's own cycle accounting, the plant's latencies, torque
    quantisation, velocity-estimate error and the firmware's predicted gaps. What is kept whole
    is 9 bytes per control cycle (sample age, |e|, a join flag) for the latency correlation.
    """

    def __init__(self, bitrate: float = 1e6, lockstep_period_s: float | None = None, window_s: float = 1.0,
                 t_from_s: float | None = None, t_to_s: float | None = None, origin_ns: int | None = None,
                 source: str | None = "plant") -> None:
        self.bitrate = bitrate
        self.source = source
        self.lockstep = lockstep_period_s is not None
        self.wire = WireAnalysis(window_s, t_from_s, t_to_s, lockstep_period_s, origin_ns)
        self.iface_names: list[str] = []
        self._frames: list[list] = [[], [], [], [], []]
        self.cycles = 0
        self.wake = StreamHistogram()
        self.compute = StreamHistogram()
        self.cycle_time = StreamHistogram()
        self.tpdo_to_rpdo = StreamHistogram()
        self.misses = 0
        self.miss_clusters = 0
        self._last_miss: int | None = None
        self._last_sync_sent: int | None = None
        self.missing_tpdo_cycles = 0
        self.actuation = StreamHistogram()
        self.latch_spread = StreamHistogram()
        self.states = 0
        self.q_sq, self.q_n, self.q_max = 0.0, 0, 0.0
        self._truth_by_t: dict[int, tuple[float, float]] = {}
        self._state_wait: dict[int, tuple[int, float, float]] = {}
        self.dv_sq, self.dw_sq, self.dvw_n = 0.0, 0.0, 0
        self._ages = _Grow(np.float32)
        self._enorm = _Grow(np.float32)
        self._matched = _Grow(np.bool_)
        self.gaps = 0
        self.gap_len = StreamHistogram()
        self.gap_cycles = 0
        self.gap_causes: dict[str, int] = {}
        self.gap_nodes: dict[str, int] = {}
        self.gap_windows: dict[int, list[int]] = {}
        self.late = LateStreaks()   # late streaks, attributed (real time)
        self.stall_budget_ns: float | None = None   # set: each late streak says whether the host stalled then
        self.tpdo_budget_ns: float | None = None    # set: late TPDOs the bus model alone would have had on time

    # --------------------------------------------------------------- records
    def add(self, topic: str, records: list[dict]) -> None:
        getattr(self, {"/can/frames": "add_frames", "/firmware/cycle": "add_cycles", "/plant/truth": "add_truth",
                       "/controller/state": "add_states", "/firmware/gap": "add_gaps"}[topic])(records)

    def add_frames(self, records: list[dict]) -> None:
        t, ids, dlc, kind, iface = self._frames
        src = self.source
        late_t, late_id, late_rx, late_k, late_h = [], [], [], [], []
        for r in records:
            if src is not None and r.get("source") != src:
                continue
            st = r["header"]["stamp"]
            t.append(st["sec"] * 1_000_000_000 + st["nsec"])
            if r.get("source", "plant") == "plant":
                late_t.append(t[-1])
                late_id.append(r["id"])
                late_rx.append(r.get("direction") == "rx")
                late_k.append(r.get("kernel_rx_ns"))
                late_h.append(r.get("held_ns"))
            ids.append(r["id"])
            dlc.append(r["dlc"])
            kind.append(EXT * bool(r.get("is_extended")) | ERR * bool(r.get("is_error"))
                        | RTR * bool(r.get("is_rtr")))
            name = r["header"].get("frame_id") or "can0"
            if name not in self.iface_names:
                self.iface_names.append(name)
            iface.append(self.iface_names.index(name) if len(self.iface_names) > 1 else 0)
        if late_t:
            self.late.add_plant_frames(late_t, late_id, late_rx, late_k, late_h)
        if t and self.wire.origin is None:
            self.wire.origin = t[0]   # windows and --from/--to count from the first frame
        if len(t) >= FRAME_BLOCK:
            self._flush_frames()

    def add_frame_table(self, tb) -> None:
        """``/can/frames`` records as a pyarrow table (:data:`tools.analysis.run.FRAME_SCHEMA`): the
        same as :meth:`add_frames`, column by column."""
        import pyarrow.compute as pc

        if self.source is not None:
            tb = tb.filter(pc.fill_null(pc.equal(tb["source"], self.source), False))
        if not tb.num_rows:
            return
        self._flush_frames()
        hdr = tb["header"].combine_chunks()
        stamp = hdr.field("stamp")

        def col(arr, fill):
            return pc.fill_null(arr, fill).to_numpy(zero_copy_only=False)

        t = col(stamp.field("sec"), 0).astype(np.int64) * 1_000_000_000 + col(stamp.field("nsec"), 0).astype(np.int64)
        flags = [col(tb[name].combine_chunks(), False) for name in ("is_extended", "is_error", "is_rtr")]
        kind = (EXT * flags[0] | ERR * flags[1] | RTR * flags[2]).astype(np.uint8)
        names = pc.dictionary_encode(pc.fill_null(pc.if_else(pc.equal(hdr.field("frame_id"), ""), None,
                                                             hdr.field("frame_id")), "can0"))
        for name in names.dictionary.to_pylist():
            if name not in self.iface_names:
                self.iface_names.append(name)
        local = np.asarray([self.iface_names.index(n) for n in names.dictionary.to_pylist()], np.int16)
        iface = local[names.indices.to_numpy(zero_copy_only=False)]
        if self.wire.origin is None:
            self.wire.origin = int(t[0])   # windows and --from/--to count from the first frame
        ids = col(tb["id"].combine_chunks(), 0).astype(np.uint32)
        self.wire.add(FrameBatch(t, ids, col(tb["dlc"].combine_chunks(), 0).astype(np.int16), kind, iface))
        names = tb.column_names
        if self.source in (None, "plant") and "direction" in names and "kernel_rx_ns" in names:
            rx = col(pc.equal(tb["direction"], "rx").combine_chunks(), False)
            sel = (ids == 0x080) & rx | (ids > 0x180) & (ids < 0x200) & ~rx   # SYNC in, TPDO1 out
            if self.source is None:
                sel &= col(pc.equal(tb["source"], "plant").combine_chunks(), False)
            if sel.any():
                krx = col(tb["kernel_rx_ns"].combine_chunks(), -1).astype(np.int64)
                held = (col(tb["held_ns"].combine_chunks(), -1).astype(np.int64)[sel].tolist()
                        if "held_ns" in names else None)
                self.late.add_plant_frames(t[sel].tolist(), ids[sel].tolist(), rx[sel].tolist(), krx[sel].tolist(),
                                           held)

    def _flush_frames(self) -> None:
        t, ids, dlc, kind, iface = self._frames
        if t:
            self.wire.add(FrameBatch(np.array(t, np.int64), np.array(ids, np.uint32), np.array(dlc, np.int16),
                                     np.array(kind, np.uint8), np.array(iface, np.int16)))
        self._frames = [[], [], [], [], []]

    def _inside(self, t_ns: int | None) -> bool:
        if t_ns is None or (self.wire.t_from_s is None and self.wire.t_to_s is None):
            return True
        if self.wire.origin is None:
            self.wire.origin = t_ns
        return bool(self.wire.keep(np.array([t_ns], np.int64))[0])

    def add_cycles(self, cycles: list[dict]) -> None:
        cycles = [c for c in cycles if self._inside(c.get("sync_sent_ns"))]
        if not cycles:
            return
        self.cycles += len(cycles)
        self.wake.add(np.array([c["wake_latency_ns"] for c in cycles], np.int64))
        self.compute.add(np.array([c["compute_ns"] for c in cycles], np.int64))
        sent = np.array([c["sync_sent_ns"] for c in cycles], np.int64)
        if self._last_sync_sent is not None:
            sent_all = np.concatenate(([self._last_sync_sent], sent))
        else:
            sent_all = sent
        self.cycle_time.add(np.diff(sent_all))
        self._last_sync_sent = int(sent[-1])
        resp = [c["rpdo_sent_ns"] - max(t for t in c["tpdo_rx_ns"] if t is not None)
                for c in cycles if c["tpdo_rx_ns"] and all(c["tpdo_rx_ns"])]
        self.tpdo_to_rpdo.add(np.array(resp, np.int64))
        for c in cycles:
            if c["miss"]:
                self.misses += 1
                if self._last_miss is None or c["cycle"] - self._last_miss > 1:
                    self.miss_clusters += 1
                self._last_miss = c["cycle"]
            if c["missing_tpdo"]:
                self.missing_tpdo_cycles += 1
        self._ages.extend([np.nan if c.get("sample_age_us") is None else c["sample_age_us"]
                           for c in cycles if c.get("miss") is not None])
        if not self.lockstep:
            self.late.add_cycles(cycles)

    def add_truth(self, truth: list[dict]) -> None:
        truth = [r for r in truth if self._inside(r.get("sample_time_ns"))]
        if not self.lockstep:
            self.late.add_truth(truth)
        lat = [r["actuation_latency_us"] for r in truth if r.get("actuation_latency_us") is not None]
        self.actuation.add(np.rint(np.array(lat, float) * 1000).astype(np.int64))
        self.latch_spread.add(np.array([r["sample_time_ns"] - r["sync_arrival_ns"] for r in truth
                                        if r.get("sync_arrival_ns")], np.int64))
        by_t, wait = self._truth_by_t, self._state_wait
        for r in truth:
            key = round(r["t"] * 1e6)
            w = wait.pop(key, None)
            if w is not None:
                self._join(w, r["v"], r["omega"])
            by_t[key] = (r["v"], r["omega"])
        while len(by_t) > JOIN_KEEP:
            del by_t[next(iter(by_t))]

    def _join(self, w: tuple[int, float, float], v: float, omega: float) -> None:
        idx, sv, sw = w
        self.dv_sq += (sv - v) ** 2
        self.dw_sq += (sw - omega) ** 2
        self.dvw_n += 1
        self._matched.a[idx] = True

    def add_states(self, states: list[dict]) -> None:
        if not states:
            return
        self.states += len(states)
        try:   # one array per field: the usual, well-formed records
            q = np.abs(np.array([s["tau"] for s in states], float) - np.array([s["tau_q"] for s in states], float))
            e = np.array([s["e"] for s in states], float)
            if q.ndim != 2 or e.ndim != 2:
                raise ValueError("ragged")
            self.q_sq += float(np.sum(q * q))
            self.q_n += q.size
            self.q_max = max(self.q_max, float(q.max()) if q.size else 0.0)
            norms = np.sqrt(np.sum(e * e, axis=1))
        except ValueError:
            for s in states:
                for a, b in zip(s["tau"], s["tau_q"]):
                    qq = abs(a - b)
                    self.q_sq += qq * qq
                    self.q_n += 1
                    self.q_max = max(self.q_max, qq)
            norms = [math.sqrt(sum(x * x for x in s["e"])) for s in states]
        base = self._enorm.n
        self._enorm.extend(norms)
        self._matched.extend(np.zeros(len(states), bool))
        by_t, wait = self._truth_by_t, self._state_wait
        for i, s in enumerate(states):
            key = round(s["t"] * 1e6)
            w = (base + i, s["velocity"][0], s["velocity"][1])
            tr = by_t.get(key)
            if tr is not None:
                self._join(w, *tr)
            else:
                wait[key] = w
        while len(wait) > JOIN_KEEP:
            del wait[next(iter(wait))]

    def add_gaps(self, gaps: list[dict]) -> None:
        """``/firmware/gap``: communication gaps the firmware predicted through."""
        gaps = [g for g in gaps if self._inside(g.get("t_ns"))]
        if not gaps:
            return
        self.gaps += len(gaps)
        self.gap_len.add(np.rint(np.array([g["length_us"] for g in gaps], float) * 1000).astype(np.int64))
        for g in gaps:
            self.gap_cycles += int(g.get("cycles_predicted") or 0)
            cause = str(g.get("cause"))
            self.gap_causes[cause] = self.gap_causes.get(cause, 0) + 1
            node = str(g.get("node"))
            self.gap_nodes[node] = self.gap_nodes.get(node, 0) + 1
            if self.wire.origin is not None:
                w = (g["t_ns"] - self.wire.window_origin()) // self.wire.window_ns
                slot = self.gap_windows.setdefault(int(w), [0, 0])
                slot[0] += 1
                slot[1] += int(g.get("cycles_predicted") or 0)

    # --------------------------------------------------------------- result
    def finish(self) -> None:
        self._flush_frames()
        self.wire.finish()
        self.late.finish()

    def interfaces(self) -> dict[str, WireAccumulator]:
        names = self.iface_names or ["can0"]
        return {names[i] if i < len(names) else str(i): acc for i, acc in sorted(self.wire.accs.items())}

    def stalls(self, budget_ns: float) -> dict:
        """The host's stalls past ``budget_ns``, as the two processes felt them: the firmware's wake-ups
        later than it after their deadline, and the plant's latches later than it after a SYNC's
        arrival (``wmr-hil doctor`` measures the first with cyclictest the same way)."""
        return {"budget_us": budget_ns / 1e3, "firmware_wake": self.wake.count_above(budget_ns),
                "firmware_wake_max_us": self.wake.max_ns / 1e3 if self.wake.n else None,
                "plant_latch": self.latch_spread.count_above(budget_ns),
                "plant_latch_max_us": self.latch_spread.max_ns / 1e3 if self.latch_spread.n else None}

    def report(self) -> dict:
        """The ``timing`` object (call :meth:`finish` first); wire figures at top level."""
        accs = self.interfaces()
        out = next(iter(accs.values())).report(self.bitrate) if accs else WireAccumulator(0).report(self.bitrate)
        if self.cycles:
            out.update({
                "cycles": self.cycles,
                "wake_latency_us": self.wake.stats(),
                # lockstep: the firmware never sleeps to a deadline, its "wake latency" is 0 by construction
                "wake_latency_applies": not self.lockstep,
                "wake_latency_histogram_us": self.wake.histogram(),
                "compute_us": self.compute.stats(),
                "deadline_misses": self.misses,
                "deadline_miss_ratio": self.misses / self.cycles,
                "deadline_miss_clusters": self.miss_clusters,
                "cycle_time_us": self.cycle_time.stats(),
                "tpdo_to_rpdo_us": self.tpdo_to_rpdo.stats(),
                "missing_tpdo_cycles": self.missing_tpdo_cycles,
            })
            if not self.lockstep:
                out["late_streaks"] = self.late.report(self.stall_budget_ns, self.tpdo_budget_ns)
        if self.actuation.n:
            out["sample_to_actuation_us"] = self.actuation.stats()
        if self.latch_spread.n:
            out["latch_after_sync_arrival_us"] = self.latch_spread.stats()
        if self.states:
            out["torque_quantisation_nm"] = {"rms": math.sqrt(self.q_sq / self.q_n) if self.q_n else None,
                                             "max": self.q_max}
            out["velocity_estimate_error"] = {
                "v_rms_m_s": math.sqrt(self.dv_sq / self.dvw_n) if self.dvw_n else None,
                "omega_rms_rad_s": math.sqrt(self.dw_sq / self.dvw_n) if self.dvw_n else None,
                "samples": self.dvw_n}
            ages, enorm, matched = self._ages.view(), self._enorm.view(), self._matched.view()
            if len(ages) >= len(enorm):
                running = ages[len(ages) - len(enorm):]
                sel = matched & ~np.isnan(running)
                if sel.any():
                    out["tracking_error_vs_latency"] = {
                        "pearson_r": _pearson(enorm[sel].astype(float).tolist(), running[sel].astype(float).tolist()),
                        "samples": int(sel.sum())}
        if self.gaps:
            out["gaps"] = self.gap_report()
        out["percentile_error"] = ERROR_US
        return out

    def gap_report(self) -> dict:
        st = self.gap_len.stats()
        return {"count": self.gaps, "length_p50_us": st["p50"], "length_max_us": st["max"],
                "cycles_predicted": self.gap_cycles, "by_cause": dict(self.gap_causes),
                "by_node": dict(self.gap_nodes)}

    def timeline_rows(self) -> list[dict]:
        accs = self.interfaces()
        if not accs:
            return []
        rows = next(iter(accs.values())).timeline_rows(self.bitrate)
        if self.gap_windows or self.gaps:
            w_s = self.wire.window_ns * 1e-9
            for r in rows:
                slot = self.gap_windows.get(round(r["t_s"] / w_s), [0, 0])
                r["gaps"], r["gap_cycles_predicted"] = slot
        return rows


def run_timing(topics: dict[str, list[dict]], bitrate: float = 1e6, lockstep_period_s: float | None = None,
               tpdo_budget_ns: float | None = None) -> dict:
    """The ``timing`` object of a run from its records by topic (what ``read_topics`` returns);
    the same code path as the streamed read of a run file (``tools.analysis.run.post_run``).
    ``tpdo_budget_ns``: as ``post_run``'s (the late TPDOs the modelled bus had on time)."""
    rt = RunTiming(bitrate, lockstep_period_s)
    rt.tpdo_budget_ns = tpdo_budget_ns
    for topic in RUN_TOPICS:
        recs = topics.get(topic, [])
        for i in range(0, len(recs), FRAME_BLOCK):
            rt.add(topic, recs[i:i + FRAME_BLOCK])
    rt.finish()
    return rt.report()


def _rms(values: list[float]) -> float | None:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None


def _pearson(a: list[float], b: list[float]) -> float | None:
    n = len(a)
    if n < 3:
        return None
    ma, mb = sum(a) / n, sum(b) / n
    cov = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    va, vb = sum((x - ma) ** 2 for x in a), sum((y - mb) ** 2 for y in b)
    return cov / math.sqrt(va * vb) if va > 0 and vb > 0 else None
