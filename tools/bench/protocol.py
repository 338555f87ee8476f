"""The stdout lines between the launcher (``tools.bench.launch``) and the plant and firmware processes.

Each process writes whole lines on its standard output, flushed at once:

* ``ready`` — the plant: its bus is open and its drives booted; the firmware's bring-up starts
  only after this line (the launcher starts the firmware beside the plant with ``--wait-go``, so
  both start up at once, and writes ``go`` on the firmware's standard input once the plant is ready;
  end of input instead of ``go``: the firmware ends without a bring-up).
* ``progress T MODE`` — the firmware with ``--progress``: trajectory time ``T`` [s] and the
  firmware's safety mode, about every 0.25 s of wall time.
* ``enabled T`` — the plant, once: the first SYNC at which every drive was in OPERATION ENABLED
  (a master's time zero), at physics time ``T`` [s]; then ``time T`` about every 0.25 s of wall
  time: the physics time reached (a device under test's run ends by it).
* ``summary JSON`` — both, once, at their end: the process's own summary document.

Any other line is free text (kept by the launcher, shown to no one unless asked).
"""

from __future__ import annotations

import json
import sys
from typing import Any

READY = "ready"
GO = "go"
PROGRESS = "progress"
SUMMARY = "summary"
ENABLED = "enabled"
PLANT_TIME = "time"


def say_ready(out=None) -> None:
    """The plant is on the bus (its drives booted)."""
    print(READY, file=out or sys.stdout, flush=True)


def wait_for_go(inp=None) -> bool:
    """The firmware with ``--wait-go``: block until the launcher's ``go`` line (True) or the end of
    standard input (False: the plant did not start, or the launcher stopped or died)."""
    while True:
        line = (inp or sys.stdin).readline()
        if not line:
            return False
        if line.strip() == GO:
            return True


def say_progress(t: float, mode: str, out=None) -> None:
    """Trajectory time ``t`` [s] and the firmware's mode."""
    print(f"{PROGRESS} {t:.3f} {mode}", file=out or sys.stdout, flush=True)


def say_plant_time(kind: str, t: float, out=None) -> None:
    """The plant's ``enabled T`` or ``time T`` (``kind``: :data:`ENABLED` or :data:`PLANT_TIME`)."""
    print(f"{kind} {t:.6f}", file=out or sys.stdout, flush=True)


def say_summary(doc: dict, out=None) -> None:
    """The process's summary document, its last protocol line."""
    print(f"{SUMMARY} {json.dumps(doc)}", file=out or sys.stdout, flush=True)


def parse_line(line: str) -> tuple[str, Any]:
    """``(kind, value)`` of one stdout line: ``("ready", None)``, ``("progress", (t, mode))``,
    ``("enabled", t)``, ``("time", t)``, ``("summary", dict)`` or ``("text", line)`` for anything
    else (a malformed protocol line too)."""
    line = line.strip()
    if line == READY:
        return READY, None
    try:
        if line.startswith(PROGRESS + " "):
            _, t, mode = line.split(" ", 2)
            return PROGRESS, (float(t), mode)
        for kind in (ENABLED, PLANT_TIME):
            if line.startswith(kind + " "):
                return kind, float(line[len(kind) + 1:])
        if line.startswith(SUMMARY + " "):
            return SUMMARY, json.loads(line[len(SUMMARY) + 1:])
    except ValueError:
        pass
    return "text", line


def summary_of(stdout: str) -> dict | None:
    """The document of the ``summary`` line in a process's whole stdout (None if it printed none)."""
    for line in stdout.splitlines():
        kind, value = parse_line(line)
        if kind == SUMMARY:
            return value
    return None
