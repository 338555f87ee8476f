"""The per-window timeline of an analysis: ``timeline.parquet`` (one row per interface and window)
and one PNG, so that in an hour-long capture the minute where the jitter came stands out."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # pyarrow is imported when the Parquet file is written, not by every analysis
    import pyarrow as pa

PLOTTED = (("sync_period_max_us", "SYNC period max [µs]"), ("sync_jitter_p99_us", "SYNC jitter p99 [µs]"),
           ("tpdo_response_p99_us", "TPDO response p99 [µs]"), ("bus_load", "bus load"),
           ("late_tpdos", "late TPDOs"), ("missing_tpdos", "missing TPDOs"))


def table(rows_by_iface: dict[str, list[dict]]) -> pa.Table:
    import pyarrow as pa

    rows = [{"interface": name, **r} for name, rs in rows_by_iface.items() for r in rs]
    if not rows:
        return pa.table({"interface": pa.array([], pa.string()), "t_s": pa.array([], pa.float64())})
    cols = list(dict.fromkeys(k for r in rows for k in r))
    return pa.table({c: [r.get(c) for r in rows] for c in cols})


def worst_windows(rows_by_iface: dict[str, list[dict]], n: int = 3) -> list[dict]:
    """The windows with the largest SYNC jitter p99 (ties: most late + missing TPDOs)."""
    flat = [{"interface": name, **r} for name, rs in rows_by_iface.items() for r in rs
            if r.get("sync_jitter_p99_us") is not None]
    flat.sort(key=lambda r: (r["sync_jitter_p99_us"], (r.get("late_tpdos") or 0) + (r.get("missing_tpdos") or 0)),
              reverse=True)
    keys = ("interface", "t_s", "sync_period_max_us", "sync_jitter_p99_us", "late_tpdos", "missing_tpdos",
            "emcy", "nmt", "gaps")
    return [{k: r[k] for k in keys if k in r} for r in flat[:n]]


def write_timeline(rows_by_iface: dict[str, list[dict]], out_dir: str | Path, window_s: float) -> list[Path]:
    """``out_dir/timeline.parquet`` and ``out_dir/timeline.png``; returns both paths."""
    import pyarrow.parquet as pq

    from tools.tracking.plots import pyplot, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(table(rows_by_iface), out / "timeline.parquet")
    plt = pyplot()
    extra = any("gaps" in r for rs in rows_by_iface.values() for r in rs)
    panels = [*PLOTTED, ("events", "EMCY / NMT events")] + ([("gaps", "predicted gaps")] if extra else [])
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 1.7 * len(panels)), sharex=True)
    for ax, (key, label) in zip(axes, panels):
        for name, rs in rows_by_iface.items():
            t = [r["t_s"] for r in rs]
            if key == "events":
                ax.step(t, [r.get("emcy", 0) for r in rs], where="post", label=f"{name} EMCY")
                ax.step(t, [r.get("nmt", 0) for r in rs], where="post", label=f"{name} NMT", linestyle="--")
            else:
                y = [r.get(key) for r in rs]
                ax.plot(t, [float("nan") if v is None else v for v in y], drawstyle="steps-post", label=name)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"timeline, {window_s:g} s windows")
    axes[-1].set_xlabel("t since the log's first frame [s]")
    return [out / "timeline.parquet", save_figure(fig, out / "timeline.png")]
