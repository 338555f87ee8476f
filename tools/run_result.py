"""The time series of a run (plant truth + controller state + reference) as a ``SimulationResult``,
so that a bench run has the same metrics and figures as ``wmr-hil simulate``."""

from __future__ import annotations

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
    truth = {round(r["t"] * 1e6): r for r in topics["/plant/truth"]}  # the last row at each physics time
    refs = {round(r["t"] * 1e6): r for r in topics["/reference"]}
    rows = []
    for s in topics["/controller/state"]:
        key = round(s["t"] * 1e6)
        tr, rf = truth.get(key), refs.get(key)
        if tr is None or rf is None:
            continue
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
