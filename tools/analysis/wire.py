"""What the wire tells, accumulated block by block in fixed memory: one :class:`WireAccumulator`
per bus interface, fed :class:`tools.analysis.formats.frames.FrameBatch` blocks in log order.

Each block is handled with numpy as a whole: a frame's *interval* is the number of SYNCs up to
and including it, so "the TPDO of node n answering SYNC k" is the first frame with id 0x180+n in
interval k, and "the last RPDO before the next SYNC" the last 0x200+n of interval k; what is still
open at the end of a block (the current interval, pending RPDOs, the last time window) is carried
to the next. Percentiles come from :class:`tools.analysis.histogram.StreamHistogram` (error stated there);
the per-window timeline keeps only the values of the window still open.
"""

from __future__ import annotations

import numpy as np

from bus.bus_time import frame_bits
from tools.analysis.formats.frames import ERR, EXT, FD, RTR, FrameBatch
from tools.analysis.histogram import StreamHistogram

LATE_FRACTION = 0.6          # a TPDO later than this part of the SYNC period is late (firmware.tpdo_budget)
LOCKSTEP_LATE = "lockstep: not applicable"   # late_tpdos_basis of a lockstep run (late_tpdos is null)
LOAD_WINDOW_NS = 100_000_000  # the bus-load maximum is taken over 0.1 s windows (as before)
MAX_EVENTS = 1000             # EMCY / NMT / boot-up events listed in the report (all are counted)
_BITS = np.array([[frame_bits(n, ext) for n in range(9)] for ext in (False, True)], np.int64)
_KNOWN_BASE = np.zeros(16, bool)
_KNOWN_BASE[[0x080 >> 7, 0x180 >> 7, 0x200 >> 7, 0x580 >> 7, 0x600 >> 7, 0x700 >> 7]] = True


def known_ids(can_id: np.ndarray) -> np.ndarray:
    """CiA 301/402 ids of the emulated drives' communication profile (NMT, SYNC, EMCY, PDO1, SDO, heartbeat)."""
    return (can_id == 0) | (can_id == 0x080) | (_KNOWN_BASE[(can_id >> 7) & 0xF] & ((can_id & 0x7F) > 0)
                                                 & (can_id < 0x800))


SYNC_CLASS, TPDO_CLASS, RPDO_CLASS, KNOWN_BIT = 1, 2, 3, 4
_ID_CLASS = np.zeros(0x801, np.uint8)   # by standard id (0x800: an id beyond 11 bits): its role, | KNOWN_BIT
_ID_CLASS[0x080], _ID_CLASS[0x181:0x200], _ID_CLASS[0x201:0x280] = SYNC_CLASS, TPDO_CLASS, RPDO_CLASS
_ID_CLASS[:0x800][known_ids(np.arange(0x800))] |= KNOWN_BIT


