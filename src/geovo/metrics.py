"""Scores of a synchronised VO trajectory (METHOD §5), numpy only.

Against GPS: per-interval travelled distance Δs and turn angle Δφ (both frame
independent), their MSE/MAE, the scale error Δs_gps/Δs_vo, low-speed filtered
variants, absolute position error after alignment and final drift.
Against ground-truth poses: APE/RPE with the same definitions and statistics as
evo (evo.core.metrics), and the KITTI odometry devkit segment errors.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from geovo.align import umeyama_poses
from geovo.errors import DataError
from geovo.sync import step_lengths_m, turn_angles_deg
from geovo.types import Trajectory

# A ratio per metre travelled (RPE %, drift %, deg/m) over a path shorter than this, or
# shorter than NOISE_FACTOR times the reference's translation noise where that is known,
# divides by a distance that is mostly noise: EuRoC's near-static 40-frame head moves 4 mm
# and gave "86 %" and "34 deg/m". Such ratios are null, with one warning.
MIN_PATH_M = 1.0
NOISE_FACTOR = 10.0
PER_METRE_RATIOS = "RPE %, drift % and deg/m"

Relation = Literal[
    "translation", "rotation_angle_deg", "rotation_angle_rad", "rotation_part", "full"
]


# ------------------------------------------------------------------- vs GPS


def _matched(gps_p_m, vo_p_m) -> tuple[np.ndarray, np.ndarray]:
    g = np.asarray(gps_p_m, dtype=np.float64)
    v = np.asarray(vo_p_m, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or g.shape != v.shape:
        raise DataError(f"GPS and VO positions must both be (K, 3), got {g.shape} and {v.shape}")
    return g, v


def _nanmean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else float("nan")


def _quantiles(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if not x.size:
        return float("nan"), float("nan")
    q25, q50, q75 = np.percentile(x, [25, 50, 75])
    return float(q50), float(q75 - q25)


@dataclass(frozen=True)
class IntervalMetrics:
    """Per-GPS-interval series; Δφ[t] uses intervals t and t+1 (last entry NaN)."""

    ds_gps_m: np.ndarray
    ds_vo_m: np.ndarray
    dphi_gps_deg: np.ndarray
    dphi_vo_deg: np.ndarray
    scale: np.ndarray  # Δs_gps / Δs_vo, NaN where Δs_vo == 0
    low_speed: np.ndarray  # Δs_gps below the threshold
    low_speed_rot: np.ndarray  # either of the two intervals of Δφ[t] is low-speed
    low_speed_threshold_m: float

    def _block(self, keep_t: np.ndarray, keep_r: np.ndarray, suffix: str) -> dict:
        et = (self.ds_vo_m - self.ds_gps_m)[keep_t]
        er = (self.dphi_vo_deg - self.dphi_gps_deg)[keep_r]
        med, iqr = _quantiles(self.scale[keep_t])
        return {
            f"mse_trans_m2{suffix}": _nanmean(et**2),
            f"mae_trans_m{suffix}": _nanmean(np.abs(et)),
            f"mse_rot_deg2{suffix}": _nanmean(er**2),
            f"mae_rot_deg{suffix}": _nanmean(np.abs(er)),
            f"scale_error_median{suffix}": med,
            f"scale_error_iqr{suffix}": iqr,
        }

    def summary(self) -> dict:
        """Scalar scores, all intervals and with low-speed intervals removed (`_highspeed`)."""
        n = self.ds_gps_m.shape[0]
        out: dict = {"n_intervals": int(n), "n_low_speed": int(np.sum(self.low_speed))}
        out.update(self._block(np.ones(n, bool), np.ones(n, bool), ""))
        out.update(self._block(~self.low_speed, ~self.low_speed_rot, "_highspeed"))
        out["low_speed_threshold_m"] = float(self.low_speed_threshold_m)
        return out


def interval_metrics(
    gps_p_m: np.ndarray, vo_p_m: np.ndarray, low_speed_threshold_m: float = 1.0
) -> IntervalMetrics:
    """Δs, Δφ, scale error and low-speed flags for positions matched at GPS times (K,3)."""
    g, v = _matched(gps_p_m, vo_p_m)
    if g.shape[0] < 2:
        raise DataError(f"interval metrics need at least 2 matched fixes, got {g.shape[0]}")
    ds_g = step_lengths_m(g)
    ds_v = step_lengths_m(v)
    n = ds_g.shape[0]
    pad = np.full(1, np.nan)
    dphi_g = np.concatenate([turn_angles_deg(g), pad]) if n >= 2 else pad
    dphi_v = np.concatenate([turn_angles_deg(v), pad]) if n >= 2 else pad
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(ds_v > 0, ds_g / ds_v, np.nan)
    low = ds_g < low_speed_threshold_m
    low_rot = low | np.concatenate([low[1:], [True]])
    return IntervalMetrics(ds_g, ds_v, dphi_g, dphi_v, scale, low, low_rot,
                           float(low_speed_threshold_m))


def absolute_position_errors_m(gps_p_m: np.ndarray, vo_aligned_p_m: np.ndarray) -> np.ndarray:
    """Distance between each GPS fix and the aligned VO position at the same time, (K,)."""
    g, v = _matched(gps_p_m, vo_aligned_p_m)
    return np.linalg.norm(v - g, axis=1)


def short_path_warning(distance_m: float, noise_m: float | None = None,
                       ratios: str = PER_METRE_RATIOS) -> str | None:
    """Why per-metre ratios over a path of `distance_m` mean nothing, or None when they do.

    The threshold is MIN_PATH_M, or NOISE_FACTOR x `noise_m` (the reference's translation
    noise) when that is known and larger.
    """
    threshold, why = MIN_PATH_M, ""
    if noise_m is not None and np.isfinite(noise_m) and NOISE_FACTOR * noise_m > threshold:
        threshold = NOISE_FACTOR * float(noise_m)
        why = f" ({NOISE_FACTOR:g}x the translation noise {float(noise_m):.3g} m)"
    if np.isfinite(distance_m) and distance_m >= threshold:
        return None
    verb = "are" if "," in ratios or " and " in ratios else "is"
    return (f"path {distance_m:.3g} m is shorter than {threshold:.3g} m{why}: {ratios} {verb} "
            f"not meaningful")


def final_drift_percent(gps_p_m: np.ndarray, vo_aligned_p_m: np.ndarray) -> float:
    """Final position error as a percentage of the GPS travelled distance."""
    g, v = _matched(gps_p_m, vo_aligned_p_m)
    dist = float(np.sum(step_lengths_m(g)))
    if dist <= 0:
        return float("nan")
    return float(np.linalg.norm(v[-1] - g[-1]) / dist * 100.0)


# ------------------------------------------------------- vs ground-truth poses


@dataclass(frozen=True)
class MetricStats:
    """Statistics of an error series, as evo reports them."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float
    errors: np.ndarray

    @classmethod
    def of(cls, errors: np.ndarray) -> MetricStats:
        e = np.asarray(errors, dtype=np.float64)
        if e.size == 0:
            raise DataError("no pose pairs to compute an error over")
        return cls(
            rmse=float(np.sqrt(np.mean(e**2))), mean=float(np.mean(e)),
            median=float(np.median(e)), std=float(np.std(e)), min=float(np.min(e)),
            max=float(np.max(e)), sse=float(np.sum(e**2)), errors=e,
        )

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("rmse", "mean", "median", "std", "min", "max",
                                              "sse")}


