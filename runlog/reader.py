"""Reading MCAP parts and runs back (the writer is ``runlog.writer``); merging the parts into one ``run.mcap``.

Parts are read sequentially (``StreamReader``), so a part whose writer was killed is read up to
its last complete record — with chunked writing, its last complete chunk — and says so.

Merging (``copy_merge``): parts that were closed properly are merged chunk by chunk under a new
summary (schemas, channels, statistics, chunk and metadata indexes, with the new offsets) — no
message is decoded. Every writer numbers its schemas and channels from 1, so the ids of a later
part that an earlier one took are renumbered: its chunks are decompressed, the id fields of their
schema, channel and message records (and of the message indexes) are rewritten in place — every
record keeps its length, so every offset in the message indexes stays valid — and recompressed.
A part whose ids are all free is copied byte for byte. The merged file's chunks are in the order
of their first message's log time; the chunks of the two parts overlap in time (each chunk is in
log-time order within itself), as MCAP allows:
readers in log-time order use the chunk indexes (mcap's ``make_reader(...).iter_messages()``),
readers in file order see each part's messages in its own order. A part that is cut off or damaged
is read record by record and everything is re-encoded in log-time order (``merge_parts``).

Ties: messages of the same log time (the lockstep bench's time is shared by both
processes, so the plant's and the firmware's ``/can/frames`` of one cycle tie) are in part order
(the order of the parts given to the merge), then in their order within their part. Both merges
write them so: ``merge_parts`` sorts stably, ``copy_merge`` puts a chunk of a later part after
every chunk of an earlier part that it overlaps (``_chunk_order``). Hence mcap's log-time reader
(ties by file position), a stable sort of the file order (:func:`read_topics`) and
:func:`topics_of_parts` of the parts all give the same order.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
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


def _free_ids(ids: list[int], taken: set[int]) -> dict[int, int]:
    """Old → new id for ``ids``: kept where free, else the next id above every id taken (u16)."""
    out = {}
    for i in sorted(ids):
        new = i if i not in taken else max(taken) + 1
        if new > 0xFFFF:
            raise RunFileError("more than 65535 schemas or channels in the parts of one run")
        out[i] = new
        taken.add(new)
    return out


def _renumber_records(raw: bytearray, start: int, end: int, schemas: dict[int, int],
                      channels: dict[int, int]) -> None:
    """Rewrite the ids of the schema, channel and message records in ``raw[start:end]`` in place."""
    i = start
    while i < end:
        op, length = raw[i], struct.unpack_from("<Q", raw, i + 1)[0]
        c = i + 9
        if op in (Opcode.SCHEMA, Opcode.MESSAGE):
            old = struct.unpack_from("<H", raw, c)[0]
            struct.pack_into("<H", raw, c, (schemas if op == Opcode.SCHEMA else channels).get(old, old))
        elif op == Opcode.CHANNEL:
            cid, sid = struct.unpack_from("<HH", raw, c)
            struct.pack_into("<HH", raw, c, channels.get(cid, cid), schemas.get(sid, sid))
        i = c + length


_U64_BYTES = np.arange(1, 9)                           # a record's length: the 8 bytes after its opcode
_U64_SHIFTS = 8 * np.arange(8, dtype=np.uint64)


def _renumber_chunk_records(raw: bytearray, message_offsets: np.ndarray, schemas: dict[int, int],
                            channels: dict[int, int]) -> None:
    """Rewrite the ids in a chunk's uncompressed records: the message records, whose offsets the
    message indexes give, at once with numpy; the stretches between them (schema and channel
    records) record by record."""
    buf = np.frombuffer(raw, dtype=np.uint8)
    off = np.sort(message_offsets.astype(np.int64))
    if not len(off):
        _renumber_records(raw, 0, len(raw), schemas, channels)
        return
    lengths = (buf[off[:, None] + _U64_BYTES].astype(np.uint64) << _U64_SHIFTS).sum(1)
    table = np.arange(0x10000, dtype=np.uint16)
    for old, new in channels.items():
        table[old] = new
    cid = buf[off + 9].astype(np.uint16) | (buf[off + 10].astype(np.uint16) << 8)
    new_cid = table[cid]
    buf[off + 9] = new_cid & 0xFF
    buf[off + 10] = new_cid >> 8
    ends = off + 9 + lengths.astype(np.int64)
    nexts = np.append(off[1:], len(raw))
    if off[0] > 0:
        _renumber_records(raw, 0, int(off[0]), schemas, channels)
    for k in np.flatnonzero(ends != nexts):
        _renumber_records(raw, int(ends[k]), int(nexts[k]), schemas, channels)


def _renumbered_chunk(block: bytes, ci: ChunkIndex, schemas: dict[int, int], channels: dict[int, int],
                      zstd: tuple) -> tuple[bytes, int, int]:
    """A chunk record with its message indexes (``block``), its schema and channel ids rewritten;
    returns the new block, the new chunk record's length and its compressed size. ``zstd``: a
    (compressor, decompressor) pair, made once per merge.

    Record lengths do not change, so the (log time, offset) pairs of the message indexes — offsets
    into the uncompressed records — stay valid; only the compressed size changes."""
    pos = 9
    start_t, end_t, _, crc = _CHUNK_HEAD.unpack_from(block, pos)
    pos += _CHUNK_HEAD.size
    (n,) = struct.unpack_from("<I", block, pos)
    compression = block[pos + 4:pos + 4 + n]
    pos += 4 + n
    (size,) = struct.unpack_from("<Q", block, pos)
    payload = block[pos + 8:pos + 8 + size]
    if compression not in (b"zstd", b""):
        raise RunFileError(f"chunk compressed with {compression.decode(errors='replace')!r}: cannot renumber")
    raw = bytearray(zstd[1].decompress(payload, max_output_size=ci.uncompressed_size)
                    if compression == b"zstd" else payload)
    indexes = bytearray(block[ci.chunk_length:])
    offsets, j = [], 0
    while j < len(indexes):   # message index records: opcode, length, channel id, (log time, offset) pairs
        length = struct.unpack_from("<Q", indexes, j + 1)[0]
        old, nbytes = struct.unpack_from("<HI", indexes, j + 9)
        struct.pack_into("<H", indexes, j + 9, channels.get(old, old))
        offsets.append(np.frombuffer(indexes, dtype="<u8", count=nbytes // 8, offset=j + 15)[1::2])
        j += 9 + length
    _renumber_chunk_records(raw, np.concatenate(offsets) if offsets else np.zeros(0, np.uint64), schemas, channels)
    packed = zstd[0].compress(bytes(raw)) if compression == b"zstd" else bytes(raw)
    content = (_CHUNK_HEAD.pack(start_t, end_t, len(raw), zlib.crc32(raw) if crc else 0)
               + struct.pack("<I", n) + compression + struct.pack("<Q", len(packed)) + packed)
    chunk = struct.pack("<BQ", Opcode.CHUNK, len(content)) + content
    return chunk + bytes(indexes), len(chunk), len(packed)


def _chunk_order(parts: list[list[ChunkIndex]]) -> list[tuple[int, ChunkIndex]]:
    """(part, chunk) in the order of the merged file: each part's chunks in their own order, by
    first log time across the parts — except that a chunk of a later part waits for every chunk of
    an earlier part that starts no later than it ends. So two messages of the same log time from
    two parts are in part order in the file (their chunks both hold that time, so they overlap), and
    every reader breaks ties alike (module docstring, Ties)."""
    heads = [0] * len(parts)
    # the smallest first log time of what is left of each part (a part's chunks need not start in order)
    rest_start = []
    for chunks in parts:
        suffix_min, low = [0] * len(chunks), None
        for i in range(len(chunks) - 1, -1, -1):
            t = chunks[i].message_start_time
            low = t if low is None or t < low else low
            suffix_min[i] = low
        rest_start.append(suffix_min)
    out: list[tuple[int, ChunkIndex]] = []
    while True:
        best = None
        for k, chunks in enumerate(parts):
            if heads[k] == len(chunks):
                continue
            ci = chunks[heads[k]]
            if any(heads[i] < len(parts[i]) and rest_start[i][heads[i]] <= ci.message_end_time for i in range(k)):
                continue   # an earlier part may still hold a message of this chunk's times
            if best is None or ci.message_start_time < parts[best][heads[best]].message_start_time:
                best = k
        if best is None:   # every part done (part 0's head is never held back)
            return out
        out.append((best, parts[best][heads[best]]))
        heads[best] += 1


def copy_merge(paths: list[Path], out: str | Path) -> dict | None:
    """Merge closed parts without decoding a message (module docstring); None when some part is not
    closed properly (then ``merge_parts`` must do it)."""
    closed = [_closed_part(Path(p)) for p in paths]
    if any(c is None for c in closed):
        return None
    taken_s: set[int] = set()
    taken_c: set[int] = set()
    maps: list = [None] * len(closed)
    # the part with the most messages keeps its ids (copied byte for byte); the others are renumbered
    for k in sorted(range(len(closed)), key=lambda k: -closed[k].summary.statistics.message_count):
        c = closed[k]
        maps[k] = (_free_ids(list(c.summary.schemas), taken_s), _free_ids(list(c.summary.channels), taken_c))
    import zstandard

    # level 1: a renumbered chunk is compressed again on the bench's critical path (about 2x faster
    # than mcap's default level 3, a few per cent larger)
    zstd = (zstandard.ZstdCompressor(level=1), zstandard.ZstdDecompressor())
    body = RecordBuilder()
    Header(profile="wmr-hil", library="wmr-hil merge").write(body)
    head = MAGIC + body.end()
    blocks = _chunk_order([sorted(c.summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset) for c in closed])
    pieces, pos = [head], len(head)
    chunk_indexes = []
    for k, ci in blocks:
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
        block, chunk_length, compressed = closed[k].data[start:end], ci.chunk_length, ci.compressed_size
        schemas, channels = maps[k]
        renumber = any(o != n for o, n in schemas.items()) or any(o != n for o, n in channels.items())
        if renumber:
            block, chunk_length, compressed = _renumbered_chunk(block, ci, schemas, channels, zstd)
        pieces.append(block)
        index_at = pos + chunk_length - (start + ci.chunk_length)   # where this chunk's message indexes move
        chunk_indexes.append(ChunkIndex(
            message_start_time=ci.message_start_time, message_end_time=ci.message_end_time,
            chunk_start_offset=pos, chunk_length=chunk_length,
            message_index_offsets={channels.get(cid, cid): off + index_at
                                   for cid, off in ci.message_index_offsets.items()},
            message_index_length=ci.message_index_length, compression=ci.compression,
            compressed_size=compressed, uncompressed_size=ci.uncompressed_size))
        pos += len(block)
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
    for st, (_, channels) in zip(stats, maps):
        counts.update({channels.get(cid, cid): n for cid, n in st.channel_message_counts.items()})
    merged_stats = Statistics(
        message_count=sum(s.message_count for s in stats), schema_count=sum(s.schema_count for s in stats),
        channel_count=sum(s.channel_count for s in stats), attachment_count=0,
        metadata_count=sum(s.metadata_count for s in stats), chunk_count=len(chunk_indexes),
        message_start_time=min((s.message_start_time for s in with_messages), default=0),
        message_end_time=max((s.message_end_time for s in with_messages), default=0),
        channel_message_counts=counts)
    summary, offsets = RecordBuilder(), []
    groups = [(Opcode.SCHEMA, [Schema(id=sm[s.id], name=s.name, encoding=s.encoding, data=s.data)
                               for c, (sm, _) in zip(closed, maps) for s in c.summary.schemas.values()]),
              (Opcode.CHANNEL, [Channel(id=cm[ch.id], schema_id=sm.get(ch.schema_id, ch.schema_id), topic=ch.topic,
                                        message_encoding=ch.message_encoding, metadata=ch.metadata)
                                for c, (sm, cm) in zip(closed, maps) for ch in c.summary.channels.values()]),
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


_CHUNK_HEAD = struct.Struct("<QQQI")     # chunk: start time, end time, uncompressed size, uncompressed crc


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
