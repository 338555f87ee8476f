"""A CPU of this host for one case at a time: a lease held as an exclusive ``flock``.

Lockstep cases side by side run best on a CPU each (``tools.campaign_exec.slot_cpus`` says why).
Which CPU is free is a question for the host, not for one campaign: two campaigns at once, or the
Ray tasks of one campaign on one node (each in its own worker process), must not both take CPU 0.
A lease is a lock file per CPU in ``$XDG_RUNTIME_DIR`` (else the temporary directory); whoever
holds the lock has the CPU. The kernel drops the lock when its holder dies, so a killed case
never leaves a CPU taken.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def lease_dir() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    return Path(base) / f"wmr-hil-cpus-{os.getuid()}"


@contextmanager
def cpu_lease(cpus: list[int] | None = None):
    """Yield ``[cpu]``, the first of ``cpus`` (default: the CPUs this process may run on) that no
    one else holds, held until the block ends; ``None`` when every one is taken."""
    if cpus is None:
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    folder = lease_dir()
    folder.mkdir(parents=True, exist_ok=True)
    for cpu in cpus:
        fd = os.open(folder / f"{cpu}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        try:
            yield [cpu]
        finally:
            os.close(fd)  # closing the descriptor drops the lock
        return
    yield None
