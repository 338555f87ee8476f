"""python-can's ``udp_multicast`` wire, without a node's own frames handed back.

The datagrams are python-can's own (one msgpack map per frame, ``can.interfaces.udp_multicast``
packs and unpacks them), so this bus and python-can's ``UdpMulticastBus`` — in canopen's master,
in a user's script — hear each other on the same group and port.

What differs is what a node hears. python-can sends from the socket that is bound to the group's
port, so every node hears its own frames back and cannot tell them from another's (python-can
#1349). A CAN controller does not do that (SocketCAN's ``recv_own_msgs`` is off by default), and
in a lockstep bench those echoes were 3 of the firmware's 5 received frames a cycle, each one a
receive, an unpack and a ``can.Message`` for nothing. Here a node sends from a socket of its own,
connected to the group, and a socket filter (classic BPF, ``SO_ATTACH_FILTER``) makes the kernel
drop what comes from that socket's address before it is queued: no wake-up, no receive, in the time
the other node computes. Where the filter cannot be attached, the same datagrams are dropped
after their receive, before unpacking.

Receive times are the kernel's (``SO_TIMESTAMPNS``), as in python-can.

A bench cycle takes some ten frames through this bus, so its hot calls are kept short: ``recv``
with no filters set takes a queued datagram without python-can's generic receive loop (filters set:
that loop, as python-can's buses do); ``recv_frame`` is the same receive returning a
:class:`bus.frame.Frame` instead of a ``can.Message`` for a classic 11-bit data frame (the rest,
checked by python-can, as messages); ``send_data`` sends an 11-bit data frame as the datagram
``pack_message`` makes, from bytes built once per identifier and length. In a two-process
exchange of a cycle's five frames these took the bus's CPU above raw datagrams from ~80 to ~40 µs
a cycle (``benchmarks/casecpu_benchmarks.py``, transport floor). The datagrams are the same either
way (``tests/test_udp_multicast_bus.py``).
"""

from __future__ import annotations

import ctypes
import operator
import select
import socket
import struct
import time

import can
import msgpack
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from bus.frame import Frame

_TIMESPEC = struct.Struct("@ll")
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_MAX_DATAGRAM = 4096
_SO_ATTACH_FILTER = getattr(socket, "SO_ATTACH_FILTER", 26)
_SKF_NET_OFF = 0xFFF00000  # -0x100000: offsets from the IP header (a UDP socket's filter starts at the UDP header)
_BPF = struct.Struct("=HBBI")  # struct sock_filter: code, jt, jf, k
_BPF_LD_H_ABS, _BPF_LD_W_ABS, _BPF_JEQ_K, _BPF_RET_K = 0x28, 0x20, 0x15, 0x06


def _drop_from(addr: tuple[str, int]) -> bytes:
    """A classic BPF program for a UDP socket: drop datagrams from ``addr`` (IPv4 address, port),
    accept the rest."""
    ip = struct.unpack("!I", socket.inet_aton(addr[0]))[0]
    return b"".join(_BPF.pack(*ins) for ins in (
        (_BPF_LD_H_ABS, 0, 0, 0),                   # A = the UDP source port
        (_BPF_JEQ_K, 0, 2, addr[1]),                # not ours: accept
        (_BPF_LD_W_ABS, 0, 0, _SKF_NET_OFF + 12),   # A = the IPv4 source address
        (_BPF_JEQ_K, 1, 0, ip),                     # ours: drop
        (_BPF_RET_K, 0, 0, 0xFFFFFFFF),             # accept, whole
        (_BPF_RET_K, 0, 0, 0),                      # drop
    ))


def _attach_filter(sock: socket.socket, program: bytes) -> bool:
    """``SO_ATTACH_FILTER`` (Linux); False where the kernel or platform refuses it."""
    code = ctypes.create_string_buffer(program, len(program))
    fprog = struct.pack("@HP", len(program) // _BPF.size, ctypes.addressof(code))  # struct sock_fprog
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, fprog)  # the kernel copies the program
    except OSError:
        return False
    return True


