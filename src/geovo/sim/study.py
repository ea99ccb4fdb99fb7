"""The baseline study of METHOD §7: the same drive with several baselines x disparity floors.

For every seed the street, the drive, the tracker's lifetimes and the pixel
noise are drawn once; every baseline sees that same world (paired design), and
both floors of a baseline get the identical matches and RANSAC seed, so any
difference between floors is the floor's. The matches go through
`geovo.vo.estimate.make_estimator` — the VO's own estimator, not a copy.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from geovo.errors import DataError
from geovo.io.atomic import json_text
from geovo.sim.camera import make_camera
from geovo.sim.config import StudyConfig
from geovo.sim.motion import frame_count, make_motion
from geovo.sim.project import iter_matches, unoccluded_masks
from geovo.sim.world import make_street
from geovo.vo.config import EstimatorConfig
from geovo.vo.estimate import make_estimator

# independent random streams per seed: np.random.default_rng([seed, STREAM])
STREAM_WORLD, STREAM_MOTION, STREAM_NOISE, STREAM_TRACK, STREAM_RANSAC = 1, 2, 3, 4, 5

CSV_FIELDS = (
    "baseline_m", "floor_px", "seed", "final_error_m", "final_error_pct", "scale_ratio",
    "mean_rpe_m", "failed_frames",
)


@dataclass(frozen=True)
class RunResult:
    """One baseline x floor x seed run: metrics and the estimated key-frame positions."""

    baseline_m: float
    floor_px: float
    seed: int
    final_error_m: float
    final_error_pct: float
    scale_ratio: float
    mean_rpe_m: float
    failed_frames: int
    positions_m: np.ndarray  # (K, 3) estimated, frame-0 camera coordinates


@dataclass(frozen=True)
class StudyResult:
    runs: tuple[RunResult, ...]
    true_positions_m: dict[int, np.ndarray]  # seed -> (K, 3) true key-frame positions
    config: StudyConfig


def chain(rel: list[np.ndarray]) -> np.ndarray:
    """(K+1, 4, 4) poses from relative motions: pose_k = pose_{k-1} @ T_prev_cur."""
    out = [np.eye(4)]
    for t in rel:
        out.append(out[-1] @ t)
    return np.stack(out)


def trajectory_metrics(est: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Final error (m, % of travelled), travelled-distance ratio, mean RPE (1 step, m)."""
    d_true = np.linalg.norm(np.diff(true[:, :3, 3], axis=0), axis=1)
    d_est = np.linalg.norm(np.diff(est[:, :3, 3], axis=0), axis=1)
    travelled = float(d_true.sum())
    final = float(np.linalg.norm(est[-1, :3, 3] - true[-1, :3, 3]))
    rel_true = np.linalg.inv(true[:-1]) @ true[1:]
    rel_est = np.linalg.inv(est[:-1]) @ est[1:]
    err = np.linalg.inv(rel_true) @ rel_est
    return {
        "final_error_m": final,
        "final_error_pct": 100.0 * final / travelled if travelled > 0 else float("nan"),
        "scale_ratio": float(d_est.sum()) / travelled if travelled > 0 else float("nan"),
        "mean_rpe_m": float(np.linalg.norm(err[:, :3, 3], axis=1).mean()),
    }


