"""Which dotted paths of the ``wmr-hil bench`` summary hold numbers, known without running a bench.

- ``metrics.*`` is taken from ``tools.tracking.metrics.compute_metrics`` itself, on a 10 ms in-process
  simulation (under 5 ms): the bench's ``metrics`` object is that function's result on the run, so
  the set cannot drift from the code.
- ``plant_view.*`` (the plant-side judge, :mod:`tools.judge.plant_view`) and ``dut.*`` are a static
  list kept here too, its tracking keys :data:`tools.judge.plant_view.METRIC_KEYS`.
- ``timing.*``, ``firmware.*``, ``plant.*`` are a static list kept here: ``run_timing``'s keys depend
  on which topics a run logged (an empty run yields only the wire figures), and the processes'
  summaries exist only at their end. ``tests/test_campaign.py`` checks this list against the summary
  of a real bench run, so a key added to the summary without being added here fails a test.
"""

from __future__ import annotations

from functools import cache

STATS = {"n": "num", "mean": "num", "p50": "num", "p99": "num", "p999": "num", "min": "num", "max": "num"}
NODE = "*"  # any drive node id
# tools.analysis.late.LEG_NAMES (tests/test_late_streaks.py holds them equal)
LEG_NAMES = {"sync_transport": "SYNC transport", "injected_delay": "injected delay",
             "plant_wake_up": "plant wake-up", "plant_compute": "plant compute",
             "transport": "transport", "firmware_read": "firmware read"}

TIMING = {
    "frames": "num", "error_frames": "num", "cycles": "num",
    "sync_period_us": STATS, "sync_jitter_us": STATS,
    "tpdo_response_us": {NODE: STATS}, "rpdo_to_next_sync_us": {NODE: STATS},
    "bus_load": {"mean": "num", "max": "num", "bitrate": "num", "windows": "num", "per_sync_period_s": "num"},
    "wake_latency_us": STATS, "compute_us": STATS, "cycle_time_us": STATS, "tpdo_to_rpdo_us": STATS,
    "sample_to_actuation_us": STATS, "latch_after_sync_arrival_us": STATS,
    "deadline_misses": "num", "deadline_miss_ratio": "num", "deadline_miss_clusters": "num",
    "missing_tpdo_cycles": "num",
    "torque_quantisation_nm": {"rms": "num", "max": "num"},
    "velocity_estimate_error": {"v_rms_m_s": "num", "omega_rms_rad_s": "num", "samples": "num"},
    "tracking_error_vs_latency": {"pearson_r": "num", "samples": "num"},
    "real_time_factor": "num",
    "bus_load_model": {"bitrate": "num", "cyclic_fraction": "num", "cyclic_fraction_worst_stuffing": "num"},
    "frame_kinds": {k: "num" for k in ("data", "fd", "remote", "error", "extended")},
    "late_tpdos": "num", "missing_tpdos": "num", "out_of_order_frames": "num",
    "events": {k: "num" for k in ("emcy", "nmt", "bootup")},
    "percentile_error": {"linear_us": "num", "relative_above_65536_us": "num"},
    "gaps": {k: "num" for k in ("count", "length_p50_us", "length_max_us", "cycles_predicted")},
    "late_streaks": {   # real time only (tools/analysis/late.py); the listed streaks are not paths
        "count": "num", "late_cycles": "num", "listed": "num", "late_cycles_by_drive": {NODE: "num"},
        "by_dominant_leg": {name: "num" for name in LEG_NAMES.values()},
        "longest": {k: "num" for k in ("drive", "cycle", "t_s", "cycles", "length_ms", "late_tpdos")},
        "late_tpdos": {"count": "num", "by_leg": {name: "num" for name in LEG_NAMES.values()},
                       "legs_us": {leg: {k: "num" for k in ("n", "p50", "p99", "max")} for leg in LEG_NAMES}}},
}
FIRMWARE = {
    "exit_status": "num", "t": "num", "cycles": "num", "misses": "num", "skipped": "num", "missing_tpdo": "num",
    "stale_tpdo": "num", "predicted": "num", "late_tpdo": "num", "latch_relearn": "num", "emcy": "num",
    "malformed": "num", "unknown_id": "num", "echo": "num", "fault_cycle": "num",
    "tpdo_wait_timeouts": "num", "tpdo_waits_ended_by_notice": "num", "other_pdo": "num",
    "lockstep_notices": {"received": "num", "malformed": "num"},
    "wake_latency_us": {k: "num" for k in ("p50", "p99", "p999", "max")},
    "compute_us": {k: "num" for k in ("p50", "p99", "p999", "max")},
    "gaps": {k: "num" for k in ("count", "cycles_predicted", "max_us", "window_ms")},
    "late_only_cycles": {NODE: "num"},
    "cpu_s": {"user": "num", "system": "num"},
}
PLANT = {
    "exit_status": "num", "syncs": "num", "physics_time_s": "num", "frames_rx": "num", "frames_tx": "num",
    "unknown_id": "num", "malformed": "num", "echo": "num", "spin_rx": "num",
    "lockstep_notices": {"sent": "num", "failed": "num"},
    "drives": {NODE: {k: "num" for k in ("nmt", "malformed", "rejected", "watchdog_trips", "saturated")}},
    "scaling": {"counts_per_motor_rev": "num", "gear_ratio": "num"},
    "cpu_s": {"user": "num", "system": "num"},
}


