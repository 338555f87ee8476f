"""DBC description of the bench's cyclic frames (via cantools), for cantools, SavvyCAN and
vendor tools. Signals are generated from the same PDO codecs the bench uses."""

from __future__ import annotations

import cantools
from cantools.database import Database, Message, Signal

from bus import cob_id
from bus.codecs import FrameCodec
from bus.object_dictionary import STRUCT_CHARS, MappedObject

_SIGNAL_NAMES = {0x6040: "Controlword", 0x6041: "Statusword", 0x6064: "PositionActual",
                 0x6071: "TargetTorque", 0x2001: "SampleTimeUs", 0x606C: "VelocityActual",
                 0x6077: "TorqueActual"}
_UNITS = {0x6071: "permille", 0x6077: "permille", 0x6064: "inc", 0x2001: "us", 0x606C: "inc/s"}


def _signals(mapping: tuple[MappedObject, ...], node: int) -> list[Signal]:
    out, start = [], 0
    for m in mapping:
        base = _SIGNAL_NAMES.get(m.index, "".join(w.capitalize() for w in m.name.split()))
        out.append(Signal(name=f"{base}_{node}", start=start, length=m.bits, byte_order="little_endian",
                          is_signed=STRUCT_CHARS[m.data_type].islower(), unit=_UNITS.get(m.index),
                          comment=f"0x{m.index:04X}:{m.subindex} {m.name}"))
        start += m.bits
    return out


def build_database(codec: FrameCodec) -> Database:
    """A cantools database of SYNC, NMT, and per drive RPDO1, TPDO1, heartbeat and EMCY."""
    msgs = [
        Message(frame_id=cob_id.SYNC, name="SYNC", length=1, senders=["Master"],
                signals=[Signal("SyncCounter", 0, 8, comment="SYNC counter, 1 to the 0x1019 overflow value")],
                comment="SYNC with counter (0x1005/0x1019)"),
        Message(frame_id=cob_id.NMT, name="NMT", length=2, senders=["Master"],
                signals=[Signal("NmtCommand", 0, 8), Signal("NmtNode", 8, 8)]),
        Message(frame_id=cob_id.heartbeat(cob_id.MASTER_NODE_ID), name="Heartbeat_Master", length=1,
                senders=["Master"], signals=[Signal("NmtState_Master", 0, 7)]),
    ]
    for n in codec.nodes:
        msgs += [
            Message(frame_id=codec.rpdo_ids[n], name=f"RPDO1_{n}", length=codec.rpdo.length,
                    senders=["Master"], signals=_signals(codec.rpdo.mapping, n),
                    comment=f"drive {n}: synchronous, applied at the next SYNC"),
            Message(frame_id=codec.tpdo_ids[n], name=f"TPDO1_{n}", length=codec.tpdo.length,
                    senders=[f"Drive{n}"], signals=_signals(codec.tpdo.mapping, n),
                    comment=f"drive {n}: sent on every SYNC, position latched at the SYNC"),
            Message(frame_id=cob_id.heartbeat(n), name=f"Heartbeat_{n}", length=1, senders=[f"Drive{n}"],
                    signals=[Signal(f"NmtState_{n}", 0, 7)]),
            Message(frame_id=cob_id.emcy(n), name=f"EMCY_{n}", length=8, senders=[f"Drive{n}"],
                    signals=[Signal(f"ErrorCode_{n}", 0, 16), Signal(f"ErrorRegister_{n}", 16, 8),
                             Signal(f"VendorError_{n}", 24, 40)]),
        ]
    db = cantools.database.can.Database(messages=msgs)
    return db


def dbc_text(codec: FrameCodec) -> str:
    return build_database(codec).as_dbc_string()