def run_study(
    cfg: StudyConfig, on_step: Callable[[str], None] | None = None
) -> StudyResult:
    """Every seed x baseline x floor; `on_step` is called once per (seed, baseline)."""
    runs: list[RunResult] = []
    truths: dict[int, np.ndarray] = {}
    for seed in range(cfg.seeds):
        def rng(stream: int, *extra: int, _seed: int = seed) -> np.random.Generator:
            return np.random.default_rng([_seed, stream, *extra])

        motion = make_motion(cfg.motion, cfg.rig, rng(STREAM_MOTION), margin_m=cfg.street.margin_m)
        street = make_street(cfg.street, motion, rng(STREAM_WORLD))
        n_frames = frame_count(motion.duration_s, cfg.motion.frame_rate_hz)
        key_idx = np.arange(0, n_frames, cfg.keyframe_step)
        if key_idx.size < 2:
            raise DataError(
                f"study: {n_frames} frames with key-frame step {cfg.keyframe_step} give one "
                "key-frame; expected at least 2 (longer drive or smaller step)"
            )
        poses_w = motion.poses(key_idx / cfg.motion.frame_rate_hz)
        true = np.linalg.inv(poses_w[0])[None] @ poses_w
        truths[seed] = true[:, :3, 3]
        # occlusion does not depend on the baseline: compute once per seed with the widest
        # right image shift covered (the left image bounds)
        masks = unoccluded_masks(street, poses_w, make_camera(cfg.rig))
        for bi, baseline in enumerate(cfg.baselines_m):
            cam = make_camera(cfg.rig, baseline)
            matches = list(
                iter_matches(
                    street, poses_w, cam, cfg.observation,
                    rng(STREAM_NOISE), rng(STREAM_TRACK), unoccluded=masks,
                )
            )
            for floor in cfg.floors_px:
                # METHOD §7 studies the clamp floor with the paper's RANSAC (200 samples
                # every time): pinned, whatever the VO's defaults
                est = make_estimator(EstimatorConfig(disparity_floor_px=floor, seed=seed,
                                                     floor_policy="clamp",
                                                     ransac_confidence=None))
                r = rng(STREAM_RANSAC, bi)
                rel, failed = [], 0
                for m in matches:
                    e = est.estimate(m, cam, r)
                    failed += int(not e.success)
                    rel.append(e.T_prev_cur)
                poses = chain(rel)
                met = trajectory_metrics(poses, true)
                runs.append(
                    RunResult(
                        baseline_m=float(baseline), floor_px=float(floor), seed=seed,
                        failed_frames=failed, positions_m=poses[:, :3, 3], **met,
                    )
                )
            if on_step is not None:
                on_step(f"seed {seed} baseline {baseline:g} m")
    return StudyResult(tuple(runs), truths, cfg)


def aggregate(result: StudyResult) -> dict:
    """Mean / std / min / max of every metric per baseline x floor, and the floor margins."""
    cfg = result.config
    groups = []
    for b in cfg.baselines_m:
        for f in cfg.floors_px:
            rs = [r for r in result.runs if r.baseline_m == b and r.floor_px == f]
            g: dict = {"baseline_m": b, "floor_px": f, "n_seeds": len(rs)}
            for key in ("final_error_m", "final_error_pct", "scale_ratio", "mean_rpe_m"):
                v = np.array([getattr(r, key) for r in rs])
                g[key] = {
                    "mean": float(v.mean()), "std": float(v.std()),
                    "min": float(v.min()), "max": float(v.max()),
                }
            g["failed_frames"] = int(sum(r.failed_frames for r in rs))
            groups.append(g)
    out: dict = {"groups": groups}
    if len(cfg.floors_px) >= 2:
        hi, lo = max(cfg.floors_px), min(cfg.floors_px)
        margins = []
        for b in cfg.baselines_m:
            # paired per seed: same matches, only the floor differs
            e_hi = {r.seed: r.final_error_m for r in result.runs
                    if r.baseline_m == b and r.floor_px == hi}
            e_lo = {r.seed: r.final_error_m for r in result.runs
                    if r.baseline_m == b and r.floor_px == lo}
            d = np.array([e_hi[s] - e_lo[s] for s in sorted(e_hi)])
            margins.append({
                "baseline_m": b,
                "mean_margin_m": float(d.mean()),
                "std_margin_m": float(d.std()),
                "seeds_lower_floor_better": int((d > 0).sum()),
            })
        out["floor_margin"] = {"high_floor_px": hi, "low_floor_px": lo, "per_baseline": margins}
    return out


def results_csv(result: StudyResult) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_FIELDS)
    for r in result.runs:
        w.writerow([
            f"{r.baseline_m:g}", f"{r.floor_px:g}", r.seed, f"{r.final_error_m:.6f}",
            f"{r.final_error_pct:.6f}", f"{r.scale_ratio:.6f}", f"{r.mean_rpe_m:.6f}",
            r.failed_frames,
        ])
    return buf.getvalue()


def results_json(result: StudyResult) -> str:
    doc = {"config": result.config.model_dump(mode="json"), **aggregate(result)}
    return json_text(doc)
