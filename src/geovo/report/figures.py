"""The figures of a GPS evaluation (METHOD §5), drawn with matplotlib's Agg backend.

Each function takes the EvaluationResult and returns a Figure; the caller saves it.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from geovo.evaluation import EvaluationResult  # noqa: E402


def trajectory_figure(res: EvaluationResult, title: str = "") -> Figure:
    """GPS track and aligned VO seen from above, start marked."""
    fig, ax = plt.subplots(figsize=(7, 6))
    g = res.gps_local_m
    ax.plot(g[:, 0], g[:, 1], ".-", color="tab:blue", lw=1, ms=3, label="GPS")
    ax.plot(res.vo_aligned_m[:, 0], res.vo_aligned_m[:, 1], "-", color="tab:red", lw=1.2,
            label=f"VO aligned ({res.alignment.method})")
    start = res.vo_at_gps_aligned_m[0]
    ax.plot(*start[:2], "o", ms=9, mfc="none", mec="k", label="start")
    _draw_align_window(ax, res)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title or "Trajectory from above")
    fig.tight_layout()
    return fig


def _draw_align_window(ax, res: EvaluationResult) -> None:
    """Mark the GPS fixes the alignment used: the conditioned window and the fit stretch."""
    a = res.alignment
    g = res.gps_local_m[res.overlap]
    if a.stretch is not None:
        i, j = a.stretch
        ax.plot(g[i:j + 2, 0], g[i:j + 2, 1], "-", color="tab:orange", lw=6, alpha=0.3,
                zorder=0, label=f"alignment fit, intervals {i}..{j}")
    if a.window is not None:
        i, j = a.window
        ax.plot(g[i:j + 2, 0], g[i:j + 2, 1], "-", color="tab:green", lw=3, alpha=0.8,
                zorder=1, label=f"conditioned window, intervals {i}..{j}")
    elif a.method == "first-n":
        i = res.config.align.start_interval
        j = i + res.config.align.n_intervals - 1
        ax.plot(g[i:j + 2, 0], g[i:j + 2, 1], "-", color="tab:green", lw=3, alpha=0.8,
                zorder=1, label=f"first-n window, intervals {i}..{j}")


def _interval_times(res: EvaluationResult) -> np.ndarray:
    return res.gps_times_overlap_s[1:]


def distance_figure(res: EvaluationResult) -> Figure:
    """Δs per GPS interval for GPS and VO, and the scale error Δs_gps / Δs_vo."""
    iv = res.intervals
    t = _interval_times(res)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(t, iv.ds_gps_m, ".-", lw=1, label="GPS")
    a1.plot(t, iv.ds_vo_m, ".-", lw=1, label="VO")
    low = iv.low_speed
    if low.any():
        a1.plot(t[low], iv.ds_gps_m[low], "x", color="grey", label="low speed")
    a1.set_ylabel("Δs per interval [m]")
    a1.grid(alpha=0.3)
    a1.legend()
    a2.plot(t, iv.scale, ".-", color="tab:green", lw=1)
    a2.axhline(1.0, color="k", lw=0.8)
    med = np.nanmedian(iv.scale) if np.isfinite(iv.scale).any() else np.nan
    a2.set_title(f"scale error Δs_gps/Δs_vo (median {med:.3f})", fontsize=9)
    finite = iv.scale[np.isfinite(iv.scale) & ~low]
    if finite.size:
        lo, hi = np.percentile(finite, [1, 99])
        pad = 0.1 * (hi - lo + 1e-3)
        a2.set_ylim(lo - pad, hi + pad)
    a2.set_ylabel("scale")
    a2.set_xlabel("GPS time [s]")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def rotation_figure(res: EvaluationResult) -> Figure:
    """Δφ (turn angle between consecutive increments) for GPS and VO."""
    iv = res.intervals
    t = _interval_times(res)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(t, iv.dphi_gps_deg, ".-", lw=1, label="GPS")
    ax.plot(t, iv.dphi_vo_deg, ".-", lw=1, label="VO")
    ax.set_xlabel("GPS time [s]")
    ax.set_ylabel("Δφ [deg]")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def _thin_keep_minima(x: np.ndarray, y: np.ndarray, max_points: int = 20000):
    """Thin a long curve for plotting by keeping each bin's minimum (the sync minima matter)."""
    if x.size <= max_points:
        return x, y
    bins = np.array_split(np.arange(x.size), max_points)
    keep = [b[np.nanargmin(y[b])] if np.isfinite(y[b]).any() else b[0] for b in bins]
    return x[keep], y[keep]


