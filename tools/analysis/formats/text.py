"""What the two text formats (candump ``-L``, Vector ASC) share: the file read in blocks of whole
lines (2 MB), the numpy check of a block's lines (SWAR: eight bytes a ``uint64`` operation), the
hex and decimal digit tables, and the RE2 side in pyarrow's compute kernels for the lines the
numpy check leaves — pyarrow imported only then (:func:`_arrow`), so a clean log never imports it.

How the check works: the first bytes of each line are gathered into a row of cells, every byte
checked against the range(s) its column allows eight bytes at a time (one addition sets a byte's
high bit where the byte is ≥ a bound), and the fields read as words too (decimal and hex digits
by SWAR into exact integers). Chosen: numpy for the common path, no Python code per line;
pyarrow (already a core dependency, for the Parquet timeline) for the regexes; polars would be a
new dependency. A line that is not a frame is counted, with the number of the first such line;
what a format calls structure (blank lines, an ASC header) is not counted.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from tools.analysis.formats.frames import FrameBatch, FrameReader, _event_id

if TYPE_CHECKING:
    import pyarrow as pa


def _arrow():
    """pyarrow and its compute kernels, imported when a text log is read (a BLF log needs neither)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    return pa, pc


class TextLogReader(FrameReader):
    """A text log read block by block of whole lines; a format's reader cuts a block's frames
    (:meth:`_block`). Interfaces are named by the log's text, after ``iface_prefix``."""

    iface_prefix = ""

    def __iter__(self) -> Iterator[FrameBatch]:
        first_line = 1
        for buf in self._blocks():
            ends = np.flatnonzero(np.frombuffer(buf, np.uint8) == 10) + 1
            n = len(ends)
            self.lines += n
            batch = self._block(buf, ends, first_line)
            first_line += n
            if batch is not None and len(batch):
                yield batch

    def _block(self, buf: bytes, ends: np.ndarray, first_line: int) -> FrameBatch | None:
        """The frames of the lines of ``buf`` (ending at ``ends``; the first is ``first_line``)."""
        raise NotImplementedError

    def _blocks(self) -> Iterator[bytes]:
        """The file in blocks of whole lines (the last one given a newline if it has none)."""
        with self._open() as fh:
            tail = b""
            while True:
                chunk = fh.read(self.block_bytes)
                buf = tail + chunk if tail else chunk
                if not buf:
                    self._stream_end(fh)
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
                    self._stream_end(fh)
                    return

    def _count_bad(self, bad: np.ndarray, first_line: int | np.ndarray) -> None:
        """Count the ``bad`` lines; ``first_line``: the number of the first line, or every line's."""
        if bad.any():
            self.unreadable_lines += int(bad.sum())
            if self.first_unreadable_line is None:
                i = int(np.argmax(bad))
                self.first_unreadable_line = first_line + i if isinstance(first_line, int) else int(first_line[i])

    def _iface_ids(self, names: pa.Array) -> np.ndarray:
        """Indices into ``interfaces`` of ``names``, after ``iface_prefix`` (ASC channel numbers: ``ch1``…)."""
        pc = _arrow()[1]
        enc = pc.dictionary_encode(names)   # binary: a name need not be UTF-8 (decoded as _iface_keys does)
        prefix = self.iface_prefix
        local = [self._iface_index.setdefault(prefix + n.decode("utf-8", "replace"), len(self._iface_index))
                 for n in enc.dictionary.to_pylist()]
        self.interfaces = list(self._iface_index)
        return np.asarray(local, np.int16)[enc.indices.to_numpy(zero_copy_only=False)]

    def _iface_keys(self, keys: np.ndarray) -> np.ndarray:
        """Interface indices of names given as (n, 1 or 2) little-endian words, zero-filled."""
        if (keys == keys[0]).all():
            uniq, inv = keys[:1], np.zeros(len(keys), np.int64)
        else:
            uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        prefix = self.iface_prefix
        names = [prefix + u.astype("<u8").tobytes().rstrip(b"\0").decode("utf-8", "replace") for u in uniq]
        local = [self._iface_index.setdefault(name, len(self._iface_index)) for name in names]
        self.interfaces = list(self._iface_index)
        return np.asarray(local, np.int16)[inv.ravel()]


def _arrow_lines(buf: bytes, ends: np.ndarray) -> pa.BinaryArray:
    """The lines of ``buf`` (ending at ``ends``) as one pyarrow binary array, without a copy."""
    pa = _arrow()[0]
    offsets = np.concatenate(([0], ends)).astype(np.int32)
    return pa.BinaryArray.from_buffers(pa.binary(), len(ends), [None, pa.py_buffer(offsets), pa.py_buffer(buf)])


_H = 0x8080808080808080
_CHECK_LINES = 1 << 15   # lines checked at a time (the word arrays stay in the cache)
_ONES = np.uint64(0x0101010101010101)


def _rep(b: int) -> np.uint64:
    return np.uint64(int.from_bytes(bytes([b]) * 8, "little"))


def _swar8(words: np.ndarray) -> np.ndarray:
    """Eight ASCII decimal digits per little-endian uint64 to their value (SWAR: three
    multiply-shift steps instead of eight digit steps)."""
    x = (words - np.uint64(0x3030303030303030)) & np.uint64(0x0F0F0F0F0F0F0F0F)
    x = (x * np.uint64(2561)) >> np.uint64(8)
    x = ((x & np.uint64(0x00FF00FF00FF00FF)) * np.uint64(6553601)) >> np.uint64(16)
    x = ((x & np.uint64(0x0000FFFF0000FFFF)) * np.uint64(42949672960001)) >> np.uint64(32)
    return x.astype(np.int64)


