"""The plant's timers (heartbeats, watchdogs, delayed frames) run while frames keep coming.

A plant behind its master — in lockstep on a loaded host the next cycle's frames are already
queued each time it looks — or a babbling node keeps the plant's receive loop from ever finding the
bus quiet. Its drives must still send their heartbeats on time, or the master faults a drive that
is alive ("heartbeat lost", seen at load 8 in lockstep runs). The plant runs on python-can's
in-process ``virtual`` bus with a clock that advances a fixed step at every reading, so the plant's
time across one receive loop is known without a wall clock.
"""

import time

import can

from bus import cob_id
from bus.cia301 import HB_OPERATIONAL
from bus.codecs import encode_heartbeat
from plant_emulator.process import PlantProcess
from tools.bench.plant import plant_setup
from tools.scenario import scenario_from_dict

STEP_NS = 50_000          # the plant's clock advances 50 µs at every reading
FRAMES = 6000             # queued before the plant looks: one receive loop handles them all
HEARTBEAT_MS = 100        # the drives' producer heartbeat time (0x1017 default of the EDS)


def test_heartbeats_go_out_while_the_receive_loop_never_finds_the_bus_quiet():
    channel = f"timers-{time.monotonic_ns()}"
    plant_bus = can.Bus(interface="virtual", channel=channel)
    master = can.Bus(interface="virtual", channel=channel)
    ticks = iter(range(0, 10**15, STEP_NS))
    plant = PlantProcess(plant_setup(scenario_from_dict({})), plant_bus, clock=lambda: next(ticks))
    try:
        plant.boot()
        while master.recv(0.0) is not None:    # the boot-up messages
            pass
        hb = can.Message(arbitration_id=cob_id.heartbeat(cob_id.MASTER_NODE_ID),
                         data=encode_heartbeat(HB_OPERATIONAL), is_extended_id=False)
        for _ in range(FRAMES):
            master.send(hb)
        t0 = plant.clock()
        plant.step(0.0)                        # one call: the loop takes every queued frame
        span_ns = plant.clock() - t0
        beats: dict[int, int] = {}
        while (msg := master.recv(0.0)) is not None:
            node = msg.arbitration_id - 0x700
            if node in plant.drives:
                beats[node] = beats.get(node, 0) + 1
    finally:
        plant_bus.shutdown()
        master.shutdown()
    # the loop read the clock at least once a frame, so it spanned FRAMES × STEP_NS of plant time at
    # least (300 ms): one heartbeat at once, then one each 100 ms — not one at the end of the loop
    assert span_ns >= FRAMES * STEP_NS
    expected = span_ns // (HEARTBEAT_MS * 1_000_000)
    assert set(beats) == set(plant.drives)
    assert all(n >= expected for n in beats.values()), (beats, span_ns)
