"""Front ends: turn consecutive stereo pairs into quad matches for the motion estimator.

Both implementations keep only the previous frame's features (never the whole
sequence), so memory stays flat. `process(left, right, T_prev_cur_pred)`
returns the matches between the previous and this frame (none for the first
frame) plus the milliseconds spent detecting and matching. `rematch()` redoes
the last matching without the motion prediction (the frame loop calls it when
the predicted matches give no trustworthy motion); it returns None when the
last matching used no prediction, so there is nothing different to try.
`detect(left, right)` is the part of `process` that depends on this frame's
images only (the features, or the corners, of the pair); it keeps no state, so
the frame loop may run it for later frames on other threads and hand the
result to `process(..., detected=)`, which then does only the matching.

The viso front end also keeps feature tracks: every left feature of the
latest frame carries a track id and an age (key-frames it has been matched
through). Tracks let bucketing prefer features that already survived many
checks (SOFT, Cvisic & Petrovic 2015) and give the windowed bundle adjustment
observations of one point in several key-frames. Because a feature is
re-detected in each frame (half-resolution detections sit up to ~1 px off the
physical point the previous patch was refined to), the observation of a track
in the current frame is corrected by that offset, so all observations of a
track refer to the point first seen (see `_Tracks`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from geovo.errors import DataError
from geovo.types import StereoCamera
from geovo.vo import matching, timing
from geovo.vo.config import VOConfig
from geovo.vo.features import detect


@dataclass(frozen=True)
class TrackState:
    """Track id, age and the track-consistent (u_l, v_l, u_r, v_r) of each left feature."""

    ids: np.ndarray  # int64 (n,), -1 = no track
    age: np.ndarray  # int64 (n,), 0 = no track
    obs: np.ndarray  # float64 (n, 4)


@dataclass(frozen=True)
class FrontEndOutput:
    matches: np.ndarray  # (N, 8) [u_lp, v_lp, u_rp, v_rp, u_lc, v_lc, u_rc, v_rc]
    detection_ms: float
    matching_ms: float
    track_ids: np.ndarray | None = None  # int64 (N,) track of each match (viso only)
    track_age: np.ndarray | None = None  # int64 (N,) key-frames the track spans before now
    obs_prev: np.ndarray | None = None  # (N, 4) track-consistent previous observation
    obs_cur: np.ndarray | None = None  # (N, 4) track-consistent current observation
    state: TrackState | None = None  # the current frame's track state if this is adopted


@dataclass(frozen=True)
class Detected:
    """One stereo pair's detections, made before (and apart from) its matching."""

    left: object  # viso: BinnedFeatures; klt: the left image's corners (or None)
    right: object  # viso: BinnedFeatures; klt: None (LK tracks into the right image)
    detection_ms: float


class FrontEnd(Protocol):
    def detect(self, left: np.ndarray, right: np.ndarray) -> Detected: ...

    def process(
        self, left: np.ndarray, right: np.ndarray, T_prev_cur_pred: np.ndarray | None = None,
        detected: Detected | None = None,
    ) -> FrontEndOutput: ...

    def rematch(self, wide: bool = False) -> FrontEndOutput | None: ...

    def adopt(self, out: FrontEndOutput) -> None: ...

    def reset(self) -> None: ...


def _check_pair(left: np.ndarray, right: np.ndarray, camera: StereoCamera) -> None:
    if left.ndim != 2 or right.ndim != 2:
        raise DataError(
            f"stereo pair: expected 2-D grayscale images, found {left.shape} and {right.shape}"
        )
    if left.shape != right.shape:
        raise DataError(
            f"stereo pair: left is {left.shape[1]}x{left.shape[0]} but right is "
            f"{right.shape[1]}x{right.shape[0]}; they must have the same size"
        )
    if (left.shape[1], left.shape[0]) != (camera.width_px, camera.height_px):
        raise DataError(
            f"stereo pair: image is {left.shape[1]}x{left.shape[0]}, camera expects "
            f"{camera.width_px}x{camera.height_px}"
        )


def _empty() -> np.ndarray:
    return np.zeros((0, 8), dtype=np.float64)


def _with_ms(out: FrontEndOutput, det_ms: float, mat_ms: float) -> FrontEndOutput:
    return FrontEndOutput(out.matches, det_ms, mat_ms, out.track_ids, out.track_age,
                          out.obs_prev, out.obs_cur, out.state)


