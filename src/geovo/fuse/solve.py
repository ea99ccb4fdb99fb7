"""Solve the fusion graph: batch Levenberg-Marquardt, marginals, poses at every frame.

`fuse` takes in-memory arrays (timed key-frame VO poses, the GPS track, the
clock, an initial alignment) like `geovo.evaluation`, and returns a frozen
`FusionResult`; `fuse_evaluation` takes them from an `EvaluationResult`.
Nothing here reads, writes or prints.

Why our own LM loop: GTSAM's optimizers call a Python CustomFactor from their
worker threads, and on this 2-core machine that costs ~5 ms per call (the
threads wait for the GIL): 14 s per solve of a 3,000-pose graph with 360 GPS
factors against 0.6 s per Gauss-Newton step when the graph is linearised from
Python (`graph.linearize`, measured). The loop is the textbook one: a
Gauss-Newton step, and when it does not lower the cost, diagonal damping
lambda I (x10 until it does, /10 after a success). `fuse` runs it in numpy/scipy
(`geovo.fuse.sparse`: a 1 h drive in ~15 s instead of 133-180 s with GTSAM's
linearisation, elimination and Marginals); `optimize` below is the same loop over the
GTSAM graph, kept as the reference the numpy solver is tested against.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from geovo.config import FuseConfig
from geovo.errors import DataError
from geovo.fuse import sparse
from geovo.fuse.attitude import heading_pitch_roll_deg
from geovo.fuse.graph import GraphInputs, interpolate_poses, problem_arrays, vo_gap_steps
from geovo.fuse.noise import BiasModel, VoNoise, bad_fixes, estimate_vo_noise, fix_sigmas_m
from geovo.geo import track_to_local_m
from geovo.georef import Timing
from geovo.types import GpsTrack, Trajectory

# a 2-D GPS (no heights): the vertical of each fix is a non-measurement of this sigma
NO_HEIGHT_SIGMA_M = 1e4


@dataclass(frozen=True)
class FusionResult:
    """The fused trajectory: key-frames, every frame in the VO span, the fixes used."""

    config: FuseConfig
    origin: tuple[float, float, float]  # local ENU origin: the first fix (lat, lon, h)
    vo_noise: VoNoise
    bias: BiasModel
    lever_arm_m: np.ndarray
    key_t_cam_s: np.ndarray  # (K,)
    key_poses: np.ndarray  # (K, 4, 4) camera -> local ENU
    key_cov_enu_m2: np.ndarray  # (K, 3, 3) position covariance in ENU
    key_rot_cov_rad2: np.ndarray  # (K, 3, 3) rotation covariance, world-frame axes
    frame: np.ndarray  # (F,) index into the frame-time file (or the key-frames)
    frame_t_cam_s: np.ndarray
    frame_t_gps_s: np.ndarray
    frame_poses: np.ndarray  # (F, 4, 4)
    frame_cov_enu_m2: np.ndarray  # (F, 3, 3), interpolated between key-frames
    fix_index: np.ndarray  # (J,) index into the GPS track of each fix used
    fix_t_gps_s: np.ndarray
    fix_enu_m: np.ndarray  # (J, 3) measured
    fix_sigma_m: np.ndarray  # (J, 3) white sigma used
    fix_fused_m: np.ndarray  # (J, 3) fused antenna position at the fix time
    bias_m: np.ndarray  # (J, 3) estimated GPS bias (zeros without bias states)
    bias_sigma_m: np.ndarray  # (J, 3)
    vo_gaps: np.ndarray  # (G, 2) camera time of the key-frames around each VO gap
    iterations: int
    cost: float
    dof: int
    solve_s: float
    metrics: dict
    warnings: list[str] = field(default_factory=list)
    key_vo_scale: np.ndarray | None = None  # (K,) true step / VO step (estimate_scale only)
    key_vo_scale_sigma: np.ndarray | None = None  # (K,)

    @property
    def frame_attitude_deg(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return heading_pitch_roll_deg(self.frame_poses[:, :3, :3])

    @property
    def fix_residual_m(self) -> np.ndarray:
        """(J, 3) fused antenna minus GPS at each used fix."""
        return self.fix_fused_m - self.fix_enu_m


def camera_time_s(timing: Timing, t_gps_s: np.ndarray) -> np.ndarray:
    """Inverse of Timing.gps_time_s: g = tau + (t - c0) + rho (t - t0).

    c0 (camera_t0_s) is frame 0's camera time: 0 for a clock that starts at the first
    frame, ~1.7e9 s for epoch stamps (left out, epoch frame times found no fix in the VO
    span although `evaluate` on the same files synchronised them)."""
    g = np.asarray(t_gps_s, float)
    if timing.camera_t0_s is None:
        raise ValueError("Timing.camera_t0_s is unresolved: call for_camera_t0 first")
    return ((g - timing.offset_s + timing.camera_t0_s + timing.clock_rate * timing.clock_t0_s)
            / (1.0 + timing.clock_rate))


def _damped(lin: gtsam.GaussianFactorGraph, keys, dims, lam: float):
    out = gtsam.GaussianFactorGraph()
    out.push_back(lin)
    s = np.sqrt(lam)
    unit = {d: gtsam.noiseModel.Unit.Create(d) for d in set(dims)}
    for key, d in zip(keys, dims, strict=True):
        out.add(gtsam.JacobianFactor(key, s * np.eye(d), np.zeros(d), unit[d]))
    return out


def optimize(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
             cfg: FuseConfig) -> tuple[gtsam.Values, int, float]:
    """Levenberg-Marquardt from `values` (see the module docstring): (values, iterations, cost)."""
    keys = list(values.keys())
    dims = [{ord("x"): 6, ord("s"): 1}.get(gtsam.Symbol(k).chr(), 3) for k in keys]
    cost = graph.error(values)
    lam = 0.0
    it = 0
    for it in range(1, cfg.max_iterations + 1):  # noqa: B007 (it is returned)
        lin = graph.linearize(values)
        while True:
            delta = (lin if lam == 0.0 else _damped(lin, keys, dims, lam)).optimize()
            new = values.retract(delta)
            new_cost = graph.error(new)
            if new_cost <= cost or lam > 1e8:
                break
            lam = 1e-4 if lam == 0.0 else 10.0 * lam
        if new_cost > cost:  # no step lowers the cost: at the minimum
            break
        drop = (cost - new_cost) / max(cost, 1e-300)
        values, cost = new, new_cost
        lam = 0.0 if lam <= 1e-4 else lam / 10.0
        if drop < cfg.relative_tolerance:
            break
    return values, it, cost


def _key_covariances(cov6: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ENU position and world-axis rotation covariances from the body-frame 6x6 marginals."""
    cr = cov6[:, :3, :3]
    cp = cov6[:, 3:, 3:]
    # Pose3 retract T Exp(xi): both perturbations are in the camera frame; rotate to ENU
    cp = rot @ cp @ np.transpose(rot, (0, 2, 1))
    cr = rot @ cr @ np.transpose(rot, (0, 2, 1))
    return cp, cr