def _swar_hex8(w: np.ndarray) -> np.ndarray:
    """Eight ASCII hex digits per little-endian uint64 (the first the most significant) to their value."""
    nib = (w & _rep(0x0F)) + ((w >> np.uint64(6)) & _ONES) * np.uint64(9)   # '0'–'9', 'a'–'f', 'A'–'F'
    m4, m8 = np.uint64(0x000F000F000F000F), np.uint64(0x000000FF000000FF)
    pairs = ((nib & m4) << np.uint64(4)) | ((nib >> np.uint64(8)) & m4)
    quads = ((pairs & m8) << np.uint64(8)) | ((pairs >> np.uint64(16)) & m8)
    return (((quads & np.uint64(0xFFFF)) << np.uint64(16)) | ((quads >> np.uint64(32)) & np.uint64(0xFFFF))).astype(
        np.int64)


def _word_at(cells: np.ndarray, offset: int, keep_from: int, keep_to: int, fill: int) -> np.ndarray:
    """The 8 bytes at ``offset`` of each row of ``cells`` as a little-endian uint64, the bytes
    outside [keep_from, keep_to) replaced by ``fill``."""
    w = np.ndarray((len(cells),), "<u8", cells, offset, (cells.strides[0],))
    keep = sum(0xFF << (8 * i) for i in range(keep_from, keep_to))
    return (w & np.uint64(keep)) | np.uint64(int.from_bytes(bytes([fill]) * 8, "little") & ~keep)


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

    The check is :func:`_swar_ok`'s, a word column at a time.
    SWAR, 8 bytes per operation: a byte x < 0x80 lies in [lo, hi] iff the high bit of
    x + (0x80 − lo) is set and that of x + (0x80 − hi − 1) is not — no sum carries into the next
    byte while x < 0x80, which is checked too; the second range applies to x | fold (hex letters
    folded to lower case)."""
    width = len(consts[0]) * 8
    checked = tuple(c[skip:] for c in consts)
    win = np.lib.stride_tricks.sliding_window_view(raw, width)
    ok = np.empty(len(st), bool)
    cells = np.empty((len(st), width), np.uint8)
    for a in range(0, len(st), _CHECK_LINES):
        b = min(a + _CHECK_LINES, len(st))
        c = cells[a:b]
        c[:] = win[st[a:b]]
        x = c.view("<u8")[:, skip:]   # a word column: a strided view of the cells just gathered
        nd = need(a, b)[:, skip:]
        ok[a:b] = _swar_columns(lambda j, x=x: x[:, j], b - a, checked, nd[0] if len(nd) == 1 else nd)
    return cells, ok


def _u64_at(raw: np.ndarray) -> np.ndarray:
    """``raw`` (uint8) as overlapping little-endian uint64 words, one at every byte:
    ``_u64_at(raw)[pos]`` gathers the 8 bytes at each of ``pos`` as one word (a 1-D gather)."""
    return np.ndarray((len(raw) - 7,), "<u8", raw, 0, (1,))


def _swar_ok(words: np.ndarray, st: np.ndarray, consts: tuple[np.ndarray, ...], need: np.ndarray) -> np.ndarray:
    """Which of the lines at ``st`` have every byte marked in ``need`` (uint64 words, 0x80 per
    byte checked; (n_words,) for every line alike, or (n, n_words) a line) within its allowed
    ranges — :func:`_swar_check`'s test, one word column at a time: each a 1-D gather from
    ``words`` (:func:`_u64_at` of the buffer) and a few operations on a scalar constant (long
    inner loops: a row of a few words broadcast is several times slower)."""
    return _swar_columns(lambda j: words[st + 8 * j], len(st), consts, need)


def _swar_columns(column, n: int, consts: tuple[np.ndarray, ...], need: np.ndarray) -> np.ndarray:
    """:func:`_swar_ok`'s test of ``n`` lines whose word column j is ``column(j)``."""
    add_lo, add_hi, fold, add_lo2, add_hi2 = consts
    H = np.uint64(_H)
    bad_any = np.zeros(n, np.uint64)
    for j in range(len(add_lo)):
        nj = need[..., j]
        if nj.ndim == 0 and nj == 0:
            continue
        x = column(j)
        bad = x & H                                      # not ASCII
        r = x + add_lo[j]
        r &= ~(x + add_hi[j])
        f = x | fold[j]
        r2 = f + add_lo2[j]
        r2 &= ~(f + add_hi2[j])
        r |= r2
        bad |= ~r
        bad &= nj
        bad_any |= bad
    return bad_any == 0


def _word(words: np.ndarray, pos: np.ndarray, keep_from: int, keep_to: int, fill: int) -> np.ndarray:
    """The 8 bytes at each of ``pos`` (``words``: :func:`_u64_at`) as a little-endian uint64, the
    bytes outside [keep_from, keep_to) replaced by ``fill``."""
    keep = sum(0xFF << (8 * i) for i in range(keep_from, keep_to))
    return (words[pos] & np.uint64(keep)) | np.uint64(int.from_bytes(bytes([fill]) * 8, "little") & ~keep)


_HEXVAL = np.full(256, -1, np.int64)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEXVAL[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _HEXVAL[_c] = 10 + _i
_HEXVAL0 = np.maximum(_HEXVAL, 0).astype(np.uint8)   # for regex-checked text: no invalid digit is left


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
