"""Vectorised readers of candump ``-L`` logs, Vector ASC and BLF: CAN frames as numpy columns, in
blocks, so an hour-long log is read in bounded memory.

Text logs (candump, ASC) are read in blocks of whole lines (2 MB). Nearly every line of a log is
a classic data frame laid out like its neighbours (the same time-stamp width, interface name and
id column): those are checked and cut with numpy alone. The first bytes of each line are gathered
into a row of cells, every byte checked against the range(s) its column allows eight bytes at a
time (SWAR on uint64 words: one addition sets a byte's high bit where the byte is ≥ a bound), and
the fields read as words too (decimal and hex digits by SWAR into exact integers: candump keeps 8
decimals, 10 ns). The check accepts only lines the format's regex (``CANDUMP_RE`` / ``ASC_RE``)
accepts, with the same fields (tests/test_canlog_checked.py holds it to RE2's captures). The other
lines (CAN FD, remote and error frames, other layouts, garbage) go to RE2 in pyarrow's compute
kernels (one match without captures per line format, then the captures), so a clean log never
imports pyarrow. Chosen: numpy for the common path, no Python code per line; pyarrow (already a
core dependency, for the Parquet timeline) for the regexes; polars would be a new dependency. A
line that is not a frame is counted, with the number of the first such line; blank lines and an
ASC file's header and trigger-block lines are structure, not counted.

BLF (zlib-compressed containers of variable-length objects): the decompressed objects are located
with numpy (the 'LOBJ' signatures, checked against each object's size) and their fields gathered
with numpy; CAN FD and error objects, and a block whose objects do not chain, are unpacked one by
one with ``struct``. BLF time stamps are relative to the file's start (python-can adds the start).
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wmr_hil_errors import WmrHilError

if TYPE_CHECKING:
    import pyarrow as pa

EXT, RTR, ERR, FD = 1, 2, 4, 8           # FrameBatch.kind bits
CAN_ERR_FLAG = 0x20000000
BLOCK_BYTES = 2 << 20                    # read per block (~60 k candump lines): its arrays stay in the CPU caches


def _arrow():
    """pyarrow and its compute kernels, imported when a text log is read (a BLF log needs neither)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    return pa, pc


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


class LogReadError(WmrHilError, ValueError):
    """A file that is no readable CAN log; one line."""