def _inv_se3(p: np.ndarray) -> np.ndarray:
    """Batched inverse of rigid transforms (...,4,4)."""
    r_t = np.swapaxes(p[..., :3, :3], -1, -2)
    out = np.zeros_like(p)
    out[..., :3, :3] = r_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", r_t, p[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _rot_angle_rad(r: np.ndarray) -> np.ndarray:
    """Rotation angle of (...,3,3) matrices via the log map (as evo)."""
    return np.linalg.norm(Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec(), axis=1)


def _errors_from_e(e: np.ndarray, relation: Relation) -> np.ndarray:
    if relation == "translation":
        return np.linalg.norm(e[:, :3, 3], axis=1)
    if relation == "rotation_angle_rad":
        return _rot_angle_rad(e[:, :3, :3])
    if relation == "rotation_angle_deg":
        return np.rad2deg(_rot_angle_rad(e[:, :3, :3]))
    if relation == "rotation_part":
        return np.linalg.norm(e[:, :3, :3] - np.eye(3), axis=(1, 2))
    if relation == "full":
        return np.linalg.norm(e - np.eye(4), axis=(1, 2))
    raise DataError(
        f"unknown pose relation {relation!r}; expected translation, rotation_angle_deg, "
        "rotation_angle_rad, rotation_part or full"
    )


def _same_length(gt: Trajectory, est: Trajectory) -> None:
    if len(gt) != len(est):
        raise DataError(
            f"ground truth has {len(gt)} poses and the estimate {len(est)}; they must be "
            "associated 1:1"
        )


