"""Typed configuration of geovo's stereo VO: every constant of METHOD §6 is a field.

Defaults follow libviso2's published defaults where METHOD gives a number
(NMS n = 3 / threshold 50, bins and buckets of 50 px, 2 matches per bucket,
stereo rows +-2 px, RANSAC 200 x 3 points, inlier threshold 2 px, floor 0.01 px).
Unknown keys are rejected so a typo in a config file fails loudly.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DetectorConfig(_Strict):
    """Blob/corner filter responses, non-maximum suppression, Sobel descriptors (§6.1-2)."""

    nms_n: int = Field(3, ge=1, le=15, description="NMS window half-size n [px].")
    nms_threshold: int = Field(
        50, ge=0, description="Minimum |filter response| of a maximum/minimum (5x5 filters)."
    )
    half_resolution: bool = Field(
        True, description="Detect on the 2x2-averaged image, describe/refine at full size."
    )
    margin_px: int = Field(
        8, ge=7, description="Border without features; keeps the descriptor pattern inside."
    )
    sobel_scale: float = Field(
        0.0625, gt=0, description="Sobel 5x5 response scale before saturating to uint8 (+128)."
    )


class MatcherConfig(_Strict):
    """Circular matching, sub-pixel refinement, outlier removal, bucketing (§6.3-4)."""

    match_radius_px: int = Field(
        200, ge=1, description="Temporal search radius without a motion prediction [px]."
    )
    predicted_radius_px: int = Field(
        10,
        ge=1,
        description="Temporal search radius around the position predicted from the previous "
        "motion and the stereo depth [px] (replaces libviso2's sparse first pass).",
    )
    use_prediction: bool = Field(
        True, description="Centre the temporal search on the constant-velocity prediction."
    )
    min_predicted_matches: int = Field(
        30, ge=0, description="Fewer matches with prediction -> redo with match_radius_px."
    )
    retry_min_inlier_ratio: float = Field(
        0.5,
        ge=0,
        le=1,
        description="A motion from predicted matches that failed or has fewer inliers than "
        "this fraction of its matches is redone from the wide search (match_radius_px) and "
        "the estimate with more inliers is kept. A wrong prediction (e.g. a turn starting "
        "between key-frames) leaves only wrong features in the small window, which still "
        "close many cycles: ~5 percent inliers against >= 65 percent on good frames. "
        "0 = only on failure.",
    )
    rematch: Literal["wide", "rotation", "5-point"] = Field(
        "wide",
        description="How a frame whose predicted matches gave no trustworthy motion is "
        "matched again. wide: the match_radius_px search without prediction. rotation: "
        "rotation-first, the small window centred on the rotation measured from the left "
        "images (LK tracks, homography at infinity) plus the constant-velocity translation. "
        "5-point: the same with the rotation and translation direction of the essential "
        "matrix (Nister's 5-point RANSAC), which near points do not bias. Both fall back "
        "to wide when the images give no motion.",
    )
    stereo_row_tolerance_px: int = Field(
        2, ge=0, description="Stereo matches lie on the same row +- this [px]."
    )
    max_disparity_px: int = Field(200, ge=1, description="Largest disparity searched [px].")
    max_cost: int = Field(
        10_000, ge=0, description="Largest descriptor SAD accepted for a match (32 bytes)."
    )
    subpixel: bool = Field(True, description="Sub-pixel refinement (see subpixel_method).")
    subpixel_method: Literal["parabola", "lk", "lk-slow"] = Field(
        "lk-slow",
        description="parabola: a parabola through the patch SSD at -1/0/+1 px per axis "
        "(libviso2's way); it pulls estimates towards whole pixels (pixel locking: a 0.1 px "
        "shift reads ~0.087 px on a KITTI image), so slow motion comes out short. lk: the "
        "parabola result refined by inverse-compositional Lucas-Kanade on the same du/dv "
        "patch with Lanczos-4 resampling: no pull either way (< 0.005 px) and 3-5x less "
        "scatter on synthetic shifts, but no better on KITTI 06's large motions (RPE "
        "0.63 vs 0.57 %) and +3 ms. lk-slow: lk in the frames whose median left temporal "
        "flow is under lk_max_flow_px (slow driving, creeping to a stop), where the locking "
        "is a large part of the motion; the parabola elsewhere.",
    )
    lk_max_flow_px: float = Field(
        4.0, gt=0, description="lk-slow: median temporal flow [px] below which a frame "
        "gets lk: there the parabola's ~0.02 px pull exceeds 0.5 percent of the motion, "
        "more than the ~0.4 percent RPE of a frame in motion.",
    )
    lk_iterations: int = Field(
        5, ge=1, le=20, description="Gauss-Newton steps of the lk refinement (stops earlier "
        "once a step is below 0.01 px).",
    )
    refine_max_steps_px: int = Field(
        1, ge=1, le=8, description="Integer 1-px hill-climb moves before the parabola fit "
        "(half-resolution features can sit 1-2 px off the best full-resolution position)."
    )
    refine_radius_px: int = Field(
        3, ge=1, le=6, description="Half-size of the dense patch compared in refinement [px]."
    )
    outlier_flow_tolerance_px: float = Field(
        5.0, ge=0, description="Delaunay neighbours must agree in flow within this [px]."
    )
    outlier_disp_tolerance_px: float = Field(
        5.0, ge=0, description="Delaunay neighbours must agree in disparity within this [px]."
    )
    outlier_min_support: int = Field(
        1, ge=0, description="Consistent Delaunay neighbours a match needs to be kept "
        "(bucketed matches are ~35 px apart, so one agreeing neighbour is the useful test)."
    )
    outliers_after_bucketing: bool = Field(
        True,
        description="Run the Delaunay check on the bucketed matches (~5x fewer points, a few "
        "ms faster, same accuracy on KITTI 06); False = libviso2's order (before bucketing).",
    )
    bucket_width_px: int = Field(50, ge=1, description="Bucketing cell width [px].")
    bucket_height_px: int = Field(50, ge=1, description="Bucketing cell height [px].")
    bucket_max_features: int = Field(2, ge=1, description="Matches kept per bucketing cell.")
    prefer_old_tracks: bool = Field(
        False,
        description="Bucketing ranks a cell's matches by track age first (capped at "
        "track_age_cap), then by SAD cost, as SOFT does: old tracks have survived many "
        "cycle and outlier checks, and long tracks are what the windowed BA feeds on.",
    )
    track_age_cap: int = Field(
        10, ge=1, description="Ages above this count as this in the bucketing preference "
        "(key-frames); without a cap one ancient track would win over better new ones."
    )


class KltConfig(_Strict):
    """The OpenCV front end: Shi-Tomasi corners tracked with pyramidal Lucas-Kanade."""

    max_corners: int = Field(2000, ge=10, description="Corners detected per left image.")
    quality_level: float = Field(0.005, gt=0, lt=1, description="Shi-Tomasi quality level.")
    min_distance_px: float = Field(8.0, ge=1, description="Minimum distance between corners.")
    window_px: int = Field(15, ge=5, description="LK window size [px].")
    pyramid_levels: int = Field(3, ge=0, description="LK pyramid levels above the image.")
    forward_backward_px: float = Field(
        1.0, gt=0, description="Largest forward-backward tracking error kept [px]."
    )


class EstimatorConfig(_Strict):
    """Motion from matches: RANSAC over Gauss-Newton on stereo reprojection error (§6.5-6)."""

    kind: Literal["gn", "pnp"] = Field("gn", description="gn: libviso2-style; pnp: OpenCV.")
    disparity_floor_px: float = Field(
        0.01, gt=0, description="Triangulation uses max(d, floor) [px] (libviso2 original: 1.0)."
    )
    floor_policy: Literal["clamp", "drop", "signed"] = Field(
        "signed", description="clamp: d = max(d, floor) (the paper's); drop: discard matches "
        "with d < floor; signed: the inverse depth keeps the sign of the measured d, so a "
        "far point's matching noise averages out instead of being clamped to one side (the "
        "floor then has no effect). Clamping made a rendered 700 m drive pitch by +0.007 "
        "deg per metre (12 m of height error); signed: ATE x0.62, final drift 1.7 -> 0.3 %."
    )
    refine_disparity: bool = Field(
        True, description="signed policy: once the final refinement's inlier set has "
        "settled, one two-frame bundle adjustment on it estimates each inlier's "
        "previous-frame pixel and disparity with the motion (its 4 previous-frame residuals "
        "join the 4 current ones), and the windowed BA updates its points with their "
        "inverse depth w free. Held exact (or with w fixed), the noisy disparities attenuate "
        "the translation (regression dilution): rendered drives 0.25 percent short, with it "
        "0.045 percent (4 drives). KITTI 06 0-50: RPE 0.487 -> 0.485 percent, ATE 0.024 -> "
        "0.023 m, +1.2 ms CPU per frame. clamp and drop keep the paper's fixed triangulated "
        "points (and w fixed in the BA)."
    )
    ransac_iterations: int = Field(200, ge=1, description="RANSAC iterations (the most).")
    ransac_confidence: float | None = Field(
        0.999, gt=0, lt=1, description="Stop RANSAC once an all-inlier sample has been drawn "
        "with this probability, judged by the best inlier fraction so far (adaptive "
        "termination); None: always ransac_iterations (libviso2's fixed count). KITTI 06 "
        "0-50: estimation 4.1 -> 1.4 ms CPU per frame, RPE 0.493 -> 0.487 %, ATE 0.025 -> "
        "0.024 m.")
    ransac_min_iterations: int = Field(
        20, ge=1, description="With ransac_confidence: samples tried at least.")
    sample_size: int = Field(3, ge=3, description="Matches per minimal sample.")
    inlier_threshold_px: float = Field(
        2.0, gt=0, description="Inlier if the 4 stereo residuals have norm below this [px]."
    )
    min_matches: int = Field(6, ge=3, description="Fewer (usable) matches = failed frame.")
    center_weighting: bool = Field(
        True, description="Final refinement weights favour points near the centre column."
    )
    gn_max_iterations: int = Field(20, ge=1, description="Gauss-Newton iterations per solve.")
    gn_step_tolerance: float = Field(
        1e-8, gt=0, description="Stop Gauss-Newton when the update norm falls below this."
    )
    seed: int = Field(0, description="RANSAC seed used when the caller passes no generator.")


class BAConfig(_Strict):
    """Windowed bundle adjustment over the last key-frames (geovo.vo.window_ba)."""

    enabled: bool = Field(
        True, description="Refine the last `window` key-frames together (False: frame-to-frame "
        "only, geovo's VO before issue 13). Viso front end only: klt keeps no tracks."
    )
    window: int = Field(
        5, ge=3, le=20, description="Key-frames in the window (issue 13: 5-10); the oldest "
        "is held fixed (gauge)."
    )
    huber_px: float = Field(
        1.0, gt=0, description="Huber threshold of the robust loss on the 4-residual norm [px]."
    )
    max_iterations: int = Field(
        3, ge=1, le=100, description="Levenberg-Marquardt iterations (the window starts from "
        "the previous solve, so a few suffice: 6 gave no better accuracy on KITTI 06; 3 "
        "instead of 4: KITTI 06 RPE 0.485 % and ATE 0.023 m the same, rendered drives' path "
        "-0.050 instead of -0.045 %, BA -1.3 ms per frame; 2 took the path to -0.064 %)."
    )
    solver: Literal["numba", "scipy"] = Field(
        "numba", description="numba: Schur-complement Gauss-Newton; scipy: least_squares "
        "with jac_sparsity (slower, kept as the reference)."
    )
    max_points: int = Field(
        600, ge=10, description="Tracks kept per solve, round-robin over the key-frame "
        "they start in, longest first (bounds the time; 1000 was no better on the drive "
        "and 1.2x the BA time)."
    )
    output: Literal["latest", "chained"] = Field(
        "chained", description="The causal pose written for a key-frame. latest: its pose "
        "as refined by the window just solved (absolute: corrections of the older poses "
        "carry over as a jump). chained: the previous output times the refined motion "
        "from the previous key-frame, so the track stays smooth frame to frame and only "
        "the motion estimates gain from the window."
    )
    write_smoothed: bool = Field(
        False, description="Also write poses_smoothed_*.txt: each key-frame's pose when it "
        "left the window (not causal: uses up to window-1 later key-frames)."
    )


class KeyframeConfig(_Strict):
    """Which frames become key-frames, i.e. the reference the next frames are matched to."""

    policy: Literal["step", "parallax"] = Field(
        "step", description="step: every frame_step-th frame (the paper); parallax: every "
        "frame is processed, the reference moves on once the median optical flow of the "
        "inliers (rotation included) exceeds parallax_px or the motion exceeds min_motion_m."
    )
    parallax_px: float = Field(
        8.0, gt=0, description="Median inlier flow that makes a frame a key-frame [px]."
    )
    min_motion_m: float = Field(
        1.0, gt=0, description="Translation since the key-frame that makes a key-frame [m]."
    )
    max_skipped: int = Field(
        10, ge=0, description="At most this many frames in a row are matched to one key-frame."
    )


class VOConfig(_Strict):
    """Everything `geovo run` needs besides the dataset."""

    frontend: Literal["viso", "klt"] = Field("viso", description="Feature front end.")
    frame_step: int = Field(1, ge=1, description="Use frames 0, K, 2K, ... (key-frame step K).")
    failure_motion: Literal["constant-velocity", "identity"] = Field(
        "constant-velocity", description="Motion assumed for a frame whose estimate failed."
    )
    max_frames: int | None = Field(
        None, ge=1, description="Process at most this many key-frames (None: all)."
    )
    detector: DetectorConfig = DetectorConfig()
    matcher: MatcherConfig = MatcherConfig()
    klt: KltConfig = KltConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    ba: BAConfig = BAConfig()
    keyframes: KeyframeConfig = KeyframeConfig()
