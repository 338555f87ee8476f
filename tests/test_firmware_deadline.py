"""At its TPDO deadline the firmware takes what its socket already holds, as a controller reads its
receive FIFO at the deadline: a TPDO that came while the cycle's loop was busy (a log chunk being
compressed, the CPU lost) is in time, only not yet read — it is this cycle's sample, not a timeout.

The firmware runs in process on a python-can virtual bus with a clock the test sets: the SYNC goes
out at 0, and the first look at the clock after it is past the deadline already (no sleep, no
wall-clock timing)."""

import itertools

import can
import pytest

from bus import cob_id
from firmware_sim.firmware import Firmware
from tools.bench.firmware import firmware_setup
from tools.scenario import scenario_from_dict

NODES = (1, 2)
_channels = itertools.count()


class LateLook:
    """A clock [ns]: 0 for the SYNC's send time, then ``after_ns`` (past any deadline) for ever."""

    def __init__(self, after_ns: int) -> None:
        self.calls, self.after_ns = 0, after_ns

    def __call__(self) -> int:
        self.calls += 1
        return 0 if self.calls == 1 else self.after_ns


@pytest.fixture
def firmware():
    sc = scenario_from_dict({"firmware": {"mode": "lockstep"}})
    channel = f"deadline-{next(_channels)}"
    bus, drives = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    fw = Firmware(firmware_setup(sc), bus, clock=LateLook(10 * 10**9))
    yield fw, drives
    bus.shutdown()
    drives.shutdown()


def _tpdo(fw: Firmware, node: int) -> can.Message:
    return can.Message(arbitration_id=cob_id.tpdo1(node), data=fw.codec.encode_tpdo(0x0237, 1000 * node, 0),
                       is_extended_id=False)


@pytest.mark.parametrize("queued", [(), (1,), (1, 2)], ids=["none", "drive 1", "both"])
def test_the_tpdos_queued_at_the_deadline_are_the_cycles_samples(firmware, queued):
    fw, drives = firmware
    for n in queued:
        drives.send(_tpdo(fw, n))
    _sync_ns, samples = fw._read(0)
    assert sorted(samples) == sorted(queued)
    assert {n: s.position for n, s in samples.items()} == {n: 1000 * n for n in queued}
    assert fw.counters["tpdo_wait_timeouts"] == (0 if len(queued) == len(NODES) else 1)
