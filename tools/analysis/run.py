"""A run's MCAP (one merged file, or the two part files) read once, chunk by chunk in time order
(:mod:`tools.analysis.formats.mcap`), into the streaming timing accumulator and, if asked, the streaming
tracking metrics (:class:`tools.analysis.series.TrackingJoin` → :class:`tools.tracking.metrics.MetricsStream`):
the whole run in bounded memory, however long.

Only the topics the report needs are JSON-decoded (orjson); the others are skipped by channel id
inside each decompressed chunk, and a chunk whose message indexes name none of them is not read.
:func:`post_run` is the bench's own post-run analysis (timing + metrics + the few small topics its
summary lists) on the same code path as ``wmr-hil analyze``.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import orjson

from tools.analysis.formats.mcap import McapFiles
from tools.analysis.late import fault_streak as fault_streak  # the bench's summary: re-exported here
from tools.analysis.late import host_made as host_made
from tools.analysis.late import streak_line as streak_line
from tools.analysis.timing import RUN_TOPICS, RunTiming

METRICS_TOPICS = ("/controller/state", "/plant/truth", "/reference")
SUMMARY_TOPICS = ("/plant/log", "/firmware/log", "/plant/injection")   # small topics the bench's summary lists

_FIRMWARE_COPY = b'"source":"firmware"'   # as the run logger (orjson) writes it; others are decoded and filtered
FEED_BLOCK = 16_384   # messages gathered before they are decoded and fed (memory: a few MB)


def _plant_frames(topic: str, first: bytes) -> bool:
    """A ``/can/frames`` channel whose first message is the firmware's copy is the firmware's
    (each process logs through its own channel): not read at all."""
    return topic != "/can/frames" or _FIRMWARE_COPY not in first


@dataclass
class RunRead:
    path: Path
    timing: RunTiming
    counts: dict[str, int]
    metadata: dict[str, dict[str, str]]
    complete: bool
    error: str | None
    metrics: dict | None = None                 # compute_metrics' dict, or {"error": why}
    topics: dict[str, list[dict]] = field(default_factory=dict)   # the ``keep_topics`` records

    def meta(self) -> dict[str, str]:
        """Metadata flattened as ``name.key``, as the writers' ``metadata`` calls name them."""
        return {f"{name}.{k}": v for name, d in self.metadata.items() for k, v in d.items()}


def lockstep_period(meta: dict[str, str]) -> float | None:
    rate = float(meta.get("firmware.rate_hz", 0) or 0)
    return 1.0 / rate if meta.get("firmware.mode") == "lockstep" and rate else None


def _frame_schema():
    import pyarrow as pa

    return pa.schema([("header", pa.struct([("stamp", pa.struct([("sec", pa.int64()), ("nsec", pa.int64())])),
                                            ("frame_id", pa.string())])),
                      ("id", pa.int64()), ("dlc", pa.int64()), ("is_rtr", pa.bool_()), ("is_extended", pa.bool_()),
                      ("is_error", pa.bool_()), ("source", pa.string()), ("direction", pa.string()),
                      ("kernel_rx_ns", pa.int64()), ("held_ns", pa.int64())])


def _frame_table(items: list[tuple[int, bytes]]):
    """``/can/frames`` messages parsed by pyarrow's JSON reader into the columns the timing needs
    (C++, no Python object per frame); None if the block is not one JSON object per message."""
    import pyarrow as pa
    import pyarrow.json as pj

    buf = b"\n".join([d for _, d in items])
    if buf.count(b"\n") != len(items) - 1:   # a message with a newline inside: not one line each
        return None
    try:
        return pj.read_json(pa.py_buffer(buf),
                            read_options=pj.ReadOptions(use_threads=False, block_size=1 << 26),
                            parse_options=pj.ParseOptions(explicit_schema=_frame_schema(),
                                                          unexpected_field_behavior="ignore"))
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None


def _decode(items: list[tuple[int, bytes]], topic: str) -> list[dict]:
    datas = [d for _, d in items]
    if topic == "/can/frames":   # the firmware's copy of each frame is not analysed: not decoded
        datas = [d for d in datas if _FIRMWARE_COPY not in d]
    try:   # the chunk's messages as one JSON array: one call instead of one per message
        return orjson.loads(b"[" + b",".join(datas) + b"]")
    except orjson.JSONDecodeError:
        recs = []
        for data in datas:
            try:
                recs.append(orjson.loads(data))
            except orjson.JSONDecodeError:
                continue   # a message that is not JSON is skipped, not fatal
        return recs


