"""The one launcher: the plant and the firmware as two OS processes that meet on a bus.

``wmr-hil bench``, the integration tests and the benchmarks all start a pair through ``Pair``::

    with Pair(out_dir, mode="lockstep", duration=2.0) as pair:
        pair.wait()                 # until the firmware ends (or the plant dies: the firmware is stopped)
    result = pair.result            # PairResult: exit statuses, both summaries, stderr, the parts

``resolve_transport`` turns a transport choice (auto / socketcan / udp_multicast) into the
arguments both processes get, so they cannot disagree. The stdout protocol (``ready``,
``progress``, ``summary``) is in ``tools.bench.protocol``.

Stopping: ``request_stop`` (safe to call from a signal handler) sends SIGTERM to the firmware,
which zeroes the torque and disables the drives; the plant gets SIGTERM once the firmware has
ended. A second ``request_stop`` escalates: SIGTERM to both at once (each closes its MCAP part
and ends), SIGKILL after ``ESCALATE_GRACE_S``. Each stop waits at most ``stop_timeout`` s before
SIGKILL. Both processes are gone when ``stop`` (or the ``with`` block) returns, whatever failed.

The children are started with the stop signals blocked (they unblock them once their handlers
are in, so a stop requested during their start-up is never lost), in their own process group
(a terminal's Ctrl-C reaches the launcher alone, which stops them in order), and with
``WMR_HIL_PARENT_PID`` set: they follow the launcher if it dies (``tools.bench.lifetime``).
Start and stop a pair from one thread that outlives it: on Linux the children get SIGTERM when
the thread that started them ends (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bus.transport import channel_for_run, socketcan_problem
from runlog.reader import read_topics
from tools.bench.lifetime import PARENT_ENV, STOP_SIGNALS
from tools.bench.protocol import ENABLED, GO, PLANT_TIME, PROGRESS, READY, SUMMARY, parse_line, summary_of
from wmr_hil_errors import WmrHilError

ROOT = Path(__file__).resolve().parents[2]
CLI = (sys.executable, "-m", "tools.bench.commands")
ESCALATE_GRACE_S = 5.0  # after a second stop request, SIGKILL whatever has not ended by then
PLANT_NO_MASTER_S = 60.0  # a launched plant's own no-master limit (the launcher stops it long before)

__all__ = [
    "CLI",
    "ESCALATE_GRACE_S",
    "LaunchError",
    "Pair",
    "PairResult",
    "PairRun",
    "ProcessLines",
    "Transport",
    "private_channel",
    "resolve_transport",
    "run_pair",
    "start_firmware",
    "start_plant",
    "start_process",
    "stop",
    "summary_of",
]


class LaunchError(WmrHilError, RuntimeError):
    """A process did not start or did not say what it was expected to say."""


# ----------------------------------------------------------------- the transport both processes get
@dataclass(frozen=True)
class Transport:
    """CLI arguments for both processes and a one-line description of the choice."""

    args: tuple[str, ...]
    description: str


def resolve_transport(kind: str = "auto", channel: str | None = None, can_interface: str = "vcan0",
                      run_id: str = "") -> Transport:
    """``auto``: socketcan on ``channel or can_interface`` if the kernel has it and the interface
    exists, else host-local udp_multicast (hop limit 0) on a group and port derived from ``run_id``.
    Raises LaunchError for a kind that cannot connect two processes."""
    problem = socketcan_problem(channel or can_interface) if kind in ("auto", "socketcan") else None
    if kind == "socketcan" or (kind == "auto" and problem is None):
        ch = channel or can_interface
        return Transport(("--transport", "socketcan", "--channel", ch), f"socketcan on {ch}")
    if kind in ("auto", "udp_multicast"):
        why = f" (auto: {problem})" if kind == "auto" else ""
        group, port = channel_for_run(run_id)
        return Transport(("--transport", "udp_multicast", "--channel", group, "--port", str(port)),
                         f"udp_multicast on {group}:{port}, hop limit 0{why}")
    raise LaunchError(f"transport {kind!r} cannot connect two processes (use auto, socketcan or udp_multicast)")


def lockstep_notice_args(mode: str, run_id: str) -> list[str]:
    """Lockstep: the plant's answer notices to the firmware on a multicast group of this run alone
    (bus/lockstep_notice.py); none in real time."""
    if mode != "lockstep":
        return []
    group, port = channel_for_run(run_id + "/answers")
    return ["--lockstep-notices", f"{group}:{port}"]


def private_channel(run_id: str) -> list[str]:
    """Transport arguments for a udp_multicast group and port of this run alone (hop limit 0)."""
    return list(resolve_transport("udp_multicast", run_id=run_id).args)


# ----------------------------------------------------------------- one process
class ProcessLines:
    """Reads a child's stdout and stderr in threads: protocol lines go to the callbacks, the rest is kept."""

    def __init__(self, proc: subprocess.Popen, on_progress: Callable[[float, str], None] | None = None) -> None:
        self.proc = proc
        self.on_progress = on_progress
        self.ready = threading.Event()  # set at the ready line or at EOF
        self.got_ready = False
        self.summary: dict | None = None
        self.enabled = threading.Event()   # the plant's ``enabled`` line: every drive in OPERATION ENABLED
        self.enabled_t: float | None = None
        self.plant_t: float | None = None  # the physics time the plant said last (``enabled``, ``time``)
        self.text: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=self._out, daemon=True),
                         threading.Thread(target=self._err, daemon=True)]
        for t in self._threads:
            t.start()

    def _out(self) -> None:
        for line in self.proc.stdout:
            kind, value = parse_line(line)
            if kind == READY:
                self.got_ready = True
                self.ready.set()
            elif kind == PROGRESS:
                if self.on_progress is not None:
                    self.on_progress(*value)
            elif kind == ENABLED:
                self.enabled_t = self.plant_t = value
                self.enabled.set()
            elif kind == PLANT_TIME:
                self.plant_t = value
            elif kind == SUMMARY:
                self.summary = value
            else:
                self.text.append(value)
        self.ready.set()  # EOF: whoever waits for ready looks at the exit status

    def _err(self) -> None:
        for line in self.proc.stderr:
            self.err.append(line.rstrip("\n"))

    def join(self, timeout: float = 5.0) -> None:
        for t in self._threads:
            t.join(timeout)

    @property
    def stderr(self) -> str:
        return "\n".join(self.err).strip()