class CanLogReader:
    """Iterate :class:`FrameBatch` blocks of a candump/ASC/BLF log; counts as it goes.

    After iteration: ``lines``, ``unreadable_lines``, ``first_unreadable_line`` (1-based; for
    BLF the object number), ``interfaces`` (names in order of appearance).
    """

    def __init__(self, path: str | Path, block_bytes: int = BLOCK_BYTES) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise LogReadError(f"{self.path}: no such file")
        self.format = {".log": "candump", ".asc": "asc", ".blf": "blf"}.get(self.path.suffix.lower())
        if self.format is None:
            raise LogReadError(f"{self.path}: not a CAN log (.log, .asc or .blf)")
        self.block_bytes = block_bytes
        self.lines = 0
        self.unreadable_lines = 0
        self.first_unreadable_line: int | None = None
        self.interfaces: list[str] = []
        self._iface_index: dict[str, int] = {}
        self._asc_decimal = False

    def __iter__(self) -> Iterator[FrameBatch]:
        if self.format == "blf":
            yield from self._blf()
        else:
            yield from self._text()

    # ---------------------------------------------------------------- text logs
    def _blocks(self) -> Iterator[bytes]:
        """The file in blocks of whole lines (the last one given a newline if it has none)."""
        with open(self.path, "rb") as fh:
            tail = b""
            while True:
                chunk = fh.read(self.block_bytes)
                buf = tail + chunk if tail else chunk
                if not buf:
                    return
                if chunk:
                    cut = buf.rfind(b"\n") + 1
                    if cut == 0:
                        tail = buf
                        continue
                    buf, tail = (buf, b"") if cut == len(buf) else (buf[:cut], buf[cut:])
                else:
                    tail = b""
                    if not buf.endswith(b"\n"):
                        buf += b"\n"
                yield buf
                if not chunk:
                    return

    def _count_bad(self, bad: np.ndarray, first_line: int | np.ndarray) -> None:
        """Count the ``bad`` lines; ``first_line``: the number of the first line, or every line's."""
        if bad.any():
            self.unreadable_lines += int(bad.sum())
            if self.first_unreadable_line is None:
                i = int(np.argmax(bad))
                self.first_unreadable_line = first_line + i if isinstance(first_line, int) else int(first_line[i])

    def _iface_ids(self, names: pa.Array) -> np.ndarray:
        """Indices into ``interfaces``; ASC and BLF channel numbers are named ``ch1``, ``ch2``…"""
        pc = _arrow()[1]
        enc = pc.dictionary_encode(names)   # binary: a name need not be UTF-8 (decoded as _iface_keys does)
        prefix = "" if self.format == "candump" else "ch"
        local = [self._iface_index.setdefault(prefix + n.decode("utf-8", "replace"), len(self._iface_index))
                 for n in enc.dictionary.to_pylist()]
        self.interfaces = list(self._iface_index)
        return np.asarray(local, np.int16)[enc.indices.to_numpy(zero_copy_only=False)]

    def _text(self) -> Iterator[FrameBatch]:
        first_line = 1
        for buf in self._blocks():
            ends = np.flatnonzero(np.frombuffer(buf, np.uint8) == 10) + 1
            n = len(ends)
            self.lines += n
            if self.format == "candump":
                batch = self._candump_block(buf, ends, first_line)
            else:
                batch = self._asc_block(buf, ends, first_line)
            first_line += n
            if batch is not None and len(batch):
                yield batch

    def _candump_block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        """A block of candump lines: the plain data frames laid out like the block's first line
        (nearly all lines) checked and cut with numpy alone; the other lines through RE2
        (:meth:`_candump`), merged back in line order. pyarrow is imported only for those."""
        n = len(ends)
        starts = np.concatenate(([0], ends[:-1]))
        lay = None
        for probe in (0, n // 2):
            lay = _fast_layout(buf[starts[probe]:ends[probe]])
            if lay is not None:
                break
        ok, fast = np.zeros(n, bool), None
        if lay is not None:
            raw = np.concatenate((np.zeros(16, np.uint8), np.frombuffer(buf, np.uint8), np.zeros(128, np.uint8)))
            ok, fast = _candump_checked(raw, starts + 16, ends + 16, lay, b"\r" in buf)
        fb = None
        if fast is not None:
            st = starts + 16 if ok.all() else starts[ok] + 16
            fb = self._plain_batch(raw, st + lay[4] + 1, *fast)
            if ok.all():
                return fb
        pa = _arrow()[0]
        rest = np.flatnonzero(~ok)
        got = self._candump(_arrow_lines(buf, ends).take(pa.array(rest)), rest + first_line)
        if got is None:
            return fb
        slow, frame_rows = got
        if fb is None:
            return slow
        return _concat([fb, slow], np.argsort(np.concatenate((np.flatnonzero(ok), rest[frame_rows])), kind="stable"))

    def _plain_batch(self, raw: np.ndarray, data_start: np.ndarray, t_ns: np.ndarray, raw_id: np.ndarray,
                     id_len: int, dlc: np.ndarray, names: np.ndarray) -> FrameBatch:
        """The FrameBatch of :func:`_candump_checked`'s lines (classic data frames, one id length)."""
        ext = id_len > 3                                  # python-can's rule: more than 3 digits
        if ext:
            err = (raw_id & CAN_ERR_FLAG) != 0
            kind = (EXT | err * ERR).astype(np.uint8)
            can_id = (raw_id & 0x1FFFFFFF).astype(np.uint32)
        else:
            kind = np.zeros(len(raw_id), np.uint8)
            can_id = (raw_id & 0x7FF).astype(np.uint32)
        events = _event_payloads(raw, can_id, kind, data_start, dlc)
        return FrameBatch(t_ns, can_id, dlc, kind, self._iface_keys(names), events)

    def _candump(self, lines: pa.BinaryArray, line_numbers: np.ndarray) -> tuple[FrameBatch, np.ndarray] | None:
        """Lines checked by one RE2 match (no captures: fast), then cut by byte positions with
        numpy; lines in an unusual layout (leading blanks, several spaces) take the capture path.
        The batch and which of ``lines`` its rows are."""
        pa, pc = _arrow()
        ok = pc.match_substring_regex(lines, CANDUMP_RE).to_numpy(zero_copy_only=False)
        if not ok.all():
            blank = pc.match_substring_regex(lines, r"^\s*$").to_numpy(zero_copy_only=False)
            self._count_bad(~ok & ~blank, line_numbers)
        rows = np.flatnonzero(ok)
        if rows.size == 0:
            return None
        pad = np.zeros(16, np.uint8)
        raw = np.concatenate((pad, np.frombuffer(lines.buffers()[2], np.uint8), pad))
        offsets = np.frombuffer(lines.buffers()[1], np.int32)[:len(lines) + 1].astype(np.int64) + 16
        if rows.size == len(lines):   # the usual block: every line a frame
            fast = _candump_positions(raw, offsets[:-1], offsets[1:])
        else:
            fast = _candump_positions(raw, offsets[rows], offsets[rows + 1])
        if fast is None:
            return self._candump_captures(lines.filter(pa.array(ok))), rows
        t_ns, raw_id, id_len, dlc, fd, rtr, name_start, name_end, data_start, good = fast
        if not good.all():   # odd layout: those lines through the capture path, merged back in line order
            slow = self._candump_captures(lines.take(pa.array(rows[~good])))
            keep = np.flatnonzero(good)
            b = self._candump_batch(raw, t_ns[keep], raw_id[keep], id_len[keep], dlc[keep], fd[keep], rtr[keep],
                                    name_start[keep], name_end[keep], data_start[keep])
            order = np.argsort(np.concatenate((rows[good], rows[~good])), kind="stable")
            return _concat([b, slow], order), rows
        return self._candump_batch(raw, t_ns, raw_id, id_len, dlc, fd, rtr, name_start, name_end, data_start), rows

    def _candump_batch(self, raw, t_ns, raw_id, id_len, dlc, fd, rtr, name_start, name_end, data_start) -> FrameBatch:
        ext = id_len > 3                                  # python-can's rule: more than 3 digits
        err = (raw_id & CAN_ERR_FLAG) != 0
        kind = (ext * EXT | rtr * RTR | err * ERR | fd * FD).astype(np.uint8)
        can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        iface = self._iface_bytes(raw, name_start, name_end)
        events = _event_payloads(raw, can_id, kind, data_start, dlc)
        return FrameBatch(t_ns, can_id, dlc.astype(np.int16), kind, iface, events)

    def _iface_bytes(self, raw: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Interface indices from the name bytes (names up to 16 bytes: Linux's IFNAMSIZ), keyed
        as two little-endian words; one interface (the usual case) costs one comparison."""
        length = np.minimum(end - start, 16)
        lo, longest = int(length.min()), int(length.max())
        width = 8 if longest <= 8 else 16
        cells = np.lib.stride_tricks.sliding_window_view(raw, width)[np.minimum(start, len(raw) - width)]
        if lo == longest:   # one name length in the block (the usual case): one slice
            cells[:, lo:] = 0
        else:
            cells[np.arange(width) >= length[:, None]] = 0
        return self._iface_keys(cells.view("<u8"))

    def _iface_keys(self, keys: np.ndarray) -> np.ndarray:
        """Interface indices of names given as (n, 1 or 2) little-endian words, zero-filled."""
        if (keys == keys[0]).all():
            uniq, inv = keys[:1], np.zeros(len(keys), np.int64)
        else:
            uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        prefix = "" if self.format == "candump" else "ch"
        names = [prefix + u.astype("<u8").tobytes().rstrip(b"\0").decode("utf-8", "replace") for u in uniq]
        local = [self._iface_index.setdefault(name, len(self._iface_index)) for name in names]
        self.interfaces = list(self._iface_index)
        return np.asarray(local, np.int16)[inv.ravel()]

    def _candump_captures(self, lines: pa.BinaryArray) -> FrameBatch:
        pa, pc = _arrow()
        m = pc.extract_regex(lines, CANDUMP_RE)
        t_ns = _time_ns(m.field("sec"), m.field("frac"))
        id_txt = m.field("id")
        raw_id = _hex(id_txt)
        ext = pc.binary_length(id_txt).to_numpy() > 3            # python-can's rule: more than 3 digits
        fd = pc.binary_length(m.field("fd")).to_numpy() > 0
        rtr_txt = m.field("rtr")
        rtr = pc.binary_length(rtr_txt).to_numpy() > 0
        data = m.field("data")
        dlc = (pc.binary_length(data).to_numpy() // 2).astype(np.int16)
        if rtr.any():
            rdlc = pc.binary_length(rtr_txt).to_numpy() > 1
            if rdlc.any():
                digits = _hex(pc.if_else(pa.array(rdlc), pc.utf8_slice_codeunits(rtr_txt.cast(pa.string()), 1, 2),
                                         pa.scalar("0")).cast(pa.binary()))
                dlc = np.where(rtr & rdlc, digits, dlc).astype(np.int16)
        err = (raw_id & CAN_ERR_FLAG) != 0
        kind = (ext * EXT | rtr * RTR | err * ERR | fd * FD).astype(np.uint8)
        can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        iface = self._iface_ids(m.field("iface"))
        return FrameBatch(t_ns, can_id, dlc, kind, iface, _events(can_id, kind, data))

    def _asc_block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        """A block of ASC lines: classic frames in the columns of a line of the block (python-can's
        and CANoe's fixed columns; a few layouts a block, as the time stamp widens) checked and
        cut with numpy alone (:func:`_asc_checked`); the other lines through RE2 (:meth:`_asc`),
        merged back in line order — unless they are only a few header lines, which Python's
        ``re`` tells from garbage without pyarrow."""
        n = len(ends)
        starts = np.concatenate(([0], ends[:-1]))
        if first_line == 1:
            self._asc_decimal = b"base dec" in buf[:int(ends[min(n, 20) - 1])]
        ok = np.zeros(n, bool)
        batches, where = [], []
        if not self._asc_decimal:
            raw = np.concatenate((np.zeros(16, np.uint8), np.frombuffer(buf, np.uint8), np.zeros(128, np.uint8)))
            st, en = starts + 16, ends + 16
            todo = np.arange(n)
            for _ in range(8):
                lay = next((lay for r in todo[:64].tolist()
                            if (lay := _asc_layout(buf[int(starts[r]):int(ends[r])])) is not None), None)
                if lay is None:
                    break
                got, fast = _asc_checked(raw, st[todo], en[todo], lay)
                if fast is None:
                    break
                rows = todo[got]
                batches.append(self._asc_plain_batch(raw, st[rows], en[rows], lay, fast))
                where.append(rows)
                ok[rows] = True
                todo = todo[~got]
                if todo.size == 0:
                    break
        rest = np.flatnonzero(~ok)
        if rest.size and not self._asc_rest_needs_no_frames(buf, starts[rest], ends[rest], rest + first_line):
            pa = _arrow()[0]
            got = self._asc(_arrow_lines(buf, ends).take(pa.array(rest)), rest + first_line)
            if got is not None:
                batches.append(got[0])
                where.append(rest[got[1]])
        if not batches:
            return None
        if len(batches) == 1:
            return batches[0]
        return _concat(batches, np.argsort(np.concatenate(where), kind="stable"))

    def _asc_rest_needs_no_frames(self, buf: bytes, starts: np.ndarray, ends: np.ndarray,
                                  line_numbers: np.ndarray) -> bool:
        """True if these (few) lines hold no frame by the check regexes, tried with Python's
        ``re`` (its \\s and \\d take all RE2's do: no frame RE2 would see is missed); their
        unreadable ones are then counted here. False (nothing counted): RE2 must look at them."""
        if len(starts) > 256:
            return False
        lines = [buf[int(a):int(b)] for a, b in zip(starts, ends)]
        if any(b"\x0b" in line for line in lines):   # a vertical tab: blank to Python's re, not to RE2
            return False
        if any(rx.match(line) for line in lines for rx in _ASC_PY_CHECKS):
            return False
        self._count_bad(np.array([_ASC_PY_STRUCTURE.match(line) is None for line in lines]), line_numbers)
        return True

    def _asc_plain_batch(self, raw: np.ndarray, st: np.ndarray, en: np.ndarray, lay: tuple[int, ...],
                         fast: tuple) -> FrameBatch:
        """The FrameBatch of :func:`_asc_checked`'s lines."""
        t_ns, raw_id, ext, rtr, dlc, names = fast
        kind = (ext * EXT | rtr * RTR).astype(np.uint8)
        can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        events = []
        for r in np.flatnonzero(_event_id(can_id) & (kind == 0)).tolist():   # the data as ASC_RE's group reads it
            a = int(st[r]) + lay[-1] + 1
            text = _ASC_DATA_PY.match(raw[a:int(en[r])].tobytes()).group(0)
            events.append((r, bytes.fromhex(text.replace(b" ", b"").decode())))
        return FrameBatch(t_ns, can_id, dlc, kind, self._iface_keys(names), events)

    def _asc(self, lines: pa.BinaryArray, line_numbers: np.ndarray) -> tuple[FrameBatch, np.ndarray] | None:
        """The lines :meth:`_asc_block` leaves (CAN FD, error frames, other layouts, ``base dec``,
        structure, garbage): checked by RE2 matches (no captures), the frames cut by RE2's
        captures. The batch and which of ``lines`` its rows are."""
        pa, pc = _arrow()
        def match(rx, rows=None, **kw):
            sub = lines if rows is None else lines.take(pa.array(rows))
            return pc.match_substring_regex(sub, rx, **kw).to_numpy(zero_copy_only=False)
        ok_c = match(_ASC_CHECK)
        frames = ok_c.copy()
        other = np.flatnonzero(~ok_c)   # few: CAN FD, error frames, the header, garbage
        if other.size:
            frames[other] = match(_ASC_FD_CHECK, other) | match(_ASC_ERR_CHECK, other)
            other = np.flatnonzero(~frames)
            if other.size:
                bad = np.zeros(len(lines), bool)
                bad[other] = ~match(ASC_STRUCTURE_RE, other, ignore_case=True)
                self._count_bad(bad, line_numbers)
        rows = np.flatnonzero(frames)
        if rows.size == 0:
            return None
        batch = self._asc_captures(lines.take(pa.array(rows)))
        return None if batch is None else (batch, rows)

    def _asc_captures(self, lines: pa.BinaryArray) -> FrameBatch | None:
        pa, pc = _arrow()
        classic = pc.extract_regex(lines, ASC_RE)
        fdm = pc.extract_regex(lines, ASC_FD_RE)
        errm = pc.extract_regex(lines, ASC_ERR_RE)
        ok_c = classic.is_valid().to_numpy(zero_copy_only=False)
        ok_f = fdm.is_valid().to_numpy(zero_copy_only=False)
        ok_e = errm.is_valid().to_numpy(zero_copy_only=False)
        parts = []
        radix = 10 if self._asc_decimal else 16
        if ok_c.any():
            m = classic.filter(pa.array(ok_c))
            raw_id = _hex(m.field("id"), radix)
            ext = pc.binary_length(m.field("x")).to_numpy() > 0
            rtr = pc.equal(m.field("dr"), pa.scalar(b"r")).to_numpy(zero_copy_only=False)
            dlc = _hex(m.field("dlc")).astype(np.int16)
            data = pc.replace_substring(m.field("data"), b" ", b"")
            parts.append((np.flatnonzero(ok_c), _time_ns(m.field("sec"), m.field("frac")), raw_id, dlc,
                          ext * EXT | rtr * RTR, m.field("ch"), data))
        if ok_f.any():
            m = fdm.filter(pa.array(ok_f))
            raw_id = _hex(m.field("id"), radix)
            ext = pc.binary_length(m.field("x")).to_numpy() > 0
            dlc = _dec(m.field("len")).astype(np.int16)
            data = pc.replace_substring(m.field("data"), b" ", b"")
            parts.append((np.flatnonzero(ok_f), _time_ns(m.field("sec"), m.field("frac")), raw_id, dlc,
                          ext * EXT | FD, m.field("ch"), data))
        if ok_e.any():
            m = errm.filter(pa.array(ok_e))
            k = len(m)
            parts.append((np.flatnonzero(ok_e), _time_ns(m.field("sec"), m.field("frac")), np.zeros(k, np.int64),
                          np.zeros(k, np.int16), np.full(k, ERR), m.field("ch"), pa.array([b""] * k, pa.binary())))
        if not parts:
            return None
        rows = np.concatenate([p[0] for p in parts])
        order = np.argsort(rows, kind="stable")
        t_ns = np.concatenate([p[1] for p in parts])[order]
        raw_id = np.concatenate([p[2] for p in parts])[order]
        dlc = np.concatenate([p[3] for p in parts])[order]
        kind = np.concatenate([np.asarray(p[4], np.uint8) for p in parts])[order]
        ext = (kind & EXT) != 0
        can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        ch = pa.concat_arrays([p[5] for p in parts]).take(pa.array(order))
        data = pa.concat_arrays([p[6] for p in parts]).take(pa.array(order))
        return FrameBatch(t_ns, can_id, dlc, kind, self._iface_ids(ch), _events(can_id, kind, data))

    # ---------------------------------------------------------------- BLF
    def _blf(self) -> Iterator[FrameBatch]:
        with open(self.path, "rb") as fh:
            head = fh.read(144)
            if len(head) < 8 or head[:4] != b"LOGG":
                raise LogReadError(f"{self.path}: not a BLF file (bad signature)")
            header_size = struct.unpack_from("<I", head, 4)[0]
            fh.seek(header_size)
            tail = b""
            pending: list[bytes] = []
            size_pending = 0
            objects = 0
            while True:
                hdr = fh.read(16)
                if len(hdr) < 16:
                    break
                sig, _hs, _hv, size, otype = struct.unpack("<4sHHII", hdr)
                if sig != b"LOBJ":
                    self._blf_bad(objects + 1)
                    break
                body = fh.read(size - 16)
                fh.read(size % 4)  # containers are padded to 4 bytes
                if len(body) < size - 16:
                    self._blf_bad(objects + 1)
                    break
                if otype != 10:   # LOG_CONTAINER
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
        """Indices into ``interfaces`` of BLF channel numbers (named ``ch1``, ``ch2``… in order of
        appearance); one channel (the usual case) costs one comparison."""
        if len(ch) and (ch == ch[0]).all():
            uniq, first, inv = ch[:1], np.zeros(1, np.int64), np.zeros(len(ch), np.int64)
        else:
            uniq, first, inv = np.unique(ch, return_index=True, return_inverse=True)
        local = np.zeros(len(uniq), np.int16)
        for i in np.argsort(first).tolist():
            local[i] = self._iface_index.setdefault(f"ch{int(uniq[i])}", len(self._iface_index))
        self.interfaces = list(self._iface_index)
        return local[inv.ravel()]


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


def _first_after(positions: np.ndarray, after: np.ndarray) -> np.ndarray:
    """For each ``after``, the first of the sorted ``positions`` ≥ it (len(buffer) when none)."""
    k = np.searchsorted(positions, after)
    return np.append(positions, np.iinfo(np.int64).max)[k]


def _digits(raw: np.ndarray, start: np.ndarray, end: np.ndarray, width: int, table: np.ndarray,
            radix: int, right: bool = True) -> np.ndarray:
    """The numbers written in ``raw[start:end]`` (at most ``width`` digits; ``right``: right-aligned,
    else the first ``width`` digits as a fraction scaled to ``radix ** width``); one gather of n
    bytes per digit column (only as many columns as the longest field), masks only where a field
    is shorter than the longest."""
    n_len = end - start
    longest, shortest = int(n_len.max()), int(n_len.min())
    used = min(width, longest)
    acc = np.zeros(len(start), np.int64)
    top = len(raw) - 1
    for j in range(used):
        idx = end - used + j if right else start + j
        d = table[raw[np.clip(idx, 0, top)] if j == 0 or j == used - 1 else raw[idx]]
        acc *= radix
        if (right and j < used - shortest) or (not right and j >= shortest):
            acc += np.where(idx >= start if right else idx < end, d, 0)
        else:
            acc += d
    if not right and used < width:
        acc *= radix ** (width - used)
    return acc


def _swar8(words: np.ndarray) -> np.ndarray:
    """Eight ASCII decimal digits per little-endian uint64 to their value (SWAR: three
    multiply-shift steps instead of eight digit steps)."""
    x = (words - np.uint64(0x3030303030303030)) & np.uint64(0x0F0F0F0F0F0F0F0F)
    x = (x * np.uint64(2561)) >> np.uint64(8)
    x = ((x & np.uint64(0x00FF00FF00FF00FF)) * np.uint64(6553601)) >> np.uint64(16)
    x = ((x & np.uint64(0x0000FFFF0000FFFF)) * np.uint64(42949672960001)) >> np.uint64(32)
    return x.astype(np.int64)


def _decimal_fields(win: np.ndarray, start: np.ndarray, end: np.ndarray, right: bool) -> np.ndarray:
    """16 bytes of each field as an (n, 16) array, digits right-aligned (``right``) or left-aligned,
    the rest '0'; ``win`` is the sliding 16-byte window view of the buffer."""
    length = end - start
    cells = win[end - 16] if right else win[start]
    lo, hi = int(length.min()), int(length.max())
    cells = np.array(cells)
    if lo == hi:   # the usual case: one width in the whole block
        if right:
            cells[:, :16 - lo] = 48
        else:
            cells[:, lo:] = 48
    else:
        cols = np.arange(16)
        pad = cols < (16 - length)[:, None] if right else cols >= length[:, None]
        cells[pad] = 48
    return cells


def _candump_fast(raw: np.ndarray, st: np.ndarray, en: np.ndarray):
    """Field positions of regex-checked candump lines ``raw[st:en]`` in the usual layout
    ``(sec.frac) iface id#data[ flag]``; ``good`` False where the layout differs. ``raw`` must
    have 16 bytes before the first line and after the last (the sliding windows)."""
    if st.size == 0:
        return None
    lo, hi = int(st[0]), int(en[-1])
    seg = raw[lo:hi]
    spaces = np.append(np.flatnonzero(seg == 32) + lo, [np.iinfo(np.int64).max] * 3)
    k = np.searchsorted(spaces, st)
    s1, s2, s3 = spaces[k], spaces[k + 1], spaces[k + 2]
    h = _first_after(np.flatnonzero(seg == 35) + lo, s2)
    dot = _first_after(np.flatnonzero(seg == 46) + lo, st)
    tok_end = np.minimum(s3, en - 1)
    cp = s1 - 1
    good = (raw[st] == 40) & (raw[np.maximum(cp, 0)] == 41) & (dot < cp) & (s2 > s1 + 1) & (h < en) & (s2 < en)
    good &= (cp - dot - 1 <= 8) & (dot - st - 1 <= 16) & (h < tok_end)
    # a tab or CR next to a separating space belongs to the blanks (RE2's \s), not to a field
    top = len(raw) - 1
    for at in (s1 + 1, s2 - 1, s2 + 1):
        good &= raw[np.clip(at, 0, top)] > 32
    if not good.all():
        st, dot, cp, s1, s2, h, tok_end = (np.where(good, a, st) for a in (st, dot, cp, s1, s2, h, tok_end))
        dot, cp, h, tok_end = np.maximum(dot, st + 2), np.maximum(cp, st + 3), np.maximum(h, st + 4), \
            np.maximum(tok_end, st + 5)
    win = np.lib.stride_tricks.sliding_window_view(raw, 16)
    sec_words = _decimal_fields(win, st + 1, dot, True).view("<u8")
    sec = _swar8(sec_words[:, 0]) * 100_000_000 + _swar8(sec_words[:, 1])
    frac = _swar8(_decimal_fields(win, dot + 1, cp, False).view("<u8")[:, 0]) * 10   # 8 digits: 10 ns
    raw_id = _digits(raw, s2 + 1, h, 8, _HEXVAL0, 16)
    nxt = raw[h + 1]
    fd = nxt == 35
    rtr = nxt == 82
    data_start = np.where(fd, h + 3, h + 1)
    dlc = np.where(rtr, 0, (tok_end - data_start) // 2)
    good &= ~rtr & ~(fd & (raw[np.clip(h + 3, 0, top)] == 82))   # remote frames (also FD 'R'): the
    # capture path (how 'R', a length digit and data split is the regex's)
    return (sec * 1_000_000_000 + frac, raw_id, h - s2 - 1, dlc, fd, rtr, s1 + 1, s2, data_start, good)


def _u16(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return buf[pos].astype(np.int64) | (buf[pos + 1].astype(np.int64) << 8)


def _u32(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return _u16(buf, pos) | (_u16(buf, pos + 2) << 16)


def _u64(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    return _u32(buf, pos) | (_u32(buf, pos + 4) << 32)


def _layout(line: bytes) -> tuple[int, int, int, int, int] | None:
    """Offsets of '.', ')', the two spaces and '#' in a candump line of the usual layout."""
    try:
        dot, cp = line.index(b"."), line.index(b")")
        s1 = cp + 1
        s2 = line.index(b" ", s1 + 1)
        h = line.index(b"#", s2)
    except ValueError:
        return None
    if not (line[:1] == b"(" and line[s1:s1 + 1] == b" " and dot < cp and s2 > s1 + 1 and cp - dot - 1 <= 8
            and dot <= 17):
        return None
    return dot, cp, s1, s2, h


def _candump_positions(raw: np.ndarray, st: np.ndarray, en: np.ndarray):
    """:func:`_candump_fast`'s result, taking a shortcut for the lines laid out like the block's
    first line (same time stamp width, interface name length and id length: nearly all lines of
    a log): their separators are checked at fixed offsets instead of searched for."""
    lay = _layout(raw[st[0]:en[0]].tobytes()) if st.size else None
    if lay is None:
        return _candump_fast(raw, st, en)
    dot, cp, s1, s2, h = lay
    same = ((raw[st] == 40) & (raw[st + dot] == 46) & (raw[st + cp] == 41) & (raw[st + s1] == 32)
            & (raw[st + s2] == 32) & (raw[st + h] == 35) & (en - st > h + 1)
            & (raw[st + s1 + 1] > 32) & (raw[st + s2 - 1] > 32) & (raw[st + s2 + 1] > 32))   # not blanks
    for j in range(s2 + 1, h):   # the id: hex digits (a line of a shorter id may have its next '#' at h)
        same &= _HEXVAL[raw[st + j]] >= 0
    if not same.all():
        fixed = _candump_fixed(raw, st[same], en[same], lay)
        other = _candump_fast(raw, st[~same], en[~same])
        if other is None:
            return fixed
        out = []
        for a, b in zip(fixed, other):
            col = np.empty(len(st), np.result_type(a, b))
            col[same], col[~same] = a, b
            out.append(col)
        return tuple(out)
    return _candump_fixed(raw, st, en, lay)


def _candump_fixed(raw: np.ndarray, st: np.ndarray, en: np.ndarray, lay: tuple[int, int, int, int, int]):
    dot, cp, s1, s2, h = lay
    n = len(st)
    win = np.lib.stride_tricks.sliding_window_view(raw, 16)
    sec_cells = np.array(win[st + dot - 16])
    sec_cells[:, :16 - (dot - 1)] = 48
    sec_words = sec_cells.view("<u8")
    sec = _swar8(sec_words[:, 0]) * 100_000_000 + _swar8(sec_words[:, 1])
    frac_cells = np.lib.stride_tricks.sliding_window_view(raw, 8)[st + dot + 1]
    frac_cells[:, cp - dot - 1:] = 48
    frac = _swar8(frac_cells.view("<u8")[:, 0]) * 10
    id_len = h - s2 - 1
    raw_id = np.zeros(n, np.int64)
    for j in range(id_len):
        raw_id = raw_id * 16 + _HEXVAL0[raw[st + s2 + 1 + j]]
    nxt = raw[st + h + 1]
    fd = nxt == 35
    rtr = nxt == 82
    data_start = st + np.where(fd, h + 3, h + 1)
    e = en - 1                                   # the newline; before it maybe '\r' and ' R' / ' T'
    e = np.where(raw[e - 1] == 13, e - 1, e)
    e = np.where(raw[e - 2] == 32, e - 2, e)
    dlc = np.where(rtr, 0, (e - data_start) // 2)
    rtr |= fd & (raw[st + h + 3] == 82)
    return (sec * 1_000_000_000 + frac, raw_id, np.full(n, id_len), dlc, fd, rtr, st + s1 + 1, st + s2, data_start,
            ~rtr)   # remote frames: the capture path, as in _candump_fast


def _arrow_lines(buf: bytes, ends: np.ndarray) -> pa.BinaryArray:
    """The lines of ``buf`` (ending at ``ends``) as one pyarrow binary array, without a copy."""
    pa = _arrow()[0]
    offsets = np.concatenate(([0], ends)).astype(np.int32)
    return pa.BinaryArray.from_buffers(pa.binary(), len(ends), [None, pa.py_buffer(offsets), pa.py_buffer(buf)])


def _fast_layout(line: bytes) -> tuple[int, int, int, int, int] | None:
    """:func:`_layout` of a line :func:`_candump_checked` can take as its block's layout: at least
    one digit each side of the '.', an id of 1–8 digits, an interface name of at most 16 bytes."""
    lay = _layout(line)
    if lay is None:
        return None
    dot, cp, s1, s2, h = lay
    return lay if dot >= 2 and cp - dot >= 2 and 1 <= h - s2 - 1 <= 8 and s2 - s1 - 1 <= 16 else None


# ---------------------------------------------------------------- candump without pyarrow
_H = 0x8080808080808080
_CHECK_LINES = 1 << 15   # lines checked at a time (the word arrays stay in the cache)


def _candump_checked(raw: np.ndarray, st: np.ndarray, en: np.ndarray, lay: tuple[int, int, int, int, int],
                     crlf: bool = True):
    """The lines ``raw[st:en]`` laid out like ``lay`` (:func:`_layout`) that are plain classic data
    frames — ``(sec.frac) iface id#hexpairs`` with at most 8 data bytes, ending in LF or CR LF —
    checked byte by byte with numpy (:func:`_swar_check`), and cut: (ok, (t_ns, raw_id, id_len,
    dlc, name words)) for the ``ok`` rows, or (ok, None) if none. Every line this accepts matches
    ``CANDUMP_RE`` (with the same fields), so no regex needs to see it; the others take the regex
    path. ``raw`` needs 16 bytes before the first line and 128 after; ``crlf`` False: the block
    has no CR (no line needs looking at for one)."""
    dot, cp, s1, s2, h = lay
    P = 16                                               # the cells start 16 bytes before the line:
    spec = _Spec(P + (h + 17 + 7) // 8 * 8)              # every field's last 8 or 16 bytes are a word
    for pos, ch in ((0, 40), (dot, 46), (cp, 41), (s1, 32), (s2, 32), (h, 35)):
        spec.exact(P + pos, P + pos + 1, ch)
    spec.range(P + 1, P + dot, 48, 57)
    spec.range(P + dot + 1, P + cp, 48, 57)
    spec.range(P + s1 + 1, P + s2, 0x21, 0x7E)          # the interface name: printable, no blank
    spec.hex(P + s2 + 1, P + h)
    spec.hex(P + h + 1, P + h + 17)                     # the data: as many hex digits as the line has
    col = np.arange(spec.width)
    base = np.where(col > P + h, 0, spec.need[0])
    spec.need = np.stack([np.where((col > P + h) & (col <= P + h + k), 0x80, base) for k in range(17)])
    table = spec.need_words()
    length = en - st
    dl = length - (h + 2)                                # data characters before the line end: LF
    if crlf:                                             # or CR LF
        dl -= raw[en - 2] == 13
    cells, ok = _swar_check(raw, st - P, spec.consts(), lambda a, b: table.take(np.clip(dl[a:b], 0, 16), axis=0),
                            skip=P // 8)
    ok &= (dl >= 0) & (dl <= 16) & ((dl & 1) == 0)
    if not ok.any():
        return ok, None
    if not ok.all():
        cells, dl = cells[ok], dl[ok]
    zero = 48
    sec = (_swar8(_word_at(cells, P + dot - 16, max(0, 17 - dot), 8, zero)) * 100_000_000
           + _swar8(_word_at(cells, P + dot - 8, max(0, 9 - dot), 8, zero)))
    frac = _swar8(_word_at(cells, P + dot + 1, 0, cp - dot - 1, zero)) * 10      # 8 digits: 10 ns
    id_len = h - s2 - 1
    raw_id = _swar_hex8(_word_at(cells, P + h - 8, 8 - id_len, 8, zero))
    nlen = s2 - s1 - 1
    names = [_word_at(cells, P + s1 + 1, 0, min(nlen, 8), 0)]
    if nlen > 8:
        names.append(_word_at(cells, P + s1 + 9, 0, nlen - 8, 0))
    return ok, (sec * 1_000_000_000 + frac, raw_id, id_len, (dl // 2).astype(np.int16), np.stack(names, axis=1))


def _word_at(cells: np.ndarray, offset: int, keep_from: int, keep_to: int, fill: int) -> np.ndarray:
    """The 8 bytes at ``offset`` of each row of ``cells`` as a little-endian uint64, the bytes
    outside [keep_from, keep_to) replaced by ``fill``."""
    w = np.ndarray((len(cells),), "<u8", cells, offset, (cells.strides[0],))
    keep = sum(0xFF << (8 * i) for i in range(keep_from, keep_to))
    return (w & np.uint64(keep)) | np.uint64(int.from_bytes(bytes([fill]) * 8, "little") & ~keep)


def _swar_hex8(w: np.ndarray) -> np.ndarray:
    """Eight ASCII hex digits per little-endian uint64 (the first the most significant) to their value."""
    nib = (w & _rep(0x0F)) + ((w >> np.uint64(6)) & _ONES) * np.uint64(9)   # '0'–'9', 'a'–'f', 'A'–'F'
    m4, m8 = np.uint64(0x000F000F000F000F), np.uint64(0x000000FF000000FF)
    pairs = ((nib & m4) << np.uint64(4)) | ((nib >> np.uint64(8)) & m4)
    quads = ((pairs & m8) << np.uint64(8)) | ((pairs >> np.uint64(16)) & m8)
    return (((quads & np.uint64(0xFFFF)) << np.uint64(16)) | ((quads >> np.uint64(32)) & np.uint64(0xFFFF))).astype(
        np.int64)


def _words(cells: np.ndarray, width: int, right: bool, fill: int) -> np.ndarray:
    """The (n, k) byte columns ``cells`` placed in (n, width) bytes filled with ``fill`` (right- or
    left-aligned), viewed as (n, width // 8) little-endian uint64 words."""
    out = np.full((len(cells), width), fill, np.uint8)
    k = cells.shape[1]
    if right:
        out[:, width - k:] = cells
    else:
        out[:, :k] = cells
    return out.view("<u8")


# ---------------------------------------------------------------- ASC without pyarrow
def _asc_layout(line: bytes) -> tuple[int, ...] | None:
    """Column positions of a classic ASC frame line ``time ch id dir d|r dlc …`` as python-can and
    CANoe write it (the id left-aligned in a padded column): (t0, dot, t1, c0, c1, i0, d0, r0, l0),
    or None for any other line."""
    toks = [(m.start(), m.end()) for m in re.finditer(rb"\S+", line)]
    if len(toks) < 6:
        return None
    (t0, t1), (c0, c1), (i0, _), (d0, _), (r0, r1), (l0, l1) = toks[:6]
    tok = [line[a:b] for a, b in toks[:6]]
    if tok[0].count(b".") != 1 or not tok[0].replace(b".", b"").isdigit() or not tok[1].isdigit():
        return None
    dot = t0 + tok[0].index(b".")
    if not (t0 < dot < t1 - 1 and dot - t0 <= 12 and t1 - dot - 1 <= 9 and c1 - c0 <= 4 and d0 - i0 <= 24):
        return None
    if tok[3] not in (b"Rx", b"Tx") or tok[4] not in (b"d", b"r") or l1 != l0 + 1 or r1 != r0 + 1:
        return None
    if re.fullmatch(rb"[0-9A-Fa-f]{1,8}x?", tok[2]) is None or _HEXVAL[line[l0]] < 0:
        return None
    return t0, dot, t1, c0, c1, i0, d0, r0, l0


def _asc_checked(raw: np.ndarray, st: np.ndarray, en: np.ndarray, lay: tuple[int, ...]):
    """The lines ``raw[st:en]`` laid out like ``lay`` (:func:`_asc_layout`): each column checked
    with numpy (SWAR words, the id column byte by byte), and cut: (ok, (t_ns, raw_id, ext, rtr,
    dlc, channel words)) for the ``ok`` rows, or (ok, None). Every line this accepts matches the
    ASC check regex (``ASC_RE`` up to the length digit) with the same fields (the length digit
    followed by a blank or the line's end)."""
    t0, dot, t1, c0, c1, i0, d0, r0, l0 = lay
    width = (l0 + 2 + 7) // 8 * 8                      # through the length digit
    spec = _Spec(width)
    spec.exact(0, t0, 32)
    spec.range(t0, dot, 48, 57)
    spec.exact(dot, dot + 1, 46)
    spec.range(dot + 1, t1, 48, 57)
    spec.exact(t1, c0, 32)
    spec.range(c0, c1, 48, 57)
    spec.exact(c1, i0, 32)
    spec.hex(i0, i0 + 1)
    spec.either(d0, 0x52, 0x54)       # R / T
    spec.exact(d0 + 1, d0 + 2, 0x78)  # x
    spec.exact(d0 + 2, r0, 32)
    spec.either(r0, 0x64, 0x72)       # d / r
    spec.exact(r0 + 1, l0, 32)
    spec.hex(l0, l0 + 1)
    spec.range(l0 + 1, l0 + 2, 0, 32)   # a blank or the line's end after the length digit
    need = spec.need_words()   # (1, words): the same for every line
    cells, ok = _swar_check(raw, st, spec.consts(), lambda a, b: need)
    ok &= (en - st >= l0 + 2) & (cells[:, d0 - 1] == 32)
    good, raw_id, ext = _asc_ids(cells[:, i0:], d0 - i0)
    ok &= good
    if not ok.any():
        return ok, None
    if not ok.all():
        cells, raw_id, ext = cells[ok], raw_id[ok], ext[ok]
    sec_w = _words(cells[:, t0:dot], 16, True, 48)
    sec = _swar8(sec_w[:, 0]) * 100_000_000 + _swar8(sec_w[:, 1])
    if t1 - dot - 1 <= 8:
        frac = _swar8(_words(cells[:, dot + 1:t1], 8, False, 48)[:, 0]) * 10
    else:   # 9 decimals: ns
        frac = _swar8(_words(cells[:, dot + 1:dot + 9], 8, False, 48)[:, 0]) * 10 + _DECVAL[cells[:, dot + 9]]
    names = _words(cells[:, c0:c1], 8, False, 0)
    return ok, (sec * 1_000_000_000 + frac, raw_id, ext, cells[:, r0] == 114, _HEXVAL0[cells[:, l0]].astype(np.int16),
                names)


_ONES = np.uint64(0x0101010101010101)
_LOW_BYTES = np.array([(1 << (8 * k)) - 1 for k in range(8)] + [(1 << 64) - 1], np.uint64)   # the k lowest bytes


def _rep(b: int) -> np.uint64:
    return np.uint64(int.from_bytes(bytes([b]) * 8, "little"))


def _in_range(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """High bit of each byte of the words ``x`` (ASCII bytes) set where lo <= byte <= hi."""
    return (x + _rep(0x80 - lo)) & ~(x + _rep(0x7F - hi)) & np.uint64(_H)


def _byte_sum(flags: np.ndarray) -> np.ndarray:
    """The number of bytes of each word whose high bit is set (at most 8)."""
    return (((flags >> np.uint64(7)) * _ONES) >> np.uint64(56)).astype(np.int64)


def _leading(flags: np.ndarray) -> np.ndarray:
    """The number of leading bytes (in memory order) of each word whose high bit is set."""
    off = ~flags & np.uint64(_H)
    lowest = off & (~off + np.uint64(1))
    return _byte_sum((lowest - np.uint64(1)) & np.uint64(_H))


def _asc_ids(region: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The id column of ASC lines, (n, ≥ width) bytes of which the first ``width`` (≤ 24) are the
    column: (ok, id, extended) where ok means 1–8 hex digits, maybe an 'x', then blanks to the
    column's end (``[0-9A-Fa-f]+x?\\s+`` with at most 8 digits, the blanks spaces); SWAR words."""
    nw = (width + 7) // 8
    w = np.zeros((len(region), nw * 8), np.uint8)
    w[:, :width] = region[:, :width]
    w = w.view("<u8")
    H = np.uint64(_H)
    digits = n_x = n_sp = None
    valid = None
    xb0 = xb1 = None
    for k in range(nw):
        m = np.uint64(int.from_bytes(bytes([0x80 if 8 * k + i < width else 0 for i in range(8)]), "little"))
        x = w[:, k]
        hexb = _in_range(x, 48, 57) | _in_range(x | _rep(0x20), 0x61, 0x66)
        xb = _in_range(x, 0x78, 0x78)
        sp = _in_range(x, 32, 32)
        v = (((hexb | xb | sp) & m) == m) & ((x & H & m) == 0)
        cx, cs = _byte_sum(xb & m), _byte_sum(sp & m)
        if k == 0:
            valid, n_x, n_sp, xb0 = v, cx, cs, xb
            digits = _leading(hexb)
        else:
            valid &= v
            n_x += cx
            n_sp += cs
            if k == 1:
                xb1 = xb
                digits += np.where(digits == 8, _leading(hexb & m), 0)
    d = np.clip(digits, 0, 7).astype(np.uint64)
    x_after = (xb0 >> (d * np.uint64(8) + np.uint64(7))) & np.uint64(1)
    if xb1 is not None:
        x_after = np.where(digits < 8, x_after, (xb1 >> np.uint64(7)) & np.uint64(1))
    # the digits first, then no or one 'x' right after them, then only blanks (all the rest)
    ok = valid & (digits >= 1) & (digits <= 8) & (n_x == x_after.astype(np.int64)) & (n_sp == width - digits - n_x)
    low = _LOW_BYTES[np.clip(digits, 0, 8)]
    value = _swar_hex8((w[:, 0] & low) | (_rep(48) & ~low))     # the digits, '0' after them
    return ok, value >> (4 * (8 - np.clip(digits, 0, 8))), n_x > 0


class _Spec:
    """Per byte of a line: the allowed values as up to two ranges [lo, hi] (after ``| fold``), for
    :func:`_swar_check`. Bytes left unspecified are not checked."""

    def __init__(self, width: int) -> None:
        self.width = width
        self.lo, self.hi = np.full(width, 0x80), np.full(width, 0x7F)      # 0x80..0x7F: no byte
        self.lo2, self.hi2 = np.full(width, 0x80), np.full(width, 0x7F)
        self.fold = np.zeros(width, np.int64)
        self.need = np.zeros((1, width), np.int64)

    def range(self, a: int, b: int, lo: int, hi: int) -> None:
        self.lo[a:b], self.hi[a:b] = lo, hi
        self.need[:, a:b] = 0x80

    def exact(self, a: int, b: int, ch: int) -> None:
        self.range(a, b, ch, ch)

    def either(self, pos: int, c1: int, c2: int) -> None:
        self.range(pos, pos + 1, c1, c1)
        self.lo2[pos], self.hi2[pos] = c2, c2

    def hex(self, a: int, b: int) -> None:
        self.range(a, b, 48, 57)
        self.lo2[a:b], self.hi2[a:b], self.fold[a:b] = 0x61, 0x66, 0x20

    def consts(self) -> tuple[np.ndarray, ...]:
        """(add_lo, add_hi, fold, add_lo2, add_hi2) as uint64 words (see :func:`_swar_check`)."""
        return (_as_words(0x80 - np.minimum(self.lo, 0x80)), _as_words((0x80 - np.minimum(self.hi + 1, 0x80)) & 0xFF),
                _as_words(self.fold), _as_words(0x80 - np.minimum(self.lo2, 0x80)),
                _as_words((0x80 - np.minimum(self.hi2 + 1, 0x80)) & 0xFF))

    def need_words(self) -> np.ndarray:
        return np.stack([_as_words(m) for m in self.need])


def _as_words(v) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(v, np.int64).astype(np.uint8)).view("<u8")


def _swar_check(raw: np.ndarray, st: np.ndarray, consts: tuple[np.ndarray, ...], need,
                skip: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The first ``width`` bytes at each ``st`` (one gather: (n, width) cells) and which rows have
    every byte marked in ``need(a, b)`` (uint64 words, 0x80 per byte checked, for rows a..b)
    within its allowed ranges; the first ``skip`` words are read, not checked.

    SWAR, 8 bytes per operation: a byte x < 0x80 lies in [lo, hi] iff the high bit of
    x + (0x80 − lo) is set and that of x + (0x80 − hi − 1) is not — no sum carries into the next
    byte while x < 0x80, which is checked too; the second range applies to x | fold (hex letters
    folded to lower case)."""
    width = len(consts[0]) * 8
    add_lo, add_hi, fold, add_lo2, add_hi2 = (c[skip:] for c in consts)
    H = np.uint64(_H)
    win = np.lib.stride_tricks.sliding_window_view(raw, width)
    ok = np.empty(len(st), bool)
    cells = np.empty((len(st), width), np.uint8)
    for a in range(0, len(st), _CHECK_LINES):
        b = min(a + _CHECK_LINES, len(st))
        c = cells[a:b]
        c[:] = win[st[a:b]]
        x = c.view("<u8")[:, skip:]
        bad = x & H                                      # not ASCII
        r = x + add_lo
        r &= ~(x + add_hi)
        f = x | fold
        r2 = f + add_lo2
        r2 &= ~(f + add_hi2)
        r |= r2
        bad |= ~r
        bad &= need(a, b)[:, skip:]
        any_bad = bad[:, 0].copy()
        for j in range(1, bad.shape[1]):
            any_bad |= bad[:, j]
        ok[a:b] = any_bad == 0
    return cells, ok


def _event_payloads(raw: np.ndarray, can_id: np.ndarray, kind: np.ndarray, data_start: np.ndarray,
                    dlc: np.ndarray) -> list[tuple[int, bytes]]:
    """(row, data) of the classic data frames whose id is an event (EMCY, NMT, heartbeat: what the
    report lists), their hex data at ``data_start`` in ``raw`` decoded; b"" where it is not hex."""
    events = []
    for r in np.flatnonzero(_event_id(can_id) & (kind == 0)).tolist():
        a = int(data_start[r])
        try:
            events.append((r, bytes.fromhex(raw[a:a + 2 * int(dlc[r])].tobytes().decode())))
        except ValueError:
            events.append((r, b""))
    return events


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


CANDUMP_RE = (rb"^\s*\((?P<sec>\d+)\.(?P<frac>\d+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]{1,8})#"
              rb"(?P<fd>#[0-9A-Fa-f])?(?P<rtr>R[0-9A-Fa-f]?)?(?P<data>(?:[0-9A-Fa-f]{2})*)(?:\s+[RT])?\s*$")
ASC_RE = (rb"^\s*(?P<sec>\d+)\.(?P<frac>\d+)\s+(?P<ch>\d+)\s+(?P<id>[0-9A-Fa-f]+)(?P<x>x?)\s+(?:Rx|Tx)\s+"
          rb"(?P<dr>[dr])\s+(?P<dlc>[0-9A-Fa-f])(?P<data>(?:\s+[0-9A-Fa-f]{2})*)")
ASC_FD_RE = (rb"^\s*(?P<sec>\d+)\.(?P<frac>\d+)\s+CANFD\s+(?P<ch>\d+)\s+(?:Rx|Tx)\s+(?P<id>[0-9A-Fa-f]+)(?P<x>x?)"
             rb"\s+[01]\s+[01]\s+[0-9A-Fa-f]{1,2}\s+(?P<len>\d+)(?P<data>(?:\s+[0-9A-Fa-f]{2})*)")
ASC_ERR_RE = rb"^\s*(?P<sec>\d+)\.(?P<frac>\d+)\s+(?:CANFD\s+)?(?P<ch>\d+)\s+ErrorFrame"
_DATA_GROUP = rb"(?P<data>(?:\s+[0-9A-Fa-f]{2})*)"


def _check_re(rx: bytes) -> bytes:
    """The regex for checking (RE2's match without captures): named groups made non-capturing, and
    an unanchored trailing data group (it may match nothing) dropped: the same lines match."""
    if rx.endswith(_DATA_GROUP):
        rx = rx[:-len(_DATA_GROUP)]
    return re.sub(rb"\(\?P<\w+>", b"(?:", rx)


_ASC_CHECK, _ASC_FD_CHECK, _ASC_ERR_CHECK = (_check_re(r) for r in (ASC_RE, ASC_FD_RE, ASC_ERR_RE))
ASC_STRUCTURE_RE = (r"^\s*$|^\s*(date |base |(no )?internal events|begin triggerblock|end triggerblock|//)"
                    r"|^\s*\d+\.\d+\s+(start of measurement|statistic:|log trigger|j1939)")
_ASC_PY_CHECKS = [re.compile(r) for r in (_ASC_CHECK, _ASC_FD_CHECK, _ASC_ERR_CHECK)]   # the same, in Python's re
_ASC_PY_STRUCTURE = re.compile(ASC_STRUCTURE_RE.encode(), re.IGNORECASE)
_ASC_DATA_PY = re.compile(rb"(?:[\t\n\f\r ]+[0-9A-Fa-f]{2})*")   # ASC_RE's data group (RE2's \s: no \v)

_HEXVAL = np.full(256, -1, np.int64)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEXVAL[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _HEXVAL[_c] = 10 + _i
_HEXVAL0 = np.maximum(_HEXVAL, 0).astype(np.uint8)   # for regex-checked text: no invalid digit is left
_DECVAL = np.where((np.arange(256) >= 48) & (np.arange(256) < 58), np.arange(256) - 48, 0).astype(np.uint8)


def _fixed_width(arr: pa.Array, width: int) -> np.ndarray:
    """Left-pad every value with '0' to ``width`` and view the bytes as an (n, width) uint8 array."""
    pa, pc = _arrow()
    padded = pc.utf8_lpad(arr.cast(pa.string()), width, "0")
    if isinstance(padded, pa.ChunkedArray):
        padded = padded.combine_chunks()
    offsets = np.frombuffer(padded.buffers()[1], np.int32)[padded.offset:padded.offset + len(padded) + 1]
    raw = np.frombuffer(padded.buffers()[2], np.uint8)[offsets[0]:offsets[-1]]
    if raw.size != width * len(padded):   # longer than width: cannot happen with the regexes' limits
        raise ValueError("field wider than expected")
    return raw.reshape(len(padded), width)


def _hex(arr: pa.Array, radix: int = 16) -> np.ndarray:
    digits = _HEXVAL[_fixed_width(arr, 10)]
    return digits @ (radix ** np.arange(9, -1, -1, dtype=np.int64))


def _dec(arr: pa.Array) -> np.ndarray:
    pa, pc = _arrow()
    return pc.cast(arr.cast(pa.string()), pa.int64()).to_numpy()


def _time_ns(sec: pa.Array, frac: pa.Array) -> np.ndarray:
    """Exact integer nanoseconds of 'sec.frac' (no float rounding of epoch seconds)."""
    pa, pc = _arrow()
    s = pc.cast(sec.cast(pa.string()), pa.int64()).to_numpy()
    f9 = pc.utf8_slice_codeunits(pc.utf8_rpad(frac.cast(pa.string()), 9, "0"), 0, 9)
    return s * 1_000_000_000 + pc.cast(f9, pa.int64()).to_numpy()


def _events(can_id: np.ndarray, kind: np.ndarray, data: pa.Array) -> list[tuple[int, bytes]]:
    pa = _arrow()[0]
    rows = np.flatnonzero(_event_id(can_id) & (kind == 0))
    if rows.size == 0:
        return []
    texts = data.take(pa.array(rows)).to_pylist()
    out = []
    for r, txt in zip(rows.tolist(), texts):
        try:
            out.append((r, bytes.fromhex(txt.decode())))
        except ValueError:
            out.append((r, b""))
    return out
