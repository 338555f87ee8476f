"""Starting the plant and the firmware as two OS processes that meet on a bus.

One launcher for ``wmr-hil bench``, the integration tests and the benchmarks, so that each waits
for the plant the same way (its ``ready`` line, or its death with its stderr) and never leaves a
process behind.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

from bus.transport import channel_for_run
from tools.runfile import read_topics

ROOT = Path(__file__).resolve().parent.parent
CLI = (sys.executable, "-m", "tools.cli")


class LaunchError(RuntimeError):
    """A process did not start or did not say what it was expected to say."""


def private_channel(run_id: str) -> list[str]:
    """Transport arguments for a udp_multicast group and port of this run alone (hop limit 0)."""
    group, port = channel_for_run(run_id)
    return ["--transport", "udp_multicast", "--channel", group, "--port", str(port)]


def start_plant(args: list[str], stderr=subprocess.PIPE) -> subprocess.Popen:
    """``wmr-hil plant ARGS``, returned once it printed ``ready`` (its bus is open, its drives booted)."""
    plant = subprocess.Popen([*CLI, "plant", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=stderr, text=True)
    while (line := plant.stdout.readline()).strip() != "ready":
        if not line and plant.poll() is not None:
            err = plant.stderr.read().strip() if plant.stderr else ""
            raise LaunchError(f"plant did not start (exit {plant.returncode}): {err}")
    return plant


def start_firmware(args: list[str], **popen_kw) -> subprocess.Popen:
    """``wmr-hil firmware ARGS`` with stdout and stderr piped (text)."""
    return subprocess.Popen([*CLI, "firmware", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **popen_kw)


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


def summary_of(stdout: str) -> dict:
    """The JSON of the ``summary …`` line a plant or firmware process prints at its end."""
    for line in stdout.splitlines():
        if line.startswith("summary "):
            return json.loads(line[len("summary "):])
    raise LaunchError(f"no summary line in {stdout[-500:]!r}")


@dataclass
class PairRun:
    """What a plant + firmware run left: exit status, both summaries, the firmware's stderr, the parts."""

    firmware_status: int
    firmware: dict
    firmware_stderr: str
    plant: dict
    plant_part: Path | None
    firmware_part: Path | None

    def topic(self, part: Path, topic: str) -> list[dict]:
        """Every message of ``topic`` in ``part``, decoded from JSON."""
        return read_topics(part, {topic})[0].get(topic, [])


def run_pair(tmp: Path | None, *overrides: str, duration: float = 2.0, mode: str = "lockstep",
             stop_after: float | None = None, timeout: float = 120.0, rate: float = 1000.0) -> PairRun:
    """Plant and firmware on a private channel for ``duration`` s of trajectory; ``--set`` ``overrides``.

    ``tmp``: where the two MCAP parts go (None: no logging). ``stop_after``: SIGTERM the firmware
    after that many wall-clock seconds. Both processes are gone when this returns, whatever failed.
    """
    common = [*private_channel(f"pair-{uuid.uuid4()}"), "--mode", mode, *[a for o in overrides for a in ("--set", o)]]
    plant_part = fw_part = None
    if tmp is not None:
        plant_part, fw_part = tmp / "plant.mcap", tmp / "firmware.mcap"
    plant = start_plant([*common, *(["--out", str(plant_part)] if plant_part else [])])
    fw = None
    try:
        fw = start_firmware([*common, "--rate", str(rate), "--duration", str(duration),
                             *(["--out", str(fw_part)] if fw_part else [])])
        if stop_after is not None:
            try:
                fw.wait(stop_after)
            except subprocess.TimeoutExpired:
                fw.send_signal(signal.SIGTERM)
        out, err = fw.communicate(timeout=timeout)
    finally:
        p_out, _ = stop(plant)
        if fw is not None and fw.poll() is None:
            stop(fw, 5)
    return PairRun(fw.returncode, summary_of(out), err, summary_of(p_out), plant_part, fw_part)
