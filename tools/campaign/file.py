"""Campaign files (TOML): the grid, seeds, explicit cases, criteria and searches, validated before anything runs.

A campaign is expanded into ``CaseSpec`` objects, each with its fully resolved scenario; its id is a
hash of that scenario (every field, after overrides), the bench mode, rate and duration and the
project's version, so a rerun finds the folders of cases it already ran. Every error names the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import shlex
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from tools.scenario import (
    DutConfig,
    Scenario,
    ScenarioError,
    apply_override,
    dut_from_table,
    load_scenario,
    read_toml,
    scenario_from_dict,
)
from wmr_hil_errors import WmrHilError

EXPECTS = ("complete", "fault", "safe_stop")   # safe_stop: a DUT's fault case (within_ms of each timed injection)
MODES = ("lockstep", "realtime")


class CampaignError(WmrHilError, ValueError):
    """A campaign file that cannot be run; the message names the key."""


def project_version() -> str:
    try:
        return metadata.version("wmr-hil")
    except metadata.PackageNotFoundError:
        return "0+unknown"


@dataclass(frozen=True)
class Criterion:
    """A limit on one number of the bench summary (``metric`` a dotted path, list elements by index)."""

    metric: str
    min: float | None = None
    max: float | None = None

    def describe(self) -> str:
        bounds = ([f"≥ {self.min:g}"] if self.min is not None else []) + (
            [f"≤ {self.max:g}"] if self.max is not None else [])
        return f"{self.metric} {' and '.join(bounds)}"

    def violation(self, value: float) -> str | None:
        """None when ``value`` holds, else the message naming criterion, limit and value."""
        if self.min is not None and not value >= self.min:
            return f"{self.metric} = {value:.6g} below min {self.min:g}"
        if self.max is not None and not value <= self.max:
            return f"{self.metric} = {value:.6g} above max {self.max:g}"
        return None


@dataclass(frozen=True)
class Search:
    """Bisect ``key`` over [lo, hi] to the largest (``find = "max"``) or smallest value where every criterion holds."""

    key: str
    lo: float
    hi: float
    find: str = "max"
    tolerance: float = 0.0
    set: tuple[str, ...] = ()
    integer: bool = False


@dataclass(frozen=True)
class CaseSpec:
    """One case: its name, parameters (for reports), overrides, expectation and resolved scenario."""

    name: str
    params: dict[str, Any]
    overrides: tuple[str, ...]
    expect: str
    seed: int
    scenario: Scenario
    case_id: str
    kind: str = "grid"  # grid | case | search
    timeout_s: float | None = None  # per-case wall timeout (None: the campaign's)
    expect_cause: str = ""  # expect = "fault": a text the firmware's FAULT cause must contain
    within_ms: float | None = None  # expect = "safe_stop": the drives safe this soon after each timed injection

    def bench_args(self, campaign: Campaign) -> list[str]:
        """Arguments of ``wmr-hil bench`` for this case, without ``--out``/``--json``."""
        args = ["--mode", campaign.mode, "--duration", repr(campaign.duration), "--transport", "udp_multicast",
                "--quiet"]
        if campaign.dut:
            args += ["--dut", shlex.join(campaign.dut)]
        if campaign.log != "full":
            args += ["--log", campaign.log]
        if campaign.rate:
            args += ["--rate", repr(campaign.rate)]
        if campaign.scenario_path:
            args += ["--scenario", str(campaign.scenario_path)]
        return args + [a for o in self.overrides for a in ("--set", o)]


@dataclass
class Campaign:
    name: str
    scenario_path: Path | None
    mode: str
    rate: float | None
    duration: float
    base_set: tuple[str, ...]
    axes: list[tuple[str, list[Any]]]
    seeds: int
    seed_base: int
    explicit: list[dict]
    criteria: list[Criterion]
    searches: list[Search]
    timeout_s: float
    report_metrics: list[str] = field(default_factory=list)
    cases: list[CaseSpec] = field(default_factory=list)
    dut: tuple[str, ...] = ()   # a device under test every case runs against (empty: the built-in firmware)
    log: str = "full"           # the log level of every case's run (runlog.writer.LOG_LEVELS)


def _toml_value(value: Any) -> str:
    """A value as TOML syntax, for ``--set key=value``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def override(key: str, value: Any) -> str:
    return f"{key}={_toml_value(value)}"


