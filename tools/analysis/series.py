"""The time series of a run (plant truth + controller state + reference) as a ``SimulationResult``,
so that a bench run has the same metrics and figures as ``wmr-hil simulate``."""

from __future__ import annotations

import bisect
import collections
import math

import numpy as np

from controller.posture import posture_error
from tools.scenario import Scenario
from tools.tracking.simulation import COLUMNS, SimulationResult


def result_from_topics(topics: dict[str, list[dict]], scenario: Scenario | None = None) -> SimulationResult:
    """Rows at every controller sample; errors are the true ones (plant pose vs reference).

    Raises ValueError naming the missing topic if the run lacks plant truth or controller state.
    """
    for needed in ("/plant/truth", "/controller/state", "/reference"):
        if not topics.get(needed):
            raise ValueError(f"the run has no {needed} messages: cannot compute tracking metrics")
    # the last truth row at each physics time (rows before the brake release all sit at t = 0)
    by_t = {r["t"]: r for r in topics["/plant/truth"]}
    truth_t = sorted(by_t)
    refs = {round(r["t"] * 1e6): r for r in topics["/reference"]}
    states = topics["/controller/state"]
    offset = _trajectory_to_physics_offset(truth_t, [s["t"] for s in states])
    rows = []
    for s in states:
        rf = refs.get(round(s["t"] * 1e6))
        t_best = _nearest(truth_t, s["t"] + offset)
        if rf is None or t_best is None:
            continue
        tr = by_t[t_best]
        e1, e2, e3 = posture_error(rf["x"], rf["y"], rf["theta"], tr["x"], tr["y"], tr["theta"])
        v_c, w_c = s["v_c"]
        rows.append((s["t"], tr["x"], tr["y"], tr["theta"], tr["v"], tr["omega"], rf["x"], rf["y"], rf["theta"],
                     e1, e2, e3, *s["k"], v_c, w_c, *s["f_hat"], *tr["delta"], *s["tau"], *s["tau_q"],
                     *s["velocity"]))
    if not rows:
        raise ValueError("no controller sample of the run matches a plant truth record")
    data = np.array(rows, dtype=float)
    assert data.shape[1] == len(COLUMNS)
    return SimulationResult(scenario or Scenario(), data)


MATCH_S = 2e-4  # a controller sample and its latch: a few µs apart in real time, equal in lockstep


def _nearest(times: list[float], t: float) -> float | None:
    """The element of sorted ``times`` nearest to ``t``, if within ``MATCH_S``."""
    i = bisect.bisect_left(times, t)
    near = [times[j] for j in (i - 1, i) if 0 <= j < len(times)]
    best = min(near, key=lambda x: abs(x - t)) if near else None
    return best if best is not None and abs(best - t) <= MATCH_S else None


def _trajectory_to_physics_offset(truth_t: list[float], state_t: list[float], probe: int = 50) -> float:
    """Physics time − trajectory time [s]: constant over a run, zero unless the firmware's first
    sample with both drives enabled came after the plant's brake release (in real time a TPDO of
    that SYNC can miss its cycle, and trajectory time then starts a SYNC or more later). Chosen
    among the first physics times as the one that matches most of the first ``probe`` samples."""
    if not state_t or not truth_t:
        return 0.0
    first = state_t[:probe]
    start = bisect.bisect_left(truth_t, 0.0)
    candidates = [t - state_t[0] for t in truth_t[start:start + 20]]
    return max(candidates, key=lambda o: (sum(_nearest(truth_t, t + o) is not None for t in first), -o),
               default=0.0)


