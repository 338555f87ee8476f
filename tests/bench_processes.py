"""Start the plant and the firmware as two real OS processes on a private multicast channel."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent


def _summary(out: str) -> dict:
    for line in out.splitlines():
        if line.startswith("summary "):
            return json.loads(line[len("summary "):])
    raise AssertionError(f"no summary in {out!r}")


@dataclass
class BenchRun:
    firmware_status: int
    firmware: dict
    firmware_stderr: str
    plant: dict
    plant_part: Path
    firmware_part: Path

    def topic(self, part: Path, topic: str) -> list[dict]:
        with open(part, "rb") as fh:
            return [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def run_bench(tmp: Path, *overrides: str, duration: float = 2.0, mode: str = "lockstep",
              stop_after: float | None = None, timeout: float = 120.0, rate: float = 1000.0) -> BenchRun:
    run_id = f"bench-test-{uuid.uuid4()}"
    sets = [a for o in overrides for a in ("--set", o)]
    common = ["--run-id", run_id, "--transport", "udp_multicast", "--mode", mode, *sets]
    plant_part, fw_part = tmp / "plant.mcap", tmp / "firmware.mcap"
    plant = subprocess.Popen([sys.executable, "-m", "tools.cli", "plant", *common, "--out", str(plant_part)],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while (line := plant.stdout.readline().strip()) != "ready":
            if not line and plant.poll() is not None:
                raise RuntimeError(plant.stderr.read())
        fw = subprocess.Popen([sys.executable, "-m", "tools.cli", "firmware", *common, "--rate", str(rate),
                               "--duration", str(duration),
                               "--out", str(fw_part)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
        if stop_after is not None:
            try:
                fw.wait(stop_after)
            except subprocess.TimeoutExpired:
                fw.send_signal(signal.SIGTERM)
        out, err = fw.communicate(timeout=timeout)
    finally:
        plant.terminate()
        try:
            p_out, _ = plant.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            plant.kill()
            p_out, _ = plant.communicate(timeout=10)
        if "fw" in locals() and fw.poll() is None:
            fw.kill()
            fw.wait(10)
    return BenchRun(fw.returncode, _summary(out), err, _summary(p_out), plant_part, fw_part)
