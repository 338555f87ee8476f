"""A received CAN frame without a ``can.Message``: the fields the bench's nodes read, by the same names.

A ``can.Message`` costs a received frame some 1.5 µs to build and check; a bench cycle receives
five. A bus's short receive (``UdpMulticastBus.recv_frame``) returns a :class:`Frame` instead, and
everything that reads received frames (the firmware, the plant, its wire) reads only these
attributes, so a ``can.Message`` from any other bus (socketcan, virtual, a frame an injection
rewrote) is read the same way: :func:`bus.transport.frame_receiver` picks the short way or
``bus.recv``.
"""

from __future__ import annotations

from typing import NamedTuple


class Frame(NamedTuple):
    """One received frame; ``timestamp``: receive time [s since the epoch, CLOCK_REALTIME], as
    python-can's; ``dlc``: the data length code (= ``len(data)`` for a classic data frame)."""

    arbitration_id: int
    data: bytes
    timestamp: float
    dlc: int
    is_extended_id: bool = False
    is_remote_frame: bool = False
    is_error_frame: bool = False
    is_fd: bool = False
