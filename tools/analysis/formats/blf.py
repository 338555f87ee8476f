"""Vector BLF logs (binary logging format; python-can's ``BLFWriter``): a ``LOGG`` file header,
then zlib-compressed (or stored) LOG_CONTAINER objects holding variable-length ``LOBJ`` objects,
read as :class:`FrameBatch` blocks.

Object kinds read: CAN_MESSAGE (1) and CAN_MESSAGE2 (86), CAN_FD_MESSAGE (100), CAN_FD_MESSAGE_64
(101), CAN_ERROR_EXT (73); other objects are counted as lines, not as frames; an object that
cannot be unpacked, a container that does not decompress, a missing signature: unreadable
(counted, numbered by object). Units: time stamps in ns (objects flagged TIME_TEN_MICS: ×10 µs),
relative to the file's start (python-can adds the start); the data length in bytes; channel
numbers named ``ch1``, ``ch2``….

The decompressed objects are located with numpy: runs of objects of one type and size laid end
to end as strided views (:func:`_blf_runs`), else by the 'LOBJ' signatures checked against each
object's size; their fields gathered with numpy. CAN FD and error objects, and a block whose
objects do not chain, are unpacked one by one with ``struct``.
"""

from __future__ import annotations

import datetime
import struct
import zlib
from collections.abc import Iterator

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

MAGIC = b"LOGG"


