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
    rows = []
    for s in topics["/controller/state"]:
        rf = refs.get(round(s["t"] * 1e6))
        # the plant's time of a latch and the firmware's time of that sample (from the drive's stamp)
        # agree to a few µs in real time and exactly in lockstep: nearest within 200 µs
        i = bisect.bisect_left(truth_t, s["t"])
        near = [truth_t[j] for j in (i - 1, i) if 0 <= j < len(truth_t)]
        t_best = min(near, key=lambda t: abs(t - s["t"])) if near else None
        if rf is None or t_best is None or abs(t_best - s["t"]) > 2e-4:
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
