"""A device under test (DUT) in the loop: the plant process and the user's own master program.

``wmr-hil bench --dut 'COMMAND …'`` (or a scenario's ``[dut]``): the plant starts first; once it
is ready (its bus open, its drives booted) the command is started in a process group of its own,
its placeholders filled in and the same values in ``WMR_HIL_*`` variables (:func:`dut_values`).
Time zero is the first SYNC at which the plant had every drive in OPERATION ENABLED (its
``enabled`` line). The run ends when the DUT exits, or once the plant's physics time reaches time
zero + duration (in real time that is wall time; in lockstep the DUT's SYNCs set the pace): then
SIGTERM to the DUT's group, SIGKILL after ``stop_grace_s``. A DUT that has not enabled every drive
within ``ready_timeout_s`` of its start ends the run with that named. The plant is stopped last,
so its MCAP part is always closed and readable; no process of the run is left.

The DUT's standard output and error are kept in ``dut.stdout.log`` / ``dut.stderr.log`` of the
run folder, and as ``/dut/log`` (``foxglove.Log``, one message a line, at the time it was read)
in a part of their own, merged into ``run.mcap`` with the plant's.
"""

from __future__ import annotations

import collections
import csv
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from bus.object_dictionary import EDS_PATH
from controller.reference_config import build_reference
from tools.bench.launch import PLANT_NO_MASTER_S, LaunchError, ProcessLines, resolve_transport, start_process
from tools.scenario import DutConfig, Scenario
from wmr_hil_errors import WmrHilError

ENV_PREFIX = "WMR_HIL_"
PLACEHOLDERS = ("interface", "channel", "port", "rate", "duration", "eds", "nodes", "out", "reference", "initial",
                "python")
STDERR_TAIL_LINES = 20
POLL_S = 0.02


class DutError(WmrHilError, ValueError):
    """A device under test that cannot be started (command not found, a bad placeholder): bad input."""


@dataclass
class DutResult:
    """What a DUT run left; the ``dut`` object of the summary is :meth:`summary`."""

    command: list[str]
    exit_status: int | None = None
    operation_enabled_s: float | None = None   # wall time from the DUT's start to time zero
    stopped_by_bench: bool = False
    killed: bool = False                        # SIGKILL after stop_grace_s: it ignored SIGTERM
    ended: str = ""                             # why the run ended, in words
    error: str | None = None                    # why the run could not be judged (None: it can be)
    stderr_tail: list[str] = field(default_factory=list)
    lines: list[tuple[int, str, str]] = field(default_factory=list)   # (monotonic ns, stream, line)

    def summary(self) -> dict:
        return {"command": self.command, "exit_status": self.exit_status,
                "operation_enabled_s": self.operation_enabled_s, "stopped_by_bench": self.stopped_by_bench,
                "killed": self.killed, "ended": self.ended, "error": self.error,
                "stderr_tail": self.stderr_tail}


def write_reference(scenario: Scenario, rate_hz: float, duration: float, path: Path) -> Path:
    """The scenario's reference as CSV ``t,x,y,theta,v,omega`` at the control rate, t ∈ [0, duration]
    [s, m, m, rad, m/s, rad/s]: the path a DUT is judged against."""
    traj = build_reference(scenario.reference)
    n = round(duration * rate_hz)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(("t", "x", "y", "theta", "v", "omega"))
        for k in range(n + 1):
            t = k / rate_hz
            s = traj.sample(t)
            w.writerow((f"{t:.9g}", f"{s.x:.12g}", f"{s.y:.12g}", f"{s.theta:.12g}", f"{s.v:.12g}",
                        f"{s.omega:.12g}"))
    return path


def dut_values(transport_args: tuple[str, ...], rate_hz: float, duration: float, nodes: tuple[int, ...],
               out_dir: Path, reference: Path, initial: tuple[float, ...], eds: Path = EDS_PATH) -> dict[str, str]:
    """The placeholder values of a run (:data:`PLACEHOLDERS`): the transport as the plant has it;
    ``initial`` the robot's start pose (x, y, θ) [m, m, rad], what a real robot's localisation gives;
    ``python`` this interpreter (a DUT written in Python may want the bench's packages)."""
    args = dict(zip(transport_args[::2], transport_args[1::2]))
    return {"interface": args.get("--transport", ""), "channel": args.get("--channel", ""),
            "port": args.get("--port", ""), "rate": f"{rate_hz:g}", "duration": f"{duration:g}",
            "eds": str(eds), "nodes": ",".join(str(n) for n in nodes), "out": str(out_dir),
            "reference": str(reference), "initial": ",".join(f"{v:g}" for v in initial[:3]),
            "python": sys.executable}