@contextmanager
def collector_paused() -> Iterator[None]:
    """The cyclic garbage collector off for the duration (then back as it was). A run is streamed
    into short-lived, acyclic containers (decoded records, tuples, lists) that reference counting
    frees; the collector's passes over them found next to nothing and took a fifth of the CPU time
    of ``wmr-hil analyze`` on a 300 s run (24.9 s with them, 17.9 s without; 1166 cyclic objects
    left at the end, peak RSS the same)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


@collector_paused()
def read_run(path: str | Path | Sequence[str | Path], bitrate: float = 1e6, lockstep_period_s: float | None = None,
             window_s: float = 1.0, t_from_s: float | None = None, t_to_s: float | None = None,
             metrics: bool = False, period_from_metadata: bool = False, scenario=None,
             keep_topics: Sequence[str] = (), judge=None) -> RunRead:
    """Stream ``path`` (a file, or a list of part files read as one) into a :class:`RunTiming`.
    ``period_from_metadata``: take the lockstep period from the run's metadata
    (``firmware.mode``/``rate_hz``) instead of ``lockstep_period_s``. ``metrics``: also the tracking
    metrics over the whole run (``scenario``'s nominal model for F = M̄ V̇_c + δ; default: the
    paper's). ``keep_topics``: topics whose records are returned whole (small ones only). ``judge``:
    also fed the plant's frames and its ``judge.TOPICS`` (:class:`tools.judge.plant_view.PlantJudge`)."""
    from tools.analysis.series import TrackingJoin
    from tools.scenario import Scenario
    from tools.tracking.metrics import MetricsStream

    paths = [path] if isinstance(path, (str, Path)) else list(path)
    judge_topics = set(judge.TOPICS) if judge is not None else set()
    wanted = set(RUN_TOPICS) | (set(METRICS_TOPICS) if metrics else set()) | set(keep_topics) | judge_topics
    stream = McapFiles(paths, wanted, keep_channel=_plant_frames)
    timing: RunTiming | None = None
    join = acc = None
    if metrics:
        model = (scenario or Scenario()).model
        acc = MetricsStream(model.mass, model.inertia)
        join = TrackingJoin(acc.add)
    kept: dict[str, list[dict]] = {t: [] for t in keep_topics}
    pending: dict[str, list[tuple[int, bytes]]] = {}
    n_pending = 0

    def feed() -> None:
        for topic, items in pending.items():
            if topic == "/can/frames" and topic not in kept:
                tb = _frame_table(items)
                if tb is not None:
                    timing.add_frame_table(tb)
                    if judge is not None:
                        judge.add_frame_table(tb)
                    continue
            recs = _decode(items, topic)
            if judge is not None and topic == "/can/frames":
                judge.add_frame_records(recs)
            if topic in judge_topics:
                judge.add(topic, recs)
            if join is not None and topic in METRICS_TOPICS:
                join.add(topic, recs)
            if topic in kept:
                kept[topic].extend(recs)
            if topic in RUN_TOPICS:
                timing.add(topic, recs)
        pending.clear()

    for chunk in stream:   # gathered over chunks (small ones: 32 kB), decoded and fed in blocks
        if timing is None:
            period = lockstep_period_s
            if period_from_metadata:
                period = lockstep_period({f"{n}.{k}": v for n, d in stream.metadata.items() for k, v in d.items()})
            timing = RunTiming(bitrate, period, window_s, t_from_s, t_to_s)
        for topic, items in chunk.items():
            pending.setdefault(topic, []).extend(items)
            n_pending += len(items)
        if n_pending >= FEED_BLOCK:
            feed()
            n_pending = 0
    if pending:
        feed()
    if timing is None:
        timing = RunTiming(bitrate, lockstep_period_s, window_s, t_from_s, t_to_s)
    timing.finish()
    result = None
    if join is not None:
        try:
            join.finish()
            result = acc.finish()
        except ValueError as exc:
            result = {"error": str(exc)}
    return RunRead(Path(paths[0]) if paths else Path(), timing, stream.counts, stream.metadata, stream.complete,
                   stream.error, result, kept)


def post_run(paths: Sequence[str | Path], scenario=None, bitrate: float = 1e6,
             lockstep_period_s: float | None = None, judge=None, metrics: bool = True,
             stall_budget_ns: float | None = None, tpdo_budget_ns: float | None = None
             ) -> tuple[dict, dict, dict[str, list[dict]]]:
    """The bench's post-run analysis of a run's MCAP files (its two part files, or one merged
    ``run.mcap``): ``(timing, metrics, topics)`` — the ``timing`` object, the tracking metrics
    (``compute_metrics``' dict, or ``{"error": why}``) and the records of :data:`SUMMARY_TOPICS`.
    Files that do not exist are left out (no readable part: an empty timing report). ``judge``: fed
    on the same read (:func:`read_run`); ``metrics=False``: no firmware-side metrics (a run without
    the built-in firmware's records), ``{}``. ``stall_budget_ns``: the timing also counts the host's
    stalls past it (``host_stalls``, :meth:`tools.analysis.timing.RunTiming.stalls`);
    ``tpdo_budget_ns`` (the firmware's TPDO wait after its SYNC): the late TPDOs the bus model alone
    would have had within it (``late_streaks.late_tpdos.host_late``)."""
    from tools.analysis.timing import run_timing

    existing = [Path(p) for p in paths if Path(p).exists()]
    if not existing:
        return (run_timing({}, bitrate, lockstep_period_s),
                {"error": "the run has no /plant/truth messages: cannot compute tracking metrics"},
                {t: [] for t in SUMMARY_TOPICS})
    run = read_run(existing, bitrate, lockstep_period_s, metrics=metrics, scenario=scenario,
                   keep_topics=SUMMARY_TOPICS, judge=judge)
    run.timing.stall_budget_ns = stall_budget_ns
    run.timing.tpdo_budget_ns = tpdo_budget_ns
    timing = run.timing.report()
    if stall_budget_ns is not None:
        timing["host_stalls"] = run.timing.stalls(stall_budget_ns)
    return timing, run.metrics if metrics else {}, run.topics
