"""ASAM MDF4 bus logging (``.mf4``: CANedge and Vector loggers, python-can's ``MF4Writer``), read
with ``asammdf`` — the optional extra ``pip install 'wmr-hil[mf4]'``; without it a ``.mf4`` input
is one line naming the extra (:class:`LogReadError`).

What is read: every channel group flagged as bus events whose acquisition source is a CAN bus,
by its structure channel — ``CAN_DataFrame`` (``.ID``, ``.IDE`` or the id's bit 31: extended,
``.DataLength`` the data length in bytes, ``.DataBytes``, ``.EDL``: CAN FD, ``.BusChannel``),
``CAN_RemoteFrame`` (``.DLC`` its length) and ``CAN_ErrorFrame``, as python-can's ``MF4Reader``
(the reference) reads them. Groups are read in chunks of records and merged in time order.

Units: ``t_ns`` epoch nanoseconds (the header's start time plus each record's offset, as
python-can gives it), ``start_ns`` the header's start time; buses named ``ch1``, ``ch2``… by
``BusChannel`` (``ch1`` without one). A record that cannot be read (a group whose channels
cannot be decoded) is counted unreadable, its group named, not a crash.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC

import numpy as np

from tools.analysis.formats.frames import (
    ERR,
    EXT,
    FD,
    RTR,
    FrameBatch,
    FrameReader,
    LogReadError,
    _event_id,
    channel_indices,
)

EXTRA = "pip install 'wmr-hil[mf4]'"
CHUNK_RECORDS = 100_000   # records a group is read in at a time (its DataBytes: 64 bytes each)
BATCH_FRAMES = 1 << 16    # frames a FrameBatch holds


def _asammdf():
    """asammdf's MDF class and the bus-event flag, or :class:`LogReadError` naming the extra."""
    try:
        from asammdf import MDF
        from asammdf.blocks.v4_constants import BUS_TYPE_CAN, FLAG_CG_BUS_EVENT
    except ImportError:
        raise LogReadError(f"an MF4 log is read with asammdf, which is not installed: {EXTRA}") from None
    return MDF, FLAG_CG_BUS_EVENT, BUS_TYPE_CAN


