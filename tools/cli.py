"""``wmr-hil``: the door. Each wing adds its own sub-commands (``tools/<wing>/commands.py``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools import command
from tools.analysis import commands as analysis_commands
from tools.bench import commands as bench_commands
from tools.campaign import commands as campaign_commands
from tools.live import commands as live_commands
from tools.tracking import commands as tracking_commands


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmr-hil", description="HIL bench for WMR trajectory tracking over CAN")
    command.add_verbose(p)
    sub = p.add_subparsers(dest="command", required=True)
    tracking_commands.add_parsers(sub)
    d = sub.add_parser("dbc", help="write a DBC of the cyclic frames")
    d.add_argument("-o", "--output", default="-", help="file (default: standard output)")
    d.add_argument("--nodes", type=int, nargs="+", default=[1, 2], help="drive node ids (default 1 2)")
    d.add_argument("--eds", help="EDS of the drives (default: the emulated drive's)")
    d.set_defaults(func=cmd_dbc)
    bench_commands.add_parsers(sub)
    campaign_commands.add_parsers(sub)
    analysis_commands.add_parsers(sub)
    live_commands.add_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    return command.run(build_parser().parse_args(argv))


if __name__ == "__main__":
    _status = main()
    if sys.argv[1:2] and sys.argv[1] in bench_commands.PROCESS_COMMANDS:
        command.end_process(_status)
    sys.exit(_status)
