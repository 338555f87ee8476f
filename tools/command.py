"""How a ``wmr-hil`` command ends: its errors as one line on stderr and an exit status.

One table for every door (``tools.cli`` and the bench wing's ``tools.bench.commands``):
2 bad input (a scenario, a value, a file), 3 a numerical blow-up, 130 interrupted, 1 anything else.
"""

from __future__ import annotations

import argparse
import sys

# python-can's ``can.io`` imports every optional log back end it finds, at ``import can``: with the
# ``[mf4]`` extra installed that is asammdf and, through it, pandas — measured 0.5–0.6 s of CPU per
# process on this host, more than a 2 s bench case's whole control loop
MF4_BACKEND = "asammdf"
# pyarrow imports pandas, wherever it is installed (the [mf4] extra, Ray, a user's environment), on its
# first array: 0.33–0.38 s of CPU in the bench's post-run read of a run, which uses no pandas
PANDAS = "pandas"


class _KeptOut:
    """An import finder, first on ``sys.meta_path``, that refuses the packages ``names``: ``import``
    of them raises ModuleNotFoundError, which python-can and pyarrow take as "not installed" (where
    ``sys.modules[name] = None`` would not do: pyarrow's compiled import returns that None)."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = frozenset(names)

    def find_spec(self, fullname: str, path=None, target=None):
        if fullname.partition(".")[0] in self.names:
            raise ModuleNotFoundError(f"{fullname} is kept out of this process "
                                      "(tools.command.without_unused_backends)", name=fullname)
        return None


def without_unused_backends() -> None:
    """Keep out of this process the optional back ends it would import and never use: python-can's
    MF4 back end and pandas under pyarrow (an import of them from now on fails as if they were not
    installed; one imported already stays) — for the processes that never read or write MF4 nor use
    pandas: everything but ``wmr-hil analyze``, whose MF4 reader imports asammdf (and pandas)."""
    if not any(isinstance(f, _KeptOut) for f in sys.meta_path):
        sys.meta_path.insert(0, _KeptOut((MF4_BACKEND, PANDAS)))


# logging is imported where it is set up: the analysis commands log nothing, and it (with traceback,
# tokenize, linecache) is ~10 ms of a log's analysis


def add_verbose(p: argparse.ArgumentParser) -> None:
    p.add_argument("-v", "--verbose", action="store_true", help="log progress")


def run(args: argparse.Namespace, logs: bool = True) -> int:
    """``args.func(args)`` with logging set up (``logs`` False: only with ``-v``, for commands that
    log nothing); an error becomes one line and its exit status."""
    if logs or args.verbose:
        import logging

        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:   # a ScenarioError too (a ValueError): tools.scenario not imported here
        print(f"wmr-hil {args.command}: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"wmr-hil {args.command}: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"wmr-hil {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a process entry point exits with one line, never a traceback
        if "logging" in sys.modules:
            sys.modules["logging"].getLogger("wmr_hil").debug("fatal error", exc_info=True)
        print(f"wmr-hil {args.command}: fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


def end_process(status: int) -> None:
    """End a plant or firmware process (``python -m tools.bench.commands``, as ``tools.bench.launch``
    starts them), or the ``wmr-hil`` script after an analysis command, without the interpreter's
    teardown of its modules: freeing them one by one takes ~50 ms of CPU at every process end,
    which the launcher (or the user) waits for. The process's outputs are
    closed by then (MCAP part, bus, summary line); logging is shut down and the standard streams
    are flushed. With a live view (``--live``: its server may register exit handlers of its own),
    while a thread other than a daemon runs, or when a stream cannot be flushed, it ends the
    ordinary way instead (which runs every handler, waits for that thread, or reports the stream)."""
    import os
    import threading

    if "--live" in sys.argv or any(t.is_alive() and not t.daemon for t in threading.enumerate()
                                   if t is not threading.main_thread()):
        sys.exit(status)
    if "logging" in sys.modules:   # the one exit handler these processes register otherwise (the standard library's)
        sys.modules["logging"].shutdown()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        sys.exit(status)
    os._exit(status)
