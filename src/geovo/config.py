"""Typed configuration for every tunable of the evaluation, with units and defaults.

`None` means "derive from the data". Unknown keys are rejected so typos fail
loudly. The resolved configuration is saved next to every output.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SyncConfig(_Strict):
    """Time offset search between camera clock and GPS clock (METHOD §3)."""

    offset_s: float | None = Field(
        None, description="Known offset tau [s]: GPS time of camera frame 0. Skips the search."
    )
    offset_range_s: tuple[float, float] | None = Field(
        None,
        description="Search range [s]. None: every offset keeping at least "
        "`min_overlap_fraction` of the VO time span inside the GPS span.",
    )
    coarse_step_s: float | None = Field(
        None,
        gt=0,
        description="Coarse scan step [s]. None: half the median frame interval. Rounded down "
        "so that it divides the median GPS interval (keeps the fast scan exact).",
    )
    min_overlap_fraction: float = Field(
        0.5, gt=0, le=1, description="Share of the VO time span that must overlap the GPS span."
    )
    min_intervals: int = Field(
        5, ge=2, description="Fewest GPS intervals inside the VO span for J(tau) to count."
    )
    ambiguity_ratio: float = Field(
        1.5,
        gt=1,
        description="Warn when a separate local minimum has cost below ratio x the best cost.",
    )
    clock: Literal["offset", "affine"] = Field(
        "offset",
        description="Clock model: offset t_gps = tau + t_cam, or affine t_gps = tau + (1 + rho) "
        "t_cam with the camera-clock rate error rho estimated too (METHOD §8).",
    )
    max_drift_ppm: float = Field(
        300.0, gt=0, le=10_000, description="Rate search range +-[ppm] of the affine clock."
    )
    drift_step_ppm: float = Field(
        20.0, gt=0, description="Grid step [ppm] of the rate profile before its refinement."
    )
    clock_positions: bool = Field(
        True, description="affine: refine the Δs estimate on positions (sync.positions); "
        "False keeps the Δs profile's estimate (the coarse stage) alone.",
    )
    clock_window_s: float = Field(
        120.0, gt=0, le=86_400,
        description="affine: window [s of GPS time] of the position refinement; each window "
        "gets its own rigid VO-to-GPS fit, all share (tau, rho). Longer windows see more speed "
        "variation, shorter ones less VO drift.",
    )
    clock_window_model: Literal["rigid", "yaw"] = Field(
        "rigid", description="affine: per-window transform of the position refinement."
    )


class AlignConfig(_Strict):
    """Spatial alignment of the VO frame to the local GPS frame (METHOD §4)."""

    method: Literal["auto", "first-n", "se3", "sim3", "yaw"] = Field(
        "auto",
        description="auto: first well-conditioned window, then a robust weighted fit over a "
        "longer stretch; first-n: the paper's first N increments; se3/sim3: Umeyama over "
        "all; yaw: levelled camera, heading only.",
    )
    n_intervals: int = Field(4, ge=1, description="Intervals used by first-n rotation estimate.")
    start_interval: int = Field(
        0, ge=0, description="First GPS interval of the first-n window (to skip a straight start)."
    )
    collinear_threshold_deg: float = Field(
        3.0,
        gt=0,
        description="First-n window counts as degenerate when all increments lie within this "
        "angle of one line.",
    )
    window_heading_change_deg: float = Field(
        20.0, gt=0, le=180,
        description="auto: the window must turn by at least this much (GPS heading range).",
    )
    window_distance_m: float = Field(
        30.0, gt=0, description="auto: the window must cover at least this GPS distance [m]."
    )
    window_max_intervals: int = Field(
        60, ge=3, description="auto: longest window [GPS intervals] tried from one start."
    )
    refine_distance_m: float | None = Field(
        300.0, gt=0,
        description="auto: the robust fit uses the fixes from the window start until this GPS "
        "distance [m] (at least the window; None: the whole overlap). Longer averages GPS "
        "noise down (~1/L) but lets more VO drift in (~L).",
    )
    vertical_factor: float = Field(
        1.5, gt=0, description="auto: GPS vertical error / horizontal error (weights heights)."
    )
    gps_sigma_m: float = Field(
        1.0, gt=0, description="auto: horizontal GPS error sigma per axis at median HDOP [m]."
    )
    gps_bias_tau_s: float = Field(
        30.0, gt=0, description="auto: correlation time of the GPS bias for the rotation CI [s]."
    )
    gps_white_sigma_m: float = Field(
        0.3, ge=0, description="auto: white GPS noise per axis for the rotation CI [m]."
    )
    gps_error_model: Literal["white", "gauss-markov"] = Field(
        "white",
        description="auto: how the robust fit weighs the fixes: white (each by its sigma) or "
        "gauss-markov (generalised least squares with the bias sigma and correlation above; "
        "measured ~5 % smaller rotation errors when the GPS follows that model, larger ones "
        "when it is white, see benchmarks/bench_alignment.py).",
    )
    bootstrap_samples: int = Field(
        1000, ge=20, le=100_000, description="auto: parametric bootstrap samples (rotation CI)."
    )
    max_rotation_ci_deg: float = Field(
        3.0, gt=0, description="auto: warn (poorly conditioned) when the 95 % CI exceeds this."
    )


class MetricsConfig(_Strict):
    """Scores of METHOD §5."""

    low_speed_threshold_m: float = Field(
        1.0, ge=0, description="Intervals whose GPS Δs is below this [m] are flagged low-speed."
    )
    segment_lengths_m: tuple[float, ...] = Field(
        (100, 200, 300, 400, 500, 600, 700, 800),
        description="KITTI devkit segment lengths [m].",
    )
    segment_step_frames: int = Field(10, ge=1, description="Start a segment every n frames.")
    rpe_delta_frames: int = Field(1, ge=1, description="RPE pose-pair distance in frames.")


class EvaluateConfig(_Strict):
    """Everything `geovo evaluate` needs besides the input files."""

    geo: Literal["enu", "spherical"] = Field(
        "enu", description="WGS84 -> local metres: ENU tangent plane or the reference sphere."
    )
    frame_step: int = Field(1, ge=1, description="Pose i belongs to frame i*frame_step.")
    poses_format: Literal["kitti", "tum"] | None = Field(
        None, description="Pose file format; None: detect by column count (12 KITTI, 8 TUM)."
    )
    lever_arm_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="GPS antenna position in the camera frame [m] (x right, y down, z forward); "
        "the VO track becomes p_vo + R_vo l before it is compared with the GPS.",
    )
    sync: SyncConfig = SyncConfig()
    align: AlignConfig = AlignConfig()
    metrics: MetricsConfig = MetricsConfig()

    @model_validator(mode="after")
    def _check(self) -> EvaluateConfig:
        r = self.sync.offset_range_s
        if r is not None and not r[0] < r[1]:
            raise ValueError(f"offset range must have A < B, got {r}")
        return self


class FuseConfig(_Strict):
    """`geovo fuse`: the VO + GPS factor graph of METHOD §9 (units in every name)."""

    vo_noise: Literal["config", "estimate"] = Field(
        "estimate",
        description="VO between-factor noise: the four values below (config), or the per-metre "
        "translation term estimated from the Δs residuals against the GPS after removing the "
        "GPS model's share (estimate; falls back to the values below with a warning when the "
        "GPS noise hides the VO's).",
    )
    vo_sigma_t_per_m: float = Field(
        0.01, ge=0, description="a_t: translation sigma per axis per metre of the step [m/m].")
    vo_sigma_t_m: float = Field(
        0.002, gt=0, description="c_t: translation sigma per axis of any step [m].")
    vo_sigma_r_per_deg: float = Field(
        0.02, ge=0, description="a_r: rotation sigma per axis per degree turned [deg/deg].")
    vo_sigma_r_deg: float = Field(
        0.01, gt=0, description="c_r: rotation sigma per axis of any step [deg].")
    gps_uere_m: float = Field(
        0.5, gt=0, description="White GPS sigma per horizontal axis at HDOP 1 [m]; used "
        "where a fix has no accuracy_m of its own (sigma = HDOP x UERE).")
    gps_sigma_m: float | None = Field(
        None, gt=0, description="Fixed white GPS sigma per horizontal axis [m] for every fix "
        "(overrides accuracy_m and HDOP).")
    gps_vertical_factor: float = Field(
        1.5, gt=0, description="GPS vertical sigma / horizontal sigma (white noise and bias).")
    bias_sigma_m: float = Field(
        1.0, ge=0, description="Gauss-Markov GPS bias sigma per horizontal axis [m] (METHOD §8 "
        "consumer value); 0: no bias states, the GPS error is white.")
    bias_tau_s: float = Field(
        30.0, gt=0, description="Correlation time of the GPS bias [s] (METHOD §8).")
    vo_step_from_gps: bool = Field(
        True, description="The VO noise grows with max(the VO's step, the distance the GPS "
        "says was driven in it; its speed over 4 s): a VO whose translation collapses for a "
        "while (a far scene) is not made precise there by its own short steps.")
    vo_huber_k: float | None = Field(
        None, gt=0, description="Huber threshold of the VO factors [whitened units]; None: "
        "quadratic. A VO with bursts of bad steps (a far scene) then gives way to the GPS; off by "
        "default: on simulated 10 min drives with a scale state it let the heading run away.")
    estimate_scale: bool = Field(
        True, description="A VO scale state per key-frame (the true step = scale x the VO's "
        "translation), a random walk along the distance driven, estimated with the poses: a "
        "VO whose scale is off (a small baseline, a far scene, a calibration's baseline) then "
        "does not bend the fusion. On by default: without it a VO 0.4 % short (geovo's VO "
        "on simulated 10 min drives with a KITTI rig) fused no better than the GPS, with "
        "95 % ellipses covering 71-84 % of the frames.")
    scale_prior_sigma: float = Field(
        0.3, gt=0, description="Prior sigma of the first key-frame's VO scale around 1.")
    scale_walk_per_sqrt_m: float = Field(
        1e-3, gt=0, description="Random walk of the VO scale: sigma of its change per sqrt "
        "metre driven (1e-3: 3 % per km, 1 % per 100 m); small values approach one global "
        "scale.")
    huber_k: float | None = Field(
        1.345, gt=0, description="Huber threshold of the GPS factors [whitened units]; None: "
        "plain least squares.")
    max_hdop: float = Field(10.0, gt=0, description="Fixes with a larger HDOP are left out.")
    max_accuracy_m: float = Field(
        50.0, gt=0, description="Fixes whose own accuracy is worse than this [m] are left out.")
    vo_gap_s: float = Field(
        1.0, gt=0, description="Consecutive poses further apart in time than this [s] (and "
        "5 median intervals) are a VO failure: bridged by the GPS with a warning.")
    gap_sigma_m_per_s: float = Field(
        30.0, gt=0, description="Translation sigma per second of a VO gap [m/s] (weak tie).")
    gap_sigma_deg: float = Field(30.0, gt=0, description="Rotation sigma across a VO gap [deg].")
    prior_rotation_deg: float = Field(
        10.0, gt=0, description="Weak prior on the first key-frame's rotation around the "
        "alignment [deg]: fixes the roll a straight drive leaves unobservable.")
    max_iterations: int = Field(30, ge=1, le=1000, description="Levenberg-Marquardt iterations.")
    relative_tolerance: float = Field(
        1e-7, gt=0, description="Stop when the cost falls by less than this fraction.")
