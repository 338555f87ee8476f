"""Precompiled ``struct`` codecs of the cyclic frames: SYNC, RPDO1, TPDO1, heartbeat, EMCY, NMT.

The PDO codecs are built from the object dictionary's mapping (``bus.object_dictionary``) once
at start-up; on the hot path an encode or decode is one ``struct`` call. Decoding never raises:
a frame with an unknown ID or the wrong length comes back as a ``Undecodable``.

Field limits: set-points (target torque, torque values) saturate at their integer range;
counters and positions (0x6064, the 0x2001 time stamp) wrap, as drive firmware does.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from bus import cob_id
from bus.object_dictionary import (
    CONTROLWORD,
    POSITION_ACTUAL,
    SAMPLE_TIME_STAMP,
    STATUSWORD,
    STRUCT_CHARS,
    TARGET_TORQUE,
    MappedObject,
)

SATURATING = {TARGET_TORQUE, 0x6072, 0x6077}


class Sync(NamedTuple):
    counter: int | None  # 1…overflow, None for a SYNC without counter


class RxPdo1(NamedTuple):
    """RPDO1 as a drive receives it (master → drive)."""

    node: int
    controlword: int
    target_torque: int  # per mille of rated torque 0x6076


class TxPdo1(NamedTuple):
    """TPDO1 as the master receives it (drive → master)."""

    node: int
    statusword: int
    position: int  # increments (int32, wraps)
    sample_time_us: int | None  # low 16 bits of the drive's µs clock at the latch; None if unmapped


class Heartbeat(NamedTuple):
    node: int
    state: int


class Emergency(NamedTuple):
    node: int
    error_code: int
    error_register: int
    vendor: bytes


class NmtCommand(NamedTuple):
    command: int
    node: int  # 0 = all nodes


class SdoFrame(NamedTuple):
    node: int
    to_server: bool  # True: request 0x600+n, False: response 0x580+n
    data: bytes


class Undecodable(NamedTuple):
    """A frame that did not decode (unknown id, wrong length): returned, not raised, so that the
    caller counts and drops bad input on the hot path without the cost of an exception."""

    can_id: int
    reason: str


def _limits(obj: MappedObject) -> tuple[int, int, bool]:
    bits = obj.bits
    signed = STRUCT_CHARS[obj.data_type].islower()
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return lo, hi, obj.index in SATURATING


class PdoCodec:
    """Pack/unpack one PDO's mapped objects with a single precompiled ``struct``.

    ``encode`` and ``decode`` take and give the values of ``fields`` (object indices) in the
    order the caller names them; the mapping's own order is handled inside. Both are generated
    once from the mapping (as ``collections.namedtuple`` generates its class), so that the hot
    path is one function call with the limits inlined and one ``struct`` call.
    """

    def __init__(self, mapping: tuple[MappedObject, ...], fields: tuple[int, ...]) -> None:
        self.mapping = mapping
        self.struct = struct.Struct("<" + "".join(STRUCT_CHARS[m.data_type] for m in mapping))
        self.length = self.struct.size
        indices = [m.index for m in mapping]
        self.fields = fields
        # position of each requested field in the mapping (None: not mapped)
        self._slots = tuple(indices.index(f) if f in indices else None for f in fields)
        self._limits = tuple(_limits(m) for m in mapping)
        self.encode = self._make_encoder()
        self.decode = self._make_decoder()

    def _make_encoder(self):
        args = [f"v{i}" for i in range(len(self.fields))]
        lines = [f"def encode({', '.join(args)}):"]
        packed = []
        for slot, (lo, hi, saturate) in enumerate(self._limits):
            if slot not in self._slots:
                packed.append("0")
                continue
            v = args[self._slots.index(slot)]
            lines.append(f"    {v} = int({v})")
            if saturate:
                lines.append(f"    if {v} > {hi}: {v} = {hi}")
                lines.append(f"    elif {v} < {lo}: {v} = {lo}")
            elif lo < 0:  # two's-complement wrap
                lines.append(f"    {v} = (({v} - {lo}) & {hi - lo}) + {lo}")
            else:
                lines.append(f"    {v} = {v} & {hi}")
            packed.append(v)
        lines.append(f"    return _pack({', '.join(packed)})")
        namespace = {"_pack": self.struct.pack}
        # Generated source, compiled once per mapping: the encoder is straight-line code with the
        # limits as constants, about 20x faster than canopen's PDO API per control cycle (README,
        # benchmarks/bus_benchmarks.py: 4.3 vs 85 µs) and tested byte-identical to it
        # (tests/test_codecs.py). The source is built only from the OD mapping, never from input.
        exec("\n".join(lines), namespace)
        encode = namespace["encode"]
        encode.__doc__ = "Bytes of the PDO for values of ``fields``; saturates set-points, wraps the rest."
        return encode

    def _make_decoder(self):
        names = [f"r{i}" for i in range(len(self.mapping))]
        values = ", ".join("None" if s is None else names[s] for s in self._slots)
        src = (f"def decode(data):\n"
               f"    if len(data) != {self.length}: return None\n"
               f"    {', '.join(names)}, = _unpack(data)\n"
               f"    return ({values},)\n")
        namespace = {"_unpack": self.struct.unpack}
        exec(src, namespace)  # generated for speed and tested like the encoder above
        decode = namespace["decode"]
        decode.__doc__ = "Values of ``fields`` (None where unmapped), or None if the length is wrong."
        return decode

    def is_mapped(self, field: int) -> bool:
        """Whether object ``field`` is mapped into this PDO."""
        return self._slots[self.fields.index(field)] is not None

    def saturates(self, field: int, value: int) -> bool:
        """Whether ``value`` of ``field`` lies beyond its integer range (and would be clipped)."""
        slot = self._slots[self.fields.index(field)]
        lo, hi, _ = self._limits[slot]
        return value < lo or value > hi


RPDO1_FIELDS = (CONTROLWORD, TARGET_TORQUE)
TPDO1_FIELDS = (STATUSWORD, POSITION_ACTUAL, SAMPLE_TIME_STAMP)
_EMCY = struct.Struct("<HB5s")


def encode_sync(counter: int | None) -> bytes:
    """SYNC payload: empty, or the one-byte counter (1…240)."""
    return b"" if counter is None else bytes((counter & 0xFF,))


def encode_nmt(command: int, node: int = 0) -> bytes:
    return bytes((command & 0xFF, node & 0x7F))


def encode_heartbeat(state: int) -> bytes:
    return bytes((state & 0x7F,))


def encode_emcy(error_code: int, error_register: int, vendor: bytes = b"") -> bytes:
    return _EMCY.pack(error_code & 0xFFFF, error_register & 0xFF, vendor[:5].ljust(5, b"\0"))


class FrameCodec:
    """Encode and classify every frame of the bench for a set of drive node ids.

    ``rpdo`` and ``tpdo`` are the PDO codecs (derived from the EDS). ``decode(can_id, data)``
    returns one of the typed frames above or a ``Undecodable``; it never raises.
    """

    def __init__(self, nodes: tuple[int, ...], rpdo: PdoCodec, tpdo: PdoCodec,
                 rpdo_ids: dict[int, int] | None = None, tpdo_ids: dict[int, int] | None = None) -> None:
        self.nodes = tuple(cob_id.check_node_id(n) for n in nodes)
        self.rpdo, self.tpdo = rpdo, tpdo
        self.rpdo_ids = rpdo_ids or {n: cob_id.rpdo1(n) for n in self.nodes}
        self.tpdo_ids = tpdo_ids or {n: cob_id.tpdo1(n) for n in self.nodes}
        self._by_id: dict[int, tuple] = {cob_id.NMT: (self._nmt, 0), cob_id.SYNC: (self._sync, 0)}
        for n in self.nodes:
            self._by_id[self.rpdo_ids[n]] = (self._rpdo, n)
            self._by_id[self.tpdo_ids[n]] = (self._tpdo, n)
            self._by_id[cob_id.heartbeat(n)] = (self._heartbeat, n)
            self._by_id[cob_id.emcy(n)] = (self._emcy, n)
            self._by_id[cob_id.sdo_rx(n)] = (self._sdo_rx, n)
            self._by_id[cob_id.sdo_tx(n)] = (self._sdo_tx, n)
        self._by_id[cob_id.heartbeat(cob_id.MASTER_NODE_ID)] = (self._heartbeat, cob_id.MASTER_NODE_ID)

        self.encode_rpdo = rpdo.encode  # (controlword, target_torque) -> bytes
        self.encode_tpdo = tpdo.encode  # (statusword, position, sample_time_us) -> bytes

    def decode(self, can_id: int, data: bytes | bytearray):
        """The typed frame for (can_id, data), or a ``Undecodable``; never raises."""
        entry = self._by_id.get(can_id)
        if entry is None:
            return Undecodable(can_id, "unknown id")
        handler, node = entry
        return handler(can_id, node, data)

    @staticmethod
    def _sync(can_id: int, node: int, data: bytes):
        if len(data) == 0:
            return Sync(None)
        if len(data) == 1:
            return Sync(data[0])
        return Undecodable(can_id, f"SYNC with {len(data)} bytes")

    @staticmethod
    def _nmt(can_id: int, node: int, data: bytes):
        if len(data) != 2:
            return Undecodable(can_id, f"NMT with {len(data)} bytes")
        return NmtCommand(data[0], data[1])

    def _rpdo(self, can_id: int, node: int, data: bytes):
        values = self.rpdo.decode(data)
        if values is None:
            return Undecodable(can_id, f"RPDO1 with {len(data)} bytes, expected {self.rpdo.length}")
        cw, torque = values
        return RxPdo1(node, cw or 0, torque)

    def _tpdo(self, can_id: int, node: int, data: bytes):
        values = self.tpdo.decode(data)
        if values is None:
            return Undecodable(can_id, f"TPDO1 with {len(data)} bytes, expected {self.tpdo.length}")
        sw, position, stamp = values
        return TxPdo1(node, sw or 0, position, stamp)

    @staticmethod
    def _heartbeat(can_id: int, node: int, data: bytes):
        if len(data) != 1:
            return Undecodable(can_id, f"heartbeat with {len(data)} bytes")
        return Heartbeat(node, data[0] & 0x7F)

    @staticmethod
    def _emcy(can_id: int, node: int, data: bytes):
        if len(data) != 8:
            return Undecodable(can_id, f"EMCY with {len(data)} bytes")
        code, reg, vendor = _EMCY.unpack(data)
        return Emergency(node, code, reg, bytes(vendor))

    @staticmethod
    def _sdo(can_id: int, node: int, data: bytes, to_server: bool):
        if len(data) != 8:
            return Undecodable(can_id, "SDO not 8 bytes")
        return SdoFrame(node, to_server, bytes(data))

    def _sdo_rx(self, can_id: int, node: int, data: bytes):
        return self._sdo(can_id, node, data, True)

    def _sdo_tx(self, can_id: int, node: int, data: bytes):
        return self._sdo(can_id, node, data, False)


def codecs_from_od(od, nodes: tuple[int, ...], strict: bool = True) -> FrameCodec:
    """A ``FrameCodec`` whose PDO codecs come from ``od``'s RPDO1/TPDO1 mapping and COB-IDs.

    ``od`` is the dictionary of the first node; the mapping is assumed the same on every node
    (true for the emulated drives; pass one ``FrameCodec`` per drive type otherwise). ``strict``
    (a master): RPDO1 must map 0x6071 and TPDO1 0x6064; the emulated drive takes any mapping.
    """
    from bus.object_dictionary import RPDO1_MAP, TPDO1_MAP, mapped_objects

    rpdo = PdoCodec(mapped_objects(od, RPDO1_MAP), RPDO1_FIELDS)
    tpdo = PdoCodec(mapped_objects(od, TPDO1_MAP), TPDO1_FIELDS)
    if strict and not rpdo.is_mapped(TARGET_TORQUE):
        raise ValueError("RPDO1 does not map target torque 0x6071: not a torque-mode mapping")
    if strict and not tpdo.is_mapped(POSITION_ACTUAL):
        raise ValueError("TPDO1 does not map position actual value 0x6064")
    return FrameCodec(nodes, rpdo, tpdo)