_fork_main: Callable[[list[str]], int] | None = None


def fork_children(main: Callable[[list[str]], int] | None) -> None:
    """Start a lockstep ``Pair``'s processes by forking this process (``tools.bench.forked``) into
    ``main`` (``tools.bench.commands.main``: what an exec'd process runs) instead of a new interpreter
    each; ``None``: new interpreters again. For a process that runs many pairs and has preloaded
    their code (``tools.campaign.worker``). Where forking is not safe (another thread runs) it still
    execs. Real-time pairs always exec: their start-up is small beside their run, and a real-time
    process locks its memory (``mlockall``), which in a fork would be the whole of this process's."""
    global _fork_main
    if main is not None:
        from tools.bench.forked import preload

        preload()
    _fork_main = main


def start_process(command: str, args: Sequence[str], stderr=subprocess.PIPE, stdin=None, may_fork: bool = False):
    """``wmr-hil COMMAND ARGS``: stop signals blocked until the child's handlers are in, own process group.
    A ``subprocess.Popen``, or with ``may_fork`` after ``fork_children`` a ``tools.bench.forked.ForkedProcess``."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        if _fork_main is not None and may_fork and stderr == subprocess.PIPE:  # --live runs threads: no fork
            from tools.bench.forked import ForkedProcess, can_fork

            if can_fork():
                return ForkedProcess(_fork_main, command, args, stdin=stdin)
        env = {**os.environ, PARENT_ENV: str(os.getpid())}
        return subprocess.Popen([*CLI, command, *args], cwd=ROOT, stdin=stdin, stdout=subprocess.PIPE, stderr=stderr,
                                text=True, env=env, process_group=0)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def start_plant(args: Sequence[str], stderr=subprocess.PIPE) -> subprocess.Popen:
    """``wmr-hil plant ARGS`` alone, returned once it printed ``ready`` (its bus is open, its drives booted)."""
    plant = start_process("plant", args, stderr)
    while True:
        line = plant.stdout.readline()
        if parse_line(line)[0] == READY:
            return plant
        if not line:  # EOF: the plant ended
            plant.wait()
            err = plant.stderr.read().strip() if plant.stderr else ""
            raise LaunchError(f"plant did not start (exit {plant.returncode}): {err}")


def start_firmware(args: Sequence[str], stdin=None) -> subprocess.Popen:
    """``wmr-hil firmware ARGS`` alone, stdout and stderr piped (text); ``stdin``: as ``Popen`` takes
    it (``subprocess.PIPE`` for a firmware started with ``--wait-go``, which then waits for ``go``)."""
    return start_process("firmware", args, stdin=stdin)


def stop(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[str, str]:
    """SIGTERM, wait up to ``timeout`` s, then SIGKILL; returns what is left of (stdout, stderr)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
    return out or "", err or ""


