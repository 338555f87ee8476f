"""The time series of a run (plant truth + controller state + reference) as a ``SimulationResult``,
so that a bench run has the same metrics and figures as ``wmr-hil simulate``."""

from __future__ import annotations

import bisect

import numpy as np

from controller.posture import posture_error
from tools.scenario import Scenario
from tools.simulation import COLUMNS, SimulationResult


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
