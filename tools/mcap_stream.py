"""Reading an MCAP file chunk by chunk, handing out only the messages of the topics asked for.

The ``mcap`` package's readers build a ``Message`` object (and, with ``iter_messages``, a
channel and schema lookup) for every message of every topic. Here each chunk is decompressed
once and its records are walked with one ``struct.unpack_from`` each: a message of a topic the
caller did not ask for costs that and a counter increment, nothing more; the rest are returned as
raw ``bytes`` for the caller to decode. Memory: one decompressed chunk at a time (the writers use
32 kB–1 MB chunks). A cut-off or damaged file is read up to its last whole record and says so
(``complete``, ``error``), as :func:`runlog.reader.read_part` does.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_METADATA, OP_FOOTER = 0x04, 0x05, 0x06, 0x0C, 0x02
_REC = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<BQHIQ")   # opcode, length, channel id, sequence, log time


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


class McapStream:
    """``for topic_batches in McapStream(path, topics)``: per chunk, ``{topic: [(log_time, data), …]}``
    of the wanted topics, in file order. After iteration: ``counts`` (messages per topic, all
    topics), ``metadata`` (name → dict), ``complete``, ``error``."""

    def __init__(self, path: str | Path, topics: set[str]) -> None:
        from runlog.reader import RunFileError

        self.path = Path(path)
        if not self.path.exists():
            raise RunFileError(f"{self.path}: no such file")
        with open(self.path, "rb") as fh:
            if fh.read(8) != MAGIC:
                raise RunFileError(f"{self.path}: not an MCAP file (bad magic)")
        self.topics = topics
        self.channels: dict[int, str] = {}
        self.wanted: dict[int, str] = {}
        self._counts: dict[int, int] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.complete = False
        self.error: str | None = None

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for cid, n in self._counts.items():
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

    def __iter__(self) -> Iterator[dict[str, list[tuple[int, bytes]]]]:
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

    def _chunk(self, body: bytes) -> dict[str, list[tuple[int, bytes]]]:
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
        return self._records(data)

    def _records(self, data: bytes) -> dict[str, list[tuple[int, bytes]]]:
        out: dict[str, list[tuple[int, bytes]]] = {}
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
