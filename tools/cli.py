"""``wmr-hil``: the command line of the bench."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from tools.scenario import Scenario, ScenarioError, apply_override, load_scenario, scenario_from_dict

log = logging.getLogger("wmr_hil")


def _scenario(path: str | None, overrides: list[str]) -> Scenario:
    if path:
        return load_scenario(path, overrides)
    data: dict = {}
    for item in overrides:
        apply_override(data, item)
    return scenario_from_dict(data)  # the embedded default is the paper's scenario


def cmd_simulate(args: argparse.Namespace) -> int:
    from tools.metrics import compute_metrics
    from tools.report import metrics_table
    from tools.simulation import run_simulation
    from tools.variants import VARIANTS, variant_overrides

    names = list(VARIANTS) if args.variant == ["all"] else (args.variant or ["paper"])
    base = list(args.set or [])
    if args.mode:
        base.append(f"simulation.mode='{args.mode}'")
    if args.duration:
        base.append(f"simulation.duration={args.duration}")
    scenarios = [(n, _scenario(args.scenario, base + list(variant_overrides(n)))) for n in names]
    rows, runs = [], {}
    for name, sc in scenarios:
        res = run_simulation(sc)
        m = compute_metrics(res)
        m["wall_time_s"] = res.wall_time_s
        m["real_time_factor"] = sc.simulation.duration / res.wall_time_s if res.wall_time_s else None
        rows.append((f"{name} [{sc.simulation.mode}]", m))
        runs[name] = {"mode": sc.simulation.mode, "metrics": m}
        if args.plots:
            plot_dir = Path(args.plots) / name if len(scenarios) > 1 else Path(args.plots)
            from tools.plots import plot_run

            for p in plot_run(res, plot_dir, name):
                log.info("wrote %s", p)
    print(f"scenario: {scenarios[0][1].name}   duration {scenarios[0][1].simulation.duration:g} s")
    print(metrics_table(rows))
    if args.json:
        doc = runs[names[0]] | {"scenario": scenarios[0][1].name, "variant": names[0]}
        if len(names) > 1:
            doc["variants"] = runs
        Path(args.json).write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return 0


def cmd_vcan(args: argparse.Namespace) -> int:
    from tools.vcan import VcanError, vcan_down, vcan_up

    try:
        print((vcan_up if args.action == "up" else vcan_down)(args.name))
    except VcanError as exc:
        print(f"wmr-hil vcan: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_dbc(args: argparse.Namespace) -> int:
    from bus.codecs import codecs_from_od
    from bus.dbc import dbc_text
    from bus.object_dictionary import load_od

    nodes = tuple(args.nodes)
    text = dbc_text(codecs_from_od(load_od(nodes[0], args.eds) if args.eds else load_od(nodes[0]), nodes))
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output} ({len(nodes)} drives)")
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    from tools.plant_cli import run_plant

    return run_plant(_scenario(args.scenario, args.set or []), args)


def cmd_firmware(args: argparse.Namespace) -> int:
    from tools.firmware_cli import run_firmware

    return run_firmware(_scenario(args.scenario, args.set or []), args)


def cmd_bench(args: argparse.Namespace) -> int:
    import signal

    signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGTERM, signal.SIGINT, signal.SIGHUP))  # see bench.run
    from tools.bench import exit_status, print_summary, run

    overrides = list(args.set or [])
    sc = _scenario(args.scenario, overrides)
    scenario_args = (["--scenario", args.scenario] if args.scenario else []) + [
        a for o in overrides for a in ("--set", o)]
    mode = args.mode or sc.firmware.mode
    duration = args.duration if args.duration is not None else sc.firmware.duration_s
    from tools.preflight import check_bench

    check_bench(sc, mode, args.rate, duration, args.bitrate)  # every setting, before anything starts
    if mode == "realtime":
        from tools.doctor import one_line

        print(one_line(), flush=True)
    from tools.live import start_bench_live

    live = start_bench_live(args)  # None without --live; else the server, the processes' taps pointed at it
    try:
        summary = run(sc, scenario_args, mode, args.transport, args.channel, args.can_interface, args.rate, duration,
                      Path(args.out), args.bitrate, show_progress=not args.quiet)
    finally:
        if live is not None:
            live_counts = live.stop()
    if live is not None:
        summary["live"] = live_counts
    print_summary(summary)
    if live is not None:
        print(f"live: {live_counts['published']} messages served on {live_counts['url']} "
              f"({live_counts['received']} received from the taps)")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return exit_status(summary)


def cmd_doctor(args: argparse.Namespace) -> int:
    from tools.doctor import doctor, print_doctor

    window = _scenario(args.scenario, args.set or []).firmware.tpdo_loss_ms
    doc = doctor(args.rate, args.seconds, window, args.quick)
    print_doctor(doc, window)
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return 0


def _scenario_args(p: argparse.ArgumentParser) -> None:
    """--scenario, --set and --mode, as every process command takes them."""
    p.add_argument("--scenario", help="scenario TOML file (default: the paper's)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    p.add_argument("--mode", choices=("realtime", "lockstep"))


def _later(module: str, name: str):
    """``module.name(args)``, ``module`` imported only when the command runs."""
    def run(args: argparse.Namespace) -> int:
        import importlib

        return getattr(importlib.import_module(module), name)(args)
    return run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmr-hil", description="HIL bench for WMR trajectory tracking over CAN")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="closed loop in one process (no CAN)")
    s.add_argument("--scenario", help="scenario TOML file (default: the paper's, embedded)")
    s.add_argument("--mode", choices=("continuous", "digital"))
    s.add_argument("--duration", type=float, help="simulated time [s]")
    s.add_argument("--variant", action="append", help="controller variant (repeatable, or 'all')")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    s.add_argument("--json", metavar="FILE", help="write metrics as JSON")
    s.add_argument("--plots", metavar="DIR", help="write the paper's Figs. 3-6 as PNG")
    s.set_defaults(func=cmd_simulate)

    v = sub.add_parser("vcan", help="create or remove a virtual SocketCAN interface (root)")
    v.add_argument("action", choices=("up", "down"))
    v.add_argument("name", nargs="?", default="vcan0")
    v.set_defaults(func=cmd_vcan)

    d = sub.add_parser("dbc", help="write a DBC of the cyclic frames")
    d.add_argument("-o", "--output", default="-", help="file (default: standard output)")
    d.add_argument("--nodes", type=int, nargs="+", default=[1, 2], help="drive node ids (default 1 2)")
    d.add_argument("--eds", help="EDS of the drives (default: the emulated drive's)")
    d.set_defaults(func=cmd_dbc)

    from tools.plant_cli import add_transport_args

    pl = sub.add_parser("plant", help="run the plant emulator process (two CiA 402 drives + robot)")
    _scenario_args(pl)
    pl.add_argument("--out", help="MCAP part to write")
    pl.add_argument("--max-wall", type=float, help="stop after this many seconds of wall time")
    from tools.plant_cli import NO_MASTER_TIMEOUT_S, no_master_timeout

    pl.add_argument("--no-master-timeout", type=no_master_timeout, default=NO_MASTER_TIMEOUT_S, metavar="S",
                    help=f"end after S seconds without a master's frame on the bus (default {NO_MASTER_TIMEOUT_S:g}, "
                         "0 = never)")
    add_transport_args(pl)
    pl.set_defaults(func=cmd_plant)

    fw = sub.add_parser("firmware", help="run the controller firmware process (CANopen master)")
    _scenario_args(fw)
    fw.add_argument("--rate", type=float, help="control rate [Hz]")
    fw.add_argument("--duration", type=float, help="trajectory time [s]")
    fw.add_argument("--out", help="MCAP part to write")
    fw.add_argument("--progress", action="store_true", help="print 'progress T MODE' lines (for the launcher)")
    fw.add_argument("--wait-go", action="store_true",
                    help="wait for a 'go' line on standard input before the bring-up (for the launcher)")
    add_transport_args(fw)
    from tools.live import add_live_args, add_live_wait_arg

    add_live_args(fw)
    fw.set_defaults(func=cmd_firmware)

    b = sub.add_parser("bench", help="run plant and firmware as two processes; merged MCAP and a summary")
    _scenario_args(b)
    b.add_argument("--transport", default="auto", choices=("auto", "socketcan", "udp_multicast"))
    b.add_argument("--channel", help="socketcan interface (default: vcan0 for auto)")
    b.add_argument("--can-interface", default="vcan0")
    b.add_argument("--rate", type=float, help="control rate [Hz]")
    b.add_argument("--duration", type=float, help="trajectory time [s] (default: the scenario's, 20 s)")
    b.add_argument("--out", default="out/bench", help="directory for run.mcap, the parts and summary.json")
    b.add_argument("--json", help="also write the summary here")
    b.add_argument("--bitrate", type=float, default=1e6, help="bit rate for bus-load figures [bit/s]")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    add_live_args(b)
    add_live_wait_arg(b)
    b.set_defaults(func=cmd_bench)

    doc = sub.add_parser("doctor", help="what this host offers the bench (CAN, PREEMPT_RT, SCHED_FIFO, CPUs, "
                                        "cyclictest) and the rates it can hold")
    doc.add_argument("--scenario", help="scenario TOML file (its firmware.tpdo_loss_ms is the window judged)")
    doc.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    doc.add_argument("--rate", type=float, default=1000.0, help="rate cyclictest runs at [Hz]")
    doc.add_argument("--seconds", type=float, default=5.0, help="how long cyclictest runs [s]")
    doc.add_argument("--quick", action="store_true", help="the checks only, no cyclictest")
    doc.add_argument("--json", help="also write the findings here")
    doc.set_defaults(func=cmd_doctor)

    from tools.campaign_cli import add_campaign_parser

    add_campaign_parser(sub)

    # the analysis and replay modules (pyarrow, …) are imported when their command runs, not by every process
    cmd_analyze, cmd_export, cmd_plot = (_later("tools.analyze_cli", n) for n in ("cmd_analyze", "cmd_export",
                                                                                "cmd_plot"))
    a = sub.add_parser("analyze", help="timing/jitter/latency/quantisation/bus-load report of a run or a CAN log")
    a.add_argument("run", nargs="?", help="RUN.mcap, or a candump .log / .asc / .blf of any CiA 402 bus")
    a.add_argument("--channel", help="the interface to report (a log with several: can0, ch1, …)")
    a.add_argument("--from", dest="t_from", type=float, metavar="S", help="from S seconds after the first frame")
    a.add_argument("--to", dest="t_to", type=float, metavar="S", help="up to S seconds after the first frame")
    a.add_argument("--window", type=float, default=1.0, metavar="S", help="timeline window [s] (default 1)")
    a.add_argument("--compare", nargs=2, metavar=("A", "B"), help="timing figures of two logs side by side")
    a.add_argument("--json", help="write the report as JSON")
    a.add_argument("--plots", help="directory for PNG plots")
    a.add_argument("--baseline", choices=("cyclictest",), help="run cyclictest with the run's period beside it")
    a.add_argument("--bitrate", type=float, default=1e6, help="bit rate for bus load [bit/s]")
    a.set_defaults(func=cmd_analyze)
    cmd_replay = _later("tools.replay", "cmd_replay")
    rp = sub.add_parser("replay", help="serve a recorded run.mcap to Foxglove as if live")
    rp.add_argument("run", help="RUN.mcap")
    rp.add_argument("--speed", type=float, default=1.0, help="playback speed (2 = twice as fast as recorded)")
    rp.add_argument("--wait", type=float, default=30.0, help="seconds to wait for a viewer before playing")
    rp.add_argument("--live-port", type=int, default=8765, help="port of the live view (default 8765)")
    rp.add_argument("--live-host", help="bind to this address instead of 127.0.0.1 (explicit opt-in)")
    rp.add_argument("--live-legacy-port", type=int, metavar="PORT", help="also serve foxglove.websocket.v1 here")
    rp.add_argument("--bitrate", type=float, default=1e6, help="bit rate for the bus load [bit/s]")
    rp.set_defaults(func=cmd_replay)

    pt = sub.add_parser("plot", help="the paper's Figs. 3-6 from a run")
    pt.add_argument("run")
    pt.add_argument("--out", default="out/plots")
    pt.set_defaults(func=cmd_plot)
    ex = sub.add_parser("export", help="raw frames of a run as candump / ASC / BLF")
    ex.add_argument("run")
    ex.add_argument("--format", choices=("candump", "asc", "blf"), default="candump")
    ex.add_argument("-o", "--output")
    ex.add_argument("--source", default="plant", choices=("plant", "firmware"), help="whose view of the bus")
    ex.set_defaults(func=cmd_export)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ScenarioError, ValueError, OSError) as exc:
        print(f"wmr-hil {args.command}: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"wmr-hil {args.command}: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"wmr-hil {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a process entry point exits with one line, never a traceback
        log.debug("fatal error", exc_info=True)
        print(f"wmr-hil {args.command}: fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


def _end_process(status: int) -> None:
    """End a plant or firmware process started as ``python -m tools.cli`` (as ``tools.launch``
    does) without the interpreter's teardown of its modules: freeing them one by one takes ~50 ms
    of CPU at every process end, which the launcher waits for. The process's outputs are closed
    by then (MCAP part, bus, summary line); logging is shut down and the standard streams are
    flushed. With a live view (``--live``: its server may register exit handlers of its own),
    while a thread other than a daemon runs, or when a stream cannot be flushed, it ends the
    ordinary way instead (which runs every handler, waits for that thread, or reports the stream)."""
    import logging
    import os
    import threading

    if "--live" in sys.argv or any(t.is_alive() and not t.daemon for t in threading.enumerate()
                                   if t is not threading.main_thread()):
        sys.exit(status)
    logging.shutdown()  # the one exit handler these processes register otherwise (the standard library's)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        sys.exit(status)
    os._exit(status)


if __name__ == "__main__":
    _status = main()
    if sys.argv[1:2] in (["plant"], ["firmware"]):
        _end_process(_status)
    sys.exit(_status)