class BlfReader(FrameReader):
    """The frames of a Vector BLF log (see the module); channels named ``ch1``, ``ch2``…"""

    format = "blf"
    title = "Vector BLF"
    suffixes = (".blf",)

    @staticmethod
    def sniff(head: bytes) -> bool:
        """The file starts with ``LOGG``."""
        return head.startswith(MAGIC)

    def __iter__(self) -> Iterator[FrameBatch]:
        with self._open() as fh:
            head = fh.read(144)
            if len(head) < 8 or head[:4] != b"LOGG":
                raise LogReadError(f"{self.path}: not a BLF file (bad signature)")
            header_size = struct.unpack_from("<I", head, 4)[0]
            if len(head) >= 56:   # the start time: a SYSTEMTIME at 40 (year, month, weekday, day, h, min, s, ms)
                y, mo, _wd, d, h, mi, sec, ms = struct.unpack_from("<8H", head, 40)
                try:
                    when = datetime.datetime(y, mo, d, h, mi, sec, ms * 1000) if y else None
                except ValueError:   # no date (zeros) or not one
                    when = None
                self._log_start(when, "BLF file header (start time, SYSTEMTIME)")
            fh.read(max(0, header_size - len(head)))   # no seek: a compressed stream reads on
            tail = b""
            pending: list[bytes] = []
            size_pending = 0
            objects = 0
            while True:
                hdr = fh.read(16)
                if len(hdr) < 16:
                    break
                sig, _hs, _hv, size, otype = struct.unpack("<4sHHII", hdr)
                if sig != b"LOBJ" or size < 16:   # no object, or one shorter than its own header
                    self._blf_bad(objects + 1)
                    break
                body = fh.read(size - 16)
                fh.read(size % 4)  # containers are padded to 4 bytes
                if len(body) < size - 16:
                    self._blf_bad(objects + 1)
                    break
                if otype != 10:   # LOG_CONTAINER
                    continue
                if len(body) < 16:   # a container without its own header
                    self._blf_bad(objects + 1)
                    continue
                method = struct.unpack_from("<H", body, 0)[0]
                payload = body[16:]
                try:
                    payload = zlib.decompress(payload) if method == 2 else payload
                except zlib.error:
                    self._blf_bad(objects + 1)
                    continue
                pending.append(payload)
                size_pending += len(payload)
                if size_pending >= self.block_bytes:
                    data = tail + b"".join(pending)
                    pending, size_pending = [], 0
                    batch, tail, objects = self._blf_block(data, objects)
                    if batch is not None:
                        yield batch
            data = tail + b"".join(pending)
            if data:
                batch, tail, objects = self._blf_block(data, objects)
                if batch is not None:
                    yield batch
            self._stream_end(fh)
        self.lines = objects

    def _blf_block(self, data: bytes, objects: int) -> tuple[FrameBatch | None, bytes, int]:
        """The frames of the whole objects in ``data``, the incomplete rest, the object count.
        Vectorised when the objects are where their sizes say (no padding, no 'LOBJ' inside
        data): every field is gathered with numpy; otherwise walked one by one."""
        runs = _blf_runs(data)
        if runs is not None:
            tail_at = runs[-1][0] + runs[-1][1] * runs[-1][2] if runs else 0
            count = sum(r[2] for r in runs)
            return self._blf_strided(data, runs), data[tail_at:], objects + count
        buf = np.frombuffer(data, np.uint8)
        n = len(buf)
        if n >= 48:
            cand = np.flatnonzero((buf[:-3] == 76) & (buf[1:-2] == 79) & (buf[2:-1] == 66) & (buf[3:] == 74))
            cand = cand[cand + 16 <= n]
            if cand.size:
                words = _u32(buf, cand + 8)
                nxt = cand + words
                whole = nxt <= n
                chain = (cand[0] == 0) & np.all(nxt[:-1] == cand[1:]) & (words.min() >= 16)
                if chain:
                    cand, nxt = cand[whole], nxt[whole]
                    tail_at = int(nxt[-1]) if len(nxt) else 0
                    batch = self._blf_vector(buf, cand)
                    return batch, data[tail_at:], objects + len(cand)
        cols: list[list] = [[], [], [], [], [], []]
        pos, objects = self._blf_objects(data, 0, cols, objects)
        return (self._blf_batch(cols) if cols[0] else None), data[pos:], objects

    def _blf_strided(self, data: bytes, runs: list[tuple[int, int, int, int, int]]) -> FrameBatch | None:
        """The frames of :func:`_blf_runs`' runs: each field of a run of one object type read as
        one strided numpy view of ``data`` (CAN_MESSAGE/CAN_MESSAGE2), other frame objects one by
        one with ``struct``; runs are in file order, so are the rows."""
        parts, events, base_row = [], [], 0
        for pos, stride, k, otype, hv in runs:
            def col(off: int, dtype: str, pos=pos, stride=stride, k=k) -> np.ndarray:
                return np.ndarray((k,), dtype, data, pos + off, (stride,))
            if otype in (1, 86):
                flags, ts = col(16, "<u4"), col(24, "<u8").astype(np.int64)
                ts = np.where(flags == 1, ts * 10_000, ts)
                b = 32 if hv == 1 else 40
                cid = col(b + 4, "<u4")
                kind = (EXT * ((cid & 0x80000000) != 0) | RTR * ((col(b + 2, "u1") & 0x80) != 0)).astype(np.uint8)
                can_id = (cid & 0x1FFFFFFF).astype(np.uint32)
                dlc = np.minimum(col(b + 3, "u1"), 8).astype(np.int16)
                ch = col(b, "<u2")
                for r in np.flatnonzero(_event_id(can_id) & (kind == 0)).tolist():
                    a = pos + r * stride + b + 8
                    events.append((base_row + r, data[a:a + int(dlc[r])]))
                parts.append((ts, can_id, dlc, kind, ch))
            elif otype in (100, 101, 73):
                cols: list[list] = [[], [], [], [], [], []]
                self._blf_objects(data[pos:pos + k * stride], 0, cols, 0)
                b = self._blf_batch(cols, names_only=True)
                events += [(base_row + r, d) for r, d in b[5]]
                parts.append(b[:5])
            else:
                continue
            base_row += len(parts[-1][0])
        if not parts or not base_row:
            return None
        t_ns, can_id, dlc, kind, ch = (np.concatenate([q[i] for q in parts]) for i in range(5))
        return FrameBatch(t_ns, can_id, dlc, kind, self._channel_ids(ch), events)

    def _blf_vector(self, buf: np.ndarray, p: np.ndarray) -> FrameBatch | None:
        hv = _u16(buf, p + 6)
        otype = _u32(buf, p + 12)
        flags = _u32(buf, p + 16)
        ts = _u64(buf, p + 24)
        ts = np.where(flags == 1, ts * 10_000, ts)
        base = p + np.where(hv == 1, 32, 40)
        classic = (otype == 1) | (otype == 86)
        other = np.flatnonzero(np.isin(otype, (100, 101, 73)))
        parts = []
        if classic.any():
            b = base[classic]
            ch = _u16(buf, b)
            fl = buf[b + 2]
            dlc = np.minimum(buf[b + 3], 8).astype(np.int16)
            cid = _u32(buf, b + 4)
            kind = (EXT * ((cid & 0x80000000) != 0) | RTR * ((fl & 0x80) != 0)).astype(np.uint8)
            parts.append((np.flatnonzero(classic), ts[classic], cid & 0x1FFFFFFF, dlc, kind, ch, b + 8))
        if other.size:   # CAN FD and error objects: few in a classic log; one by one
            cols: list[list] = [[], [], [], [], [], []]
            data = buf.tobytes()
            for i in other.tolist():
                self._blf_objects(data[int(p[i]):int(p[i]) + int(_u32(buf, p[i:i + 1] + 8)[0])], 0, cols, 0)
            k = len(cols[0])
            parts.append((other[:k], np.asarray(cols[0], np.int64), np.asarray(cols[1], np.int64),
                          np.asarray(cols[2], np.int16), np.asarray(cols[3], np.uint8), np.asarray(cols[4], np.int64),
                          None, cols[5]))
        if not parts:
            return None
        rows = np.concatenate([q[0] for q in parts])
        order = np.argsort(rows, kind="stable")
        t_ns = np.concatenate([q[1] for q in parts])[order]
        can_id = np.concatenate([q[2] for q in parts]).astype(np.uint32)[order]
        dlc = np.concatenate([q[3] for q in parts])[order]
        kind = np.concatenate([q[4] for q in parts])[order]
        ch = np.concatenate([q[5] for q in parts])[order]
        iface = self._channel_ids(ch)
        payload: list[bytes | None] = []
        for q in parts:
            if q[6] is not None:
                payload.append(q[6])
        events = []
        ev_rows = np.flatnonzero(_event_id(can_id) & (kind == 0))
        if ev_rows.size:
            starts = np.concatenate([q[6] if q[6] is not None else np.full(len(q[0]), -1) for q in parts])[order]
            extra = [d for q in parts if q[6] is None for d in q[7]]
            n_classic = sum(len(q[0]) for q in parts if q[6] is not None)
            where = np.empty_like(order)
            where[order] = np.arange(len(order))
            for r in ev_rows.tolist():
                a = int(starts[r])
                if a >= 0:
                    events.append((r, buf[a:a + int(dlc[r])].tobytes()))
                else:
                    events.append((r, extra[int(order[r]) - n_classic]))
        return FrameBatch(t_ns, can_id, dlc, kind, iface, events)

    def _blf_bad(self, number: int) -> None:
        self.unreadable_lines += 1
        if self.first_unreadable_line is None:
            self.first_unreadable_line = number

    def _blf_objects(self, data: bytes, pos: int, cols: list[list], objects: int) -> tuple[int, int]:
        """Unpack the frames of the whole objects in ``data[pos:]``; returns where the first
        incomplete object starts (it continues in the next container) and the object count."""
        t_ns, ids, dlcs, kinds, chans, datas = cols
        unpack = struct.unpack_from
        end = len(data)
        while pos + 16 <= end:
            if data[pos:pos + 4] != b"LOBJ":   # objects inside a container may be padded
                nxt = data.find(b"LOBJ", pos, pos + 12)
                if nxt < 0:
                    if end - pos < 12:
                        return pos, objects
                    self._blf_bad(objects + 1)
                    nxt = data.find(b"LOBJ", pos + 1)
                    if nxt < 0:
                        return end, objects
                pos = nxt
                if pos + 16 > end:
                    break
            _sig, _hs, hv, size, otype = unpack("<4sHHII", data, pos)
            if size < 16:
                self._blf_bad(objects + 1)
                pos += 4
                continue
            if pos + size > end:
                break
            objects += 1
            flags, ts = unpack("<I4xQ", data, pos + 16)
            base = pos + (32 if hv == 1 else 40)
            ts = ts * 10_000 if flags == 1 else ts   # TIME_TEN_MICS or ns
            try:
                if otype in (1, 86):   # CAN_MESSAGE, CAN_MESSAGE2
                    ch, fl, dlc, can_id = unpack("<HBBL", data, base)
                    n = min(dlc, 8)
                    kind = EXT * bool(can_id & 0x80000000) | RTR * bool(fl & 0x80)
                    payload = data[base + 8:base + 8 + n]
                elif otype == 100:   # CAN_FD_MESSAGE
                    ch, fl, _dlc, can_id, _ft, _ac, fdf, n = unpack("<HBBLLBBB", data, base)
                    kind = EXT * bool(can_id & 0x80000000) | RTR * bool(fl & 0x80) | FD * bool(fdf & 1)
                    payload = data[base + 20:base + 20 + n]
                elif otype == 101:   # CAN_FD_MESSAGE_64
                    ch, _dlc, n, _txc, can_id, _fl, fdfl = unpack("<BBBBLLL", data, base)
                    kind = EXT * bool(can_id & 0x80000000) | RTR * bool(fdfl & 0x10) | FD * bool(fdfl & 0x1000)
                    payload = data[base + 40:base + 40 + n]
                elif otype == 73:    # CAN_ERROR_EXT
                    ch, can_id, n, kind, payload = unpack("<H", data, base)[0], 0, 0, ERR, b""
                else:
                    pos += size
                    continue
            except struct.error:
                self._blf_bad(objects)
                pos += size
                continue
            t_ns.append(ts)
            ids.append(can_id & 0x1FFFFFFF)
            dlcs.append(n)
            kinds.append(kind)
            chans.append(ch)
            datas.append(payload)
            pos += size
        return pos, objects

    def _blf_batch(self, cols: list[list], names_only: bool = False):
        """The unpacked objects' columns as a FrameBatch (``names_only``: as the tuple t_ns,
        can_id, dlc, kind, channel numbers, events, for :meth:`_blf_strided`)."""
        t_ns = np.asarray(cols[0], np.int64)
        if names_only:
            can_id = np.asarray(cols[1], np.uint32)
            kind = np.asarray(cols[3], np.uint8)
            ev = np.flatnonzero(_event_id(can_id) & (kind == 0))
            return (t_ns, can_id, np.asarray(cols[2], np.int16), kind, np.asarray(cols[4], np.int64),
                    [(int(i), cols[5][i]) for i in ev])
        can_id = np.asarray(cols[1], np.uint32)
        kind = np.asarray(cols[3], np.uint8)
        ev = np.flatnonzero(_event_id(can_id) & (kind == 0))
        return FrameBatch(t_ns, can_id, np.asarray(cols[2], np.int16), kind,
                          self._channel_ids(np.asarray(cols[4], np.int64)), [(int(i), cols[5][i]) for i in ev])

    def _channel_ids(self, ch: np.ndarray) -> np.ndarray:
        """Indices into ``interfaces`` of BLF channel numbers (``frames.channel_indices``)."""
        local = channel_indices(ch, self._iface_index)
        self.interfaces = list(self._iface_index)
        return local