def aligned_poses(
    gt: Trajectory, est: Trajectory, align: None | Literal["se3", "sim3", "origin"]
) -> np.ndarray:
    """Estimated poses (N,4,4) moved onto gt as evo does (Umeyama on positions, or origin)."""
    poses = est.poses.copy()
    if align is None:
        return poses
    if align == "origin":
        return gt.poses[0] @ _inv_se3(est.poses[0]) @ poses
    if align in ("se3", "sim3"):
        a = umeyama_poses(est.poses, gt.poses, with_scale=align == "sim3")
        for w in a.warnings:  # a straight trajectory: the user should know what decided
            warnings.warn(w, UserWarning, stacklevel=3)
        poses[:, :3, 3] *= a.scale
        t = np.eye(4)
        t[:3, :3] = a.rotation
        t[:3, 3] = a.translation_m
        return t @ poses
    raise DataError(f"unknown alignment {align!r}; expected None, se3, sim3 or origin")


def ape(
    gt: Trajectory,
    est: Trajectory,
    relation: Relation = "translation",
    align: None | Literal["se3", "sim3", "origin"] = None,
) -> MetricStats:
    """Absolute pose error, E_i = est_i^-1 gt_i (evo's APE), after the optional alignment."""
    _same_length(gt, est)
    p = aligned_poses(gt, est, align)
    if relation == "translation":
        return MetricStats.of(np.linalg.norm(p[:, :3, 3] - gt.poses[:, :3, 3], axis=1))
    return MetricStats.of(_errors_from_e(_inv_se3(p) @ gt.poses, relation))


# ------------------------------------------------------------- names of absolute errors
# An absolute error means nothing without its alignment: on KITTI 06 (frames 0-50) the same
# poses give 0.025 m after an SE(3) fit over all frames and 0.300 m with the first pose
# pinned ("origin"). So every record names it in the key (README "Names of the absolute
# errors"): ape_<alignment>_<stat>_m, e.g. ape_se3_rmse_m, ape_auto_max_m, ape_first_n_mean_m.
APE_STATS = ("rmse", "mean", "max")
# against ground-truth poses (`geovo run --evaluate`, the experiment's gt.*): evo's ATE
# (Umeyama SE(3) over all key-frames) and the first key-frame pinned (drift included)
GT_APE_ALIGNMENTS = ("se3", "origin")
_APE_KEY = re.compile(r"^ape_([a-z0-9_]+)_(rmse|mean|max)_m$")


def ape_key(alignment: str, stat: str = "rmse") -> str:
    """'ape_<alignment>_<stat>_m' ('first-n' is spelt first_n: keys stay identifiers)."""
    return f"ape_{alignment.replace('-', '_')}_{stat}_m"


def ape_fields(errors_m: np.ndarray, alignment: str) -> dict[str, float]:
    """RMSE, mean and max of absolute errors under the names of their alignment."""
    s = MetricStats.of(errors_m)
    return {ape_key(alignment, stat): getattr(s, stat) for stat in APE_STATS}


def ground_truth_ape_fields(gt: Trajectory, est: Trajectory) -> dict[str, float]:
    """APE of est against gt under every GT_APE_ALIGNMENTS, named: one function for `geovo run
    --evaluate` and the experiment's gt.* records, so one run gives one number."""
    out: dict[str, float] = {}
    for alignment in GT_APE_ALIGNMENTS:
        out.update(ape_fields(ape(gt, est, "translation", alignment).errors, alignment))
    return out


def ape_keys(record: dict) -> list[str]:
    """The named APE keys of a record, those of its `ape_alignment` first (then the others,
    e.g. auto's se3 check), in record order otherwise."""
    named = [k for k in record if _APE_KEY.match(k)]
    first = record.get("ape_alignment")
    if not isinstance(first, str):
        return named
    own = [ape_key(first, s) for s in APE_STATS if ape_key(first, s) in record]
    return own + [k for k in named if k not in own]


def _pairs(n: int, delta_frames: int, all_pairs: bool) -> tuple[np.ndarray, np.ndarray]:
    if delta_frames < 1:
        raise DataError(f"RPE delta must be >= 1 frame, got {delta_frames}")
    if all_pairs:
        i = np.arange(0, n - delta_frames)
        return i, i + delta_frames
    ids = np.arange(0, n, delta_frames)
    return ids[:-1], ids[1:]


def rpe(
    gt: Trajectory,
    est: Trajectory,
    delta_frames: int = 1,
    relation: Relation = "translation",
    all_pairs: bool = False,
) -> MetricStats:
    """Relative pose error over frame pairs (i, i+delta), as evo's RPE (consecutive pairs
    0, d, 2d, ... unless all_pairs): E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)."""
    _same_length(gt, est)
    i, j = _pairs(len(gt), delta_frames, all_pairs)
    q_rel = _inv_se3(gt.poses[i]) @ gt.poses[j]
    p_rel = _inv_se3(est.poses[i]) @ est.poses[j]
    return MetricStats.of(_errors_from_e(_inv_se3(q_rel) @ p_rel, relation))


