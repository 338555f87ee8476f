"""``wmr-hil plant``: run the plant emulator as its own OS process."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from dataclasses import replace

from bus.transport import TransportConfig, channel_for_run, open_bus
from plant_emulator.disturbances import build_disturbance
from plant_emulator.process import PlantParts, PlantProcess
from runlog.writer import NullLog, RunLog
from tools.scenario import Scenario


def plant_parts(sc: Scenario) -> PlantParts:
    """The plant's configuration objects from a scenario."""
    return PlantParts(sc.plant, sc.injection, sc.robot, sc.initial, sc.motor,
                      build_disturbance(sc.disturbance, sc.simulation.duration + 60.0),
                      sc.simulation.integrator_step)


def transport_from_args(args: argparse.Namespace) -> TransportConfig:
    channel, port = args.channel, args.port
    if args.run_id and channel is None:
        channel, port = channel_for_run(args.run_id)
    return TransportConfig(kind=args.transport, channel=channel, port=port or 43113,
                           socketcan_channel=args.can_interface)


def add_transport_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--transport", default="auto", choices=("auto", "socketcan", "udp_multicast"))
    p.add_argument("--channel", help="socketcan interface or multicast group")
    p.add_argument("--port", type=int, help="udp_multicast port")
    p.add_argument("--run-id", help="derive a private multicast group and port from this id")
    p.add_argument("--can-interface", default="vcan0", help="socketcan interface tried by auto")


class StopFlag:
    """Set by SIGTERM/SIGINT; the process loop checks it at least every few milliseconds."""

    def __init__(self) -> None:
        self.stop = False
        self.signal: str | None = None

    def __call__(self) -> bool:
        return self.stop

    def install(self) -> None:
        def handler(signum, _frame):
            self.stop = True
            self.signal = signal.Signals(signum).name

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)


def run_plant(sc: Scenario, args: argparse.Namespace) -> int:
    if args.mode:
        sc = replace(sc, plant=replace(sc.plant, mode=args.mode))
    granted = {}
    if sc.plant.mode == "realtime":
        # the emulated drives stand for drive firmware, which is real-time: same requests as the firmware
        # (by default one priority step below it, another CPU), reported, never fatal
        from firmware_sim.realtime import request_realtime

        p = sc.plant
        prio = max(0, sc.firmware.rt_priority - 1) if p.rt_priority < 0 else p.rt_priority
        granted = request_realtime(prio, p.cpu, p.lock_memory, role="plant")
    bus, desc = open_bus(transport_from_args(args))
    runlog = RunLog(args.out, "plant") if args.out else NullLog()
    proc = PlantProcess(plant_parts(sc), bus, runlog)
    proc.granted = granted
    if granted:
        runlog.metadata("plant_realtime", granted)
    runlog.metadata("plant", {"scenario": sc.name, "mode": sc.plant.mode, "transport": desc})
    stop = StopFlag()
    stop.install()
    print(f"plant: {desc}, mode {sc.plant.mode}, drives {sc.plant.nodes}", flush=True)
    print("ready", flush=True)
    try:
        proc.run(stop, args.max_wall)
    finally:
        runlog.close()
        bus.shutdown()
    print("summary " + json.dumps(proc.summary()), flush=True)
    reason = f"stopped by {stop.signal}" if stop.signal else "wall-time limit reached"
    print(f"plant: {reason}", file=sys.stderr)
    return 0