class TrackingJoin:
    """:func:`result_from_topics` in bounded memory: records added topic by topic in blocks (each
    topic in its writer's order; the topics may run ahead of one another by a few chunks), rows
    handed to ``sink`` (an (n, len(COLUMNS)) array per call) in controller-sample order, the same
    rows ``result_from_topics`` makes. A controller sample is joined once the plant truth has gone
    past its time by more than ``MATCH_S`` and the reference has reached it; what is older than the
    oldest waiting sample is dropped. ``keep`` bounds what waits (a run with a topic missing)."""

    def __init__(self, sink, probe: int = 50, keep: int = 200_000) -> None:
        self.sink = sink
        self.probe, self.keep = probe, keep
        self.truth: dict[float, dict] = {}
        self.truth_t: list[float] = []          # sorted distinct physics times still kept
        self.truth_max = -math.inf
        self.first_truth: list[float] = []      # the first 20 distinct physics times >= 0 (the offset's candidates)
        self.refs: dict[int, tuple[float, float, float]] = {}
        self.ref_max = -math.inf
        self.states: collections.deque[dict] = collections.deque()
        self.first_states: list[float] = []
        self.offset: float | None = None
        self.last_t: float | None = None        # the last controller sample joined
        self.seen = {"/plant/truth": 0, "/controller/state": 0, "/reference": 0}
        self.n_rows = 0

    def add(self, topic: str, records: list[dict]) -> None:
        if not records:
            return
        self.seen[topic] += len(records)
        if topic == "/plant/truth":
            for r in records:
                t = r["t"]
                if t not in self.truth:
                    bisect.insort(self.truth_t, t) if self.truth_t and t < self.truth_t[-1] else self.truth_t.append(t)
                    if t >= 0.0 and len(self.first_truth) < 20:
                        bisect.insort(self.first_truth, t)
                self.truth[t] = r
                if t > self.truth_max:
                    self.truth_max = t
        elif topic == "/reference":
            refs = self.refs
            for r in records:
                refs[round(r["t"] * 1e6)] = (r["x"], r["y"], r["theta"])
            self.ref_max = max(self.ref_max, max(r["t"] for r in records))
        else:
            self.states.extend(records)
            if len(self.first_states) < self.probe:
                self.first_states.extend(s["t"] for s in records[:self.probe - len(self.first_states)])
        self._resolve(final=False)

    def _offset_ready(self, final: bool) -> bool:
        if self.offset is not None:
            return True
        if not final and (len(self.first_states) < self.probe or len(self.first_truth) < 20):
            return False
        if not self.first_states or not self.first_truth:
            if final:
                self.offset = 0.0
            return final
        s0 = self.first_states[0]
        cands = [t - s0 for t in self.first_truth]
        if not final and self.truth_max <= self.first_states[-1] + max(cands) + MATCH_S:
            return False
        self.offset = max(cands, key=lambda o: (sum(_nearest(self.truth_t, t + o) is not None
                                                    for t in self.first_states), -o), default=0.0)
        return True

    def _resolve(self, final: bool) -> None:
        if not self._offset_ready(final):
            if len(self.states) > self.keep:   # a run without truth: nothing will ever join
                self.states.popleft()
            if len(self.truth_t) > self.keep:  # nor without controller samples
                self._evict(-math.inf, -math.inf)
            return
        off, states = self.offset, self.states
        ready = []
        while states:
            s = states[0]
            if not final and len(states) <= self.keep and (self.truth_max <= s["t"] + off + MATCH_S
                                                           or self.ref_max < s["t"]):
                break
            ready.append(states.popleft())
        if ready:
            self.last_t = ready[-1]["t"]
            self._rows(ready)
        if states:
            self._evict(states[0]["t"], states[0]["t"] + off)
        elif self.last_t is not None:
            self._evict(self.last_t, self.last_t + off)

    def _rows(self, states: list[dict]) -> None:
        """The rows of ``states`` (``result_from_topics``' join, vectorised): the nearest physics
        time within MATCH_S of each sample's time + offset, the reference at the sample's time."""
        tt = np.asarray(self.truth_t)
        if not len(tt):
            return
        st = np.array([s["t"] for s in states])
        target = st + self.offset
        i = np.searchsorted(tt, target, "left")
        lo, hi = np.clip(i - 1, 0, len(tt) - 1), np.clip(i, 0, len(tt) - 1)
        d_lo = np.where(i >= 1, np.abs(tt[lo] - target), np.inf)
        d_hi = np.where(i < len(tt), np.abs(tt[hi] - target), np.inf)
        best = np.where(d_lo <= d_hi, lo, hi)   # on a tie the earlier, as min() over [t[i-1], t[i]]
        near = np.minimum(d_lo, d_hi) <= MATCH_S
        refs = self.refs
        rf = [refs.get(round(t * 1e6)) for t in st.tolist()]
        keep = [k for k, (ok, r) in enumerate(zip(near.tolist(), rf)) if ok and r is not None]
        if not keep:
            return
        tr = [self.truth[t] for t in tt[best[keep]].tolist()]
        sel = [states[k] for k in keep]
        ref = np.array([rf[k] for k in keep])
        pose = np.array([(r["x"], r["y"], r["theta"], r["v"], r["omega"], *r["delta"]) for r in tr])
        ctl = np.array([(*s["k"], *s["v_c"], *s["f_hat"], *s["tau"], *s["tau_q"], *s["velocity"]) for s in sel])
        dx, dy = ref[:, 0] - pose[:, 0], ref[:, 1] - pose[:, 1]
        c, sn = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        e3 = np.fmod(ref[:, 2] - pose[:, 2] + math.pi, 2 * math.pi)   # controller.posture.wrap_angle
        e3 = np.where(e3 <= 0.0, e3 + 2 * math.pi, e3) - math.pi
        e = np.column_stack((c * dx + sn * dy, -sn * dx + c * dy, e3))
        data = np.column_stack((st[keep], pose[:, :5], ref, e, ctl[:, :7], pose[:, 5:7], ctl[:, 7:]))
        self.n_rows += len(data)
        self.sink(data)

    def _evict(self, state_t: float, truth_t: float) -> None:
        """Drop references before ``state_t`` and physics times more than MATCH_S before ``truth_t``."""
        cut = bisect.bisect_left(self.truth_t, truth_t - MATCH_S)
        if cut > 1024 or len(self.truth_t) > self.keep:
            cut = max(cut, len(self.truth_t) - self.keep)
            for t in self.truth_t[:cut]:
                del self.truth[t]
            del self.truth_t[:cut]
        if len(self.refs) > 2048:
            lo = round(state_t * 1e6)
            self.refs = {k: v for k, v in self.refs.items() if k >= lo}

    def finish(self) -> None:
        """Join what waits; raises ValueError as ``result_from_topics`` does (a topic missing, no row)."""
        for needed in ("/plant/truth", "/controller/state", "/reference"):
            if not self.seen[needed]:
                raise ValueError(f"the run has no {needed} messages: cannot compute tracking metrics")
        self._resolve(final=True)
        if not self.n_rows:
            raise ValueError("no controller sample of the run matches a plant truth record")
