"""The lockstep answer notice: the plant tells the firmware that its answer to a SYNC is complete.

In lockstep there is no deadline: after a SYNC the firmware waits for every drive's TPDO. A TPDO
the plant drops on purpose (``injection.drop_tx``, a stopped drive) never comes, and without word
from the plant the firmware cannot tell it from one a loaded host delays: it waited
``lockstep_tpdo_timeout_s`` (0.1 s) of wall time for it, ``lockstep_answer_timeout_s`` (0.5 s)
when every drive's was dropped. A lockstep case with 5 % of its TPDOs dropped took 30 times as
long as one without, all of it idle.

So, as ArduPilot's SITL keeps the physics' step hand-shake apart from the simulated sensors, the
plant sends one datagram beside the CAN bus once the frames it transmits for SYNC n have all left
its wire (nothing of them still delayed or held back): the SYNC counter and the COB-IDs of the
TPDOs it transmitted for it. It does so only for an answer that lacks a drive's TPDO or that an
injection touched: an answer of every TPDO, untouched, is its own word (and costs no datagram).
The firmware stops waiting for a drive whose TPDO is not listed and still waits, as before, for
each one that is. What the firmware's control law receives is the same as with the timeouts (a
drop is a missing sample either way); only the idle wait goes.

This is the bench's, never CANopen's: the CAN trace holds no extra frame, real drives never send
it, a real-time run never uses it, and a firmware started without ``--lockstep-notices`` waits on
its timeouts as before. The datagram (``struct``, big-endian): magic ``b"WMRA"``, SYNC counter
``B`` (0 for a SYNC without one), count ``B``, then that many COB-IDs ``H``. It travels on its own
IPv4 multicast group and port (``channel_for_run(run id + "/answers")``), hop limit 0: it never
leaves the host.
"""

from __future__ import annotations

import select
import socket
import struct

from wmr_hil_errors import WmrHilError

MAGIC = b"WMRA"
_HEAD = struct.Struct("!4sBB")
_ID = struct.Struct("!H")
MAX_IDS = 255


class NoticeError(WmrHilError, ValueError):
    """A notice address that is malformed or not host-local, or a socket that cannot be opened."""


def notice_address(spec: str) -> tuple[str, int]:
    """``GROUP:PORT`` (an IPv4 multicast group) → (group, port)."""
    group, _, port = spec.rpartition(":")
    try:
        ok = socket.inet_aton(group) and 224 <= int(group.split(".")[0]) <= 239 and 0 < int(port) < 65536
    except (OSError, ValueError):
        ok = False
    if not ok:
        raise NoticeError(f"--lockstep-notices {spec!r}: expected an IPv4 multicast GROUP:PORT, e.g. 239.192.1.2:40000")
    return group, int(port)


def encode(counter: int | None, cob_ids: list[int]) -> bytes:
    """One notice: SYNC ``counter`` (None: a SYNC without one) answered by the TPDOs ``cob_ids``."""
    ids = sorted(set(cob_ids))[:MAX_IDS]
    return _HEAD.pack(MAGIC, counter or 0, len(ids)) + b"".join(_ID.pack(i) for i in ids)


def decode(datagram: bytes) -> tuple[int, frozenset[int]] | None:
    """(SYNC counter, COB-IDs) of a notice, or None for anything that is not one."""
    if len(datagram) < _HEAD.size:
        return None
    magic, counter, n = _HEAD.unpack_from(datagram)
    if magic != MAGIC or len(datagram) != _HEAD.size + n * _ID.size:
        return None
    return counter, frozenset(_ID.unpack_from(datagram, _HEAD.size + i * _ID.size)[0] for i in range(n))


class NoticeSender:
    """The plant's end: one datagram per answered SYNC to ``group``:``port``, hop limit 0."""

    def __init__(self, group: str, port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            self._sock.setblocking(False)
            self._sock.connect((group, port))
        except OSError as exc:
            self._sock.close()
            raise NoticeError(f"lockstep notices to {group}:{port}: {exc}") from exc
        self.sent = self.failed = 0

    def send(self, counter: int | None, cob_ids: list[int]) -> None:
        """Never blocks; a refused send is counted (the firmware then falls back on its timeout)."""
        try:
            self._sock.send(encode(counter, cob_ids))
            self.sent += 1
        except OSError:
            self.failed += 1

    def close(self) -> None:
        self._sock.close()


class NoticeReceiver:
    """The firmware's end: the notices on ``group``:``port``; ``wait`` selects on it and a bus."""

    def __init__(self, group: str, port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            self._sock.bind(("", port))
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                  socket.inet_aton(group) + struct.pack("@I", socket.INADDR_ANY))
            self._sock.setblocking(False)
        except OSError as exc:
            self._sock.close()
            raise NoticeError(f"lockstep notices on {group}:{port}: {exc}") from exc
        self.received = self.malformed = 0

    def fileno(self) -> int:
        return self._sock.fileno()

    def wait(self, bus_fd: int, timeout_s: float) -> tuple[bool, bool]:
        """Block until a frame on ``bus_fd`` or a notice is readable, at most ``timeout_s`` [s];
        (a frame is, a notice is)."""
        try:
            ready, _, _ = select.select([bus_fd, self._sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return True, False  # let the bus's own receive report the problem
        return bus_fd in ready, self._sock in ready

    def take(self) -> list[tuple[int, frozenset[int]]]:
        """Every notice queued now; what is not a notice is counted (``malformed``) and dropped."""
        got = []
        while True:
            try:
                data = self._sock.recv(2048)
            except OSError:  # BlockingIOError: nothing more queued
                return got
            notice = decode(data)
            if notice is None:
                self.malformed += 1
            else:
                self.received += 1
                got.append(notice)

    def close(self) -> None:
        self._sock.close()
