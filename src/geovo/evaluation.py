"""The evaluation pipeline of `geovo evaluate`: sync -> align -> metrics (METHOD §3-5).

It ties the pure maths modules together on in-memory data and returns one
`EvaluationResult`; reading input files is `load_inputs`, writing outputs is
`geovo.report.evaluation_output`. Nothing here prints.

GPS without heights (GPX without <ele>, RMC-only NMEA, CSV without h) is ordinary:
if any fix lacks a height the whole log is evaluated in the horizontal plane
(`gps_dims` 2): GPS z is 0, the alignment maps VO onto that plane, and Δs, Δφ,
position errors and drift use east/north only. The offset search compares the VO
path (3-D) with the horizontal GPS path; a road grade g lengthens the VO path by
~g²/2 (0.1 % at 5 %), a scale the offset is insensitive to.
Errors from the maths layer are re-raised naming the pose file and the GPS log.
"""

from __future__ import annotations

import warnings as py_warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from geovo import align as align_mod
from geovo import metrics as metrics_mod
from geovo import sync as sync_mod
from geovo.config import EvaluateConfig
from geovo.errors import AlignmentError, DataError, SyncError
from geovo.geo import to_local_m, track_to_local_m
from geovo.io.gps import GpsDataWarning, read_gps
from geovo.io.poses import read_poses
from geovo.io.timestamps import read_frame_times
from geovo.sync import positions as sync_positions
from geovo.types import GpsTrack, Trajectory

# auto's APE above this multiple of the whole-overlap se3 (yaw in 2-D) fit's is warned
# about first (README "--align auto"; issue 20's acceptance bound).
_CHECK_RATIO = 1.25
# A GPS whose fixes all lie within this horizontal radius of their median never moved
# (a parked receiver wanders a few metres); there is no path to score VO against.
MIN_GPS_EXTENT_M = 10.0


@dataclass(frozen=True)
class EvaluationResult:
    """Everything `geovo evaluate` computed, arrays included, for writers and figures."""

    config: EvaluateConfig
    sync: sync_mod.SyncResult
    alignment: align_mod.Alignment
    gps: GpsTrack
    gps_local_m: np.ndarray  # (M, 3) every fix in the local frame
    overlap: np.ndarray  # (M,) bool, fixes inside the shifted VO time span
    vo_times_s: np.ndarray  # (N,) camera time of every pose, on the camera's own clock
    vo_aligned_m: np.ndarray  # (N, 3) every VO position in the GPS frame (z NaN in 2-D)
    vo_at_gps_aligned_m: np.ndarray  # (K, 3) aligned VO at the overlapping GPS times
    intervals: metrics_mod.IntervalMetrics
    position_errors_m: np.ndarray  # (K,) |aligned VO - GPS| at the overlapping fixes
    metrics: dict
    warnings: list[str] = field(default_factory=list)
    gps_dims: int = 3  # 2: no (complete) GPS heights, evaluated in the horizontal plane
    clock: sync_mod.ClockFit | None = None  # tau, rho and their intervals (None: offset only)
    # camera time of frame 0 (pose 0): sync and clock run on camera time since frame 0, so
    # offset_s is the GPS time of frame 0 whatever the camera clock's origin (epoch stamps)
    camera_t0_s: float = 0.0

    @property
    def gps_times_overlap_s(self) -> np.ndarray:
        return self.gps.t_s[self.overlap]

    @property
    def clock_rate(self) -> float:
        """rho of t_gps = tau + (1 + rho) t_cam (0 for the offset clock model)."""
        return 0.0 if self.clock is None else self.clock.rate

    def gps_time_s(self, t_cam_s: np.ndarray) -> np.ndarray:
        """GPS time of camera times: tau + (1 + rho) (t_cam - t_cam0) (METHOD §8)."""
        t_rel = np.asarray(t_cam_s, dtype=float) - self.camera_t0_s
        if self.clock is None:
            return self.sync.offset_s + t_rel
        return self.clock.gps_time_s(t_rel)


