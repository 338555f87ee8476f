"""PEAK TRC logs (PCAN-View, PCAN-Explorer; python-can's ``TRCWriter``), file versions 1.0, 1.1,
1.2, 1.3, 2.0 and 2.1: a ``;`` header, then one event a line, read as :class:`FrameBatch` blocks.

Line kinds, by the header's ``;$FILEVERSION=`` (none: 1.0, as python-can reads it):

- 1.0 ``N) time id dlc data…`` (``FFFFFFFF``: bus information, not a frame);
- 1.1 ``N) time Rx|Tx id dlc data…``, 1.2 adds the bus before the type (``N) time bus Rx id …``),
  1.3 a reserved column after the id (``N) time bus Rx id - dlc …``); ``RTR`` after the dlc: a
  remote frame; type ``Error``: an error frame; ``Warng`` (bus warnings): not a frame;
- 2.0 / 2.1: the columns the header's ``;$COLUMNS=`` names (``N,O,T,B,I,d,R,L,D`` in 2.1, no bus
  in 2.0: ``N,O,T,I,d,l,D``), types ``DT`` (data), ``RR`` (remote), ``FD``, ``FB`` (FD, bit rate
  switch), ``FE`` (FD, error state), ``BI`` (both), ``ER`` (an error frame); ``ST`` (status),
  ``EC`` (error counters), ``EV`` (events): not frames.

An id of more than 4 hex digits is extended (python-can's rule). ``;`` lines and blank lines are
structure; any other line is unreadable (counted, the first one numbered). Units: ``t_ns`` the
time offset as written (ms, up to 6 decimals read exactly), relative to the file's start, which
``start_ns`` gives (``;$STARTTIME=``, days since 1899-12-30, as epoch ns; None if absent); the
data length in bytes (an FD ``L`` column is a DLC, turned into bytes); buses named ``bus1``,
``bus2``… (a version without a bus column: ``bus1``, python-can's channel 1).

Differences from python-can's ``TRCReader`` (the reference): it reads 1.2 files as 1.0 (wrong
columns) and skips ``ER`` and ``Error`` lines; here they are read as written (1.2's bus column,
error frames counted as error frames).

The regex of a file version (for 2.x built from its columns) defines a frame line. Lines laid out
like a frame line of their block (PEAK's and python-can's fixed columns) are checked column by
column and cut with numpy alone; the other lines get one RE2 match (pyarrow's compute kernels, no
captures; a header's few lines Python's ``re``) and are cut from their own whitespace-separated
tokens (the regex's columns are exactly those tokens). A clean log never imports pyarrow;
tests/test_log_kinds.py holds both cuts to RE2's captures on randomly mutated lines.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta

import numpy as np

from tools.analysis.formats.frames import ERR, EXT, FD, RTR, FrameBatch, _concat, _event_id
from tools.analysis.formats.text import (
    _HEXVAL0,
    TextLogReader,
    _arrow,
    _arrow_lines,
    _events,
    _hex,
    _Spec,
    _swar8,
    _swar_hex8,
    _swar_ok,
    _u64_at,
    _word,
)

_EPOCH_1899 = datetime(1899, 12, 30, tzinfo=UTC)
_DLC_LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], np.int16)
# the data bytes, then a blank or the line's end: so the column before them is a whole token
_DATA = rb"(?P<data>(?:\s+[0-9A-Fa-f]{2})*)(?:\s|$)"
_TIME = rb"(?P<ms>\d+)(?:\.(?P<frac>\d+))?"
_N1 = rb"^\s*\d+\)\s+" + _TIME + rb"\s+"
_ID = rb"(?P<id>[0-9A-Fa-f]{1,8})"
_TAIL1 = rb"\s+(?P<dlc>\d+)(?:\s+(?P<rtr>RTR))?" + _DATA   # RTR a whole token: _DATA ends with a blank
V1_RE = {
    "1.0": _N1 + rb"(?P<t>)" + _ID + _TAIL1,
    "1.1": _N1 + rb"(?P<t>Rx|Tx|Error)\s+" + _ID + _TAIL1,
    "1.2": _N1 + rb"(?P<bus>\d+)\s+(?P<t>Rx|Tx|Error)\s+" + _ID + _TAIL1,
    "1.3": _N1 + rb"(?P<bus>\d+)\s+(?P<t>Rx|Tx|Error)\s+" + _ID + rb"\s+\S+" + _TAIL1,
}
# not frames, not unreadable: comments, blank lines, bus warnings / information, status lines
V1_STRUCTURE = rb"^\s*(;|$)|^\s*\d+\)\s+\S+\s+(?:\d+\s+)?(?:Warng\s|FFFFFFFF\s)"
V2_FRAME_TYPES = rb"DT|RR|FD|FB|FE|BI|ER"
_V2_TYPES = tuple(t.encode() for t in V2_FRAME_TYPES.decode().split("|"))
V2_STRUCTURE = rb"^\s*(;|$)|^\s*\d+\s+\S+\s+(?:ST|EC|EV)\b"
_V2_COLUMN = {"N": rb"\d+", "O": _TIME, "T": rb"(?P<t>" + V2_FRAME_TYPES + rb")", "B": rb"(?P<bus>\d+)",
              "I": rb"(?P<id>[0-9A-Fa-f]{1,8}|-)", "d": rb"(?:Rx|Tx|-)", "R": rb"\S+", "L": rb"(?P<dlc>\d+)",
              "l": rb"(?P<len>\d+)"}
_DEFAULT_COLUMNS = {"2.0": "N,O,T,I,d,l,D", "2.1": "N,O,T,B,I,d,R,L,D"}
# 1.x: the token of each field in a frame line (0: "N)"), "D": the first after the length (RTR or data)
V1_TOKENS = {"1.0": {"O": 1, "I": 2, "L": 3, "D": 4}, "1.1": {"O": 1, "T": 2, "I": 3, "L": 4, "D": 5},
             "1.2": {"O": 1, "B": 2, "T": 3, "I": 4, "L": 5, "D": 6},
             "1.3": {"O": 1, "B": 2, "T": 3, "I": 4, "L": 6, "D": 7}}
_SPACE = np.zeros(256, bool)
_SPACE[[9, 10, 12, 13, 32]] = True   # RE2's \s: the regexes' columns are exactly these tokens
_DATA_PY = re.compile(rb"(?:[\t\n\f\r ]+[0-9A-Fa-f]{2})*(?=[\t\n\f\r ]|$)")   # _DATA's group, in re
_POW10 = 10 ** np.arange(19, dtype=np.int64)
_PAD = 16   # _layout's cells: bytes before the line (≤ _NUM_W, the zeros before the block)
_NUM_W = 18   # digits a number token may have (a longer one: the line is unreadable)


def v2_regex(columns: str) -> bytes | None:
    """The frame regex of a 2.x file whose ``;$COLUMNS=`` is ``columns`` (None: columns not known
    here, or no time, type, id or length column)."""
    cols = [c.strip() for c in columns.split(",") if c.strip()]
    if not {"O", "T", "I"} <= set(cols) or not {"L", "l"} & set(cols):
        return None
    parts = []
    for i, c in enumerate(cols):
        if c == "D":
            if i != len(cols) - 1:
                return None
            return rb"^\s*" + rb"\s+".join(parts) + _DATA
        if c not in _V2_COLUMN:
            return None
        parts.append(_V2_COLUMN[c])
    return rb"^\s*" + rb"\s+".join(parts) + rb"(?:\s|$)"


def _start_datetime(value: bytes) -> datetime | None:
    """``;$STARTTIME`` (days since 1899-12-30, fractional) as the time it writes (no zone)."""
    try:
        return datetime(1899, 12, 30) + timedelta(days=float(value.strip()))
    except (ValueError, OverflowError):
        return None


def _start_ns(value: bytes) -> int | None:
    try:
        return round((_EPOCH_1899 + timedelta(days=float(value.strip()))).timestamp() * 1e9)
    except (ValueError, OverflowError):   # not a number, or no date
        return None


class TrcReader(TextLogReader):
    """The frames of a PEAK TRC log (see the module); buses named ``bus1``, ``bus2``…; after
    reading, ``version`` (the file version read) and ``start_ns`` (the file's start, epoch ns)."""

    format = "trc"
    title = "PEAK TRC"
    suffixes = (".trc",)
    iface_prefix = "bus"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.version = "1.0"
        self.columns: str | None = None
        self.start_ns: int | None = None
        self._regex: bytes | None = None
        self._check: bytes | None = None
        self._tokens: dict[str, int] = {}
        self._directives(self._head())

    @staticmethod
    def sniff(head: bytes) -> bool:
        """A ``;$FILEVERSION=`` line among the first lines."""
        return re.search(rb"(?m)^\s*;\$FILEVERSION=", head) is not None

    def _head(self) -> bytes:
        with self._open() as fh:
            return fh.read(1 << 16)

    def _directives(self, text: bytes) -> None:
        """The header's ``;$FILEVERSION``, ``;$STARTTIME``, ``;$COLUMNS`` (up to the first frame)."""
        for m in re.finditer(rb"(?m)^\s*;\$(FILEVERSION|STARTTIME|COLUMNS)=([^\r\n]*)", text):
            key, value = m.group(1), m.group(2).strip()
            if key == b"FILEVERSION":
                self.version = value.decode("ascii", "replace")
            elif key == b"STARTTIME":
                self.start_ns = _start_ns(value)
                self._log_start(_start_datetime(value), f"TRC header ;$STARTTIME={value.decode('ascii', 'replace')}"
                                " (days since 1899-12-30)")
            else:
                self.columns = value.decode("ascii", "replace")
        if self.log_start is None:   # 1.x: PEAK's comment ";   Start time: 31.01.2024 12:00:00.123.0"
            m = re.search(rb"(?m)^\s*;\s*Start time:\s*(\d{1,2})\.(\d{1,2})\.(\d{4})\s+(\d{1,2}):(\d{2}):(\d{2})"
                          rb"(?:\.(\d{1,3}))?", text)
            if m is not None:
                d, mo, y, h, mi, sec = (int(x) for x in m.groups()[:6])
                try:
                    when = datetime(y, mo, d, h, mi, sec, int((m.group(7) or b"0").ljust(3, b"0")) * 1000)
                except ValueError:
                    when = None
                self._log_start(when, f"TRC header comment '{m.group(0).decode('ascii', 'replace').strip()}'")
        if self.version.startswith("2"):
            cols = [c.strip() for c in (self.columns or _DEFAULT_COLUMNS.get(self.version, _DEFAULT_COLUMNS["2.1"]))
                    .split(",")]
            self._regex = v2_regex(",".join(cols))
            self._tokens = {c: i for i, c in enumerate(cols)}
        else:
            version = self.version if self.version in V1_RE else "1.0" if self.version in ("", "1.0") else None
            self._regex = None if version is None else V1_RE[version]
            self._tokens = {} if version is None else V1_TOKENS[version]
        self._check = None if self._regex is None else re.sub(rb"\(\?P<\w+>", b"(?:", self._regex)

    def _block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        """A block of TRC lines. Lines laid out like a frame line of the block (the same blanks in
        the same bytes through its first data token: PEAK's and python-can's fixed columns; a few
        layouts a block) are checked column by column and cut at that line's token positions with
        numpy alone (:meth:`_layout`: only lines the version's regex takes, with the same fields);
        the other lines get one RE2 match (no captures), their frames cut from their own tokens
        (the regex's columns are exactly those tokens), the rest structure or unreadable."""
        n = len(ends)
        numbers = np.arange(first_line, first_line + n)
        structure = V2_STRUCTURE if self.version.startswith("2") else V1_STRUCTURE
        starts = np.concatenate(([0], ends[:-1]))
        if self._regex is None:   # a version or columns not known here: every non-structure line unreadable
            pa, pc = _arrow()
            bad = ~pc.match_substring_regex(_arrow_lines(buf, ends), structure).to_numpy(zero_copy_only=False)
            self._count_bad(bad, numbers)
            return None
        raw = np.frombuffer(buf, np.uint8)
        rawp = np.concatenate((np.zeros(_NUM_W, np.uint8), raw, np.zeros(256, np.uint8)))
        vtab = b"\x0b" in buf
        check_py = re.compile(self._check)   # Python's re: the same lines as RE2 but for a \v (then: RE2)
        bad = np.zeros(n, bool)
        todo = np.arange(n)
        parts, where = [], []
        for _ in range(8):
            if todo.size < 64:
                break
            # the sample from the last lines: right-aligned columns widen as a log goes on (the
            # message number, the time), so the last layout is the most common, then the one before
            probe = todo[-64:][::-1].tolist()
            sample = next((r for r in probe if b"\x0b" not in (line := buf[int(starts[r]):int(ends[r])])
                           and check_py.match(line)), None)
            if sample is None:
                break
            got = self._layout(buf, rawp, int(starts[sample]), int(ends[sample]), starts[todo], ends[todo],
                               vtab)
            if got is None:
                break
            match, fields = got
            sel = todo[match]
            b, long = self._assemble(buf, ends, sel, *fields)
            bad[sel[long]] = True
            if b is not None:
                parts.append(b)
                where.append(sel[~long])
            todo = todo[~match]
            if todo.size == 0:
                break
        if todo.size:
            few = [buf[int(starts[r]):int(ends[r])] for r in todo[:257].tolist()]
            if todo.size <= 256 and not any(b"\x0b" in line for line in few):   # a header: no pyarrow
                ok = np.array([check_py.match(line) is not None for line in few], bool)
                structure_py = re.compile(structure)
                bad[todo[~ok]] = [structure_py.match(line) is None for line in np.array(few, object)[~ok]]
            else:
                pa, pc = _arrow()
                lines = _arrow_lines(buf, ends).take(pa.array(todo))
                ok = pc.match_substring_regex(lines, self._check).to_numpy(zero_copy_only=False)
                if not ok.all():
                    bad[todo[~ok]] = ~pc.match_substring_regex(lines.filter(pa.array(~ok)), structure).to_numpy(
                        zero_copy_only=False)
            rows = todo[ok]
            if rows.size:
                b, long = self._tokens_batch(buf, ends, rows, raw, rawp)
                bad[rows[long]] = True
                if b is not None:
                    parts.append(b)
                    where.append(rows[~long])
        self._count_bad(bad, numbers)
        if not parts:
            return None
        if len(parts) == 1:
            return parts[0]
        return _concat(parts, np.argsort(np.concatenate(where), kind="stable"))

    def _layout(self, buf: bytes, rawp: np.ndarray, s0: int, e0: int, st: np.ndarray, en: np.ndarray,
                vtab: bool):
        """The lines ``buf[st:en]`` laid out like line ``buf[s0:e0]`` (a frame by the regex): the
        same blanks in the same bytes through its first data token (through its end if it has
        none), and each column's bytes of the column's kind (digits, hex, a type the version
        has…), so just the lines the regex takes. (which, their fields as :meth:`_assemble` takes
        them), or None when the line is no layout to use; ``vtab``: the block has a vertical tab.

        The ranges each column allows (blanks as RE2's \\s, digits, hex digits, the dot) checked
        eight bytes at a time, a word column of every line at once (:func:`_swar_ok`), the few
        other columns byte by byte; the numbers read as words too (:func:`_swar8`)."""
        tk = self._tokens
        v2 = self.version.startswith("2")
        line = buf[s0:e0]
        toks = [(m.start(), m.end()) for m in re.finditer(rb"[^\t\n\f\r ]+", line)]
        need = [tk[c] for c in ("O", "T", "B", "I", "L", "l") if c in tk]
        if len(toks) <= max(need):
            return None
        d = tk.get("D")
        has_d = d is not None and len(toks) > d
        width = toks[d][1] + 1 if has_d else len(line)   # through a blank after the first data token
        if width > len(line) or width > 160 or any(toks[i][1] - toks[i][0] > 15 for i in need):
            return None
        o0, o1 = toks[tk["O"]]
        dot = line.find(b".", o0, o1)
        i0, i1 = toks[tk["I"]]
        n0, n1 = toks[tk.get("N", 0)]   # the message number: digits (1.x: then a ')')
        if dot == o0 or dot == o1 - 1 or i1 - i0 > 8 or (not v2 and n1 - n0 < 2):
            return None
        P = _PAD   # the cells start P bytes before the line: a number's last 16 bytes are two words
        spec = _Spec((P + width + 7) // 8 * 8)   # (the pad and the tail: not checked)
        own = line[:width]
        ink = []   # columns only said not to be blanks (a reserved column, the first data token)
        for j, ch in enumerate(own):
            if _SPACE[ch]:   # RE2's \\s: 9, 10, 12, 13 (the range takes 11, told apart below), 32
                spec.range(P + j, P + j + 1, 9, 13)
                spec.lo2[P + j] = spec.hi2[P + j] = 32
            else:
                ink.append(j)
        exact = [] if v2 else [(n1 - 1, 41)]   # 1.x: "N)"
        if v2:
            if "N" in tk:
                spec.range(P + n0, P + n1, 48, 57)
        else:
            spec.range(P + n0, P + n1 - 1, 48, 57)
        if dot >= 0:   # the time stamp: digits, its dot where the layout has it (the regex allows one)
            spec.range(P + o0, P + dot, 48, 57)
            spec.exact(P + dot, P + dot + 1, 46)
            spec.range(P + dot + 1, P + o1, 48, 57)
        else:
            spec.range(P + o0, P + o1, 48, 57)
        for col in ("B", "L", "l"):
            if col in tk:
                spec.range(P + toks[tk[col]][0], P + toks[tk[col]][1], 48, 57)
        dash_id = v2 and i1 - i0 == 1 and line[i0:i1] == b"-"   # an ER line's id
        if dash_id:
            exact.append((i0, 45))
        else:
            spec.hex(P + i0, P + i1)
        coded = set()
        for col in ("T", "d"):
            if col in tk:
                coded.update(range(*toks[tk[col]]))
        ink = [j for j in ink if spec.need[0, P + j] == 0 and j not in coded and (j, 41) not in exact
               and (j, 45) not in exact]
        words = _u64_at(rawp)
        base = st + (_NUM_W - P)   # each line's cells in rawp
        match = _swar_ok(words, base, spec.consts(), spec.need_words()[0])
        match &= (en - st >= width) if has_d else (en - st == width)
        for at, ch in exact:
            match &= rawp[base + P + at] == ch
        for j in ink:
            match &= ~_SPACE[rawp[base + P + j]]
        if vtab:   # a vertical tab is no blank to RE2: not where the layout has a blank
            for j in range(width):
                if _SPACE[own[j]]:
                    match &= rawp[base + P + j] != 11

        def code_in(a: int, b: int, codes: tuple[bytes, ...]) -> np.ndarray:   # the token one of codes
            mask = (1 << (8 * (b - a))) - 1
            token = words[base + (P + a)] & np.uint64(mask)   # its bytes as one word (at most 8)
            ok = np.zeros(len(base), bool)
            for c in codes:
                if len(c) == b - a:
                    ok |= token == np.uint64(int.from_bytes(c, "little"))
            return ok

        if "T" in tk:
            match &= code_in(*toks[tk["T"]], _V2_TYPES if v2 else (b"Rx", b"Tx", b"Error"))
        if "d" in tk:
            match &= code_in(*toks[tk["d"]], (b"Rx", b"Tx", b"-"))
        if not match.all():
            base = base[match]
        k = len(base)
        m_st = st[match]

        def number(a: int, b: int) -> np.ndarray:   # the digits of columns [a, b) (at most 16)
            v = _swar8(_word(words, base + (P + b - 8), max(0, 8 - (b - a)), 8, 48))
            if b - a > 8:
                v += _swar8(_word(words, base + (P + b - 16), 16 - (b - a), 8, 48)) * 100_000_000
            return v

        def col(j: int) -> np.ndarray:
            return rawp[base + P + j]

        if dot >= 0:
            ms = number(o0, dot) * 10 ** (o1 - dot - 1) + number(dot + 1, o1)
        else:
            ms = number(o0, o1)
        dec = np.full(k, 0 if dot < 0 else o1 - dot - 1)
        dlc = number(*toks[tk["l" if "l" in tk else "L"]])
        dash = np.full(k, dash_id)
        raw_id = (np.zeros(k, np.int64) if dash_id
                  else _swar_hex8(_word(words, base + (P + i1 - 8), 8 - (i1 - i0), 8, 48)))
        if "T" in tk:
            t0 = toks[tk["T"]][0]
            typ = col(t0).astype(np.uint16) << 8 | col(t0 + 1)
        else:
            typ = np.full(k, _code(b"DT"), np.uint16)
        rtr_token = np.zeros(k, bool)
        if has_d and not v2:
            d0, d1 = toks[d]
            if d1 - d0 == 3:
                rtr_token = (col(d0) == 82) & (col(d0 + 1) == 84) & (col(d0 + 2) == 82)
        bus = number(*toks[tk["B"]]) if "B" in tk else np.ones(k, np.int64)
        d_s = m_st + (toks[d][0] if has_d else 0)
        fields = (ms, dec, dlc, raw_id, np.full(k, i1 - i0), dash, typ, rtr_token, bus, np.zeros(k, bool),
                  np.full(k, has_d), d_s)
        return match, fields

    def _tokens_batch(self, buf: bytes, ends: np.ndarray, rows: np.ndarray, raw: np.ndarray,
                      rawp: np.ndarray) -> tuple[FrameBatch | None, np.ndarray]:
        """The frames of the lines ``rows`` cut from their own tokens (:meth:`_cut`); a few lines
        of a block (its layouts' left-overs) copied out first, so only their bytes are looked at."""
        if len(rows) * 64 < len(ends):
            starts = np.concatenate(([0], ends[:-1]))
            sub = b"".join(buf[int(starts[r]):int(ends[r])] for r in rows.tolist())
            sub_ends = np.cumsum(ends[rows] - starts[rows])
            sub_raw = np.frombuffer(sub, np.uint8)
            sub_rawp = np.concatenate((np.zeros(_NUM_W, np.uint8), sub_raw, np.zeros(256, np.uint8)))
            buf, ends, rows, raw, rawp = sub, sub_ends, np.arange(len(rows)), sub_raw, sub_rawp
        sp = _SPACE[raw]   # the block ends with a newline: every token ends before it
        edges = np.flatnonzero(sp[1:] != sp[:-1]) + 1   # alternately a token's start and its end
        if not sp[0]:
            edges = np.concatenate(([0], edges))
        tok_s, tok_e = edges[0::2], edges[1::2]
        starts = np.concatenate(([0], ends[:-1]))[rows]
        first = np.searchsorted(tok_s, starts)
        n_tok = np.searchsorted(tok_s, ends[rows]) - first
        tk = self._tokens
        spans = {}
        for c, i in tk.items():
            if c == "D":
                at = np.minimum(first + i, len(tok_s) - 1)
                spans[c] = (tok_s[at], tok_e[at])
            else:
                spans[c] = (tok_s[first + i], tok_e[first + i])
        has_d = n_tok > tk.get("D", 10 ** 6)
        return self._cut(buf, raw, rawp, ends, rows, spans, has_d)

    def _cut(self, buf: bytes, raw: np.ndarray, rawp: np.ndarray, ends: np.ndarray, rows: np.ndarray, spans: dict,
             has_d: np.ndarray) -> tuple[FrameBatch | None, np.ndarray]:
        """The frames of the lines ``rows`` from their columns' token spans (``spans[col]``: start
        and end arrays; ``has_d``: a token after the length); and which rows are unreadable after
        all (a number of more than 18 digits)."""
        tk = self._tokens
        k = len(rows)
        o_s, o_e = spans["O"]
        ms, dec = _decimal(rawp, o_s, o_e)
        l_s, l_e = spans["l" if "l" in tk else "L"]
        dlc, _ = _decimal(rawp, l_s, l_e)
        long = (o_e - o_s > _NUM_W) | (l_e - l_s > _NUM_W)
        i_s, i_e = spans["I"]
        dash = raw[i_s] == 45   # '-': an ER line's id
        raw_id = np.where(dash, 0, _hexval(rawp, i_s, i_e))
        last = len(raw) - 1
        if "T" in tk:
            t_s, _ = spans["T"]
            typ = raw[t_s].astype(np.uint16) << 8 | raw[np.minimum(t_s + 1, last)]
        else:
            typ = np.full(k, _code(b"DT"), np.uint16)
        d_s, d_e = spans.get("D", (np.zeros(k, np.int64), np.zeros(k, np.int64)))
        rtr_token = np.zeros(k, bool)
        if not self.version.startswith("2") and has_d.any():   # 1.x: a token RTR after the length
            j = np.flatnonzero(has_d)
            ds, de = d_s[j], d_e[j]
            rtr_token[j] = (de - ds == 3) & (raw[ds] == 82) & (raw[np.minimum(ds + 1, last)] == 84) & (
                raw[np.minimum(ds + 2, last)] == 82)
        if "B" in tk:
            b_s, b_e = spans["B"]
            bus, _ = _decimal(rawp, b_s, b_e)
            long |= b_e - b_s > _NUM_W
        else:
            bus = np.ones(k, np.int64)
        return self._assemble(buf, ends, rows, ms, dec, dlc, raw_id, i_e - i_s, dash, typ, rtr_token, bus, long,
                              has_d, d_s)

    def _assemble(self, buf, ends, rows, ms, dec, dlc, raw_id, id_len, dash, typ, rtr_token, bus, long, has_d,
                  d_s) -> tuple[FrameBatch | None, np.ndarray]:
        """The FrameBatch of the fields cut from lines ``rows`` (both cuts end here)."""
        is_err = (typ == _code(b"ER")) | (typ == _code(b"Er"))    # 2.x ER, 1.x Error
        fd = np.isin(typ, [_code(b"FD"), _code(b"FB"), _code(b"FE"), _code(b"BI")])
        rtr = (typ == _code(b"RR")) | rtr_token
        info = np.zeros(len(rows), bool) if self.version.startswith("2") else (id_len == 8) & (raw_id == 0xFFFFFFFF)
        if fd.any() and "l" not in self._tokens:
            dlc = np.where(fd, _DLC_LEN[np.clip(dlc, 0, 15)], dlc)
        ext = (id_len > 4) & ~is_err & ~dash
        dlc = np.where(is_err, 0, np.clip(dlc, 0, 64)).astype(np.int16)
        kind = np.where(is_err, ERR, ext * EXT | rtr * RTR | fd * FD).astype(np.uint8)
        can_id = np.where(is_err, 0, raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        if (dec == 3).all():   # 2.x: µs
            t_ns = ms * 1000
        else:
            scale = np.where(dec <= 6, _POW10[np.clip(6 - dec, 0, 18)], 1)
            t_ns = np.where(dec <= 6, ms * scale, ms // _POW10[np.clip(dec - 6, 0, 18)])
        keep = ~long & ~info
        if not keep.any():
            return None, long
        if not keep.all():
            t_ns, can_id, dlc, kind, bus, d_s, has_d, rows = (
                a[keep] for a in (t_ns, can_id, dlc, kind, bus, d_s, has_d, rows))
        events = []
        for r in np.flatnonzero(_event_id(can_id) & (kind == 0)).tolist():
            if not has_d[r]:
                events.append((r, b""))
                continue
            a = int(d_s[r])
            text = _DATA_PY.match(b" " + buf[a:int(ends[rows[r]])]).group(0)
            events.append((r, bytes.fromhex(text.decode())))
        return FrameBatch(t_ns, can_id, dlc, kind, self._buses(bus), events), long

    def _buses(self, bus: np.ndarray) -> np.ndarray:
        """Interface indices of bus numbers (named ``bus1``…)."""
        if (bus == bus[0]).all():
            uniq, inv = bus[:1], np.zeros(len(bus), np.int64)
        else:
            uniq, inv = np.unique(bus, return_inverse=True)
        local = [self._iface_index.setdefault(f"{self.iface_prefix}{int(u)}", len(self._iface_index)) for u in uniq]
        self.interfaces = list(self._iface_index)
        return np.asarray(local, np.int16)[inv.ravel()]

    def _captures(self, lines) -> FrameBatch | None:
        """The same lines read by RE2's captures alone (the regex's definition; for the tests)."""
        pa, pc = _arrow()
        m = pc.extract_regex(lines, self._regex)
        ok = m.is_valid().to_numpy(zero_copy_only=False)
        if not ok.any():
            return None
        m = m.filter(pa.array(ok))
        if not self.version.startswith("2"):   # 1.x: id FFFFFFFF is bus information, not a frame
            info = pc.equal(pc.utf8_upper(m.field("id").cast(pa.string())), pa.scalar("FFFFFFFF"))
            m = m.filter(pc.invert(info))
            if len(m) == 0:
                return None
        return self._frames(m)

    def _frames(self, m) -> FrameBatch:
        pa, pc = _arrow()
        names = [m.type.field(i).name for i in range(m.type.num_fields)]
        k = len(m)
        typ = m.field("t").to_numpy(zero_copy_only=False).astype("S2")
        ms = pc.cast(m.field("ms").cast(pa.string()), pa.int64()).to_numpy()
        frac = pc.utf8_slice_codeunits(pc.utf8_rpad(pc.fill_null(m.field("frac"), b"").cast(pa.string()), 6, "0"), 0, 6)
        t_ns = ms * 1_000_000 + pc.cast(frac, pa.int64()).to_numpy()
        ids = m.field("id")
        is_err = (typ == b"ER") | (typ == b"Er")   # "Error" cut to two bytes
        id_text = pc.if_else(pc.equal(ids, pa.scalar(b"-")), pa.scalar(b"0"), ids)
        ext = (pc.binary_length(id_text).to_numpy() > 4) & ~is_err
        raw_id = np.where(is_err, 0, _hex(id_text))
        if "len" in names:
            dlc = pc.cast(m.field("len").cast(pa.string()), pa.int64()).to_numpy()
        else:
            dlc = pc.cast(m.field("dlc").cast(pa.string()), pa.int64()).to_numpy()
        fd = np.isin(typ, (b"FD", b"FB", b"FE", b"BI"))
        if fd.any() and "len" not in names:
            dlc = np.where(fd, _DLC_LEN[np.clip(dlc, 0, 15)], dlc)
        rtr = typ == b"RR"
        ext &= ~pc.equal(ids, pa.scalar(b"-")).to_numpy(zero_copy_only=False)
        if "rtr" in names:
            rtr |= pc.is_valid(m.field("rtr")).to_numpy(zero_copy_only=False) & (
                pc.binary_length(pc.fill_null(m.field("rtr"), b"")).to_numpy() > 0)
        dlc = np.where(is_err, 0, np.clip(dlc, 0, 64)).astype(np.int16)
        kind = np.where(is_err, ERR, ext * EXT | rtr * RTR | fd * FD).astype(np.uint8)
        can_id = (raw_id & np.where(ext, 0x1FFFFFFF, 0x7FF)).astype(np.uint32)
        bus = (pc.cast(m.field("bus").cast(pa.string()), pa.int64()).to_numpy() if "bus" in names
               else np.ones(k, np.int64))
        data = pc.replace_substring_regex(m.field("data"), rb"\s", b"")
        return FrameBatch(t_ns, can_id, dlc, kind, self._buses(bus), _events(can_id, kind, data))


def _code(code: bytes) -> int:
    return code[0] << 8 | code[1]


def _cells(rawp: np.ndarray, s: np.ndarray, e: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The last ``width`` bytes of each token ``raw[s:e]`` right-aligned ((n, width), one gather of
    rows of a strided view; ``rawp`` is raw with _NUM_W zero bytes before it) and which cells lie
    inside the token."""
    win = np.lib.stride_tricks.sliding_window_view(rawp, width)
    cells = win[e - width + _NUM_W]
    inside = np.arange(width) >= (width - (e - s))[:, None]
    return cells, inside


def _decimal(rawp: np.ndarray, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decimal tokens (digits, maybe one '.'; the regex checked them): their digits' value and the
    number of digits after the dot."""
    width = int(min(_NUM_W, (e - s).max()))
    cells, inside = _cells(rawp, s, e, width)
    dot = inside & (cells == 46)
    has_dot = dot.any(axis=1)
    dec = np.where(has_dot, width - 1 - np.argmax(dot, axis=1), 0)
    digit = np.where(inside & ~dot, cells.astype(np.int64) - 48, 0)
    if not has_dot.any():
        return digit @ _POW10[width - 1::-1], dec
    # a cell's power of ten: its place from the right, one less left of the dot
    left = (np.arange(width)[None, :] < (width - 1 - dec)[:, None]) & has_dot[:, None]
    place = np.arange(width - 1, -1, -1)[None, :] - left
    return (digit * _POW10[np.clip(place, 0, 18)]).sum(axis=1), dec


def _hexval(rawp: np.ndarray, s: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Hex tokens of up to 8 digits (the regex checked them) to their value."""
    width = int(min(8, (e - s).max()))
    cells, inside = _cells(rawp, s, e, width)
    nib = np.where(inside, _HEXVAL0[cells], 0).astype(np.int64)
    return nib @ (16 ** np.arange(width - 1, -1, -1, dtype=np.int64))
