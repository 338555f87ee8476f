"""Terminal tables of run metrics."""

from __future__ import annotations


def _fmt(values) -> str:
    if isinstance(values, (list, tuple)):
        return "/".join(f"{v:.3g}" for v in values)
    return f"{values:.3g}"


COLUMNS = (("iae", "IAE e1/e2/e3"), ("final_error_norm", "final |e|"),
           ("rms_error_tail", "rms|e| 2nd half"), ("settling_time_s", "settle [s]"),
           ("max_abs_torque_nm", "max|τ| [N·m]"), ("final_gains", "k1/k2/k3 end"),
           ("observer_rms_vs_delta", "F̂−δ rms"))


def metrics_table(rows: list[tuple[str, dict]]) -> str:
    """A fixed-width table, one row per (label, metrics)."""
    header = ["run"] + [title for _, title in COLUMNS]
    body = [[label] + [_fmt(m[key]) for key, _ in COLUMNS] for label, m in rows]
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in [header, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
