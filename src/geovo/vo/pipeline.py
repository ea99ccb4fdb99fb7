"""The VO frame loop: key-frames in, chained poses and per-frame bookkeeping out.

`run_vo` walks frames 0, K, 2K, ..., asks the front end for quad matches
against the reference key-frame (predicting with the last motion), asks the
estimator for the motion, chains it, and records timings and counts. With the
windowed bundle adjustment (BAConfig, on by default, viso front end only) every
key-frame's pose is then refined together with the last window-1 key-frames
and the points their tracks share; the pose written for a frame is the one
known when it was processed (causal), the later refinements are available as
the optional smoothed trajectory. The written pose is chained by default (the
previous written pose times the refined motion since the previous key-frame):
writing the window's absolute pose instead ("latest") carries each correction
of the older poses into the track as a jump, which shows as short-term error
(rendered drives: RPE10 x0.93 for chained vs x1.02 for latest, same ATE).
The key-frame policy "step" makes every processed frame a key-frame (the
paper); "parallax" keeps matching new frames to the last key-frame until the
image motion is large enough, so a stopped or slow car does not chain many
tiny noisy motions while turns get dense key-frames. When the predicted
matches give no trustworthy motion (failure, or a low inlier ratio: the
prediction was wrong, e.g. a turn began between key-frames) the frame is
matched again (the wide search, or first the rotation-first prediction of
geovo.vo.rotation_first, then the wide search if still untrustworthy) and the
best estimate kept. A failed frame takes the previous motion (constant
velocity) or the identity and the run goes on. Only the previous key-frame's
features are kept, so memory is
flat. With workers > 1 the next key-frames are loaded and their features
detected on other threads while this one is matched, estimated and adjusted
(geovo.vo.readahead); the order-dependent steps stay on this thread in the same
order, so the poses are bit for bit those of workers=1. `run_to_dir` adds
opening the dataset and writing the result files.
"""

from __future__ import annotations

import csv
import io
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from geovo.errors import ConfigError, DataError, VOError
from geovo.io.atomic import atomic_write_text, check_out_dir, json_text, replace_dir
from geovo.io.datasets import StereoSequence, open_sequence
from geovo.types import StereoCamera, Trajectory
from geovo.vo import timing
from geovo.vo.config import VOConfig
from geovo.vo.estimate import make_estimator
from geovo.vo.frontend import make_frontend
from geovo.vo.readahead import ReadAhead, check_workers, opencv_threads
from geovo.vo.window_ba import WindowBA

RUN_FILES = ("poses_kitti.txt", "poses_tum.txt", "frames.csv", "config.json", "summary.json",
             "ground_truth_kitti.txt", "poses_smoothed_kitti.txt", "poses_smoothed_tum.txt")
FRAME_COLUMNS = (
    "index", "t_s", "detection_ms", "matching_ms", "estimation_ms", "load_ms",
    "matches", "inliers", "failed", "reason",
)


