"""A complete synthetic recording with a known truth: `geovo simulate drive`.

Writes, in the plain-folder layout `geovo run` reads: `left/NNNNNN.png`,
`right/NNNNNN.png` (rendered, 8-bit rectified), `frame_times.txt` (camera clock,
frame 0 = 0 s, 25 Hz nominal with jitter and late frames), `calib.yaml` (an
ideal rectified rig, `images_rectified: true`); plus `gps.gpx` (1 Hz consumer
GPS on its own clock), `poses_true.txt` / `poses_true_tum.txt` (true key-frame
poses in the frame-0 camera frame), `vo_sim.txt` (the VO estimator run on the
simulated feature tracks, no images involved), `truth.json` (the hidden
offset, the true VO -> ENU rotation, the rig, the seed) and `config.json`.

`simulate_drive` computes everything without touching the disk (tests use it);
`generate_drive` writes it. The same seed gives byte-identical files.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np

from geovo.calib.calibfile import write_calibration
from geovo.calib.rectify import StereoCalibration
from geovo.errors import ConfigError, DataError
from geovo.geo import from_local_m
from geovo.io.atomic import atomic_write_bytes, atomic_write_text, json_text
from geovo.io.gps import write_gpx
from geovo.io.poses import write_kitti_poses, write_tum_trajectory
from geovo.io.timestamps import write_frame_times
from geovo.sim.camera import make_camera, rectified_calibration
from geovo.sim.config import DriveConfig, GpsConfig, TimingConfig
from geovo.sim.gps_noise import gauss_markov
from geovo.sim.motion import Motion, frame_count, make_motion
from geovo.sim.study import chain
from geovo.sim.window import index_street, iter_window_matches
from geovo.sim.world import Street, make_street
from geovo.types import GpsTrack, StereoCamera, Trajectory
from geovo.vo.config import EstimatorConfig
from geovo.vo.estimate import make_estimator

# random streams: np.random.default_rng([seed, STREAM, ...])
(STREAM_WORLD, STREAM_MOTION, STREAM_NOISE, STREAM_TRACK, STREAM_RANSAC, STREAM_GPS,
 STREAM_TIMING, STREAM_SCENE, STREAM_PIXELS, STREAM_OFFSET) = range(1, 11)


@dataclass(frozen=True)
class DriveData:
    """Everything of a synthetic drive, in memory."""

    config: DriveConfig
    camera: StereoCamera
    motion: Motion
    street: Street
    frame_times_s: np.ndarray  # (F,) camera clock, frame 0 = 0
    poses_world: np.ndarray  # (F, 4, 4) left camera -> ENU world, every frame
    keyframe_step: int
    gps: GpsTrack
    gps_local_m: np.ndarray  # (M, 3) noisy fixes in the ENU world (before lat/lon)
    offset_s: float  # tau: GPS time (s after the first fix) of camera frame 0
    gps_error_sigma_m: float
    dropped_fix_indices: tuple[int, ...]
    gps_bias_m: np.ndarray | None = None  # (M, 3) Gauss-Markov part of each kept fix's error
    gps_white_m: np.ndarray | None = None  # (M, 3) white part (the error is their sum)

    @property
    def key_indices(self) -> np.ndarray:
        return np.arange(0, self.frame_times_s.shape[0], self.keyframe_step)

    @property
    def true_vo_poses(self) -> np.ndarray:
        """(K, 4, 4) key-frame poses in frame-0 camera coordinates (what a perfect VO outputs)."""
        pw = self.poses_world[self.key_indices]
        return np.linalg.inv(pw[0])[None] @ pw

    @property
    def rotation_vo_to_enu(self) -> np.ndarray:
        return self.poses_world[0, :3, :3].copy()

    @property
    def rotation_angle_deg(self) -> float:
        r = self.rotation_vo_to_enu
        return math.degrees(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1, 1))))


@dataclass(frozen=True)
class DriveInfo:
    """What `generate_drive` wrote and the truth to check an evaluation against."""

    out_dir: Path
    n_frames: int
    keyframe_step: int
    offset_s: float
    rotation_vo_to_enu: np.ndarray
    rotation_angle_deg: float
    camera: StereoCamera
    files: dict[str, Path] = field(default_factory=dict)


def _rng(seed: int, stream: int, *extra: int) -> np.random.Generator:
    return np.random.default_rng([seed, stream, *extra])


def frame_times(n: int, rate_hz: float, cfg: TimingConfig, rng: np.random.Generator) -> np.ndarray:
    """Capture times: nominal k / rate plus Gaussian jitter, some frames late; frame 0 at 0."""
    t = np.arange(n) / rate_hz
    t = t + cfg.jitter_s * rng.standard_normal(n)
    late = rng.random(n) < cfg.late_probability
    t = t + np.where(late, rng.uniform(*cfg.late_delay_s, size=n), 0.0)
    t -= t[0]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise ConfigError(
            f"timing: frame {int(bad[0]) + 1} comes before frame {int(bad[0])}: jitter_s "
            f"{cfg.jitter_s} / late_delay_s {cfg.late_delay_s} must stay well below the "
            f"frame interval {1 / rate_hz:.4f} s"
        )
    return t


def _gauss_markov(n: int, dt_s: float, tau_s: float, sigma: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Stationary first-order Gauss-Markov samples at a regular step (sim.gps_noise)."""
    return gauss_markov(np.arange(n) * dt_s, tau_s, sigma, rng)


