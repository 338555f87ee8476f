"""What a real-time Linux process asks for: SCHED_FIFO, a CPU of its own, locked memory, and no
garbage collector on the hot path. Each request is reported as granted or refused, never fatal."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os

MCL_CURRENT, MCL_FUTURE = 1, 2


def request_realtime(priority: int, cpu: int, lock_memory: bool) -> dict[str, str]:
    """Ask for each; returns {what: "granted …" | "refused: …" | "not asked"}."""
    out: dict[str, str] = {}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            out["sched_fifo"] = f"granted (priority {priority})"
        except (PermissionError, OSError) as exc:
            out["sched_fifo"] = f"refused: {exc.strerror or exc}"
    else:
        out["sched_fifo"] = "not asked"
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
            out["cpu"] = f"granted (CPU {cpu})"
        except (OSError, ValueError) as exc:
            out["cpu"] = f"refused: {exc}"
    else:
        out["cpu"] = "not asked"
    if lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            out["mlockall"] = "granted"
        else:
            out["mlockall"] = f"refused: {os.strerror(ctypes.get_errno())}"
    else:
        out["mlockall"] = "not asked"
    return out


def gc_off_hot_path() -> None:
    """Collect once, freeze what survives (start-up objects), and stop automatic collection;
    the cyclic loop allocates little and ``gc.collect`` is run again only at shut-down."""
    gc.collect()
    gc.freeze()
    gc.disable()


def gc_restore() -> None:
    gc.enable()
    gc.unfreeze()
