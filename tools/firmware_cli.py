"""``wmr-hil firmware``: run the controller firmware as its own OS process."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from bus.transport import open_bus
from firmware_sim.firmware import Firmware, FirmwareParts
from runlog.writer import NullLog, RunLog
from tools.plant_cli import StopFlag, transport_from_args
from tools.scenario import Scenario, ScenarioError, build


def firmware_parts(sc: Scenario) -> FirmwareParts:
    return FirmwareParts(sc.firmware, sc.controller, sc.model, sc.reference, sc.initial.pose)


def with_firmware_args(sc: Scenario, args: argparse.Namespace) -> Scenario:
    """Apply --mode/--rate/--duration to the scenario's [firmware] section, validated."""
    from dataclasses import fields

    from firmware_sim.config import FirmwareConfig

    table = {f.name: getattr(sc.firmware, f.name) for f in fields(FirmwareConfig)}
    if args.mode:
        table["mode"] = args.mode
    if args.rate:
        table["rate_hz"] = float(args.rate)
    if getattr(args, "duration", None) is not None:
        table["duration_s"] = float(args.duration)
    try:
        fw = build(FirmwareConfig, table, "firmware")
    except ScenarioError:
        raise
    return replace(sc, firmware=fw)


def run_firmware(sc: Scenario, args: argparse.Namespace) -> int:
    sc = with_firmware_args(sc, args)
    from tools.live import start_firmware_live

    live = start_firmware_live(args)  # None without --live; else the server in this process, fed by the tap
    bus, desc = open_bus(transport_from_args(args))
    runlog = RunLog(args.out or live.scratch, "firmware", tap=live.tap) if live else (
        RunLog(args.out, "firmware") if args.out else NullLog())
    progress = None
    if args.progress:
        def progress(t: float, mode: str) -> None:
            print(f"progress {t:.3f} {mode}", flush=True)
    fw = Firmware(firmware_parts(sc), bus, runlog, progress=progress)
    runlog.metadata("firmware", {"scenario": sc.name, "mode": sc.firmware.mode, "rate_hz": sc.firmware.rate_hz,
                                 "transport": desc})
    stop = StopFlag()
    stop.install()
    print(f"firmware: {desc}, mode {sc.firmware.mode}, {sc.firmware.rate_hz:g} Hz, drives {sc.firmware.nodes}",
          flush=True)
    try:
        status = fw.run(stop)
    finally:
        runlog.close()
        bus.shutdown()
        if live:
            live.stop(keep=bool(args.out))
    print("summary " + json.dumps(fw.summary()), flush=True)
    reason = fw.exit_reason or ("stopped by " + stop.signal if stop.signal else "done")
    print(f"firmware: {reason}", file=sys.stderr)
    return status