def pose_times(n_poses: int, frame_times_s: np.ndarray, frame_step: int, source: str) -> np.ndarray:
    """Camera time of pose i = frame_times[i * frame_step] (METHOD §2)."""
    needed = (n_poses - 1) * frame_step + 1
    if needed > len(frame_times_s):
        raise DataError(
            f"{source}: {n_poses} poses with frame step {frame_step} need at least {needed} "
            f"frame timestamps, found {len(frame_times_s)}"
        )
    return frame_times_s[: needed : frame_step].copy()


def _check_forgotten_frame_step(n_poses: int, n_frames: int, cfg: EvaluateConfig,
                                source: str) -> None:
    """Refuse poses that cover ~1/K of the frame times (K >= 2) when no frame step was given.

    VO run on every K-th frame gives ceil(F/K) poses for F frame times; read with step 1
    they would be timed K times too fast and the offset search would settle somewhere
    (fer-bumble: 108 s instead of 3.05 s) behind a mere coverage warning. A frame step
    set explicitly (--frame-step, also 1 for a VO that stopped early) is trusted.
    """
    if "frame_step" in cfg.model_fields_set or n_poses < 2 or n_poses >= n_frames:
        return
    k = round(n_frames / n_poses)
    if k >= 2 and abs(-(-n_frames // k) - n_poses) <= 1:
        raise DataError(
            f"{source}: {n_poses} poses for {n_frames} frame times: that is one pose every "
            f"{k} frames (ceil({n_frames}/{k}) = {-(-n_frames // k)}); give --frame-step {k} "
            f"(or --frame-step 1 if the poses are the first {n_poses} frames)"
        )


def load_inputs(
    poses_path: str | Path,
    gps_path: str | Path,
    frame_times_path: str | Path | None,
    cfg: EvaluateConfig,
    gps_topic: str | None = None,
) -> tuple[Trajectory, GpsTrack, list[str]]:
    """Read poses (timed by the frame-time file or their own TUM stamps) and the GPS log
    (`gps_topic`: which topic of a ROS bag)."""
    warnings: list[str] = []
    traj = read_poses(poses_path, cfg.poses_format)
    if frame_times_path is not None and traj.timestamps_s is not None:
        raise DataError(
            f"{poses_path}: TUM poses carry their own timestamps and --frame-times "
            f"{frame_times_path} was also given; two clocks for one trajectory: drop "
            "--frame-times to use the TUM stamps, or give KITTI poses with --frame-times"
        )
    if frame_times_path is not None:
        frame_times = read_frame_times(frame_times_path)
        _check_forgotten_frame_step(len(traj), len(frame_times), cfg, str(poses_path))
        t = pose_times(len(traj), frame_times, cfg.frame_step, str(poses_path))
        covered = (len(frame_times) - 1) // cfg.frame_step + 1
        if len(traj) < covered:
            warnings.append(
                f"{poses_path}: {len(traj)} poses cover only the first "
                f"{(len(traj) - 1) * cfg.frame_step + 1} of {len(frame_times)} frames"
            )
        traj = traj.with_timestamps(t)
    elif traj.timestamps_s is None:
        raise DataError(
            f"{poses_path}: KITTI poses carry no timestamps; give --frame-times "
            "(one camera timestamp per frame)"
        )
    with py_warnings.catch_warnings(record=True) as caught:
        py_warnings.simplefilter("always", GpsDataWarning)
        gps = read_gps(gps_path, topic=gps_topic)
    warnings.extend(str(w.message) for w in caught if issubclass(w.category, GpsDataWarning))
    return traj, gps, warnings


def _check_trajectory(traj: Trajectory, name: str) -> None:
    if traj.timestamps_s is None:
        raise DataError(f"{name}: the trajectory has no timestamps")
    if len(traj) < 2:
        raise DataError(f"{name}: the trajectory has {len(traj)} pose(s); at least 2 are "
                        "needed to evaluate it")
    bad = ~np.isfinite(traj.poses).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"{name}: pose {int(np.argmax(bad))} contains NaN or inf")


def _local_positions(gps: GpsTrack, geo: str, name: str) -> tuple[np.ndarray, int, list[str]]:
    """(local positions, gps_dims, warnings); if any fix lacks a height, every fix is put on
    the origin's height, so no height (known or not) reaches east/north, and z = 0.

    z = 0 exactly, not the local up of those height-0 points: on the ellipsoid the tangent
    frame's up falls by ~d^2/2R with the distance d from the origin (4.6 m at 7.7 km), a
    drop the 2-D VO (height zeroed) does not have; kept, it would be scored as error.
    """
    no_h = ~np.isfinite(gps.height_m)
    if not no_h.any():
        return track_to_local_m(gps, geo), 3, []
    out = to_local_m(gps.lat_deg, gps.lon_deg, np.zeros(len(gps)), geo)
    out[:, 2] = 0.0  # the horizontal plane of the local tangent frame, no curvature term
    warnings = []
    if not no_h.all():  # a mix: 2-D as a whole, never a log that jumps in height
        warnings.append(
            f"gps: {name}: {int(no_h.sum())} of {no_h.size} fixes have no height (first: fix "
            f"{int(np.argmax(no_h))}); the whole log is evaluated in the horizontal plane (2-D)"
        )
    return out, 2, warnings


def _check_moves(gps_p: np.ndarray, name: str, where: str) -> None:
    """Refuse a GPS that never moves horizontally: there is no path to compare with."""
    xy = gps_p[:, :2]
    radius_m = float(np.max(np.linalg.norm(xy - np.median(xy, axis=0), axis=1)))
    if radius_m < MIN_GPS_EXTENT_M:
        raise DataError(
            f"{name}: the GPS never moves horizontally{where}: all {xy.shape[0]} fixes lie "
            f"within {radius_m:.2f} m of their median position (need {MIN_GPS_EXTENT_M:g} m); "
            "a parked receiver gives no path to score the VO against"
        )


def _line_like(p: np.ndarray) -> bool:
    """Points on one straight line (rank <= 1 after centring, to float precision)."""
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(s.size < 2 or s[1] <= 1e-9 * max(float(s[0]), 1e-300))


def _alignment_context(err: AlignmentError, vo_m: np.ndarray, gps_m: np.ndarray) -> str:
    """What about the matched data made the alignment fail (for the error message)."""
    if "degenerate" not in str(err):
        return ""
    parts = [who for who, p in (("GPS fixes", gps_m), ("VO positions", vo_m)) if _line_like(p)]
    if not parts:
        return ""
    return (f" (the matched {' and the matched '.join(parts)} lie on one straight line; use "
            "--align first-n or yaw, or a drive with turns)")


def evaluate(
    traj: Trajectory, gps: GpsTrack, cfg: EvaluateConfig, poses_name: str = "trajectory"
) -> EvaluationResult:
    """Synchronise, align and score a timed VO trajectory against a GPS track.

    `poses_name` (usually the pose file) and `gps.source` name the inputs in errors.
    """
    gps_name = gps.source or "GPS log"
    _check_trajectory(traj, poses_name)
    # One meaning of offset_s for every camera clock (KITTI + --frame-times, TUM stamps,
    # relative or Unix epoch): the GPS time of camera frame 0. Everything below runs on
    # camera time since frame 0 (exact: Sterbenz), the user's own clock is kept for outputs.
    camera_t0 = float(traj.timestamps_s[0])
    t_vo = traj.timestamps_s - camera_t0
    p_vo = antenna_positions_m(traj, cfg.lever_arm_m)
    gps_p, gps_dims, dim_warnings = _local_positions(gps, cfg.geo, gps_name)
    _check_moves(gps_p, gps_name, "")

    try:
        # the receiver's accuracy is a sigma; HDOP only scales one (README "Choosing the offset")
        kind = "accuracy" if np.isfinite(gps.accuracy_m).any() else "hdop"
        sync = sync_mod.estimate_offset(t_vo, p_vo, gps.t_s, gps_p, cfg.sync,
                                        sigma_rel=_fix_quality(gps), sigma_kind=kind)
        frame_interval_s = float(np.median(np.diff(t_vo))) / cfg.frame_step
        clock, clock_warnings = _fit_clock(t_vo, p_vo, gps.t_s, gps_p, sync, cfg,
                                           frame_interval_s, _fix_quality(gps))
    except SyncError as err:
        raise SyncError(f"{poses_name} vs {gps_name}: {err}") from None
    if clock.model == "affine":
        sync = replace(sync, offset_s=clock.offset_s, cost_m2=clock.cost_m2)
    tau = sync.offset_s

    t_cam_at_gps = clock.camera_time_s(gps.t_s)
    overlap = (t_cam_at_gps >= t_vo[0]) & (t_cam_at_gps <= t_vo[-1])
    k = int(overlap.sum())
    n_needed = cfg.align.start_interval + cfg.align.n_intervals + 1
    at = f"{poses_name} vs {gps_name}: only {k} GPS fixes fall inside the VO time span at " \
         f"offset {tau:.3f} s"
    if cfg.align.method == "first-n" and k < n_needed:
        raise AlignmentError(
            f"{at}; first-n alignment needs at least {n_needed} (start "
            f"{cfg.align.start_interval} + N={cfg.align.n_intervals} + 1): lower --align-n or "
            "--align-start"
        )
    if k < 3:
        raise AlignmentError(f"{at}; at least 3 are needed to align")
    vo_at_gps, _ = sync_mod.interpolate_positions(t_cam_at_gps[overlap], t_vo, p_vo)
    gps_ov = gps_p[overlap]
    _check_moves(gps_ov, gps_name, f" while the VO runs (offset {tau:.3f} s)")

    auto_inputs = {}
    if cfg.align.method == "auto":
        quality = _fix_quality(gps, overlap)
        auto_inputs = {"t_s": gps.t_s[overlap], "sigma_rel": quality,
                       "low_speed_threshold_m": cfg.metrics.low_speed_threshold_m}
    try:
        alignment = align_mod.align(cfg.align.method, vo_at_gps, gps_ov, cfg.align,
                                    **auto_inputs)
    except AlignmentError as err:
        raise AlignmentError(
            f"{poses_name} vs {gps_name}, {k} GPS fixes inside the VO span at offset "
            f"{tau:.3f} s: {err}{_alignment_context(err, vo_at_gps, gps_ov)}"
        ) from None
    vo_at_gps_aligned = alignment.apply(vo_at_gps)
    vo_aligned = alignment.apply(p_vo)
    if gps_dims == 2:  # score east/north only; the VO height is not evaluated
        vo_at_gps_aligned[:, 2] = 0.0
        vo_aligned[:, 2] = np.nan
        gps_p = gps_p.copy()
        gps_p[:, 2] = np.nan

    intervals = metrics_mod.interval_metrics(
        gps_ov, vo_at_gps_aligned, cfg.metrics.low_speed_threshold_m
    )
    errors = metrics_mod.absolute_position_errors_m(gps_ov, vo_at_gps_aligned)
    drift: float | None = metrics_mod.final_drift_percent(gps_ov, vo_at_gps_aligned)
    # the GPS's own noise where the receiver gives it (accuracy_m): a path shorter than 10x
    # that is mostly noise, and so is a drift % over it
    acc = gps.accuracy_m[overlap]
    noise_m = float(np.median(acc[np.isfinite(acc)])) if np.isfinite(acc).any() else None
    short = metrics_mod.short_path_warning(float(np.nansum(intervals.ds_gps_m)), noise_m,
                                           "drift %")
    if short is not None:
        drift = None

    # The check (README "--align auto"): a rigid fit over the whole overlap, se3 (yaw in 2-D);
    # se3 is the least-squares minimum of the APE over all rigid transforms, so a rigid auto
    # can only be worse than it, and more than _CHECK_RATIO worse means auto's window misled.
    check_method = "yaw" if gps_dims == 2 else "se3"
    check_first: list[str] = []
    ape_check = None
    ape_check_fields: dict[str, float] = {}
    if cfg.align.method == "auto":
        try:
            check = align_mod.align(check_method, vo_at_gps, gps_ov, cfg.align)
        except AlignmentError:
            check = None
        if check is not None:
            at_check = check.apply(vo_at_gps)
            if gps_dims == 2:
                at_check[:, 2] = 0.0
            ape_check_fields = metrics_mod.ape_fields(
                metrics_mod.absolute_position_errors_m(gps_ov, at_check), check_method)
            ape_check = ape_check_fields[metrics_mod.ape_key(check_method)]
            ape_auto = float(np.sqrt(np.mean(errors ** 2)))
            if ape_auto > _CHECK_RATIO * ape_check:
                check_first.append(
                    f"align: auto's APE {ape_auto:.3f} m is more than {_CHECK_RATIO:g}x that of "
                    f"a plain {check_method} fit over the whole overlap ({ape_check:.3f} m): its "
                    f"rotation is likely wrong; rerun with --align {check_method}"
                )
    # conditioning warnings first: they decide whether the absolute numbers mean anything
    # ... and an offset the position stage chose over the Δs minimum comes before all
    n_lead = 1 if sync.decided_by == "positions" else 0
    warnings = (list(sync.warnings[:n_lead]) + check_first + list(alignment.warnings)
                + dim_warnings + list(sync.warnings[n_lead:]) + clock_warnings)
    if short is not None:
        warnings.append(short)
    summary = intervals.summary()
    metrics = {
        "offset_s": float(tau),
        "gps_dims": gps_dims,
        "sync_cost": float(sync.cost_m2),
        "sync_range_s": [float(x) for x in sync.range_s],
        "sync_step_s": float(sync.step_s),
        **_offset_choice_fields(sync),
        **{key: _jsonable(v) for key, v in summary.items()},
        "align_method": alignment.method,
        "align_rotation_deg": float(alignment.rotation_deg),
        "align_translation_m": [float(x) for x in alignment.translation_m],
        "align_scale": float(alignment.scale),
        "align_degenerate": bool(alignment.degenerate),
        "align_window": None if alignment.window is None else list(alignment.window),
        "align_stretch": None if alignment.stretch is None else list(alignment.stretch),
        "align_rotation_ci_deg": _opt_float(alignment.rotation_ci_deg),
        "align_heading_deg": float(alignment.heading_deg),
        "align_heading_ci_deg": _opt_float(alignment.heading_ci_deg),
        "align_tilt_deg": float(alignment.tilt_deg),
        "align_tilt_ci_deg": _opt_float(alignment.tilt_ci_deg),
        # auto only: which path it took ("window", "grown", "level-yaw") and its check fit
        "align_auto_path": alignment.auto_path,
        "align_check_method": check_method if cfg.align.method == "auto" else None,
        "offset_ci_s": [float(x) for x in clock.offset_ci_s],
        "clock_model": clock.model,
        "clock_drift_ppm": float(clock.drift_ppm) if clock.model == "affine" else None,
        "clock_rate": float(clock.rate),  # rho, for georeferencing (geovo georef --from)
        # camera time of frame 0 (the user's clock), where offset_s and the rate count from:
        # t_gps = offset_s + (1 + rho) (t_cam - camera_t0_s)
        "camera_t0_s": camera_t0,
        "clock_t0_s": float(clock.t0_cam_s) + camera_t0,
        "clock_drift_ci_ppm": (None if clock.rate_ci_ppm is None
                               else [float(x) for x in clock.rate_ci_ppm]),
        # which stage gave the affine clock: "positions" (per-window rigid fits) or "ds"
        "clock_stage": clock.stage if clock.model == "affine" else None,
        "clock_windows": clock.n_windows if clock.stage == "positions" else None,
        "lever_arm_m": [float(x) for x in cfg.lever_arm_m],
        "geo": cfg.geo,
        # which reader read the GPS log (detected from its content) and what it says it read
        "gps_format": gps.format or None,
        "gps_source": gps.source or None,
        "n_gps_fixes": len(gps),
        "n_gps_fixes_overlap": k,
        "n_poses": len(traj),
        "gps_gaps": [[float(a), float(b)] for a, b in sync.gaps],
        # absolute errors name their alignment (README "Names of the absolute errors"):
        # ape_<align_method>_rmse_m etc., and auto's check fit under its own name
        "ape_alignment": alignment.method,
        **metrics_mod.ape_fields(errors, alignment.method),
        **ape_check_fields,
        "final_drift_percent": None if drift is None else float(drift),
        "gps_distance_m": float(np.nansum(intervals.ds_gps_m)),
        "vo_distance_m": float(np.nansum(intervals.ds_vo_m)),
        "warnings": warnings,
    }
    return EvaluationResult(
        config=cfg,
        sync=sync,
        alignment=alignment,
        gps=gps,
        gps_local_m=gps_p,
        overlap=overlap,
        vo_times_s=traj.timestamps_s,
        vo_aligned_m=vo_aligned,
        vo_at_gps_aligned_m=vo_at_gps_aligned,
        intervals=intervals,
        position_errors_m=errors,
        metrics=metrics,
        warnings=warnings,
        gps_dims=gps_dims,
        clock=clock,
        camera_t0_s=camera_t0,
    )


def antenna_positions_m(traj: Trajectory, lever_arm_m) -> np.ndarray:
    """p_vo + R_vo l: where the GPS antenna was, l given in the camera frame (METHOD §8)."""
    lever = np.asarray(lever_arm_m, dtype=np.float64)
    if not np.any(lever):
        return traj.positions_m
    return traj.positions_m + traj.rotations @ lever


def _fix_quality(gps: GpsTrack, mask: np.ndarray | None = None) -> np.ndarray | None:
    """Per-fix error relative to the median: the receiver's own accuracy in metres (OXTS,
    NavSatFix, a CSV accuracy column) where given, else HDOP; None when neither is known."""
    sel = slice(None) if mask is None else mask
    quality = gps.accuracy_m[sel]
    if not np.isfinite(quality).any():
        quality = gps.hdop[sel]
    med = np.nanmedian(quality) if np.isfinite(quality).any() else np.nan
    return quality / med if med > 0 else None


def _fit_clock(t_vo, p_vo, g_t, gps_p, sync, cfg: EvaluateConfig, frame_interval_s: float,
               sigma_rel: np.ndarray | None = None):
    """The clock model of cfg.sync.clock with its 95 % intervals, and the warnings it raises.

    Offset model: the Δs offset and its interval alone (Table I's offset, METHOD §3), and
    a trend check: the affine rate's interval (position stage where well conditioned,
    else the Δs profile) excluding 0 with a drift over the drive of at least half a
    frame means the residuals trend in time.
    Affine model: the Δs profile is the coarse stage; the position stage
    (geovo.sync.positions) refines (tau, rho) from it and replaces it unless
    `choose_clock` finds it ill-conditioned.
    """
    sc = cfg.sync
    warnings: list[str] = []
    span = float(t_vo[-1] - t_vo[0])
    # The clock fits run on camera time since frame 0 (tau's meaning, METHOD §8), so an
    # epoch-second camera clock neither breaks the rate model nor loses precision.
    t0 = float(t_vo[0])
    t_rel = t_vo - t0
    affine = None
    try:
        affine = sync_mod.estimate_offset_affine(t_rel, p_vo, g_t, gps_p, sync.offset_s + t0,
                                                 sc.max_drift_ppm, sc.drift_step_ppm)
        affine = replace(affine, offset_s=affine.offset_s - t0, t0_cam_s=t0,
                         offset_ci_s=tuple(x - t0 for x in affine.offset_ci_s))
    except SyncError as err:
        if sc.clock == "affine":
            raise
        warnings.append(f"sync: clock trend check skipped: {err}")
    pos, reason = None, "switched off (clock_positions false)"
    if affine is not None and sc.clock_positions:
        try:
            pos = sync_positions.refine_clock_positions(
                t_rel, p_vo, g_t, gps_p, affine.offset_s + t0, affine.rate,
                window_s=sc.clock_window_s, sigma_rel=sigma_rel,
                max_drift_ppm=sc.max_drift_ppm, model=sc.clock_window_model)
            pos = replace(pos, offset_s=pos.offset_s - t0,
                          offset_mid_s=pos.offset_mid_s - t0,
                          offset_ci_s=tuple(x - t0 for x in pos.offset_ci_s))
            reason = None
        except SyncError as err:
            reason = str(err)
    # the rate the trend check and the affine model use: the position stage where it is
    # well conditioned (the Δs rate alone misses 60 ppm under 0.5 m white GPS noise)
    rate_fit, rate_warnings = (None, []) if affine is None else sync_positions.choose_clock(
        affine, pos, reason)
    if sc.clock == "affine":
        clock = rate_fit
        warnings += rate_warnings if sc.clock_positions else []
        lo, hi = clock.rate_ci_ppm
        if hi - lo > sc.max_drift_ppm:
            warnings.append(
                f"sync: this drive hardly constrains the clock rate: its 95 % interval is "
                f"{lo:+.0f}..{hi:+.0f} ppm; a longer drive with speed changes is needed "
                "(or use --clock offset)"
            )
        if abs(clock.drift_ppm) >= sc.max_drift_ppm - sc.drift_step_ppm:
            warnings.append(
                f"sync: the clock rate {clock.drift_ppm:.1f} ppm is at the edge of the search "
                f"range +-{sc.max_drift_ppm:g} ppm; the true rate may lie outside it"
            )
    else:
        # the interval of the cost that placed the offset (J_s: with its fitted scale)
        ci, _ = sync_mod.offset_confidence(
            t_rel, p_vo, g_t, gps_p, sync.offset_s + t0,
            scale=sync.vo_scale if sync.cost_kind == "scale_free" else None)
        ci = (ci[0] - t0, ci[1] - t0)
        curve = (np.array([]), np.array([])) if affine is None else (
            affine.rate_curve_ppm, affine.rate_curve_cost_m2)
        clock = sync_mod.ClockFit(sync.offset_s, 0.0, sync.cost_m2, sync.n_intervals, ci,
                                  None, curve[0], curve[1], "offset", t0)
        if rate_fit is not None and rate_fit.rate_ci_ppm is not None:
            lo, hi = rate_fit.rate_ci_ppm
            drift_s = abs(rate_fit.rate) * span
            what = "position" if rate_fit.stage == "positions" else "Δs"
            if (lo > 0 or hi < 0) and drift_s >= 0.5 * frame_interval_s:
                warnings.append(
                    f"sync: the {what} residuals trend in time: the camera clock seems to run "
                    f"{rate_fit.drift_ppm:+.0f} ppm (95 % {lo:+.0f}..{hi:+.0f}), "
                    f"{drift_s * 1e3:.0f} ms over the drive; try --clock affine"
                )
    lo, hi = clock.offset_ci_s
    if hi - lo > frame_interval_s:
        warnings.append(
            f"sync: the offset is uncertain: its 95 % interval [{lo:.3f}, {hi:.3f}] s is wider "
            f"than one frame interval ({frame_interval_s * 1e3:.0f} ms)"
        )
    return clock, warnings


def _offset_choice_fields(sync: sync_mod.SyncResult) -> dict:
    """metrics.json's second opinion on the offset (README "Choosing the offset")."""
    ch, ru = sync.chosen, sync.runner_up

    def num(x):
        return None if x is None or not np.isfinite(x) else float(x)

    return {
        "offset_decided_by": sync.decided_by,
        # which cost placed the offset in its basin ("scale_free" J_s, "ds" J, "given") and
        # J_s's fitted VO scale there (README "Choosing the offset")
        "sync_cost_kind": sync.cost_kind,
        "sync_vo_scale": num(sync.vo_scale),
        "sync_cost_scale_free": num(sync.cost_scale_free_m2),
        "sync_cost_weighted": None if ch is None else num(ch.cost_weighted_m2),
        "offset_position_rms_m": None if ch is None else num(ch.position_rms_m),
        "offset_runner_up_s": None if ru is None else float(ru.offset_s),
        "offset_runner_up_cost_ratio": num(sync.runner_up_cost_ratio),
        "offset_runner_up_position_rms_m": None if ru is None else num(ru.position_rms_m),
    }


def _opt_float(x) -> float | None:
    return None if x is None else float(x)


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v