class VisoFrontEnd:
    """The libviso2-style front end: blob/corner features, quad matching, refinement."""

    def __init__(self, camera: StereoCamera, cfg: VOConfig) -> None:
        self.camera = camera
        self.cfg = cfg
        self._prev: tuple[matching.BinnedFeatures, matching.BinnedFeatures] | None = None
        # the last matched (prev, cur) pair while its matching used a prediction
        self._predicted_pair = None
        self._tracks_prev: TrackState | None = None  # of self._prev's left features
        self._tracks_cur: TrackState | None = None  # of the frame just processed
        self._next_id = 0
        self._ref = None  # (previous key-frame pair, its tracks) while processing a frame
        # left images for the rotation-first rematch: of self._prev, of the reference
        self._img_prev: np.ndarray | None = None
        self._img_ref: np.ndarray | None = None
        self._pred_images = None  # (left(t-1), left(t), prediction) of _predicted_pair
        self._rng = np.random.default_rng(cfg.estimator.seed)  # rotation-first RANSAC

    def reset(self) -> None:
        self._prev = None
        self._predicted_pair = None
        self._tracks_prev = self._tracks_cur = None
        self._img_prev = self._img_ref = self._pred_images = None

    def adopt(self, out: FrontEndOutput) -> None:
        """Continue the tracks of `out` (e.g. the rematch the frame loop preferred)."""
        if out.state is not None:
            self._tracks_cur = out.state

    def keep_reference(self) -> None:
        """The frame just processed is not a key-frame: match the next one to the old one."""
        if self._ref is not None:
            self._prev, self._tracks_cur = self._ref
            self._img_prev = self._img_ref

    def _detect(self, img: np.ndarray) -> matching.BinnedFeatures:
        c = self.camera
        row_bin_px = 2 if self.cfg.detector.half_resolution else 1
        return matching.bin_features(
            detect(img, self.cfg.detector), c.height_px, c.width_px, row_bin_px
        )

    def detect(self, left: np.ndarray, right: np.ndarray) -> Detected:
        """Binned features of both images (no state: safe on another thread)."""
        _check_pair(left, right, self.camera)
        t0 = timing.now()
        lb, rb = self._detect(left), self._detect(right)
        # the pair's own stereo leg of the quad cycles, here (off the in-order matching)
        lb = matching.stereo_leg(lb, rb, self.cfg.matcher)
        return Detected(lb, rb, timing.ms_since(t0))

    def process(
        self, left: np.ndarray, right: np.ndarray, T_prev_cur_pred: np.ndarray | None = None,
        detected: Detected | None = None,
    ) -> FrontEndOutput:
        if detected is None:
            detected = self.detect(left, right)
        cur = (detected.left, detected.right)
        det_ms = detected.detection_ms
        self._ref = (self._prev, self._tracks_cur)  # for keep_reference()
        prev, self._prev = self._prev, cur
        self._img_ref = img_prev = self._img_prev
        self._img_prev = left
        self._tracks_prev = self._tracks_cur
        self._predicted_pair = None
        if prev is None:
            self._tracks_cur = None
            return FrontEndOutput(_empty(), det_ms, 0.0)
        t1 = timing.now()
        out, predicted = self._match(prev, cur, T_prev_cur_pred)
        if predicted:
            self._predicted_pair = (prev, cur)
            self._pred_images = (img_prev, left, T_prev_cur_pred)
        self._tracks_cur = out.state
        return _with_ms(out, det_ms, timing.ms_since(t1))

    def rematch(self, wide: bool = False) -> FrontEndOutput | None:
        """The last pair matched again without the constant-velocity prediction.

        matcher.rematch "wide" (or wide=True): the wide (match_radius_px) search.
        "rotation" / "5-point": the small window again, centred on the motion measured
        from the left images (see geovo.vo.rotation_first); the wide search when those
        images give no motion. After a rotation-first rematch the caller may still ask
        for the wide one (wide=True) if the result is no better; after a wide one there
        is nothing left to try (None). Tracks are continued only if the caller adopt()s.
        """
        if self._predicted_pair is None:
            return None
        prev, cur = self._predicted_pair
        images = self._pred_images
        mode = self.cfg.matcher.rematch
        first = not wide and mode != "wide" and images is not None and images[0] is not None
        t1 = timing.now()
        pred = None
        if first:
            from geovo.vo import rotation_first

            model = "essential" if mode == "5-point" else "rotation"
            pred = rotation_first.predict(images[0], images[1], self.camera, images[2],
                                          self._rng, model)
        if pred is None:  # the wide search: nothing further to try after it
            self._predicted_pair = self._pred_images = None
        else:
            self._pred_images = None  # the next call is the wide search
        out, _ = self._match(prev, cur, pred)
        return _with_ms(out, 0.0, timing.ms_since(t1))

    def _match(self, prev, cur, T_prev_cur_pred) -> tuple[FrontEndOutput, bool]:
        """Refined quad matches with tracks, and whether the predicted search produced them."""
        mc = self.cfg.matcher
        c = self.camera
        lp, rp = prev
        lc, rc = cur
        T_cur_prev = None
        if mc.use_prediction and T_prev_cur_pred is not None:
            T_cur_prev = np.linalg.inv(T_prev_cur_pred)
        args = (c.f_px, c.cx_px, c.cy_px, c.baseline_m)
        idx, cost = matching.quad_match(lp, rp, lc, rc, mc, T_cur_prev, *args)
        predicted = T_cur_prev is not None
        if predicted and idx.shape[0] < mc.min_predicted_matches:
            idx, cost = matching.quad_match(lp, rp, lc, rc, mc, None, *args)
            predicted = False
        return self._finish(prev, cur, idx, cost), predicted

    def _finish(self, prev, cur, idx, cost) -> FrontEndOutput:
        """Outlier removal, bucketing (old tracks first), sub-pixel refinement, track update."""
        mc = self.cfg.matcher
        lp, rp = prev
        lc, rc = cur
        if idx.shape[0] == 0:
            return self._tracked(_empty(), np.zeros((0, 4), np.int64), len(lc.feats))
        F = (lp.feats, rp.feats, lc.feats, rc.feats)
        pos = matching.positions(idx, *F)
        if not mc.outliers_after_bucketing:
            keep = matching.remove_outliers(pos, mc)
            pos, cost, idx = pos[keep], cost[keep], idx[keep]
        age = None
        if mc.prefer_old_tracks and self._tracks_prev is not None:
            age = np.minimum(self._tracks_prev.age[idx[:, 0]], mc.track_age_cap)
        sel = matching.bucket(pos, cost, mc, age)
        pos, idx = pos[sel], idx[sel]
        if mc.outliers_after_bucketing:
            keep = matching.remove_outliers(pos, mc)
            pos, idx = pos[keep], idx[keep]
        return self._tracked(matching.refine(pos, *F, mc), idx, len(lc.feats))

    def _tracked(self, pos: np.ndarray, idx: np.ndarray, n_cur: int) -> FrontEndOutput:
        """Matches plus their tracks: continue the previous feature's track or start one.

        The previous frame's observation of a continued track is the corrected one
        stored with the track; the current one is shifted by the same offset
        (stored minus re-detected integer position: left for the left image, stored
        minus refined right(t-1) for the right), which assumes the patch moves
        rigidly over that sub-pixel-to-1-px offset.
        """
        n = pos.shape[0]
        old = self._tracks_prev
        i_lp = idx[:, 0]
        ids = np.full(n, -1, np.int64)
        age = np.zeros(n, np.int64)
        obs_prev = pos[:, 0:4].copy()
        if old is not None and n:
            ids = old.ids[i_lp].copy()
            age = old.age[i_lp].copy()
            cont = ids >= 0
            obs_prev[cont] = old.obs[i_lp[cont]]
        new = ids < 0
        ids[new] = np.arange(self._next_id, self._next_id + int(new.sum()))
        self._next_id += int(new.sum())
        shift = obs_prev - pos[:, 0:4]
        obs_cur = pos[:, 4:8] + shift
        state = TrackState(np.full(n_cur, -1, np.int64), np.zeros(n_cur, np.int64),
                           np.zeros((n_cur, 4)))
        i_lc = idx[:, 3]
        state.ids[i_lc] = ids
        state.age[i_lc] = age + 1
        state.obs[i_lc] = obs_cur
        return FrontEndOutput(pos, 0.0, 0.0, ids, age, obs_prev, obs_cur, state)


