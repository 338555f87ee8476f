"""Mutation testing of the modules whose bugs matter most (issue 14), with mutmut 3.

Per module: a scratch copy of the source tree (``git ls-files`` of ``--source``), a ``setup.cfg``
that makes mutmut mutate that one module and run the test files listed for it, then ``mutmut run``
under a time limit. Reports killed / survived / no tests / timeout per module and the score
(killed + timeout) / (all − skipped), and the names of the survivors (``mutmut show NAME`` in the
scratch copy gives the diff). mutmut maps tests to functions by running them once in process: a
test that only starts another process (the integration tests) kills no mutant, so the score says
what the in-process tests catch.

Why mutmut: maintained, mutates per function with trampolines so a mutant needs no re-import,
and runs only the tests that call the mutated function — fast enough for a 2-core shared host.

    python benchmarks/mutation_benchmarks.py [--module cia402 drive safety controller]
        [--source DIR] [--timeout S] [--max-children N] [--json FILE]

``--source`` is the tree whose code *and* tests are measured (default: this checkout); for a
"before" figure pass a ``git worktree`` / ``git archive`` of the older commit. CPU-heavy: run
one module at a time in the background (``nice``), note ``uptime``'s load next to the figure.
The per-file score is in ``per_file``; the figures measured and the survivors judged equivalent
(with why) are in ``benchmarks/mutation_notes.md``.
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from report import emit

ROOT = Path(__file__).resolve().parents[1]

# module → (file or package to mutate, test files that exercise it in process); missing test
# files are left out, so the same table measures an older tree
MODULES = {
    "cia402": ("bus/cia402.py", ["tests/test_cia402_drive.py", "tests/test_cia402_master.py",
                                 "tests/test_plant_drives.py", "tests/test_codecs.py"]),
    # test_plant_drives runs the drives in a plant process (it kills no drive mutant in process) and,
    # on a loaded host, its wall-clock SYNC timing can trip the drives' watchdog, which fails
    # mutmut's first (stats) run of all tests: left out
    "drive": ("plant_emulator/drive.py", ["tests/test_cia402_drive.py", "tests/test_cia402_drive_objects.py",
                                          "tests/test_cia402_master.py", "tests/test_drive_watchdogs.py",
                                          "tests/test_drive_reset.py"]),
    "safety": ("firmware_sim/safety.py", ["tests/test_safety_machine.py"]),
    # the controller's unit tests; test_closed_loop (20 s simulations, minutes per surviving mutant)
    # is left out: the score says what the fast tests catch (test_controller_step runs short loops)
    "controller": ("controller/*", ["tests/test_torque_law_lyapunov.py", "tests/test_kinematics.py",
                                    "tests/test_observer.py", "tests/test_gain_tuner.py",
                                    "tests/test_estimation.py", "tests/test_reference.py",
                                    "tests/test_digital_step.py", "tests/test_controller_step.py",
                                    "tests/test_controller_units.py", "tests/test_spline_short_loop.py",
                                    "tests/test_safety_checks_parts.py"]),
}
SOURCE_PACKAGES = ["bus", "controller", "plant_emulator", "firmware_sim", "runlog", "tools"]


def _copy_tree(source: Path, dest: Path) -> None:
    """The tracked files of ``source`` (its git index), or the whole tree when it is no checkout."""
    try:
        files = subprocess.run(["git", "ls-files", "-z"], cwd=source, capture_output=True, check=True
                               ).stdout.decode().split("\0")
    except (subprocess.CalledProcessError, FileNotFoundError):
        shutil.copytree(source, dest, ignore=shutil.ignore_patterns(".venv", "mutants", "out", ".git"),
                        dirs_exist_ok=True)
        return
    for name in filter(None, files):
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if (source / name).is_file():
            shutil.copy2(source / name, target)


def _setup_cfg(target: str, tests: list[str]) -> str:
    lines = ["[mutmut]", "source_paths =", *(f"    {p}" for p in SOURCE_PACKAGES),
             "only_mutate =", f"    {target}", "pytest_add_cli_args_test_selection =",
             *(f"    {t}" for t in tests), "pytest_add_cli_args =", "    -p", "    no:cacheprovider",
             "    -q", "also_copy =", "    scenarios", "    benchmarks", "    docs", ""]
    return "\n".join(lines)


def _per_file(listing: str) -> dict[str, dict]:
    """Killed (incl. timeout) / all but skipped, per source file, from ``mutmut results --all true``
    (lines ``    package.module.x_function__mutmut_N: status``)."""
    files: dict[str, dict] = {}
    for line in listing.splitlines():
        name, _, status = line.strip().rpartition(": ")
        if "__mutmut_" not in name or status == "skipped":
            continue
        module = name.rsplit(".", 1)[0]
        entry = files.setdefault(module, {"killed": 0, "total": 0})
        entry["total"] += 1
        entry["killed"] += status in ("killed", "timeout")
    for entry in files.values():
        entry["score_percent"] = round(entry["killed"] / entry["total"] * 100, 1)
    return dict(sorted(files.items()))


def run_module(name: str, source: Path, timeout_s: float, max_children: int) -> dict:
    target, tests = MODULES[name]
    work = Path(tempfile.mkdtemp(prefix=f"mutmut-{name}-"))
    _copy_tree(source, work)
    tests = [t for t in tests if (work / t).exists()]
    (work / "setup.cfg").write_text(_setup_cfg(target, tests), encoding="utf-8")
    (work / "pyproject.toml").write_text(
        (work / "pyproject.toml").read_text(encoding="utf-8").replace("[tool.mutmut]", "[tool.mutmut_unused]"),
        encoding="utf-8")
    env = {**os.environ, "PATH": f"{Path(_sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "WMR_HIL_HYPOTHESIS_PROFILE": "mutation"}  # 25 examples per property (tests/conftest.py)
    mutmut = [_sys.executable, "-m", "mutmut"]
    t0 = time.monotonic()
    try:
        proc = subprocess.run([*mutmut, "run", "--max-children", str(max_children)], cwd=work, env=env,
                              capture_output=True, text=True, timeout=timeout_s)
        finished, tail = proc.returncode == 0, proc.stdout[-400:] + proc.stderr[-800:]
    except subprocess.TimeoutExpired:
        finished, tail = False, "time limit reached"
    elapsed = time.monotonic() - t0
    subprocess.run([*mutmut, "export-cicd-stats"], cwd=work, env=env, capture_output=True, text=True)
    stats_file = work / "mutants" / "mutmut-cicd-stats.json"
    stats = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    listing = subprocess.run([*mutmut, "results", "--all", "true"], cwd=work, env=env, capture_output=True,
                             text=True).stdout
    survivors = [line.split(":")[0].strip() for line in listing.splitlines() if line.strip().endswith("survived")]
    no_tests = [line.split(":")[0].strip() for line in listing.splitlines() if line.strip().endswith("no tests")]
    if "could not find any test case" in tail:  # mutmut stops: no selected test calls the module
        stats["no_tests"] = stats.get("total", 0)
        finished = True
    tested = stats.get("total", 0) - stats.get("skipped", 0)
    score = (stats.get("killed", 0) + stats.get("timeout", 0)) / tested * 100 if tested else 0.0
    return {"module": name, "target": target, "tests": tests, "finished": finished, "elapsed_s": round(elapsed, 1),
            "score_percent": round(score, 1), **stats, "per_file": _per_file(listing),
            "survivors": survivors, "no_tests_mutants": no_tests,
            "scratch": str(work), "log_tail": "" if finished else tail, "load": os.getloadavg()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--module", nargs="+", choices=sorted(MODULES), default=sorted(MODULES))
    ap.add_argument("--source", type=Path, default=ROOT, help="tree to measure (code and tests)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="time limit per module [s]")
    ap.add_argument("--max-children", type=int, default=1, help="parallel mutants (the host has 2 cores)")
    ap.add_argument("--json")
    args = ap.parse_args()
    results = [run_module(m, args.source.resolve(), args.timeout, args.max_children) for m in args.module]
    emit({"mutation": results}, args.json)


if __name__ == "__main__":
    main()