def synthetic_gps(
    motion: Motion, duration_s: float, offset_s: float, cfg: GpsConfig, rng: np.random.Generator
) -> tuple[GpsTrack, np.ndarray, float, tuple[int, ...], np.ndarray, np.ndarray]:
    """1 Hz fixes on the GPS clock: truth at t_gps - offset, wandering error, jitter, dropouts.

    Returns (track, noisy ENU fixes, sigma_h, dropped indices, bias part, white part), the
    last two per kept fix (their sum is the error drawn).
    """
    dt = 1.0 / cfg.rate_hz
    m = int(math.floor((offset_s + duration_s + cfg.tail_s) / dt)) + 1
    t_gps = np.arange(m) * dt
    poses = motion.poses(t_gps - offset_s)
    lever = np.asarray(cfg.lever_arm_m)
    p_true = poses[:, :3, 3] + poses[:, :3, :3] @ lever
    sigma_h = float(rng.uniform(*cfg.error_sigma_m))
    if cfg.bias_sigma_m is not None:
        sigma_h = math.sqrt(2.0) * cfg.bias_sigma_m
    per_axis = sigma_h / math.sqrt(2.0)  # horizontal RMS = sigma_h
    err = np.column_stack([
        _gauss_markov(m, dt, cfg.error_correlation_s, per_axis, rng),
        _gauss_markov(m, dt, cfg.error_correlation_s, per_axis, rng),
        _gauss_markov(m, dt, cfg.error_correlation_s, per_axis * cfg.vertical_factor, rng),
    ])
    jit = cfg.jitter_sigma_m * rng.standard_normal((m, 3)) * np.array([1, 1, cfg.vertical_factor])
    p_meas = p_true + err + jit
    hdop = np.round(0.7 + 0.5 * sigma_h + 0.1 * np.abs(rng.standard_normal(m)), 2)
    sats = np.clip(np.round(9 + 1.5 * _gauss_markov(m, dt, 60.0, 1.0, rng)), 5, 12)
    keep = np.ones(m, dtype=bool)
    dropped: tuple[int, ...] = ()
    if cfg.dropped_fixes and m > cfg.dropped_fixes + 2:
        idx = np.sort(rng.choice(np.arange(1, m - 1), size=cfg.dropped_fixes, replace=False))
        keep[idx] = False
        dropped = tuple(int(i) for i in idx)
    origin = (cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_height_m)
    lat, lon, h = from_local_m(p_meas[keep], origin, "enu")
    t0 = datetime.fromisoformat(cfg.start_utc.replace("Z", "+00:00"))
    track = GpsTrack(t_gps[keep], lat, lon, h, hdop[keep], sats[keep], t0, "geovo-sim")
    return track, p_meas[keep], sigma_h, dropped, err[keep], jit[keep]


