"""candump ``-L`` logs (can-utils; python-can's ``CanutilsLogWriter``): one frame a line,
``(sec.frac) iface id#data``, read as :class:`FrameBatch` blocks.

Line kinds: a classic data frame ``(1700000000.123456) can0 181#0011223344556677``; an extended
id (more than 3 hex digits, python-can's rule; ``CAN_ERR_FLAG`` in it: an error frame); a remote
frame ``123#R`` or ``123#R4`` (its length digit); a CAN FD frame ``123##1`` + flags digit + data;
an optional `` R``/`` T`` direction after the data (python-can). Blank lines are structure; any
other line is unreadable (counted). Units: time stamps exact to the digits written (8 decimals
read: 10 ns), the data length in bytes, interfaces named as written.

Nearly every line of a log is a classic data frame laid out like its neighbours (the same time
stamp width, interface name and id column): those are checked and cut with numpy alone
(:func:`_candump_checked`); the check accepts only lines ``CANDUMP_RE`` accepts, with the same
fields (tests/test_canlog_checked.py holds it to RE2's captures). The others (CAN FD, remote and
error frames, other layouts, garbage) go to RE2 (one match without captures, then positions cut
with numpy, and the captures for odd layouts).

candump's own output without ``-L`` (``candump -ta`` / ``-td`` / ``-tz`` / no time stamp) is read by
:class:`CandumpHumanReader` (RE2 captures only; what timing each gives: there).
"""

from __future__ import annotations

import functools
import re
from typing import TYPE_CHECKING

import numpy as np

from tools.analysis.formats.frames import CAN_ERR_FLAG, ERR, EXT, FD, RTR, FrameBatch, _concat, _event_id
from tools.analysis.formats.text import (
    _HEXVAL,
    _HEXVAL0,
    TextLogReader,
    _arrow,
    _arrow_lines,
    _events,
    _hex,
    _Spec,
    _swar8,
    _swar_check,
    _swar_hex8,
    _time_ns,
    _word_at,
)

if TYPE_CHECKING:
    import pyarrow as pa

CANDUMP_RE = (rb"^\s*\((?P<sec>\d+)\.(?P<frac>\d+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]{1,8})#"
              rb"(?P<fd>#[0-9A-Fa-f])?(?P<rtr>R[0-9A-Fa-f]?)?(?P<data>(?:[0-9A-Fa-f]{2})*)(?:\s+[RT])?\s*$")


@functools.cache
def _sniff_re(rx: bytes) -> re.Pattern:
    """A sniff regex, compiled when a file gets that far (a BLF, ASC or TRC log does not)."""
    return re.compile(rx)


class CandumpReader(TextLogReader):
    """The frames of a candump ``-L`` log (see the module); interfaces named as the log has them."""

    format = "candump"
    title = "candump -L"
    suffixes = (".log",)
    iface_prefix = ""

    @staticmethod
    def sniff(head: bytes) -> bool:
        """The first non-blank line a frame by ``CANDUMP_RE``."""
        line = next((x for x in head.split(b"\n")[:-1] if x.strip()), None)
        return line is not None and _sniff_re(CANDUMP_RE).match(line + b"\n") is not None

    def _block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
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
            if not good.any():   # every line (a tab after the time stamp, say): the captures alone
                return slow, rows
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


