"""The layout is the architecture: who may import whom (docs/architecture.md)."""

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
    # tools/bench/plant.py is the plant's process: its real-time requests come from host_realtime
    assert "firmware_sim" not in imported_packages(ROOT / "tools" / "bench" / "plant.py")


# The wings of tools/ (tools/__init__.py): which wing may import which, and only the modules a wing
# names as its face to the others (its __init__ docstring says the same). tools.scenario and
# tools.command are shared by every wing; tools.cli, the door, imports them all.
WINGS = {
    "tracking": set(),
    "live": set(),
    "analysis": {"tracking"},
    "judge": {"tracking"},
    "bench": {"tracking", "analysis", "live", "judge"},
    "campaign": {"bench", "tracking", "analysis", "judge"},
}
FACES = {
    "tracking": {"metrics", "simulation", "plots"},
    "live": {"server", "options"},
    "analysis": {"run", "formats.mcap"},
    "bench": {"commands", "launch", "lifetime", "run", "doctor"},
    "judge": {"plant_view", "live"},
}


def _modules() -> dict[str, Path]:
    mods = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def _imports(path: Path, known: set[str]) -> set[str]:
    """The project modules ``path`` imports, at any depth of its code (a function's import too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return found & known


def test_wings_import_only_the_wings_below_them_and_only_their_faces():
    mods = _modules()
    bad = []
    for name, path in mods.items():
        parts = name.split(".")
        if parts[0] != "tools" or len(parts) < 3 or parts[1] not in WINGS:
            continue
        for target in _imports(path, set(mods)):
            t = target.split(".")
            if t[0] != "tools" or len(t) < 2 or t[1] == parts[1] or t[1] in {"scenario", "command"}:
                continue
            if t[1] not in WINGS[parts[1]] or (len(t) > 2 and ".".join(t[2:]) not in FACES[t[1]]):
                bad.append(f"{name} -> {target}")
    assert bad == []


def test_no_import_circle_anywhere():
    mods = _modules()
    graph = {m: {t for t in _imports(p, set(mods)) if t != m} for m, p in mods.items()}
    # Tarjan's strongly connected components: a component of more than one module is a circle
    index, low, stack, on, circles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for m in sorted(graph):
        if m not in index:
            visit(m)
    assert circles == []


def test_every_folder_of_tools_says_what_it_is():
    for init in (ROOT / "tools").rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert "May import" in doc or init.parent == ROOT / "tools", init
        assert len(doc) > 80, init


def test_the_log_formats_import_nothing_of_tools_but_each_other():
    # tools/analysis/formats/__init__.py: a format knows its file, not the analysis
    mods = _modules()
    bad = {}
    for path in (ROOT / "tools" / "analysis" / "formats").glob("*.py"):
        outside = {m for m in _imports(path, set(mods))
                   if m.startswith("tools") and not m.startswith("tools.analysis.formats")}
        if outside:
            bad[path.name] = sorted(outside)
    assert bad == {}
