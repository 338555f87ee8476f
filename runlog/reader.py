"""Reading MCAP parts and runs back (the writer is ``runlog.writer``); merging the parts into one ``run.mcap``.

Parts are read sequentially (``StreamReader``), so a part whose writer was killed is read up to
its last complete record — with chunked writing, its last complete chunk — and says so.

Merging (``merge_files``): parts that were closed properly and whose schema and channel ids do not
collide (each producer numbers them from its own base, ``runlog.writer.ID_BASE``) are merged by
copying every compressed chunk with its message indexes byte for byte and writing a new summary
(schemas, channels, statistics, chunk and metadata indexes, with the new offsets) — no message is
decoded. The merged file's chunks are in the order of their first message's log time; the chunks of
the two parts overlap in time (each chunk is in log-time order within itself), as MCAP allows:
readers in log-time order use the chunk indexes (mcap's ``make_reader(...).iter_messages()``),
readers in file order see each part's messages in its own order. A part that is cut off or damaged
is read record by record and everything is re-encoded in log-time order (``merge_parts``).
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader
from mcap.summary import Summary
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


MAGIC = b"\x89MCAP0\r\n"


@dataclass
class _Closed:
    """A part closed properly: its bytes and its summary section."""

    path: Path
    data: bytes
    summary: Summary


def _closed_part(path: Path) -> _Closed | None:
    """The part with its summary if it was closed properly and can be copied chunk by chunk, else None."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    if not (data.startswith(MAGIC) and data.endswith(MAGIC)):
        return None
    try:
        summary = SeekingReader(io.BytesIO(data)).get_summary()
    except Exception:  # no footer, a bad summary: the slow path reads what it can
        return None
    if summary is None or summary.statistics is None or summary.attachment_indexes:
        return None
    if summary.statistics.chunk_count != len(summary.chunk_indexes):
        return None
    for ci in summary.chunk_indexes:  # the message indexes follow their chunk (as mcap's writer puts them)
        offsets = ci.message_index_offsets.values()
        if offsets and min(offsets) != ci.chunk_start_offset + ci.chunk_length:
            return None
        if ci.chunk_start_offset + ci.chunk_length + ci.message_index_length > len(data):
            return None
    return _Closed(path, data, summary)