def _only(table: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise CampaignError(f"{where}.{unknown[0]} is not a known key; known: {', '.join(sorted(allowed))}")


def _number(table: dict, key: str, where: str, default: Any = None, lo: float | None = None) -> Any:
    v = table.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CampaignError(f"{where}.{key} = {v!r} must be a number")
    if lo is not None and v < lo:
        raise CampaignError(f"{where}.{key} = {v!r} must be at least {lo:g}")
    return v


def _set_table(raw: Any, where: str) -> tuple[str, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, dict):
        raise CampaignError(f"{where} must be a table of scenario keys, e.g. {{ \"controller.adaptive\" = true }}")
    return tuple(override(k, v) for k, v in raw.items())


def resolve(base_path: Path | None, overrides: list[str] | tuple[str, ...], where: str) -> Scenario:
    """The scenario with ``overrides``; a ScenarioError becomes a CampaignError naming ``where``."""
    try:
        if base_path is not None:
            return load_scenario(base_path, list(overrides))
        data: dict = {}
        for item in overrides:
            apply_override(data, item)
        return scenario_from_dict(data)
    except ScenarioError as exc:
        raise CampaignError(f"{where}: {exc}") from None


def case_id(scenario: Scenario, mode: str, rate: float | None, duration: float, log: str = "full") -> str:
    """Hash of the resolved scenario, the bench settings (the log level when not full) and the
    project version (16 hex digits)."""
    resolved = dataclasses.asdict(scenario)
    if resolved.get("dut") is None:   # a built-in firmware case: the same id as before [dut] existed
        resolved.pop("dut", None)
    doc = {"scenario": resolved, "mode": mode, "rate": rate, "duration": duration, "version": project_version()}
    if log != "full":   # a case of another log level is another case (what its folder holds differs)
        doc["log"] = log
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _scenario_path(raw: Any, file_dir: Path) -> Path | None:
    if not isinstance(raw, str) or not raw:
        raise CampaignError(f"campaign.scenario = {raw!r} must be \"paper\" or a path to a scenario TOML")
    if raw == "paper":
        return None
    p = Path(raw)
    if not p.is_absolute():
        p = file_dir / p
    if not p.is_file():
        raise CampaignError(f"campaign.scenario = {raw!r}: no such file {p}")
    return p.resolve()


def parse_campaign(doc: dict, file_dir: Path = Path()) -> Campaign:
    """Validate a parsed campaign document; every case is expanded and its scenario resolved."""
    from tools.campaign.paths import check_metric_path

    _only(doc, {"campaign", "axis", "seeds", "case", "criterion", "search", "report"}, "")
    head = doc.get("campaign")
    if not isinstance(head, dict):
        raise CampaignError("[campaign] table is missing")
    _only(head, {"name", "scenario", "mode", "rate", "duration", "set", "timeout_s", "dut", "log"}, "campaign")
    from runlog.writer import LOG_LEVELS

    log = head.get("log", "full")
    if log not in LOG_LEVELS:
        raise CampaignError(f"campaign.log = {log!r} must be one of {', '.join(LOG_LEVELS)}")
    name = head.get("name")
    if not isinstance(name, str) or not name:
        raise CampaignError("campaign.name must be a non-empty string")
    mode = head.get("mode", "lockstep")
    if mode not in MODES:
        raise CampaignError(f"campaign.mode = {mode!r} must be one of {', '.join(MODES)}")
    rate = _number(head, "rate", "campaign", lo=1.0)
    duration = _number(head, "duration", "campaign", 6.0, lo=0.01)
    scenario_path = _scenario_path(head.get("scenario", "paper"), file_dir)
    base_set = _set_table(head.get("set"), "campaign.set")
    resolve(scenario_path, base_set, "campaign.set")
    dut: tuple[str, ...] = ()
    if "dut" in head:
        try:
            dut = dut_from_table({"command": head["dut"]}, "campaign.dut").command
        except ScenarioError as exc:
            raise CampaignError(str(exc)) from None

    axes: list[tuple[str, list[Any]]] = []
    for i, ax in enumerate(_tables(doc, "axis")):
        where = f"axis[{i}]"
        _only(ax, {"key", "values"}, where)
        key, values = ax.get("key"), ax.get("values")
        if not isinstance(key, str) or "." not in key:
            raise CampaignError(f"{where}.key = {key!r} must be a scenario key such as injection.latency_tx_us")
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{where}.values (key {key}) must be a non-empty list")
        for v in values:
            resolve(scenario_path, [*base_set, override(key, v)], f"{where} ({key})")
        if any(a[0] == key for a in axes):
            raise CampaignError(f"{where}.key = {key!r} appears in two axes")
        axes.append((key, values))

    seeds_t = doc.get("seeds", {})
    if not isinstance(seeds_t, dict):
        raise CampaignError("[seeds] must be a table")
    _only(seeds_t, {"count", "first"}, "seeds")
    count, first = seeds_t.get("count", 1), seeds_t.get("first", 1)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise CampaignError(f"seeds.count = {count!r} must be an integer ≥ 1")
    if isinstance(first, bool) or not isinstance(first, int) or first < 0:
        raise CampaignError(f"seeds.first = {first!r} must be an integer ≥ 0")

    explicit = []
    for i, c in enumerate(_tables(doc, "case")):
        where = f"case[{i}]"
        _only(c, {"name", "set", "expect", "expect_cause", "seed", "timeout_s", "within_ms"}, where)
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise CampaignError(f"{where}.name must be a non-empty string")
        expect = c.get("expect", "complete")
        if expect not in EXPECTS:
            raise CampaignError(f"{where}.expect = {expect!r} must be one of {', '.join(EXPECTS)}")
        seed = c.get("seed", first)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise CampaignError(f"{where}.seed = {seed!r} must be an integer ≥ 0")
        cause = c.get("expect_cause", "")
        if not isinstance(cause, str) or (cause and expect != "fault"):
            raise CampaignError(f"{where}.expect_cause must be a string, with expect = \"fault\"")
        if expect == "fault" and dut:
            raise CampaignError(f"{where}.expect = \"fault\" is the built-in firmware's FAULT mode; for a DUT "
                                "write expect = \"safe_stop\" with within_ms")
        within = _number(c, "within_ms", where, lo=0.0)
        if (expect == "safe_stop") != (within is not None):
            raise CampaignError(f"{where}: within_ms goes with expect = \"safe_stop\" (and it needs one)")
        explicit.append({"name": c["name"], "set": _set_table(c.get("set"), f"{where}.set"), "expect": expect,
                         "seed": seed, "timeout_s": _number(c, "timeout_s", where, lo=0.1),
                         "expect_cause": cause, "within_ms": within})

    criteria = []
    for i, c in enumerate(_tables(doc, "criterion")):
        where = f"criterion[{i}]"
        _only(c, {"metric", "min", "max"}, where)
        metric = c.get("metric")
        if not isinstance(metric, str):
            raise CampaignError(f"{where}.metric must be a dotted path into the bench summary")
        problem = check_metric_path(metric)
        if problem:
            raise CampaignError(f"{where}.metric = {metric!r}: {problem}")
        lo, hi = _number(c, "min", where), _number(c, "max", where)
        if lo is None and hi is None:
            raise CampaignError(f"{where} (metric {metric}) needs min and/or max")
        criteria.append(Criterion(metric, lo, hi))

    searches = []
    for i, s in enumerate(_tables(doc, "search")):
        where = f"search[{i}]"
        _only(s, {"key", "range", "find", "tolerance", "set"}, where)
        key = s.get("key")
        if not isinstance(key, str) or "." not in key:
            raise CampaignError(f"{where}.key = {key!r} must be a scenario key")
        rng = s.get("range")
        if (not isinstance(rng, list) or len(rng) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                               for v in rng) or not rng[0] < rng[1]):
            raise CampaignError(f"{where}.range (key {key}) must be [low, high] with low < high")
        find = s.get("find", "max")
        if find not in ("max", "min"):
            raise CampaignError(f"{where}.find = {find!r} must be max or min")
        if not criteria:
            raise CampaignError(f"{where} needs at least one [[criterion]] to decide what holds")
        integer = all(isinstance(v, int) for v in rng)
        tol = _number(s, "tolerance", where, (rng[1] - rng[0]) / 64, lo=0.0)
        extra = _set_table(s.get("set"), f"{where}.set")
        for v in rng:
            resolve(scenario_path, [*base_set, *extra, override(key, v)], f"{where} ({key})")
        searches.append(Search(key, rng[0], rng[1], find, tol or (rng[1] - rng[0]) / 64, extra, integer))

    report = doc.get("report", {})
    if not isinstance(report, dict):
        raise CampaignError("[report] must be a table")
    _only(report, {"metrics"}, "report")
    report_metrics = report.get("metrics", [c.metric for c in criteria] or ["metrics.final_error_norm"])
    if not isinstance(report_metrics, list):
        raise CampaignError("report.metrics must be a list of summary paths")
    for m in report_metrics:
        problem = check_metric_path(m) if isinstance(m, str) else "must be a string"
        if problem:
            raise CampaignError(f"report.metrics: {m!r}: {problem}")

    timeout = _number(head, "timeout_s", "campaign", None, lo=1.0)
    if timeout is None:  # lockstep runs at several times real time here; leave room for a loaded host
        timeout = 60.0 + 10.0 * duration
    camp = Campaign(name, scenario_path, mode, rate, duration, base_set, axes, count, first, explicit, criteria,
                    searches, timeout, list(report_metrics), dut=dut, log=log)
    camp.cases = expand(camp)
    if not camp.cases and not camp.searches:
        raise CampaignError("the campaign has no case: add an [[axis]], a [[case]] or a [[search]]")
    return camp


