"""The bench on real SocketCAN (vcan0), with tools no one here wrote: candump and cansend.

Runs where vcan0 exists — directly on such a host, or inside the VM of tools/bench/vm_run.sh on kernels
without CAN (.ci/run does that). Python in the VM runs several times slower: functional checks
only, no timing assertions.
"""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bus.transport import socketcan_problem
from tools.bench.launch import start_plant, stop, summary_of

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(socketcan_problem("vcan0") is not None, reason="no vcan0 (tools/bench/vm_run.sh)")]
SOCKETCAN = ["--transport", "socketcan", "--channel", "vcan0"]


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def bench(tmp: Path, *extra: str) -> tuple[subprocess.CompletedProcess, dict]:
    r = cli("bench", *SOCKETCAN, "--mode", "lockstep", "--rate", "500", "--quiet", "--out", str(tmp),
            "--json", str(tmp / "s.json"), *extra)
    return r, json.loads((tmp / "s.json").read_text())


def test_lockstep_bench_on_vcan(tmp_path):
    r, s = bench(tmp_path, "--duration", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert s["transport"] == "socketcan on vcan0"
    assert s["firmware"]["mode"] == "STOPPED" and s["firmware"]["t"] == pytest.approx(1.0)
    assert s["firmware"]["echo"] == 0          # SocketCAN does not hand a sender its own frames
    assert s["timing"]["tpdo_response_us"]["1"]["n"] >= 500


def test_watchdog_fault_path_on_vcan(tmp_path):
    r, s = bench(tmp_path, "--duration", "2", "--set", "injection.stop_tpdo_node=1",
                 "--set", "injection.stop_tpdo_time_s=0.3")
    assert r.returncode == 1
    assert s["firmware"]["cause"].startswith("drive 1: no TPDO for 22.0 ms")  # 500 Hz: past 20 ms of bench time
    assert {n: d["state"] for n, d in s["plant"]["drives"].items()} == {"1": "SWITCH ON DISABLED",
                                                                        "2": "SWITCH ON DISABLED"}


@pytest.mark.skipif(shutil.which("candump") is None, reason="can-utils not installed")
def test_candump_records_the_bench_and_analyze_reads_it(tmp_path):
    log = tmp_path / "bus.log"
    with open(log, "w") as fh:
        dump = subprocess.Popen(["candump", "-L", "vcan0"], stdout=fh)
        try:
            time.sleep(0.5)
            r, s = bench(tmp_path, "--duration", "1")
        finally:
            dump.send_signal(signal.SIGINT)
            dump.wait(10)
    assert r.returncode == 0, r.stderr
    r = cli("analyze", str(log), "--json", str(tmp_path / "a.json"))
    assert r.returncode == 0, r.stderr
    t = json.loads((tmp_path / "a.json").read_text())["timing"]
    # the SYNC period on the wire, as candump saw it, is the cycle time the bench ran at
    assert t["sync_period_us"]["n"] >= 500
    assert t["sync_period_us"]["p50"] == pytest.approx(s["timing"]["cycle_time_us"]["p50"], rel=0.25)
    assert set(t["tpdo_response_us"]) == {"1", "2"}


@pytest.mark.skipif(shutil.which("cansend") is None, reason="can-utils not installed")
def test_cansend_malformed_frames_are_counted_and_survived(tmp_path):
    plant = start_plant([*SOCKETCAN, "--mode", "lockstep"])
    try:
        for frame in ("201#0F0010", "123#00", "080#010203", "000#01"):    # short RPDO, unknown id, long SYNC, short NMT
            subprocess.run(["cansend", "vcan0", frame], check=True, timeout=30)
        subprocess.run(["cansend", "vcan0", "000#0100"], check=True, timeout=30)   # NMT start: still obeyed
        time.sleep(1.0)
    finally:
        out, err = stop(plant, 60)
    assert plant.returncode == 0, err
    summary = summary_of(out)
    assert summary["unknown_id"] == 1 and summary["malformed"] >= 3
    assert summary["drives"]["1"]["malformed"] == 1 and summary["drives"]["1"]["nmt"] == 5


def test_a_foreign_master_on_vcan_is_judged_from_the_plant_side(tmp_path):
    """The example DUT (canopen on a raw CAN socket, nothing of this project) as the master on vcan0."""
    # the DUT's own start is the VM's slowest step: `import can` imports python-can's MF4 back end
    # (asammdf, pandas) where the [mf4] extra is installed, as in CI, and `import can, canopen` took
    # 34-42 s under the VM's software emulation (0.7 s on the host) — past the 30 s default, with no
    # frame sent yet; the ready timeout here is a safety net, not the claim
    r, s = bench(tmp_path, "--duration", "1", "--dut", "{python} examples/dut_canopen.py",
                 "--set", "dut.ready_timeout_s=400")
    assert r.returncode == 0, r.stdout + r.stderr
    assert s["transport"] == "socketcan on vcan0" and s["judged"] and s["dut"]["exit_status"] == 0
    assert 500 <= s["plant_view"]["cycles"] <= 510
    assert s["plant_view"]["cycles_without_rpdo"] == 0
    assert s["plant_view"]["torque_outside_operation_enabled"] == 0
