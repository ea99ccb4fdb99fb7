"""The "vo" task kind: run geovo's stereo VO on a dataset, then score it against GPS and/or
ground truth; synthetic drives are generated once per experiment by `prepare`.

Run parameters are VOConfig fields. Nested fields may be given by their dotted
path (`estimator.disparity_floor_px`) or, when the leaf name is unique in
VOConfig, by the leaf alone (`disparity_floor_px`). Metrics are prefixed
`gps.` (METHOD §3-5, via geovo.report.evaluation_output.evaluate_files) and
`gt.` (APE/RPE/KITTI segments via geovo.metrics; the APE under the names and by the
function of `geovo run --evaluate`: gt.ape_se3_rmse_m, gt.ape_origin_rmse_m, ...).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from geovo.errors import DataError
from geovo.experiment.datasets import prepare_synthetic
from geovo.experiment.grid import Run
from geovo.experiment.records import write_track
from geovo.experiment.registry import TaskKind, register
from geovo.experiment.spec import DatasetSpec

# Directions that the report's rule (geovo.report.experiment_report.SCORE_PATTERNS: scores
# are lower-is-better, everything else has no direction) does not give by itself.
BETTER: dict[str, Any] = {
    "gps.scale_error_median": 1.0,
    "gps.scale_error_median_highspeed": 1.0,
    "vo.median_matches": "higher",
    "vo.median_inliers": "higher",
}


def _vo_config_model() -> type[BaseModel]:
    from geovo.vo.config import VOConfig

    return VOConfig


@cache
def _leaf_paths() -> dict[str, str]:
    """Unique leaf field name -> dotted path in VOConfig (ambiguous leaves are left out)."""
    paths: dict[str, list[str]] = {}

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, f in model.model_fields.items():
            ann = f.annotation
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                walk(ann, prefix + name + ".")
            else:
                paths.setdefault(name, []).append(prefix + name)

    walk(_vo_config_model(), "")
    return {k: v[0] for k, v in paths.items() if len(v) == 1}


def normalise(flat: dict[str, Any]) -> dict[str, Any]:
    leaves = _leaf_paths()
    return {(k if "." in k else leaves.get(k, k)): v for k, v in flat.items()}


def _gt_frame_plan(positions_cam_m: np.ndarray) -> dict[str, np.ndarray]:
    """Camera frame (x right, y down, z forward) -> plan view x right, y forward, z up."""
    p = positions_cam_m
    return {"x_m": p[:, 0], "y_m": p[:, 2], "z_m": -p[:, 1]}


def _flat_numbers(prefix: str, d: dict) -> dict[str, float]:
    out = {}
    for k, v in d.items():
        if isinstance(v, bool):
            out[prefix + k] = float(v)
        elif isinstance(v, int | float) and np.isfinite(v):
            out[prefix + k] = float(v)
    return out


def _frame_index(vo_dir: Path, n_poses: int, frame_step: int) -> np.ndarray:
    """Dataset frame of every pose: frames.csv's index column, else i * frame_step."""
    f = vo_dir / "frames.csv"
    if f.exists():
        idx = np.loadtxt(f, delimiter=",", skiprows=1, usecols=0, dtype=np.int64, ndmin=1)
        if idx.shape == (n_poses,):
            return idx
    return np.arange(n_poses) * frame_step


def _ground_truth(ds: DatasetSpec):
    """All-frame ground truth: the explicit file, else what the dataset reader provides."""
    if ds.ground_truth:
        from geovo.io.poses import read_poses

        return read_poses(ds.ground_truth)
    from geovo.io.datasets import open_sequence

    seq = open_sequence(Path(ds.path))
    if seq.ground_truth is not None and seq.ground_truth_by_time:
        # its own clock (EuRoC's 200 Hz): one pose per frame, at the frame's time
        from geovo.types import Trajectory

        return Trajectory(seq.ground_truth_at(np.arange(len(seq))), seq.timestamps_s)
    frames = seq.ground_truth_frames
    if seq.ground_truth is not None and frames is not None and not np.array_equal(
            frames, np.arange(len(seq.ground_truth))):
        # _gt_metrics indexes the truth by frame: a drive's key-frame truth would misalign
        raise DataError(f"{seq.ground_truth_source}: the truth of {frames.size} of "
                        f"{len(seq)} frames only; an experiment needs one pose per frame "
                        "(a simulated drive with keyframe_step 1)")
    return seq.ground_truth


