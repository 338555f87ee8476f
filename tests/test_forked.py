"""Plant and firmware forked from a campaign's case worker (``tools.bench.forked``) behave as the exec'd
processes do: the same run, the same clean stop on a signal, nothing of the parent inherited but
the code, and an exec where a fork would not be safe.

The worker tests run ``python -m tools.campaign.worker`` itself (a pytest-xdist worker has threads
of its own, so a fork from the test process would never be taken) and look at its children in /proc.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from runlog.reader import read_part

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(not (hasattr(os, "fork") and Path("/proc/self/stat").exists()),
                                reason="needs fork and /proc")


def _bench_argv(out: Path, duration: float, mode: str = "lockstep", quiet: bool = True) -> list[str]:
    return ["bench", "--mode", mode, "--rate", "500", "--duration", str(duration), "--transport", "udp_multicast",
            *(["--quiet"] if quiet else []), "--out", str(out)]


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rfind(")") + 2:].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _cmdline(pid: int) -> bytes:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes()
    except OSError:
        return b""


class Worker:
    """A ``tools.campaign.worker`` process and its JSON-lines protocol."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "tools.campaign.worker"], cwd=ROOT, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)

    def run(self, argv: list[str], log: Path) -> None:
        self.proc.stdin.write(json.dumps({"argv": argv, "log": str(log)}) + "\n")
        self.proc.stdin.flush()

    def answer(self, timeout: float = 120.0) -> dict:
        box: list[str] = []
        t = threading.Thread(target=lambda: box.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(timeout)
        assert box and box[0], f"no answer from the worker: {self.proc.stderr.read() if self.proc.poll() else ''}"
        return json.loads(box[0])

    def children_while_running(self, limit: float = 60.0) -> list[int]:
        """The worker's children once both the plant and the firmware exist."""
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            kids = _children(self.proc.pid)
            if len(kids) >= 2:
                return kids
            time.sleep(0.01)
        raise AssertionError("the case's two processes never appeared")

    def exec_settled(self, kids: list[int], limit: float = 60.0) -> list[bytes]:
        """The command lines of ``kids`` once none of them shows the worker's own any more: a child
        started by ``subprocess`` has its parent's command line from its fork until its exec (a child
        that is gone shows an empty one). A forked child never settles: after ``limit`` (a safety net)
        what was seen is returned, for the caller's assertion to show."""
        own = _cmdline(self.proc.pid)
        deadline = time.monotonic() + limit
        while True:
            cmds = [_cmdline(k) for k in kids]
            if own not in cmds or time.monotonic() > deadline:
                return cmds
            time.sleep(0.01)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


@pytest.fixture
def worker():
    w = Worker()
    yield w
    w.close()


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_a_forked_lockstep_case_is_the_execd_run(worker, tmp_path):
    """Lockstep is deterministic: the case through the worker (forked) and ``wmr-hil bench`` in a
    process of its own (exec'd children) give the same tracking to the last bit."""
    forked, execd = tmp_path / "forked", tmp_path / "execd"
    worker.run(_bench_argv(forked, 2.0), tmp_path / "forked.log")
    kids = worker.children_while_running()
    # forked: the children are images of the worker (its command line), not new interpreters
    assert all(b"tools.campaign.worker" in _cmdline(k) for k in kids if _cmdline(k))
    # their names, once each child has set its own (right after the fork it still has the worker's)
    names: set[str] = set()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and names != {"wmr-plant", "wmr-firmware"}:
        names = set()
        for k in kids:
            try:
                names.add((Path("/proc") / str(k) / "comm").read_text().strip())
            except OSError:
                pass
        time.sleep(0.01)
    assert names == {"wmr-plant", "wmr-firmware"}, names
    assert worker.answer()["exit_status"] == 0, (tmp_path / "forked.log").read_text()
    subprocess.run([sys.executable, "-m", "tools.cli", *_bench_argv(execd, 2.0)], cwd=ROOT, check=True,
                   capture_output=True)
    a, b = _summary(forked), _summary(execd)
    assert a["ok"] and b["ok"]
    assert a["metrics"]["final_error_norm"] == b["metrics"]["final_error_norm"]
    assert a["metrics"]["final_gains"] == b["metrics"]["final_gains"]
    assert a["firmware"]["cycles"] == b["firmware"]["cycles"] > 900
    assert read_part(forked / "run.mcap").complete


def test_sigterm_stops_a_forked_case_cleanly(worker, tmp_path):
    """The campaign's timeout: SIGTERM to the worker's group. The bench stops its forked firmware
    cleanly (zero torque, drives disabled) and both parts are closed and merged."""
    out = tmp_path / "run"
    # not quiet: the bench's progress bar in the case's log says when the firmware is RUNNING (the
    # event the stop waits for; a firmware part that exists, plus 0.5 s, was the bring-up on a
    # loaded host, and a stop there ends the firmware "during the bring-up", not "by signal")
    worker.run(_bench_argv(out, 60.0, quiet=False), tmp_path / "case.log")
    worker.children_while_running()
    deadline = time.monotonic() + 120   # a safety net
    while "RUNNING" not in (tmp_path / "case.log").read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "RUNNING" in (tmp_path / "case.log").read_text(), (tmp_path / "case.log").read_text()
    os.killpg(worker.proc.pid, signal.SIGTERM)
    assert worker.answer()["exit_status"] == 143
    s = _summary(out)
    assert s["stopped_by_signal"] == "SIGTERM" and s["firmware"]["exit_status"] == 0
    assert s["firmware"]["reason"] == "firmware: stopped by signal"
    assert {d["state"] for d in s["plant"]["drives"].values()} == {"SWITCH ON DISABLED"}
    assert s["recovered"] == {}
    for name in ("plant.mcap", "firmware.mcap", "run.mcap"):
        assert read_part(out / name).complete, name
    assert worker.proc.wait(30) == 143  # a case a signal stopped ends the worker, as it would end wmr-hil bench


def test_a_realtime_case_is_not_forked(worker, tmp_path):
    worker.run(_bench_argv(tmp_path / "rt", 0.5, mode="realtime"), tmp_path / "rt.log")
    # the test's view of the processes raced their exec: a child seen between its fork and its exec
    # still had the worker's command line (`campaign worker`); what is claimed is the settled one
    cmds = worker.exec_settled(worker.children_while_running())
    entry = b"tools.bench.commands\x00"
    assert any(entry + b"plant" in c for c in cmds) and any(entry + b"firmware" in c for c in cmds), cmds
    assert worker.answer()["exit_status"] in (0, 1)


SCRIPT = r"""
import json, os, signal, subprocess, sys, time
from tools.bench.commands import main
from tools.bench.forked import ForkedProcess, preload
preload()
marker_r, marker_w = os.pipe()          # must not reach the child
out = {}
p = ForkedProcess(main, "firmware", ["--wait-go", "--transport", "udp_multicast", "--channel", "239.192.91.7",
                                     "--port", "47391", "--duration", "0.1"], stdin=subprocess.PIPE)
deadline = time.monotonic() + 30
targets = {}
while time.monotonic() < deadline:   # until it sleeps waiting for "go": its set-up is done by then
    try:
        stat = open(f"/proc/{p.pid}/stat").read()
        targets = {int(fd): os.readlink(f"/proc/{p.pid}/fd/{fd}") for fd in os.listdir(f"/proc/{p.pid}/fd")}
    except OSError:
        stat, targets = "", {}
    if stat[stat.rfind(")") + 2:][:1] == "S" and targets.get(0, "").startswith("pipe:"):
        break
    time.sleep(0.01)
mine = {os.readlink(f"/proc/self/fd/{fd}") for fd in (marker_r, marker_w)}
out["leaked"] = sorted(t for t in targets.values() if t in mine)
out["std_are_pipes"] = all(targets.get(fd, "").startswith("pipe:") for fd in (0, 1, 2))
out["pgid_is_own"] = os.getpgid(p.pid) == p.pid
p.stdin.close()                          # no "go": the firmware ends without a bring-up
out["rc_no_go"] = p.wait(30)
q = ForkedProcess(main, "plant", ["--scenario", "/nonexistent/scenario.toml"])
out["rc_bad_file"] = q.wait(30)
out["stderr_bad_file"] = q.stderr.read()
k = ForkedProcess(main, "firmware", ["--wait-go", "--transport", "udp_multicast", "--channel", "239.192.91.8",
                                     "--port", "47392"], stdin=subprocess.PIPE)
k.kill()
out["rc_killed"] = k.wait(30)
try:
    k.wait(0.0)
    out["timeout_raises"] = None
except subprocess.TimeoutExpired:
    out["timeout_raises"] = True
print(json.dumps(out))
"""


def test_forked_process_inherits_only_its_streams_and_reports_exit_statuses():
    res = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["leaked"] == [] and got["std_are_pipes"] and got["pgid_is_own"]
    assert got["rc_no_go"] == 0
    assert got["rc_bad_file"] == 2 and "nonexistent" in got["stderr_bad_file"]
    assert got["rc_killed"] == -signal.SIGKILL


def test_with_another_thread_running_the_launcher_execs(tmp_path):
    """A fork copies the calling thread alone; with another running (here: one waiting on an event)
    the launcher starts new interpreters instead, and the run is the same."""
    from tools.bench.commands import main
    from tools.bench.launch import Pair, fork_children

    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    fork_children(main)
    try:
        with Pair(tmp_path, mode="lockstep", duration=0.3, rate=500) as pair:
            assert isinstance(pair.plant, subprocess.Popen) and isinstance(pair.firmware, subprocess.Popen)
            pair.wait(60)
        assert pair.result.firmware_status == 0 and pair.result.firmware["cycles"] > 100
    finally:
        fork_children(None)
        stop.set()


@pytest.mark.parametrize("code", ["None", "0", "3", "'bad --rate'", "[1, 2]"])
def test_a_main_inside_a_process_ends_with_the_status_the_interpreter_would_give(code, capsys):
    """``system_exit_status`` (the worker's and the forked child's end of ``main``) against a real
    interpreter ending on the same ``sys.exit``: the same status, the same standard error."""
    from tools.bench.lifetime import system_exit_status

    real = subprocess.run([sys.executable, "-c", f"import sys; sys.exit({code})"], capture_output=True, text=True)
    with pytest.raises(SystemExit) as info:
        sys.exit(eval(code))
    assert system_exit_status(info.value) == real.returncode
    assert capsys.readouterr().err == real.stderr