class KltFrontEnd:
    """OpenCV front end: Shi-Tomasi corners, pyramidal Lucas-Kanade for stereo and time.

    Corners of left(t-1) are tracked to right(t-1) and left(t), and left(t) to
    right(t); the temporal track must pass a forward-backward check, stereo
    tracks must stay on their row and have non-negative disparity.
    """

    def __init__(self, camera: StereoCamera, cfg: VOConfig) -> None:
        self.camera = camera
        self.cfg = cfg
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._ref = None

    def reset(self) -> None:
        self._prev = self._ref = None

    def rematch(self, wide: bool = False) -> FrontEndOutput | None:
        """LK tracking uses no motion prediction: nothing different to try."""
        return None

    def adopt(self, out: FrontEndOutput) -> None:
        """No tracks are kept over more than two frames here."""

    def keep_reference(self) -> None:
        """The frame just processed is not a key-frame: track the next one from the old one."""
        if self._ref is not None:
            self._prev = self._ref

    def _track(self, a, b, pts, check_back: bool):
        k = self.cfg.klt
        lk = dict(winSize=(k.window_px, k.window_px), maxLevel=k.pyramid_levels,
                  criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **lk)
        ok = st1.ravel() == 1
        if check_back:
            p0, st0, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, None, **lk)
            fb = np.linalg.norm(p0.reshape(-1, 2) - pts.reshape(-1, 2), axis=1)
            ok &= (st0.ravel() == 1) & (fb <= k.forward_backward_px)
        h, w = a.shape
        q = p1.reshape(-1, 2)
        ok &= (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
        return q, ok

    def detect(self, left: np.ndarray, right: np.ndarray) -> Detected:
        """Shi-Tomasi corners of the left image (no state: safe on another thread)."""
        _check_pair(left, right, self.camera)
        k = self.cfg.klt
        t0 = timing.now()
        corners = cv2.goodFeaturesToTrack(
            left, k.max_corners, k.quality_level, k.min_distance_px, blockSize=7
        )
        return Detected(corners, None, timing.ms_since(t0))

    def process(
        self, left: np.ndarray, right: np.ndarray, T_prev_cur_pred: np.ndarray | None = None,
        detected: Detected | None = None,
    ) -> FrontEndOutput:
        if detected is None:
            detected = self.detect(left, right)
        corners, det_ms = detected.left, detected.detection_ms
        self._ref = self._prev
        prev, self._prev = self._prev, (left, right, corners)
        if prev is None or prev[2] is None:
            return FrontEndOutput(_empty(), det_ms, 0.0)
        t1 = timing.now()
        lp_img, rp_img, pts = prev
        tol = self.cfg.matcher.stereo_row_tolerance_px
        lp = pts.reshape(-1, 2)
        # LK is the cost here: only the temporal track gets a backward check; the stereo
        # tracks are checked by the row constraint and the sign of the disparity.
        rp, ok_s = self._track(lp_img, rp_img, pts, False)
        lc, ok_t = self._track(lp_img, left, pts, True)
        rc, ok_c = self._track(left, right, lc.reshape(-1, 1, 2).astype(np.float32), False)
        ok = ok_s & ok_t & ok_c
        ok &= (np.abs(rp[:, 1] - lp[:, 1]) <= tol) & (lp[:, 0] - rp[:, 0] >= 0)
        ok &= (np.abs(rc[:, 1] - lc[:, 1]) <= tol) & (lc[:, 0] - rc[:, 0] >= 0)
        pos = np.column_stack([lp, rp, lc, rc]).astype(np.float64)[ok]
        mc = self.cfg.matcher
        if not mc.outliers_after_bucketing:
            pos = pos[matching.remove_outliers(pos, mc)]
        pos = pos[matching.bucket(pos, np.zeros(pos.shape[0]), mc)]
        if mc.outliers_after_bucketing:
            pos = pos[matching.remove_outliers(pos, mc)]
        return FrontEndOutput(pos, det_ms, timing.ms_since(t1))


def make_frontend(camera: StereoCamera, cfg: VOConfig) -> FrontEnd:
    """The front end named by cfg.frontend: "viso" (default) or "klt"."""
    if cfg.frontend == "viso":
        return VisoFrontEnd(camera, cfg)
    if cfg.frontend == "klt":
        return KltFrontEnd(camera, cfg)
    raise DataError(f"frontend: expected 'viso' or 'klt', found {cfg.frontend!r}")
