"""Printing and saving a benchmark report (shared by the benchmark scripts)."""

from __future__ import annotations

import itertools
import json
import statistics
import timeit
from collections.abc import Callable
from pathlib import Path


def python_speed_us(repeat: int = 5, number: int = 20000) -> float:
    """Best time of a fixed plain-float Python loop body [µs]: this machine's speed at the moment of
    the run (the shared host's speed changes from day to day), so that figures of different days
    can be compared with each other."""
    timer = timeit.Timer("x = 0.5\nfor _ in range(10):\n    x = x * 1.0000001 + 0.25 / (x + 1.0)")
    return min(timer.repeat(repeat, number)) / number * 1e6


def emit(report: dict, json_path: str | None) -> None:
    """Print ``report`` as JSON (with this machine's ``python_speed_us`` beside it) and, with
    ``json_path``, write it there too."""
    text = json.dumps({"python_speed_us": python_speed_us(), **report}, indent=2)
    print(text)
    if json_path:
        Path(json_path).write_text(text, encoding="utf-8")


def _ratio(x: dict, y: dict, key: str, p: str) -> float:
    return x[key][p] / y[key][p]


def ab_rounds(run: Callable[[bool], dict], rounds: int, keys: tuple[str, ...] = ("wake_latency_us", "compute_us"),
              percentiles: tuple[str, ...] = ("p50", "p99")) -> dict:
    """Runs ``run(False)`` (A, the reference) and ``run(True)`` (B) ``rounds`` times each in ABBA order,
    so that a slow drift of this shared machine cancels, and compares their percentiles.

    For every ``keys`` × ``percentiles``: the B/A ratio of each round, their median, and the spread
    between identical runs (A vs A, B vs B of neighbouring rounds, as max/min ratios): an effect
    smaller than that spread is not measurable here.
    """
    runs: dict[bool, list[dict]] = {False: [], True: []}
    for r in range(rounds):
        for b in ((False, True) if r % 2 == 0 else (True, False)):
            runs[b].append(run(b))
    out: dict = {"rounds": rounds, "a": runs[False], "b": runs[True]}
    for key in keys:
        for p in percentiles:
            b_over_a = sorted(_ratio(b, a, key, p) for a, b in zip(runs[False], runs[True]))
            spread = sorted(max(_ratio(x, y, key, p), _ratio(y, x, key, p)) for side in (False, True)
                            for x, y in itertools.pairwise(runs[side]))
            out[f"{key}_{p}"] = {"b_over_a": b_over_a, "median_b_over_a": statistics.median(b_over_a),
                                 "identical_runs_spread": spread}
    return out