def fill(command: tuple[str, ...] | list[str], values: dict[str, str]) -> list[str]:
    """``command`` with each ``{name}`` of :data:`PLACEHOLDERS` replaced; another ``{…}`` is an error."""
    out = []
    for arg in command:
        try:
            out.append(arg.format_map(values))
        except (KeyError, IndexError, ValueError) as exc:
            raise DutError(f"dut command argument {arg!r}: unknown placeholder {exc} "
                           f"(known: {', '.join('{' + p + '}' for p in PLACEHOLDERS)}; write {{{{ }}}} for a brace)"
                           ) from None
    return out


def resolve_program(argv: list[str], cwd: Path) -> str:
    """The program the DUT command runs, checked before anything starts (a clear error otherwise)."""
    prog = argv[0]
    if os.sep in prog:
        path = (cwd / prog) if not os.path.isabs(prog) else Path(prog)
        if not path.is_file() or not os.access(path, os.X_OK):
            raise DutError(f"dut command not found or not executable: {prog}")
        return str(path)
    found = shutil.which(prog)
    if found is None:
        raise DutError(f"dut command not found: {prog!r} is not on PATH")
    return found


class DutRun:
    """The plant and a DUT on one bus for one run; :meth:`run` returns the plant's ``ProcessLines``
    and the :class:`DutResult`. ``request_stop`` (safe in a signal handler) ends it early."""

    def __init__(self, scenario: Scenario, dut: DutConfig, out_dir: Path, *, mode: str, duration: float,
                 rate_hz: float, transport: str = "auto", channel: str | None = None,
                 can_interface: str = "vcan0", scenario_args: tuple[str, ...] | list[str] = ()) -> None:
        self.scenario, self.dut, self.out_dir = scenario, dut, out_dir
        self.mode, self.duration, self.rate_hz = mode, duration, rate_hz
        self.run_id = f"bench-{uuid.uuid4()}"
        self.transport = resolve_transport(transport, channel, can_interface, self.run_id)
        self.cwd = Path(dut.cwd).resolve() if dut.cwd else Path.cwd()
        if not self.cwd.is_dir():
            raise DutError(f"dut.cwd = {dut.cwd!r} is not a folder")
        out_dir.mkdir(parents=True, exist_ok=True)
        for old in ("plant.mcap", "firmware.mcap", "dut.mcap", "run.mcap"):
            (out_dir / old).unlink(missing_ok=True)
        self.reference = write_reference(scenario, rate_hz, duration, out_dir / "reference.csv")
        eds = Path(scenario.plant.eds) if scenario.plant.eds else EDS_PATH   # the drive the plant emulates
        self.values = dut_values(self.transport.args, rate_hz, duration, scenario.plant.nodes, out_dir.resolve(),
                                 self.reference.resolve(), scenario.initial.pose, eds.resolve())
        self.argv = fill(dut.command, self.values)
        self.program = resolve_program(self.argv, self.cwd)   # before the plant starts
        self.plant_part = out_dir / "plant.mcap"
        # the plant waits for its master longer than the DUT may take to enable the drives
        quiet = max(PLANT_NO_MASTER_S, dut.ready_timeout_s + 5.0)
        self.plant_args = [*scenario_args, "--mode", mode, *self.transport.args, "--run-id", self.run_id,
                           "--no-master-timeout", f"{quiet:g}", "--out", str(self.plant_part)]
        self.result = DutResult(command=self.argv)
        self.stopped_by: str | None = None
        self.plant = self.proc = None
        self.plant_lines: ProcessLines | None = None
        self._threads: list[threading.Thread] = []
        self._tail: collections.deque[str] = collections.deque(maxlen=STDERR_TAIL_LINES)

    # ------------------------------------------------------------------ start and watch
    def _env(self) -> dict[str, str]:
        env = {**os.environ, **{ENV_PREFIX + k.upper(): v for k, v in self.values.items()}, **dict(self.dut.env)}
        env[ENV_PREFIX + "MODE"] = self.mode
        return env

    def _reader(self, stream, name: str, log: Path) -> None:
        with log.open("w", encoding="utf-8") as f:
            for line in stream:
                now = time.monotonic_ns()
                f.write(line)
                f.flush()
                line = line.rstrip("\n")
                if len(self.result.lines) < 200_000:   # a flooding DUT: the files keep everything
                    self.result.lines.append((now, name, line))
                if name == "stderr":
                    self._tail.append(line)

    def _start_dut(self) -> None:
        self.proc = subprocess.Popen([self.program, *self.argv[1:]], cwd=self.cwd, env=self._env(),
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, errors="replace", process_group=0)
        for stream, name in ((self.proc.stdout, "stdout"), (self.proc.stderr, "stderr")):
            t = threading.Thread(target=self._reader, args=(stream, name, self.out_dir / f"dut.{name}.log"),
                                 daemon=True)
            t.start()
            self._threads.append(t)

    def request_stop(self, reason: str = "stop requested") -> None:
        """Only sets a flag: the loop of :meth:`run` stops the DUT and then the plant."""
        if self.stopped_by is None:
            self.stopped_by = reason

    def run(self) -> DutResult:
        res = self.result
        try:
            self.plant = start_process("plant", self.plant_args)
            self.plant_lines = ProcessLines(self.plant)
            while not self.plant_lines.ready.wait(0.1):
                pass
            if not self.plant_lines.got_ready:
                self.plant.wait()
                self.plant_lines.join()
                raise LaunchError(f"plant did not start (exit {self.plant.returncode}): {self.plant_lines.stderr}")
            if self.stopped_by is not None:
                res.ended, res.error = f"stopped ({self.stopped_by}) before the DUT started", "not started"
                return res
            t_start = time.monotonic()
            self._start_dut()
            self._watch(t_start)
        finally:
            self._stop_all()
        return res

    def _watch(self, t_start: float) -> None:
        res, lines = self.result, self.plant_lines
        while True:
            status = self.proc.poll()
            now = time.monotonic()
            if lines.enabled.is_set() and res.operation_enabled_s is None:
                res.operation_enabled_s = now - t_start
            if status is not None:
                if res.operation_enabled_s is None:
                    res.ended = f"the DUT exited with status {status} before every drive was in OPERATION ENABLED"
                    res.error = res.ended
                else:
                    res.ended = f"the DUT exited with status {status}"
                return
            if self.stopped_by is not None:
                res.ended = f"stopped ({self.stopped_by})"
                return
            if self.plant.poll() is not None:
                res.ended = f"the plant ended (exit {self.plant.returncode}): {lines.stderr[-300:]}"
                res.error = res.error or "the plant ended before the run did"
                return
            if res.operation_enabled_s is None and now - t_start >= self.dut.ready_timeout_s:
                res.ended = (f"the DUT did not bring every drive to OPERATION ENABLED within "
                             f"{self.dut.ready_timeout_s:g} s (dut.ready_timeout_s)")
                res.error = res.ended
                return
            if res.operation_enabled_s is not None and self._time_is_up(now, t_start):
                res.ended = f"duration {self.duration:g} s after time zero reached"
                return
            time.sleep(POLL_S)

    def _time_is_up(self, now: float, t_start: float) -> bool:
        lines = self.plant_lines
        if lines.plant_t is not None and lines.enabled_t is not None \
                and lines.plant_t - lines.enabled_t >= self.duration:
            return True
        # real time: wall time is physics time; lockstep: the plant's word, with a wall-time safety net
        # of many times the run (a DUT that stops sending SYNC holds physics time still)
        wall = now - t_start - (self.result.operation_enabled_s or 0.0)
        return wall >= self.duration if self.mode == "realtime" else wall >= 10 * self.duration + 60.0

    # ------------------------------------------------------------------ stop
    def _signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def _stop_all(self) -> None:
        res = self.result
        if self.proc is not None:
            if self.proc.poll() is None:
                res.stopped_by_bench = True
                self._signal_group(signal.SIGTERM)
                try:
                    self.proc.wait(self.dut.stop_grace_s)
                except subprocess.TimeoutExpired:
                    res.killed = True
                    self._signal_group(signal.SIGKILL)
                    self.proc.wait()
            self._signal_group(signal.SIGKILL)   # what the DUT left of its group (children that outlive it)
            res.exit_status = self.proc.returncode
            for t in self._threads:
                t.join(5.0)
            res.stderr_tail = list(self._tail)
        if self.plant is not None:
            if self.plant.poll() is None:
                self.plant.send_signal(signal.SIGTERM)
                try:
                    self.plant.wait(30.0)
                except subprocess.TimeoutExpired:
                    self.plant.kill()
                    self.plant.wait()
            if self.plant_lines is not None:
                self.plant_lines.join()
            for s in (self.plant.stdout, self.plant.stderr):
                if s is not None:
                    s.close()