def _fix_selection(gps: GpsTrack, t_cam_fix: np.ndarray, t_key: np.ndarray, gaps: np.ndarray,
                   cfg: FuseConfig) -> tuple[np.ndarray, list[str]]:
    bad, counts = bad_fixes(gps, cfg)
    inside = (t_cam_fix >= t_key[0]) & (t_cam_fix <= t_key[-1])
    in_gap = np.zeros(len(gps), bool)
    for k in gaps:  # inside a VO gap the pose at the fix time is unknown
        in_gap |= (t_cam_fix > t_key[k]) & (t_cam_fix < t_key[k + 1])
    warnings = []
    reasons = [f"{n} {what}" for what, n in (("without a position", counts["no_fix"]),
               (f"with HDOP > {cfg.max_hdop:g}", counts["hdop"]),
               (f"with accuracy > {cfg.max_accuracy_m:g} m", counts["accuracy"])) if n]
    if reasons:
        warnings.append(f"fuse: {int(bad.sum())} GPS fixes left out as bad ({', '.join(reasons)})")
    return inside & ~bad & ~in_gap, warnings


def fuse(
    traj: Trajectory,
    gps: GpsTrack,
    timing: Timing,
    init_rotation: np.ndarray,
    init_translation_m: np.ndarray,
    cfg: FuseConfig | None = None,
    lever_arm_m=(0.0, 0.0, 0.0),
    frame_times_s: np.ndarray | None = None,
    poses_name: str = "trajectory",
) -> FusionResult:
    """Fuse timed key-frame VO poses with the GPS (METHOD §9).

    `init_rotation`, `init_translation_m`: VO frame -> local ENU at the first fix
    (an alignment; only the initial guess). `frame_times_s`: every camera frame
    (those inside the key-frames' time span get a pose); None: the key-frames only,
    numbered as poses.
    """
    cfg = cfg or FuseConfig()
    timing = timing.for_camera_t0(float(traj.timestamps_s[0]))  # an offset given by hand
    t0 = time.perf_counter()
    if traj.timestamps_s is None or len(traj) < 2:
        raise DataError(f"{poses_name}: fusion needs at least 2 timed poses, found "
                        f"{len(traj)}{'' if traj.timestamps_s is not None else ' untimed'}")
    if not np.isfinite(traj.poses).all():
        bad = int(np.argmax(~np.isfinite(traj.poses).all(axis=(1, 2))))
        raise DataError(f"{poses_name}: pose {bad} contains NaN or inf")
    t_key = traj.timestamps_s
    if np.any(np.diff(t_key) <= 0):
        k = int(np.argmax(np.diff(t_key) <= 0))
        raise DataError(f"{poses_name}: pose times must increase; pose {k + 1} at "
                        f"{t_key[k + 1]!r} s follows {t_key[k]!r} s")
    lever = np.asarray(lever_arm_m, float)
    warnings: list[str] = []
    gps_enu = track_to_local_m(gps, "enu")
    dims = 3
    sig_all = fix_sigmas_m(gps, cfg)
    if not np.isfinite(gps_enu[:, 2]).all():
        dims = 2
        warnings.append("fuse: the GPS log has no (complete) heights: fused heights follow the "
                        "VO only (no vertical GPS factor)")
    t_cam_fix = camera_time_s(timing, gps.t_s)

    gaps = vo_gap_steps(t_key, cfg)
    use, sel_warnings = _fix_selection(gps, t_cam_fix, t_key, gaps, cfg)
    warnings += sel_warnings
    if gaps.size:
        warnings.append(
            f"fuse: {poses_name}: the VO has {gaps.size} gap(s) (first {t_key[gaps[0]]:.3f} .. "
            f"{t_key[gaps[0] + 1]:.3f} s camera time); bridged by the GPS alone: a weak tie of "
            f"{cfg.gap_sigma_m_per_s:g} m/s and {cfg.gap_sigma_deg:g} deg across each")
    fix_index = np.flatnonzero(use)
    if fix_index.size < 3:
        raise DataError(f"{poses_name} vs {gps.source or 'GPS log'}: only {fix_index.size} good "
                        "GPS fixes fall inside the VO time span; fusion needs at least 3")

    r0 = np.asarray(init_rotation, float)
    init = traj.poses.copy()
    init[:, :3, :3] = r0 @ traj.rotations
    init[:, :3, 3] = traj.positions_m @ r0.T + np.asarray(init_translation_m, float)
    z = gps_enu[fix_index].copy()
    sig = sig_all[fix_index].copy()
    if dims == 2:
        ant0 = interpolate_poses(t_cam_fix[fix_index], t_key, init)
        z[:, 2] = ant0[:, 2, 3] + ant0[:, 2, :3] @ lever
        sig[:, 2] = NO_HEIGHT_SIGMA_M

    bias = BiasModel(cfg.bias_sigma_m, cfg.bias_tau_s, cfg.gps_vertical_factor)
    vo_noise = VoNoise(cfg.vo_sigma_t_per_m, cfg.vo_sigma_t_m, cfg.vo_sigma_r_per_deg,
                       cfg.vo_sigma_r_deg)
    if cfg.vo_noise == "estimate":
        vo_noise, why = _estimate_noise(traj, lever, t_cam_fix[fix_index], gps.t_s[fix_index],
                                        z, sig, bias, cfg)
        if why:
            warnings.append(f"fuse: {why}")

    floor = (gps_step_m(t_key, t_cam_fix[fix_index], z) if cfg.vo_step_from_gps else None)
    inp = GraphInputs(t_key, traj.poses, init, t_cam_fix[fix_index], gps.t_s[fix_index], z, sig,
                      lever, floor)
    pb, vo_gaps = problem_arrays(inp, vo_noise, bias, cfg)
    with np.errstate(all="ignore"):
        key_poses, bias_m, scale, iterations, cost = sparse.optimize(
            pb, init, np.zeros((fix_index.size, 3)), cfg.max_iterations, cfg.relative_tolerance)
        try:
            cov6, cov_b, var_s = sparse.marginals(pb, key_poses, bias_m, scale)
        except (np.linalg.LinAlgError, RuntimeError) as err:
            raise DataError(f"{poses_name}: the fused poses are not determined by the data "
                            f"({err}); a VO gap on a straight road, or too few GPS fixes"
                            ) from None
    n_key = len(traj)
    cov_p, cov_r = _key_covariances(cov6, key_poses[:, :3, :3])
    if pb.has_bias:
        bias_sig = np.sqrt(np.diagonal(cov_b, axis1=1, axis2=2))
    else:
        bias_m = np.zeros((fix_index.size, 3))
        bias_sig = np.zeros((fix_index.size, 3))
    at_fix = interpolate_poses(inp.fix_t_cam_s, t_key, key_poses)
    fused_ant = at_fix[:, :3, 3] + at_fix[:, :3, :3] @ lever

    if frame_times_s is None:  # the poses are the frames (as in geovo.georef)
        frame = np.arange(n_key)
        t_frames = t_key
    else:
        ft = np.asarray(frame_times_s, float)
        frame = np.flatnonzero((ft >= t_key[0]) & (ft <= t_key[-1]))
        t_frames = ft[frame]
    frame_poses = interpolate_poses(t_frames, t_key, key_poses)
    frame_cov = _interpolate_cov(t_frames, t_key, cov_p)
    dof = 3 * fix_index.size
    res_h = (fused_ant - z)[:, :2]
    metrics = {
        "fused_gps_residual_rms_m": float(np.sqrt(np.mean(np.sum(res_h**2, axis=1)))),
        "fused_nees": float(2.0 * cost / dof),
        "fused_vo_noise": vo_noise.to_dict(),
        "fused_gps_bias": {**bias.to_dict(),
                           "estimated_rms_m": [float(x) for x in
                                               np.sqrt(np.mean(bias_m**2, axis=0))]},
        "fused_gps_white_sigma_median_m": float(np.median(sig[:, 0])),
        "fused_n_keyframes": n_key,
        "fused_n_frames": int(frame.size),
        "fused_n_fixes_used": int(fix_index.size),
        "fused_n_fixes_left_out": int(len(gps) - fix_index.size),
        "fused_vo_gaps": int(vo_gaps.size),
        "fused_iterations": iterations,
        "fused_solve_s": round(time.perf_counter() - t0, 3),
        "fused_sigma_h_median_m": float(np.median(np.sqrt(cov_p[:, 0, 0] + cov_p[:, 1, 1]))),
        "fused_lever_arm_m": [float(x) for x in lever],
        "fused_frame": "local ENU (pymap3d) at the first GPS fix",
    }
    scale_sig = None
    if pb.has_scale:
        scale_sig = np.sqrt(np.maximum(var_s, 0.0))
        metrics.update(_scale_metrics(scale, scale_sig, pb.rel, cfg))
    return FusionResult(
        config=cfg, origin=_origin(gps), vo_noise=vo_noise, bias=bias, lever_arm_m=lever,
        key_t_cam_s=t_key, key_poses=key_poses, key_cov_enu_m2=cov_p, key_rot_cov_rad2=cov_r,
        frame=frame, frame_t_cam_s=t_frames, frame_t_gps_s=timing.gps_time_s(t_frames),
        frame_poses=frame_poses, frame_cov_enu_m2=frame_cov, fix_index=fix_index,
        fix_t_gps_s=gps.t_s[fix_index], fix_enu_m=z, fix_sigma_m=sig, fix_fused_m=fused_ant,
        bias_m=bias_m, bias_sigma_m=bias_sig,
        vo_gaps=np.column_stack([t_key[vo_gaps], t_key[vo_gaps + 1]]),
        iterations=iterations, cost=float(cost), dof=dof,
        solve_s=time.perf_counter() - t0, metrics=metrics, warnings=warnings,
        key_vo_scale=scale if pb.has_scale else None, key_vo_scale_sigma=scale_sig,
    )


