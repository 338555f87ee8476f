"""The analysis wing's commands: ``analyze``, ``plot``, ``export``.

Their bodies (:mod:`tools.analysis.analyze`: numpy, pyarrow, mcap) are imported when a command
runs, not by every ``wmr-hil`` start.
"""

from __future__ import annotations

import argparse

COMMANDS = ("analyze", "plot", "export")   # tools.cli builds only these parsers for one of them


def _later(name: str):
    def run(args: argparse.Namespace) -> int:
        from tools.analysis import analyze

        return getattr(analyze, name)(args)
    return run


def add_parsers(sub) -> None:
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
    a.set_defaults(func=_later("cmd_analyze"))

    pt = sub.add_parser("plot", help="the paper's Figs. 3-6 from a run")
    pt.add_argument("run")
    pt.add_argument("--out", default="out/plots")
    pt.set_defaults(func=_later("cmd_plot"))

    ex = sub.add_parser("export", help="raw frames of a run as candump / ASC / BLF")
    ex.add_argument("run")
    ex.add_argument("--format", choices=("candump", "asc", "blf"), default="candump")
    ex.add_argument("-o", "--output")
    ex.add_argument("--source", default="plant", choices=("plant", "firmware"), help="whose view of the bus")
    ex.set_defaults(func=_later("cmd_export"))
