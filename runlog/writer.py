"""The MCAP part writer of one process.

Chunked and zstd-compressed (level 1: the merge writes level 1 too) by ``runlog/mcap_writer.py``;
every finished chunk goes straight to the OS (no user-space buffer), so a process killed mid-run
leaves a file readable up to its last complete chunk.
Messages are JSON, encoded with orjson (a twentieth of the stdlib encoder's time; JSON encoding
was half of a message's logging cost); ``log_time`` is when the record was observed,
``publish_time`` when it was produced, both ``time.monotonic_ns()``.

Hot path: ``write`` only queues the message (a tuple append). The owner calls ``drain`` in its
idle time — after the cycle's frames are out — which encodes a bounded number of queued
messages; encoding and chunk compression therefore never sit between a SYNC and its answer.
The queue is drained completely when it grows past ``max_pending`` and at ``close``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import orjson

from runlog.live_tap import LiveTap
from runlog.mcap_writer import ChunkWriter
from runlog.schemas import LEVELS

PROFILE = "wmr-hil"
class _RawFile:
    """Unbuffered file for the MCAP writer: each write reaches the OS at once."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        return len(data)

    def flush(self) -> None:
        pass

    def tell(self) -> int:
        return os.lseek(self._fd, 0, os.SEEK_CUR)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def stamp(ns: int) -> dict[str, int]:
    """A {sec, nsec} time from nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _clean(obj: Any) -> Any:
    """JSON has no NaN/inf: they are logged as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def _as_json_type(obj: Any) -> Any:
    """orjson's ``default``: NamedTuples as arrays (numpy scalars are taken by OPT_SERIALIZE_NUMPY)."""
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


_FIRMWARE_VIEW = frozenset({"/can/frames", "/robot/pose", "/reference/pose", "/tf"})
LOG_LEVELS: dict[str, dict[str, frozenset[str]]] = {
    "full": {},
    # a campaign case that needs its verdict and summary: the firmware's own copy of the bus (the
    # analysis reads the plant's) and the Foxglove poses are left out; every figure of the summary
    # and the judge's stays
    "summary": {"firmware": _FIRMWARE_VIEW},
    # the least: no bus trace at all (the wire's timing figures and the judge's bus figures go too)
    "minimal": {"firmware": _FIRMWARE_VIEW, "plant": frozenset({"/can/frames"})},
}
# the first schema and channel id of each producer's part less one: the parts of a run never share an
# id, so that merging them copies every chunk byte for byte (runlog.reader.copy_merge renumbers
# only ids two parts share: a decompression, a rewrite and a compression of every chunk of one part)
ID_BASES = {"plant": 0, "firmware": 0x1000, "dut": 0x2000}
SKIPPED = -1
"""The channel id of a topic the log level leaves out: ``write`` and ``write_later`` drop it at once."""
REALTIME_DRAIN_BATCH = 2
"""Messages a real-time process encodes per look at the bus in its idle time: a SYNC or a TPDO that
comes meanwhile waits behind them, microseconds at most."""
LOCKSTEP_DRAIN_BATCH = 8
"""The same in lockstep (a cycle's log, about 6 of the plant's and 9 of the firmware's at the full
level): there is no deadline, and each look at an empty socket costs a failed receive."""


def drain_batch(lockstep: bool) -> int:
    """Messages a process encodes per look at the bus while it waits: :data:`LOCKSTEP_DRAIN_BATCH`
    in lockstep, else :data:`REALTIME_DRAIN_BATCH`."""
    return LOCKSTEP_DRAIN_BATCH if lockstep else REALTIME_DRAIN_BATCH


def check_log_level(level: str) -> str:
    if level not in LOG_LEVELS:
        raise ValueError(f"log level {level!r} must be one of {', '.join(LOG_LEVELS)}")
    return level


