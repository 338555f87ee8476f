"""A chunked MCAP writer with a cheap per-message path.

Why not ``mcap.writer.Writer``: its ``add_message`` builds a ``Message`` record object and writes
it field by field through a ``BytesIO`` (about 20 µs a message here), which was the largest single
cost of the plant and firmware processes in a lockstep run (8 messages a cycle). Here a message is
one ``struct.pack`` and two appends; the per-channel message index is a flat list. Everything
that is written once (header, schemas, channels, metadata, chunk and summary records) still goes
through ``mcap.records``, so the file is the one ``mcap``'s own writer makes from the same calls,
byte for byte (``tests/test_mcap_writer.py`` checks that), and the reader side is unchanged.

Layout as the MCAP spec and ``mcap``'s writer have it: schema and channel records in the chunk
that is open when they are registered; after each chunk its message index records; at the end a
data end record, then the summary (schemas, channels, statistics, chunk, attachment and metadata
indexes, summary offsets) and the footer with the summary CRC.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, byte length of the entries
_LITTLE = sys.byteorder == "little"


def _u64_pairs(flat: list[int]) -> bytes:
    """Little-endian u64 values, as MCAP stores them."""
    data = array("Q", flat)
    if not _LITTLE:
        data.byteswap()
    return data.tobytes()


class ChunkWriter:
    """Write an MCAP file to ``stream`` (anything with ``write`` and ``tell``), in zstd chunks of
    about ``chunk_size`` bytes (uncompressed) at zstd ``level``."""

    def __init__(self, stream: BinaryIO, chunk_size: int = 1024 * 1024, level: int = 3, id_base: int = 0) -> None:
        self._stream = stream
        self._id_base = id_base  # schema and channel ids are id_base + 1, + 2, …
        self._chunk_size = chunk_size
        self._zstd = zstandard.ZstdCompressor(level=level)
        self._records = RecordBuilder()
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}  # channel id → [log time, offset in chunk, …]
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._metadata_count = 0
        self.finished = False

    # ------------------------------------------------------------------ once
    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MAGIC)
        Header(profile, library).write(self._records)
        self._flush()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema, in the open chunk; returns its id (id_base + 1, + 2, …)."""
        schema = Schema(id=self._id_base + len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._in_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A new channel, in the open chunk; returns its id (id_base + 1, + 2, …)."""
        channel = Channel(id=self._id_base + len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[channel.id] = channel
        self._in_chunk(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record between chunks, indexed in the summary."""
        self._flush()
        offset = self._stream.tell()
        self._metadata_count += 1
        Metadata(name=name, metadata=data).write(self._records)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._records.count, name=name))
        self._flush()

    # ------------------------------------------------------------------ hot path
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """One message record [log and publish time in ns] into the open chunk."""
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index += (log_time, len(chunk))
        chunk += _MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence,
                                    log_time, publish_time)
        chunk += data
        if len(chunk) > self._chunk_size:
            self._finish_chunk()

    # ------------------------------------------------------------------ chunks
    def _in_chunk(self, record) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._chunk += builder.end()
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def _flush(self) -> None:
        self._stream.write(self._records.end())

    def _finish_chunk(self) -> None:
        """Compress the open chunk and write it with its message index records (nothing when it
        holds no message, as ``mcap``'s writer does)."""
        index = self._index
        if not index:
            return
        raw = bytes(self._chunk)
        start = min(min(entries[0::2]) for entries in index.values())
        end = max(max(entries[0::2]) for entries in index.values())
        counts = self._counts
        for channel_id, entries in index.items():
            counts[channel_id] = counts.get(channel_id, 0) + len(entries) // 2
            self._message_count += len(entries) // 2
        if len(self._chunk_indexes) == 0:
            self._start_time, self._end_time = start, end
        else:
            self._start_time, self._end_time = min(self._start_time, start), max(self._end_time, end)
        compressed = self._zstd.compress(raw)
        chunk = Chunk(message_start_time=start, message_end_time=end, uncompressed_size=len(raw),
                      uncompressed_crc=zlib.crc32(raw), compression="zstd", data=compressed)
        self._flush()
        chunk_start = self._stream.tell()
        chunk.write(self._records)
        chunk_length = self._records.count
        self._flush()
        index_start = self._stream.tell()
        offsets: dict[int, int] = {}
        parts = []
        at = index_start
        for channel_id, entries in index.items():
            offsets[channel_id] = at
            body = _u64_pairs(entries)
            head = _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body))
            parts += (head, body)
            at += len(head) + len(body)
        self._stream.write(b"".join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=at - index_start,
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(raw)))
        self._chunk = bytearray()
        self._index = {}

    # ------------------------------------------------------------------ end
    def finish(self) -> None:
        """The last chunk, the data end record, the summary and the footer (the stream stays open)."""
        if self.finished:
            return
        self.finished = True
        self._finish_chunk()
        DataEnd(0).write(self._records)
        self._flush()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records) -> None:
            begin = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=summary.count - begin))

        statistics = Statistics(
            message_count=self._message_count, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=self._metadata_count, chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_time, message_end_time=self._end_time,
            channel_message_counts=dict(self._counts))
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start),
                         zlib.crc32(data))
        self._stream.write(data)
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(
            self._records)
        self._flush()
        self._stream.write(MAGIC)
