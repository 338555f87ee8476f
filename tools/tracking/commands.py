"""The tracking wing's command: ``simulate`` (the closed loop in one process, no CAN)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from tools.scenario import scenario_or_default

log = logging.getLogger("wmr_hil")


def cmd_simulate(args: argparse.Namespace) -> int:
    from tools.tracking.metrics import compute_metrics
    from tools.tracking.simulation import run_simulation
    from tools.tracking.table import metrics_table
    from tools.tracking.variants import VARIANTS, variant_overrides

    names = list(VARIANTS) if args.variant == ["all"] else (args.variant or ["paper"])
    base = list(args.set or [])
    if args.mode:
        base.append(f"simulation.mode='{args.mode}'")
    if args.duration:
        base.append(f"simulation.duration={args.duration}")
    scenarios = [(n, scenario_or_default(args.scenario, base + list(variant_overrides(n)))) for n in names]
    rows, runs = [], {}
    for name, sc in scenarios:
        res = run_simulation(sc)
        m = compute_metrics(res)
        m["wall_time_s"] = res.wall_time_s
        m["real_time_factor"] = sc.simulation.duration / res.wall_time_s if res.wall_time_s else None
        rows.append((f"{name} [{sc.simulation.mode}]", m))
        runs[name] = {"mode": sc.simulation.mode, "metrics": m}
        if args.plots:
            plot_dir = Path(args.plots) / name if len(scenarios) > 1 else Path(args.plots)
            from tools.tracking.plots import plot_run

            for p in plot_run(res, plot_dir, name):
                log.info("wrote %s", p)
    print(f"scenario: {scenarios[0][1].name}   duration {scenarios[0][1].simulation.duration:g} s")
    print(metrics_table(rows))
    if args.json:
        doc = runs[names[0]] | {"scenario": scenarios[0][1].name, "variant": names[0]}
        if len(names) > 1:
            doc["variants"] = runs
        Path(args.json).write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return 0


def add_parsers(sub) -> None:
    s = sub.add_parser("simulate", help="closed loop in one process (no CAN)")
    s.add_argument("--scenario", help="scenario TOML file (default: the paper's, embedded)")
    s.add_argument("--mode", choices=("continuous", "digital"))
    s.add_argument("--duration", type=float, help="simulated time [s]")
    s.add_argument("--variant", action="append", help="controller variant (repeatable, or 'all')")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a setting")
    s.add_argument("--json", metavar="FILE", help="write metrics as JSON")
    s.add_argument("--plots", metavar="DIR", help="write the paper's Figs. 3-6 as PNG")
    s.set_defaults(func=cmd_simulate)
