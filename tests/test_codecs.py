"""Cyclic codecs: byte-identical to the canopen package, limits, malformed frames."""

import struct
import uuid

import can
import canopen
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bus import cob_id
from bus.cia301 import NMT_START
from bus.codecs import (
    Emergency,
    FrameCodec,
    Heartbeat,
    NmtCommand,
    PdoCodec,
    RxPdo1,
    SdoFrame,
    Sync,
    TxPdo1,
    Undecodable,
    codecs_from_od,
    encode_emcy,
    encode_heartbeat,
    encode_nmt,
    encode_sync,
)
from bus.object_dictionary import EDS_PATH, RPDO1_MAP, TPDO1_MAP, load_od, mapped_objects

CODEC = codecs_from_od(load_od(1), (1, 2))
u16 = st.integers(0, 0xFFFF)
i16 = st.integers(-(2 ** 15), 2 ** 15 - 1)
i32 = st.integers(-(2 ** 31), 2 ** 31 - 1)


@pytest.fixture(scope="module")
def canopen_node():
    node = canopen.LocalNode(1, load_od(1))
    canopen.Network().add_node(node)
    node.rpdo.read(from_od=True)
    node.tpdo.read(from_od=True)
    return node


def test_mapping_is_read_from_the_eds():
    od = load_od(1)
    assert [(m.index, m.bits) for m in mapped_objects(od, RPDO1_MAP)] == [(0x6040, 16), (0x6071, 16)]
    assert [(m.index, m.bits) for m in mapped_objects(od, TPDO1_MAP)] == [(0x6041, 16), (0x6064, 32),
                                                                          (0x2001, 16)]
    assert (CODEC.rpdo.length, CODEC.tpdo.length) == (4, 8)
    assert CODEC.rpdo_ids == {1: 0x201, 2: 0x202} and CODEC.tpdo_ids == {1: 0x181, 2: 0x182}


@given(u16, i16)
def test_rpdo_equals_canopen(canopen_node, cw, torque):
    pdo = canopen_node.rpdo[1]
    pdo["Controlword"].raw = cw
    pdo["Target torque"].raw = torque
    assert CODEC.encode_rpdo(cw, torque) == bytes(pdo.data)


@given(u16, i32, u16)
def test_tpdo_equals_canopen(canopen_node, sw, pos, stamp):
    pdo = canopen_node.tpdo[1]
    pdo["Statusword"].raw = sw
    pdo["Position actual value"].raw = pos
    pdo["Sample time stamp"].raw = stamp
    data = CODEC.encode_tpdo(sw, pos, stamp)
    assert data == bytes(pdo.data)
    assert CODEC.decode(0x181, data) == TxPdo1(1, sw, pos, stamp)


def test_torque_saturates_at_int16():
    assert CODEC.decode(0x201, CODEC.encode_rpdo(0x0F, 40000)) == RxPdo1(1, 0x0F, 32767)
    assert CODEC.decode(0x201, CODEC.encode_rpdo(0x0F, -40000)) == RxPdo1(1, 0x0F, -32768)
    assert CODEC.rpdo.saturates(0x6071, 32768) and not CODEC.rpdo.saturates(0x6071, 32767)


def test_position_and_time_stamp_wrap():
    data = CODEC.encode_tpdo(0x27, 2 ** 31, 65536 + 7)
    assert CODEC.decode(0x182, data) == TxPdo1(2, 0x27, -(2 ** 31), 7)
    assert CODEC.decode(0x182, CODEC.encode_tpdo(0x27, -(2 ** 31) - 1, -1)).position == 2 ** 31 - 1


@given(st.integers(0, 0x7FF), st.binary(max_size=8))
def test_decode_never_raises(can_id, data):
    """Any frame decodes (never raises) to the type the CiA 301 predefined connection set gives
    its COB-ID, when its length is that frame's (SYNC 0–1, NMT 2, heartbeat 1, EMCY/SDO 8 bytes,
    RPDO1 4 and TPDO1 8 by the EDS mapping), else to a Undecodable."""
    nodes = (1, 2)
    by_id = {0x000: (NmtCommand, {2}), 0x080: (Sync, {0, 1}), 0x77F: (Heartbeat, {1})}
    for n in nodes:
        by_id |= {0x080 + n: (Emergency, {8}), 0x180 + n: (TxPdo1, {8}), 0x200 + n: (RxPdo1, {4}),
                  0x580 + n: (SdoFrame, {8}), 0x600 + n: (SdoFrame, {8}), 0x700 + n: (Heartbeat, {1})}
    out = CODEC.decode(can_id, data)
    kind, lengths = by_id.get(can_id, (None, set()))
    assert type(out) is (kind if len(data) in lengths else Undecodable)


