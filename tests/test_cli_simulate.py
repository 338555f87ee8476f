"""``wmr-hil simulate`` as a user runs it: a real subprocess."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_simulate_json_and_plots(tmp_path):
    out = tmp_path / "m.json"
    r = run("simulate", "--scenario", "scenarios/paper.toml", "--duration", "4", "--json", str(out),
            "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    assert "paper [digital]" in r.stdout
    doc = json.loads(out.read_text())
    m = doc["metrics"]
    for key in ("iae", "final_error_norm", "rms_error_tail", "settling_time_s", "max_abs_torque_nm",
                "final_gains", "observer_rms_vs_delta"):
        assert key in m
    assert len(m["iae"]) == 3 and len(m["final_gains"]) == 3 and len(m["observer_rms_vs_delta"]) == 2
    assert m["settling_time_s"] < 4.0
    pngs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert pngs == ["fig3_trajectory.png", "fig4_posture_error.png", "fig5_gains.png", "fig6_disturbance.png"]
    assert all((tmp_path / "plots" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_bad_scenario_is_refused_before_running(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nk5 = -3\n")
    out = tmp_path / "m.json"
    r = run("simulate", "--scenario", str(bad), "--json", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "wmr-hil simulate: controller.k5 = -3 is outside the allowed range [0.0, 10000.0]"]
    assert not out.exists()


def test_unknown_variant(tmp_path):
    r = run("simulate", "--variant", "turbo")
    assert r.returncode == 2 and "unknown variant 'turbo'" in r.stderr