def simulate_drive(cfg: DriveConfig) -> DriveData:
    """The drive, the street and the GPS log of `cfg` (no rendering, no files)."""
    seed = cfg.seed
    offset_s = float(_rng(seed, STREAM_OFFSET).uniform(*cfg.gps.offset_range_s))
    motion = make_motion(
        cfg.motion, cfg.rig, _rng(seed, STREAM_MOTION),
        before_s=cfg.gps.offset_range_s[1] + 1.0,
        after_s=cfg.gps.tail_s + 2.0 / cfg.gps.rate_hz + 1.0,
        margin_m=cfg.street.margin_m,
    )
    street = make_street(cfg.street, motion, _rng(seed, STREAM_WORLD))
    n = frame_count(motion.duration_s, cfg.motion.frame_rate_hz)
    t = frame_times(n, cfg.motion.frame_rate_hz, cfg.timing, _rng(seed, STREAM_TIMING))
    # camera clock t runs (1 + rho) slow: frame i is taken at true time (1 + rho) t_i
    t_true = t * (1.0 + 1e-6 * cfg.gps.clock_drift_ppm)
    poses = motion.poses(t_true)
    gps, gps_local, sigma_h, dropped, bias, white = synthetic_gps(
        motion, float(t_true[-1]), offset_s, cfg.gps, _rng(seed, STREAM_GPS)
    )
    return DriveData(
        config=cfg, camera=make_camera(cfg.rig), motion=motion, street=street,
        frame_times_s=t, poses_world=poses, keyframe_step=cfg.keyframe_step, gps=gps,
        gps_local_m=gps_local, offset_s=offset_s, gps_error_sigma_m=sigma_h,
        dropped_fix_indices=dropped, gps_bias_m=bias, gps_white_m=white,
    )


def simulated_vo(data: DriveData, workers: int | None = None) -> np.ndarray:
    """(K, 4, 4) VO poses from the simulated key-frame feature tracks via the VO estimator.

    Linear in the drive's length (sim.window): each key-frame sees the points
    within `DRIVE_RANGE_M` and the far field, and draws its noise, tracker and
    RANSAC numbers from its own streams [seed, STREAM, k]. So the visibility of
    coming key-frames and the estimation of past pairs run on `workers` threads
    (None: every core) beside the sequential tracker; the poses do not depend on
    the number.
    """
    cfg = data.config
    # the paper's estimator (METHOD §6.6 clamp): the simulated VO models the study's VO
    est = make_estimator(EstimatorConfig(seed=cfg.seed, floor_policy="clamp",
                                         ransac_confidence=None))
    pw = data.poses_world[data.key_indices]
    n_threads = max(1, workers or os.cpu_count() or 1)
    index = index_street(data.street)

    def one(k: int, m: np.ndarray) -> np.ndarray:
        return est.estimate(m, data.camera, _rng(cfg.seed, STREAM_RANSAC, k)).T_prev_cur

    rel: list[np.ndarray] = []
    pending: deque = deque()
    with ThreadPoolExecutor(max_workers=n_threads) as pool:
        try:
            matches = iter_window_matches(
                index, pw, data.camera, cfg.observation, cfg.seed, STREAM_NOISE, STREAM_TRACK,
                pool=pool if n_threads > 1 else None,
            )
            for k, m in enumerate(matches, start=1):
                if n_threads == 1:
                    rel.append(one(k, m))
                    continue
                pending.append(pool.submit(one, k, m))
                while len(pending) > 2 * n_threads:  # bounded: flat memory in the drive length
                    rel.append(pending.popleft().result())
            while pending:
                rel.append(pending.popleft().result())
        finally:
            for fut in pending:
                fut.cancel()
    return chain(rel)


