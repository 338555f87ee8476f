"""Opening the CAN bus from configuration: socketcan, host-local UDP multicast, or virtual.

Order of ``auto``: socketcan on the named channel (vcan0/can0) if the kernel has CAN and the
interface exists; else python-can's ``udp_multicast`` wire on an IPv4 group with hop limit (TTL) 0
(``bus/udp_multicast.py``: the same datagrams, without a node's own frames handed back);
else (in-process only) ``virtual``. The choice is returned with a one-line description so the
caller can print it.

TTL-0 multicast is looped back to the sending host and never leaves it. Any other hop limit is
refused unless ``private_netns`` is set by a caller that runs inside a network namespace it
created itself.
"""

from __future__ import annotations

import errno
import hashlib
import socket
from collections.abc import Callable
from dataclasses import dataclass

import can

from bus.frame import Frame
from bus.udp_multicast import UdpMulticastBus
from wmr_hil_errors import WmrHilError

KINDS = ("auto", "socketcan", "udp_multicast", "virtual")
DEFAULT_GROUP = "239.74.163.2"
DEFAULT_PORT = 43113


class TransportError(WmrHilError, RuntimeError):
    """The requested transport cannot be opened; the message says what to do."""


@dataclass(frozen=True)
class TransportConfig:
    """Which bus to open. ``channel``: interface name (socketcan), IPv4 group (udp_multicast) or
    virtual channel name; ``port`` for udp_multicast."""

    kind: str = "auto"
    channel: str | None = None
    port: int = DEFAULT_PORT
    hop_limit: int = 0
    private_netns: bool = False
    socketcan_channel: str = "vcan0"


def channel_for_run(run_id: str) -> tuple[str, int]:
    """A multicast group in 239.192.0.0/14 (organisation-local scope) and a port, derived from a
    run id so that concurrent benches and tests on one host never hear each other."""
    h = hashlib.sha256(run_id.encode()).digest()
    group = f"239.{192 + (h[0] & 3)}.{h[1]}.{h[2] or 1}"
    port = 20000 + int.from_bytes(h[3:5], "big") % 40000
    return group, port


def kernel_has_can() -> bool:
    """Whether the kernel offers AF_CAN raw sockets (False: EAFNOSUPPORT, e.g. no can module)."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT, errno.EPERM, errno.EACCES):
            return False
        raise
    s.close()
    return True


def interface_exists(name: str) -> bool:
    try:
        socket.if_nametoindex(name)
    except OSError:
        return False
    return True


def socketcan_problem(channel: str) -> str | None:
    """Why socketcan on ``channel`` cannot be used (one line with the fix), or None if it can."""
    if not kernel_has_can():
        return (f"socketcan: this kernel has no CAN support (socket(AF_CAN) fails); load it with "
                f"'modprobe can-raw vcan' and run 'wmr-hil vcan up {channel}', or use --transport "
                f"udp_multicast")
    if not interface_exists(channel):
        return f"socketcan: no interface {channel}; create it with 'wmr-hil vcan up {channel}'"
    return None


def check_hop_limit(hop_limit: int, private_netns: bool) -> None:
    if hop_limit != 0 and not private_netns:
        raise TransportError(f"udp_multicast hop limit {hop_limit} refused: only 0 (host-local) is "
                             "allowed outside a private network namespace")


def open_socketcan(channel: str, **kwargs) -> can.BusABC:
    problem = socketcan_problem(channel)
    if problem:
        raise TransportError(problem)
    return can.Bus(interface="socketcan", channel=channel, **kwargs)


def open_udp_multicast(group: str, port: int, hop_limit: int = 0, private_netns: bool = False,
                       **kwargs) -> can.BusABC:
    check_hop_limit(hop_limit, private_netns)
    try:
        return UdpMulticastBus(group, port, hop_limit=hop_limit, fd=False, **kwargs)
    except (can.CanError, OSError, RuntimeError) as exc:
        raise TransportError(f"udp_multicast on {group}:{port}: {exc}") from None


def open_bus(cfg: TransportConfig, in_process: bool = False, **kwargs) -> tuple[can.BusABC, str]:
    """Open the bus ``cfg`` names; returns (bus, one-line description of what was opened).

    ``auto`` tries socketcan, then udp_multicast, then (only when ``in_process``) virtual.
    """
    if cfg.kind not in KINDS:
        raise TransportError(f"transport must be one of {', '.join(KINDS)}, not {cfg.kind!r}")
    if cfg.kind == "socketcan":
        channel = cfg.channel or cfg.socketcan_channel
        return open_socketcan(channel, **kwargs), f"socketcan on {channel}"
    if cfg.kind == "udp_multicast":
        group = cfg.channel or DEFAULT_GROUP
        bus = open_udp_multicast(group, cfg.port, cfg.hop_limit, cfg.private_netns, **kwargs)
        return bus, f"udp_multicast on {group}:{cfg.port} (hop limit {cfg.hop_limit})"
    if cfg.kind == "virtual":
        channel = cfg.channel or "wmr-hil"
        return can.Bus(interface="virtual", channel=channel, **kwargs), f"virtual channel {channel!r}"
    # auto
    reasons = []
    sc = cfg.socketcan_channel
    problem = socketcan_problem(sc)
    if problem is None:
        return open_socketcan(sc, **kwargs), f"socketcan on {sc} (auto)"
    reasons.append(problem)
    group = cfg.channel or DEFAULT_GROUP
    try:
        bus = open_udp_multicast(group, cfg.port, cfg.hop_limit, cfg.private_netns, **kwargs)
        return bus, f"udp_multicast on {group}:{cfg.port} (hop limit {cfg.hop_limit}; auto: {problem})"
    except TransportError as exc:
        reasons.append(str(exc))
    if in_process:
        bus = can.Bus(interface="virtual", channel="wmr-hil", **kwargs)
        return bus, "virtual (auto: " + "; ".join(reasons) + ")"
    raise TransportError("no transport available: " + "; ".join(reasons))


def data_sender(bus: can.BusABC) -> Callable[[int, bytes], None]:
    """``send(can_id, data)`` for 11-bit classic data frames on ``bus``: the bus's own short way
    where it has one (``UdpMulticastBus.send_data``), else ``bus.send`` of a ``can.Message``."""
    short = getattr(bus, "send_data", None)
    if short is not None:
        return short

    def send(can_id: int, data: bytes) -> None:
        bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    return send


def frame_receiver(bus: can.BusABC) -> Callable[[float | None], Frame | can.Message | None]:
    """``recv(timeout)`` of received frames on ``bus`` [timeout in s]: the bus's short way where it
    has one (``UdpMulticastBus.recv_frame``: a :class:`bus.frame.Frame`), else ``bus.recv`` (a
    ``can.Message``; both have the attributes a bench node reads)."""
    return getattr(bus, "recv_frame", None) or bus.recv