class Mf4Reader(FrameReader):
    """The CAN frames of an MDF4 bus log (see the module); ``start_ns`` after opening."""

    format = "mf4"
    title = "ASAM MDF4 bus logging"
    suffixes = (".mf4",)

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        try:
            self._mdf_class = _asammdf()
        except LogReadError as exc:
            raise LogReadError(f"{self.path}: {exc}") from None
        self.start_ns: int | None = None

    @staticmethod
    def sniff(head: bytes) -> bool:
        """The MDF file identifier (``MDF     `` or an unfinalised ``UnFinMF ``), version 4."""
        return head[:8] in (b"MDF     ", b"UnFinMF ") and head[8:9] == b"4"

    def _open_mdf(self):
        MDF = self._mdf_class[0]
        if self.compression is None:
            return MDF(str(self.path))
        import io

        with self._open() as fh:   # asammdf seeks: a compressed log is decompressed into memory
            return MDF(io.BytesIO(fh.read()))

    def __iter__(self) -> Iterator[FrameBatch]:
        _MDF, FLAG_CG_BUS_EVENT, BUS_TYPE_CAN = self._mdf_class
        try:
            mdf = self._open_mdf()
        except Exception as exc:   # asammdf's own errors: a file it cannot open is one bad "line"
            raise LogReadError(f"{self.path}: not an MDF4 file asammdf can read ({type(exc).__name__}: {exc})"
                               ) from None
        try:
            start = mdf.header.start_time
            self._log_start(start, "MDF header block (HD) start time")
            if start.tzinfo is None:
                start = start.replace(tzinfo=UTC)
            self.start_ns = round(start.timestamp() * 1e6) * 1000
            parts = []
            for index, group in enumerate(mdf.groups):
                cg = group.channel_group
                src = cg.acq_source
                if not cg.flags & FLAG_CG_BUS_EVENT or cg.cycles_nr == 0 or src is None or src.bus_type != BUS_TYPE_CAN:
                    continue
                names = {ch.name for ch in group.channels}
                for event in ("CAN_DataFrame", "CAN_RemoteFrame", "CAN_ErrorFrame"):
                    if event in names:
                        parts += self._group(mdf, index, event, cg.cycles_nr)
                        break
        finally:
            mdf.close()
        if not parts:
            return
        t_ns, can_id, dlc, kind, bus = (np.concatenate([p[i] for p in parts]) for i in range(5))
        payload = [d for p in parts for _, d in p[5]]   # each part's (row, data) → rows of the whole
        base = np.cumsum([0] + [len(p[0]) for p in parts])[:-1]
        rows = [int(b) + r for b, p in zip(base, parts) for r, _ in p[5]]
        order = np.argsort(t_ns, kind="stable")   # the groups merged in time order
        where = np.empty_like(order)
        where[order] = np.arange(len(order))
        events = sorted((int(where[r]), d) for r, d in zip(rows, payload))
        t_ns, can_id, dlc, kind, bus = (a[order] for a in (t_ns, can_id, dlc, kind, bus))
        iface = self._channel_ids(bus)
        k = 0
        for a in range(0, len(order), BATCH_FRAMES):
            b = min(a + BATCH_FRAMES, len(order))
            ev = []
            while k < len(events) and events[k][0] < b:
                ev.append((events[k][0] - a, events[k][1]))
                k += 1
            yield FrameBatch(t_ns[a:b], can_id[a:b], dlc[a:b], kind[a:b], iface[a:b], ev)

    def _group(self, mdf, index: int, event: str, records: int) -> list[tuple]:
        """The frames of one channel group of ``event`` records, chunk by chunk: (t_ns, can_id,
        dlc, kind, bus, [(row, data) of event ids]) per chunk."""
        out = []
        for offset in range(0, records, CHUNK_RECORDS):
            try:
                sig = mdf.get(event, index, record_offset=offset, record_count=CHUNK_RECORDS, raw=False)
                rec = sig.samples
                names = set(rec.dtype.names or ())
                n = len(rec)
                t_ns = self.start_ns + np.rint(np.asarray(sig.timestamps, np.float64) * 1e9).astype(np.int64)
            except Exception as exc:   # channels asammdf cannot decode: the group's records unreadable
                self._bad(min(CHUNK_RECORDS, records - offset), f"group {index} ({event}): {type(exc).__name__}")
                continue
            self.lines += n

            def col(field: str, default: int = 0, rec=rec, names=names, n=n) -> np.ndarray:
                name = f"{event}.{field}"
                return np.asarray(rec[name]).astype(np.int64) if name in names else np.full(n, default, np.int64)

            raw_id = col("ID")
            ext = (col("IDE") != 0) | ((raw_id & 0x80000000) != 0)
            bus = col("BusChannel", 1)
            if event == "CAN_DataFrame":
                dlc = np.clip(col("DataLength"), 0, 64)
                kind = ext * EXT | (col("EDL") != 0) * FD
            elif event == "CAN_RemoteFrame":
                dlc = np.clip(col("DLC"), 0, 15)
                kind = ext * EXT | RTR
            else:
                raw_id, dlc, kind = np.zeros(n, np.int64), np.zeros(n, np.int64), np.full(n, ERR)
            can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
            kind = np.asarray(kind, np.uint8)
            events = []
            ev_rows = np.flatnonzero(_event_id(can_id) & (kind == 0))
            if ev_rows.size and f"{event}.DataBytes" in names:
                data = rec[f"{event}.DataBytes"]
                for r in ev_rows.tolist():
                    x = data[r]   # a (64,) uint8 row, or bytes (variable-length DataBytes)
                    x = bytes(x) if isinstance(x, (bytes, bytearray)) else np.asarray(x, np.uint8).ravel().tobytes()
                    events.append((r, x[:int(dlc[r])]))
            out.append((t_ns, can_id, dlc.astype(np.int16), kind, bus, events))
        return out

    def _bad(self, count: int, what: str) -> None:
        self.unreadable_lines += count
        if self.first_unreadable_line is None:
            self.first_unreadable_line = self.lines + 1
            self.stream_error = what

    def _channel_ids(self, ch: np.ndarray) -> np.ndarray:
        """Interface indices of bus channel numbers (``frames.channel_indices``)."""
        local = channel_indices(ch, self._iface_index)
        self.interfaces = list(self._iface_index)
        return local
