"""The bench wing's commands: ``plant``, ``firmware``, ``bench``, ``doctor``, ``vcan``, ``eds check``.

``wmr-hil`` (``tools.cli``) adds them with :func:`add_parsers`; :func:`main` is the wing's own door,
the one the launcher starts its two processes with (``python -m tools.bench.commands plant|firmware
ARGS``), the forked children of a campaign run and the campaign's case worker calls: the same
commands, the same arguments, without importing the other wings' parsers. A command's body is
imported when it runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tools import command
from tools.scenario import add_scenario_args, scenario_or_default

PROCESS_COMMANDS = ("plant", "firmware")


def eds_overrides(eds: str | None, *sections: str) -> list[str]:
    """``--eds FILE`` as ``SECTION.eds="/abs/FILE"`` overrides (absolute: the processes of a bench run
    in the project's folder)."""
    if not eds:
        return []
    path = json.dumps(str(Path(eds).absolute()))  # a TOML basic string
    return [f"{section}.eds={path}" for section in sections]


def cmd_plant(args: argparse.Namespace) -> int:
    from tools.bench.plant import run_plant

    return run_plant(scenario_or_default(args.scenario, [*(args.set or []), *eds_overrides(args.eds, "plant")]), args)


def cmd_firmware(args: argparse.Namespace) -> int:
    from tools.bench.firmware import run_firmware

    overrides = [*(args.set or []), *eds_overrides(args.eds, "firmware")]
    return run_firmware(scenario_or_default(args.scenario, overrides), args)


def cmd_bench(args: argparse.Namespace) -> int:
    import signal

    signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGTERM, signal.SIGINT, signal.SIGHUP))  # see bench.run
    from tools.bench.run import exit_status, print_summary, run

    # --eds: both sides (the plant emulates the drive it describes, the firmware brings it up with it)
    overrides = [*(args.set or []), *eds_overrides(args.eds, "plant", "firmware")]
    sc = scenario_or_default(args.scenario, overrides)
    # paths absolute: the plant and the firmware run with the project as their working directory
    scenario = str(Path(args.scenario).absolute()) if args.scenario and Path(args.scenario).exists() else args.scenario
    scenario_args = (["--scenario", scenario] if scenario else []) + [a for o in overrides for a in ("--set", o)]
    mode = args.mode or sc.firmware.mode
    duration = args.duration if args.duration is not None else sc.firmware.duration_s
    from tools.bench.preflight import check_bench

    if args.dut:
        from dataclasses import replace

        from tools.scenario import DutConfig, dut_from_table

        base = sc.dut or DutConfig()
        table = {"command": args.dut, "env": dict(base.env), "cwd": base.cwd,
                 "ready_timeout_s": base.ready_timeout_s, "stop_grace_s": base.stop_grace_s}
        sc = replace(sc, dut=dut_from_table(table, "--dut"))
    elif sc.dut is not None and not sc.dut.command:
        from tools.scenario import ScenarioError

        raise ScenarioError("dut settings without a device under test to run: give --dut 'COMMAND' or dut.command")
    check_bench(sc, mode, args.rate, duration, args.bitrate)  # every setting, before anything starts
    if sc.dut is not None:
        return _bench_dut(args, sc, scenario_args, mode, duration)
    if mode == "realtime":
        from tools.bench.doctor import one_line

        print(one_line(), flush=True)
    live = _live(args)   # None without --live; else the server, the processes' taps pointed at it
    try:
        summary = run(sc, scenario_args, mode, args.transport, args.channel, args.can_interface, args.rate, duration,
                      Path(args.out).absolute(), args.bitrate, show_progress=not args.quiet, log_level=args.log)
    finally:
        live_counts = live.stop() if live is not None else None
    return _finish(args, summary, live_counts, print_summary, exit_status, "the taps")


