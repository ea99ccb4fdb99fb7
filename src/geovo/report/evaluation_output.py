"""Writes the output folder of `geovo evaluate`: JSON/CSV tables, figures and report.html.

Every file is written atomically, so an interrupted run never leaves a file
that looks complete but is not.
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from geovo.evaluation import EvaluationResult
from geovo.io.atomic import atomic_write_bytes, atomic_write_text, json_text
from geovo.metrics import ape_keys
from geovo.report import figures, html

SUMMARY_KEYS = (
    "offset_s",
    "offset_ci_s",
    "clock_drift_ppm",
    "sync_cost",
    "n_intervals",
    "mse_trans_m2",
    "mae_trans_m",
    "mse_rot_deg2",
    "mae_rot_deg",
    "scale_error_median",
    "align_rotation_deg",
    "align_rotation_ci_deg",
    "ape_alignment",
    "ape_*_rmse_m",  # the named APE keys present (expand_keys): ape_auto_rmse_m, ape_se3_...
    "final_drift_percent",
)

REPORT_KEYS = (
    "offset_s", "offset_ci_s", "clock_model", "clock_drift_ppm", "clock_drift_ci_ppm",
    "clock_stage", "clock_windows",
    "sync_cost", "n_intervals", "n_low_speed",
    "offset_decided_by", "offset_position_rms_m", "offset_runner_up_s",
    "offset_runner_up_cost_ratio", "offset_runner_up_position_rms_m", "sync_cost_weighted",
    "sync_cost_kind", "sync_vo_scale", "sync_cost_scale_free",
    "mse_trans_m2", "mae_trans_m", "mse_rot_deg2", "mae_rot_deg",
    "mse_trans_m2_highspeed", "mae_trans_m_highspeed",
    "mse_rot_deg2_highspeed", "mae_rot_deg_highspeed",
    "scale_error_median", "scale_error_iqr",
    "align_method", "align_rotation_deg", "align_rotation_ci_deg", "align_heading_deg",
    "align_heading_ci_deg", "align_tilt_deg", "align_tilt_ci_deg", "align_window",
    "align_stretch", "align_scale", "align_degenerate", "lever_arm_m",
    "ape_alignment", "ape_*", "final_drift_percent",
    "gps_distance_m", "vo_distance_m", "geo", "gps_dims", "n_gps_fixes", "n_gps_fixes_overlap",
    "n_poses", "gps_format", "gps_source",
)


def expand_keys(keys, m: dict) -> list[str]:
    """keys with each "ape_*..." pattern replaced by the named APE keys of m that match it
    (its own alignment's first, then e.g. auto's se3 check): names that say the alignment."""
    out: list[str] = []
    for k in keys:
        out += ([a for a in ape_keys(m) if fnmatch.fnmatchcase(a, k)] if k.startswith("ape_*")
                else [k])
    return out


def _csv(header: list[str], rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_cell(x) for x in r])
    return buf.getvalue()


def _cell(x):
    if isinstance(x, (bool, np.bool_)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return "" if not np.isfinite(x) else repr(float(x))
    return x


def intervals_csv(res: EvaluationResult) -> str:
    iv = res.intervals
    t = res.gps_times_overlap_s[1:]
    rows = zip(t, iv.ds_gps_m, iv.ds_vo_m, iv.dphi_gps_deg, iv.dphi_vo_deg, iv.scale,
               iv.low_speed, strict=True)
    return _csv(["t_s", "ds_gps_m", "ds_vo_m", "dphi_gps_deg", "dphi_vo_deg", "scale",
                 "low_speed"], rows)


def aligned_vo_csv(res: EvaluationResult) -> str:
    t_cam = res.vo_times_s
    t_gps = res.gps_time_s(t_cam)
    p = res.vo_aligned_m
    return _csv(["t_camera_s", "t_gps_s", "x_east_m", "y_north_m", "z_up_m"],
                zip(t_cam, t_gps, p[:, 0], p[:, 1], p[:, 2], strict=True))


def sync_curve_csv(res: EvaluationResult) -> str:
    return _csv(["offset_s", "cost_m2"],
                zip(res.sync.curve_offset_s, res.sync.curve_cost_m2, strict=True))


def _dims_note(res: EvaluationResult) -> str:
    if res.gps_dims == 3:
        return ""
    return ("<p class='note'><b>2-D evaluation:</b> the GPS log has no (complete) heights, so "
            "the offset, Δs, Δφ, the alignment and the position errors are computed in the "
            "horizontal plane (east/north); the VO height is not scored.</p>")


FUSED_REPORT_KEYS = (
    "fused_gps_residual_rms_m", "fused_nees", "fused_sigma_h_median_m", "fused_vo_noise",
    "fused_gps_bias", "fused_n_fixes_used", "fused_n_fixes_left_out", "fused_vo_gaps",
    "fused_iterations", "fused_solve_s",
)


def report_html(res: EvaluationResult, pngs: dict[str, bytes], inputs: dict[str, str],
                map_html: str = "") -> str:
    m = res.metrics
    # warnings first: a poorly conditioned alignment or an uncertain offset decides what
    # every number below means
    body = [
        "<h2>Warnings</h2>",
        html.warnings_block(m.get("warnings", [])),
        "<h2>Inputs</h2>",
        html.table(inputs.items(), ("input", "file")),
        "<h2>Summary</h2>",
        _dims_note(res),
        html.mapping_table(m, expand_keys(REPORT_KEYS, m)),
    ]
    if "fused_nees" in m:
        body += ["<h2>Fusion (VO + GPS factor graph)</h2>",
                 html.mapping_table(m, FUSED_REPORT_KEYS)]
    if map_html:
        body += ["<h2>Map: GPS coloured by HDOP, aligned VO, start, alignment window</h2>",
                 map_html]
    captions = {
        "trajectory": "Trajectory from above: GPS vs aligned VO (green: conditioned alignment "
        "window, orange: stretch of the robust fit)",
        "distance": "Travelled distance per GPS interval and scale error",
        "rotation": "Incremental rotation angle Δφ",
        "sync_curve": "Time synchronisation cost J(τ)",
        "sync_rate": "Clock rate: min over τ of J(τ, ρ) against the rate error ρ",
        "gps_hdop": "GPS track coloured by HDOP",
        "fused_residuals": "Fused antenna minus GPS per fix, with 2σ bands (fusion)",
    }
    for name, png in pngs.items():
        body.append(f"<h2>{captions.get(name, name)}</h2>{html.img_tag(png, name)}")
    body.append("<h2>Configuration</h2><pre>"
                + json.dumps(res.config.model_dump(mode="json"), indent=2) + "</pre>")
    return html.page("geovo evaluation", "".join(body))


def write_evaluation(res: EvaluationResult, out_dir: Path, inputs: dict[str, str],
                     title: str = "", georef=None, fusion=None) -> None:
    """Write metrics.json, intervals.csv, aligned_vo.csv, sync_curve.csv, figures, report.

    With `georef` (report.georef_output.GeorefProducts) also the georeferenced files and
    the report's map; with `fusion` (fuse.FusionResult) the fused outputs too
    (report.fuse_output), its metrics in metrics.json and its layer on the map.
    """
    out_dir = Path(out_dir)
    (out_dir / "figures").mkdir(parents=True, exist_ok=True)
    fused_png = None
    layer = None
    if fusion is not None:
        from geovo.report.fuse_output import fused_layer, write_fusion_files

        _, fused_png = write_fusion_files(out_dir, fusion)
        res.metrics.update(fusion.metrics)
        res.metrics["warnings"] = res.metrics["warnings"] + fusion.warnings
    atomic_write_text(out_dir / "metrics.json", json_text(res.metrics))
    atomic_write_text(out_dir / "intervals.csv", intervals_csv(res))
    atomic_write_text(out_dir / "aligned_vo.csv", aligned_vo_csv(res))
    atomic_write_text(out_dir / "sync_curve.csv", sync_curve_csv(res))
    config = {"inputs": inputs, "evaluate": res.config.model_dump(mode="json")}
    atomic_write_text(out_dir / "config.json", json_text(config))
    pngs: dict[str, bytes] = {}
    for name, make in figures.ALL_FIGURES.items():
        fig = make(res, title) if name == "trajectory" else make(res)
        pngs[name] = html.figure_to_png(fig)
        plt.close(fig)
        atomic_write_bytes(out_dir / "figures" / f"{name}.png", pngs[name])
    if fused_png is not None:
        pngs["fused_residuals"] = fused_png
    map_html = ""
    if georef is not None:
        from geovo.report.georef_output import evaluation_map, write_georef

        if fusion is not None:
            layer = fused_layer(georef.frames, fusion, res.gps)
        write_georef(out_dir, res, georef, layer)
        map_html = evaluation_map(res, georef, layer)
    atomic_write_text(out_dir / "report.html", report_html(res, pngs, inputs, map_html))


def evaluate_files(
    poses_path: str | Path,
    gps_path: str | Path,
    frame_times_path: str | Path | None,
    cfg,
    out_dir: str | Path,
    crs: str | None = None,
    gps_topic: str | None = None,
    fuse_cfg=None,
) -> dict:
    """Read inputs, evaluate and write the full output folder; returns metrics.json's dict.

    The library-level equivalent of `geovo evaluate`, for experiment grids and the demo.
    `crs` (e.g. "EPSG:3765") adds projected coordinates to frames_georef.csv; `fuse_cfg`
    (a FuseConfig) also fuses VO and GPS (`evaluate --fuse`).
    """
    from geovo.evaluation import evaluate, load_inputs
    from geovo.georef import projector

    if crs:
        projector(crs)  # a bad --crs fails before the work, not after
    traj, track, read_warnings = load_inputs(poses_path, gps_path, frame_times_path, cfg,
                                              gps_topic)
    res = evaluate(traj, track, cfg, poses_name=str(poses_path))
    # an offset the position stage chose over the Δs minimum stays the first warning
    n_lead = 1 if res.sync.decided_by == "positions" else 0
    res.metrics["warnings"] = (res.metrics["warnings"][:n_lead] + read_warnings
                               + res.metrics["warnings"][n_lead:])
    # Absolute, so `georef --from` finds them from any directory.
    inputs = {
        "poses": os.path.abspath(poses_path),
        "gps": os.path.abspath(gps_path),
        "frame_times": os.path.abspath(frame_times_path) if frame_times_path else "",
    }
    fusion = None
    if fuse_cfg is not None:
        from geovo.fuse import fuse_evaluation
        from geovo.io.timestamps import read_frame_times

        frame_times = None if frame_times_path is None else read_frame_times(frame_times_path)
        fusion = fuse_evaluation(res, frame_times, fuse_cfg, traj, str(poses_path))
    write_evaluation(res, Path(out_dir), inputs, title=Path(poses_path).name,
                     georef=georef_for(res, frame_times_path, crs), fusion=fusion)
    return res.metrics


def georef_for(res: EvaluationResult, frame_times_path: str | Path | None, crs: str | None):
    """Georeferenced products of an evaluation: every frame of the frame-time file."""
    from geovo.io.timestamps import read_frame_times
    from geovo.report.georef_output import georef_products

    frame_times = None if frame_times_path is None else read_frame_times(frame_times_path)
    return georef_products(res, frame_times, crs)
