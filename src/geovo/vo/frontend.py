"""Front ends: turn consecutive stereo pairs into quad matches for the motion estimator.

Both implementations keep only the previous frame's features (never the whole
sequence), so memory stays flat. `process(left, right, T_prev_cur_pred)`
returns the matches between the previous and this frame (none for the first
frame) plus the milliseconds spent detecting and matching. `rematch()` redoes
the last matching without the motion prediction (the frame loop calls it when
the predicted matches give no trustworthy motion); it returns None when the
last matching used no prediction, so there is nothing different to try.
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
class FrontEndOutput:
    matches: np.ndarray  # (N, 8) [u_lp, v_lp, u_rp, v_rp, u_lc, v_lc, u_rc, v_rc]
    detection_ms: float
    matching_ms: float


class FrontEnd(Protocol):
    def process(
        self, left: np.ndarray, right: np.ndarray, T_prev_cur_pred: np.ndarray | None = None
    ) -> FrontEndOutput: ...

    def rematch(self) -> FrontEndOutput | None: ...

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


class VisoFrontEnd:
    """The libviso2-style front end: blob/corner features, quad matching, refinement."""

    def __init__(self, camera: StereoCamera, cfg: VOConfig) -> None:
        self.camera = camera
        self.cfg = cfg
        self._prev: tuple[matching.BinnedFeatures, matching.BinnedFeatures] | None = None
        # the last matched (prev, cur) pair while its matching used a prediction
        self._predicted_pair = None

    def reset(self) -> None:
        self._prev = None
        self._predicted_pair = None

    def _detect(self, img: np.ndarray) -> matching.BinnedFeatures:
        c = self.camera
        row_bin_px = 2 if self.cfg.detector.half_resolution else 1
        return matching.bin_features(
            detect(img, self.cfg.detector), c.height_px, c.width_px, row_bin_px
        )

    def process(
        self, left: np.ndarray, right: np.ndarray, T_prev_cur_pred: np.ndarray | None = None
    ) -> FrontEndOutput:
        _check_pair(left, right, self.camera)
        t0 = timing.now()
        cur = (self._detect(left), self._detect(right))
        det_ms = timing.ms_since(t0)
        prev, self._prev = self._prev, cur
        self._predicted_pair = None
        if prev is None:
            return FrontEndOutput(_empty(), det_ms, 0.0)
        t1 = timing.now()
        matches, predicted = self._match(prev, cur, T_prev_cur_pred)
        if predicted:
            self._predicted_pair = (prev, cur)
        return FrontEndOutput(matches, det_ms, timing.ms_since(t1))

    def rematch(self) -> FrontEndOutput | None:
        """The last pair matched again with the wide (match_radius_px) search, no prediction."""
        if self._predicted_pair is None:
            return None
        prev, cur = self._predicted_pair
        self._predicted_pair = None
        t1 = timing.now()
        matches, _ = self._match(prev, cur, None)
        return FrontEndOutput(matches, 0.0, timing.ms_since(t1))

    def _match(self, prev, cur, T_prev_cur_pred) -> tuple[np.ndarray, bool]:
        """Refined quad matches and whether the prediction-centred search produced them."""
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

    def _finish(self, prev, cur, idx, cost) -> np.ndarray:
        """Outlier removal, bucketing and sub-pixel refinement of index cycles."""
        mc = self.cfg.matcher
        lp, rp = prev
        lc, rc = cur
        if idx.shape[0] == 0:
            return _empty()
        F = (lp.feats, rp.feats, lc.feats, rc.feats)
        pos = matching.positions(idx, *F)
        if not mc.outliers_after_bucketing:
            keep = matching.remove_outliers(pos, mc)
            pos, cost = pos[keep], cost[keep]
        pos = pos[matching.bucket(pos, cost, mc)]
        if mc.outliers_after_bucketing:
            pos = pos[matching.remove_outliers(pos, mc)]
        return matching.refine(pos, *F, mc)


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

    def reset(self) -> None:
        self._prev = None

    def rematch(self) -> FrontEndOutput | None:
        """LK tracking uses no motion prediction: nothing different to try."""
        return None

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

    def process(
        self, left: np.ndarray, right: np.ndarray, T_prev_cur_pred: np.ndarray | None = None
    ) -> FrontEndOutput:
        _check_pair(left, right, self.camera)
        k = self.cfg.klt
        t0 = timing.now()
        corners = cv2.goodFeaturesToTrack(
            left, k.max_corners, k.quality_level, k.min_distance_px, blockSize=7
        )
        det_ms = timing.ms_since(t0)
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
