"""``wmr-hil``: the door. Each wing adds its own sub-commands (``tools/<wing>/commands.py``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools import command
from tools.analysis import commands as analysis_commands

# the other wings' parsers are built (their modules imported) only for a command that is not the
# analysis wing's: ``wmr-hil analyze LOG`` pays for its own parser alone (the bench wing's pulls in
# the live server, the EDS checker and the run logger: ~0.1 s of a 0.3 s analysis of a log)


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


def build_parser(analysis_only: bool = False) -> argparse.ArgumentParser:
    """The whole ``wmr-hil`` parser; ``analysis_only``: only the analysis wing's commands (``analyze``,
    ``plot``, ``export``: :data:`tools.analysis.commands.COMMANDS`), which import nothing of the others."""
    p = argparse.ArgumentParser(prog="wmr-hil", description="HIL bench for WMR trajectory tracking over CAN")
    command.add_verbose(p)
    sub = p.add_subparsers(dest="command", required=True)
    if analysis_only:
        analysis_commands.add_parsers(sub)
        return p
    from tools.bench import commands as bench_commands
    from tools.campaign import commands as campaign_commands
    from tools.live import commands as live_commands
    from tools.tracking import commands as tracking_commands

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


def _command_word(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names (its first word after ``-v``), or None."""
    words = [a for a in argv if a not in ("-v", "--verbose")]
    return words[0] if words else None


def main(argv: list[str] | None = None) -> int:
    """Run the command ``argv`` names (the process's own arguments if None: the ``wmr-hil`` script).
    As the script, an analysis command ends the process when it is done, its outputs closed,
    without the interpreter's teardown of its modules (numpy's among them: ~20 ms of CPU, a tenth
    of the analysis of a 300 k-frame log; :func:`tools.command.end_process`)."""
    command_line = argv is None
    argv = sys.argv[1:] if argv is None else argv
    analysis = _command_word(argv) in analysis_commands.COMMANDS
    if command_line and not analysis:
        command.without_unused_backends()
    status = command.run(build_parser(analysis).parse_args(argv), logs=not analysis)
    if command_line and analysis:
        command.end_process(status)
    return status


if __name__ == "__main__":
    _status = main()
    if sys.argv[1:2] and sys.argv[1] not in analysis_commands.COMMANDS:
        from tools.bench.commands import PROCESS_COMMANDS  # imported already: its parsers were built

        if sys.argv[1] in PROCESS_COMMANDS:
            command.end_process(_status)
    sys.exit(_status)