@dataclass(frozen=True)
class VOResult:
    """Poses of the used key-frames (in key-frame-0 camera coordinates) and per-frame records."""

    trajectory: Trajectory  # with the key-frames' timestamps
    frame_index: np.ndarray  # (N,) dataset frame numbers used
    detection_ms: np.ndarray
    matching_ms: np.ndarray
    estimation_ms: np.ndarray
    load_ms: np.ndarray
    n_matches: np.ndarray
    n_inliers: np.ndarray
    failed: np.ndarray  # bool; frame 0 is never failed
    reasons: tuple[str, ...]
    camera: StereoCamera
    rematched: np.ndarray | None = None  # bool: matched again without the prediction
    ba_ms: np.ndarray | None = None  # windowed bundle adjustment per frame
    key_frame: np.ndarray | None = None  # bool: became a reference (parallax policy)
    smoothed: Trajectory | None = None  # poses when they left the BA window (non-causal)
    # wall time of the whole loop: with workers > 1 the stages overlap (detection_ms is
    # then measured on a read-ahead thread), so their sum is not what the user waits for
    loop_wall_s: float | None = None
    workers: int = 1

    @property
    def rematches(self) -> int:
        return 0 if self.rematched is None else int(self.rematched.sum())

    @property
    def failures(self) -> int:
        return int(self.failed.sum())

    @property
    def frame_ms(self) -> np.ndarray:
        """Per-frame time excluding image loading."""
        t = self.detection_ms + self.matching_ms + self.estimation_ms
        return t if self.ba_ms is None else t + self.ba_ms

    def summary(self) -> dict:
        """Counts and timing statistics (frames after the first, which has nothing to match)."""
        ms = self.frame_ms[1:] if len(self.frame_ms) > 1 else self.frame_ms
        stage = {}
        for name in ("detection_ms", "matching_ms", "estimation_ms", "load_ms", "ba_ms"):
            v = getattr(self, name)
            if v is None:
                continue
            v = v[1:]
            stage[name] = float(np.median(v)) if v.size else 0.0
        return {
            "frames": int(len(self.frame_index)),
            "failures": self.failures,
            "rematched_frames": self.rematches,
            "median_ms_per_frame": float(np.median(ms)),
            "mean_ms_per_frame": float(np.mean(ms)),
            "first_frame_ms": float(self.frame_ms[0]),
            "median_stage_ms": stage,
            "median_matches": float(np.median(self.n_matches[1:])) if len(ms) else 0.0,
            "median_inliers": float(np.median(self.n_inliers[1:])) if len(ms) else 0.0,
            "key_frames": int(len(self.frame_index) if self.key_frame is None
                              else self.key_frame.sum()),
            "workers": self.workers,
            **({} if self.loop_wall_s is None else {
                "wall_ms_per_frame": 1e3 * self.loop_wall_s / len(self.frame_index)}),
        }


def key_frames(n_frames: int, cfg: VOConfig) -> np.ndarray:
    """Dataset frame numbers used: 0, K, 2K, ... (at most cfg.max_frames of them)."""
    idx = np.arange(0, n_frames, cfg.frame_step)
    if cfg.max_frames is not None:
        idx = idx[: cfg.max_frames]
    return idx


def run_vo(
    sequence: StereoSequence,
    cfg: VOConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
) -> VOResult:
    """Run the VO over the key-frames of a sequence; progress(done, total) after each frame.

    workers: threads for loading and detecting ahead (1: all on this thread, in turn).
    OpenCV runs single-threaded inside (the frames are the unit of parallelism).
    """
    cfg = cfg or VOConfig()
    workers = check_workers(workers)
    t0 = time.perf_counter()
    with opencv_threads(1), ReadAhead(sequence, key_frames(len(sequence), cfg).tolist(),
                                      _detector(sequence, cfg), workers) as feed:
        res = _run(sequence, cfg, progress, feed)
    return replace(res, loop_wall_s=time.perf_counter() - t0, workers=workers)


def _detector(sequence: StereoSequence, cfg: VOConfig):
    """The front end's detect(), on a front end of its own (it keeps no state)."""
    return make_frontend(sequence.camera, cfg).detect


