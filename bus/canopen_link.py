"""The canopen package on a bus that the bench's own receive loop reads.

The cyclic frames (SYNC, PDOs) never go through canopen: a process reads the bus itself, decodes
them with ``bus.codecs``, and hands every other frame (SDO, NMT, heartbeat) to canopen with
``deliver``. So the drive side serves its object dictionary with canopen's SDO server, and the
master side uses canopen's SDO client, without a Notifier thread on the cyclic path. A master
that blocks on SDO transfers at bring-up starts a Notifier just for that phase (``sdo_phase``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import canopen

from bus.object_dictionary import EDS_PATH, load_od

SDO_PHASE_RECV_TIMEOUT_S = 0.005  # the SDO phase Notifier's receive timeout [s]


class _NotStarted:
    """What ``LoopNetwork.send_periodic`` returns: the task interface canopen calls (``update``,
    ``stop``), with nothing sent."""

    def update(self, data) -> None:
        pass

    def stop(self) -> None:
        pass


class LoopNetwork(canopen.Network):
    """A canopen Network whose process sends every periodic frame from its own loop (heartbeats on
    the loop's clock, deterministic in lockstep): canopen's own periodic tasks — the ``NmtSlave``
    of a ``LocalNode`` starts a heartbeat thread when 0x1017 is written — are not started.
    Overriding canopen's public ``send_periodic`` keeps its classes as they are."""

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> _NotStarted:
        return _NotStarted()


def network_on(bus: can.BusABC) -> canopen.Network:
    """A canopen Network that sends on ``bus``, receives only what ``deliver`` gives it, and starts
    no periodic task of its own (``LoopNetwork``)."""
    return LoopNetwork(bus)


def deliver(network: canopen.Network, msg: can.Message) -> None:
    """Hand one received frame to canopen's subscribers (SDO server/client, NMT, heartbeat)."""
    network.notify(msg.arbitration_id, msg.data, msg.timestamp)


def local_drive(network: canopen.Network, node_id: int, eds: str | Path = EDS_PATH) -> canopen.LocalNode:
    """A drive's object dictionary served by canopen's SDO server on ``network``, which must be a
    ``LoopNetwork`` (``network_on``): on another, canopen would send the drive's heartbeat a second
    time from a thread of its own."""
    if not isinstance(network, LoopNetwork):
        raise TypeError(f"a local drive needs a LoopNetwork (network_on), not {type(network).__name__}")
    node = canopen.LocalNode(node_id, load_od(node_id, eds))
    network.add_node(node)
    return node


def remote_drive(network: canopen.Network, node_id: int, eds: str | Path = EDS_PATH) -> canopen.RemoteNode:
    """A drive seen from the master: canopen's SDO client for its object dictionary."""
    node = canopen.RemoteNode(node_id, load_od(node_id, eds))
    network.add_node(node)
    return node


class _Tap(can.Listener):
    """Sees every frame of the SDO phase; keeps the Notifier alive on unreadable ones (a
    datagram on the group that is not a python-can frame raises in ``recv``)."""

    def __init__(self, on_frame: Callable[[can.Message], None] | None) -> None:
        self.on_frame = on_frame
        self.errors = 0

    def on_message_received(self, msg: can.Message) -> None:
        if self.on_frame is not None:
            self.on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self.errors += 1


@contextlib.contextmanager
def sdo_phase(network: canopen.Network, bus: can.BusABC,
              on_frame: Callable[[can.Message], None] | None = None) -> Iterator[_Tap]:
    """Run a Notifier that feeds ``network`` (and ``on_frame``) while blocking SDO transfers are
    made; yields the tap, whose ``errors`` counts the frames that could not be read."""
    tap = _Tap(on_frame)
    # the Notifier's thread sees its stop only when a receive returns: a short receive timeout
    # ends the phase within ~5 ms of its last transfer instead of ~50 ms
    notifier = can.Notifier(bus, [*network.listeners, tap], SDO_PHASE_RECV_TIMEOUT_S)
    try:
        yield tap
    finally:
        notifier.stop(1.0)