def _scale_metrics(scale: np.ndarray, sigma: np.ndarray, rel: np.ndarray,
                   cfg: FuseConfig) -> dict:
    """The VO scale state in metrics.json: its distance-weighted mean, the median marginal
    sigma of a key-frame's scale (the mean's own sigma for a near-constant walk), the range."""
    w = np.linalg.norm(rel[:, :3, 3], axis=1)
    s_step = scale[:-1]
    mean = float(np.sum(w * s_step) / np.sum(w)) if np.sum(w) > 0 else float(np.mean(scale))
    return {"fused_vo_scale": mean, "fused_vo_scale_sigma": float(np.median(sigma)),
            "fused_vo_scale_range": [float(scale.min()), float(scale.max())],
            "fused_vo_scale_walk_per_sqrt_m": cfg.scale_walk_per_sqrt_m,
            "fused_vo_scale_meaning": "true step = scale x VO step (the VO's translation); "
            "a random walk per key-frame along the distance driven"}


def gps_step_m(t_key: np.ndarray, t_fix: np.ndarray, z: np.ndarray, half: int = 2
               ) -> np.ndarray:
    """(K-1,) the distance the GPS says was driven in each key-frame step: its horizontal
    speed over +-half fixes (chord / time: a lower bound in turns), times the step's time."""
    n = len(t_fix)
    if n < 2:
        return np.zeros(len(t_key) - 1)
    j = np.arange(n)
    lo, hi = np.clip(j - half, 0, n - 1), np.clip(j + half, 0, n - 1)
    dt = t_fix[hi] - t_fix[lo]
    v = np.linalg.norm(z[hi, :2] - z[lo, :2], axis=1) / np.where(dt > 0, dt, np.inf)
    mid = 0.5 * (t_key[1:] + t_key[:-1])
    return np.interp(mid, t_fix, v) * np.diff(t_key)


