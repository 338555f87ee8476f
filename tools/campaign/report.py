"""``report.html`` of a campaign with PNG plots: the verdict matrix over the grid axes, heat maps of
chosen metrics (mean over seeds), their distributions across seeds, the searches and every case.

Grids of more than two axes are shown over the first two, the other axes folded in (a cell is
coloured by the share of its cases that passed, from orange (none) to green (all), red when one
could not run; its metric is the mean of its cases).
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.colors import LinearSegmentedColormap

COLOURS = {"pass": "#4caf50", "fail": "#ff9800", "error": "#e53935"}
RANK = {"pass": 0, "fail": 1, "error": 2}


def _label(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _grid(camp, rows: list[dict]):
    """(row key, row values, column key, column values, cells {(i, j): [rows]}) of the grid cases."""
    keys = [k for k, _ in camp.axes]
    values = [v for _, v in camp.axes]
    rk, rv = keys[0], values[0]
    ck, cv = (keys[1], values[1]) if len(keys) > 1 else ("", [""])
    cells: dict[tuple[int, int], list[dict]] = {}
    for r in rows:
        if r["kind"] != "grid":
            continue
        i = rv.index(r.get(f"param.{rk}"))
        j = cv.index(r.get(f"param.{ck}")) if ck else 0
        cells.setdefault((i, j), []).append(r)
    return rk, rv, ck, cv, cells


def _finish_grid(fig, ax, rk, rv, ck, cv, title: str, path: Path) -> Path:
    """Label a plot over the grid (rows: the first axis, columns: the second), title it and save it as ``path``."""
    ax.set_yticks(range(len(rv)), [_label(v) for v in rv])
    ax.set_xticks(range(len(cv)), [_label(v) for v in cv])
    ax.set_ylabel(rk)
    ax.set_xlabel(ck)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def verdict_matrix(camp, rows: list[dict], path: Path) -> Path:
    rk, rv, ck, cv, cells = _grid(camp, rows)
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(cv), 1.2 + 0.6 * len(rv)))
    def share(rs: list[dict]) -> float:  # passed / all; below the scale (red) when a case could not run
        return -1.0 if any(r["verdict"] == "error" for r in rs) else sum(r["verdict"] == "pass" for r in rs) / len(rs)

    data = [[share(cells[(i, j)]) if (i, j) in cells else math.nan for j in range(len(cv))] for i in range(len(rv))]
    cmap = LinearSegmentedColormap.from_list("verdicts", [COLOURS["fail"], COLOURS["pass"]])
    cmap.set_under(COLOURS["error"])
    ax.imshow(data, cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), rs in cells.items():
        n = {v: sum(r["verdict"] == v for r in rs) for v in RANK}
        ax.text(j, i, f"{n['pass']}/{n['fail']}/{n['error']}", ha="center", va="center", fontsize=9)
    return _finish_grid(fig, ax, rk, rv, ck, cv, "verdicts (pass/fail/error per cell)", path)


def heat_map(camp, rows: list[dict], metric: str, path: Path) -> Path | None:
    rk, rv, ck, cv, cells = _grid(camp, rows)
    data, any_value = [], False
    for i in range(len(rv)):
        line = []
        for j in range(len(cv)):
            vals = [r[metric] for r in cells.get((i, j), []) if r.get(metric) is not None]
            any_value |= bool(vals)
            line.append(sum(vals) / len(vals) if vals else math.nan)
        data.append(line)
    if not any_value:
        return None
    fig, ax = plt.subplots(figsize=(2.2 + 1.3 * len(cv), 1.2 + 0.6 * len(rv)))
    im = ax.imshow(data, cmap="viridis", aspect="auto")
    for i, line in enumerate(data):
        for j, v in enumerate(line):
            if not math.isnan(v):
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=9)
    fig.colorbar(im, ax=ax)
    return _finish_grid(fig, ax, rk, rv, ck, cv, f"{metric} (mean over seeds)", path)


def distribution(camp, rows: list[dict], metric: str, path: Path) -> Path | None:
    rk, rv, ck, cv, cells = _grid(camp, rows)
    groups, labels = [], []
    for (i, j), rs in sorted(cells.items()):
        vals = [r[metric] for r in rs if r.get(metric) is not None]
        if vals:
            groups.append(vals)
            labels.append(_label(rv[i]) + (f" / {_label(cv[j])}" if ck else ""))
    if not groups:
        return None
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(groups) + 1.5), 3.2))
    ax.boxplot(groups)
    for k, vals in enumerate(groups, start=1):
        ax.plot([k] * len(vals), vals, "k.", alpha=0.6)
    ax.set_xticks(range(1, len(groups) + 1), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(metric)
    ax.set_xlabel(rk + (f" / {ck}" if ck else ""))
    ax.set_title(f"{metric}, {camp.seeds} seed(s) per point", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def case_verdicts(records: list[dict], path: Path) -> Path:
    """Campaigns of explicit cases: one coloured row per case with its verdict."""
    fig, ax = plt.subplots(figsize=(7.0, 0.8 + 0.35 * len(records)))
    for i, r in enumerate(records):
        ax.barh(i, 1.0, color=COLOURS[r["verdict"]])
        ax.text(0.02, i, f"{r['verdict']}: {r['name']}", va="center", fontsize=8)
    ax.set_ylim(len(records) - 0.5, -0.5)
    ax.set_xlim(0, 1)
    ax.axis("off")
    ax.set_title("verdicts")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name)


def host_html(host: dict | None, spoiled: int) -> str:
    """The host the real-time verdicts were taken on (``wmr-hil doctor`` before the campaign) and how
    many cases it spoiled (``error: host``: failed while the host stalled past the supervision's budget
    or made a TPDO late that the modelled bus had on time)."""
    esc = html.escape
    out = [f"<p>{spoiled} case(s) spoiled by the host (error: host).</p>"]
    if host is not None:
        from tools.bench.doctor import one_line

        out.append(f"<p>{esc(one_line(host['checks']))}</p>")
        lat = host.get("cyclictest") or {}
        if "error" in lat:
            out.append(f"<p>cyclictest: {esc(lat['error'])}</p>")
        elif lat:
            out.append(f"<p>cyclictest at {lat['period_us']} µs: p50 {lat['p50']:g} µs, p99 {lat['p99']:g} µs, "
                       f"max {lat['max']:g} µs, {lat['overruns_of_one_period']} wake-ups later than a period.</p>")
    return "".join(out)


def write_report(out: Path, camp, records: list[dict], rows: list[dict], searches: list[dict],
                 host: dict | None = None) -> Path:
    """Write ``out/report.html`` and its PNGs (``out/plots/``); returns the HTML's path."""
    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    case_rows = [r for r in rows if r["kind"] != "search"]
    images: list[tuple[str, Path]] = []
    if camp.axes and any(r["kind"] == "grid" for r in case_rows):
        images.append(("Verdict matrix", verdict_matrix(camp, case_rows, plots / "verdicts.png")))
        for m in camp.report_metrics:
            if (p := heat_map(camp, case_rows, m, plots / f"heat_{_safe(m)}.png")) is not None:
                images.append((f"Heat map: {m}", p))
            if (p := distribution(camp, case_rows, m, plots / f"seeds_{_safe(m)}.png")) is not None:
                images.append((f"Across seeds: {m}", p))
    explicit = [r for r in records if r["kind"] == "case"]
    if explicit:
        images.append(("Explicit cases", case_verdicts(explicit, plots / "cases.png")))
    n = {v: sum(r["verdict"] == v for r in records) for v in RANK}
    esc = html.escape
    lines = [f"<!doctype html><html><head><meta charset='utf-8'><title>campaign {esc(camp.name)}</title>",
             "<style>body{font-family:sans-serif;margin:2em}td,th{padding:2px 8px;border-bottom:1px solid #ddd;"
             "text-align:left}.pass{color:#2e7d32}.fail{color:#e65100}.error{color:#c62828}</style></head><body>",
             f"<h1>Campaign {esc(camp.name)}</h1>",
             f"<p>{len(records)} cases: <span class=pass>{n['pass']} pass</span>, <span class=fail>{n['fail']} fail"
             f"</span>, <span class=error>{n['error']} error</span>. Mode {esc(camp.mode)}, "
             f"{camp.duration:g} s per case, {camp.seeds} seed(s) per grid point.</p>"]
    lines.append("<p>Device under test: " + (f"<code>{esc(' '.join(camp.dut))}</code>" if camp.dut
                                              else "the built-in firmware") + "</p>")
    lines.append(f"<p>Log level of every case: {esc(camp.log)}"
                 + (" (the firmware's copy of the bus and the poses left out)" if camp.log == "summary" else
                    " (no bus trace)" if camp.log == "minimal" else "") + "</p>")
    spoiled = sum(1 for r in records if r.get("error_kind") == "host")
    if host is not None or spoiled:
        lines.append("<h2>Host</h2>" + host_html(host, spoiled))
    if camp.criteria:
        lines.append("<p>Criteria: " + "; ".join(esc(c.describe()) for c in camp.criteria) + "</p>")
    for title, p in images:
        lines.append(f"<h2>{esc(title)}</h2><img src='{esc(p.relative_to(out).as_posix())}'>")
    if searches:
        lines.append("<h2>Searches</h2><ul>" + "".join(f"<li>{esc(s['message'])}</li>" for s in searches) + "</ul>")
    lines.append("<h2>Cases</h2><table><tr><th>case</th><th>verdict</th><th>message</th><th>wall s</th>"
                 "<th>folder</th></tr>")
    for r in records:
        lines.append(f"<tr><td>{esc(r['name'])}</td><td class={r['verdict']}>{r['verdict']}</td>"
                     f"<td>{esc(r['message'])}</td><td>{r['run'].get('wall_s', 0):.1f}</td>"
                     f"<td><a href='cases/{r['case_id']}/'>{r['case_id']}</a></td></tr>")
    lines.append("</table></body></html>")
    path = out / "report.html"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
