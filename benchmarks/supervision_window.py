"""How much tracking error a gap of L ms adds when the firmware predicts through it (docs/supervision.md).

The paper scenario (circle, the paper's disturbance δ(t) = (√(1 + sin² t), cos 3t + 2 sin 4t)) in
the digital simulation at 1 kHz with the firmware's own control step, once without gaps and once
per (L, start) with no samples for L ms from ``start``, predicted through. Reported per L: how much
the peak posture error |e| over the gap and the 0.5 s after it exceeds the gapless run's peak over
the same window (worst over the starts), against the tracking floor (the gapless run's RMS |e|
over the second half). Sample-by-sample differences are no measure: the switching controller's
chatter decorrelates the two runs at the floor's amplitude after any perturbation.

    .venv/bin/python -m benchmarks.supervision_window [--lengths-ms 5,10,20,50,100] [--starts 8]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from tools.scenario import apply_override, scenario_from_dict
from tools.tracking.metrics import compute_metrics
from tools.tracking.simulation import run_simulation


def _scenario(horizon: float):
    data: dict = {}
    apply_override(data, "simulation.actuation_delay=0.001")  # synchronous RPDO, as on the bench
    apply_override(data, f"simulation.duration={horizon}")
    return scenario_from_dict(data)


def _err(result) -> np.ndarray:
    return np.sqrt(result["e1"] ** 2 + result["e2"] ** 2 + result["e3"] ** 2)


def added_error(lengths_ms: list[float], starts: list[float], horizon: float = 20.0) -> dict:
    sc = _scenario(horizon)
    base = run_simulation(sc)
    e0 = _err(base)
    floor = compute_metrics(base)["rms_error_tail"]
    rows = []
    for length in lengths_ms:
        worst, worst_at = -np.inf, None
        for t0 in starts:
            res = run_simulation(sc, gaps=((t0, length * 1e-3),))
            window = (res["t"] >= t0) & (res["t"] <= t0 + length * 1e-3 + 0.5)
            added = float(np.max(_err(res)[window]) - np.max(e0[window]))
            if added > worst:
                worst, worst_at = added, t0
        rows.append({"gap_ms": length, "added_error_max": worst, "worst_start_s": worst_at,
                     "ratio_to_floor": worst / floor})
    return {"tracking_floor_rms": floor, "starts_s": starts, "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths-ms", default="2,5,10,20,50,100")
    ap.add_argument("--starts", type=int, default=8, help="gap starts spread over the second half of the run")
    ap.add_argument("--horizon", type=float, default=20.0)
    a = ap.parse_args()
    lengths = [float(v) for v in a.lengths_ms.split(",")]
    starts = [a.horizon / 2 + i * (a.horizon / 2 - 1.0) / max(1, a.starts - 1) for i in range(a.starts)]
    print(json.dumps(added_error(lengths, starts, a.horizon), indent=1))


if __name__ == "__main__":
    main()