def copy_merge(paths: list[Path], out: str | Path) -> dict | None:
    """Merge closed parts without decoding a message (module docstring); None when some part is not
    closed properly or two parts share a schema or channel id (then ``merge_parts`` must do it)."""
    closed = [_closed_part(Path(p)) for p in paths]
    if any(c is None for c in closed):
        return None
    schema_ids = [sid for c in closed for sid in c.summary.schemas]
    channel_ids = [cid for c in closed for cid in c.summary.channels]
    if len(set(schema_ids)) != len(schema_ids) or len(set(channel_ids)) != len(channel_ids):
        return None
    body = RecordBuilder()
    Header(profile="wmr-hil", library="wmr-hil merge").write(body)
    head = MAGIC + body.end()
    blocks = sorted(((ci.message_start_time, k, ci) for k, c in enumerate(closed) for ci in c.summary.chunk_indexes),
                    key=lambda e: (e[0], e[1]))
    pieces, pos = [head], len(head)
    chunk_indexes = []
    for _, k, ci in blocks:
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
        pieces.append(closed[k].data[start:end])
        delta = pos - start
        chunk_indexes.append(ChunkIndex(
            message_start_time=ci.message_start_time, message_end_time=ci.message_end_time,
            chunk_start_offset=pos, chunk_length=ci.chunk_length,
            message_index_offsets={cid: off + delta for cid, off in ci.message_index_offsets.items()},
            message_index_length=ci.message_index_length, compression=ci.compression,
            compressed_size=ci.compressed_size, uncompressed_size=ci.uncompressed_size))
        pos = end + delta
    metadata_indexes = []
    for c in closed:
        for mi in c.summary.metadata_indexes:
            pieces.append(c.data[mi.offset:mi.offset + mi.length])
            metadata_indexes.append(MetadataIndex(offset=pos, length=mi.length, name=mi.name))
            pos += mi.length
    body = RecordBuilder()
    DataEnd(data_section_crc=0).write(body)
    data_end = body.end()
    pieces.append(data_end)
    summary_start = pos + len(data_end)
    stats = [c.summary.statistics for c in closed]
    with_messages = [s for s in stats if s.message_count]
    counts: dict[int, int] = {}
    for st in stats:
        counts.update(st.channel_message_counts)
    merged_stats = Statistics(
        message_count=sum(s.message_count for s in stats), schema_count=sum(s.schema_count for s in stats),
        channel_count=sum(s.channel_count for s in stats), attachment_count=0,
        metadata_count=sum(s.metadata_count for s in stats), chunk_count=len(chunk_indexes),
        message_start_time=min((s.message_start_time for s in with_messages), default=0),
        message_end_time=max((s.message_end_time for s in with_messages), default=0),
        channel_message_counts=counts)
    summary, offsets = RecordBuilder(), []
    groups = [(Opcode.SCHEMA, [s for c in closed for s in c.summary.schemas.values()]),
              (Opcode.CHANNEL, [ch for c in closed for ch in c.summary.channels.values()]),
              (Opcode.STATISTICS, [merged_stats]), (Opcode.CHUNK_INDEX, chunk_indexes),
              (Opcode.METADATA_INDEX, metadata_indexes)]
    for opcode, records in groups:
        if records:
            start = summary.count
            for r in records:
                r.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))
    summary_offset_start = summary_start + summary.count
    for o in offsets:
        o.write(summary)
    summary_data = summary.end()
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start),
                     zlib.crc32(summary_data))
    tail = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(tail)
    pieces += [summary_data, tail.end(), MAGIC]
    with open(out, "wb") as fh:
        fh.writelines(pieces)
    return {"messages": merged_stats.message_count, "copied_chunks": len(chunk_indexes),
            "parts": {c.path.name: {"complete": True, "error": None, "messages": s.message_count}
                      for c, s in zip(closed, stats)}}


_MSG_INDEX = struct.Struct("<HI")        # message index: channel id, byte length of its (log time, offset) pairs
_CHUNK_HEAD = struct.Struct("<QQQI")     # chunk: start time, end time, uncompressed size, uncompressed crc


def indexed_topics(path: str | Path, topics: set[str]) -> dict[str, list[bytes]] | None:
    """The raw JSON of every message of ``topics`` in a closed, indexed MCAP file, log-time ordered
    per topic; None when the file has no summary or message indexes (read it with ``read_topics``).

    Only the chunks holding those topics are decompressed, and only their messages are sliced out,
    found through the message indexes — the other topics' messages are never walked."""
    try:
        data = Path(path).read_bytes()
        summary = SeekingReader(io.BytesIO(data)).get_summary()
    except Exception:
        return None
    if summary is None or not summary.chunk_indexes:
        return None
    wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
    found: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    for ci in summary.chunk_indexes:
        cids = [cid for cid in ci.message_index_offsets if cid in wanted]
        if not cids:
            continue
        if ci.compression not in ("zstd", ""):
            return None
        pos = ci.chunk_start_offset + 9 + _CHUNK_HEAD.size
        n = struct.unpack_from("<I", data, pos)[0]
        pos += 4 + n  # the compression's name
        size = struct.unpack_from("<Q", data, pos)[0]
        raw = data[pos + 8:pos + 8 + size]
        if ci.compression == "zstd":
            import zstandard

            raw = zstandard.ZstdDecompressor().decompress(raw, max_output_size=ci.uncompressed_size)
        for cid in cids:
            at = ci.message_index_offsets[cid] + 9
            _, nbytes = _MSG_INDEX.unpack_from(data, at)
            start = at + _MSG_INDEX.size
            out = found[wanted[cid]]
            for log_time, off in struct.iter_unpack("<QQ", data[start:start + nbytes]):
                length = struct.unpack_from("<Q", raw, off + 1)[0]
                out.append((log_time, raw[off + 31:off + 9 + length]))
    result = {}
    for topic, items in found.items():
        items.sort(key=lambda e: e[0])
        result[topic] = [d for _, d in items]
    return result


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