def _finish(args: argparse.Namespace, summary: dict, live_counts: dict | None, show, status, taps: str) -> int:
    """The end of a bench: the live view's counts into the summary, the summary shown and written."""
    if live_counts is not None:
        summary["live"] = {**summary.get("live", {}), **live_counts}
        Path(summary["out"]).with_name("summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    show(summary)
    if live_counts is not None:
        print(f"live: {live_counts['published']} messages served on {live_counts['url']} "
              f"({live_counts['received']} received from {taps})")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return status(summary)


def _live(args: argparse.Namespace):
    """``tools.live.server.start_bench_live`` with ``--live``; None, and the server never imported, without."""
    if not getattr(args, "live", False):
        return None
    from tools.live.server import start_bench_live

    return start_bench_live(args)


def _bench_dut(args: argparse.Namespace, sc, scenario_args: list[str], mode: str, duration: float) -> int:
    """``bench`` with a device under test in place of the built-in firmware (tools/bench/dut.py)."""
    from tools.bench.run import dut_exit_status, print_dut_summary, run_dut
    live = _live(args)   # with --live: the plant's taps; the reference and the judge's error from its truth
    judge = None
    if live is not None:
        from tools.judge.live import LiveJudge

        judge = LiveJudge(sc, live.publish)
        live.listen(judge)
    try:
        summary = run_dut(sc, scenario_args, mode, args.transport, args.channel, args.can_interface, args.rate,
                          duration, Path(args.out).absolute(), args.bitrate, log_level=args.log)
    finally:
        live_counts = live.stop() if live is not None else None
    if judge is not None:
        summary["live"] = {"judge_published": judge.published}
    return _finish(args, summary, live_counts, print_dut_summary, dut_exit_status, "the plant's tap")


def cmd_doctor(args: argparse.Namespace) -> int:
    from tools.bench.doctor import doctor, print_doctor

    window = scenario_or_default(args.scenario, args.set or []).firmware.tpdo_loss_ms
    doc = doctor(args.rate, args.seconds, window, args.quick)
    print_doctor(doc, window)
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return 0


def cmd_vcan(args: argparse.Namespace) -> int:
    from tools.bench.vcan import VcanError, vcan_down, vcan_up

    try:
        print((vcan_up if args.action == "up" else vcan_down)(args.name))
    except VcanError as exc:
        print(f"wmr-hil vcan: {exc}", file=sys.stderr)
        return 1
    return 0


def add_log_arg(p: argparse.ArgumentParser) -> None:
    from runlog.writer import LOG_LEVELS

    p.add_argument("--log", default="full", choices=tuple(LOG_LEVELS),
                   help="what the MCAP holds: full (default); summary: without the firmware's copy of the bus "
                        "and the poses (every summary figure stays); minimal: no bus trace at all")


def add_process_parsers(sub) -> None:
    """``plant`` and ``firmware``: the two processes of a pair."""
    from tools.bench.plant import NO_MASTER_TIMEOUT_S, add_transport_args, no_master_timeout
    from tools.live.options import add_live_args

    pl = sub.add_parser("plant", help="run the plant emulator process (two CiA 402 drives + robot)")
    add_scenario_args(pl)
    pl.add_argument("--out", help="MCAP part to write")
    add_log_arg(pl)
    pl.add_argument("--eds", metavar="FILE", help="emulate the drives this EDS describes (plant.eds; default: "
                    "bus/wmr_drive.eds)")
    pl.add_argument("--max-wall", type=float, help="stop after this many seconds of wall time")
    pl.add_argument("--no-master-timeout", type=no_master_timeout, default=NO_MASTER_TIMEOUT_S, metavar="S",
                    help=f"end after S seconds without a master's frame on the bus (default {NO_MASTER_TIMEOUT_S:g}, "
                         "0 = never)")
    add_transport_args(pl)
    pl.set_defaults(func=cmd_plant)

    fw = sub.add_parser("firmware", help="run the controller firmware process (CANopen master)")
    add_scenario_args(fw)
    fw.add_argument("--rate", type=float, help="control rate [Hz]")
    fw.add_argument("--duration", type=float, help="trajectory time [s]")
    fw.add_argument("--out", help="MCAP part to write")
    add_log_arg(fw)
    fw.add_argument("--eds", metavar="FILE", help="the drives' EDS (firmware.eds; default: plant.eds, else "
                    "bus/wmr_drive.eds)")
    fw.add_argument("--progress", action="store_true", help="print 'progress T MODE' lines (for the launcher)")
    fw.add_argument("--wait-go", action="store_true",
                    help="wait for a 'go' line on standard input before the bring-up (for the launcher)")
    add_transport_args(fw)
    add_live_args(fw)
    fw.set_defaults(func=cmd_firmware)


def add_parsers(sub) -> None:
    """Every command of the wing, on ``sub`` (an ``argparse`` sub-parsers action)."""
    from tools.live.options import add_live_args, add_live_wait_arg

    v = sub.add_parser("vcan", help="create or remove a virtual SocketCAN interface (root)")
    v.add_argument("action", choices=("up", "down"))
    v.add_argument("name", nargs="?", default="vcan0")
    v.set_defaults(func=cmd_vcan)

    add_process_parsers(sub)

    from tools.bench.eds import add_eds_parser

    add_eds_parser(sub)

    b = sub.add_parser("bench", help="run plant and firmware as two processes; merged MCAP and a summary")
    add_scenario_args(b)
    b.add_argument("--transport", default="auto", choices=("auto", "socketcan", "udp_multicast"))
    b.add_argument("--channel", help="socketcan interface (default: vcan0 for auto)")
    b.add_argument("--can-interface", default="vcan0")
    b.add_argument("--rate", type=float, help="control rate [Hz]")
    b.add_argument("--duration", type=float, help="trajectory time [s] (default: the scenario's, 20 s)")
    b.add_argument("--out", default="out/bench", help="directory for run.mcap, the parts and summary.json")
    b.add_argument("--json", help="also write the summary here")
    b.add_argument("--eds", metavar="FILE", help="the drives' EDS on both sides: the plant emulates that drive, the "
                   "firmware brings it up with it (plant.eds and firmware.eds)")
    b.add_argument("--bitrate", type=float, default=1e6, help="bit rate for bus-load figures [bit/s]")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    add_log_arg(b)
    b.add_argument("--dut", metavar="COMMAND", help="a device under test in place of the built-in firmware: the "
                   "command line of your master, with {interface} {channel} {port} {rate} {duration} {eds} "
                   "{nodes} {out} {reference} filled in (docs/dut.md); the scenario's [dut] otherwise")
    add_live_args(b)
    add_live_wait_arg(b)
    b.set_defaults(func=cmd_bench)

    doc = sub.add_parser("doctor", help="what this host offers the bench (CAN, PREEMPT_RT, SCHED_FIFO, CPUs, "
                                        "cyclictest) and the rates it can hold")
    add_scenario_args(doc, mode=False)
    doc.add_argument("--rate", type=float, default=1000.0, help="rate cyclictest runs at [Hz]")
    doc.add_argument("--seconds", type=float, default=5.0, help="how long cyclictest runs [s]")
    doc.add_argument("--quick", action="store_true", help="the checks only, no cyclictest")
    doc.add_argument("--json", help="also write the findings here")
    doc.set_defaults(func=cmd_doctor)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmr-hil", description="the bench's commands (the whole set: wmr-hil)")
    command.add_verbose(p)
    add_parsers(p.add_subparsers(dest="command", required=True))
    return p


def main(argv: list[str] | None = None) -> int:
    return command.run(build_parser().parse_args(argv))


if __name__ == "__main__":
    command.without_unused_backends()   # the plant, the firmware and the DUT's doors: no MF4, no pandas
    _status = main()
    if sys.argv[1:2] and sys.argv[1] in PROCESS_COMMANDS:
        command.end_process(_status)
    sys.exit(_status)