def _rows_of(ok: np.ndarray, sub: np.ndarray) -> np.ndarray:
    """A mask over all lines of the ``sub`` mask over the ``ok`` ones."""
    out = np.zeros(len(ok), bool)
    out[np.flatnonzero(ok)[sub]] = True
    return out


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
    dlc = np.where(rtr, 0, (_data_end(raw, en, data_start) - data_start) // 2)
    good &= ~rtr & ~(fd & (raw[np.clip(h + 3, 0, top)] == 82))   # remote frames (also FD 'R'): the
    # capture path (how 'R', a length digit and data split is the regex's)
    return (sec * 1_000_000_000 + frac, raw_id, h - s2 - 1, dlc, fd, rtr, s1 + 1, s2, data_start, good)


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
    dlc = np.where(rtr, 0, (_data_end(raw, en, data_start) - data_start) // 2)
    rtr |= fd & (raw[st + h + 3] == 82)
    return (sec * 1_000_000_000 + frac, raw_id, np.full(n, id_len), dlc, fd, rtr, st + s1 + 1, st + s2, data_start,
            ~rtr)   # remote frames: the capture path, as in _candump_fast


_BLANK = np.zeros(256, bool)
_BLANK[[9, 10, 12, 13, 32]] = True   # RE2's \s


def _data_end(raw: np.ndarray, en: np.ndarray, data_start: np.ndarray) -> np.ndarray:
    """Where the data of regex-checked lines ending at ``en`` ends: before the newline blanks,
    maybe a direction ``R`` / ``T`` with blanks before it (``\\s+[RT]``), maybe blanks again."""
    e = _strip_blanks(raw, en - 1, data_start)
    direction = ((raw[e - 1] == 82) | (raw[e - 1] == 84)) & _BLANK[raw[e - 2]] & (e - 2 >= data_start)
    return _strip_blanks(raw, np.where(direction, e - 1, e), data_start)


def _strip_blanks(raw: np.ndarray, e: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``e`` moved back over the blanks before it (not before ``floor``)."""
    while True:
        back = _BLANK[raw[e - 1]] & (e > floor)
        if not back.any():
            return e
        e = e - back


def _fast_layout(line: bytes) -> tuple[int, int, int, int, int] | None:
    """:func:`_layout` of a line :func:`_candump_checked` can take as its block's layout: at least
    one digit each side of the '.', an id of 1–8 digits, an interface name of at most 16 bytes."""
    lay = _layout(line)
    if lay is None:
        return None
    dot, cp, s1, s2, h = lay
    return lay if dot >= 2 and cp - dot >= 2 and 1 <= h - s2 - 1 <= 8 and s2 - s1 - 1 <= 16 else None


# ---------------------------------------------------------------- candump without pyarrow
def _candump_checked(raw: np.ndarray, st: np.ndarray, en: np.ndarray, lay: tuple[int, int, int, int, int],
                     crlf: bool = True):
    """The lines ``raw[st:en]`` laid out like ``lay`` (:func:`_layout`) that are plain classic data
    frames — ``(sec.frac) iface id#hexpairs`` with at most 8 data bytes, maybe `` R`` or `` T`` after
    them (python-can's direction), ending in LF or CR LF —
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
    end = en - 1                                         # the line end: LF
    if crlf:                                             # or CR LF
        end = end - (raw[en - 2] == 13)
    # python-can's direction after the data, one blank before it: `` R`` / `` T`` (CanutilsLogWriter)
    direction = (raw[end - 2] == 32) & ((raw[end - 1] == 82) | (raw[end - 1] == 84))
    dl = end - st - (h + 1) - 2 * direction              # data characters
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


# ---------------------------------------------------------------- candump's human format
HUMAN_RE = (rb"^\s*(?:\((?:(?P<date>\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2})|(?P<sec>\d+))\.(?P<frac>\d+)\)\s+)?"
            rb"(?P<iface>[^\s(]\S*)\s+(?:[RT]X\s+\S\s+\S\s+)?"
            rb"(?P<id>[0-9A-Fa-f]{1,8})\s+\[(?P<len>\d{1,2})\](?P<rest>[^\r\n]*)")


class CandumpHumanReader(TextLogReader):
    """candump's own output (no ``-L``): ``[(stamp)] iface id [len] data…``, as ``candump -ta``
    (epoch stamps), ``-tA`` (the date: ``(2024-01-31 12:00:00.123456)``, the capturing host's local
    time, read as if UTC: differences exact but across a DST change), ``-tz`` (from the start),
    ``-td`` (the delta to the line before) or without a time stamp prints it. ``remote request``:
    a remote frame; ``ERRORFRAME`` (or the error flag in an 8-digit id): an error frame; a
    two-digit length (``[08]``, ``[64]``, candump's ``%02d``): CAN FD; more than 3 id digits:
    extended. A ``-tA`` date that is no date (``2024-13-45``) makes its line unreadable.

    Timing: ``-ta``/``-tz`` stamps are used as written; ``-td`` deltas are summed into a time from
    the first frame (told from ``-tz`` by the first block: stamps that ever go back are deltas);
    without stamps every frame gets time 0 (``timestamps == "none"``): frames can be counted by
    kind, id and interface, but no period, jitter, response time or bus load can be measured."""

    format = "candump"
    title = "candump (human format)"
    suffixes = ()
    iface_prefix = ""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.timestamps: str | None = None   # "absolute", "absolute (date)", "relative", "delta", "none"
        self._t_delta = 0

    @staticmethod
    def sniff(head: bytes) -> bool:
        """The first non-blank line a frame by ``HUMAN_RE``."""
        line = next((x for x in head.split(b"\n")[:-1] if x.strip()), None)
        return line is not None and _sniff_re(HUMAN_RE).match(line) is not None

    def _block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        pa, pc = _arrow()
        lines = _arrow_lines(buf, ends)
        m = pc.extract_regex(lines, HUMAN_RE)
        ok = m.is_valid().to_numpy(zero_copy_only=False)
        bad = np.zeros(len(ok), bool)
        if not ok.all():
            blank = pc.match_substring_regex(lines, r"^\s*$").to_numpy(zero_copy_only=False)
            bad = ~ok & ~blank
            if not ok.any():
                self._count_bad(bad, first_line)
                return None
            m = m.filter(pa.array(ok))
        date = m.field("date")   # -tA: "2024-01-31 12:00:00" (the capturing host's local time)
        dated = pc.binary_length(date).to_numpy() > 0
        date_s = np.zeros(len(m), np.int64)
        if dated.any():
            parsed = pc.strptime(pc.if_else(pa.array(dated), date, pa.scalar(b"1970-01-01 00:00:00")).cast(pa.string()),
                                 format="%Y-%m-%d %H:%M:%S", unit="s", error_is_null=True)
            no_date = parsed.is_null().to_numpy(zero_copy_only=False)
            if no_date.any():   # "2024-13-45 …": no such date, the line unreadable
                bad |= _rows_of(ok, no_date)
                keep = pa.array(~no_date)
                m, dated, parsed = m.filter(keep), dated[~no_date], parsed.filter(keep)
            date_s = parsed.cast(pa.int64()).to_numpy(zero_copy_only=False)
        self._count_bad(bad, first_line)
        if not len(m):
            return None
        sec = m.field("sec")
        stamped = (pc.binary_length(sec).to_numpy() > 0) | dated
        t_ns = np.zeros(len(m), np.int64)
        if stamped.any():
            t_ns = np.where(stamped, _time_ns(pc.if_else(pa.array(stamped & ~dated), sec, pa.scalar(b"0")),
                                              pc.if_else(pa.array(stamped), m.field("frac"), pa.scalar(b"0"))), 0)
            t_ns += np.where(dated, date_s * 1_000_000_000, 0)
        if self.timestamps is None:
            if dated.any():
                self.timestamps = "absolute (date)"
            elif not stamped.any():
                self.timestamps = "none"
            elif int(t_ns[stamped][0]) >= 100_000_000 * 1_000_000_000:
                self.timestamps = "absolute"
            else:
                self.timestamps = "relative" if (np.diff(t_ns[stamped]) >= 0).all() else "delta"
        if self.timestamps == "delta":
            t_ns = np.cumsum(t_ns) + self._t_delta
            self._t_delta = int(t_ns[-1])
        id_txt = m.field("id")
        raw_id = _hex(id_txt)
        ext = pc.binary_length(id_txt).to_numpy() > 3
        rest = m.field("rest")   # binary: what follows need not be UTF-8
        rtr = pc.match_substring_regex(rest, "remote request", ignore_case=True).to_numpy(zero_copy_only=False)
        err = pc.match_substring_regex(rest, "ERRORFRAME", ignore_case=True).to_numpy(zero_copy_only=False) | (
            ext & ((raw_id & CAN_ERR_FLAG) != 0))
        length = m.field("len")
        fd = pc.binary_length(length).to_numpy() == 2
        dlc = pc.cast(length.cast(pa.string()), pa.int64()).to_numpy()
        dlc = np.where(err, 0, np.clip(dlc, 0, 64)).astype(np.int16)
        kind = np.where(err, ERR, ext * EXT | rtr * RTR | fd * FD).astype(np.uint8)
        can_id = np.where(err, 0, raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        data = pc.replace_substring_regex(pc.extract_regex(m.field("rest"), rb"^(?P<d>(?:\s+[0-9A-Fa-f]{2})*)")
                                          .field("d"), rb"\s", b"")
        return FrameBatch(t_ns, can_id, dlc, kind, self._iface_ids(m.field("iface")), _events(can_id, kind, data))