@pytest.mark.parametrize("can_id, data, reason", [
    (0x201, b"\x0f\x00\x10", "RPDO1 with 3 bytes, expected 4"),
    (0x181, b"\x00" * 7, "TPDO1 with 7 bytes, expected 8"),
    (0x080, b"\x01\x02", "SYNC with 2 bytes"),
    (0x000, b"\x01", "NMT with 1 bytes"),
    (0x701, b"", "heartbeat with 0 bytes"),
    (0x081, b"\x00" * 4, "EMCY with 4 bytes"),
    (0x123, b"", "unknown id"),
    (0x203, b"\x00" * 4, "unknown id"),  # node 3 is not on this bench
])
def test_malformed_frames_are_typed_errors(can_id, data, reason):
    assert CODEC.decode(can_id, data) == Undecodable(can_id, reason)


def test_other_mapping_order_gives_other_codec(tmp_path):
    # a drive whose TPDO1 maps the position first and no time stamp: the codec follows its EDS
    import configparser

    cfg = configparser.ConfigParser()
    cfg.optionxform = str
    cfg.read(EDS_PATH)
    cfg["1A00sub0"]["DefaultValue"] = "2"
    cfg["1A00sub1"]["DefaultValue"] = "0x60640020"
    cfg["1A00sub2"]["DefaultValue"] = "0x60410010"
    eds = tmp_path / "other.eds"
    with open(eds, "w") as fh:
        cfg.write(fh)
    codec = codecs_from_od(load_od(5, eds), (5,))
    assert codec.tpdo.struct.format == "<iH"
    assert codec.encode_tpdo(0x27, -3, 999) == struct.pack("<iH", -3, 0x27)
    assert codec.decode(0x185, struct.pack("<iH", -3, 0x27)) == TxPdo1(5, 0x27, -3, None)


@pytest.fixture()
def canopen_net():
    channel = f"codec-{uuid.uuid4()}"
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    listener = can.Bus(interface="virtual", channel=channel)
    yield net, listener
    listener.shutdown()
    net.disconnect()


def _next(listener):
    msg = listener.recv(1.0)
    assert msg is not None
    return msg.arbitration_id, bytes(msg.data)


def test_sync_nmt_emcy_heartbeat_equal_canopen(canopen_net):
    net, listener = canopen_net
    net.sync.transmit(17)
    assert _next(listener) == (cob_id.SYNC, encode_sync(17))
    net.sync.transmit()
    assert _next(listener) == (cob_id.SYNC, encode_sync(None))
    remote = canopen.RemoteNode(2, load_od(2))
    net.add_node(remote)
    remote.nmt.send_command(NMT_START)
    assert _next(listener) == (cob_id.NMT, encode_nmt(NMT_START, 2))
    local = canopen.LocalNode(1, load_od(1))
    net.add_node(local)
    local.emcy.send(0x8250, 0x11, b"\x01\x02")
    can_id, data = _next(listener)
    assert (can_id, data) == (cob_id.emcy(1), encode_emcy(0x8250, 0x11, b"\x01\x02"))
    assert CODEC.decode(can_id, data) == Emergency(1, 0x8250, 0x11, b"\x01\x02\x00\x00\x00")
    local.nmt.send_command(0x82)  # reset communication → boot-up message
    assert _next(listener) == (cob_id.heartbeat(1), encode_heartbeat(0))


def test_plain_codec_without_od():
    from canopen.objectdictionary import INTEGER16, UNSIGNED16

    from bus.object_dictionary import MappedObject

    mapping = (MappedObject(0x6040, 0, 16, UNSIGNED16, "cw"), MappedObject(0x6071, 0, 16, INTEGER16, "t"))
    codec = PdoCodec(mapping, (0x6071, 0x6040))
    assert codec.encode(-2, 6) == struct.pack("<Hh", 6, -2)
    assert codec.decode(struct.pack("<Hh", 6, -2)) == (-2, 6)
    # a FrameCodec takes the RPDO values in the order (controlword, target torque)
    rpdo = PdoCodec(mapping, (0x6040, 0x6071))
    assert FrameCodec((1,), rpdo, rpdo).decode(0x201, struct.pack("<Hh", 6, -2)) == RxPdo1(1, 6, -2)
