"""numpy loaded with one OpenBLAS thread, for the analysis commands (import this module first).

At import numpy's OpenBLAS starts a thread per core, and they spin for a while (on this 2-core
host ~0.1 s of CPU per process) whether or not BLAS is ever called. The log analysis calls no BLAS
routine (integer arithmetic, sorts, searches; no float matrix products), so one thread serves.
The variable is set only while numpy is imported: processes started later inherit the
environment as it was, and a user's own ``OPENBLAS_NUM_THREADS`` is respected. Nothing happens
when numpy is already imported.
"""

from __future__ import annotations

import os
import sys


def import_numpy() -> None:
    if "numpy" in sys.modules:
        return
    old = os.environ.get("OPENBLAS_NUM_THREADS")
    if old is None:
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        import numpy  # noqa: F401
    finally:
        if old is None:
            os.environ.pop("OPENBLAS_NUM_THREADS", None)


import_numpy()
