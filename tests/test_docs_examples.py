"""Every code example of README.md and docs/*.md runs, so the pages cannot rot silently.

How a page marks its examples: an HTML comment on the line right before the opening fence.

- ``<!-- runnable writes=PATH,PATH -->`` before a ```` ```sh ```` block: the block runs (``bash -e``)
  and must exit 0, and every PATH (relative to where it ran) must exist afterwards. ``writes=`` may
  be left out only when the block names no output (``--out``, ``-o``, ``--json``, ``--plots``, ``>``).
- ``<!-- runnable as NAME.py -->`` before a ```` ```python ```` block: saved as NAME.py and run with
  pytest when NAME starts with ``test_`` (it may use the ``hil`` fixture), else with python.
- ``<!-- not runnable: WHY -->``: real CAN hardware, root, a VM, a Ray cluster, long benchmarks,
  anything that waits for a person or a viewer. WHY is required.
- ``<!-- file NAME -->`` before any block (a campaign TOML, say): the block is written as NAME for
  the page's examples after it.

Every ``sh``/``bash``/``shell``/``console`` and ``python`` block must carry ``runnable`` or ``not
runnable``; other fences (toml, output) need nothing. The examples of one page run in order in
one temporary directory (a later example may use what an earlier one wrote; running one test
alone runs the page's earlier examples first; an example that repeats another page's word for
word runs once, there), with ``scenarios/`` and ``examples/`` of the checkout linked in,
the checkout on ``PYTHONPATH`` and the interpreter's ``bin`` (``wmr-hil``, ``python``) first on
``PATH``. Durations are shortened as the test runs them: ``--duration S`` and ``--seconds S``
above 1 become 1, so the pages can show the real commands.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"sh", "bash", "shell", "console"}
MARKED = SHELL | {"python"}
# pages another change writes: links to them may point nowhere yet
PENDING_PAGES: set[str] = set()
BLOCK_TIMEOUT_S = 120

FENCE = re.compile(r"^```(\S*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
MARK = re.compile(r"<!--\s*(.*?)\s*-->\s*\Z", re.S)
OUTPUT_FLAG = re.compile(r"(--out\b|(?<!\S)-o\b|--output\b|--json\b|--plots\b|>)")


@dataclass
class Block:
    page: Path
    line: int
    lang: str
    code: str
    mark: str  # the comment before the fence, '' when none

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"

    @property
    def runnable(self) -> bool:
        return self.mark.startswith("runnable")

    @property
    def file_name(self) -> str | None:
        m = re.fullmatch(r"file\s+(\S+)", self.mark)
        return m.group(1) if m else None

    @property
    def writes(self) -> list[str]:
        m = re.search(r"writes=(\S+)", self.mark)
        return [p for p in m.group(1).split(",") if p] if m else []

    @property
    def script_name(self) -> str | None:
        m = re.search(r"runnable as (\S+\.py)", self.mark)
        return m.group(1) if m else None


def blocks(page: Path) -> list[Block]:
    text = page.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n")
        last_line = before.rsplit("\n", 1)[-1]
        mark = MARK.search(last_line)
        out.append(Block(page, text.count("\n", 0, m.start()) + 1, m.group(1).lower(), m.group(2),
                         mark.group(1) if mark else ""))
    return out


ALL = [b for page in PAGES for b in blocks(page)]


def _first_of_each(bs: list[Block]) -> list[Block]:
    """A runnable block that repeats an earlier page's block word for word is that block's test."""
    seen, out = set(), []
    for b in bs:
        if b.runnable and (b.code, b.mark) not in seen:
            seen.add((b.code, b.mark))
            out.append(b)
    return out


RUNNABLE = _first_of_each(ALL)


def shorten(code: str) -> str:
    """``--duration S`` / ``--seconds S`` above 1 become 1 (the test's time, not the page's)."""
    def one(m: re.Match) -> str:
        return f"{m.group(1)} 1" if float(m.group(2)) > 1 else m.group(0)
    return re.sub(r"(--duration|--seconds)[ =](\d+(?:\.\d+)?)", one, code)


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{e.get('PATH', '')}"
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [e.get("PYTHONPATH")])])
    e["MPLBACKEND"] = "Agg"
    e.pop("PYTEST_XDIST_WORKER", None)  # a page's pytest example is a session of its own
    e.pop("PYTEST_ADDOPTS", None)
    return e


def run_block(b: Block, cwd: Path) -> None:
    if b.file_name:
        (cwd / b.file_name).write_text(b.code, encoding="utf-8")
        return
    if b.lang in SHELL:
        argv = ["bash", "-e", "-o", "pipefail", "-c", shorten(b.code)]
    else:
        script = cwd / b.script_name
        script.write_text(b.code, encoding="utf-8")
        argv = ([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", script.name]
                if script.name.startswith("test_") else [sys.executable, script.name])
    try:
        r = subprocess.run(argv, cwd=cwd, env=env(), capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{b.id}: still running after {BLOCK_TIMEOUT_S} s")
    tail = "\n".join((r.stdout + r.stderr).splitlines()[-30:])
    assert r.returncode == 0, f"{b.id} exited {r.returncode}:\n{b.code}\n{tail}"
    missing = [p for p in b.writes if not (cwd / p).exists()]
    assert not missing, f"{b.id} says it writes {missing}, not there after it ran:\n{tail}"


_pages: dict[Path, dict] = {}


@pytest.fixture(scope="session")
def page_dirs(tmp_path_factory):
    return tmp_path_factory


def _state(page: Path, factory) -> dict:
    if page not in _pages:
        d = factory.mktemp(page.stem.lower())
        (d / "scenarios").symlink_to(ROOT / "scenarios", target_is_directory=True)
        (d / "examples").symlink_to(ROOT / "examples", target_is_directory=True)
        _pages[page] = {"dir": d, "done": set(), "failed": set()}
    return _pages[page]


def _prerequisites(b: Block) -> list[Block]:
    """The page's blocks before ``b`` that run or write a file: what ``b`` may rely on."""
    return sorted((x for x in [*RUNNABLE, *(y for y in ALL if y.file_name)]
                   if x.page == b.page and x.line < b.line), key=lambda x: x.line)