def _origin(gps: GpsTrack) -> tuple[float, float, float]:
    h0 = float(gps.height_m[0])
    return float(gps.lat_deg[0]), float(gps.lon_deg[0]), h0 if np.isfinite(h0) else 0.0


def _interpolate_cov(t: np.ndarray, t_key: np.ndarray, cov: np.ndarray) -> np.ndarray:
    k = np.clip(np.searchsorted(t_key, t, side="right") - 1, 0, len(t_key) - 2)
    a = ((t - t_key[k]) / (t_key[k + 1] - t_key[k]))[:, None, None]
    return (1 - a) * cov[k] + a * cov[k + 1]


def _estimate_noise(traj: Trajectory, lever: np.ndarray, t_cam_fix: np.ndarray,
                    t_gps_fix: np.ndarray, z: np.ndarray, sig: np.ndarray, bias: BiasModel,
                    cfg: FuseConfig) -> tuple[VoNoise, str | None]:
    """The Δs of the VO antenna track and of the GPS over consecutive used fixes."""
    ant = traj.positions_m + traj.rotations @ lever
    p = np.column_stack([np.interp(t_cam_fix, traj.timestamps_s, ant[:, i]) for i in range(3)])
    ds_vo = np.linalg.norm(np.diff(p, axis=0), axis=1)
    ds_gps = np.linalg.norm(np.diff(z[:, :2], axis=0), axis=1) if sig[0, 2] > 1e3 else \
        np.linalg.norm(np.diff(z, axis=0), axis=1)
    dt_fix = float(np.median(np.diff(t_gps_fix)))
    steps = dt_fix / float(np.median(np.diff(traj.timestamps_s)))
    return estimate_vo_noise(ds_vo, ds_gps, steps, float(np.median(sig[:, 0])), bias, dt_fix,
                             cfg)


def fuse_evaluation(res, frame_times_s: np.ndarray | None, cfg: FuseConfig | None = None,
                    traj: Trajectory | None = None, poses_name: str = "trajectory"
                    ) -> FusionResult:
    """Fuse with an evaluation's clock, alignment (initial guess) and lever arm.

    `traj`: the timed VO poses the evaluation scored (needed for their rotations).
    """
    from geovo.georef import timing_from_metrics

    a = res.config.align
    timing = timing_from_metrics(res.metrics, a.method, a.n_intervals, a.start_interval)
    al = res.alignment
    return fuse(traj, res.gps, timing, al.rotation, al.translation_m, cfg,
                res.config.lever_arm_m, frame_times_s, poses_name)