def _run(sequence, cfg: VOConfig, progress, feed: ReadAhead) -> VOResult:
    frames = key_frames(len(sequence), cfg)
    name = getattr(sequence, "name", "sequence")
    if frames.size < 2:
        raise VOError(
            f"{name}: {len(sequence)} frame(s) with frame step {cfg.frame_step} give "
            f"{frames.size} key-frame(s); visual odometry needs at least 2"
        )
    camera = sequence.camera
    frontend = make_frontend(camera, cfg)
    estimator = make_estimator(cfg.estimator)
    # the BA feeds on the viso front end's tracks; klt re-detects every frame (no tracks)
    use_ba = cfg.ba.enabled and cfg.frontend == "viso"
    ba = WindowBA(cfg.ba, camera, cfg.estimator) if use_ba else None
    kf_cfg = cfg.keyframes
    rng = np.random.default_rng(cfg.estimator.seed)
    n = frames.size
    poses = np.empty((n, 4, 4))
    rec = {k: np.zeros(n) for k in ("det", "mat", "est", "load", "ba")}
    n_matches = np.zeros(n, dtype=np.int64)
    n_inliers = np.zeros(n, dtype=np.int64)
    failed = np.zeros(n, dtype=bool)
    rematched = np.zeros(n, dtype=bool)
    is_key = np.ones(n, dtype=bool)
    reasons = [""] * n
    smooth = _Smoother(n) if ba is not None and cfg.ba.write_smoothed else None
    pose_ref = np.eye(4)  # pose of the reference key-frame
    T_ref_last = np.eye(4)  # previous processed frame in reference coordinates
    pose_last = np.eye(4)
    chained = ba is not None and cfg.ba.output == "chained"
    out_ref = np.eye(4)  # written pose of the reference key-frame (chained output)
    ref_k, skipped = 0, 0
    last_motion: np.ndarray | None = None  # between consecutive processed frames
    for k, frame in enumerate(feed):
        rec["load"][k] = frame.load_ms
        pred = None if last_motion is None else T_ref_last @ last_motion
        out = frontend.process(frame.left, frame.right, pred, detected=frame.detected)
        rec["det"][k] = out.detection_ms
        rec["mat"][k] = out.matching_ms
        if k == 0:
            poses[0] = pose_last
            if ba is not None:
                ba.add(0, pose_last, *_no_tracks())
            if progress is not None:
                progress(1, n)
            continue
        t1 = timing.now()
        est = estimator.estimate(out.matches, camera, rng)
        rec["est"][k] = timing.ms_since(t1)
        if _untrustworthy(est, cfg):
            # rotation-first (if configured), then the wide search while still untrustworthy
            again = frontend.rematch()
            while again is not None:
                rematched[k] = True
                rec["mat"][k] += again.matching_ms
                t1 = timing.now()
                est2 = estimator.estimate(again.matches, camera, rng)
                rec["est"][k] += timing.ms_since(t1)
                if _better(est2, est):
                    est, out = est2, again
                    frontend.adopt(again)
                again = frontend.rematch(wide=True) if _untrustworthy(est, cfg) else None
        n_matches[k] = est.n_matches
        n_inliers[k] = est.n_inliers
        if est.success:
            pose = pose_ref @ est.T_prev_cur
        else:
            failed[k] = True
            reasons[k] = est.reason
            use_cv = cfg.failure_motion == "constant-velocity" and last_motion is not None
            pose = pose_last @ (last_motion if use_cv else np.eye(4))
        ref_before = ref_k
        key = (
            not est.success
            or kf_cfg.policy == "step"
            or skipped >= kf_cfg.max_skipped
            or _moved(est, out.matches, kf_cfg)
        )
        if key:
            if ba is not None:
                t1 = timing.now()
                if est.success:
                    inl = est.inliers
                    pose, gone = ba.add(k, pose, out.track_ids[inl], out.obs_prev[inl],
                                        out.obs_cur[inl])
                else:  # no trustworthy tracks: start a new window here
                    gone = ba.flush()
                    ba.add(k, pose, *_no_tracks())
                rec["ba"][k] = timing.ms_since(t1)
                if smooth is not None:
                    smooth.done(gone)
            ref_k, skipped = k, 0
            T_ref_last = np.eye(4)
        else:
            is_key[k] = False
            frontend.keep_reference()
            skipped += 1
            T_ref_last = np.linalg.inv(pose_ref) @ pose
            if smooth is not None:
                smooth.follow(k, ref_k, T_ref_last)
        if est.success or last_motion is not None:
            last_motion = _relative(pose_last if ba is None else _latest(ba, k, pose_last), pose)
        else:
            last_motion = None
        out_pose = pose
        if chained:  # the refined motion from the reference, on the written reference
            ref_now = pose_ref
            if key and len(ba.frames) >= 2 and ba.frames[-1].key == k \
                    and ba.frames[-2].key == ref_before:
                ref_now = ba.frames[-2].pose
            out_pose = out_ref @ np.linalg.inv(ref_now) @ pose
            if key:
                out_ref = out_pose
        if key:
            pose_ref = pose
        pose_last = pose
        poses[k] = out_pose
        if progress is not None:
            progress(k + 1, n)
    smoothed = None
    if smooth is not None:
        smooth.done(ba.flush())
        smoothed = Trajectory(smooth.poses(poses), np.asarray(sequence.timestamps_s)[frames])
    times = np.asarray(sequence.timestamps_s, dtype=np.float64)[frames]
    return VOResult(
        Trajectory(poses, times), frames, rec["det"], rec["mat"], rec["est"], rec["load"],
        n_matches, n_inliers, failed, tuple(reasons), camera, rematched,
        ba_ms=rec["ba"], key_frame=is_key, smoothed=smoothed,
    )