@dataclass(frozen=True)
class RelativeDrift:
    """RPE normalised by the ground-truth distance travelled within each window."""

    delta_frames: int
    translation_percent: MetricStats
    rotation_deg_per_m: MetricStats
    distance_m: np.ndarray


def rpe_percent(
    gt: Trajectory, est: Trajectory, delta_frames: int = 10, all_pairs: bool = True
) -> RelativeDrift:
    """Translation RPE as % of the GT path length over the window, and rotation deg/m.

    Windows where the ground truth does not move are skipped (no distance to divide by).
    """
    _same_length(gt, est)
    i, j = _pairs(len(gt), delta_frames, all_pairs)
    cum = np.concatenate([[0.0], np.cumsum(step_lengths_m(gt.positions_m))])
    dist = cum[j] - cum[i]
    q_rel = _inv_se3(gt.poses[i]) @ gt.poses[j]
    p_rel = _inv_se3(est.poses[i]) @ est.poses[j]
    e = _inv_se3(q_rel) @ p_rel
    keep = dist > 0
    if not np.any(keep):
        raise DataError("ground truth does not move within any RPE window")
    t = np.linalg.norm(e[keep, :3, 3], axis=1) / dist[keep] * 100.0
    r = np.rad2deg(_rot_angle_rad(e[keep, :3, :3])) / dist[keep]
    return RelativeDrift(delta_frames, MetricStats.of(t), MetricStats.of(r), dist[keep])


@dataclass(frozen=True)
class SegmentErrors:
    """KITTI devkit errors: per segment (first frame, length, t_err ratio, r_err rad/m)."""

    segments: np.ndarray  # (S, 4): first_frame, length_m, t_err [1], r_err [rad/m]
    lengths_used: tuple[float, ...]
    per_length: dict[float, tuple[float, float, int]]  # length -> (t %, r deg/m, count)
    translation_percent: float
    rotation_deg_per_m: float


def kitti_segment_errors(
    gt_poses: np.ndarray,
    est_poses: np.ndarray,
    lengths_m: tuple[float, ...] = (100, 200, 300, 400, 500, 600, 700, 800),
    step_frames: int = 10,
) -> SegmentErrors:
    """KITTI odometry devkit segment errors.

    For every first frame (every step_frames) and length L, the last frame is the
    first one whose GT path distance exceeds dist[first] + L (strictly, as the
    devkit); error pose E = (est_f^-1 est_l)^-1 (gt_f^-1 gt_l); t_err = ||t_E|| / L,
    r_err = acos((tr R_E - 1)/2) / L. Averages are over all segments (devkit's
    overall numbers) and per length; lengths no segment fits are left out.
    """
    gt = np.asarray(gt_poses, dtype=np.float64)
    est = np.asarray(est_poses, dtype=np.float64)
    if gt.shape != est.shape or gt.ndim != 3 or gt.shape[1:] != (4, 4):
        raise DataError(f"poses must be matching (N,4,4) arrays, got {gt.shape} and {est.shape}")
    dist = np.concatenate([[0.0], np.cumsum(step_lengths_m(gt[:, :3, 3]))])
    firsts = np.arange(0, gt.shape[0], step_frames)
    rows = []
    for length in lengths_m:
        last = np.searchsorted(dist, dist[firsts] + length, side="right")
        ok = last < gt.shape[0]
        f, lst = firsts[ok], last[ok]
        if f.size == 0:
            continue
        d_gt = _inv_se3(gt[f]) @ gt[lst]
        d_est = _inv_se3(est[f]) @ est[lst]
        e = _inv_se3(d_est) @ d_gt
        t_err = np.linalg.norm(e[:, :3, 3], axis=1) / length
        tr = np.trace(e[:, :3, :3], axis1=1, axis2=2)
        r_err = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0)) / length
        rows.append(np.stack([f, np.full(f.size, float(length)), t_err, r_err], axis=1))
    if not rows:
        total = float(dist[-1])
        raise DataError(
            f"no KITTI segment fits: the ground truth travels {total:.1f} m, shorter than every "
            f"segment length {tuple(lengths_m)}; pass shorter lengths"
        )
    seg = np.concatenate(rows)
    per = {}
    for length in np.unique(seg[:, 1]):
        s = seg[seg[:, 1] == length]
        per[float(length)] = (float(np.mean(s[:, 2]) * 100), float(np.degrees(np.mean(s[:, 3]))),
                              int(s.shape[0]))
    return SegmentErrors(
        seg, tuple(per), per, float(np.mean(seg[:, 2]) * 100), float(np.degrees(np.mean(seg[:, 3])))
    )