def _tables(doc: dict, key: str) -> list[dict]:
    raw = doc.get(key, [])
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise CampaignError(f"[[{key}]] must be an array of tables")
    return raw


def make_case(camp: Campaign, name: str, params: dict, overrides: list[str], expect: str, seed: int,
              kind: str, timeout_s: float | None = None, expect_cause: str = "",
              within_ms: float | None = None) -> CaseSpec:
    ovr = (*camp.base_set, *overrides, override("plant.seed", seed))
    sc = resolve(camp.scenario_path, ovr, name)
    if camp.dut:   # the DUT's command is part of what the case is (its id)
        sc = dataclasses.replace(sc, dut=dataclasses.replace(sc.dut or DutConfig(), command=camp.dut))
    cid = case_id(sc, camp.mode, camp.rate, camp.duration, camp.log)
    return CaseSpec(name, params, tuple(ovr), expect, seed, sc, cid, kind, timeout_s, expect_cause, within_ms)


def expand(camp: Campaign) -> list[CaseSpec]:
    """Every combination of the axes × seeds, then the explicit cases; duplicates (same id) kept once."""
    cases: list[CaseSpec] = []
    if camp.axes or (not camp.explicit and not camp.searches):  # no axis: one grid point, the base scenario
        keys = [k for k, _ in camp.axes]
        for combo in itertools.product(*[v for _, v in camp.axes]):
            for seed in range(camp.seed_base, camp.seed_base + camp.seeds):
                params = dict(zip(keys, combo))
                label = ", ".join(f"{k}={v}" for k, v in params.items()) or "base"
                cases.append(make_case(camp, f"{label} [seed {seed}]", params,
                                       [override(k, v) for k, v in params.items()], "complete", seed, "grid"))
    for c in camp.explicit:
        cases.append(make_case(camp, c["name"], {}, list(c["set"]), c["expect"], int(c["seed"]), "case",
                               c["timeout_s"], c["expect_cause"], c["within_ms"]))
    seen, unique = set(), []
    for c in cases:
        if c.case_id not in seen:
            seen.add(c.case_id)
            unique.append(c)
    return unique


def load_campaign(path: str | Path) -> Campaign:
    p = Path(path)
    return parse_campaign(read_toml(p, CampaignError), p.parent)
