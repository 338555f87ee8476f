"""``[[search]]``: the boundary of one key where every criterion still holds, with its bracket.

For ``find = "max"`` the criteria must hold at the low end of the range and fail at the high end
(``"min"``: the other way round); the bracket [holds, fails] is then narrowed by k-section, with
``jobs`` probes per round run side by side (``jobs`` = 1 is bisection), until it is no wider than
``tolerance``. Each probe is a bench case like any other (its own folder, resumable); a probe that
cannot run (error) ends the search with an error. The criteria are assumed monotonic in the key:
on a non-monotonic response the bracket found is one boundary, not necessarily the outermost.
"""

from __future__ import annotations

import time
from pathlib import Path

from tools.campaign.executors import LOCAL, Execution, run_cases
from tools.campaign.file import Campaign, Search, make_case, override


def _probe(camp: Campaign, s: Search, values: list[float], out: Path, ex: Execution) -> dict[float, dict]:
    specs = {v: make_case(camp, f"search {s.key}={v:g}", {s.key: v}, [*s.set, override(s.key, v)], "complete",
                          camp.seed_base, "search") for v in values}
    recs = {r["case_id"]: r for r in run_cases(list(specs.values()), camp, out, ex)}
    return {v: recs[spec.case_id] for v, spec in specs.items()}


def _points(good: float, bad: float, n: int, integer: bool) -> list[float]:
    lo, hi = min(good, bad), max(good, bad)
    pts = [lo + (hi - lo) * i / (n + 1) for i in range(1, n + 1)]
    if integer:
        pts = sorted({round(p) for p in pts})
    return [p for p in pts if lo < p < hi]


def search_one(camp: Campaign, s: Search, out: Path, ex: Execution = LOCAL) -> dict:
    """The result of one search: value, bracket, probes and a message."""
    t0 = time.monotonic()
    n = ex.slots
    want_max = s.find == "max"
    good, bad = (s.lo, s.hi) if want_max else (s.hi, s.lo)
    records: list[dict] = []
    result = {"key": s.key, "find": s.find, "range": [s.lo, s.hi], "tolerance": s.tolerance}

    def done(**kw) -> dict:
        return result | {"probes": len(records), "wall_s": time.monotonic() - t0, "probe_records": records} | kw

    ends = _probe(camp, s, [good, bad], out, ex)
    records += ends.values()
    for v, r in ends.items():
        if r["verdict"] == "error":
            return done(value=None, bracket=None, error=True, message=f"probe {s.key}={v:g} could not run: "
                        f"{r['message']}")
    if ends[good]["verdict"] != "pass":
        return done(value=None, bracket=None, failed=True,
                    message=f"the criteria fail already at {s.key}={good:g}: {ends[good]['message']}")
    if ends[bad]["verdict"] == "pass":
        return done(value=bad, bracket=[bad, None], message=f"every criterion holds over the whole range "
                    f"({s.key} up to {bad:g})" if want_max else f"every criterion holds down to {s.key}={bad:g}")
    while abs(bad - good) > (max(s.tolerance, 1) if s.integer else s.tolerance):
        pts = _points(good, bad, n, s.integer)
        if not pts:
            break
        res = _probe(camp, s, pts, out, ex)
        records += res.values()
        for v, r in res.items():
            if r["verdict"] == "error":
                return done(value=None, bracket=[good, bad], error=True,
                            message=f"probe {s.key}={v:g} could not run: {r['message']}")
        fails = [v for v, r in res.items() if r["verdict"] != "pass"]
        if want_max:
            bad = min([*fails, bad])
            good = max([v for v, r in res.items() if r["verdict"] == "pass" and v < bad] + [good])
        else:
            bad = max([*fails, bad])
            good = min([v for v, r in res.items() if r["verdict"] == "pass" and v > bad] + [good])
    word = "largest" if want_max else "smallest"
    return done(value=good, bracket=[good, bad],
                message=f"{word} {s.key} where every criterion holds: {good:g} (holds at {good:g}, fails at {bad:g}; "
                        f"{len(records)} probes)")


def run_searches(camp: Campaign, out: Path, ex: Execution = LOCAL) -> list[dict]:
    return [search_one(camp, s, out, ex) for s in camp.searches]
