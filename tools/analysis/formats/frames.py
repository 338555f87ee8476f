"""What every CAN log format shares: the :class:`FrameBatch` a reader hands out (frames as numpy
columns, in log order), :class:`LogReadError`, the ``kind`` bits, the block size, and
:class:`FrameReader`, the counting every reader does.

Units: ``t_ns`` int64 nanoseconds (a text log's time stamp as written, exact; BLF's relative to
the file's start), ``dlc`` the data length in bytes (CAN FD up to 64), ``can_id`` the 11- or
29-bit id without flags. A "line" is a text log's line, or a BLF object.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from wmr_hil_errors import WmrHilError

EXT, RTR, ERR, FD = 1, 2, 4, 8           # FrameBatch.kind bits
CAN_ERR_FLAG = 0x20000000
BLOCK_BYTES = 2 << 20                    # read per block (~60 k candump lines): its arrays stay in the CPU caches


def _event_id(can_id: np.ndarray) -> np.ndarray:
    """NMT (0x000), EMCY (0x081–0x0FF) and heartbeat (0x701–0x77F): their data is kept."""
    return (can_id == 0) | ((can_id >= 0x081) & (can_id <= 0x0FF)) | ((can_id >= 0x701) & (can_id <= 0x77F))


@dataclass
class FrameBatch:
    """A block of frames in log order. ``t_ns`` int64 time stamps, ``can_id`` the 11/29-bit id,
    ``dlc`` the data length in bytes (FD up to 64), ``kind`` EXT|RTR|ERR|FD bits, ``iface`` an
    index into the reader's ``interfaces``; ``events`` (row, data) of NMT/EMCY/heartbeat rows."""
    t_ns: np.ndarray
    can_id: np.ndarray
    dlc: np.ndarray
    kind: np.ndarray
    iface: np.ndarray
    events: list[tuple[int, bytes]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_ns)

    def take(self, mask: np.ndarray) -> FrameBatch:
        rows = np.flatnonzero(mask)
        where = {int(r): i for i, r in enumerate(rows)}
        return FrameBatch(self.t_ns[rows], self.can_id[rows], self.dlc[rows], self.kind[rows], self.iface[rows],
                          [(where[r], d) for r, d in self.events if r in where])


def _concat(batches: list[FrameBatch], order: np.ndarray) -> FrameBatch:
    """Batches joined, rows put in ``order`` (an argsort of their line numbers)."""
    where = np.empty_like(order)
    where[order] = np.arange(len(order))
    events, base = [], 0
    for b in batches:
        events += [(int(where[base + r]), d) for r, d in b.events]
        base += len(b)
    cat = [np.concatenate([getattr(b, f) for b in batches])[order] for f in ("t_ns", "can_id", "dlc", "kind", "iface")]
    return FrameBatch(*cat, sorted(events))


class LogReadError(WmrHilError, ValueError):
    """A file that is no readable CAN log; one line."""


GZIP_MAGIC, ZSTD_MAGIC = b"\x1f\x8b", b"\x28\xb5\x2f\xfd"
COMPRESSED_SUFFIXES = (".gz", ".gzip", ".zst", ".zstd")


def compression(path: str | Path) -> str | None:
    """``"gzip"`` or ``"zstd"`` by the file's magic bytes (whatever its suffix), else None."""
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError:
        return None
    if magic[:2] == GZIP_MAGIC:
        return "gzip"
    if magic == ZSTD_MAGIC:
        return "zstd"
    return None


def log_suffix(path: str | Path) -> str:
    """The suffix that names a log's format, a compression suffix put aside (``x.asc.gz``: ``.asc``)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    while suffixes and suffixes[-1] in COMPRESSED_SUFFIXES:
        suffixes.pop()
    return suffixes[-1] if suffixes else ""


class _Stream(io.RawIOBase):
    """A decompressing stream whose errors (a truncated or corrupt file) end it: ``error`` says
    what happened; the reader counts it as one unreadable line and keeps what it read."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.error: str | None = None

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        if self.error is not None:
            return 0
        try:   # read1: what one step decompresses, so a break loses none of what came before it
            data = self.inner.read1(min(len(b), 1 << 16))
        except Exception as exc:   # gzip's EOFError / BadGzipFile, zstandard's ZstdError, zlib.error
            self.error = f"{type(exc).__name__}: {exc}"
            return 0
        b[:len(data)] = data
        return len(data)

    def close(self) -> None:
        self.inner.close()
        super().close()


