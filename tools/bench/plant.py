"""``wmr-hil plant``: run the plant emulator as its own OS process.

It ends (closing its MCAP part) on SIGTERM, SIGINT or SIGHUP; when its parent dies (at once on
Linux, else within 0.5 s: ``tools.bench.lifetime``); after ``--max-wall`` s; and after
``--no-master-timeout`` s (default ``NO_MASTER_TIMEOUT_S`` = 10 s, 0 = never) without a frame
of a master on the bus (SYNC, NMT, SDO request, RPDO or heartbeat), counted from its start and
from each such frame — a plant started alone and forgotten does not run for ever.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from typing import TYPE_CHECKING

from tools.bench.lifetime import StopFlag, StopNow

if TYPE_CHECKING:
    from bus.transport import TransportConfig
    from plant_emulator.process import PlantSetup
    from tools.scenario import Scenario

__all__ = ["NO_MASTER_TIMEOUT_S", "StopFlag", "add_transport_args", "no_master_timeout", "plant_setup", "run_plant",
           "transport_from_args"]
NO_MASTER_TIMEOUT_S = 10.0


def plant_setup(sc: Scenario) -> PlantSetup:
    """The plant's configuration objects from a scenario."""
    # the plant's modules are imported here, not at the top: the firmware process and the command
    # line's parser import this module for its transport arguments alone
    from plant_emulator.disturbances import build_disturbance
    from plant_emulator.process import PlantSetup

    return PlantSetup(sc.plant, sc.injection, sc.robot, sc.initial, sc.motor,
                      build_disturbance(sc.disturbance, sc.simulation.duration + 60.0),
                      sc.simulation.integrator_step)


def transport_from_args(args: argparse.Namespace) -> TransportConfig:
    from bus.transport import TransportConfig, channel_for_run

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
    p.add_argument("--lockstep-notices", metavar="GROUP:PORT",
                   help="lockstep: the plant's notices that its answer to a SYNC is complete, beside the bus, on "
                        "this multicast group (hop limit 0; the bench sets it; bus/lockstep_notice.py)")


def no_master_timeout(text: str) -> float:
    """``--no-master-timeout``: seconds, 0 (never) or in (0, 86400]."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value == 0 or 0 < value <= 86400):
        raise argparse.ArgumentTypeError(f"--no-master-timeout must be 0 (never) or in (0, 86400] s, not {text!r}")
    return value


def run_plant(sc: Scenario, args: argparse.Namespace) -> int:
    stop = StopFlag()
    stop.install()  # first: a stop asked for during start-up is kept, not lost
    from bus.transport import open_bus
    from host_realtime import cpu_seconds, gc_off_hot_path, gc_restore, request_realtime
    from plant_emulator.process import PlantProcess
    from runlog.writer import NullLog, RunLog
    from tools.bench.protocol import say_plant_time, say_ready, say_summary

    if args.mode:
        sc = replace(sc, plant=replace(sc.plant, mode=args.mode))
    granted = {}
    if sc.plant.mode == "realtime":
        # the emulated drives stand for drive firmware, which is real-time: same requests as the firmware
        # (by default one priority step below it, another CPU), reported, never fatal
        p = sc.plant
        prio = max(0, sc.firmware.rt_priority - 1) if p.rt_priority < 0 else p.rt_priority
        granted = request_realtime(prio, p.cpu, p.lock_memory, role="plant")
    notices = None
    if sc.plant.mode == "lockstep" and getattr(args, "lockstep_notices", None):
        from bus.lockstep_notice import NoticeError, NoticeSender, notice_address

        address = notice_address(args.lockstep_notices)  # a malformed one is the caller's error
        try:
            notices = NoticeSender(*address)
        except NoticeError as exc:  # the firmware then waits on its timeouts, as without notices
            print(f"plant: no lockstep notices: {exc}", file=sys.stderr)
    bus, desc = open_bus(transport_from_args(args))
    runlog = RunLog(args.out, "plant", level=getattr(args, "log", "full")) if args.out else NullLog()
    proc = PlantProcess(plant_setup(sc), bus, runlog, notices=notices, report=say_plant_time)
    proc.granted = granted
    if granted:
        runlog.metadata("plant_realtime", granted)
    runlog.metadata("plant", {"scenario": sc.name, "mode": sc.plant.mode, "transport": desc})
    no_master = getattr(args, "no_master_timeout", NO_MASTER_TIMEOUT_S)
    print(f"plant: {desc}, mode {sc.plant.mode}, drives {sc.plant.nodes}", flush=True)
    say_ready()
    try:
        with stop.escalation():
            if sc.plant.mode == "realtime":  # the garbage collector off the hot path, as in the firmware
                gc_off_hot_path()
                try:
                    ended = proc.run(stop, args.max_wall, no_master or None)
                finally:
                    gc_restore()
            else:
                ended = proc.run(stop, args.max_wall, no_master or None)
    except StopNow as exc:
        ended = f"stopped at once by a second {exc}"
    finally:
        runlog.close()
        bus.shutdown()
        if notices is not None:
            notices.close()
    say_summary({**proc.summary(), "cpu_s": cpu_seconds()})
    reason = f"stopped by {stop.signal}" if stop.signal and ended == "stopped" else ended
    print(f"plant: {reason}", file=sys.stderr)
    return 0
