"""pytest plugin (entry point ``pytest11``): the ``hil`` fixture, one bench case per call.

    def test_tracks_with_latency(hil):
        s = hil("injection.latency_tx_us=300.0", duration=2.0)
        assert not s.faulted
        assert s["metrics"]["final_error_norm"] < 0.05

Each call validates its overrides (a bad key fails the test with the key named before anything
runs), runs ``wmr-hil bench`` as a subprocess in the test's ``tmp_path`` — its own run id, hence its
own multicast channel, so tests under pytest-xdist never hear each other — and returns the summary
(a dict with ``.faulted`` and ``.dir``). A case that could not run (crash, wall timeout) fails the
test with the tail of the bench's log. Importing this module is cheap: it is loaded by every pytest
run of an environment where wmr-hil is installed.
"""

from __future__ import annotations

from pathlib import Path

import pytest


class HilSummary(dict):
    """The bench summary of one case; ``faulted``: the firmware took its safety path; ``dir``: the case folder."""

    dir: Path
    faulted: bool


class Hil:
    def __init__(self, base: Path):
        self.base = base
        self.runs = 0

    def __call__(self, *overrides: str, duration: float = 1.0, mode: str = "lockstep", rate: float | None = None,
                 scenario: str | None = None, timeout_s: float | None = None) -> HilSummary:
        from tools.campaign.file import resolve
        from tools.campaign.run import broken, faulted, log_tail, read_summary, run_bench

        resolve(Path(scenario) if scenario else None, list(overrides), "hil")
        self.runs += 1
        case_dir = self.base / f"hil-{self.runs}"
        args = ["--mode", mode, "--duration", repr(duration), "--transport", "udp_multicast", "--quiet",
                *(["--rate", repr(rate)] if rate else []), *(["--scenario", scenario] if scenario else []),
                *[a for o in overrides for a in ("--set", o)]]
        run = run_bench(args, case_dir, timeout_s or 60.0 + 10.0 * duration)
        summary = read_summary(case_dir)
        why = broken(run, summary)
        if why:
            pytest.fail(f"hil case could not run: {why}\n{log_tail(case_dir)}", pytrace=False)
        out = HilSummary(summary)
        out.dir, out.faulted = case_dir, faulted(summary)
        return out


@pytest.fixture
def hil(tmp_path: Path) -> Hil:
    """Run one bench case: ``hil("section.key=value", ..., duration=1.0, mode="lockstep")`` → summary."""
    return Hil(tmp_path)
