"""PNG figures of a run matching the paper's Figs. 3–6 (matplotlib, Agg back end)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tools.tracking.metrics import total_disturbance
from tools.tracking.simulation import SimulationResult


def pyplot():
    """matplotlib's pyplot on the Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run(res: SimulationResult, out_dir: str | Path, label: str = "") -> list[Path]:
    """Write fig3_trajectory.png … fig6_disturbance.png into ``out_dir``; returns the paths."""
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = res["t"]
    title = f" ({label})" if label else ""
    paths = []

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(res["x"], res["y"], "C0", lw=2.5, alpha=0.6, label="robot")
    ax.plot(res["x_r"], res["y_r"], "k--", lw=1, label="reference")
    ax.plot(res["x"][0], res["y"][0], "C0o")
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="Fig. 3 trajectory" + title, aspect="equal")
    ax.legend()
    paths.append(save_figure(fig, out / "fig3_trajectory.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, lab in (("e1", "e1 [m]"), ("e2", "e2 [m]"), ("e3", "e3 [rad]")):
        ax.plot(t, res[name], label=lab)
    ax.set(xlabel="t [s]", ylabel="posture error", title="Fig. 4 posture errors" + title)
    ax.legend()
    ax.grid(True)
    paths.append(save_figure(fig, out / "fig4_posture_error.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    for name in ("k1", "k2", "k3"):
        ax.plot(t, res[name], label=name)
    ax.set(xlabel="t [s]", ylabel="gain", title="Fig. 5 control gains" + title)
    ax.legend()
    ax.grid(True)
    paths.append(save_figure(fig, out / "fig5_gains.png"))

    total = total_disturbance(res)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, (ax, unit) in enumerate(zip(axes, ("N", "N·m"))):
        ax.plot(t, total[:, i], "C2", lw=0.8, alpha=0.7, label=f"F{i + 1} = (M̄V̇c + δ){i + 1}")
        ax.plot(t, res[f"f{i + 1}"], "C3", lw=0.8, label=f"F̂{i + 1}")
        ax.plot(t, res[f"delta{i + 1}"], "k", lw=1.5, label=f"δ{i + 1}")
        lim = np.percentile(np.abs(np.concatenate((res[f"delta{i + 1}"], res[f"f{i + 1}"]))), 99)
        ax.set(ylabel=f"[{unit}]", ylim=(-1.5 * lim - 0.5, 1.5 * lim + 0.5))
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True)
    axes[0].set_title("Fig. 6 disturbance and its estimate" + title)
    axes[1].set_xlabel("t [s]")
    paths.append(save_figure(fig, out / "fig6_disturbance.png"))
    return paths


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` (PNG, 110 dpi) and free it; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    fig.clf()
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
