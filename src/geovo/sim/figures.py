"""Figures of the baseline study (matplotlib Agg): trajectories per floor, error vs baseline.

Functions return Figures and PNG bytes; the caller writes them (atomically).
"""

from __future__ import annotations

import io

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from geovo.sim.study import StudyResult, aggregate  # noqa: E402


def png_bytes(fig: Figure) -> bytes:
    """PNG without a timestamp or version in the metadata (byte-identical reruns)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def trajectories_figure(result: StudyResult, seed: int = 0) -> Figure:
    """Top view (x right, z forward of camera 0) of each baseline's estimate; a panel per floor."""
    cfg = result.config
    floors = cfg.floors_px
    fig, axes = plt.subplots(1, len(floors), figsize=(5.5 * len(floors), 5.5), squeeze=False)
    cmap = plt.get_cmap("viridis")
    true = result.true_positions_m[seed]
    for ax, floor in zip(axes[0], floors, strict=True):
        ax.plot(true[:, 0], true[:, 2], "k-", lw=2.5, label="truth")
        for i, b in enumerate(cfg.baselines_m):
            run = next(
                r for r in result.runs
                if r.seed == seed and r.baseline_m == b and r.floor_px == floor
            )
            p = run.positions_m
            color = cmap(i / max(1, len(cfg.baselines_m) - 1))
            ax.plot(p[:, 0], p[:, 2], "-", color=color, lw=1.2, label=f"b = {b:g} m")
        ax.set_title(f"disparity floor {floor:g} px (seed {seed})")
        ax.set_xlabel("x (right) [m]")
        ax.set_ylabel("z (forward) [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def error_figure(result: StudyResult) -> Figure:
    """Final position error (% of travelled distance) vs baseline, one line per floor."""
    agg = aggregate(result)["groups"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for floor in result.config.floors_px:
        g = [x for x in agg if x["floor_px"] == floor]
        b = np.array([x["baseline_m"] for x in g])
        m = np.array([x["final_error_pct"]["mean"] for x in g])
        s = np.array([x["final_error_pct"]["std"] for x in g])
        order = np.argsort(b)
        ax.errorbar(b[order], m[order], yerr=s[order], marker="o", capsize=3,
                    label=f"floor {floor:g} px")
    ax.set_xscale("log")
    ax.set_xticks(list(result.config.baselines_m))
    ax.set_xticklabels([f"{b:g}" for b in result.config.baselines_m])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.set_xlabel("baseline [m]")
    ax.set_ylabel("final position error [% of distance]")
    ax.set_title(f"baseline study, mean ± std over {result.config.seeds} seed(s)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    return fig
