"""The layout is the architecture: who may import whom (README, Layout)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"controller", "bus", "plant_emulator", "firmware_sim", "runlog", "tools", "wmr_hil_errors",
            "host_realtime"}
ERRORS = {"wmr_hil_errors"}  # the exception tree's root: importable from everywhere, imports nothing
# the host's real-time requests (SCHED_FIFO, CPU, mlockall, GC off the hot path): both processes ask
# for them and the plant may not import the firmware, so they live apart and import nothing
HOST = {"host_realtime"}
ALLOWED = {
    "wmr_hil_errors": set(),
    "host_realtime": set(),
    "controller": ERRORS,
    "bus": ERRORS,
    "runlog": ERRORS,
    "plant_emulator": {"bus", "runlog"} | HOST | ERRORS,
    "firmware_sim": {"controller", "bus", "runlog"} | HOST | ERRORS,
    "tools": PACKAGES,
}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names & PACKAGES


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_respect_the_layout(package):
    bad = {}
    for path in (ROOT / package).rglob("*.py"):
        extra = imported_packages(path) - ALLOWED[package] - {package}
        if extra:
            bad[str(path.relative_to(ROOT))] = sorted(extra)
    assert bad == {}


def test_the_plant_never_imports_the_controller():
    assert all("controller" not in imported_packages(p) for p in (ROOT / "plant_emulator").rglob("*.py"))


def test_the_plant_launcher_never_imports_the_firmware():
    # tools/plant_cli.py is the plant's process: its real-time requests come from host_realtime
    assert "firmware_sim" not in imported_packages(ROOT / "tools" / "plant_cli.py")
