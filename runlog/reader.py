"""Reading MCAP parts and runs back (the writer is ``runlog.writer``); merging the parts into one ``run.mcap``.

Parts are read sequentially (``StreamReader``), so a part whose writer was killed is read up to
its last complete record — with chunked writing, its last complete chunk — and says so.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from wmr_hil_errors import WmrHilError


class RunFileError(WmrHilError, ValueError):
    """A file that is not a readable MCAP run; the message says what is wrong in one line."""


@dataclass
class Part:
    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    complete: bool = False
    error: str | None = None


def read_part(path: str | Path) -> Part:
    """Every record of an MCAP file that can be read; ``complete`` False for a cut-off file."""
    p = Path(path)
    if not p.exists():
        raise RunFileError(f"{p}: no such file")
    with open(p, "rb") as fh:
        if fh.read(8) != b"\x89MCAP0\r\n":
            raise RunFileError(f"{p}: not an MCAP file (bad magic)")
        fh.seek(0)
        part = Part(p)
        try:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Message):
                    part.messages.append(rec)
                elif isinstance(rec, Channel):
                    part.channels[rec.id] = rec
                elif isinstance(rec, Schema):
                    part.schemas[rec.id] = rec
                elif isinstance(rec, Metadata):
                    part.metadata.append(rec)
            part.complete = True
        except Exception as exc:  # a cut-off or damaged file: keep what was read
            part.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    part.messages = [m for m in part.messages if m.channel_id in part.channels]
    return part


def merge_parts(parts: list[Part], out: str | Path) -> dict:
    """Write all messages of ``parts`` to ``out`` in log-time order (chunked, zstd)."""
    with open(out, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="wmr-hil", library="wmr-hil merge")
        merged = []
        for part in parts:
            schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in part.schemas.items()}
            chan_ids = {cid: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                                dict(c.metadata)) for cid, c in part.channels.items()}
            merged += [(m.log_time, chan_ids[m.channel_id], m) for m in part.messages]
            for md in part.metadata:
                w.add_metadata(md.name, dict(md.metadata))
        merged.sort(key=lambda e: e[0])
        for _, cid, m in merged:
            w.add_message(cid, m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return {"messages": len(merged), "parts": {str(p.path.name): {"complete": p.complete, "error": p.error,
                                                                   "messages": len(p.messages)} for p in parts}}


def read_topics(path: str | Path, topics: set[str] | None = None) -> tuple[dict[str, list[dict]], Part]:
    """JSON messages by topic (all topics, or ``topics``), log-time ordered, and the part read."""
    part = read_part(path)
    return topics_of_parts([part], topics), part


def topics_of_parts(parts: list[Part], topics: set[str] | None = None) -> dict[str, list[dict]]:
    """JSON messages by topic of ``parts`` read already (all topics, or ``topics``), log-time ordered
    across the parts — what :func:`read_topics` gives of their merge, without reading it again."""
    out: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    for part in parts:
        for m in part.messages:
            topic = part.channels[m.channel_id].topic
            if topics is None or topic in topics:
                try:
                    out[topic].append((m.log_time, json.loads(m.data)))
                except (ValueError, UnicodeDecodeError):
                    continue  # a message that is not JSON is skipped, not fatal
    return {t: [d for _, d in sorted(v, key=lambda e: e[0])] for t, v in out.items()}