def sync_curve_figure(res: EvaluationResult) -> Figure:
    """J(tau) with the chosen minimum."""
    s = res.sync
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.5))
    x, y = np.asarray(s.curve_offset_s), np.asarray(s.curve_cost_m2)
    for ax, zoom in ((a1, False), (a2, True)):
        if x.size:
            sel = np.abs(x - s.offset_s) <= 5.0 if zoom else np.ones_like(x, dtype=bool)
            ax.plot(*_thin_keep_minima(x[sel], y[sel]), "-", lw=1)
        ax.axvline(s.offset_s, color="tab:red", lw=0.8)
        ax.plot([s.offset_s], [s.cost_m2], "o", color="tab:red",
                label=f"τ = {s.offset_s:.3f} s, J = {s.cost_m2:.4f} m²")
        ax.set_xlabel("offset τ [s]")
        ax.set_ylabel("J(τ) [m²]")
        ax.grid(alpha=0.3)
    a1.set_title("sync cost over the search range", fontsize=9)
    a2.set_title("around the minimum (±5 s)", fontsize=9)
    a2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def sync_rate_figure(res: EvaluationResult) -> Figure:
    """Companion of J(tau): the profile min over tau of J(tau, rho) against the clock rate."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    c = res.clock
    if c is None or c.rate_curve_ppm.size == 0:
        ax.set_title("no clock-rate profile (too few intervals)", fontsize=9)
    else:
        ax.plot(c.rate_curve_ppm, c.rate_curve_cost_m2, ".-", lw=1)
        if c.model == "affine":
            lo = max(c.rate_ci_ppm[0], float(c.rate_curve_ppm[0]))
            hi = min(c.rate_ci_ppm[1], float(c.rate_curve_ppm[-1]))
            stage = (f"refined on positions, {c.n_windows} windows"
                     if c.stage == "positions" else "Δs profile")
            ax.axvspan(lo, hi, color="tab:red", alpha=0.15, label=f"95 % interval ({stage})")
            ax.axvline(c.drift_ppm, color="tab:red", lw=0.8,
                       label=f"ρ = {c.drift_ppm:.1f} ppm, τ = {c.offset_s:.4f} s")
            ax.legend(fontsize=8)
            if c.stage == "positions":
                ax.set_title("Δs profile (coarse stage); the estimate is the position "
                             "refinement", fontsize=9)
        else:
            ax.axvline(0.0, color="k", lw=0.8)
            ax.set_title("offset clock model (ρ = 0); a minimum away from 0 means drift",
                         fontsize=9)
    ax.set_xlabel("camera clock rate error ρ [ppm]")
    ax.set_ylabel("min over τ of J(τ, ρ) [m²]")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def hdop_figure(res: EvaluationResult) -> Figure:
    """GPS track coloured by HDOP (grey when the log has none)."""
    g = res.gps_local_m
    fig, ax = plt.subplots(figsize=(7, 6))
    hdop = res.gps.hdop
    if np.isfinite(hdop).any():
        sc = ax.scatter(g[:, 0], g[:, 1], c=hdop, s=12, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="HDOP")
    else:
        ax.plot(g[:, 0], g[:, 1], ".", color="grey")
        ax.set_title("GPS track (no HDOP in this log)")
    ax.plot(*g[0, :2], "o", ms=9, mfc="none", mec="k", label="first fix")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


ALL_FIGURES = {
    "trajectory": trajectory_figure,
    "distance": distance_figure,
    "rotation": rotation_figure,
    "sync_curve": sync_curve_figure,
    "sync_rate": sync_rate_figure,
    "gps_hdop": hdop_figure,
}
