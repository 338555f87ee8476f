"""Streaming percentiles in fixed memory: a fixed-resolution histogram of integer nanoseconds.

Values within ±65.536 ms fall in linear bins 250 ns wide (2^19 bins, allocated in pages of
4096 as values arrive: 4 MB at most); a percentile there is the centre of the bin holding its rank, so it is within
**0.125 µs** of the exact order statistic. Values beyond ±65.536 ms fall in log-linear bins
(1024 per octave, as HDR histograms do): within **0.05 %** of the exact value. Count, sum (so
the mean is exact), min and max are kept exactly.

The rank convention is :func:`tools.analysis.timing.stats`'s: the p-quantile of n sorted values is the
value at index ``min(n - 1, int(n * p))``.
"""

from __future__ import annotations

import numpy as np

BIN_NS = 250
HALF_BINS = 1 << 18                       # linear range: [-HALF_BINS, HALF_BINS) * BIN_NS
LINEAR_LIMIT_NS = HALF_BINS * BIN_NS      # 65.536 ms
SUB_BUCKETS = 1024                        # log-linear bins per octave beyond the linear range
ERROR_US = {"linear_us": BIN_NS / 2000.0, "relative_above_65536_us": 1.0 / (2 * SUB_BUCKETS)}


class StreamHistogram:
    """Counts of int64 nanosecond values; :meth:`stats` gives the figures of ``analysis.stats`` in µs."""

    __slots__ = ("_far", "_lin", "_lin_lo", "max_ns", "min_ns", "n", "sum_ns")

    def __init__(self) -> None:
        self._lin: np.ndarray | None = None
        self._lin_lo = 0
        self._far: dict[int, int] = {}
        self.n = 0
        self.sum_ns = 0
        self.min_ns = 0
        self.max_ns = 0

    def add(self, values_ns: np.ndarray, weights: np.ndarray | None = None) -> None:
        """Add int64 nanosecond values (``weights``: an int64 count per value, default 1)."""
        v = np.asarray(values_ns, dtype=np.int64)
        if v.size == 0:
            return
        w = None
        if weights is not None:
            w = np.asarray(weights, np.int64)
            keep = w > 0
            if not keep.all():
                v, w = v[keep], w[keep]
                if v.size == 0:
                    return
        lo, hi = int(v.min()), int(v.max())
        if self.n == 0:
            self.min_ns, self.max_ns = lo, hi
        else:
            self.min_ns, self.max_ns = min(self.min_ns, lo), max(self.max_ns, hi)
        self.n += v.size if w is None else int(w.sum())
        self.sum_ns += int(v.sum() if w is None else (v * w).sum())   # int64: safe below 9e18 ns·counts per batch
        all_inside = lo >= -LINEAR_LIMIT_NS and hi < LINEAR_LIMIT_NS   # the usual batch: no mask
        inside = slice(None) if all_inside else (v >= -LINEAR_LIMIT_NS) & (v < LINEAR_LIMIT_NS)
        if all_inside or inside.any():
            idx = v[inside] // BIN_NS + HALF_BINS
            lo = lo // BIN_NS + HALF_BINS if all_inside else int(idx.min())   # floor division keeps the order
            counts = np.bincount(idx - lo) if weights is None else np.bincount(idx - lo, weights=w[inside])
            self._cover(lo, lo + len(counts))
            at = lo - self._lin_lo
            self._lin[at:at + len(counts)] += counts.astype(np.int64)
        if not all_inside and not inside.all():
            far_v = v[~inside]
            far_w = np.ones(far_v.size, np.int64) if w is None else w[~inside]
            keys, inv = np.unique(_far_key(far_v), return_inverse=True)
            sums = np.bincount(inv, weights=far_w)
            for k, c in zip(keys.tolist(), sums.tolist()):
                self._far[k] = self._far.get(k, 0) + int(c)

    def _cover(self, lo: int, hi: int) -> None:
        """Grow the allocated part of the linear bins to hold [lo, hi) (whole 4096-bin pages): a
        series within a few ms costs kilobytes, the whole ±65 ms range 4 MB."""
        lo, hi = lo & ~4095, min(2 * HALF_BINS, (hi + 4095) & ~4095)
        if self._lin is None:
            self._lin, self._lin_lo = np.zeros(hi - lo, np.int64), lo
            return
        cur_lo, cur_hi = self._lin_lo, self._lin_lo + len(self._lin)
        if lo >= cur_lo and hi <= cur_hi:
            return
        new_lo, new_hi = min(lo, cur_lo), max(hi, cur_hi)
        grown = np.zeros(new_hi - new_lo, np.int64)
        grown[cur_lo - new_lo:cur_hi - new_lo] = self._lin
        self._lin, self._lin_lo = grown, new_lo

    def merge(self, other: StreamHistogram) -> None:
        if other.n == 0:
            return
        if self.n == 0:
            self.min_ns, self.max_ns = other.min_ns, other.max_ns
        else:
            self.min_ns, self.max_ns = min(self.min_ns, other.min_ns), max(self.max_ns, other.max_ns)
        self.n += other.n
        self.sum_ns += other.sum_ns
        if other._lin is not None:
            self._cover(other._lin_lo, other._lin_lo + len(other._lin))
            at = other._lin_lo - self._lin_lo
            self._lin[at:at + len(other._lin)] += other._lin
        for k, c in other._far.items():
            self._far[k] = self._far.get(k, 0) + c

    def bins(self) -> tuple[np.ndarray, np.ndarray]:
        """(representative value in ns, count) of every non-empty bin, ascending."""
        reps, counts = [], []
        far = sorted(self._far.items(), key=lambda kc: _far_rep(kc[0]))
        neg = [(k, c) for k, c in far if _far_rep(k) < 0]
        pos = [(k, c) for k, c in far if _far_rep(k) >= 0]
        if neg:
            reps.append(np.array([_far_rep(k) for k, _ in neg], float))
            counts.append(np.array([c for _, c in neg], np.int64))
        if self._lin is not None:
            nz = np.flatnonzero(self._lin)
            reps.append((nz + self._lin_lo - HALF_BINS) * float(BIN_NS) + BIN_NS / 2.0)
            counts.append(self._lin[nz])
        if pos:
            reps.append(np.array([_far_rep(k) for k, _ in pos], float))
            counts.append(np.array([c for _, c in pos], np.int64))
        if not reps:
            return np.zeros(0), np.zeros(0, np.int64)
        return np.concatenate(reps), np.concatenate(counts)

    def quantiles_ns(self, qs: tuple[float, ...]) -> list[float]:
        reps, counts = self.bins()
        cum = np.cumsum(counts)
        out = []
        for q in qs:
            rank = min(self.n - 1, int(self.n * q))
            i = int(np.searchsorted(cum, rank, side="right"))
            out.append(min(max(float(reps[min(i, len(reps) - 1)]), self.min_ns), self.max_ns))
        return out

    def count_above(self, threshold_ns: float) -> int:
        """How many values exceed ``threshold_ns``: exact where every value is on one side of it,
        else to the bin resolution (a bin counts whole when its centre is above)."""
        if self.n == 0 or self.max_ns <= threshold_ns:
            return 0
        if self.min_ns > threshold_ns:
            return self.n
        reps, counts = self.bins()
        return int(counts[reps > threshold_ns].sum())

    def stats(self) -> dict | None:
        """n, mean, p50, p99, p999, min, max in µs (as ``analysis.stats``), or None if empty."""
        if self.n == 0:
            return None
        p50, p99, p999 = self.quantiles_ns((0.5, 0.99, 0.999))
        return {"n": self.n, "mean": self.sum_ns / self.n / 1000.0, "p50": p50 / 1000.0, "p99": p99 / 1000.0,
                "p999": p999 / 1000.0, "min": self.min_ns / 1000.0, "max": self.max_ns / 1000.0}

    def deviation_from(self, centre_ns: float) -> StreamHistogram:
        """The histogram of |value − centre| (jitter about the median), from the bins: each bin's
        values are taken at its centre, so the error adds half a bin to the centre's own."""
        reps, counts = self.bins()
        h = StreamHistogram()
        h.add(np.rint(np.abs(reps - centre_ns)).astype(np.int64), counts)
        h.min_ns = round(min(abs(x - centre_ns) for x in reps)) if len(reps) else 0
        h.max_ns = round(max(abs(self.max_ns - centre_ns), abs(self.min_ns - centre_ns)))
        return h

    def histogram(self, bins: int = 50) -> dict:
        """Equal-width histogram between min and max (``analysis.histogram``'s shape), µs."""
        if self.n == 0:
            return {"edges": [], "counts": []}
        reps, counts = self.bins()
        lo, hi = self.min_ns / 1000.0, self.max_ns / 1000.0
        width = (hi - lo) / bins or 1.0
        idx = np.clip(((reps / 1000.0 - lo) / width).astype(np.int64), 0, bins - 1)
        out = np.bincount(idx, weights=counts, minlength=bins).astype(np.int64)
        return {"edges": [lo + i * width for i in range(bins + 1)], "counts": out.tolist()}


def _far_key(v: np.ndarray) -> np.ndarray:
    """Log-linear bin key of |v| ≥ 65.536 ms: sign, octave and 1024 sub-buckets in one int."""
    mant, exp = np.frexp(np.abs(v).astype(float))
    sub = np.minimum(((mant - 0.5) * 2 * SUB_BUCKETS).astype(np.int64), SUB_BUCKETS - 1)
    key = exp.astype(np.int64) * SUB_BUCKETS + sub
    return np.where(v < 0, -key - 1, key)


def _far_rep(key: int) -> float:
    neg = key < 0
    k = -key - 1 if neg else key
    exp, sub = divmod(k, SUB_BUCKETS)
    mag = np.ldexp(0.5 + (sub + 0.5) / (2 * SUB_BUCKETS), exp)
    return float(-mag if neg else mag)