def truth_document(data: DriveData, files: dict[str, str]) -> dict:
    cfg = data.config
    r = data.rotation_vo_to_enu
    return {
        "seed": cfg.seed,
        "offset_s": data.offset_s,
        "offset_meaning": "GPS time in seconds after the first GPS fix at which camera frame 0 "
        "was taken (tau of METHOD §3)",
        "n_frames": int(data.frame_times_s.shape[0]),
        "frame_rate_hz": cfg.motion.frame_rate_hz,
        "keyframe_step": data.keyframe_step,
        "rig": {**data.camera.to_dict(), "mount_height_m": cfg.rig.mount_height_m},
        "vo_to_enu": {
            "rotation": r.tolist(),
            "rotation_angle_deg": data.rotation_angle_deg,
            "translation_m": data.poses_world[0, :3, 3].tolist(),
            "meaning": "p_enu = rotation @ p_vo + translation; VO frame = frame-0 left camera "
            "(x right, y down, z forward); ENU around origin (x east, y north, z up)",
        },
        "origin": {
            "lat_deg": cfg.gps.origin_lat_deg, "lon_deg": cfg.gps.origin_lon_deg,
            "height_m": cfg.gps.origin_height_m, "geo": "enu",
        },
        "clock_drift_ppm": cfg.gps.clock_drift_ppm,
        "clock_meaning": "frame i was taken at GPS time offset_s + (1 + clock_drift_ppm 1e-6) "
        "t_cam,i (METHOD §8)",
        "gps": {
            "error_sigma_m": data.gps_error_sigma_m,
            "bias_sigma_per_axis_m": data.gps_error_sigma_m / math.sqrt(2.0),
            "bias_tau_s": cfg.gps.error_correlation_s,
            "white_sigma_m": cfg.gps.jitter_sigma_m,
            "vertical_factor": cfg.gps.vertical_factor,
            "dropped_fix_indices": list(data.dropped_fix_indices),
            "n_fixes": len(data.gps),
            "lever_arm_m": list(cfg.gps.lever_arm_m),
        },
        "drive": {"length_m": data.motion.length_m, "duration_s": data.motion.duration_s,
                  "start_straight_m": cfg.motion.start_straight_m},
        "gps_error_drawn": _drawn_error_summary(data),
        "frames_meaning": "truth_frames.csv: every frame's true left-camera pose, position in "
        "the ENU world around origin (x east, y north, z up) and in WGS84, orientation as the "
        "camera -> ENU quaternion; t_gps_s = offset_s + (1 + clock_drift_ppm 1e-6) t_camera_s. "
        "truth_gps_error.csv: per fix the true antenna position and the error drawn, split "
        "into its Gauss-Markov bias and white parts (fix = truth + bias + white)",
        "files": files,
    }


def _drawn_error_summary(data: DriveData) -> dict:
    """RMS of the GPS error actually drawn: the bias part is the floor of any fusion (METHOD §9)."""
    if data.gps_bias_m is None or len(data.gps_bias_m) == 0:
        return {}
    b, w = data.gps_bias_m, data.gps_white_m

    def rms(x):
        return [float(v) for v in np.sqrt(np.mean(x**2, axis=0))]

    return {"bias_rms_m": rms(b), "white_rms_m": rms(w),
            "bias_rms_horizontal_m": float(np.sqrt(np.mean(np.sum(b[:, :2] ** 2, axis=1)))),
            "error_rms_horizontal_m": float(np.sqrt(np.mean(np.sum((b + w)[:, :2] ** 2,
                                                                    axis=1))))}


def truth_frames_csv(data: DriveData) -> str:
    """Every frame's true pose: ENU position, WGS84, camera -> ENU quaternion (x y z w)."""
    from scipy.spatial.transform import Rotation

    cfg = data.config
    t = data.frame_times_s
    g = data.offset_s + (1.0 + 1e-6 * cfg.gps.clock_drift_ppm) * t
    p = data.poses_world[:, :3, 3]
    origin = (cfg.gps.origin_lat_deg, cfg.gps.origin_lon_deg, cfg.gps.origin_height_m)
    lat, lon, h = from_local_m(p, origin, "enu")
    q = Rotation.from_matrix(data.poses_world[:, :3, :3]).as_quat()
    cols = [t, g, p[:, 0], p[:, 1], p[:, 2], lat, lon, h, q[:, 0], q[:, 1], q[:, 2], q[:, 3]]
    rows = [",".join([str(i)] + [repr(float(c[i])) for c in cols]) for i in range(t.size)]
    header = ("frame,t_camera_s,t_gps_s,x_east_m,y_north_m,z_up_m,lat_deg,lon_deg,h_m,"
              "qx,qy,qz,qw")
    return "\n".join([header, *rows]) + "\n"


