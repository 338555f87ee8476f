"""Timing, jitter, latency, quantisation and bus-load analysis of a run or of a CAN log.

``wire_timing`` derives what the wire alone tells from (time, id, dlc) triples — SYNC period and
jitter, per-node TPDO response times, RPDO timing relative to the next SYNC, bus load, unknown
ids, error frames — and so works on any CiA 402 bus's candump/ASC/BLF log as well as on a run's
``/can/frames``. ``run_timing`` adds what only the firmware's cycle records know.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable
from typing import NamedTuple

from bus.bus_time import frame_bits


class WireFrame(NamedTuple):
    t_ns: int
    can_id: int
    dlc: int
    is_error: bool = False
    is_extended: bool = False


def stats(values: Iterable[float]) -> dict | None:
    v = sorted(x for x in values if x is not None and math.isfinite(x))
    if not v:
        return None
    n = len(v)
    return {"n": n, "mean": sum(v) / n, "p50": v[n // 2], "p99": v[min(n - 1, int(n * 0.99))],
            "p999": v[min(n - 1, int(n * 0.999))], "min": v[0], "max": v[-1]}


def histogram(values: list[float], bins: int = 50) -> dict:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"edges": [], "counts": []}
    lo, hi = min(v), max(v)
    width = (hi - lo) / bins or 1.0
    counts = [0] * bins
    for x in v:
        counts[min(bins - 1, int((x - lo) / width))] += 1
    return {"edges": [lo + i * width for i in range(bins + 1)], "counts": counts}


def _known(can_id: int) -> bool:
    if can_id in (0x000, 0x080):
        return True
    base, node = can_id & 0x780, can_id & 0x7F
    return base in (0x080, 0x180, 0x200, 0x580, 0x600, 0x700) and node > 0


def wire_timing(frames: list[WireFrame], bitrate: float = 1e6, window_s: float = 0.1,
                sync_period_s: float | None = None) -> dict:
    """Everything the frame time stamps say (µs figures, load as a fraction of ``bitrate``).

    ``sync_period_s``: for a lockstep run, whose wall-clock pace is not the bus's, the load is
    taken per SYNC period of that nominal length instead of per wall-clock window.
    """
    frames = sorted(frames, key=lambda f: f.t_ns)
    syncs = [f.t_ns for f in frames if f.can_id == 0x080 and not f.is_error]
    periods = [(b - a) / 1000.0 for a, b in zip(syncs, syncs[1:])]
    response: dict[int, list[float]] = defaultdict(list)
    rpdo_before_next_sync: dict[int, list[float]] = defaultdict(list)
    last_sync = None
    pending_rpdo: dict[int, int] = {}
    seen_tpdo: set[int] = set()
    unknown: dict[int, int] = defaultdict(int)
    errors = 0
    for f in frames:
        if f.is_error:
            errors += 1
            continue
        cid = f.can_id
        if cid == 0x080:
            for node, t in pending_rpdo.items():
                rpdo_before_next_sync[node].append((f.t_ns - t) / 1000.0)
            pending_rpdo.clear()
            last_sync = f.t_ns
            seen_tpdo.clear()
        elif 0x181 <= cid <= 0x1FF and last_sync is not None and cid not in seen_tpdo:
            response[cid - 0x180].append((f.t_ns - last_sync) / 1000.0)
            seen_tpdo.add(cid)
        elif 0x201 <= cid <= 0x27F:
            pending_rpdo[cid - 0x200] = f.t_ns
        if not _known(cid) or f.is_extended:
            unknown[cid] += 1
    load = {"mean": None, "max": None, "bitrate": bitrate, "windows": 0}
    if sync_period_s and len(syncs) > 2:
        per_sync, bits, started = [], 0, False
        for f in frames:
            if f.is_error:
                continue
            if f.can_id == 0x080:
                if started:
                    per_sync.append(bits / sync_period_s / bitrate)
                bits, started = 0, True
            bits += frame_bits(min(f.dlc, 8), f.is_extended)
        load = {"mean": sum(per_sync) / len(per_sync), "max": max(per_sync), "bitrate": bitrate,
                "windows": len(per_sync), "per_sync_period_s": sync_period_s}
    elif len(frames) > 1:
        t0, t1 = frames[0].t_ns, frames[-1].t_ns
        span = max(t1 - t0, 1)
        total_bits = sum(frame_bits(min(f.dlc, 8), f.is_extended) for f in frames if not f.is_error)
        w = int(window_s * 1e9)
        buckets: dict[int, int] = defaultdict(int)
        for f in frames:
            if not f.is_error:
                buckets[(f.t_ns - t0) // w] += frame_bits(min(f.dlc, 8), f.is_extended)
        n_windows = max(1, span // w)
        per_window = [buckets.get(i, 0) / window_s / bitrate for i in range(n_windows)]
        load = {"mean": total_bits / (span * 1e-9) / bitrate, "max": max(per_window), "bitrate": bitrate,
                "windows": n_windows, "window_s": window_s}
    period_stats = stats(periods)
    jitter = stats([abs(p - period_stats["p50"]) for p in periods]) if period_stats else None
    return {
        "frames": len(frames),
        "sync_period_us": period_stats,
        "sync_jitter_us": jitter,
        "tpdo_response_us": {str(n): stats(v) for n, v in sorted(response.items())},
        "rpdo_to_next_sync_us": {str(n): stats(v) for n, v in sorted(rpdo_before_next_sync.items())},
        "bus_load": load,
        "unknown_ids": {f"0x{k:03X}": n for k, n in sorted(unknown.items())},
        "error_frames": errors,
    }


def frames_from_topic(records: list[dict], source: str | None = "plant") -> list[WireFrame]:
    """WireFrames from ``/can/frames`` records; by default the plant's view (every frame on its
    bus passes it), each frame once."""
    out = []
    for r in records:
        if source is not None and r.get("source") != source:
            continue
        st = r["header"]["stamp"]
        out.append(WireFrame(st["sec"] * 1_000_000_000 + st["nsec"], r["id"], r["dlc"], r.get("is_error", False),
                             r.get("is_extended", False)))
    return out


def run_timing(topics: dict[str, list[dict]], bitrate: float = 1e6, lockstep_period_s: float | None = None) -> dict:
    """The ``timing`` object of a run: wire timing plus the firmware's own cycle accounting."""
    out = wire_timing(frames_from_topic(topics.get("/can/frames", [])), bitrate, sync_period_s=lockstep_period_s)
    cycles = topics.get("/firmware/cycle", [])
    if cycles:
        wake = [c["wake_latency_ns"] / 1000.0 for c in cycles]
        misses = [c for c in cycles if c["miss"]]
        miss_idx = [c["cycle"] for c in misses]
        clusters = sum(1 for a, b in zip([None, *miss_idx], miss_idx) if a is None or b - a > 1)
        sync_sent = [c["sync_sent_ns"] for c in cycles]
        out.update({
            "cycles": len(cycles),
            "wake_latency_us": stats(wake),
            "wake_latency_histogram_us": histogram(wake),
            "compute_us": stats([c["compute_ns"] / 1000.0 for c in cycles]),
            "deadline_misses": len(misses),
            "deadline_miss_ratio": len(misses) / len(cycles),
            "deadline_miss_clusters": clusters,
            "cycle_time_us": stats([(b - a) / 1000.0 for a, b in zip(sync_sent, sync_sent[1:])]),
            "tpdo_to_rpdo_us": stats([(c["rpdo_sent_ns"] - max(t for t in c["tpdo_rx_ns"] if t is not None)) / 1000.0
                                      for c in cycles if c["tpdo_rx_ns"] and all(c["tpdo_rx_ns"])]),
            "missing_tpdo_cycles": sum(1 for c in cycles if c["missing_tpdo"]),
        })
    truth = topics.get("/plant/truth", [])
    lat = [r["actuation_latency_us"] for r in truth if r.get("actuation_latency_us") is not None]
    if lat:
        out["sample_to_actuation_us"] = stats(lat)
    spread = [(r["sample_time_ns"] - r["sync_arrival_ns"]) / 1000.0 for r in truth if r.get("sync_arrival_ns")]
    if spread:
        out["latch_after_sync_arrival_us"] = stats(spread)
    state = topics.get("/controller/state", [])
    if state:
        q = [abs(a - b) for s in state for a, b in zip(s["tau"], s["tau_q"])]
        out["torque_quantisation_nm"] = {"rms": math.sqrt(sum(x * x for x in q) / len(q)), "max": max(q)}
        out.update(_estimation_and_latency(state, truth, cycles))
    return out


