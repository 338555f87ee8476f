"""Failures per test over several runs of the suite (``make test-stress``): reads pytest's
``--junitxml`` files, one per run, and prints each test that failed or errored in any run with
how often, and the first line of each distinct message. Exit status 1 if any test failed.

    python tests/stress_report.py out/stress/run-*.xml
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path


def failures(paths: list[Path]) -> tuple[int, dict[str, list[str]], list[str]]:
    """(runs read, test id → one message line per failing run, runs whose file is missing or unreadable)."""
    failed: dict[str, list[str]] = defaultdict(list)
    bad: list[str] = []
    runs = 0
    for path in paths:
        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            bad.append(f"{path}: {exc}")
            continue
        runs += 1
        for case in root.iter("testcase"):
            for kind in ("failure", "error"):
                el = case.find(kind)
                if el is not None:
                    test = f"{case.get('classname', '')}::{case.get('name', '')}"
                    message = (el.get("message") or el.text or kind).strip().splitlines()
                    failed[test].append(f"{kind}: {message[0][:160] if message else kind}")
    return runs, dict(failed), bad


def main(argv: list[str]) -> int:
    paths = [Path(a) for a in argv]
    runs, failed, bad = failures(paths)
    for line in bad:
        print(f"stress: unreadable run: {line}")
    print(f"stress: {runs} run(s) of the suite, {len(failed)} test(s) failed at least once")
    for test, messages in sorted(failed.items(), key=lambda e: (-len(e[1]), e[0])):
        print(f"  {len(messages)}/{runs}  {test}")
        for m in dict.fromkeys(messages):
            print(f"         {m}")
    return 1 if failed or bad or not runs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