class UdpMulticastBus(can.BusABC):
    """A CAN bus on IPv4 multicast ``channel``:``port`` with IP TTL ``hop_limit``; ``fd=False``
    refuses to send CAN FD frames and ignores received ones, as python-can's bus does;
    ``kernel_filter=False``: own frames are dropped after their receive only (``own_dropped``)."""

    def __init__(self, channel: str, port: int, hop_limit: int = 0, fd: bool = False, kernel_filter: bool = True,
                 **kwargs) -> None:
        super().__init__(channel, **kwargs)
        self.channel_info = f"udp_multicast {channel}:{port}"
        self._fd = fd
        ttl = struct.pack("@I", hop_limit)
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            rx.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            rx.bind(("", port))
            rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                          socket.inet_aton(channel) + struct.pack("@I", socket.INADDR_ANY))
            rx.setblocking(False)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            tx.connect((channel, port))  # binds the source address we drop on receipt
        except OSError as exc:
            rx.close()
            tx.close()
            raise can.CanInitializationError(f"udp_multicast on {channel}:{port}: {exc}") from exc
        self._rx, self._tx = rx, tx
        self._rx_list = [rx]
        self._own = tx.getsockname()
        self.kernel_filter = kernel_filter and _attach_filter(rx, _drop_from(self._own))
        self._ancillary = socket.CMSG_SPACE(_TIMESPEC.size)
        self.own_dropped = 0  # our own datagrams that passed the kernel's filter (or all, without it)
        self._templates: dict[tuple[int, int], tuple[bytes, bytes]] = {}   # send_data's, by (id, length)

    def _apply_filters(self, filters) -> None:
        """python-can's hook for filters in hardware: here they stay in software (``BusABC.recv``),
        and ``recv`` takes its short way only while none is set."""
        self._filtered = bool(filters)
        raise NotImplementedError

    def _take(self) -> tuple[bytes, float] | None:
        """One datagram from another node with its receive time [s since the epoch], or None
        when none is queued."""
        while True:
            try:
                data, ancillary, _flags, sender = self._rx.recvmsg(_MAX_DATAGRAM, self._ancillary)
            except BlockingIOError:
                return None
            if sender == self._own:
                self.own_dropped += 1
                continue
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(value) >= _TIMESPEC.size:
                    sec, nsec = _TIMESPEC.unpack_from(value)
                    return data, sec + nsec * 1e-9
            return data, time.time()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """python-can's ``recv`` [timeout in s; None: for ever]. With no filters set, its own loop
        (:meth:`_receive`) without python-can's generic one around ``_recv_internal``, which cost a
        cycle of the bench some 50 µs of CPU."""
        if self._filtered:
            return super().recv(timeout)
        return self._receive(timeout, self._message)

    def recv_frame(self, timeout: float | None = None) -> Frame | can.Message | None:
        """``recv`` that returns a classic 11-bit data frame as a :class:`bus.frame.Frame` (the
        attributes of a ``can.Message`` the bench reads, without building one); any other frame,
        and every frame while filters are set, as the ``can.Message`` of ``recv``."""
        if self._filtered:
            return super().recv(timeout)
        return self._receive(timeout, self._frame)

    def _receive(self, timeout: float | None, decode):
        """Take what is queued, else wait on the socket (``select``: microseconds, where ``poll``
        would round a timeout up to the next millisecond); ``decode(datagram, stamp)`` makes the
        frame (None: dropped, look again)."""
        deadline = None
        while True:
            taken = self._take()
            if taken is not None:
                msg = decode(*taken)
                if msg is not None:
                    return msg
                continue  # an FD frame on a classic bus: dropped, look again
            left = None
            if timeout is not None:
                now = time.monotonic()
                if deadline is None:
                    deadline = now + timeout
                left = deadline - now
                if left <= 0:
                    return None
            try:
                ready, _, _ = select.select(self._rx_list, [], [], left)
            except OSError as exc:
                raise can.CanOperationError(f"udp_multicast: wait for a frame failed: {exc}") from exc
            if not ready:
                return None

    def _message(self, data: bytes, stamp: float) -> can.Message | None:
        """The frame in a datagram received at ``stamp``; None for an FD frame on a classic bus."""
        try:
            msg = unpack_message(data, replace={"timestamp": stamp}, check=True)
        except Exception as exc:  # whatever a datagram that is not a frame makes msgpack or Message raise
            raise can.CanOperationError(f"could not unpack received message: {exc}") from exc
        return None if msg.is_fd and not self._fd else msg

    def _frame(self, data: bytes, stamp: float) -> Frame | can.Message | None:
        """:meth:`_message` for what is not a plain classic 11-bit data frame; that one, which
        ``can.Message``'s check would pass as it is, as a :class:`Frame`."""
        try:
            fields = msgpack.unpackb(data, raw=False)
            can_id, payload = fields["arbitration_id"], fields["data"]
            plain = (type(can_id) is int and 0 <= can_id < 0x800 and type(payload) is bytes and len(payload) <= 8
                     and fields["dlc"] == len(payload) and not (
                         fields["is_extended_id"] or fields["is_remote_frame"] or fields["is_error_frame"]
                         or fields.get("is_fd", False)))
        except Exception:  # not a map of a frame's fields: python-can's unpacking says why
            plain = False
        if not plain:
            return self._message(data, stamp)
        return Frame(can_id, payload, stamp, len(payload))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """python-can's hook under ``BusABC.recv`` (used while filters are set): :meth:`_receive`'s
        loop, the filters applied by python-can above it."""
        return self._receive(timeout, self._message), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd and not self._fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        try:
            self._tx.send(pack_message(msg))
        except OSError as exc:
            raise can.CanOperationError(f"udp_multicast: send failed: {exc}") from exc

    def send_data(self, can_id: int, data: bytes) -> None:
        """Send an 11-bit classic data frame: the datagram ``send(can.Message(arbitration_id=can_id,
        data=data, is_extended_id=False))`` sends, without building the message or packing a map."""
        if type(data) is not bytes:
            data = bytes(data)   # a bytearray or memoryview: the datagram is bytes
        template = self._templates.get((can_id, len(data)))
        if template is None:
            template = self._template(can_id, len(data))
        try:
            self._tx.send(template[0] + data + template[1])
        except OSError as exc:
            raise can.CanOperationError(f"udp_multicast: send failed: {exc}") from exc

    def _template(self, can_id: int, length: int) -> tuple[bytes, bytes]:
        """The bytes of ``pack_message``'s datagram for a data frame of ``can_id`` and ``length``
        bytes before and after its data (msgpack's ``bin`` holds them as they are, whatever they are)."""
        try:
            number = operator.index(can_id)   # an int, or a numpy integer
        except TypeError:
            raise can.CanOperationError(f"not an 11-bit classic data frame: id {can_id!r}") from None
        if not 0 <= number < 0x800 or length > 8:
            raise can.CanOperationError(f"not an 11-bit classic data frame: id 0x{number:X}, {length} bytes")
        marker = bytes(length)
        packed = pack_message(can.Message(arbitration_id=number, data=marker, is_extended_id=False, timestamp=0.0))
        bin_head = b"\xa4data\xc4" + bytes([length])   # the key "data", then bin 8 of ``length`` bytes
        at = packed.rindex(bin_head) + len(bin_head)
        template = self._templates[(can_id, length)] = (packed[:at], packed[at + length:])
        return template

    def fileno(self) -> int:
        return self._rx.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._rx.close()
        self._tx.close()
