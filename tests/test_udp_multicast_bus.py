"""bus.udp_multicast.UdpMulticastBus: python-can's udp_multicast datagrams both ways, and a node
never hears its own frames (as on SocketCAN), whatever is queued behind them."""

from __future__ import annotations

import socket
import struct
import sys
import time

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bus.frame import Frame
from bus.udp_multicast import UdpMulticastBus


def _frame(can_id: int, data: bytes = b"", fd: bool = False) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_fd=fd)


@pytest.fixture
def group():
    """A group and a port no other test uses (the port is a free one of this host)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("", 0))
    port = s.getsockname()[1]
    s.close()
    return f"239.192.77.{port % 200 + 10}", port


def _open(group, kernel_filter: bool = True):
    g, port = group
    return UdpMulticastBus(g, port, hop_limit=0, kernel_filter=kernel_filter)


def test_python_can_and_ours_hear_each_other(group):
    g, port = group
    ours = _open(group)
    theirs = can.Bus(interface="udp_multicast", channel=g, port=port, hop_limit=0, fd=False)
    try:
        ours.send(_frame(0x181, b"\x01\x02\x03"))
        got = theirs.recv(2.0)
        assert (got.arbitration_id, bytes(got.data)) == (0x181, b"\x01\x02\x03")
        theirs.send(_frame(0x201, b"\x05\x06"))
        got = ours.recv(2.0)
        assert (got.arbitration_id, bytes(got.data)) == (0x201, b"\x05\x06")
        assert abs(got.timestamp - time.time()) < 60  # the kernel's receive time, in seconds since the epoch
    finally:
        ours.shutdown()
        theirs.shutdown()


@pytest.mark.parametrize("kernel_filter", [True, False], ids=["kernel-filter", "after-receive"])
def test_own_frames_are_never_handed_back(group, kernel_filter):
    a, b = _open(group, kernel_filter), _open(group, kernel_filter)
    try:
        assert a.kernel_filter is (kernel_filter and sys.platform.startswith("linux"))
        for k in range(5):
            a.send(_frame(0x80 + k))
        assert [b.recv(2.0).arbitration_id for _ in range(5)] == [0x80 + k for k in range(5)]
        assert a.recv(0.2) is None
        # with the filter the kernel dropped them before they were queued: the bus never saw one
        assert a.own_dropped == (0 if a.kernel_filter else 5)
    finally:
        a.shutdown()
        b.shutdown()


def test_a_frame_queued_behind_own_frames_is_returned_at_once(group):
    a, b = _open(group, kernel_filter=False), _open(group, kernel_filter=False)
    try:
        a.send(_frame(0x80))
        a.send(_frame(0x80))
        b.send(_frame(0x181, b"\x07"))
        deadline = time.monotonic() + 2.0
        while b.own_dropped < 1 and time.monotonic() < deadline:  # b's frame is on a's socket once b saw its own
            b.recv(0.01)
        time.sleep(0.05)
        got = a.recv(0.0)  # no waiting: two own frames come first, the peer's frame behind them
        assert got is not None and got.arbitration_id == 0x181
    finally:
        a.shutdown()
        b.shutdown()


def test_a_datagram_that_is_not_a_frame_is_an_error_and_the_next_frame_comes(group):
    g, port = group
    a, b = _open(group), _open(group)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    try:
        raw.sendto(b"not msgpack at all", (g, port))
        time.sleep(0.05)
        b.send(_frame(0x281, b"\x01"))
        with pytest.raises(can.CanOperationError):
            a.recv(2.0)
        assert a.recv(2.0).arbitration_id == 0x281
    finally:
        raw.close()
        a.shutdown()
        b.shutdown()


def test_fd_frames_refused_and_ignored_without_fd(group):
    g, port = group
    a = _open(group)
    theirs = can.Bus(interface="udp_multicast", channel=g, port=port, hop_limit=0, fd=True)
    try:
        with pytest.raises(can.CanOperationError):
            a.send(_frame(0x181, bytes(12), fd=True))
        theirs.send(_frame(0x182, bytes(12), fd=True))
        theirs.send(_frame(0x183, b"\x01"))
        got = a.recv(2.0)
        while got is None:
            got = a.recv(2.0)
        assert got.arbitration_id == 0x183
    finally:
        a.shutdown()
        theirs.shutdown()


def test_nothing_queued_gives_none(group):
    a = _open(group)
    try:
        assert a.recv(0.0) is None
        assert a.recv(0.05) is None
    finally:
        a.shutdown()


def _listener(group) -> socket.socket:
    """A plain socket on the group: the datagrams as they travel."""
    g, port = group
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    s.bind(("", port))
    membership = socket.inet_aton(g) + struct.pack("@I", socket.INADDR_ANY)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
    s.settimeout(2.0)
    return s


@pytest.mark.parametrize("can_id, data", [(0x000, b""), (0x080, b"\x01"), (0x181, bytes(range(8))),
                                          (0x7FF, b"\xff" * 5)])
def test_send_data_sends_the_datagram_of_send(group, can_id, data):
    """The short way and python-can's (pack_message of a can.Message): the same bytes on the wire."""
    bus, raw = _open(group), _listener(group)
    try:
        bus.send(_frame(can_id, data))
        bus.send_data(can_id, data)
        assert raw.recv(4096) == raw.recv(4096) == pack_message(_frame(can_id, data))
    finally:
        bus.shutdown()
        raw.close()