def _no_tracks():
    return np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 4))


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """T_a_b = inv(a) @ b for rigid 4x4 poses (transpose instead of a general inverse)."""
    R = a[:3, :3].T
    T = np.eye(4)
    T[:3, :3] = R @ b[:3, :3]
    T[:3, 3] = R @ (b[:3, 3] - a[:3, 3])
    return T


def _latest(ba: WindowBA, k: int, fallback: np.ndarray) -> np.ndarray:
    """The refined pose of the frame before k if it is still in the window."""
    if len(ba.frames) >= 2 and ba.frames[-1].key == k and ba.frames[-2].key == k - 1:
        return ba.frames[-2].pose
    return fallback


def _moved(est, matches: np.ndarray, cfg) -> bool:
    """Parallax policy: median inlier flow in the left image or the translation is big enough."""
    if np.linalg.norm(est.T_prev_cur[:3, 3]) >= cfg.min_motion_m:
        return True
    m = matches[est.inliers]
    if m.shape[0] == 0:
        return True
    flow = np.hypot(m[:, 4] - m[:, 0], m[:, 5] - m[:, 1])
    return bool(np.median(flow) >= cfg.parallax_px)


class _Smoother:
    """Collects the poses key-frames have when they leave the BA window (non-causal)."""

    def __init__(self, n: int) -> None:
        self._key = np.full((n, 4, 4), np.nan)
        self._follow: list[tuple[int, int, np.ndarray]] = []

    def done(self, gone) -> None:
        for key, pose in gone:
            self._key[key] = pose

    def follow(self, k: int, ref: int, T_ref_k: np.ndarray) -> None:
        self._follow.append((k, ref, T_ref_k))

    def poses(self, causal: np.ndarray) -> np.ndarray:
        out = np.where(np.isnan(self._key), causal, self._key)
        for k, ref, T in self._follow:
            out[k] = out[ref] @ T
        return out


def _untrustworthy(est, cfg: VOConfig) -> bool:
    """A failed estimate, or one that explains too few of its matches (wrong prediction)."""
    if not est.success:
        return True
    return est.n_inliers < cfg.matcher.retry_min_inlier_ratio * est.n_matches


def _better(a, b) -> bool:
    """Is estimate a preferable to b: success first, then more inliers."""
    return (a.success, a.n_inliers) > (b.success, b.n_inliers)


