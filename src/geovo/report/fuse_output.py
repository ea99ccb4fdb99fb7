"""Writes the outputs of `geovo fuse` and `geovo evaluate --fuse` from a `FusionResult`.

fused_poses.txt (TUM, GPS time: seconds after the first fix), fused_kitti.txt
(every fused frame, local ENU at the first fix), the fused columns of
frames_georef.csv and the fused track of tracks.geojson/.kml and vo.gpx (via
`geovo.io.geoexport`), figures/fused_residuals.png and the fused metrics.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from geovo.fuse import FusionResult
from geovo.georef import FrameGeoref, to_wgs84, utc_iso_ms
from geovo.io.atomic import atomic_write_bytes
from geovo.io.geoexport import FUSED_COLUMNS, FusedLayer
from geovo.io.poses import write_kitti_poses, write_tum_trajectory
from geovo.metrics import ape_keys
from geovo.report import html
from geovo.types import GpsTrack, Trajectory

FUSED_COLOR = "#1f77b4"


def fused_wgs84(fusion: FusionResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """lat, lon, h of every fused frame's camera."""
    return to_wgs84(fusion.frame_poses[:, :3, 3], fusion.origin, "enu")


def fused_layer(frames: FrameGeoref, fusion: FusionResult, gps: GpsTrack) -> FusedLayer:
    """The fused columns for the rows of frames_georef.csv (matched by frame index)."""
    lat, lon, h = fused_wgs84(fusion)
    heading, pitch, roll = fusion.frame_attitude_deg
    sig = np.sqrt(np.diagonal(fusion.frame_cov_enu_m2, axis1=1, axis2=2))
    per_frame = (lat, lon, h, sig[:, 0], sig[:, 1], sig[:, 2], heading, pitch, roll)
    row = np.searchsorted(fusion.frame, frames.frame)
    row = np.clip(row, 0, max(len(fusion.frame) - 1, 0))
    hit = (fusion.frame[row] == frames.frame) if len(fusion.frame) else np.zeros(len(frames), bool)
    cols = {}
    for name, v in zip(FUSED_COLUMNS, per_frame, strict=True):
        cols[name] = np.where(hit, v[row], np.nan)
    return FusedLayer(cols, (lat, lon, h), utc_iso_ms(gps.t0_utc, fusion.frame_t_gps_s))


def residual_figure(fusion: FusionResult):
    """Fused antenna minus GPS at each fix, E/N/U over GPS time, with 2-sigma bands."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    t = fusion.fix_t_gps_s
    r = fusion.fix_residual_m
    s_gps = np.sqrt(fusion.fix_sigma_m**2 + fusion.bias.axis_sigma_m[None] ** 2)
    k = np.searchsorted(fusion.frame_t_gps_s, t).clip(0, len(fusion.frame_t_gps_s) - 1)
    s_fused = np.sqrt(np.diagonal(fusion.frame_cov_enu_m2, axis1=1, axis2=2))[k]
    for i, (ax, name) in enumerate(zip(axes, ("east", "north", "up"), strict=True)):
        if i == 2 and np.all(fusion.fix_sigma_m[:, 2] > 1e3):
            ax.text(0.5, 0.5, "no GPS heights", transform=ax.transAxes, ha="center")
            continue
        ax.fill_between(t, -2 * s_gps[:, i], 2 * s_gps[:, i], color="0.85",
                        label="2σ of the GPS error model (white + bias)")
        ax.fill_between(t, -2 * s_fused[:, i], 2 * s_fused[:, i], color=FUSED_COLOR, alpha=0.3,
                        label="2σ of the fused position")
        ax.plot(t, r[:, i], ".", ms=3, color="k", label="fused − GPS")
        ax.plot(t, -fusion.bias_m[:, i], "-", lw=1, color="#d62728",
                label="− estimated GPS bias")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right", ncol=2)
    axes[-1].set_xlabel("GPS time [s after the first fix]")
    fig.suptitle("Fused antenna position minus GPS fix")
    fig.tight_layout()
    return fig


def write_fusion_files(out_dir: str | Path, fusion: FusionResult) -> tuple[list[Path], bytes]:
    """fused_poses.txt, fused_kitti.txt, figures/fused_residuals.png; (paths, the PNG)."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    tum = out / "fused_poses.txt"
    write_tum_trajectory(tum, Trajectory(fusion.frame_poses, fusion.frame_t_gps_s))
    kitti = out / "fused_kitti.txt"
    write_kitti_poses(kitti, Trajectory(fusion.frame_poses))
    fig = residual_figure(fusion)
    png = html.figure_to_png(fig)
    plt.close(fig)
    fig_path = out / "figures" / "fused_residuals.png"
    atomic_write_bytes(fig_path, png)
    return [tum, kitti, fig_path], png