def open_log(path: str | Path) -> BinaryIO:
    """The bytes of a log, decompressed as it is read when it is gzip or zstd (by its magic
    bytes; streaming: memory bounded by the reader's block). A compressed stream's ``raw.error``
    tells a truncated or corrupt end."""
    kind = compression(path)
    if kind is None:
        return open(path, "rb")
    if kind == "gzip":
        import gzip

        inner = gzip.open(path, "rb")
    else:
        import zstandard  # a core dependency already (MCAP's chunk compression)

        inner = zstandard.ZstdDecompressor().stream_reader(open(path, "rb"), read_across_frames=True, closefd=True)
    return io.BufferedReader(_Stream(inner), 1 << 20)


class FrameReader:
    """Iterate :class:`FrameBatch` blocks of one log format's file; counts as it goes.

    After iteration: ``lines``, ``unreadable_lines``, ``first_unreadable_line`` (1-based; for
    BLF the object number), ``interfaces`` (names in order of appearance), ``log_start``: the
    start time the file itself records, ``{"time": ISO-8601, "source": where it was read}`` (as
    written: no time zone unless the format stores one), or None when the format records none.

    A format's reader says what it is (``format``, ``title``), which file suffixes are its own
    (``suffixes``) and whether a file's first bytes are its (:meth:`sniff`): the registry in
    ``tools.analysis.formats`` picks the reader of a file with them.
    """

    format = ""                          # the name a report gives: "candump", "asc", "blf"
    title = ""                           # for people: "candump -L", "Vector ASC", "Vector BLF"
    suffixes: tuple[str, ...] = ()       # lower case, with the dot

    def __init__(self, path: str | Path, block_bytes: int = BLOCK_BYTES) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise LogReadError(f"{self.path}: no such file")
        self.block_bytes = block_bytes
        self.lines = 0
        self.unreadable_lines = 0
        self.first_unreadable_line: int | None = None
        self.interfaces: list[str] = []
        self._iface_index: dict[str, int] = {}
        self.compression = compression(self.path)   # "gzip", "zstd" or None
        self.stream_error: str | None = None
        self.log_start: dict | None = None

    def _log_start(self, when, source: str) -> None:
        """Record the file's own start time (a ``datetime``; None: none recorded, or not a date)."""
        if when is not None:
            self.log_start = {"time": when.isoformat(), "source": source}

    @staticmethod
    def sniff(head: bytes) -> bool:
        """True if ``head`` (the file's first bytes, up to 4 kB) is this format's beginning."""
        return False

    def __iter__(self) -> Iterator[FrameBatch]:
        raise NotImplementedError

    def _open(self) -> BinaryIO:
        """The file's bytes, decompressed if it is gzip or zstd (:func:`open_log`)."""
        return open_log(self.path)

    def _stream_end(self, fh: BinaryIO) -> None:
        """After reading ``fh``: a compressed stream that broke off counts as one unreadable line."""
        error = getattr(getattr(fh, "raw", None), "error", None)
        if error is not None:
            self.unreadable_lines += 1
            if self.first_unreadable_line is None:
                self.first_unreadable_line = self.lines + 1
            self.stream_error = error


def channel_indices(ch: np.ndarray, iface_index: dict[str, int]) -> np.ndarray:
    """Interface indices of bus channel numbers ``ch``, named ``ch1``, ``ch2``… in the order they
    first appear (``iface_index``, name → index, grows with the new ones); one channel (the usual
    case) costs one comparison."""
    if len(ch) and (ch == ch[0]).all():
        uniq, first, inv = ch[:1], np.zeros(1, np.int64), np.zeros(len(ch), np.int64)
    else:
        uniq, first, inv = np.unique(ch, return_index=True, return_inverse=True)
    local = np.zeros(len(uniq), np.int16)
    for i in np.argsort(first).tolist():
        local[i] = iface_index.setdefault(f"ch{int(uniq[i])}", len(iface_index))
    return local[inv.ravel()]
