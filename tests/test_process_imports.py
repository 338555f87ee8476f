"""What the project's processes import at start-up: python-can's ``can.io`` imports its MF4 back end
(asammdf, and with it pandas: 0.5 s of CPU per process here) whenever the ``[mf4]`` extra is
installed. The bench's processes never read or write MF4 and keep it out; ``wmr-hil analyze``,
which reads MF4 logs, still has it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can  # before asammdf (importorskip): asammdf imports can, whose MF4 writer then finds it half imported
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _modules(importtime: str) -> set[str]:
    """The modules named in ``-X importtime`` output (an import refused by ``sys.modules[name] =
    None`` is named too, with no submodule after it)."""
    return {line.rsplit("|", 1)[1].strip() for line in importtime.splitlines()
            if line.startswith("import time:") and "|" in line}


def _loaded(names: set[str], package: str) -> bool:
    """Whether ``package`` was really imported: a submodule of it was."""
    return any(n.startswith(package + ".") for n in names)


@pytest.mark.parametrize("args", [
    ("-m", "tools.bench.commands", "plant", "--help"),
    ("-m", "tools.bench.commands", "firmware", "--help"),
    ("-m", "tools.cli", "bench", "--help"),
], ids=["plant", "firmware", "bench"])
def test_the_bench_processes_import_python_can_without_its_mf4_backend(args):
    pytest.importorskip("asammdf")   # without the extra there is nothing to keep out
    r = subprocess.run([sys.executable, "-X", "importtime", *args], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    names = _modules(r.stderr)
    assert _loaded(names, "can")     # python-can was imported: the check below means something
    assert not _loaded(names, "asammdf") and not _loaded(names, "pandas")


def test_a_campaign_worker_runs_its_cases_without_the_mf4_backend(tmp_path):
    """The worker imports python-can with its first case (here ``bench --help``), whose output,
    the import times included, goes to the case's log."""
    pytest.importorskip("asammdf")
    log = tmp_path / "bench.log"
    case = json.dumps({"argv": ["bench", "--help"], "log": str(log)}) + "\n"
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "tools.campaign.worker"], cwd=ROOT, input=case,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and json.loads(r.stdout) == {"exit_status": 0}, r.stderr[-2000:]
    names = _modules(r.stderr + log.read_text())
    assert _loaded(names, "can")
    assert not _loaded(names, "asammdf") and not _loaded(names, "pandas")


def test_analyze_still_reads_an_mf4_log_as_a_command(tmp_path):
    pytest.importorskip("asammdf")
    path = tmp_path / "bus.mf4"
    writer = can.MF4Writer(str(path))
    for i in range(50):
        writer.on_message_received(can.Message(timestamp=1.0 + i * 1e-3, arbitration_id=0x181, data=bytes(8),
                                               channel=1, is_extended_id=False))
    writer.stop()
    r = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(path)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "50" in r.stdout


@pytest.fixture(scope="module")
def bench_imports(tmp_path_factory):
    """The modules a short lockstep bench's launcher imported, start-up to summary (``-X importtime``)."""
    out = tmp_path_factory.mktemp("bench")
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "tools.cli", "bench", "--mode", "lockstep",
                        "--transport", "udp_multicast", "--duration", "0.3", "--quiet", "--out", str(out),
                        "--json", str(out / "summary.json")],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((out / "summary.json").read_text())["timing"]   # it ran and read its run
    return _modules(r.stderr)


def test_the_bench_reads_its_run_without_importing_pandas(bench_imports):
    """pyarrow imports pandas on its first array wherever pandas is installed; the bench's post-run
    read (pyarrow's JSON reader for the bus trace) runs without it."""
    pytest.importorskip("pandas")
    assert _loaded(bench_imports, "pyarrow")   # the post-run read used pyarrow: the check below means something
    assert not _loaded(bench_imports, "pandas")


def test_a_bench_without_live_imports_the_live_options_only(bench_imports):
    """Without --live the launcher never imports the live view's server (asyncio, the WebSocket code)."""
    assert "tools.live.options" in bench_imports and "tools.live.server" not in bench_imports