def frame_bits_of(dlc: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """Wire bits of each frame (bus_time.frame_bits; CAN FD frames counted as 8-byte classic frames at
    the nominal rate — the data phase's bit rate is not in the log); error frames 0."""
    ext = (kind & EXT) != 0
    bits = _BITS[ext.astype(np.int64), np.minimum(np.where((kind & RTR) != 0, 0, dlc), 8)]
    return np.where((kind & ERR) != 0, 0, bits)


def window_starts(t_ns: np.ndarray, origin_ns: int, width_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(window number, first row) of every window of ``width_ns`` (counted from ``origin_ns``)
    that holds frames of the time-ordered ``t_ns``: the window edges are searched for in the
    times, not each time divided (a block spans few windows)."""
    w0, w1 = (int(t_ns[0]) - origin_ns) // width_ns, (int(t_ns[-1]) - origin_ns) // width_ns
    if w1 - w0 > len(t_ns):   # more windows than frames (a long silence): divide each time
        w = (t_ns - origin_ns) // width_ns
        starts = np.concatenate(([0], np.flatnonzero(np.diff(w)) + 1))
        return w[starts], starts
    edges = origin_ns + np.arange(w0 + 1, w1 + 1, dtype=np.int64) * width_ns
    starts = np.concatenate(([0], np.searchsorted(t_ns, edges, "left")))
    full = np.diff(np.append(starts, len(t_ns))) > 0
    return np.arange(w0, w1 + 1, dtype=np.int64)[full], starts[full]


class _Timeline:
    """Per-window rows; values of windows not yet closed are held until a later window appears."""

    COLS = ("period", "response", "missing", "bits", "frames", "errors", "emcy", "nmt")

    def __init__(self, origin_ns: int, window_ns: int) -> None:
        self.origin, self.window = origin_ns, window_ns
        self.pending: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {c: [] for c in self.COLS}
        self.rows: list[dict] = []
        self.last_p50_ns: float | None = None
        self.late_total = 0
        self.missing_total = 0

    def win(self, t_ns: np.ndarray) -> np.ndarray:
        return (np.asarray(t_ns, np.int64) - self.origin) // self.window

    def add(self, col: str, t_ns: np.ndarray, values: np.ndarray) -> None:
        if len(t_ns):
            self.pending[col].append((self.win(t_ns), np.asarray(values, np.int64)))

    def add_sums(self, col: str, t_ns: np.ndarray, values: np.ndarray | None = None) -> None:
        """Like ``add`` for a column that is only summed: one (window, sum) per window of the
        time-ordered ``t_ns`` instead of one per frame."""
        if not len(t_ns):
            return
        w, starts = window_starts(t_ns, self.origin, self.window)
        sums = np.diff(np.append(starts, len(t_ns))) if values is None else np.add.reduceat(
            np.asarray(values, np.int64), starts)
        self.pending[col].append((w, sums.astype(np.int64)))

    def close_before(self, window: int | None) -> None:
        """Finalise every window < ``window`` (all of them if None)."""
        joined = {}
        lo = None
        for c, parts in self.pending.items():
            if not parts:
                joined[c] = (np.zeros(0, np.int64), np.zeros(0, np.int64))
                continue
            w = np.concatenate([p[0] for p in parts])
            v = np.concatenate([p[1] for p in parts])
            joined[c] = (w, v)
            if len(w):
                m = int(w.min())
                lo = m if lo is None else min(lo, m)
        if lo is None:
            return
        hi = max(int(w.max()) for w, _ in joined.values() if len(w)) + 1 if window is None else window
        if hi <= lo:
            return
        done = {}
        for c, (w, v) in joined.items():
            sel = w < hi
            done[c] = (w[sel], v[sel])
            self.pending[c] = [(w[~sel], v[~sel])] if (~sel).any() else []
        self._rows(done, lo, hi)

    def _rows(self, done: dict, lo: int, hi: int) -> None:
        n = hi - lo
        sums = {c: np.bincount(done[c][0] - lo, weights=done[c][1], minlength=n).tolist() for c in
                ("missing", "bits", "frames", "errors", "emcy", "nmt")}
        per = _grouped(done["period"], lo, n)
        resp = _grouped(done["response"], lo, n, deviation=False)
        # the SYNC period p50 in force in each window: its own, else the last window's with SYNCs
        p50 = np.full(n, np.nan) if per is None else np.where(per["count"] > 0, per["p50"], np.nan)
        have = ~np.isnan(p50)
        last = np.where(have, np.arange(n), -1)
        np.maximum.accumulate(last, out=last)
        before = np.nan if self.last_p50_ns is None else self.last_p50_ns
        in_force = np.where(last >= 0, p50[np.maximum(last, 0)], before)
        if have.any():
            self.last_p50_ns = float(p50[np.flatnonzero(have)[-1]])
        late = np.zeros(n, np.int64)
        if resp is not None:   # a window's responses later than LATE_FRACTION x the p50 in force (0: none)
            w, v = resp["w"], resp["values"]
            thr = LATE_FRACTION * in_force
            ok = ~np.isnan(thr) & (in_force != 0)
            late = np.bincount(w, weights=ok[w] & (v > np.where(ok, thr, 0)[w]), minlength=n).astype(np.int64)
        none = [None] * n
        col = {}
        for name, g, keys in (("sync_period", per, ("p50", "p99", "min", "max")),
                              ("sync_jitter", per, ("dev_p50", "dev_p99", "dev_max")),
                              ("tpdo_response", resp, ("p50", "p99", "max"))):
            for k in keys:
                vals = none if g is None else [None if c == 0 else x for c, x in
                                               zip(g["count"].tolist(), (g[k] / 1e3).tolist())]
                col[f"{name}_{k.removeprefix('dev_')}_us"] = vals
        syncs = [0] * n if per is None else per["count"].tolist()
        late_l = late.tolist()
        self.late_total += int(late.sum())
        self.missing_total += int(sum(sums["missing"]))
        for i in range(n):
            row = {"t_s": (lo + i) * self.window * 1e-9, "frames": int(sums["frames"][i]), "syncs": syncs[i]}
            for c, vals in col.items():
                row[c] = vals[i]
            row["late_tpdos"] = late_l[i]
            row["missing_tpdos"] = int(sums["missing"][i])
            row["bus_load"] = float(sums["bits"][i]) / (self.window * 1e-9)   # bit/s; divided by the bitrate later
            row["error_frames"] = int(sums["errors"][i])
            row["emcy"] = int(sums["emcy"][i])
            row["nmt"] = int(sums["nmt"][i])
            self.rows.append(row)


def _grouped(wv: tuple[np.ndarray, np.ndarray], lo: int, n: int, deviation: bool = True) -> dict | None:
    """Per window (arrays of ``n``): ``count``, ``p50``, ``p99``, ``min``, ``max`` and (``deviation``)
    the same of |v − p50| (``dev_*``), exact (the values of one block's windows are few); ``w``/``values`` the
    windows' values sorted by window, then value. None if there are no values."""
    w, v = wv
    if not len(w):
        return None
    w = w - lo
    vmin = int(v.min())
    span = int(v.max()) - vmin + 1
    count = np.bincount(w, minlength=n)
    if n * span < 1 << 62:   # one int64 sort: window, then value
        key = np.sort(w * span + (v - vmin))
        w = np.repeat(np.arange(n, dtype=np.int64), count)   # the sorted windows, without a division
        v = key - w * span + vmin
    else:
        order = np.lexsort((v, w))
        w, v = w[order], v[order]
    start = np.concatenate(([0], np.cumsum(count)[:-1]))
    has = count > 0

    def at(rank: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.where(has, x[np.minimum(start + rank, len(x) - 1)], 0).astype(float)

    k99 = np.minimum(count - 1, (count * 0.99).astype(np.int64))
    p50 = at(count // 2, v)
    top = np.maximum(count - 1, 0)
    out = {"count": count, "p50": p50, "p99": at(k99, v), "min": at(0, v), "max": at(top, v), "w": w, "values": v}
    if not deviation:
        return out
    dev = np.abs(v - p50.astype(np.int64)[w])   # p50 is one of the window's values: exact integers
    dspan = int(dev.max()) + 1
    if n * dspan < 1 << 62:
        dev = np.sort(w * dspan + dev) - w * dspan
    else:
        dev = dev[np.lexsort((dev, w))]
    return {**out, "dev_p50": at(count // 2, dev), "dev_p99": at(k99, dev), "dev_max": at(top, dev)}


def _first_of_each(key: np.ndarray) -> np.ndarray:
    """Index of the first occurrence of each distinct key, in key order (``np.unique``'s
    ``return_index``); without a sort when the keys never decrease (interval, then node: the usual)."""
    d = np.diff(key)
    if (d >= 0).all():
        return np.concatenate(([0], np.flatnonzero(d) + 1)) if len(key) else np.zeros(0, np.int64)
    return np.unique(key, return_index=True)[1]


def _last_of_each(key: np.ndarray) -> np.ndarray:
    """Index of the last occurrence of each distinct key, in key order."""
    d = np.diff(key)
    if (d >= 0).all():
        return np.append(np.flatnonzero(d), len(key) - 1) if len(key) else np.zeros(0, np.int64)
    return len(key) - 1 - np.unique(key[::-1], return_index=True)[1]


class WireAccumulator:
    """The wire report of one interface, fed blocks in log order (``add``), read by ``report``."""

    def __init__(self, origin_ns: int, window_ns: int = 1_000_000_000, sync_period_s: float | None = None) -> None:
        self.origin = origin_ns
        self.sync_period_s = sync_period_s
        self.frames = 0
        self.kinds = {"data": 0, "fd": 0, "remote": 0, "error": 0, "extended": 0}
        self.out_of_order = 0
        self.t_first: int | None = None
        self.t_last: int | None = None
        self.n_syncs = 0
        self.last_sync: int | None = None
        self.period = StreamHistogram()
        self.response: dict[int, StreamHistogram] = {}
        self.rpdo_next: dict[int, StreamHistogram] = {}
        self.seen_current = np.zeros(128, bool)
        self.first_interval = np.full(128, np.iinfo(np.int64).max, np.int64)
        self.pending_rpdo = np.full(128, -1, np.int64)
        self.total_bits = 0
        self.load_windows: list[tuple[np.ndarray, np.ndarray]] = []   # (0.1 s window, bits) per block
        self.per_sync = {"n": 0, "sum": 0.0, "max": 0.0, "cur_bits": 0}
        self.unknown: dict[int, int] = {}
        self.events: list[dict] = []
        self.event_counts = {"emcy": 0, "nmt": 0, "bootup": 0}
        self.heartbeat_state: dict[int, int] = {}
        self.timeline = _Timeline(origin_ns, window_ns)

    # ------------------------------------------------------------------ feeding
    def add(self, b: FrameBatch) -> None:
        if not len(b):
            return
        t = b.t_ns
        if self.t_last is not None and t[0] < self.t_last:
            self.out_of_order += int((t < self.t_last).sum())
        back = t[1:] < t[:-1]
        if back.any():   # a log that is not time-ordered: order within the block (candump -L any is)
            self.out_of_order += int(back.sum())
            order = np.argsort(t, kind="stable")
            where = np.empty_like(order)
            where[order] = np.arange(len(order))
            b = FrameBatch(t[order], b.can_id[order], b.dlc[order], b.kind[order], b.iface[order],
                           sorted((int(where[r]), dat) for r, dat in b.events))
            t = b.t_ns
        cid, kind = b.can_id, b.kind   # uint32; subsets are widened where they are computed with
        n = len(t)
        self.frames += n
        plain = kind == 0            # classic standard-id data frames: the CANopen traffic
        all_plain = bool(plain.all())   # the usual block: no counting by kind, no masks
        err = np.zeros(n, bool) if all_plain else (kind & ERR) != 0
        self.kinds["data"] += n if all_plain else int(plain.sum())
        if not all_plain:
            self.kinds["error"] += int(err.sum())
            self.kinds["fd"] += int(((kind & FD) != 0).sum())
            self.kinds["remote"] += int((((kind & RTR) != 0) & ~err).sum())
            self.kinds["extended"] += int((((kind & EXT) != 0) & ~err).sum())
        self.t_first = int(t[0]) if self.t_first is None else self.t_first
        self.t_last = int(t[-1])
        bits = np.take(_BITS[0], b.dlc, mode="clip") if all_plain else frame_bits_of(b.dlc, kind)
        self.total_bits += int(bits.sum())
        lw, starts = window_starts(t, self.origin, LOAD_WINDOW_NS)
        sums = np.add.reduceat(bits, starts)
        if self.load_windows and self.load_windows[-1][0][-1] == lw[0]:   # the window carried on from the last block
            self.load_windows[-1][1][-1] += sums[0]
            lw, sums = lw[1:], sums[1:]
        if len(lw):
            self.load_windows.append((lw, sums.astype(np.int64)))
            if len(self.load_windows) > 256:   # small blocks: keep one pair of arrays, not a list per block
                w = np.concatenate([x for x, _ in self.load_windows])
                u, inv = np.unique(w, return_inverse=True)
                total = np.bincount(inv, weights=np.concatenate([x for _, x in self.load_windows]))
                self.load_windows = [(u, total.astype(np.int64))]
        cls = np.take(_ID_CLASS, cid, mode="clip")   # one gather for the role of every frame (> 0x7FF: 0x800)
        unk = (cls & KNOWN_BIT) == 0
        if not all_plain:
            unk = ~err & (unk | ((kind & EXT) != 0))
            cls = np.where(plain, cls, 0)
        role = cls & ~np.uint8(KNOWN_BIT)
        if unk.any():
            ids, counts = np.unique(cid[unk].astype(np.int64), return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist()):
                self.unknown[i] = self.unknown.get(i, 0) + c
        tl = self.timeline
        tl.add_sums("frames", t)
        tl.add_sums("bits", t, bits)
        tl.add_sums("errors", t[err])

        # SYNC intervals
        is_sync = role == SYNC_CLASS
        sync_t = t[is_sync]
        k0 = self.n_syncs
        gk = k0 + np.cumsum(is_sync)                     # interval of every frame
        prev = [] if self.last_sync is None else [self.last_sync]
        all_sync = np.concatenate((np.asarray(prev, np.int64), sync_t))
        periods = np.diff(all_sync)
        self.period.add(periods)
        tl.add("period", all_sync[1:], periods)
        # the time of interval k's SYNC: sync_t[k - k0 - 1], or the carried one for k == k0
        sync_of = np.concatenate((np.asarray([self.last_sync if self.last_sync is not None else -1], np.int64),
                                  sync_t))

        def interval_sync(k: np.ndarray) -> np.ndarray:
            return sync_of[k - k0]

        # TPDO responses: the first TPDO of each node in each interval (after the first SYNC)
        tp = (role == TPDO_CLASS) & (gk > 0)
        rows = np.flatnonzero(tp)
        node = cid[rows].astype(np.int64) - 0x180
        key = gk[rows] * 128 + node
        first = _first_of_each(key)
        rows, node = rows[first], node[first]
        carried = (gk[rows] == k0) & self.seen_current[node]
        rows, node = rows[~carried], node[~carried]
        resp = t[rows] - interval_sync(gk[rows])
        for nd in np.flatnonzero(np.bincount(node, minlength=128)).tolist():   # nodes < 128: no sort
            self.response.setdefault(nd, StreamHistogram()).add(resp[node == nd])
        tl.add("response", interval_sync(gk[rows]), resp)   # in the window of the SYNC answered
        np.minimum.at(self.first_interval, node, gk[rows])
        # missing TPDOs of the intervals this block closed: nodes known by then without an answer
        k_new = k0 + len(sync_t)
        closed = np.arange(max(k0, 1), k_new)
        if len(closed) and (self.first_interval < np.iinfo(np.int64).max).any():
            known_first = np.sort(self.first_interval[self.first_interval < np.iinfo(np.int64).max])
            present = np.bincount(gk[rows] - k0, minlength=len(sync_t) + 1)[closed - k0]
            present = present + ((closed == k0) * self.seen_current.sum())
            expected = np.searchsorted(known_first, closed, "right")
            missing = np.maximum(expected - present, 0)
            tl.add("missing", interval_sync(closed), missing)
        # what stays open: nodes seen in the last interval
        last_rows = rows[gk[rows] == k_new]
        if k_new > k0:
            self.seen_current[:] = False
        self.seen_current[cid[last_rows].astype(np.int64) - 0x180] = True

        # RPDO → next SYNC: the last RPDO of each node in each interval
        rp = role == RPDO_CLASS
        r_rows = np.flatnonzero(rp)
        pend_nodes = np.flatnonzero(self.pending_rpdo >= 0)
        r_t = np.concatenate((self.pending_rpdo[pend_nodes], t[r_rows]))
        r_node = np.concatenate((pend_nodes, cid[r_rows].astype(np.int64) - 0x200))
        r_k = np.concatenate((np.full(len(pend_nodes), k0, np.int64), gk[r_rows]))
        key = r_k * 128 + r_node
        last = _last_of_each(key)
        r_t, r_node, r_k = r_t[last], r_node[last], r_k[last]
        done = r_k < k_new
        nxt = sync_of[np.minimum(r_k - k0 + 1, len(sync_of) - 1)]
        for nd in np.flatnonzero(np.bincount(r_node[done], minlength=128)).tolist():
            sel = done & (r_node == nd)
            self.rpdo_next.setdefault(int(nd), StreamHistogram()).add(nxt[sel] - r_t[sel])
        self.pending_rpdo[:] = -1
        self.pending_rpdo[r_node[~done]] = r_t[~done]

        # load per SYNC period (lockstep: the wall clock is not the bus's pace)
        if self.sync_period_s:
            per = np.bincount(gk - k0, weights=bits, minlength=len(sync_t) + 1)
            per[0] += self.per_sync["cur_bits"]
            closed_bits = per[:-1] if k0 > 0 else per[1:-1]
            if len(closed_bits):
                frac = closed_bits / self.sync_period_s
                self.per_sync["n"] += len(frac)
                self.per_sync["sum"] += float(frac.sum())
                self.per_sync["max"] = max(self.per_sync["max"], float(frac.max()))
            self.per_sync["cur_bits"] = int(per[-1]) if k_new > 0 else 0

        self.n_syncs = k_new
        if len(sync_t):
            self.last_sync = int(sync_t[-1])
        self._events(b, t)
        # windows before the last frame's are done, but for the last SYNC's: the TPDOs answering it
        # (and its missing ones) count in its window and may come in the next block
        last = int(t[-1]) if self.last_sync is None else min(int(t[-1]), self.last_sync)
        tl.close_before((last - tl.origin) // tl.window)

    def _events(self, b: FrameBatch, t: np.ndarray) -> None:
        tl = self.timeline
        emcy_t, nmt_t = [], []
        for row, data in b.events:
            cid = int(b.can_id[row])
            ts = int(t[row])
            ev = None
            if 0x081 <= cid <= 0x0FF:
                self.event_counts["emcy"] += 1
                emcy_t.append(ts)
                code = int.from_bytes(data[:2], "little") if len(data) >= 2 else None
                ev = {"kind": "emcy", "node": cid - 0x080, "code": None if code is None else f"0x{code:04X}",
                      "register": data[2] if len(data) > 2 else None}
            elif cid == 0:
                self.event_counts["nmt"] += 1
                nmt_t.append(ts)
                ev = {"kind": "nmt", "command": data[0] if data else None, "node": data[1] if len(data) > 1 else None}
            elif data:
                node, state = cid - 0x700, data[0] & 0x7F
                old = self.heartbeat_state.get(node)
                if old != state:
                    self.heartbeat_state[node] = state
                    if state == 0:
                        self.event_counts["bootup"] += 1
                    if old is not None or state == 0:
                        nmt_t.append(ts)
                        ev = {"kind": "bootup" if state == 0 else "heartbeat_state", "node": node, "state": state}
            if ev is not None and len(self.events) < MAX_EVENTS:
                self.events.append({"t_s": (ts - self.origin) * 1e-9, **ev})
        tl.add("emcy", np.asarray(emcy_t, np.int64), np.ones(len(emcy_t), np.int64))
        tl.add("nmt", np.asarray(nmt_t, np.int64), np.ones(len(nmt_t), np.int64))

    # ------------------------------------------------------------------ result
    def finish(self) -> None:
        self.timeline.close_before(None)

    def report(self, bitrate: float = 1e6) -> dict:
        """The figures of ``analysis.wire_timing`` (µs; load as a fraction of ``bitrate``) plus
        counts by kind (``data``: classic standard-id data frames, the CANopen traffic; ``fd``,
        ``remote``, ``error``, ``extended``), late/missing TPDOs, events; call :meth:`finish` first."""
        ps = self.period.stats()
        jitter = self.period.deviation_from(self.period.quantiles_ns((0.5,))[0]).stats() if ps else None
        load: dict = {"mean": None, "max": None, "bitrate": bitrate, "windows": 0}
        if self.sync_period_s and self.n_syncs > 2 and self.per_sync["n"]:
            load = {"mean": self.per_sync["sum"] / self.per_sync["n"] / bitrate,
                    "max": self.per_sync["max"] / bitrate, "bitrate": bitrate, "windows": self.per_sync["n"],
                    "per_sync_period_s": self.sync_period_s}
        elif self.frames > 1:
            span = max(self.t_last - self.t_first, 1)
            w0 = (self.t_first - self.origin) // LOAD_WINDOW_NS
            n_windows = max(1, span // LOAD_WINDOW_NS)
            lw = np.concatenate([w for w, _ in self.load_windows])
            bits = np.concatenate([b for _, b in self.load_windows])
            inside = (lw >= w0) & (lw < w0 + n_windows)   # an out-of-order log: a window may come twice
            full = np.bincount(lw[inside] - w0, weights=bits[inside], minlength=n_windows).astype(np.int64).tolist()
            load = {"mean": self.total_bits / (span * 1e-9) / bitrate,
                    "max": max(full) / (LOAD_WINDOW_NS * 1e-9) / bitrate, "bitrate": bitrate,
                    "windows": n_windows, "window_s": LOAD_WINDOW_NS * 1e-9}
        return {
            "frames": self.frames,
            "frame_kinds": dict(self.kinds),
            "sync_period_us": ps,
            "sync_jitter_us": jitter,
            "tpdo_response_us": {str(n): h.stats() for n, h in sorted(self.response.items())},
            "rpdo_to_next_sync_us": {str(n): h.stats() for n, h in sorted(self.rpdo_next.items())},
            # lockstep: the plant answers when it is told, the wall-clock SYNC period is no deadline
            "late_tpdos": None if self.sync_period_s else self.timeline.late_total,
            "late_tpdos_basis": LOCKSTEP_LATE if self.sync_period_s else "real time",
            "late_tpdo_rule": f"response > {LATE_FRACTION} x the window's SYNC period p50",
            "missing_tpdos": self.timeline.missing_total,
            "bus_load": load,
            "unknown_ids": {f"0x{k:03X}": n for k, n in sorted(self.unknown.items())},
            "error_frames": self.kinds["error"],
            "out_of_order_frames": self.out_of_order,
            "events": dict(self.event_counts),
            "event_list": list(self.events),
        }

    def timeline_rows(self, bitrate: float) -> list[dict]:
        late = {"late_tpdos": None} if self.sync_period_s else {}
        return [{**r, "bus_load": r["bus_load"] / bitrate, **late} for r in self.timeline.rows]


class WireAnalysis:
    """One :class:`WireAccumulator` per interface index, fed blocks (``add``); ``t_from_s`` /
    ``t_to_s`` keep frames that far after ``origin_ns`` (default: the first frame's time stamp)."""

    def __init__(self, window_s: float = 1.0, t_from_s: float | None = None, t_to_s: float | None = None,
                 sync_period_s: float | None = None, origin_ns: int | None = None) -> None:
        self.window_ns = int(window_s * 1e9)
        self.t_from_s, self.t_to_s = t_from_s, t_to_s
        self.sync_period_s = sync_period_s
        self.origin = origin_ns
        self.accs: dict[int, WireAccumulator] = {}

    def add(self, b: FrameBatch) -> None:
        if not len(b):
            return
        if self.origin is None:
            self.origin = int(b.t_ns[0])
        if self.t_from_s is not None or self.t_to_s is not None:
            keep = self.keep(b.t_ns)
            if not keep.all():
                b = b.take(keep)
                if not len(b):
                    return
        ifaces = b.iface[:1] if (b.iface == b.iface[0]).all() else np.unique(b.iface)
        for i in ifaces.tolist():
            part = b if len(ifaces) == 1 else b.take(b.iface == i)
            acc = self.accs.get(i)
            if acc is None:
                acc = self.accs[i] = WireAccumulator(self.window_origin(), self.window_ns, self.sync_period_s)
            acc.add(part)

    def window_origin(self) -> int:
        return self.origin + (int(self.t_from_s * 1e9) if self.t_from_s else 0)

    def keep(self, t_ns: np.ndarray) -> np.ndarray:
        """Which time stamps lie inside --from/--to (all if neither is set or no origin yet)."""
        keep = np.ones(len(t_ns), bool)
        if self.origin is None:
            return keep
        if self.t_from_s is not None:
            keep &= t_ns >= self.origin + int(self.t_from_s * 1e9)
        if self.t_to_s is not None:
            keep &= t_ns < self.origin + int(self.t_to_s * 1e9)
        return keep

    def finish(self) -> dict[int, WireAccumulator]:
        for acc in self.accs.values():
            acc.finish()
        return self.accs
