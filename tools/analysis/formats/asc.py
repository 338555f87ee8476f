"""Vector ASC logs (CANoe / CANalyzer; python-can's ``ASCWriter``): a text header, then one event
a line, read as :class:`FrameBatch` blocks.

Line kinds (python-can's ``ASCReader``'s): a classic frame ``time ch id[x] Rx|Tx d|r dlc data…``
(``x``: an extended id; ``r``: a remote frame, also with no length: ``Rx r``, ``Tx r Length = …
BitCount = … ID = …``), CAN FD ``time CANFD ch Rx|Tx id[x] [name] brs esi dlc len data…`` (a message
name before BRS; a data length of 0 is a remote frame), an error frame ``time ch ErrorFrame …`` or
``time CANFD ch Rx|Tx ErrorFrame …`` (any fields after it). Structure, not counted: blank lines, the
header (``date``, ``base hex|dec``, ``internal events logged``), trigger-block lines, ``//``
comments, ``Start of measurement``, statistics, log triggers, J1939 lines; any other line is
unreadable (counted). Ids are hex unless the header says ``base dec``. Units: time stamps in seconds
as written (9 decimals read: ns), relative to the measurement's start; the data length in bytes;
channel numbers named ``ch1``, ``ch2``….

Classic frames in python-can's and CANoe's fixed columns (a few layouts a block, as the time
stamp widens) are checked and cut with numpy alone (:func:`_asc_checked`: only lines ``ASC_RE``
takes, with the same fields); the other lines go to RE2, unless they are only a few header
lines, which Python's ``re`` tells from garbage without pyarrow.
"""

from __future__ import annotations

import functools
import re
from typing import TYPE_CHECKING

import numpy as np

from tools.analysis.formats.frames import ERR, EXT, FD, RTR, FrameBatch, _concat, _event_id
from tools.analysis.formats.text import (
    _H,
    _HEXVAL,
    _HEXVAL0,
    _ONES,
    TextLogReader,
    _arrow,
    _arrow_lines,
    _events,
    _hex,
    _rep,
    _Spec,
    _swar8,
    _swar_check,
    _swar_hex8,
    _time_ns,
)

if TYPE_CHECKING:
    import pyarrow as pa

_T_CH = rb"^\s*(?P<sec>\d+)\.(?P<frac>\d+)\s+"
_ID_DIR = rb"(?P<ch>\d+)\s+(?P<id>[0-9A-Fa-f]+)(?P<x>x?)\s+(?:Rx|Tx)\s+"
_DATA_GROUP = rb"(?P<data>(?:\s+[0-9A-Fa-f]{2})*)"
_END = rb"\b"   # after the length digit no word goes on (``r BitCount = …`` is no length 0xB)
ASC_RE = _T_CH + _ID_DIR + rb"(?P<dr>[dr])\s+(?P<dlc>[0-9A-Fa-f])" + _END + _DATA_GROUP
# a remote frame without a length: ``Rx r`` alone or with CANoe's ``Length = … BitCount = … ID = …``
ASC_RTR_RE = _T_CH + _ID_DIR + rb"r" + _END
# CAN FD: an optional message name (a word that is not a number, as python-can tells it from BRS)
# before BRS, ESI, DLC and the data length; a data length of 0 is a remote frame (python-can's rule)
ASC_FD_RE = (_T_CH + rb"CANFD\s+(?P<ch>\d+)\s+(?:Rx|Tx)\s+(?P<id>[0-9A-Fa-f]+)(?P<x>x?)\s+"
             rb"(?:\S*[^\s0-9]\S*\s+)?[01]\s+[01]\s+[0-9A-Fa-f]{1,2}\s+(?P<len>\d+)" + _DATA_GROUP)
# an error frame: ``ch ErrorFrame …`` (any fields after it), CAN FD's ``CANFD ch Rx|Tx ErrorFrame …``
ASC_ERR_RE = _T_CH + rb"(?:CANFD\s+)?(?P<ch>\d+)\s+(?:(?:Rx|Tx)\s+)?(?i:ErrorFrame)"


def _check_re(rx: bytes) -> bytes:
    """The regex for checking (RE2's match without captures): named groups made non-capturing, and
    an unanchored trailing data group (it may match nothing) dropped: the same lines match."""
    if rx.endswith(_DATA_GROUP):
        rx = rx[:-len(_DATA_GROUP)]
    return re.sub(rb"\(\?P<\w+>", b"(?:", rx)


_ASC_CHECK, _ASC_FD_CHECK, _ASC_ERR_CHECK, _ASC_RTR_CHECK = (
    _check_re(r) for r in (ASC_RE, ASC_FD_RE, ASC_ERR_RE, ASC_RTR_RE))
ASC_STRUCTURE_RE = (r"^\s*$|^\s*(date\s|base\s|(no\s+)?internal\s+events|begin\s+triggerblock|end\s+triggerblock|//)"
                    r"|^\s*\d+\.\d+\s+(start\s+of\s+measurement|statistic:|log\s+trigger|j1939)")