def frames_csv(result: VOResult) -> str:
    """The per-frame table as CSV text (one row per used key-frame)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FRAME_COLUMNS)
    t = result.trajectory.timestamps_s
    for k in range(len(result.frame_index)):
        w.writerow([
            int(result.frame_index[k]), f"{t[k]:.6f}", f"{result.detection_ms[k]:.3f}",
            f"{result.matching_ms[k]:.3f}", f"{result.estimation_ms[k]:.3f}",
            f"{result.load_ms[k]:.3f}", int(result.n_matches[k]), int(result.n_inliers[k]),
            int(result.failed[k]), result.reasons[k],
        ])
    return buf.getvalue()


def evaluate_against(sequence: StereoSequence, result: VOResult) -> dict:
    """RPE (10-key-frame windows), APE after SE(3) and from the first key-frame, drift and
    KITTI segments vs ground truth."""
    from geovo import metrics

    if sequence.ground_truth is None:
        raise ConfigError(f"{sequence.name}: --evaluate needs ground truth; the dataset has none")
    g = sequence.ground_truth_at(result.frame_index)
    g = np.linalg.inv(g[0]) @ g  # in the first key-frame's coordinates, like the estimate
    gt = Trajectory(g, result.trajectory.timestamps_s)
    est = result.trajectory
    out: dict = {}
    delta = min(10, len(gt) - 1)
    step = np.linalg.norm(np.diff(g[:, :3, 3], axis=0), axis=1)
    dist_m = float(step.sum())
    out["rpe_delta_frames"] = delta
    # named by alignment, the same function as the experiment's gt.* (vo_task): ATE after
    # an SE(3) fit (ape_se3_*) and with the first key-frame pinned (ape_origin_*)
    out.update(metrics.ground_truth_ape_fields(gt, est))
    out["distance_m"] = dist_m
    short = metrics.short_path_warning(dist_m)
    if short is not None:
        # per-metre ratios over a few millimetres are noise over noise: null, one warning
        warnings.warn(short, UserWarning, stacklevel=2)
        out.update(rpe_translation_percent=None, rpe_rotation_deg_per_m=None,
                   final_drift_percent=None, kitti_segments=None, warnings=[short])
        return out
    drift = metrics.rpe_percent(gt, est, delta_frames=delta, all_pairs=True)
    out["rpe_translation_percent"] = drift.translation_percent.to_dict()
    out["rpe_rotation_deg_per_m"] = drift.rotation_deg_per_m.to_dict()
    final_err = float(np.linalg.norm(est.poses[-1, :3, 3] - g[-1, :3, 3]))
    out["final_drift_percent"] = final_err / dist_m * 100.0
    out["warnings"] = []
    lengths = (100, 200, 300, 400, 500, 600, 700, 800)
    if dist_m < 100:  # short sequence: the devkit lengths do not fit, use 10 m steps
        lengths = tuple(float(x) for x in range(10, int(dist_m), 10)) or (dist_m / 2,)
    try:
        seg = metrics.kitti_segment_errors(g, est.poses, lengths, 10)
        out["kitti_segments"] = {
            "lengths_m": list(seg.lengths_used),
            "translation_percent": seg.translation_percent,
            "rotation_deg_per_m": seg.rotation_deg_per_m,
        }
    except DataError as err:  # reported, not fatal: segments are optional
        out["kitti_segments"] = {"error": str(err)}
    return out


def run_to_dir(
    dataset_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    cfg: VOConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    evaluate: bool = False,
    on_start: Callable[[int], None] | None = None,
    sequence_options: dict | None = None,
    workers: int = 1,
) -> dict:
    """Open a dataset, run the VO, write poses/frames/summary/config into out_dir.

    Returns the summary dict (also written to summary.json). on_start(n_key_frames)
    is called once the dataset is open (e.g. to size a progress bar). With evaluate,
    the ground truth at the key-frames goes to ground_truth_kitti.txt beside the poses.
    sequence_options go to open_sequence (e.g. bag topics). workers: see run_vo (the poses
    do not depend on it).
    """
    from geovo.io.poses import write_kitti_poses, write_tum_trajectory

    cfg = cfg or VOConfig()
    workers = check_workers(workers)
    check_out_dir(out_dir, RUN_FILES, "geovo run", {"DATASET": dataset_dir})
    seq = open_sequence(dataset_dir, **(sequence_options or {}))
    if evaluate and seq.ground_truth is None:
        why = getattr(seq, "ground_truth_error", "")
        raise ConfigError(f"{dataset_dir}: --evaluate needs ground truth; the dataset has none"
                          + (f" ({why})" if why else ""))
    if evaluate and cfg.keyframes.policy == "step":
        seq.ground_truth_at(key_frames(len(seq), cfg))  # a frame without truth: say so now
    if on_start is not None:
        on_start(int(key_frames(len(seq), cfg).size))
    result = run_vo(seq, cfg, progress, workers)
    summary = {"dataset": str(dataset_dir), "camera": result.camera.to_dict(),
               "frontend": cfg.frontend, "estimator": cfg.estimator.kind,
               "ba_window": cfg.ba.window if cfg.ba.enabled and cfg.frontend == "viso" else 0,
               **result.summary()}
    if evaluate:
        summary["evaluation"] = evaluate_against(seq, result)
    # All files go into a fresh sibling folder that replaces out_dir whole at the end.
    with replace_dir(out_dir, "geovo run", {"dataset": dataset_dir}) as out:
        write_kitti_poses(out / "poses_kitti.txt", result.trajectory)
        write_tum_trajectory(out / "poses_tum.txt", result.trajectory)
        if result.smoothed is not None:
            write_kitti_poses(out / "poses_smoothed_kitti.txt", result.smoothed)
            write_tum_trajectory(out / "poses_smoothed_tum.txt", result.smoothed)
        atomic_write_text(out / "frames.csv", frames_csv(result))
        if evaluate:
            g = seq.ground_truth_at(result.frame_index)
            write_kitti_poses(out / "ground_truth_kitti.txt",
                              Trajectory(np.linalg.inv(g[0]) @ g, result.trajectory.timestamps_s))
        atomic_write_text(out / "config.json", cfg.model_dump_json(indent=2) + "\n")
        atomic_write_text(out / "summary.json", json_text(summary))
    return summary