def truth_gps_error_csv(data: DriveData) -> str:
    """Per fix: GPS time, the true antenna position (ENU) and the error drawn (bias, white)."""
    b, w = data.gps_bias_m, data.gps_white_m
    true = data.gps_local_m - b - w
    cols = [data.gps.t_s, *true.T, *(b + w).T, *b.T, *w.T]
    rows = [",".join([str(i)] + [repr(float(c[i])) for c in cols]) for i in range(len(data.gps))]
    header = ("fix,t_s,true_e_m,true_n_m,true_u_m,error_e_m,error_n_m,error_u_m,bias_e_m,"
              "bias_n_m,bias_u_m,white_e_m,white_n_m,white_u_m")
    return "\n".join([header, *rows]) + "\n"


# fast zlib level, Huffman only: noisy images have few repeats for LZ77 to find, so this is
# ~25 % faster and ~10 % smaller than level 1 alone; PNG stays lossless. Paeth filter on
# every row instead of libpng's per-row choice among all five (OpenCV >= 4.10): the choice
# picks Paeth here anyway (files within 0.3 %), encoding ~25 % faster
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1,
               cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):
    _PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_PAETH]


def _png(img: np.ndarray, path: Path) -> None:
    ok, buf = cv2.imencode(".png", img, _PNG_PARAMS)
    if not ok:
        raise DataError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buf.tobytes())


def _remove_stale_frames(folder: Path, n_frames: int) -> None:
    """Delete frames NNNNNN.png numbered >= n_frames left by an earlier, longer drive here.

    Otherwise the folder would hold more images than frame_times.txt has lines.
    """
    for p in folder.glob("[0-9][0-9][0-9][0-9][0-9][0-9].png"):
        if int(p.stem) >= n_frames:
            p.unlink()


def scene_of(data: DriveData):
    """The render scene of a drive (textures, quads): the same for the same config."""
    from geovo.sim.render import make_scene  # numba compile only if needed

    return make_scene(data.street, data.config.render, _rng(data.config.seed, STREAM_SCENE))


def render_frames(
    out_dir: str | Path,
    data: DriveData,
    scene,
    frames: range,
    on_frame: Callable[[int, int], None] | None = None,
) -> None:
    """Render and write left/right PNGs of `frames`; any split into chunks gives the same files.

    Frame i's pixel noise is a function of (seed, i, pixel), so chunks may be rendered
    in any order, by any process, on any number of threads.
    """
    import numba

    from geovo.sim.render import (
        active_threads,
        finish_pair,
        interruptible,
        noise_key,
        render_pair,
    )

    out = Path(out_dir)
    cfg = data.config
    for side in ("left", "right"):
        (out / side).mkdir(parents=True, exist_ok=True)

    def one_frame(i: int) -> None:
        numba.set_num_threads(1)  # per thread: the frame threads are the parallelism
        left, right = render_pair(scene, data.poses_world[i], data.camera)
        left8, right8 = finish_pair(left, right, cfg.render.image_noise,
                                    noise_key(cfg.seed, STREAM_PIXELS, i))
        _png(left8, out / "left" / f"{i:06d}.png")
        _png(right8, out / "right" / f"{i:06d}.png")

    # One thread per render thread, each doing whole frames (ray casting, noise, PNG: numba
    # and cv2 release the GIL). No barrier per frame, so a thread that the OS pre-empts or
    # that has a busy frame does not hold the others up, unlike every thread on each frame
    # (numba prange) beside PNG writer threads: on the shared 2-core machine, side by side,
    # 1.78x vs 1.0x for `simulate drive` on 2 cores vs 1. At most two frames queued per
    # thread (bounded memory).
    n_threads = max(1, active_threads())
    pending: deque = deque()
    done = 0
    with interruptible() as check, ThreadPoolExecutor(max_workers=n_threads) as pool:
        try:
            for i in frames:
                check()  # Ctrl-C: stop between frames (a clean KeyboardInterrupt)
                while len(pending) >= 2 * n_threads:
                    pending.popleft().result()  # re-raises a failed frame here
                    done += 1
                    if on_frame is not None:
                        on_frame(done, len(frames))
                pending.append(pool.submit(one_frame, i))
            while pending:
                pending.popleft().result()
                done += 1
                if on_frame is not None and pending:
                    on_frame(done, len(frames))
        except BaseException:
            for future in pending:  # do not start queued frames on the way out
                future.cancel()
            raise
        if on_frame is not None:
            on_frame(len(frames), len(frames))