@pytest.mark.parametrize("can_id, data", [(0x800, b""), (-1, b""), (0x181, bytes(9))])
def test_send_data_refuses_what_is_no_11_bit_classic_frame(group, can_id, data):
    bus = _open(group)
    try:
        with pytest.raises(can.CanOperationError, match="not an 11-bit classic data frame"):
            bus.send_data(can_id, data)
    finally:
        bus.shutdown()


def test_filters_still_apply_on_the_short_receive(group):
    """A filter set (python-can's software filtering) is honoured by ``recv`` whether a frame is
    already queued or comes while it waits."""
    a, b = _open(group), _open(group)
    try:
        b.set_filters([{"can_id": 0x181, "can_mask": 0x7FF}])
        a.send(_frame(0x201))
        a.send(_frame(0x181, b"\x01"))
        got = b.recv(2.0)
        assert got.arbitration_id == 0x181 and b.recv(0.1) is None
        b.set_filters(None)
        a.send(_frame(0x201))
        assert b.recv(2.0).arbitration_id == 0x201
    finally:
        a.shutdown()
        b.shutdown()


_CLASSIC_ID = st.integers(0, 0x7FF)
_DATA = st.binary(max_size=8)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=st.lists(st.tuples(_CLASSIC_ID, _DATA), min_size=1, max_size=12))
def test_send_data_datagrams_are_pack_messages_for_any_id_and_data(group, frames):
    """Built from per-(id, length) bytes, each datagram is still ``pack_message``'s of the frame
    (the same id and length sent again reuses them)."""
    bus, raw = _open(group), _listener(group)
    try:
        for can_id, data in frames + frames[:1]:
            bus.send_data(can_id, data)
            assert raw.recv(4096) == pack_message(_frame(can_id, data))
    finally:
        bus.shutdown()
        raw.close()


_ANY_FRAME = st.one_of(
    st.builds(lambda i, d: can.Message(arbitration_id=i, data=d, is_extended_id=False), _CLASSIC_ID, _DATA),
    st.builds(lambda i, d: can.Message(arbitration_id=i, data=d, is_extended_id=True),
              st.integers(0, 0x1FFFFFFF), _DATA),
    st.builds(lambda i, n: can.Message(arbitration_id=i, is_remote_frame=True, dlc=n, is_extended_id=False),
              _CLASSIC_ID, st.integers(0, 8)),
    st.builds(lambda i: can.Message(arbitration_id=i, is_error_frame=True, is_extended_id=False), _CLASSIC_ID))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(messages=st.lists(_ANY_FRAME, min_size=1, max_size=8))
def test_recv_frame_reads_what_recv_reads(group, messages):
    """Each frame sent twice: ``recv_frame`` and ``recv`` agree on every attribute a bench node
    reads; a plain classic data frame comes as a ``Frame`` (no ``can.Message`` built), the rest as
    the message ``recv`` returns."""
    a, b = _open(group), _open(group)
    fields = ("arbitration_id", "dlc", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd")
    try:
        for msg in messages:
            a.send(msg)
            a.send(msg)
            short, full = b.recv_frame(2.0), b.recv(2.0)
            assert [getattr(short, f) for f in fields] == [getattr(full, f) for f in fields]
            assert bytes(short.data) == bytes(full.data) == bytes(msg.data)
            assert abs(short.timestamp - time.time()) < 60   # the kernel's receive time, as recv's
            plain = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame)
            assert isinstance(short, Frame) is plain
    finally:
        a.shutdown()
        b.shutdown()


def test_recv_frame_refuses_what_recv_refuses_and_the_next_frame_comes(group):
    """A datagram on the group that is not a frame, or a frame python-can's check refuses (an 11-bit
    id beyond 0x7FF), is the same error as ``recv``'s; an FD frame on a classic bus is skipped."""
    a, b = _open(group), _open(group)
    g, port = group
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
    try:
        bad_id = pack_message(_frame(0x181, b"\x01")).replace(b"\xcd\x01\x81", b"\xcd\x08\x00")
        for datagram in (b"\x00not msgpack", msgpack.packb({"arbitration_id": 1, "colour": 2}), bad_id):
            raw.sendto(datagram, (g, port))
            with pytest.raises(can.CanOperationError, match="could not unpack received message"):
                b.recv_frame(2.0)
        raw.sendto(pack_message(_frame(0x181, b"\x02", fd=True)), (g, port))
        a.send(_frame(0x182, b"\x03"))
        got = b.recv_frame(2.0)
        assert (got.arbitration_id, got.data) == (0x182, b"\x03")
    finally:
        a.shutdown()
        b.shutdown()
        raw.close()


def test_send_data_takes_a_bytearray_and_a_numpy_id_as_send_does(group):
    np = pytest.importorskip("numpy")
    bus, raw = _open(group), _listener(group)
    try:
        bus.send_data(np.int64(0x181), bytearray(b"\x01\x02"))
        bus.send_data(0x181, memoryview(b"\x03"))
        assert raw.recv(4096) == pack_message(_frame(0x181, b"\x01\x02"))
        assert raw.recv(4096) == pack_message(_frame(0x181, b"\x03"))
        with pytest.raises(can.CanOperationError, match="not an 11-bit classic data frame: id '0x181'"):
            bus.send_data("0x181", b"")
    finally:
        bus.shutdown()
        raw.close()
