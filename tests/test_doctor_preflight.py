"""``wmr-hil doctor`` on this host (what it can check without root-only knobs), the rate judgement,
and the refusals of validation before launch (nothing started)."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from bus.bus_time import bus_load, cyclic_schedule
from tools.bench.doctor import host_checks, judge_rates, one_line
from tools.bench.preflight import check_bench
from tools.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parent.parent


def cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_host_checks_agree_with_what_this_process_sees():
    c = host_checks()
    assert c["cpus"]["count"] == len(os.sched_getaffinity(0))
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        can = True
    except OSError:
        can = False
    assert c["can"]["ok"] == can
    # the permission checks undo what they tried
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    line = one_line(c)
    assert line.startswith("host: kernel ") and "\n" not in line and f"{c['cpus']['count']} CPUs" in line


def test_doctor_quick_json(tmp_path):
    r = cli("doctor", "--quick", "--json", str(tmp_path / "d.json"))
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "d.json").read_text())
    assert set(doc["checks"]) == {"can", "preempt_rt", "sched_fifo", "mlockall", "cpus", "softirq"}
    assert "cyclictest" not in doc
    assert "SCHED_FIFO" in r.stdout and "PREEMPT_RT" in r.stdout


def test_doctor_with_cyclictest_when_installed(tmp_path):
    import shutil

    if shutil.which("cyclictest") is None:
        pytest.skip("cyclictest not installed (make bench-deps)")
    r = cli("doctor", "--seconds", "1", "--json", str(tmp_path / "d.json"))
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "d.json").read_text())
    lat = doc["cyclictest"]
    if "error" in lat:   # e.g. no SCHED_FIFO for cyclictest's -p80: said, not crashed
        assert "cyclictest" in r.stdout
        return
    assert lat["loops"] == 1000 and lat["p50"] <= lat["p99"] <= lat["max"]
    assert [x["rate_hz"] for x in doc["rates"]] == [250.0, 500.0, 1000.0, 2000.0]
    assert "this host holds:" in r.stdout


def test_rate_judgement():
    lat = {"p99": 100.0, "max": 3700.0}
    rows = {r["rate_hz"]: r for r in judge_rates(lat, window_ms=5.0)}
    assert rows[1000.0] == {"rate_hz": 1000.0, "holds": True, "tolerance_ms": 5.7, "window_covers": False}
    assert rows[250.0]["tolerance_ms"] == 11.7
    assert rows[2000.0]["holds"] is True        # a quarter of 500 µs is 125 µs ≥ p99
    assert judge_rates({"p99": 130.0, "max": 0.0}, 20.0, (2000.0,))[0]["holds"] is False


def _sc():
    return scenario_from_dict({})


def test_preflight_refuses_a_rate_outside_the_range_naming_the_field():
    with pytest.raises(ValueError, match=r"firmware.rate_hz = 100000.0 is outside the allowed range"):
        check_bench(_sc(), "realtime", 100000, 1.0, 1e6)


def test_preflight_refuses_a_rate_that_does_not_fit_the_bit_rate():
    load = bus_load(cyclic_schedule(4000.0), 125000.0)
    assert load > 1.0
    with pytest.raises(ValueError, match=rf"need {100 * load:.0f} % of --bitrate = 125000 bit/s"):
        check_bench(_sc(), "realtime", 4000, 1.0, 125000)
    assert check_bench(_sc(), "realtime", 1000, 1.0, 1e6).firmware.rate_hz == 1000.0


def test_preflight_refuses_windows_shorter_than_a_period():
    with pytest.raises(ValueError, match=r"firmware\.tpdo_loss_ms = 0\.5 is shorter than one period"):
        check_bench(scenario_from_dict({"firmware": {"tpdo_loss_ms": 0.5}}), "realtime", 1000, 1.0, 1e6)
    with pytest.raises(ValueError, match=r"firmware\.rpdo_watchdog_ms = 600 is 300 periods"):
        check_bench(scenario_from_dict({"firmware": {"rpdo_watchdog_ms": 600.0}}), "realtime", 500, 1.0, 1e6)


def test_bench_refuses_before_anything_starts(tmp_path):
    r = cli("bench", "--mode", "realtime", "--rate", "100000", "--out", str(tmp_path / "run"))
    assert r.returncode == 2
    assert r.stderr.strip() == ("wmr-hil bench: firmware.rate_hz = 100000.0 is outside the allowed range "
                                "[1.0, 5000.0]")
    assert not (tmp_path / "run").exists()   # no process started, no output directory made
    assert "bench: " not in r.stdout
