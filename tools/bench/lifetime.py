"""How a plant or firmware process ends: stop signals, its parent's death, a second signal.

* SIGTERM, SIGINT and SIGHUP set the stop flag; the process loop sees it within a cycle and
  stops cleanly (the firmware: zero torque, drives disabled; both: the MCAP part closed).
* A second stop signal while the process runs (``StopFlag.escalation``) raises ``StopNow``:
  the process stops at once, still closing its MCAP part. Signals while the part is being
  closed are ignored, so a part is never cut by its own process.
* The parent: on Linux ``PR_SET_PDEATHSIG`` (set here, in the child itself) sends SIGTERM the
  moment the parent (the thread that started the child) ends; everywhere a thread checks
  ``getppid()`` every ``PARENT_POLL_S`` = 0.5 s and stops the process the same way when it
  changed. An orphan's stdout and stderr go to /dev/null (no one reads the pipes any more).
  The launcher names itself in ``WMR_HIL_PARENT_PID``; ``getppid()`` is re-checked
  against it right after the prctl, which closes the race of a parent that died before. A
  process whose parent is gone is therefore gone itself within ``PARENT_STOP_S`` = 5 s (the
  clean stop: at most 20 firmware cycles and the part's close) — well under 1 s on an idle host.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
PARENT_ENV = "WMR_HIL_PARENT_PID"
PARENT_POLL_S = 0.5
PARENT_STOP_S = 5.0
PR_SET_PDEATHSIG = 1
PARENT_GONE = "parent exited"


class StopNow(BaseException):
    """Raised by a second stop signal inside ``StopFlag.escalation``: stop at once."""


def system_exit_status(exc: SystemExit) -> int:
    """The exit status the interpreter gives a program that ``exc`` ends: its code when an int, 0 for
    None, else 1 with the code printed on standard error (``sys.exit("message")``). For a ``main``
    run inside a process that goes on (a campaign worker, a forked plant or firmware)."""
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code
    print(exc.code, file=sys.stderr)
    return 1


def set_parent_death_signal(signum: int = signal.SIGTERM) -> bool:
    """Ask the Linux kernel for ``signum`` when the parent ends; False where there is no prctl."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _quiet_stdio() -> None:
    """Standard output and error to /dev/null: with the parent gone nobody reads the pipes, and a
    write would fail (EPIPE) before the MCAP part is closed."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)
    except OSError:
        pass


class StopFlag:
    """Set by a stop signal or the parent's death; the process loops check it every few milliseconds.

    ``signal``: what stopped the process (a signal's name, or ``"parent exited"``)."""

    def __init__(self) -> None:
        self.stop = False
        self.signal: str | None = None
        self._escalate = False
        self._parent: int | None = None
        self.abort_when_orphaned: Callable[[], bool] | None = None

    def __call__(self) -> bool:
        return self.stop

    def request(self, why: str) -> None:
        """A stop; the second one inside ``escalation`` raises StopNow. The parent's death counts once
        (PR_SET_PDEATHSIG and the poll both report it) and raises StopNow at once while
        ``abort_when_orphaned()`` holds (e.g. the firmware's bring-up: nobody waits for it)."""
        if why == PARENT_GONE:
            if self.signal == PARENT_GONE:
                return
            _quiet_stdio()
            if not self.stop:
                self.stop, self.signal = True, why
            if self._escalate and self.abort_when_orphaned is not None and self.abort_when_orphaned():
                self._escalate = False
                raise StopNow(why)
            return
        if self.stop and self._escalate:
            self._escalate = False
            raise StopNow(why)
        if not self.stop:
            self.stop, self.signal = True, why

    def install(self, watch_parent: bool = True) -> None:
        """Handlers for the stop signals (then unblocked: a launcher starts children with them
        blocked), and the parent watch. Call first thing in the process's entry point."""
        def handler(signum, _frame):
            orphaned = self._parent is not None and os.getppid() != self._parent
            self.request(PARENT_GONE if orphaned else signal.Signals(signum).name)

        for s in STOP_SIGNALS:
            signal.signal(s, handler)
        if watch_parent:
            self.watch_parent()
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)

    def watch_parent(self) -> None:
        """PR_SET_PDEATHSIG (Linux) plus a ``getppid()`` check every ``PARENT_POLL_S`` s."""
        named = os.environ.get(PARENT_ENV, "")
        expected = int(named) if named.isdigit() else os.getppid()
        set_parent_death_signal(signal.SIGTERM)
        self._parent = expected
        if os.getppid() != expected:  # the parent died before the prctl took effect
            self.request(PARENT_GONE)
            return
        threading.Thread(target=self._poll_parent, name="parent-watch", daemon=True).start()

    def _poll_parent(self) -> None:
        stopped = threading.Event()
        while not stopped.wait(PARENT_POLL_S):
            if os.getppid() != self._parent:
                os.kill(os.getpid(), signal.SIGTERM)  # the handler (main thread) sees the new parent
                return

    @contextlib.contextmanager
    def escalation(self):
        """Inside: a second stop signal raises StopNow. Outside (e.g. closing the part): ignored."""
        self._escalate = True
        try:
            yield
        finally:
            self._escalate = False


class StopSignal(KeyboardInterrupt):
    """Raised in the main thread by a stop signal inside ``StopSignals``; ``signum`` is the signal's
    number. A KeyboardInterrupt, so every ``except KeyboardInterrupt`` that cleans up for a Ctrl-C
    does the same for SIGTERM and SIGHUP."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopSignals:
    """The stop signals of a driver of many runs (a campaign), as a context manager.

    Inside, the first SIGTERM, SIGINT or SIGHUP raises ``StopSignal`` in the main thread while
    ``armed`` — also when the process was started with one of them ignored (a shell's ``cmd &``
    ignores SIGINT, and a ``kill -INT`` would otherwise not reach it). Every stop signal is
    remembered (``received``: the first one's number) and none raises a second time, so the first
    one's cleanup (stopping the running cases) and, once ``armed`` is set False, the writing of
    the outputs are never cut short. The handlers before are restored on exit (with the signals
    held meanwhile, so none falls between two handlers)."""

    def __init__(self) -> None:
        self.armed = True
        self.received: int | None = None
        self._before: dict[int, object] = {}

    def _handler(self, signum, _frame) -> None:
        if self.received is None:
            self.received = signum
            if self.armed:
                raise StopSignal(signum)

    def __enter__(self) -> StopSignals:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            self._before = {s: signal.signal(s, self._handler) for s in STOP_SIGNALS}
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        return self

    def __exit__(self, *exc) -> bool:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            for s, h in self._before.items():
                signal.signal(s, h)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        return False