def fuse_files(poses_path: str | Path, gps_path: str | Path,
               frame_times_path: str | Path | None, cfg, fuse_cfg, out_dir: str | Path,
               crs: str | None = None, offset_s: float | None = None,
               metrics: dict | None = None) -> tuple[dict, list[Path]]:
    """`geovo fuse`: read, synchronise (or take the clock), fuse and write the folder.

    The clock: `metrics` of an evaluate folder (offset and rate), else `offset_s`, else
    the offset search of `geovo evaluate`. The evaluation's alignment at that offset is
    the initial guess. Returns (metrics.json's dict, the files written).
    """
    from geovo.evaluation import evaluate, load_inputs
    from geovo.fuse import fuse
    from geovo.georef import timing_from_metrics
    from geovo.io.atomic import atomic_write_text, json_text
    from geovo.io.timestamps import read_frame_times
    from geovo.report.georef_output import (
        evaluation_timing,
        georef_products,
        write_georef,
        write_map_page,
    )

    a = cfg.align
    timing = (None if metrics is None else
              timing_from_metrics(metrics, a.method, a.n_intervals, a.start_interval))
    known = timing.offset_s if timing is not None else offset_s
    if known is not None:
        cfg = cfg.model_copy(update={"sync": cfg.sync.model_copy(update={"offset_s": known})})
    traj, track, read_warnings = load_inputs(poses_path, gps_path, frame_times_path, cfg)
    res = evaluate(traj, track, cfg, poses_name=str(poses_path))
    timing = timing or evaluation_timing(res)
    frame_times = None if frame_times_path is None else read_frame_times(frame_times_path)
    al = res.alignment
    fusion = fuse(traj, track, timing, al.rotation, al.translation_m, fuse_cfg,
                  cfg.lever_arm_m, frame_times, str(poses_path))
    prod = georef_products(res, frame_times, crs, timing)
    layer = fused_layer(prod.frames, fusion, track)
    out = Path(out_dir)
    files = write_georef(out, res, prod, layer)
    files.append(write_map_page(out / "map.html", res, prod,
                                f"geovo fuse: {Path(poses_path).name}", layer))
    written, _ = write_fusion_files(out, fusion)
    files += written
    inputs = {"poses": os.path.abspath(poses_path), "gps": os.path.abspath(gps_path),
              "frame_times": os.path.abspath(frame_times_path) if frame_times_path else ""}
    doc = {
        "offset_s": timing.offset_s, "clock_rate": timing.clock_rate,
        "clock_t0_s": timing.clock_t0_s,
        "align_window": list(timing.align_window) if timing.align_window else None,
        "init_align_method": al.method, "init_align_rotation_deg": float(al.rotation_deg),
        # the initial alignment's APE, named by it (README "Names of the absolute errors")
        "ape_alignment": res.metrics["ape_alignment"],
        **{k: res.metrics[k] for k in ape_keys(res.metrics)}, "crs": crs,
        **fusion.metrics,
        "warnings": read_warnings + res.metrics["warnings"] + fusion.warnings,
    }
    atomic_write_text(out / "metrics.json", json_text(doc))
    atomic_write_text(out / "config.json", json_text(
        {"inputs": inputs, "evaluate": cfg.model_dump(mode="json"),
         "fuse": fuse_cfg.model_dump(mode="json")}))
    files += [out / "metrics.json", out / "config.json"]
    return doc, files
