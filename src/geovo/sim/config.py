"""Typed parameters of the artificial dataset (METHOD §7), with units in every name.

One model per concern (rig, motion, street, observation, study, GPS, timing,
rendering, drive). Unknown keys are rejected so a typo fails loudly; the
validators turn nonsensical values (negative baseline, zero frame rate, a
thousand baselines) into a pydantic ValidationError the CLI prints as one line.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

MAX_STUDY_BASELINES = 20  # more than this is a typo, not a study (each costs a full VO run)
MAX_STUDY_FLOORS = 10
MAX_STUDY_SEEDS = 100


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RigConfig(_Strict):
    """Ideal rectified stereo rig. Defaults: the Bumblebee2 LCD calibration (data README)."""

    f_px: float = Field(491.22, gt=0, description="Focal length of both rectified cameras [px].")
    cx_px: float = Field(328.8657, description="Principal point column [px].")
    cy_px: float = Field(249.43165, description="Principal point row [px].")
    width_px: int = Field(640, ge=16, le=8192, description="Image width [px].")
    height_px: int = Field(480, ge=16, le=8192, description="Image height [px].")
    baseline_m: float = Field(0.119744, gt=0, le=5.0, description="Stereo baseline [m].")
    mount_height_m: float = Field(
        1.5, gt=0, le=10, description="Height of the left camera above the road plane [m]."
    )


class MotionConfig(_Strict):
    """The car's path and speed profile.

    `straight`: a straight drive. `turns`: starts in a turn (so the first GPS
    intervals are not collinear, METHOD §4), then alternates straights and turns.
    Speed varies around `speed_kmh` as a sum of sines (stop-and-go traffic) that
    never repeats within the drive; the variation is what makes the GPS time
    offset observable from Δs (METHOD §3), and a periodic one would alias it.
    """

    kind: Literal["straight", "turns"] = "straight"
    length_m: float | None = Field(
        170.0, gt=0, le=20_000, description="Driven distance [m] (None: from duration_s)."
    )
    duration_s: float | None = Field(
        None, gt=0, le=3600, description="Drive duration [s]; used when length_m is None."
    )
    speed_kmh: float = Field(50.0, gt=0, le=200, description="Mean driving speed [km/h].")
    speed_variation: float = Field(
        0.0, ge=0, lt=1, description="Speed amplitude as a fraction of the mean speed."
    )
    speed_periods_s: tuple[float, ...] = Field(
        (9.0, 17.0, 31.0),
        min_length=1,
        description="Periods of the speed variation [s], summed with random phases; "
        "incommensurate so the speed profile does not repeat within a drive.",
    )
    frame_rate_hz: float = Field(25.0, gt=0, le=1000, description="Camera frame rate [Hz].")
    turn_radius_m: float = Field(25.0, gt=1, description="Radius of every turn [m].")
    turn_angles_deg: tuple[float, ...] = Field(
        (120.0, -90.0, 90.0, -120.0),
        description="Turns in driving order, positive = left; only for kind=turns.",
    )
    straight_m: float = Field(40.0, ge=0, description="Straight between two turns [m].")
    start_straight_m: float = Field(
        0.0, ge=0,
        description="kind=turns: a straight of this length before the first turn [m] (a "
        "straight start makes the paper's first-N alignment degenerate, METHOD §8).",
    )
    heading_deg: float = Field(
        60.0, description="Initial direction of travel, compass degrees (0 = north, 90 = east)."
    )
    jitter_pitch_deg: float = Field(0.0, ge=0, le=10, description="Pitch jitter sigma [deg].")
    jitter_roll_deg: float = Field(0.0, ge=0, le=10, description="Roll jitter sigma [deg].")
    jitter_period_s: float = Field(1.5, gt=0, description="Typical period of the jitter [s].")

    @field_validator("speed_periods_s")
    @classmethod
    def _periods_positive(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(not (math.isfinite(p) and p > 0) for p in v):
            raise ValueError(f"speed periods must be > 0 s, got {list(v)}")
        return v

    @field_validator("frame_rate_hz")
    @classmethod
    def _rate_finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError(f"frame rate must be finite, got {v}")
        return v

    @model_validator(mode="after")
    def _length_or_duration(self) -> MotionConfig:
        if self.length_m is None and self.duration_s is None:
            raise ValueError("give length_m or duration_s")
        return self


class StreetConfig(_Strict):
    """The point cloud of a street: road surface, facades both sides, distant points.

    Densities are per square metre of surface so the mix follows the geometry;
    what a camera actually sees of each part is decided by projection,
    occlusion and bucketing, not by these numbers alone.
    """

    road_half_width_m: float = Field(4.0, gt=0, description="Road surface half width [m].")
    road_density_per_m2: float = Field(0.4, ge=0, description="Road feature points per m².")
    facade_distance_m: tuple[float, float] = Field(
        (5.0, 9.0), description="Range of the lateral facade distance per block [m]."
    )
    facade_height_m: tuple[float, float] = Field(
        (6.0, 18.0), description="Range of the facade height per block [m]."
    )
    block_length_m: float = Field(25.0, gt=1, description="Length of one building block [m].")
    gap_probability: float = Field(
        0.15, ge=0, le=1, description="Chance a block is a gap (side street, open view)."
    )
    facade_density_per_m2: float = Field(0.5, ge=0, description="Facade feature points per m².")
    distant_count: int = Field(4000, ge=0, description="Points 100 m .. infinity around.")
    distant_min_m: float = Field(100.0, gt=0, description="Nearest distant point [m].")
    distant_max_m: float | None = Field(
        None, gt=0, description="Farthest distant point [m]; None = up to infinity."
    )
    distant_elevation_deg: tuple[float, float] = Field(
        (-1.0, 20.0), description="Elevation band of distant points seen from the road [deg]."
    )
    margin_m: float = Field(150.0, ge=0, description="Street built beyond both ends [m].")

    @model_validator(mode="after")
    def _ranges(self) -> StreetConfig:
        for name in ("facade_distance_m", "facade_height_m", "distant_elevation_deg"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name} must be (low, high) with low <= high, got {(lo, hi)}")
        if self.facade_distance_m[0] <= self.road_half_width_m:
            raise ValueError(
                f"facade_distance_m must start beyond road_half_width_m "
                f"({self.road_half_width_m}), got {self.facade_distance_m}"
            )
        if self.distant_max_m is not None and self.distant_max_m < self.distant_min_m:
            raise ValueError("distant_max_m must be >= distant_min_m")
        return self


class ObservationConfig(_Strict):
    """How a feature tracker sees the points: noise, quantisation, lifetimes, bucketing."""

    noise_px: float = Field(0.5, ge=0, le=20, description="Gaussian pixel noise sigma [px].")
    quantise_px: float | None = Field(
        None, gt=0, description="Round observed positions to this step [px] (None: off)."
    )
    min_distance_m: float = Field(1.0, gt=0, description="Points nearer than this are unseen.")
    mean_lifetime_keyframes: float = Field(
        10.0, ge=1, description="Mean track length before the tracker loses a point."
    )
    reacquire_probability: float = Field(
        0.3, ge=0, le=1, description="Chance per key-frame that a lost, visible point is found."
    )
    bucket_px: int = Field(50, ge=1, description="Bucketing cell size [px] (METHOD §6.4).")
    bucket_max_features: int = Field(2, ge=1, description="Matches kept per bucket.")


class StudyConfig(_Strict):
    """The baseline study of METHOD §7: every baseline x floor over several seeds."""

    baselines_m: tuple[float, ...] = Field((0.03, 0.06, 0.09, 0.12, 0.20, 0.30, 0.50))
    floors_px: tuple[float, ...] = Field((1.0, 0.01))
    seeds: int = Field(5, ge=1, le=MAX_STUDY_SEEDS, description="Seeds 0..N-1.")
    keyframe_step: int = Field(3, ge=1, le=100, description="Use every k-th frame (k = 3).")
    rig: RigConfig = RigConfig()
    motion: MotionConfig = MotionConfig()
    street: StreetConfig = StreetConfig()
    observation: ObservationConfig = ObservationConfig()

    @field_validator("baselines_m")
    @classmethod
    def _baselines(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not 1 <= len(v) <= MAX_STUDY_BASELINES:
            raise ValueError(f"expected 1..{MAX_STUDY_BASELINES} baselines, got {len(v)}")
        bad = [b for b in v if not (math.isfinite(b) and 0 < b <= 5)]
        if bad:
            raise ValueError(f"baselines must be in (0, 5] m, got {bad}")
        if len(set(v)) != len(v):
            raise ValueError(f"baselines must be distinct, got {list(v)}")
        return v

    @field_validator("floors_px")
    @classmethod
    def _floors(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not 1 <= len(v) <= MAX_STUDY_FLOORS:
            raise ValueError(f"expected 1..{MAX_STUDY_FLOORS} floors, got {len(v)}")
        bad = [f for f in v if not (math.isfinite(f) and f > 0)]
        if bad:
            raise ValueError(f"disparity floors must be > 0 px, got {bad}")
        return v


class GpsConfig(_Strict):
    """A consumer 1 Hz receiver: slowly wandering error, small fix-to-fix jitter, dropouts.

    Consumer GPS error is dominated by a slowly varying bias (atmosphere,
    multipath): the absolute error is 0.5-2 m while consecutive fixes move
    together; that is modelled as a Gauss-Markov process plus white jitter.
    """

    origin_lat_deg: float = Field(45.8, ge=-89, le=89, description="Local frame origin [deg].")
    origin_lon_deg: float = Field(15.97, ge=-180, le=180, description="Local frame origin [deg].")
    origin_height_m: float = Field(120.0, description="Ellipsoidal height of the road [m].")
    rate_hz: float = Field(1.0, gt=0, le=20, description="Fix rate [Hz].")
    error_sigma_m: tuple[float, float] = Field(
        (0.5, 2.0), description="Horizontal error sigma drawn per drive from this range [m]."
    )
    error_correlation_s: float = Field(
        1800.0,
        gt=0,
        description="Correlation time of the wandering error [s] (atmosphere and orbit errors "
        "change over tens of minutes; fix-to-fix noise is the jitter below).",
    )
    bias_sigma_m: float | None = Field(
        None, ge=0,
        description="Gauss-Markov bias sigma per axis [m]; overrides error_sigma_m when given "
        "(the horizontal RMS is then sqrt(2) x this).",
    )
    jitter_sigma_m: float = Field(0.02, ge=0, description="White fix-to-fix noise sigma [m].")
    vertical_factor: float = Field(1.5, ge=0, description="Vertical error / horizontal error.")
    dropped_fixes: int = Field(2, ge=0, description="Fixes removed at random (not the ends).")
    tail_s: float = Field(3.0, ge=0, description="GPS keeps logging this long after the drive.")
    offset_range_s: tuple[float, float] = Field(
        (2.0, 8.0), description="The hidden offset tau is drawn uniformly from this range [s]."
    )
    lever_arm_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Antenna position in the left-camera frame [m]."
    )
    clock_drift_ppm: float = Field(
        0.0, ge=-10_000, le=10_000,
        description="Camera-clock rate error rho [ppm]: frame i is taken at GPS time "
        "tau + (1 + rho) t_cam,i (METHOD §8).",
    )
    start_utc: str = Field("2026-06-01T10:00:00Z", description="UTC time of the first fix.")

    @model_validator(mode="after")
    def _ranges(self) -> GpsConfig:
        lo, hi = self.error_sigma_m
        if not 0 <= lo <= hi:
            raise ValueError(f"error_sigma_m must be (low, high), 0 <= low <= high, got {(lo, hi)}")
        lo, hi = self.offset_range_s
        if not 0 <= lo <= hi:
            raise ValueError(
                f"offset_range_s must be (low, high), 0 <= low <= high, got {(lo, hi)}"
            )
        return self


class TimingConfig(_Strict):
    """Camera timestamps: nominal rate with jitter and occasional late frames (bus congestion)."""

    jitter_s: float = Field(0.0005, ge=0, description="Gaussian timestamp jitter sigma [s].")
    late_probability: float = Field(0.02, ge=0, le=1, description="Chance a frame comes late.")
    late_delay_s: tuple[float, float] = Field(
        (0.005, 0.03), description="Extra delay of a late frame [s]."
    )


class RenderConfig(_Strict):
    """The image renderer of the synthetic street."""

    enabled: bool = Field(True, description="Render left/right PNGs.")
    texel_m: float = Field(0.04, gt=0.001, le=1, description="Texture resolution [m/texel].")
    contrast: float = Field(70.0, gt=0, le=127, description="Texture grey-level sigma.")
    image_noise: float = Field(1.0, ge=0, le=50, description="Sensor noise sigma [grey levels].")


class DriveConfig(_Strict):
    """`geovo simulate drive`: a complete synthetic recording with a known truth."""

    seed: int = Field(0, ge=0, description="One seed for everything random.")
    rig: RigConfig = RigConfig()
    motion: MotionConfig = MotionConfig(
        kind="turns", length_m=None, duration_s=40.0, speed_kmh=50.0, speed_variation=0.4,
        jitter_pitch_deg=0.1, jitter_roll_deg=0.1,
    )
    street: StreetConfig = StreetConfig()
    observation: ObservationConfig = ObservationConfig()
    keyframe_step: int = Field(3, ge=1, le=100, description="Key-frame step of the poses.")
    timing: TimingConfig = TimingConfig()
    gps: GpsConfig = GpsConfig()
    render: RenderConfig = RenderConfig()
