"""The plant benchmark's in-process part still drives today's plant (benchmarks/plant_benchmarks.py).

No test ran the benchmark scripts, and this one had stopped working when the plant's wire was
renamed (it patched a private attribute that was gone); it now times the TPDOs through a bus of
its own. Here it runs a few steps and its figures are checked against what the steps must give.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import plant_benchmarks  # noqa: E402

from tools.scenario import Scenario  # noqa: E402


def test_the_plant_benchmark_times_every_step_with_the_physics_running():
    steps = 40
    r = plant_benchmarks.bench_lockstep(n=steps)
    period_s = 1.0 / Scenario().firmware.rate_hz   # the plant's drives run at the scenario's cycle period
    assert r["sync_to_last_tpdo_us"]["n"] == steps and r["whole_step_us"]["n"] == steps
    # the physics advanced one period at each timed SYNC (the brake released by the enable walk before)
    assert abs(r["physics_advanced_s"] - steps * period_s) < 1e-9
    assert 0 < r["sync_to_last_tpdo_us"]["p50"] <= r["whole_step_us"]["p50"]
