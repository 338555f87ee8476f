"""Log formats: one module a format, read as blocks of frames (numpy columns) in bounded memory.

- :mod:`~tools.analysis.formats.frames` — what every CAN log format shares: ``FrameBatch``,
  ``LogReadError``, the ``kind`` bits, the block size, the reader's counters (``FrameReader``).
- :mod:`~tools.analysis.formats.text` — what the two text formats share: blocks of lines, the
  SWAR byte check, the RE2 (pyarrow) side.
- :mod:`~tools.analysis.formats.candump`, :mod:`~tools.analysis.formats.asc`,
  :mod:`~tools.analysis.formats.blf`, :mod:`~tools.analysis.formats.trc` — one reader a CAN log
  format, with its fast paths; :mod:`~tools.analysis.formats.mf4` — ASAM MDF4 bus logging through
  asammdf (the optional ``[mf4]`` extra, imported only for an ``.mf4`` log).
- :mod:`~tools.analysis.formats.mcap` — a run's MCAP files, topic by topic.

Here: the registry of the CAN log readers, which reader serves a file (:func:`reader_for`), and
:class:`CanLogReader`, the one door: ``CanLogReader(path)`` is that reader, opened.

May import: nothing of ``tools`` but its own modules (a format knows its file, not the analysis);
numpy, pyarrow, zstandard (a compressed log), asammdf (an MF4 log, if installed), ``wmr_hil_errors``
(and ``runlog.reader``'s error, for MCAP).
"""

from __future__ import annotations

from pathlib import Path

from tools.analysis.formats.asc import AscReader
from tools.analysis.formats.blf import BlfReader
from tools.analysis.formats.candump import CandumpHumanReader, CandumpReader
from tools.analysis.formats.frames import (
    BLOCK_BYTES,
    FrameBatch,
    FrameReader,
    LogReadError,
    compression,
    log_suffix,
    open_log,
)
from tools.analysis.formats.mf4 import Mf4Reader
from tools.analysis.formats.trc import TrcReader

# the order they are sniffed in
READERS: tuple[type[FrameReader], ...] = (BlfReader, Mf4Reader, AscReader, TrcReader, CandumpReader,
                                           CandumpHumanReader)
BY_SUFFIX: dict[str, type[FrameReader]] = {s: r for r in READERS for s in r.suffixes}
HEAD_BYTES = 4096   # what a reader's sniff sees of a file


def _head(path: Path) -> bytes:
    try:
        with open_log(path) as fh:   # a gzip or zstd file: its decompressed first bytes
            return fh.read(HEAD_BYTES)
    except OSError:   # a directory, no permission: the reader (by the suffix) says so when it reads
        return b""


def reader_for(path: str | Path) -> type[FrameReader]:
    """The reader of a CAN log: the format its first bytes are (BLF's ``LOGG``, an ASC header, a
    TRC ``;$FILEVERSION=``, a candump frame line; decompressed first if the file is gzip or zstd),
    else the one of its suffix (``.gz`` / ``.zst`` put aside); a file that is neither:
    :class:`LogReadError`."""
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{p}: no such file")
    head = _head(p)
    for reader in READERS:
        if reader.sniff(head):
            return reader
    reader = BY_SUFFIX.get(log_suffix(p))
    if reader is None:
        known = ", ".join(f"{r.title} ({'/'.join(r.suffixes) or 'by its lines'})" for r in READERS)
        raise LogReadError(f"{p}: not a CAN log of a format known here, by its first bytes or its suffix: {known}"
                           " (each also gzip- or zstd-compressed)")
    return reader


class CanLogReader:
    """``CanLogReader(path)``: the reader of that CAN log (:func:`reader_for`), opened — a
    :class:`~tools.analysis.formats.frames.FrameReader`: iterate its :class:`FrameBatch` blocks,
    then read its counters (``lines``, ``unreadable_lines``, ``first_unreadable_line``,
    ``interfaces``) and ``format``."""

    def __new__(cls, path: str | Path, block_bytes: int = BLOCK_BYTES) -> FrameReader:
        return reader_for(path)(path, block_bytes)


__all__ = ["BY_SUFFIX", "READERS", "AscReader", "BlfReader", "CanLogReader", "CandumpHumanReader", "CandumpReader",
           "FrameBatch", "FrameReader", "LogReadError", "Mf4Reader", "TrcReader", "compression", "log_suffix",
           "open_log", "reader_for"]