_LOBJ = int.from_bytes(b"LOBJ", "little")
MAX_RUNS = 256   # a block of more runs of one object type (mixed traffic) takes the signature search


def _blf_runs(data: bytes) -> list[tuple[int, int, int, int, int]] | None:
    """``data`` (decompressed container bytes) as runs of objects of one type, size and header
    version laid end to end: (start, stride, count, type, header version) in order, the last run
    ending where the first incomplete object starts. A stride is the object's size plus python-can's
    padding to 4 bytes (none after CAN_FD_MESSAGE_64). None when the objects do not chain (a
    signature or size out of place) or there are more than MAX_RUNS runs: the caller searches."""
    n, pos, runs = len(data), 0, []
    while pos + 16 <= n:
        sig, hv, size, otype = struct.unpack_from("<I2xHII", data, pos)
        if sig != _LOBJ or size < 16 or len(runs) >= MAX_RUNS:
            return None
        if otype in (1, 86) and size < (32 if hv == 1 else 40) + 16:   # too short for its fields
            return None
        if pos + size > n:
            break
        stride = size + (0 if otype == 101 else size % 4)
        k = (n - pos - size) // stride + 1
        same = ((np.ndarray((k,), "<u4", data, pos, (stride,)) == _LOBJ)
                & (np.ndarray((k,), "<u4", data, pos + 8, (stride,)) == size)
                & (np.ndarray((k,), "<u4", data, pos + 12, (stride,)) == otype)
                & (np.ndarray((k,), "<u2", data, pos + 6, (stride,)) == hv))
        k = k if same.all() else int(np.argmin(same))
        runs.append((pos, stride, k, otype, hv))
        pos += k * stride
    return runs


def _u16(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return buf[pos].astype(np.int64) | (buf[pos + 1].astype(np.int64) << 8)


def _u32(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return _u16(buf, pos) | (_u16(buf, pos + 2) << 16)


def _u64(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return _u32(buf, pos) | (_u32(buf, pos + 4) << 32)