def _gt_metrics(run_dir: Path, gt_all, est, frame_index: np.ndarray, source: str,
                eval_cfg) -> tuple[dict[str, float], list[str]]:
    from geovo import metrics as m
    from geovo.types import Trajectory

    idx = frame_index
    if idx[-1] >= len(gt_all):
        raise DataError(f"{source}: {len(gt_all)} poses, but the VO reached frame {idx[-1]}")
    g = gt_all.poses[idx]
    gt = Trajectory(np.linalg.inv(g[0]) @ g)  # in the first key-frame's camera, like the VO
    warnings: list[str] = []
    rpe_t = m.rpe(gt, est, 1, "translation")
    rpe_r = m.rpe(gt, est, 1, "rotation_angle_deg")
    dist_m = float(np.sum(np.linalg.norm(np.diff(gt.positions_m, axis=0), axis=1)))
    # the APE of `geovo run --evaluate` (same function, same key-frames), named by alignment
    out = _flat_numbers("gt.", m.ground_truth_ape_fields(gt, est))
    out.update({"gt.rpe_trans_rmse_m": rpe_t.rmse, "gt.rpe_rot_rmse_deg": rpe_r.rmse,
                "gt.distance_m": dist_m, "gt.n_poses": len(gt)})
    short = m.short_path_warning(dist_m, ratios="drift % and KITTI segment % and deg/m")
    if short is not None:  # per-metre ratios over millimetres: left out, with the reason
        warnings.append(f"gt: {short}")
        write_track(run_dir / "track_reference_gt.csv", _gt_frame_plan(gt.positions_m))
        est_o = m.aligned_poses(gt, est, "origin")[:, :3, 3]
        write_track(run_dir / "track_estimate_gt.csv", _gt_frame_plan(est_o))
        return out, warnings
    out["gt.final_drift_percent"] = float(
        100 * np.linalg.norm(est.positions_m[-1] - gt.positions_m[-1]) / dist_m)
    lengths = tuple(eval_cfg.metrics.segment_lengths_m)
    if dist_m <= min(lengths):
        # Short sequence: KITTI's 100..800 m never fit; use quarters of the path instead.
        lengths = tuple(float(round(dist_m * f, 1)) for f in (0.25, 0.5, 0.75))
        warnings.append(f"gt: sequence is {dist_m:.1f} m long; KITTI segments of {lengths} m")
    step = max(1, round(eval_cfg.metrics.segment_step_frames / max(1, np.median(np.diff(idx)))))
    seg = m.kitti_segment_errors(gt.poses, est.poses, lengths, step)
    out["gt.kitti_t_err_percent"] = seg.translation_percent
    out["gt.kitti_r_err_deg_per_m"] = seg.rotation_deg_per_m
    write_track(run_dir / "track_reference_gt.csv", _gt_frame_plan(gt.positions_m))
    est_o = m.aligned_poses(gt, est, "origin")[:, :3, 3]
    write_track(run_dir / "track_estimate_gt.csv", _gt_frame_plan(est_o))
    return out, warnings


