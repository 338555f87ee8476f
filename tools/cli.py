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
    pl.add_argument("--scenario", help="scenario TOML file (default: the paper's)")
    pl.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    pl.add_argument("--mode", choices=("realtime", "lockstep"))
    pl.add_argument("--out", help="MCAP part to write")
    pl.add_argument("--max-wall", type=float, help="stop after this many seconds of wall time")
    add_transport_args(pl)
    pl.set_defaults(func=cmd_plant)

    fw = sub.add_parser("firmware", help="run the controller firmware process (CANopen master)")
    fw.add_argument("--scenario", help="scenario TOML file (default: the paper's)")
    fw.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    fw.add_argument("--mode", choices=("realtime", "lockstep"))
    fw.add_argument("--rate", type=float, help="control rate [Hz]")
    fw.add_argument("--duration", type=float, help="trajectory time [s]")
    fw.add_argument("--out", help="MCAP part to write")
    add_transport_args(fw)
    fw.set_defaults(func=cmd_firmware)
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


if __name__ == "__main__":
    sys.exit(main())
