"""What a real-time Linux process asks of its host: SCHED_FIFO, a CPU of its own, locked memory,
and no garbage collector on the hot path. Each request is reported as granted or refused, never fatal.

Both processes ask: the firmware (``firmware_sim/firmware.py``) and the plant, whose emulated drives
stand for drive firmware (``tools/bench/plant.py``). It is a package of its own, importing nothing of
the project, because the plant may not import the firmware and the processes may not import
``tools/``; ``tests/test_layout.py`` lets the plant, the firmware and the tools import it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource

MCL_CURRENT, MCL_FUTURE = 1, 2


AUTO_CPU = -2
ROLES = ("firmware", "plant")


def auto_cpu(role: str) -> int | None:
    """The CPU of ``role`` when pinning is automatic: the firmware the last CPU this process may run
    on, the plant the one before it; None with fewer than two (pinning both to one CPU helps nothing)."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    return cpus[-1] if role == "firmware" else cpus[-2]


def request_realtime(priority: int, cpu: int, lock_memory: bool, role: str = "firmware") -> dict[str, str]:
    """Ask for each; returns {what: "granted …" | "refused: …" | "not asked"}. ``cpu`` AUTO_CPU:
    ``auto_cpu(role)``, and only once SCHED_FIFO is granted (without it, a pinned process cannot
    move away from a CPU the rest of the host keeps busy)."""
    out: dict[str, str] = {}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            out["sched_fifo"] = f"granted (priority {priority})"
        except (PermissionError, OSError) as exc:
            out["sched_fifo"] = f"refused: {exc.strerror or exc}"
    else:
        out["sched_fifo"] = "not asked"
    if cpu == AUTO_CPU:
        pick = auto_cpu(role)
        if pick is None:
            out["cpu"] = "not pinned (fewer than 2 CPUs)"
            cpu = -1
        elif not out["sched_fifo"].startswith("granted"):
            out["cpu"] = "not pinned (no SCHED_FIFO)"
            cpu = -1
        else:
            cpu = pick
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
            out["cpu"] = f"granted (CPU {cpu})"
        except (OSError, ValueError) as exc:
            out["cpu"] = f"refused: {exc}"
    elif "cpu" not in out:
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


def cpu_seconds() -> dict[str, float]:
    """CPU time this process has used so far [s], in user space and in the kernel (a forked child
    counts from its fork)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return {"user": round(r.ru_utime, 4), "system": round(r.ru_stime, 4)}