def _gps_metrics(run_dir: Path, ds: DatasetSpec, vo_dir: Path, frame_step: int,
                 eval_cfg) -> tuple[dict[str, float], list[str], list[str]]:
    from geovo.geo import from_local_m, track_to_local_m
    from geovo.io.gps import read_gps
    from geovo.report.evaluation_output import evaluate_files

    # With a frame-time file pose i is frame i*k; without one the TUM stamps of the VO
    # (the dataset's own timestamps) time the poses.
    if ds.frame_times:
        poses_path, fmt = vo_dir / "poses_kitti.txt", "kitti"
    else:
        poses_path, fmt = vo_dir / "poses_tum.txt", "tum"
    cfg = eval_cfg.model_copy(update={"frame_step": frame_step, "poses_format": fmt})
    ev_dir = run_dir / "evaluation"
    metrics = evaluate_files(poses_path, ds.gps, ds.frame_times, cfg, ev_dir)
    out = _flat_numbers("gps.", metrics)
    track = read_gps(ds.gps)
    gps_local = track_to_local_m(track, cfg.geo)
    h0 = float(track.height_m[0]) if np.isfinite(track.height_m[0]) else 0.0
    origin = (float(track.lat_deg[0]), float(track.lon_deg[0]), h0)
    aligned = np.loadtxt(ev_dir / "aligned_vo.csv", delimiter=",", skiprows=1, ndmin=2)[:, 2:5]
    gps_xyz = np.nan_to_num(gps_local)
    write_track(run_dir / "track_reference.csv",
                {"x_m": gps_xyz[:, 0], "y_m": gps_xyz[:, 1], "z_m": gps_xyz[:, 2]})
    write_track(run_dir / "track_estimate.csv",
                {"x_m": aligned[:, 0], "y_m": aligned[:, 1], "z_m": aligned[:, 2]})
    lat, lon, _ = from_local_m(np.nan_to_num(aligned), origin, cfg.geo)
    write_track(run_dir / "track_estimate_wgs84.csv", {"lat_deg": lat, "lon_deg": lon})
    write_track(run_dir / "track_reference_wgs84.csv",
                {"lat_deg": track.lat_deg, "lon_deg": track.lon_deg})
    figures = sorted(str(p.relative_to(run_dir)) for p in (ev_dir / "figures").glob("*.png"))
    return out, [str(w) for w in metrics.get("warnings", [])], figures


def vo_run(run: Run, run_dir: Path) -> dict[str, Any]:
    import cv2

    from geovo.config import EvaluateConfig
    from geovo.vo.pipeline import run_to_dir

    cv2.setNumThreads(1)  # one run per worker process: no oversubscription of the cores
    cfg = KIND.params(run.params)
    ds = run.dataset
    if ds.path is None:
        raise DataError(f"dataset {ds.name}: no folder (synthetic data was not prepared)")
    vo_dir = run_dir / "vo"
    run_to_dir(Path(ds.path), vo_dir, cfg)
    poses_path = vo_dir / "poses_kitti.txt"
    metrics: dict[str, float] = {}
    warnings: list[str] = []
    figures: list[str] = []
    if cfg.estimator.floor_policy == "signed" and any(
            k.split(".")[-1] == "disparity_floor_px" for k in run.params):
        warnings.append("vo: estimator.disparity_floor_px has no effect with floor_policy "
                        "signed (the default: far points keep their signed inverse depth); "
                        "set floor_policy clamp or drop to study the floor")
    summary_path = vo_dir / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        metrics.update(_flat_numbers("vo.", summary))
    eval_cfg = EvaluateConfig.model_validate(run.evaluation.get("config", {}))
    have_ll = False
    if run.evaluation.get("ground_truth", True):
        gt_all = _ground_truth(ds)
        if gt_all is not None:
            from geovo.io.poses import read_poses

            est = read_poses(poses_path, "kitti")
            idx = _frame_index(vo_dir, len(est), cfg.frame_step)
            m, w = _gt_metrics(run_dir, gt_all, est, idx, ds.ground_truth or ds.path, eval_cfg)
            metrics.update(m)
            warnings += w
    if run.evaluation.get("gps", True) and ds.gps:
        m, w, figures = _gps_metrics(run_dir, ds, vo_dir, cfg.frame_step, eval_cfg)
        metrics.update(m)
        warnings += w
        have_ll = True
    outputs: dict[str, Any] = {"poses_kitti": "vo/poses_kitti.txt", "figures": figures}
    if (run_dir / "track_estimate_gt.csv").exists():
        outputs.update(track_estimate_gt="track_estimate_gt.csv",
                       track_reference_gt="track_reference_gt.csv")
        outputs["reference_label_gt"] = "ground truth"
    if (run_dir / "track_estimate.csv").exists():  # the GPS frame (aligned VO)
        outputs.update(track_estimate="track_estimate.csv", track_reference="track_reference.csv")
        outputs["reference_label"] = "GPS"
    if have_ll:
        outputs.update(track_estimate_wgs84="track_estimate_wgs84.csv",
                       track_reference_wgs84="track_reference_wgs84.csv")
    return {"metrics": metrics, "better": BETTER, "outputs": outputs, "warnings": warnings}


# synthetic drives: rendered once per experiment, as chunks of frames on the workers
KIND = register(TaskKind("vo", _vo_config_model(), vo_run, prepare_synthetic, normalise))
