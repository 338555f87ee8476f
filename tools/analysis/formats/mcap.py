"""Reading MCAP files chunk by chunk, handing out only the messages of the topics asked for, in
time order across chunks (and across files) rather than file order.

The ``mcap`` package's readers build a ``Message`` object (and, with ``iter_messages``, a
channel and schema lookup) for every message of every topic. Here each chunk is decompressed
once and its records are walked with one ``struct.unpack_from`` each: a message of a topic the
caller did not ask for costs that and a counter increment, nothing more; the rest are returned as
raw ``bytes`` for the caller to decode. Memory: one decompressed chunk at a time (the writers use
32 kB–1 MB chunks).

Order: a file with a summary is read in the order of its chunk indexes' ``message_start_time``,
and a chunk whose message indexes name none of the wanted channels is not read at all. So a file
whose chunks were copied verbatim from two processes' logs (chunks overlapping in time, each
process's own chunks in its own time order) is handed out with the two processes interleaved
chunk by chunk; each topic stays in its writer's order. Several files (the two part files of a
run) are merged the same way (:class:`McapFiles`). A file without a summary (cut off) is read
in file order, up to its last whole record, and says so (``complete``, ``error``), as
:func:`runlog.reader.read_part` does.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x04, 0x05, 0x06
OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x08, 0x0B, 0x0C, 0x0D
_REC = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<BQHIQ")   # opcode, length, channel id, sequence, log time

Batch = dict[str, list[tuple[int, bytes]]]


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", buf, pos)[0]
    return buf[pos + 4:pos + 4 + n].decode("utf-8", "replace"), pos + 4 + n


def _str_map(buf: bytes, pos: int) -> tuple[dict[str, str], int]:
    n = struct.unpack_from("<I", buf, pos)[0]
    end, pos, out = pos + 4 + n, pos + 4, {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out, end


_LENGTH_BYTES = np.arange(1, 9)


def _slices(data: bytes, buf: np.ndarray, entries: np.ndarray) -> list[tuple[int, bytes]]:
    """(log time, message data) of the message records at ``entries[:, 1]`` (message index
    entries: log time, offset) of the decompressed chunk ``data`` (``buf``: its uint8 view)."""
    offset = entries[:, 1]
    # each record's u64 length after its opcode, gathered as rows of 8 bytes (one fancy index, not 8 shifts)
    lengths = buf[offset[:, None] + _LENGTH_BYTES].view("<u8")[:, 0].astype(np.int64)
    return [(t, data[a:b]) for t, a, b in zip(entries[:, 0].tolist(), (offset + 31).tolist(),
                                             (offset + 9 + lengths).tolist())]


@dataclass(frozen=True)
class _Chunk:
    """Where a chunk record is (``offset`` of its opcode, ``length`` of the record), its first log
    time, the offsets of its message index records by channel id (they follow the chunk, in
    ``index_length`` bytes)."""
    start_ns: int
    offset: int
    length: int
    index: dict[int, int]
    index_length: int


class McapStream:
    """``for topic_batches in McapStream(path, topics)``: per chunk, ``{topic: [(log_time, data), …]}``
    of the wanted topics, chunks in time order (see the module's docstring). After iteration:
    ``counts`` (messages per topic, all topics), ``metadata`` (name → dict), ``complete``, ``error``.
    ``file_order``: read in file order even where a summary is there."""

    def __init__(self, path: str | Path, topics: set[str], file_order: bool = False, keep_channel=None) -> None:
        from runlog.reader import RunFileError

        self.path = Path(path)
        if not self.path.exists():
            raise RunFileError(f"{self.path}: no such file")
        with open(self.path, "rb") as fh:
            if fh.read(8) != MAGIC:
                raise RunFileError(f"{self.path}: not an MCAP file (bad magic)")
        self.topics = topics
        self.file_order = file_order
        self.channels: dict[int, str] = {}
        self.wanted: dict[int, str] = {}
        self._counts: dict[int, int] = {}
        self._stat_counts: dict[int, int] | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.complete = False
        self.error: str | None = None
        self.chunks_skipped = 0
        self.keep_channel = keep_channel   # (topic, first message) -> False: the channel is not wanted after all
        self._judged: set[int] = set()

    @property
    def counts(self) -> dict[str, int]:
        src = self._stat_counts if self._stat_counts is not None else self._counts
        out: dict[str, int] = {}
        for cid, n in src.items():
            topic = self.channels.get(cid)
            if topic is not None:
                out[topic] = out.get(topic, 0) + n
        return out

    def _channel(self, buf: bytes, pos: int) -> None:
        cid = struct.unpack_from("<H", buf, pos)[0]
        topic, _ = _string(buf, pos + 4)
        self.channels[cid] = topic
        if topic in self.topics:
            self.wanted[cid] = topic

    def __iter__(self) -> Iterator[Batch]:
        plan = None if self.file_order else self.plan()
        if plan is None:
            yield from self.file_order_batches()
            return
        for _, out in self.chunk_batches(plan):
            if out:
                yield out

    def chunk_batches(self, plan: list[_Chunk]) -> Iterator[tuple[int, Batch]]:
        """``(chunk start [ns], its batch)`` for each chunk of ``plan`` in turn, until one is unreadable."""
        with open(self.path, "rb") as fh:
            for ch in plan:
                out = self.read_chunk_or_stop(fh, ch)
                if out is None:
                    return
                yield ch.start_ns, out

    # ------------------------------------------------------------------ summary
    def plan(self) -> list[_Chunk] | None:
        """The chunks to read in time order, from the summary (channels and metadata read too);
        None if the file has no usable summary (then it is read in file order)."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(0, 2)
                size = fh.tell()
                if size < 8 + 29 + 8:
                    return None
                fh.seek(size - 37)
                tail = fh.read(37)
                if tail[-8:] != MAGIC or tail[0] != OP_FOOTER:
                    return None
                summary_start = struct.unpack_from("<Q", tail, 9)[0]
                if not 8 <= summary_start < size - 37:
                    return None
                fh.seek(summary_start)
                summary = fh.read(size - 37 - summary_start)
                chunks, meta_at = self._summary(summary)
                if not chunks:
                    return None
                for off in meta_at:
                    fh.seek(off)
                    op, length = _REC.unpack(fh.read(9))
                    body = fh.read(length)
                    if op == OP_METADATA:
                        name, pos = _string(body, 0)
                        self.metadata[name], _ = _str_map(body, pos)
        except (OSError, struct.error, ValueError):
            self.channels, self.wanted, self.metadata, self._stat_counts = {}, {}, {}, None
            return None
        self.complete = True
        chunks.sort(key=lambda c: (c.start_ns, c.offset))
        return chunks

    def _summary(self, buf: bytes) -> tuple[list[_Chunk], list[int]]:
        chunks, meta_at = [], []
        pos, end = 0, len(buf)
        while pos + 9 <= end:
            op, length = _REC.unpack_from(buf, pos)
            body = pos + 9
            if op == OP_CHANNEL:
                self._channel(buf, body)
            elif op == OP_CHUNK_INDEX:
                start, _end, offset, clen, n = struct.unpack_from("<QQQQI", buf, body)
                index = dict(struct.unpack_from("<HQ", buf, body + 36 + 10 * i) for i in range(n // 10))
                ilen = struct.unpack_from("<Q", buf, body + 36 + n)[0]
                chunks.append(_Chunk(start, offset, clen, index, ilen))
            elif op == OP_METADATA_INDEX:
                meta_at.append(struct.unpack_from("<Q", buf, body)[0])
            elif op == OP_STATISTICS:
                n = struct.unpack_from("<I", buf, body + 42)[0]
                self._stat_counts = dict(struct.unpack_from("<HQ", buf, body + 46 + 10 * i) for i in range(n // 10))
            pos = body + length
        return chunks, meta_at

    def read_chunk_or_stop(self, fh, ch: _Chunk) -> Batch | None:
        """:meth:`read_chunk`, or None (``complete`` False, ``error`` set) for a damaged chunk."""
        try:
            return self.read_chunk(fh, ch)
        except Exception as exc:   # zstd/lz4/struct errors of a damaged chunk: read up to it, say so
            self.complete = False
            self.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            return None

    def read_chunk(self, fh, ch: _Chunk) -> Batch:
        """The wanted messages of one chunk, found through its message indexes (the other records
        are not walked); nothing is read if its indexes name no wanted channel."""
        cids = [c for c in ch.index if c in self.wanted]
        if not cids and self._stat_counts is not None:
            self.chunks_skipped += 1
            return {}
        fh.seek(ch.offset)
        raw = fh.read(ch.length + ch.index_length)
        op, length = _REC.unpack_from(raw, 0)
        if op != OP_CHUNK or len(raw) < ch.length + ch.index_length:
            raise ValueError(f"{self.path}: no whole chunk at offset {ch.offset}")
        if self._stat_counts is None or not ch.index_length:   # no statistics / indexes: walk every record
            return self._chunk(raw[9:9 + length])
        data = self._payload(raw[9:9 + length])
        buf = np.frombuffer(data, np.uint8)
        by_topic: dict[str, list[np.ndarray]] = {}
        for cid in cids:
            pos = ch.index[cid] - ch.offset
            n = struct.unpack_from("<I", raw, pos + 11)[0]
            entries = np.frombuffer(raw, "<u8", n // 8, pos + 15).reshape(-1, 2).astype(np.int64)
            if not len(entries):
                continue
            topic = self.wanted[cid]
            if self.keep_channel is not None and cid not in self._judged:
                self._judged.add(cid)
                first = _slices(data, buf, entries[:1])[0][1]
                if not self.keep_channel(topic, first):
                    del self.wanted[cid]
                    continue
            by_topic.setdefault(topic, []).append(entries)
        out: Batch = {}
        for topic, parts in by_topic.items():
            entries = parts[0] if len(parts) == 1 else np.concatenate(parts)
            if len(parts) > 1:   # two channels of one topic in one chunk: in file order
                entries = entries[np.argsort(entries[:, 1], kind="stable")]
            out[topic] = _slices(data, buf, entries)
        return out

    # --------------------------------------------------------------- file order
    def file_order_batches(self) -> Iterator[Batch]:
        """The wanted messages in file order, record by record (a file without a usable summary)."""
        with open(self.path, "rb") as fh:
            fh.seek(8)
            try:
                while True:
                    head = fh.read(9)
                    if not head:
                        raise EOFError("no footer")
                    if len(head) < 9:
                        raise EOFError("cut off in a record header")
                    op, length = _REC.unpack(head)
                    body = fh.read(length)
                    if len(body) < length:
                        raise EOFError("cut off in a record")
                    if op == OP_CHUNK:
                        out = self._chunk(body)
                        if out:
                            yield out
                    elif op == OP_MESSAGE:
                        out = self._records(head + body)
                        if out:
                            yield out
                    elif op == OP_CHANNEL:
                        self._channel(body, 0)
                    elif op == OP_METADATA:
                        name, pos = _string(body, 0)
                        self.metadata[name], _ = _str_map(body, pos)
                    elif op == OP_FOOTER:
                        self.complete = fh.read(8) == MAGIC
                        if not self.complete:
                            self.error = "EndOfFile: no closing magic"
                        return
            except (EOFError, struct.error, ValueError) as exc:
                self.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__

    def _chunk(self, body: bytes) -> Batch:
        return self._records(self._payload(body))

    def _payload(self, body: bytes) -> bytes:
        """A chunk record's body decompressed."""
        _start, _end, size, _crc = struct.unpack_from("<QQQI", body, 0)
        compression, pos = _string(body, 28)
        n = struct.unpack_from("<Q", body, pos)[0]
        data = body[pos + 8:pos + 8 + n]
        if len(data) < n:
            raise EOFError("cut off in a chunk")
        if compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(data)
        elif compression:
            raise ValueError(f"unknown chunk compression {compression!r}")
        return data

    def _records(self, data: bytes) -> Batch:
        out: Batch = {}
        wanted, counts = self.wanted, self._counts
        unpack, rec_unpack = _MSG_HEAD.unpack_from, _REC.unpack_from
        pos, end = 0, len(data)
        while pos + 9 <= end:
            op, length = rec_unpack(data, pos)
            if op == OP_MESSAGE:
                _, _, cid, _seq, log_time = unpack(data, pos)
                counts[cid] = counts.get(cid, 0) + 1
                topic = wanted.get(cid)
                if topic is not None:
                    lst = out.get(topic)
                    if lst is None:
                        lst = out[topic] = []
                    lst.append((log_time, data[pos + 31:pos + 9 + length]))
            elif op == OP_CHANNEL:
                self._channel(data, pos + 9)
            pos += 9 + length
        return out


class McapFiles:
    """Several MCAP files (a run's part files, or one merged file) read as one: chunks of all files
    merged by their first log time (a file without a summary: in its file order). Per chunk the
    wanted messages by topic, as :class:`McapStream`; after iteration ``counts`` summed,
    ``metadata`` joined, ``complete`` (all files), ``error`` (the first)."""

    def __init__(self, paths: list[str | Path], topics: set[str], keep_channel=None) -> None:
        self.streams = [McapStream(p, topics, keep_channel=keep_channel) for p in paths]

    def __iter__(self) -> Iterator[Batch]:
        if len(self.streams) == 1:
            yield from self.streams[0]
            return
        sources = [self._source(i, s) for i, s in enumerate(self.streams)]
        for _start, _i, out in heapq.merge(*sources, key=lambda x: (x[0], x[1])):
            if out:
                yield out

    @staticmethod
    def _source(i: int, s: McapStream) -> Iterator[tuple[int, int, Batch]]:
        plan = s.plan()
        if plan is None:   # no summary: file order, each batch keyed by its first log time
            for out in s.file_order_batches():
                first = min((items[0][0] for items in out.values() if items), default=0)
                yield first, i, out
            return
        for start_ns, out in s.chunk_batches(plan):
            yield start_ns, i, out

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for s in self.streams:
            for k, v in s.counts.items():
                out[k] = out.get(k, 0) + v
        return out

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        for s in self.streams:
            for k, v in s.metadata.items():
                out.setdefault(k, {}).update(v)
        return out

    @property
    def complete(self) -> bool:
        return all(s.complete for s in self.streams)

    @property
    def error(self) -> str | None:
        return next((s.error for s in self.streams if s.error), None)