@functools.cache
def _asc_py() -> tuple[list[re.Pattern], re.Pattern]:
    """The check regexes and the structure regex in Python's ``re``, compiled when an ASC log's
    header is first read (~10 ms: not at every start of ``wmr-hil``)."""
    return ([re.compile(r) for r in (_ASC_CHECK, _ASC_FD_CHECK, _ASC_ERR_CHECK, _ASC_RTR_CHECK)],
            re.compile(ASC_STRUCTURE_RE.encode(), re.IGNORECASE))


_ASC_DATA_PY = re.compile(rb"(?:[\t\n\f\r ]+[0-9A-Fa-f]{2})*")   # ASC_RE's data group (RE2's \s: no \v)
_ASC_HEADER = re.compile(rb"(date|base)\s", re.IGNORECASE)
_BASE_DEC = re.compile(rb"(?im)^\s*base\s+dec\b")
_DECVAL = np.where((np.arange(256) >= 48) & (np.arange(256) < 58), np.arange(256) - 48, 0).astype(np.uint8)


class AscReader(TextLogReader):
    """The frames of a Vector ASC log (see the module); channels named ``ch1``, ``ch2``…"""

    format = "asc"
    title = "Vector ASC"
    suffixes = (".asc",)
    iface_prefix = "ch"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._asc_decimal = False

    @staticmethod
    def sniff(head: bytes) -> bool:
        """The first line that is neither blank nor a ``//`` comment starts with ``date`` or ``base``."""
        for line in head.split(b"\n")[:-1]:
            line = line.strip().lower()
            if line and not line.startswith(b"//"):
                return _ASC_HEADER.match(line) is not None
        return False

    def _block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        """A block of ASC lines: classic frames in the columns of a line of the block (python-can's
        and CANoe's fixed columns; a few layouts a block, as the time stamp widens) checked and
        cut with numpy alone (:func:`_asc_checked`); the other lines through RE2 (:meth:`_asc`),
        merged back in line order — unless they are only a few header lines, which Python's
        ``re`` tells from garbage without pyarrow."""
        n = len(ends)
        starts = np.concatenate(([0], ends[:-1]))
        if first_line == 1:
            head = buf[:int(ends[min(n, 20) - 1])]
            self._asc_decimal = _BASE_DEC.search(head) is not None
            date = re.search(rb"(?im)^[ \t]*date[ \t]+([^\r\n]*)", head)
            if date is not None:
                text = date.group(1).decode("utf-8", "replace").strip()
                self._log_start(asc_date(text), f"ASC header line 'date {text}'")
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
        checks, structure = _asc_py()
        if any(rx.match(line) for line in lines for rx in checks):
            return False
        self._count_bad(np.array([structure.match(line) is None for line in lines]), line_numbers)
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
        """The lines :meth:`_block` leaves (CAN FD, error frames, other layouts, ``base dec``,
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
            frames[other] = match(_ASC_FD_CHECK, other) | match(_ASC_ERR_CHECK, other) | match(_ASC_RTR_CHECK, other)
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
        rtrm = pc.extract_regex(lines, ASC_RTR_RE)
        ok_c = classic.is_valid().to_numpy(zero_copy_only=False)
        ok_f = fdm.is_valid().to_numpy(zero_copy_only=False) & ~ok_c
        ok_e = errm.is_valid().to_numpy(zero_copy_only=False) & ~ok_c & ~ok_f
        ok_r = rtrm.is_valid().to_numpy(zero_copy_only=False) & ~ok_c & ~ok_f & ~ok_e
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
            rtr = dlc == 0   # a data length of 0: a remote frame (python-can's reading)
            parts.append((np.flatnonzero(ok_f), _time_ns(m.field("sec"), m.field("frac")), raw_id, dlc,
                          ext * EXT | rtr * RTR | FD, m.field("ch"), data))
        if ok_e.any():
            m = errm.filter(pa.array(ok_e))
            k = len(m)
            parts.append((np.flatnonzero(ok_e), _time_ns(m.field("sec"), m.field("frac")), np.zeros(k, np.int64),
                          np.zeros(k, np.int16), np.full(k, ERR), m.field("ch"), pa.array([b""] * k, pa.binary())))
        if ok_r.any():
            m = rtrm.filter(pa.array(ok_r))
            k = len(m)
            ext = pc.binary_length(m.field("x")).to_numpy() > 0
            parts.append((np.flatnonzero(ok_r), _time_ns(m.field("sec"), m.field("frac")), _hex(m.field("id"), radix),
                          np.zeros(k, np.int16), ext * EXT | RTR, m.field("ch"), pa.array([b""] * k, pa.binary())))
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


# month names (lower case, no dots) in the locales CANoe/CANalyzer write ASC headers in: en, de, fr,
# es, it, nl, pt, sv, pl, cs; a token names a month if it is one of these or a prefix (3 letters or
# more) of exactly one month's names
_MONTHS = (("jan", "january", "januar", "janv", "janvier", "ene", "enero", "gen", "gennaio", "januari", "janeiro",
            "sty", "styczeń", "led", "leden"),
           ("feb", "february", "februar", "févr", "fevr", "février", "febrero", "febbraio", "februari", "fev",
            "fevereiro", "lut", "luty", "úno", "únor"),
           ("mar", "march", "mär", "märz", "maerz", "mars", "marzo", "mrt", "maart", "março", "marco", "mars", "marz",
            "marzec", "bře", "březen"),
           ("apr", "april", "avr", "avril", "abr", "abril", "aprile", "kwi", "kwiecień", "dub", "duben"),
           ("may", "mai", "mayo", "mag", "maggio", "mei", "maio", "maj", "maja", "kvě", "květen"),
           ("jun", "june", "juni", "juin", "junio", "giu", "giugno", "junho", "cze", "czerwiec", "čvn", "červen"),
           ("jul", "july", "juli", "juil", "juillet", "julio", "lug", "luglio", "julho", "lip", "lipiec", "čvc",
            "červenec"),
           ("aug", "august", "août", "aout", "ago", "agosto", "augustus", "augusti", "sie", "sierpień", "srp", "srpen"),
           ("sep", "sept", "september", "septembre", "septiembre", "set", "settembre", "setembro", "wrz", "wrzesień",
            "zář", "září"),
           ("oct", "october", "okt", "oktober", "octobre", "octubre", "ott", "ottobre", "out", "outubro", "paź",
            "październik", "říj", "říjen"),
           ("nov", "november", "novembre", "noviembre", "novembro", "lis", "listopad"),
           ("dec", "december", "dez", "dezember", "déc", "décembre", "dic", "diciembre", "dicembre", "dezembro", "gru",
            "grudzień", "pro", "prosinec"))
_PM = ("pm", "p.m.", "nachm.", "nachm")
_AM = ("am", "a.m.", "vorm.", "vorm")


def _month(token: str) -> int | None:
    t = token.lower().strip(".,")
    if t.isdigit():
        return int(t) if 1 <= int(t) <= 12 else None
    if t[:-1].isdigit() and t.endswith("月"):   # Japanese / Chinese: 1月
        return int(t[:-1]) if 1 <= int(t[:-1]) <= 12 else None
    if len(t) < 3:
        return None
    hits = {i + 1 for i, names in enumerate(_MONTHS) for name in names if name == t or name.startswith(t)}
    return hits.pop() if len(hits) == 1 else None


def asc_date(text: str):
    """The ``datetime`` of an ASC header's ``date`` line (after ``date``), in any locale:
    ``Wed Jan 31 12:00:00.123 pm 2024`` (python-can's, CANoe's English), ``Mi Jan 31 12:00:00.123
    2024``, ``mer. janv. 31 …``, a numeric month; weekday ignored, ``am``/``pm`` applied, milliseconds
    (or more digits) kept. None if no day, month, time and year can be told."""
    import datetime as dt

    tokens = text.replace(",", " ").split()
    time_m = next((m for tok in tokens if (m := re.fullmatch(r"(\d{1,2}):(\d{2}):(\d{2})(?:[.,](\d+))?", tok))),
                  None)
    year = next((int(tok) for tok in tokens if re.fullmatch(r"\d{4}", tok)), None)
    low = [tok.lower() for tok in tokens]
    rest = [tok for tok in tokens if tok != (time_m.group(0) if time_m else None) and not re.fullmatch(r"\d{4}", tok)]
    named = [m for tok in rest if not tok.strip(".").isdigit() and (m := _month(tok)) is not None]
    if len(named) > 1 and _month(rest[0]) is not None:   # a weekday that is a month's prefix too (es/it/fr mar)
        named = named[1:]
    month = named[0] if named else None
    days = [int(tok.strip(".")) for tok in rest if tok.strip(".").isdigit() and 1 <= int(tok.strip(".")) <= 31]
    if month is None and len(days) >= 2:   # numeric: month then day (python-can's "%m %d")
        month, days = days[0], days[1:]
    if time_m is None or year is None or month is None or not days:
        return None
    hour, minute, second = int(time_m.group(1)), int(time_m.group(2)), int(time_m.group(3))
    frac = (time_m.group(4) or "0")[:6].ljust(6, "0")
    if any(t in _PM for t in low) and hour < 12:
        hour += 12
    elif any(t in _AM for t in low) and hour == 12:
        hour = 0
    try:
        return dt.datetime(year, month, days[0], hour, minute, second, int(frac))
    except ValueError:   # no such date or time
        return None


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


_LOW_BYTES = np.array([(1 << (8 * k)) - 1 for k in range(8)] + [(1 << 64) - 1], np.uint64)   # the k lowest bytes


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


def _dec(arr: pa.Array) -> np.ndarray:
    pa, pc = _arrow()
    return pc.cast(arr.cast(pa.string()), pa.int64()).to_numpy()