@pytest.mark.parametrize("block", [pytest.param(b, id=b.id, marks=pytest.mark.xdist_group(b.page.name))
                                   for b in RUNNABLE])
def test_example_runs(block: Block, page_dirs):
    state = _state(block.page, page_dirs)
    for earlier in _prerequisites(block):
        if earlier.id in state["failed"]:
            pytest.fail(f"an earlier example of the page failed: {earlier.id}")
        if earlier.id not in state["done"]:
            run_block(earlier, state["dir"])
            state["done"].add(earlier.id)
    try:
        run_block(block, state["dir"])
    except BaseException:
        state["failed"].add(block.id)
        raise
    state["done"].add(block.id)


def test_every_shell_and_python_block_says_whether_it_runs():
    unmarked = [b.id for b in ALL if b.lang in MARKED and not (b.runnable or b.mark.startswith("not runnable"))]
    assert unmarked == [], "mark these <!-- runnable … --> or <!-- not runnable: why -->"


def test_not_runnable_says_why_and_marks_are_well_formed():
    bad = [b.id for b in ALL if b.mark.startswith("not runnable") and not re.match(r"not runnable:\s*\S", b.mark)]
    bad += [b.id for b in ALL if b.runnable and b.lang == "python" and not b.script_name]
    bad += [b.id for b in ALL if b.runnable and b.lang not in MARKED]
    assert bad == []


def test_runnable_blocks_name_what_they_write():
    # a block that names an output must say which file to look for, so "exit 0" is not all it checks
    silent = [b.id for b in ALL if b.runnable and b.lang in SHELL and OUTPUT_FLAG.search(b.code) and not b.writes]
    assert silent == []


def test_there_are_examples_to_run():
    assert len(RUNNABLE) >= 10 and any(b.page.name == "README.md" for b in RUNNABLE)


LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")


def test_local_links_point_at_files():
    broken = []
    for page in PAGES:
        for target in LINK.findall(page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target):
                continue
            path = (page.parent / target).resolve()
            if not path.exists() and str(path.relative_to(ROOT)) not in PENDING_PAGES:
                broken.append(f"{page.relative_to(ROOT)} → {target}")
    assert broken == []


def test_the_readme_names_every_command():
    import argparse

    from tools.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert [c for c in sub.choices if f"`wmr-hil {c}" not in readme] == []