def generate_drive(
    out_dir: str | Path,
    cfg: DriveConfig | None = None,
    on_frame: Callable[[int, int], None] | None = None,
    workers: int | None = None,
) -> DriveInfo:
    """Write the synthetic recording of `cfg` into `out_dir`; returns the truth and the paths.

    `on_frame(i, n)` is called after each rendered frame (progress bars). `workers`:
    render and simulated-VO threads (None = every core); the files are the same for
    any number.
    """
    cfg = DriveConfig() if cfg is None else cfg
    out = Path(out_dir)
    data = simulate_drive(cfg)
    n = int(data.frame_times_s.shape[0])
    # the feature-track VO first: a camera that sees nothing fails here, before any rendering
    vo_sim = simulated_vo(data, workers)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.render.enabled:
        from geovo.sim.render import render_threads

        for side in ("left", "right"):
            (out / side).mkdir(exist_ok=True)
            _remove_stale_frames(out / side, n)
        with render_threads(workers):
            render_frames(out, data, scene_of(data), range(n), on_frame)
    return write_drive_files(out, data, vo_sim)


def write_drive_files(out_dir: str | Path, data: DriveData,
                      vo_sim: np.ndarray | None = None) -> DriveInfo:
    """Everything of a drive but the images: frame times, calib, GPS, truth, config."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = data.config
    cam = data.camera
    n = int(data.frame_times_s.shape[0])
    if vo_sim is None:
        vo_sim = simulated_vo(data)
    files: dict[str, Path] = {}
    if cfg.render.enabled:
        files["left"] = out / "left"
        files["right"] = out / "right"
    files["frame_times"] = out / "frame_times.txt"
    write_frame_times(files["frame_times"], data.frame_times_s)
    files["calib"] = out / "calib.yaml"
    c = rectified_calibration(cam)
    calib = StereoCalibration(
        K1=c["K1"], D1=c["D1"], K2=c["K2"], D2=c["D2"], R=c["R"], T=c["T"],
        image_size=(cam.width_px, cam.height_px), R1=c["R1"], R2=c["R2"], P1=c["P1"],
        P2=c["P2"], Q=c["Q"], meta={"source": "geovo simulate drive", "seed": cfg.seed},
    )
    write_calibration(files["calib"], calib, images_rectified=True)
    files["gps"] = out / "gps.gpx"
    write_gpx(files["gps"], data.gps, name=f"geovo-sim seed {cfg.seed}")
    key_t = data.frame_times_s[data.key_indices]
    true_traj = Trajectory(data.true_vo_poses, key_t)
    files["poses_true"] = out / "poses_true.txt"
    write_kitti_poses(files["poses_true"], true_traj)
    files["poses_true_tum"] = out / "poses_true_tum.txt"
    write_tum_trajectory(files["poses_true_tum"], true_traj)
    files["vo_sim"] = out / "vo_sim.txt"
    write_kitti_poses(files["vo_sim"], Trajectory(vo_sim, key_t))
    files["truth_frames"] = out / "truth_frames.csv"
    atomic_write_text(files["truth_frames"], truth_frames_csv(data))
    if data.gps_bias_m is not None:
        files["truth_gps_error"] = out / "truth_gps_error.csv"
        atomic_write_text(files["truth_gps_error"], truth_gps_error_csv(data))
    files["config"] = out / "config.json"
    atomic_write_text(files["config"], json_text(cfg.model_dump(mode="json")))
    files["truth"] = out / "truth.json"
    doc = truth_document(data, {k: p.name for k, p in files.items() if k != "truth"})
    atomic_write_text(files["truth"], json_text(doc))
    return DriveInfo(
        out_dir=out, n_frames=n, keyframe_step=data.keyframe_step, offset_s=data.offset_s,
        rotation_vo_to_enu=data.rotation_vo_to_enu, rotation_angle_deg=data.rotation_angle_deg,
        camera=cam, files=files,
    )