PLANT_VIEW_STATS = {k: "num" for k in ("mean", "p50", "p99", "max", "std")}


def plant_view_tree(metrics: dict) -> dict:
    from tools.judge.plant_view import METRIC_KEYS, TIMED_INJECTIONS

    return {"metrics": {k: v for k, v in metrics.items() if k in METRIC_KEYS},
            "time_zero_s": "num", "truth_records": "num", "cycles": "num", "sync_period_us": PLANT_VIEW_STATS,
            "rpdo_after_sync_us": {NODE: {k: "num" for k in ("p50", "p99", "max")}},
            "cycles_without_rpdo": "num", "torque_outside_operation_enabled": "num",
            "time_to_safe_state_ms": {k: {"t_s": "num", "ms": "num"} for k in TIMED_INJECTIONS}}


DUT = {"exit_status": "num", "operation_enabled_s": "num"}
HOST = {k: "num" for k in ("period_us", "stall_budget_us", "firmware_wake_stalls", "firmware_wake_max_us",
                           "plant_latch_stalls", "plant_latch_max_us")}


@cache
def metric_shapes() -> dict:
    """``metrics`` keys → "num" or ("list", length), from compute_metrics on a 10 ms simulation."""
    from tools.scenario import scenario_from_dict
    from tools.tracking.metrics import compute_metrics
    from tools.tracking.simulation import run_simulation

    m = compute_metrics(run_simulation(scenario_from_dict({"simulation": {"duration": 0.01}})))
    return {k: ("list", len(v)) if isinstance(v, list) else "num" for k, v in m.items()}


def known_tree() -> dict:
    metrics = {k: "num" if s == "num" else {str(i): "num" for i in range(s[1])} for k, s in metric_shapes().items()}
    return {"metrics": metrics, "timing": TIMING, "firmware": FIRMWARE, "plant": PLANT, "wall_time_s": "num",
            "plant_view": plant_view_tree(metrics), "dut": DUT, "host": HOST,
            "cpu_s": {k: "num" for k in ("plant", "firmware", "launcher", "total")}}


def check_metric_path(path: str) -> str | None:
    """None if ``path`` names a number of the summary, else why not (with what is known there)."""
    node: object = known_tree()
    done: list[str] = []
    for key in path.split("."):
        if not isinstance(node, dict):
            return f"{'.'.join(done)} is a number; nothing below it"
        if key in node:
            node = node[key]
        elif NODE in node and key.isdigit():
            node = node[NODE]
        else:
            known = ", ".join(sorted(k if k != NODE else "<node id>" for k in node))
            where = ".".join(done) or "the summary"
            return f"{key!r} is not in {where} (known: {known})"
        done.append(key)
    if node != "num":
        return f"{path} is not a number; name one of its keys ({', '.join(sorted(node))})"
    return None


def lookup(summary: dict, path: str) -> float | None:
    """The number at ``path`` in a summary (list elements by index), or None where the run has none."""
    node: object = summary
    for key in path.split("."):
        if isinstance(node, dict):
            node = node.get(key)
        elif isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node = node[int(key)]
        else:
            return None
        if node is None:
            return None
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        return None
    return float(node)


def numeric_leaves(doc: object, prefix: str = "") -> dict[str, float]:
    """Every number in ``doc`` by dotted path (lists by index; histograms skipped)."""
    out: dict[str, float] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            if k.endswith("_histogram_us"):
                continue
            out.update(numeric_leaves(v, f"{prefix}{k}."))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.update(numeric_leaves(v, f"{prefix}{i}."))
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        out[prefix[:-1]] = float(doc)
    return out
