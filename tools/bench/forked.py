"""Plant and firmware processes forked from a process that has imported them already.

A new ``python -m tools.bench.commands plant`` spends 0.3–0.5 s of CPU before its first frame: the
interpreter's start and the imports of numpy, python-can, mcap and the project. A campaign runs
hundreds of cases, each starting a plant and a firmware at once — two start-ups that together keep
both CPUs of a small host busy, the most expensive part of a short case. A campaign's case worker
(``tools.campaign.worker``) therefore imports both processes' code once (``preload``) and forks
each case's plant and firmware from itself, as Android's zygote or ``multiprocessing``'s forkserver
do. The child then runs exactly what ``python -m tools.bench.commands COMMAND ARGS`` runs, with what the exec'd
process would have: its own process group, the stop signals blocked until its handlers are in,
default signal dispositions, fresh standard streams on the launcher's pipes, no other inherited
file descriptor, ``WMR_HIL_PARENT_PID`` naming the launcher, and an end by ``os._exit`` (a forked
child must never return into its parent's code or run its parent's exit handlers). Its command
line is still its parent's; its name (``/proc/PID/comm``, what ``ps -o comm`` and ``top`` show) is
``wmr-plant`` or ``wmr-firmware``.

``ForkedProcess`` is the part of ``subprocess.Popen`` the launcher uses (``pid``, ``stdin``,
``stdout``, ``stderr``, ``poll``, ``wait``, ``returncode``, ``send_signal``, ``kill``). The firmware a
real drive runs against is still the standalone program: forking only changes how a bench starts it.
"""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence

from tools.bench.lifetime import PARENT_ENV, STOP_SIGNALS, system_exit_status

PR_SET_NAME = 15
PRELOADED = ("tools.bench.plant", "tools.bench.firmware")


def preload() -> None:
    """Import everything a plant and a firmware process import before their first frame."""
    import importlib

    for name in PRELOADED:
        importlib.import_module(name)


def can_fork() -> bool:
    """Forking is safe here: a POSIX host, and this thread is the only one (a fork copies only the
    calling thread; a lock another thread holds would stay held in the child for ever)."""
    return hasattr(os, "fork") and threading.active_count() == 1


class ForkedProcess:
    """``main([command, *args])`` in a forked child (``main``: the entry an exec'd process would run,
    ``tools.bench.commands.main``), with piped text stdout and stderr; ``stdin``: ``subprocess.PIPE``
    for a pipe to write to, else the child reads /dev/null."""

    def __init__(self, main: Callable[[list[str]], int], command: str, args: Sequence[str], stdin=None) -> None:
        self.args = ["tools.bench.commands", command, *args]
        self.returncode: int | None = None
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        in_r, in_w = os.pipe() if stdin == subprocess.PIPE else (os.open(os.devnull, os.O_RDONLY), -1)
        for stream in (sys.stdout, sys.stderr):
            stream.flush()  # else the child would write the parent's buffered text again
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:
            _child(main, self.args, in_r, out_w, err_w, parent)  # never returns
        self.pid = pid
        for fd in (in_r, out_w, err_w):
            os.close(fd)
        self.stdin = open(in_w, "w", encoding="utf-8") if in_w >= 0 else None
        self.stdout = open(out_r, encoding="utf-8", errors="replace")
        self.stderr = open(err_r, encoding="utf-8", errors="replace")
        try:
            self._pidfd: int | None = os.pidfd_open(pid)
        except (AttributeError, OSError):  # before Linux 5.3: wait() polls
            self._pidfd = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its status is lost
                pid, status = self.pid, 255 << 8
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                self._close_pidfd()
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """The exit status once the child ended; raises ``subprocess.TimeoutExpired`` after ``timeout`` s."""
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            if self._pidfd is not None:
                select.select([self._pidfd], [], [], left)
            else:
                time.sleep(0.005 if left is None else min(0.005, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def _close_pidfd(self) -> None:
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None

    def __del__(self) -> None:
        self._close_pidfd()


def _child(main: Callable[[list[str]], int], argv: list[str], in_fd: int, out_fd: int, err_fd: int,
           parent: int) -> None:
    """The forked child: set up as an exec'd ``python -m tools.bench.commands`` would be, run, ``os._exit``."""
    status = 70  # EX_SOFTWARE: the set-up itself failed
    try:
        gc.freeze()  # the parent's objects: never traversed (nor their pages copied) by this child's collector
        os.setpgid(0, 0)
        _set_name(f"wmr-{argv[1]}")
        for fd, target in ((in_fd, 0), (out_fd, 1), (err_fd, 2)):
            os.dup2(fd, target)
        os.closerange(3, _max_fd())
        sys.stdin = open(0, encoding="utf-8", closefd=False)
        sys.stdout = open(1, "w", encoding="utf-8", closefd=False)
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False, buffering=1)
        for s in STOP_SIGNALS:
            signal.signal(s, signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL)
        for s in (signal.SIGCHLD, signal.SIGALRM, signal.SIGUSR1, signal.SIGUSR2):
            signal.signal(s, signal.SIG_DFL)
        os.environ[PARENT_ENV] = str(parent)
        sys.argv = list(argv)
        logging.root.handlers.clear()  # the parent's handlers write to its streams; main sets up its own

        status = 1
        try:
            status = int(main(argv[1:]) or 0)
        except SystemExit as exc:
            status = system_exit_status(exc)
        except BaseException:
            traceback.print_exc()
            status = 1
        for t in threading.enumerate():  # what an interpreter's end waits for
            if t is not threading.current_thread() and not t.daemon:
                t.join()
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
    except BaseException:
        try:
            traceback.print_exc()
        except BaseException:
            pass
    finally:
        os._exit(status)


def _set_name(name: str) -> None:
    """The process's name (Linux: 15 bytes of ``/proc/PID/comm``); nothing elsewhere."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)
        except (OSError, AttributeError):
            pass


def _max_fd() -> int:
    try:
        return min(os.sysconf("SC_OPEN_MAX"), 1 << 20)
    except (ValueError, OSError):
        return 4096