def _rms(values: list[float]) -> float | None:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None


def _pearson(a: list[float], b: list[float]) -> float | None:
    n = len(a)
    if n < 3:
        return None
    ma, mb = sum(a) / n, sum(b) / n
    cov = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    va, vb = sum((x - ma) ** 2 for x in a), sum((y - mb) ** 2 for y in b)
    return cov / math.sqrt(va * vb) if va > 0 and vb > 0 else None


def _estimation_and_latency(state: list[dict], truth: list[dict], cycles: list[dict]) -> dict:
    """Velocity-estimate error against the truth (what the encoder resolution costs) and how the
    tracking error correlates with the cycle's latency."""
    by_t = {round(r["t"] * 1e6): r for r in truth}
    dv, dw, err, lat = [], [], [], []
    ages = [c.get("sample_age_us") for c in cycles if c.get("miss") is not None]
    running_ages = ages[-len(state):] if len(ages) >= len(state) else [None] * len(state)
    for s, age in zip(state, running_ages):
        tr = by_t.get(round(s["t"] * 1e6))
        if tr is None:
            continue
        dv.append(s["velocity"][0] - tr["v"])
        dw.append(s["velocity"][1] - tr["omega"])
        e = math.sqrt(sum(x * x for x in s["e"]))
        if age is not None:
            err.append(e)
            lat.append(age)
    out = {"velocity_estimate_error": {"v_rms_m_s": _rms(dv), "omega_rms_rad_s": _rms(dw), "samples": len(dv)}}
    if err:
        out["tracking_error_vs_latency"] = {"pearson_r": _pearson(err, lat), "samples": len(err)}
    return out