class RunLog:
    """One process's MCAP part. ``channel`` registers a topic; ``write`` adds a JSON message.
    ``level`` (:data:`LOG_LEVELS`): which of ``producer``'s topics are left out (their ``channel``
    is :data:`SKIPPED`)."""

    def __init__(self, path: str | Path, producer: str, chunk_size: int = 32 * 1024,
                 max_pending: int = 20000, tap: LiveTap | None = None, level: str = "full") -> None:
        self.path = Path(path)
        self.producer = producer
        self.level = check_log_level(level)
        self._skip = LOG_LEVELS[level].get(producer, frozenset())
        self._file = _RawFile(self.path)
        self._writer = ChunkWriter(self._file, chunk_size=chunk_size, level=1, id_base=ID_BASES.get(producer, 0))
        self._writer.start(profile=PROFILE, library=f"wmr-hil {producer}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._dumps_stdlib = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
        self.closed = False
        self._pending: list[tuple] = []
        self._max_pending = max_pending
        # a live viewer's decimated copy of what is encoded (runlog/live_tap.py); WMR_HIL_LIVE asks for one
        self.tap = tap if tap is not None else LiveTap.from_env()

    def channel(self, topic: str, schema: dict) -> int:
        """Channel id of ``topic`` (registered on first use) with the JSON Schema ``schema``."""
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        if topic in self._skip:
            return SKIPPED
        name = schema["title"]
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            self._schemas[name] = sid
        cid = self._writer.register_channel(topic, "json", sid, {"producer": self.producer})
        self._channels[topic] = cid
        self._seq[cid] = 0
        if self.tap is not None:
            self.tap.channel(cid, topic, schema)
        return cid

    def write(self, channel_id: int, log_ns: int, publish_ns: int, message: dict) -> None:
        """Queue one message (encoded later by ``drain``); ``message`` must not be mutated after."""
        if channel_id == SKIPPED:
            return
        self._pending.append((channel_id, log_ns, publish_ns, message, None))
        if len(self._pending) > self._max_pending:
            self.drain(len(self._pending))

    def write_later(self, channel_id: int, log_ns: int, publish_ns: int, fmt, *args) -> None:
        """Queue ``fmt(*args)`` — the message dict is built at drain time, off the hot path.
        ``args`` must be immutable values (floats, tuples, NamedTuples)."""
        if channel_id == SKIPPED:
            return
        self._pending.append((channel_id, log_ns, publish_ns, fmt, args))
        if len(self._pending) > self._max_pending:
            self.drain(len(self._pending))

    def drain(self, max_messages: int = 8) -> int:
        """Encode and add up to ``max_messages`` queued messages; returns how many are left."""
        pending = self._pending
        if not pending:
            return 0
        if len(pending) <= max_messages:
            batch, self._pending = pending, []
        else:
            batch = pending[:max_messages]
            del pending[:max_messages]
        # one message's encoding, inline (the loop runs some 14 times a bench cycle): NaN and inf are
        # logged as null, never lost
        dumps, seqs, add_message, tap = orjson.dumps, self._seq, self._writer.add_message, self.tap
        for channel_id, log_ns, publish_ns, message, args in batch:
            if args is not None:
                message = message(*args)
            try:
                data = dumps(message, default=_as_json_type, option=_ORJSON_OPTIONS)
            except TypeError:  # what orjson refuses (an integer beyond 64 bits, …) the stdlib encoder may take
                data = self._dumps_stdlib(_clean(message)).encode()
            seq = seqs[channel_id] = seqs[channel_id] + 1
            add_message(channel_id, log_ns, data, publish_ns, seq)
            if tap is not None:
                tap.offer(channel_id, log_ns, data)
        return len(self._pending)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def log(self, t_ns: int, level: str, message: str, topic: str = "/log") -> None:
        """A ``foxglove.Log`` event."""
        from runlog.schemas import FOXGLOVE_LOG

        cid = self.channel(topic, FOXGLOVE_LOG)
        self.write(cid, t_ns, t_ns, {"timestamp": stamp(t_ns), "level": LEVELS.get(level, 0),
                                     "message": message, "name": self.producer, "file": "", "line": 0})

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def logs(self, topic: str) -> bool:
        """Whether messages of ``topic`` are written at this level (a caller may skip building them)."""
        return topic not in self._skip

    def close(self) -> None:
        """Finish the file (summary and index). Safe to call twice."""
        if self.closed:
            return
        self.closed = True
        self.drain(len(self._pending))
        self._writer.finish()
        self._file.close()
        if self.tap is not None:
            self.tap.close()


class NullLog:
    """Logging switched off: the same interface, nothing written (for on/off measurements)."""

    path = None
    closed = False

    def channel(self, topic: str, schema: dict) -> int:
        return 0

    def logs(self, topic: str) -> bool:
        return False

    def write(self, channel_id: int, log_ns: int, publish_ns: int, message: dict) -> None:
        pass

    def write_later(self, channel_id: int, log_ns: int, publish_ns: int, fmt, *args) -> None:
        pass

    def drain(self, max_messages: int = 8) -> int:
        return 0

    pending = 0

    def log(self, t_ns: int, level: str, message: str, topic: str = "/log") -> None:
        pass

    def metadata(self, name: str, data: dict[str, str]) -> None:
        pass

    def close(self) -> None:
        self.closed = True
