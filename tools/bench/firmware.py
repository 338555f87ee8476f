"""``wmr-hil firmware``: run the controller firmware as its own OS process.

It stops cleanly (zero torque, drives disabled, NMT stop, MCAP part closed) on SIGTERM, SIGINT
or SIGHUP and when its parent dies (at once on Linux, else within 0.5 s: ``tools.bench.lifetime``);
a second stop signal stops it at once, still closing the part. A stop asked for before or
during the bring-up is honoured right after it (the drives are configured, never enabled, then
NMT-stopped) — or at once if the parent died (no one waits for the drives then; they were never
enabled).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from bus.transport import open_bus
from firmware_sim.firmware import Firmware, FirmwareSetup
from host_realtime import cpu_seconds
from runlog.writer import NullLog, RunLog
from tools.bench.lifetime import PARENT_GONE, StopFlag, StopNow
from tools.bench.plant import transport_from_args
from tools.bench.protocol import say_progress, say_summary, wait_for_go
from tools.scenario import Scenario, ScenarioError, build


def firmware_setup(sc: Scenario) -> FirmwareSetup:
    return FirmwareSetup(sc.firmware, sc.controller, sc.model, sc.reference, sc.initial.pose)


def with_firmware_args(sc: Scenario, args: argparse.Namespace) -> Scenario:
    """Apply --mode/--rate/--duration to the scenario's [firmware] section, validated."""
    from dataclasses import fields

    from firmware_sim.config import FirmwareConfig

    table = {f.name: getattr(sc.firmware, f.name) for f in fields(FirmwareConfig)}
    if not table["eds"] and sc.plant.eds:  # on the bench the firmware speaks to the drive the plant emulates
        table["eds"] = sc.plant.eds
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
    stop = StopFlag()
    stop.install()  # first: a stop asked for during start-up is kept, not lost
    sc = with_firmware_args(sc, args)
    live = None   # without --live; else the server in this process, fed by the tap
    if getattr(args, "live", False):
        from tools.live.server import start_firmware_live

        live = start_firmware_live(args)
    # the launcher's go: the plant is ready (the bus is opened after it: no frame of its start is left queued)
    go = wait_for_go() if getattr(args, "wait_go", False) else True
    notices = None
    if sc.firmware.mode == "lockstep" and getattr(args, "lockstep_notices", None):
        from bus.lockstep_notice import NoticeError, NoticeReceiver, notice_address

        address = notice_address(args.lockstep_notices)  # a malformed one is the caller's error
        try:
            notices = NoticeReceiver(*address)
        except NoticeError as exc:  # then every wait for a dropped TPDO runs to its timeout, as before
            print(f"firmware: no lockstep notices: {exc}", file=sys.stderr)
    bus, desc = open_bus(transport_from_args(args))
    level = getattr(args, "log", "full")
    runlog = RunLog(args.out or live.scratch, "firmware", tap=live.tap, level=level) if live else (
        RunLog(args.out, "firmware", level=level) if args.out else NullLog())
    progress = say_progress if args.progress else None
    fw = Firmware(firmware_setup(sc), bus, runlog, progress=progress, notices=notices)
    runlog.metadata("firmware", {"scenario": sc.name, "mode": sc.firmware.mode, "rate_hz": sc.firmware.rate_hz,
                                 "transport": desc})
    print(f"firmware: {desc}, mode {sc.firmware.mode}, {sc.firmware.rate_hz:g} Hz, drives {sc.firmware.nodes}",
          flush=True)
    stop.abort_when_orphaned = lambda: not fw.scaling  # bring-up: drives configured at most, never enabled
    try:
        if stop.signal == PARENT_GONE:  # orphaned before the bring-up: no one to run for, no drive touched
            status, fw.exit_reason = 0, "parent exited before the bring-up"
        elif not go:  # the plant did not start, or a stop came first: no drive touched
            status, fw.exit_reason = 0, "no go from the launcher: ended before the bring-up"
        else:
            # a stop asked for before or during the bring-up is honoured right after it: the drives
            # end configured and NMT-stopped, in a known state
            with stop.escalation():
                status = fw.run(stop)
    except StopNow as exc:
        cause = fw.safety.cause  # a FAULT before the second signal stays the run's outcome
        status = 1 if cause else 0
        fw.exit_reason = (f"FAULT: {cause}; " if cause else "") + (
            f"stopped during the bring-up: {exc}" if not fw.scaling
            else f"stopped at once by a second {exc} (NMT stop sent)")
    finally:
        runlog.close()
        bus.shutdown()
        if notices is not None:
            notices.close()
        if live:
            live.stop(keep=bool(args.out))
    say_summary({**fw.summary(), "cpu_s": cpu_seconds()})
    reason = fw.exit_reason or ("stopped by " + stop.signal if stop.signal else "done")
    print(f"firmware: {reason}", file=sys.stderr)
    return status
