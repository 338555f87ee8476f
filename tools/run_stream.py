"""A run's MCAP read once, chunk by chunk, into the streaming timing accumulator; the few records
the tracking metrics need are kept (slimmed to the fields ``result_from_topics`` reads) while the
run is short enough.

Only the topics the report needs are JSON-decoded (orjson); the others are skipped by channel id
inside each decompressed chunk (:mod:`tools.mcap_stream`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import orjson

from tools.analysis import RUN_TOPICS, RunTiming
from tools.mcap_stream import McapStream

METRICS_TOPICS = ("/controller/state", "/plant/truth", "/reference")
METRICS_MAX_SAMPLES = 30_000   # controller samples kept for the tracking metrics (30 s at 1 kHz: ~60 MB)
_SLIM = {"/controller/state": ("t", "v_c", "k", "f_hat", "tau", "tau_q", "velocity"),
         "/plant/truth": ("t", "x", "y", "theta", "v", "omega", "delta"),
         "/reference": ("t", "x", "y", "theta")}


_FIRMWARE_COPY = b'"source":"firmware"'   # as the run logger (orjson) writes it; others are decoded and filtered


@dataclass
class RunRead:
    path: Path
    timing: RunTiming
    counts: dict[str, int]
    metadata: dict[str, dict[str, str]]
    complete: bool
    error: str | None
    metrics_topics: dict[str, list[dict]] | None = field(default=None)
    metrics_skipped: str | None = None

    def meta(self) -> dict[str, str]:
        """Metadata flattened as ``name.key``, as the writers' ``metadata`` calls name them."""
        return {f"{name}.{k}": v for name, d in self.metadata.items() for k, v in d.items()}


def lockstep_period(meta: dict[str, str]) -> float | None:
    rate = float(meta.get("firmware.rate_hz", 0) or 0)
    return 1.0 / rate if meta.get("firmware.mode") == "lockstep" and rate else None


def read_run(path: str | Path, bitrate: float = 1e6, lockstep_period_s: float | None = None,
             window_s: float = 1.0, t_from_s: float | None = None, t_to_s: float | None = None,
             metrics: bool = False, period_from_metadata: bool = False) -> RunRead:
    """Stream ``path`` into a :class:`RunTiming`. ``period_from_metadata``: take the lockstep period
    from the run's metadata (``firmware.mode``/``rate_hz``) instead of ``lockstep_period_s``.
    ``metrics``: also keep the records ``result_from_topics`` needs, up to ``METRICS_MAX_SAMPLES``."""
    wanted = set(RUN_TOPICS) | (set(METRICS_TOPICS) if metrics else set())
    stream = McapStream(path, wanted)
    timing: RunTiming | None = None
    kept: dict[str, list[dict]] | None = {t: [] for t in METRICS_TOPICS} if metrics else None
    skipped = None
    loads = orjson.loads
    for chunk in stream:
        if timing is None:
            period = lockstep_period_s
            if period_from_metadata:
                period = lockstep_period({f"{n}.{k}": v for n, d in stream.metadata.items() for k, v in d.items()})
            timing = RunTiming(bitrate, period, window_s, t_from_s, t_to_s)
        for topic, items in chunk.items():
            datas = [d for _, d in items]
            if topic == "/can/frames":   # the firmware's copy of each frame is not analysed: not decoded
                datas = [d for d in datas if _FIRMWARE_COPY not in d]
            try:   # the chunk's messages as one JSON array: one call instead of one per message
                recs = loads(b"[" + b",".join(datas) + b"]")
            except orjson.JSONDecodeError:
                recs = []
                for data in datas:
                    try:
                        recs.append(loads(data))
                    except orjson.JSONDecodeError:
                        continue   # a message that is not JSON is skipped, not fatal
            if topic in _SLIM and kept is not None:
                keys = _SLIM[topic]
                kept[topic].extend({k: r[k] for k in keys if k in r} for r in recs)
                if len(kept["/controller/state"]) > METRICS_MAX_SAMPLES:
                    skipped = (f"tracking metrics skipped: more than {METRICS_MAX_SAMPLES} controller samples "
                               "(kept in bounded memory only up to that; the bench computes them at the end of a run)")
                    kept = None
                    stream.wanted = {c: t for c, t in stream.wanted.items() if t in RUN_TOPICS}
            if topic in RUN_TOPICS:
                timing.add(topic, recs)
    if timing is None:
        timing = RunTiming(bitrate, lockstep_period_s, window_s, t_from_s, t_to_s)
    timing.finish()
    return RunRead(Path(path), timing, stream.counts, stream.metadata, stream.complete, stream.error, kept, skipped)