# ----------------------------------------------------------------- the pair
@dataclass
class PairResult:
    """What a plant + firmware run left. Statuses are None for a process that never started."""

    run_id: str
    transport: str
    firmware_status: int | None
    firmware: dict
    firmware_stderr: str
    plant_status: int | None
    plant: dict
    plant_stderr: str
    plant_part: Path | None
    firmware_part: Path | None
    wall_time_s: float = 0.0            # the firmware's go (bring-up) to its end
    stopped_by: str | None = None       # what asked for the stop (a signal's name), None if it ran out
    escalated: bool = False             # a second stop request: stopped at once
    plant_died: bool = False            # the plant ended before the firmware (the firmware was stopped)
    plant_text: list[str] = field(default_factory=list)

    def topic(self, part: Path, topic: str) -> list[dict]:
        """Every message of ``topic`` in ``part``, decoded from JSON."""
        return read_topics(part, {topic})[0].get(topic, [])


PairRun = PairResult  # the name the tests used first


class Pair:
    """Plant and firmware on one bus, as a context manager (``__enter__`` starts, ``__exit__`` stops).

    ``out_dir``: where ``plant.mcap`` and ``firmware.mcap`` go (None: no logging). ``duration``:
    trajectory time [s]; ``rate``: control rate [Hz] (None: the scenario's). ``scenario_args``
    go to both processes (``--scenario``, ``--set``), as do ``overrides`` (``SECTION.KEY=VALUE``).
    ``progress(t, mode)`` is called from a reader thread for each ``progress`` line.
    """

    def __init__(self, out_dir: Path | None, *, mode: str = "lockstep", duration: float = 2.0,
                 rate: float | None = None, transport: str = "udp_multicast", channel: str | None = None,
                 can_interface: str = "vcan0", scenario_args: Sequence[str] = (), overrides: Sequence[str] = (),
                 plant_args: Sequence[str] = (), firmware_args: Sequence[str] = (), run_id: str | None = None,
                 progress: Callable[[float, str], None] | None = None, stop_timeout: float = 30.0) -> None:
        self.run_id = run_id or f"pair-{uuid.uuid4()}"
        self.mode = mode
        self.transport = resolve_transport(transport, channel, can_interface, self.run_id)
        self.out_dir = out_dir
        self.plant_part = out_dir / "plant.mcap" if out_dir is not None else None
        self.firmware_part = out_dir / "firmware.mcap" if out_dir is not None else None
        common = [*scenario_args, *[a for o in overrides for a in ("--set", o)], "--mode", mode,
                  *self.transport.args, "--run-id", self.run_id, *lockstep_notice_args(mode, self.run_id)]
        self._plant_args = [*common, "--no-master-timeout", str(PLANT_NO_MASTER_S), *plant_args,
                            *(["--out", str(self.plant_part)] if self.plant_part else [])]
        self._fw_args = [*common, *(["--rate", str(rate)] if rate else []), "--duration", str(duration),
                         "--progress", *firmware_args,
                         *(["--out", str(self.firmware_part)] if self.firmware_part else [])]
        self.progress = progress
        self.stop_timeout = stop_timeout
        self.plant: subprocess.Popen | None = None
        self.firmware: subprocess.Popen | None = None
        self._plant_lines: ProcessLines | None = None
        self._fw_lines: ProcessLines | None = None
        self.stopped_by: str | None = None
        self.escalated = False
        self._kill_at: float | None = None  # monotonic time after which SIGKILL (escalation)
        self._fw_term_sent = False
        self._plant_term_sent = False
        self._plant_died = False
        self._fw_phase = False
        self._t_fw_start = self._t_fw_end = None
        self.result: PairResult | None = None

    def __enter__(self) -> Pair:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

    # ------------------------------------------------------------ start
    def start(self) -> None:
        """Start the plant and the firmware at once (their Python start-ups overlap); the firmware
        waits (``--wait-go``) until the plant said ``ready``, then it is told ``go`` and brings the
        drives up — unless a stop was requested meanwhile, when it is told nothing and ends. Raises
        LaunchError if the plant ends before it is ready."""
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            # a run's folder holds this run's parts only: a part an earlier run left there would be
            # merged as this run's where a process of this one never wrote its own
            for old in (self.plant_part, self.firmware_part, self.out_dir / "run.mcap"):
                if old is not None:
                    old.unlink(missing_ok=True)
        if self.stopped_by is not None:  # asked to stop before anything started
            return
        lockstep = self.mode == "lockstep"
        self.plant = start_process("plant", self._plant_args, may_fork=lockstep)
        self.firmware = start_process("firmware", [*self._fw_args, "--wait-go"], stdin=subprocess.PIPE,
                                      may_fork=lockstep)
        # the readers' threads only now: with threads running, the firmware could not have been forked
        self._plant_lines = ProcessLines(self.plant)
        self._fw_lines = ProcessLines(self.firmware, self.progress)
        while not self._plant_lines.ready.wait(0.1):
            pass
        if not self._plant_lines.got_ready and self.stopped_by is None:
            self._no_go()
            self.plant.wait()
            self._plant_lines.join()
            raise LaunchError(f"plant did not start (exit {self.plant.returncode}): {self._plant_lines.stderr}")
        self._fw_phase = True  # from here a stop request is for the firmware (the plant waits for it)
        if self.stopped_by is not None:
            self._no_go()
            return
        self._t_fw_start = time.monotonic()
        try:
            self.firmware.stdin.write(GO + "\n")
            self.firmware.stdin.close()
        except (BrokenPipeError, OSError, ValueError):  # the firmware ended already: wait() sees its status
            pass
        if self.stopped_by is not None:  # requested while the firmware was being told to go
            self._term_firmware()

    def _no_go(self) -> None:
        """End the waiting firmware without a bring-up: the end of its standard input instead of ``go``."""
        try:
            self.firmware.stdin.close()
        except (BrokenPipeError, OSError, ValueError):
            pass

    # ------------------------------------------------------------ while it runs
    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the firmware has ended (True) or ``timeout`` s passed (False). If the plant
        ends first, the firmware is stopped (SIGTERM) and waited for."""
        end = None if timeout is None else time.monotonic() + timeout
        fw = self.firmware
        while fw is not None and fw.poll() is None:
            if self.plant is not None and self.plant.poll() is not None and not self._fw_term_sent:
                self._plant_died = True
                self._term_firmware()
            if self._kill_at is not None and time.monotonic() >= self._kill_at:
                self._kill_all()
            if end is not None and time.monotonic() >= end:
                return False
            try:
                fw.wait(0.05)
            except subprocess.TimeoutExpired:
                pass
        if self._t_fw_end is None and self._t_fw_start is not None:
            self._t_fw_end = time.monotonic()
        return True

    def request_stop(self, reason: str = "stop requested") -> None:
        """A clean stop (firmware first, then the plant); a second request stops both at once.
        Only sends signals and sets flags: safe in a signal handler."""
        if self.stopped_by is None:
            self.stopped_by = reason
            if not self._fw_phase and self.plant is not None:
                self._term_plant()  # still starting: no drive was enabled
            if self.firmware is not None:
                self._term_firmware()
            return
        if not self.escalated:
            self.escalated = True
            self._kill_at = time.monotonic() + ESCALATE_GRACE_S
            for p in (self.firmware, self.plant):
                if p is not None and p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            self._fw_term_sent = self._plant_term_sent = True

    def _term_firmware(self) -> None:
        """SIGTERM to the firmware, once (a second one would be an escalation)."""
        if not self._fw_term_sent and self.firmware.poll() is None:
            self.firmware.send_signal(signal.SIGTERM)
        self._fw_term_sent = True

    def _term_plant(self) -> None:
        """SIGTERM to the plant, once (a second one would be an escalation)."""
        if not self._plant_term_sent and self.plant.poll() is None:
            self._plant_term_sent = True
            self.plant.send_signal(signal.SIGTERM)

    def _kill_all(self) -> None:
        for p in (self.firmware, self.plant):
            if p is not None and p.poll() is None:
                p.kill()

    def _wait_for(self, proc: subprocess.Popen, timeout: float) -> None:
        end = time.monotonic() + timeout
        while proc.poll() is None:
            now = time.monotonic()
            if now >= end or (self._kill_at is not None and now >= self._kill_at):
                proc.kill()
                proc.wait()
                return
            try:
                proc.wait(0.05)
            except subprocess.TimeoutExpired:
                pass

    # ------------------------------------------------------------ stop
    def stop(self) -> PairResult:
        """Stop what still runs (firmware, then plant) and return the run's result (also ``self.result``)."""
        if self.result is not None:
            return self.result
        if self.firmware is not None:
            if self.firmware.poll() is None:
                self._term_firmware()
                self._wait_for(self.firmware, self.stop_timeout)
            self.wait()
        if self.plant is not None:
            self._term_plant()
            self._wait_for(self.plant, self.stop_timeout)
        for lines in (self._fw_lines, self._plant_lines):
            if lines is not None:
                lines.join()
        fw, pl = self._fw_lines, self._plant_lines
        wall = (self._t_fw_end - self._t_fw_start) if self._t_fw_end and self._t_fw_start else 0.0
        self.result = PairResult(
            run_id=self.run_id, transport=self.transport.description,
            firmware_status=self.firmware.returncode if self.firmware else None,
            firmware=(fw.summary or {}) if fw else {}, firmware_stderr=fw.stderr if fw else "",
            plant_status=self.plant.returncode if self.plant else None,
            plant=(pl.summary or {}) if pl else {}, plant_stderr=pl.stderr if pl else "",
            plant_part=self.plant_part, firmware_part=self.firmware_part, wall_time_s=wall,
            stopped_by=self.stopped_by, escalated=self.escalated, plant_died=self._plant_died,
            plant_text=pl.text if pl else [])
        for p in (self.firmware, self.plant):
            if p is not None:
                for s in (p.stdout, p.stderr):
                    if s is not None:
                        s.close()
        return self.result


def run_pair(tmp: Path | None, *overrides: str, duration: float = 2.0, mode: str = "lockstep",
             stop_after: float | None = None, timeout: float = 120.0, rate: float = 1000.0) -> PairResult:
    """Plant and firmware on a private channel for ``duration`` s of trajectory; ``--set`` ``overrides``.

    ``tmp``: where the two MCAP parts go (None: no logging). ``stop_after``: a clean stop after
    that many wall-clock seconds. Raises LaunchError if the firmware is still running after
    ``timeout`` s (both processes are stopped first) or printed no summary.
    """
    with Pair(tmp, mode=mode, duration=duration, rate=rate, overrides=overrides) as pair:
        if stop_after is not None and not pair.wait(stop_after):
            pair.request_stop("stop_after")
        done = pair.wait(timeout)
    if not done:
        raise LaunchError(f"firmware still running after {timeout:g} s: stopped")
    if not pair.result.firmware:
        raise LaunchError(f"no summary line from the firmware: {pair.result.firmware_stderr[-500:]}")
    return pair.result
