"""Stopping a run the ways users and process managers stop things (issue 17).

Each test asserts on processes (a scan of /proc for the run id, every process of a run carries
it on its command line) and on files (the MCAP parts and run.mcap read back), never on speed:
where a stated time bounds a wait, the wait allows ``LOAD_ALLOWANCE`` times it on a loaded host
and the measured time is printed (``pytest -s``) for the report.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from runlog.reader import read_part, read_topics
from tools.bench.lifetime import PARENT_STOP_S

ROOT = Path(__file__).resolve().parent.parent
LOAD_ALLOWANCE = 3.0
pytestmark = pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")


def processes_of(run_id: str) -> list[int]:
    """Pids of the processes whose command line names ``run_id`` (this test's own excepted)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if run_id.encode() in (entry / "cmdline").read_bytes():
                found.append(int(entry.name))
        except OSError:  # ended while we looked
            continue
    return found


def wait_until(cond, limit: float, step: float = 0.05) -> float | None:
    """Seconds until ``cond()`` held, or None if it did not within ``limit`` s."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        if cond():
            return time.monotonic() - t0
        time.sleep(step)
    return None


class Bench:
    """``wmr-hil bench`` in lockstep, its stdout's first line (the run id) and its stderr (the progress bar) read."""

    def __init__(self, out: Path, duration: float = 30.0) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--rate", "500", "--duration",
             str(duration), "--transport", "udp_multicast", "--out", str(out)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        line = self.proc.stdout.readline().decode()
        assert line.startswith("bench: "), line + self.proc.stderr.read().decode()
        self.run_id = line.rsplit(" run ", 1)[1].strip()
        self.err = b""
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read_err(self) -> None:
        while chunk := os.read(self.proc.stderr.fileno(), 4096):
            self.err += chunk

    def wait_for(self, text: str, limit: float = 60.0) -> None:
        assert wait_until(lambda: text.encode() in self.err, limit) is not None, self.err[-2000:]

    def finish(self, limit: float = 120.0) -> tuple[int, dict]:
        self.proc.stdout.read()
        rc = self.proc.wait(limit)
        return rc, json.loads((self.out / "summary.json").read_text())


def assert_run_readable(out: Path, *parts: str) -> dict:
    """run.mcap and the named parts read back complete; returns the merge report's parts."""
    run = read_part(out / "run.mcap")
    assert run.complete, run.error
    for name in parts:
        part = read_part(out / name)
        assert part.complete, f"{name}: {part.error}"
    return run


def test_sigterm_mid_run_is_a_clean_stop(tmp_path):
    b = Bench(tmp_path)
    b.wait_for("RUNNING")
    b.proc.send_signal(signal.SIGTERM)
    rc, s = b.finish()
    assert rc == 128 + signal.SIGTERM == 143
    assert s["stopped_by_signal"] == "SIGTERM" and s["interrupted"] and not s["ok"] and not s["escalated"]
    assert s["firmware"]["exit_status"] == 0 and s["firmware"]["reason"] == "firmware: stopped by signal"
    assert {n: d["state"] for n, d in s["plant"]["drives"].items()} == {"1": "SWITCH ON DISABLED",
                                                                        "2": "SWITCH ON DISABLED"}
    assert s["recovered"] == {}
    assert_run_readable(tmp_path, "plant.mcap", "firmware.mcap")
    topics, _ = read_topics(tmp_path / "run.mcap", {"/firmware/log", "/can/frames"})
    assert any("stop requested" in r["message"] for r in topics["/firmware/log"])
    # the last torques the firmware sent: zero for both drives
    rpdo = [f for f in topics["/can/frames"] if f["source"] == "firmware" and f["direction"] == "tx"
            and f["id"] in (0x201, 0x202)]
    last = {f["id"]: bytes(f["data"]) for f in rpdo}
    assert set(last) == {0x201, 0x202}
    assert all(int.from_bytes(d[2:4], "little", signed=True) == 0 for d in last.values())
    assert processes_of(b.run_id) == []


@pytest.mark.parametrize("stage, sig", [(1, signal.SIGHUP), (2, signal.SIGTERM)], ids=["plant-starting",
                                                                                      "firmware-starting"])
def test_signal_during_bring_up_is_a_clean_stop(tmp_path, stage, sig):
    """``stage``: how many processes of the run exist when the signal comes (1: the plant is starting,
    2: the firmware is starting or bringing the drives up)."""
    b = Bench(tmp_path)
    assert wait_until(lambda: len(processes_of(b.run_id)) >= stage, 60) is not None
    b.proc.send_signal(sig)
    rc, s = b.finish()
    assert rc == 128 + sig
    assert s["stopped_by_signal"] == sig.name
    assert s["plant"]["exit_status"] == 0
    assert s["plant"].get("drives", {}).get("1", {}).get("state") != "OPERATION ENABLED"
    assert s["firmware"]["exit_status"] in (None, 0)      # never started, or stopped cleanly
    assert "plant.mcap" in s["parts"]
    assert_run_readable(tmp_path, "plant.mcap")
    assert processes_of(b.run_id) == []


def firmware_of(run_id: str) -> int:
    """The pid of the run's firmware process (``tools.bench.commands firmware ...``)."""
    for pid in processes_of(run_id):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"tools.bench.commands" in argv and b"firmware" in argv:
            return pid
    raise AssertionError(f"no firmware process of {run_id}")


def test_second_signal_stops_at_once_and_still_merges(tmp_path):
    """The firmware is held (SIGSTOP) so that the clean stop cannot end before the second signal:
    on a loaded host it did, and the second signal found the run over (a flake, not an escalation)."""
    b = Bench(tmp_path)
    b.wait_for("RUNNING")
    firmware = firmware_of(b.run_id)
    os.kill(firmware, signal.SIGSTOP)
    try:
        b.proc.send_signal(signal.SIGINT)
        b.wait_for("stopping cleanly")        # two signals at once would be one (they do not queue)
        b.proc.send_signal(signal.SIGINT)
        rc, s = b.finish()
    finally:
        try:
            os.kill(firmware, signal.SIGCONT)
        except ProcessLookupError:
            pass
    assert rc == 130
    assert s["stopped_by_signal"] == "SIGINT" and s["escalated"]
    assert s["firmware"]["exit_status"] == -signal.SIGKILL   # held: killed after the escalation's grace
    read_part(tmp_path / "run.mcap")          # merged from what could be closed or recovered
    assert processes_of(b.run_id) == []


def test_sigkill_of_the_launcher_leaves_nothing_behind(tmp_path):
    b = Bench(tmp_path)
    b.wait_for("RUNNING")
    children = processes_of(b.run_id)
    assert len(children) == 2
    b.proc.send_signal(signal.SIGKILL)
    b.proc.wait(10)
    took = wait_until(lambda: not processes_of(b.run_id), PARENT_STOP_S * LOAD_ALLOWANCE)
    print(f"\nchildren gone {took} s after SIGKILL of the launcher (stated: {PARENT_STOP_S:g} s)")
    assert took is not None, f"still running: {processes_of(b.run_id)}"
    assert not (tmp_path / "summary.json").exists()
    for name in ("plant.mcap", "firmware.mcap"):   # each child closed its own part
        part = read_part(tmp_path / name)
        assert part.complete, f"{name}: {part.error}"
        assert part.messages


def test_processes_started_alone_follow_their_shell(tmp_path):
    """``wmr-hil plant`` and ``wmr-hil firmware`` started by a shell (no launcher, no
    WMR_HIL_PARENT_PID) that is killed: without their parent watch they would run 30 s
    (``--no-master-timeout 0``, ``--duration 30``)."""
    run_id = f"shell-{uuid.uuid4()}"
    common = f"--transport udp_multicast --run-id {run_id} --mode lockstep"
    cli = f"{sys.executable} -m tools.cli"
    script = (f"{cli} plant {common} --no-master-timeout 0 --out {tmp_path / 'plant.mcap'} >/dev/null 2>&1 & "
              f"sleep 1; {cli} firmware {common} --duration 30 --out {tmp_path / 'firmware.mcap'} >/dev/null 2>&1 & "
              "wait")
    env = {k: v for k, v in os.environ.items() if k != "WMR_HIL_PARENT_PID"}
    shell = subprocess.Popen(["sh", "-c", script], cwd=ROOT, env=env)
    assert wait_until(lambda: len(processes_of(run_id)) >= 3 and (tmp_path / "firmware.mcap").exists(), 60)
    time.sleep(1.0)
    shell.kill()
    shell.wait(10)
    took = wait_until(lambda: not processes_of(run_id), PARENT_STOP_S * LOAD_ALLOWANCE)
    print(f"\nprocesses started alone gone {took} s after SIGKILL of their shell (stated: {PARENT_STOP_S:g} s)")
    assert took is not None, f"still running: {processes_of(run_id)}"
    for name in ("plant.mcap", "firmware.mcap"):
        part = read_part(tmp_path / name)
        assert part.complete, f"{name}: {part.error}"


def test_plant_alone_without_a_master_ends_by_itself(tmp_path):
    run_id = f"alone-{uuid.uuid4()}"
    part = tmp_path / "plant.mcap"
    p = subprocess.run([sys.executable, "-m", "tools.cli", "plant", "--transport", "udp_multicast", "--run-id", run_id,
                        "--mode", "lockstep", "--no-master-timeout", "1", "--out", str(part)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip().splitlines()[-1] == "plant: no master on the bus for 1 s"
    assert p.stdout.splitlines()[-1].startswith("summary ")
    back = read_part(part)
    assert back.complete, back.error
    assert any(md.name == "plant" for md in back.metadata)   # written at its start, read back after its close
    assert processes_of(run_id) == []


def test_no_master_timeout_is_validated():
    p = subprocess.run([sys.executable, "-m", "tools.cli", "plant", "--no-master-timeout", "-1"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "--no-master-timeout must be 0 (never) or in (0, 86400] s" in p.stderr
