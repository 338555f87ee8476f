"""What every CAN log format shares: the :class:`FrameBatch` a reader hands out (frames as numpy
columns, in log order), :class:`LogReadError`, the ``kind`` bits, the block size, and
:class:`FrameReader`, the counting every reader does.

Units: ``t_ns`` int64 nanoseconds (a text log's time stamp as written, exact; BLF's relative to
the file's start), ``dlc`` the data length in bytes (CAN FD up to 64), ``can_id`` the 11- or
29-bit id without flags. A "line" is a text log's line, or a BLF object.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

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


class FrameReader:
    """Iterate :class:`FrameBatch` blocks of one log format's file; counts as it goes.

    After iteration: ``lines``, ``unreadable_lines``, ``first_unreadable_line`` (1-based; for
    BLF the object number), ``interfaces`` (names in order of appearance).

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

    @staticmethod
    def sniff(head: bytes) -> bool:
        """True if ``head`` (the file's first bytes, up to 4 kB) is this format's beginning."""
        return False

    def __iter__(self) -> Iterator[FrameBatch]:
        raise NotImplementedError
