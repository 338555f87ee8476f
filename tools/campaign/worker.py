"""A campaign's case runner: one Python process that runs ``wmr-hil bench`` cases one after another.

A campaign used to start ``python -m tools.cli bench`` for every case: a Python start-up and the
bench's imports (0.4–0.9 s on the shared 2-core host) before the plant and firmware even started.
A worker pays that once and then runs each case as ``wmr-hil bench`` would — the same ``main``,
in the worker's main thread (so the bench's signal handling is the same: SIGTERM is a clean stop),
its standard output and error going to the case's ``bench.log``, its exit status sent back.

Protocol (``python -m tools.campaign.worker``): one JSON line per case on standard input,
``{"argv": ["bench", …], "log": PATH}``; one JSON line per case on standard output,
``{"exit_status": N}``. The worker ends at the end of its input, when its parent dies (it follows
it like the plant and firmware do: ``tools.bench.lifetime``), and after a case that a signal stopped
(exit status >= 128, or a stop signal still pending once the case ended) — as ``wmr-hil bench``
itself would have ended.

A lockstep case's plant and firmware are forked from the worker, which has imported their code
(``tools.bench.forked``): their two start-ups were most of a short case's CPU.
``WMR_HIL_FORK=0`` in the environment makes them new interpreters again, as ``wmr-hil bench`` starts.
"""

from __future__ import annotations

import json
import os
import signal
import sys

from tools.bench.lifetime import STOP_SIGNALS, set_parent_death_signal, system_exit_status

FORK_ENV = "WMR_HIL_FORK"  # "0": start each case's processes as new interpreters (tools.bench.forked)


def _run_case(main, argv: list[str], log: str) -> int:
    """``main(argv)`` with file descriptors 1 and 2 on ``log``; its exit status."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse: a bad argument
        status = system_exit_status(exc)
    except BaseException as exc:  # whatever escapes the command line's own handling: one line, an error status
        print(f"wmr-hil bench: fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for s in saved:
            os.close(s)
    return int(status or 0)


def serve(inp=None, out=None) -> int:
    """Run the cases read from ``inp`` (default: standard input) until its end."""
    import tools.bench.run  # noqa: F401  (imported once here, not in every case)
    from tools.bench.commands import main
    from tools.bench.launch import fork_children

    # each lockstep case's plant and firmware: forked from here, their code imported once
    fork_children(main if os.environ.get(FORK_ENV, "1") != "0" else None)

    inp = inp or sys.stdin
    out = out or os.fdopen(os.dup(1), "w", encoding="utf-8")
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # between cases nothing writes to the result channel but this loop
    os.close(devnull)
    for line in inp:
        if not line.strip():
            continue
        req = json.loads(line)
        status = _run_case(main, list(req["argv"]), req["log"])
        pending = signal.sigpending() & set(STOP_SIGNALS)
        out.write(json.dumps({"exit_status": status}) + "\n")
        out.flush()
        if status >= 128 or pending:
            return status if status >= 128 else 128 + min(pending).value
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # cmd_bench held them; between cases they end us
    return 0


if __name__ == "__main__":
    from tools.command import without_unused_backends

    without_unused_backends()   # it runs benches only (their forked plant and firmware inherit this)
    set_parent_death_signal(signal.SIGTERM)
    sys.exit(serve())
