"""Stereo motion estimation from quad matches, behind one small interface.

The simulator and the frame loop both call `make_estimator(cfg).estimate(matches,
camera, rng)` with an (N, 8) array of rectified pixel positions
[u_lp, v_lp, u_rp, v_rp, u_lc, v_lc, u_rc, v_rc] (l/r = left/right image,
p/c = previous/current frame). Nothing here touches images.

Two implementations: "gn" (libviso2-style RANSAC over Gauss-Newton on the
4 stereo reprojection residuals, METHOD §6.5) and "pnp" (OpenCV
solvePnPRansac on the current left image, refined with the same stereo
Gauss-Newton). Both triangulate the previous frame with the zero-disparity
floor of METHOD §6.6 (clamp or drop), or, by default, keep the sign of each
disparity in a homogeneous point (X, w) (floor_policy "signed", see
triangulate_h for why).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, get_args

import cv2
import numpy as np

from geovo.errors import ConfigError, DataError
from geovo.types import StereoCamera
from geovo.vo import gn_kernels
from geovo.vo.config import EstimatorConfig

# the policies EstimatorConfig accepts (one list: its Literal)
FLOOR_POLICIES = get_args(EstimatorConfig.model_fields["floor_policy"].annotation)


@dataclass(frozen=True)
class MotionEstimate:
    """Result of one motion estimate.

    T_prev_cur is the pose of the current camera in previous-camera coordinates,
    so pose_k = pose_{k-1} @ T_prev_cur and X_prev = T_prev_cur @ X_cur.
    """

    T_prev_cur: np.ndarray  # (4, 4)
    success: bool
    n_matches: int
    n_inliers: int
    inliers: np.ndarray  # bool (N,)
    reason: str  # "" or why it failed


class MotionEstimator(Protocol):
    def estimate(
        self, matches: np.ndarray, camera: StereoCamera, rng: np.random.Generator | None = None
    ) -> MotionEstimate: ...


def triangulate(
    u_left_px: np.ndarray,
    v_left_px: np.ndarray,
    u_right_px: np.ndarray,
    camera: StereoCamera,
    disparity_floor_px: float,
    floor_policy: str = "clamp",
) -> tuple[np.ndarray, np.ndarray]:
    """3-D points in left-camera coordinates and a mask of the points kept.

    d = u_left - u_right; clamp: d <- max(d, floor) (so Z = f b / max(d, floor));
    drop: points with d < floor are not kept (their rows are NaN); signed (Cartesian
    here, see triangulate_h): as clamp.
    """
    if floor_policy not in FLOOR_POLICIES:
        raise ConfigError(f"floor_policy: expected one of {', '.join(FLOOR_POLICIES)}, found "
                          f"{floor_policy!r}")
    d = np.asarray(u_left_px, dtype=np.float64) - np.asarray(u_right_px, dtype=np.float64)
    if floor_policy == "drop":
        keep = d >= disparity_floor_px
        d_used = np.where(keep, d, np.nan)
    else:
        keep = np.isfinite(d)
        d_used = np.maximum(d, disparity_floor_px)
    return _back_project(u_left_px, v_left_px, d_used, camera), keep


def _back_project(u_left_px, v_left_px, d_px: np.ndarray, camera: StereoCamera) -> np.ndarray:
    """X = (u - cx, v - cy, f) b / d: the left-camera point of pixel (u, v) at disparity d."""
    scale = camera.baseline_m / d_px
    X = np.empty((d_px.shape[0], 3))
    X[:, 0] = (np.asarray(u_left_px) - camera.cx_px) * scale
    X[:, 1] = (np.asarray(v_left_px) - camera.cy_px) * scale
    X[:, 2] = camera.f_px * scale
    return X


def triangulate_h(
    u_left_px: np.ndarray,
    v_left_px: np.ndarray,
    u_right_px: np.ndarray,
    camera: StereoCamera,
    disparity_floor_px: float,
    floor_policy: str = "clamp",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Homogeneous points (X, w, keep): the camera sees X + w t after a motion t.

    clamp and drop: w = 1 and X as `triangulate`. signed: X at depth
    f b / max(|d|, floor) and w = d / max(|d|, floor), i.e. the inverse depth keeps the
    sign of the measured disparity. Why: a point at infinity has d = 0 plus matching
    noise (~0.2-0.3 px on a rendered sky). Clamping d to the floor turns the negative
    half into points at infinity and keeps the positive half, so such points act as if
    at a finite depth on average (E max(d, 0) = 0.4 sigma): under forward motion they
    should move outwards and do not, which the estimate explains by pitching. On a
    rendered 700 m drive that was a steady pitch drift of +0.007 deg per metre and most
    of the final 12 m height error. With the sign kept, the projection is linear in d
    for these points and their noise averages out.
    """
    if floor_policy != "signed":
        X, keep = triangulate(u_left_px, v_left_px, u_right_px, camera, disparity_floor_px,
                              floor_policy)
        return X, np.ones(X.shape[0]), keep
    d = np.asarray(u_left_px, dtype=np.float64) - np.asarray(u_right_px, dtype=np.float64)
    a = np.maximum(np.abs(d), disparity_floor_px)
    return _back_project(u_left_px, v_left_px, a, camera), d / a, np.isfinite(d)


def _as_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _invert(T_cur_prev: np.ndarray) -> np.ndarray:
    R = T_cur_prev[:3, :3]
    t = T_cur_prev[:3, 3]
    return _as_T(R.T, -R.T @ t)


def _failure(n: int, n_matches: int, reason: str) -> MotionEstimate:
    return MotionEstimate(np.eye(4), False, n_matches, 0, np.zeros(n, dtype=bool), reason)


def _check_matches(matches: np.ndarray) -> np.ndarray:
    m = np.asarray(matches, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != 8:
        raise DataError(f"matches: expected an (N, 8) array, found shape {m.shape}")
    return m


class _StereoBase:
    """Shared preparation (floor, triangulation) and final stereo refinement."""

    def __init__(self, cfg: EstimatorConfig) -> None:
        self.cfg = cfg

    def _prepare(self, matches: np.ndarray, camera: StereoCamera):
        m = _check_matches(matches)
        finite = np.all(np.isfinite(m), axis=1)
        X, w, keep = triangulate_h(
            m[:, 0], m[:, 1], m[:, 2], camera, self.cfg.disparity_floor_px, self.cfg.floor_policy
        )
        keep &= finite
        return m, X, w, np.flatnonzero(keep)

    def _weights(self, obs: np.ndarray, camera: StereoCamera) -> np.ndarray:
        if not self.cfg.center_weighting:
            return np.ones(obs.shape[0])
        # libviso2's reweighting: points near the centre column are better conditioned.
        return 1.0 / (np.abs(obs[:, 0] - camera.cx_px) / abs(camera.cx_px) + 0.05)

    def _refine(self, X, hw, obs, R, t, camera: StereoCamera, idx0=None, prev=None):
        """Weighted GN on the inliers of (R, t) until the inlier set settles (<= 4 rounds).

        idx0, if given, is the first round's point set (e.g. OpenCV's PnP inliers).
        prev, if given, (N, 4) previous-frame observations: once the rounds have settled
        the inlier set, one two-frame bundle adjustment on it (gn_kernels.
        gauss_newton_points: each point's disparity is estimated with the motion, no
        attenuation of the translation); the inlier test stays the 4 current residuals of
        the triangulated points.
        """
        cfg = self.cfg
        f, cu, cv, b = camera.f_px, camera.cx_px, camera.cy_px, camera.baseline_m
        thr_sq = cfg.inlier_threshold_px**2
        res = np.empty(X.shape[0])
        w = self._weights(obs, camera)
        ok = True
        last = None
        for k in range(4):
            if k == 0 and idx0 is not None:
                idx = np.asarray(idx0, dtype=np.int64)
            else:
                gn_kernels.residual_sq(X, hw, obs, R, t, f, cu, cv, b, res)
                idx = np.flatnonzero(res < thr_sq)
            if idx.size < cfg.min_matches or (last is not None and np.array_equal(idx, last)):
                break
            last = idx
            R2, t2, ok = gn_kernels.gauss_newton(
                X, hw, obs, w, idx, R, t, f, cu, cv, b, cfg.gn_max_iterations,
                cfg.gn_step_tolerance,
            )
            if not ok:
                break
            R, t = R2, t2
        if prev is not None and ok and last is not None:
            # once the inlier set has settled: one two-frame bundle adjustment on it (the
            # inlier test stays that of the triangulated points, so the rounds above decide
            # the set as without it, and the joint solve runs once instead of per round)
            R2, t2, ok2 = gn_kernels.gauss_newton_points(
                prev, obs, w, last, R, t, f, cu, cv, b, cfg.gn_max_iterations,
                cfg.gn_step_tolerance,
            )
            if ok2:
                R, t = R2, t2
        gn_kernels.residual_sq(X, hw, obs, R, t, f, cu, cv, b, res)
        return R, t, res < thr_sq, ok

    def _usable(self, matches: np.ndarray, camera: StereoCamera):
        """Triangulated usable matches (X, w, current observations) or a failure."""
        m, X_all, w_all, keep_idx = self._prepare(matches, camera)
        n = m.shape[0]
        if keep_idx.size < self.cfg.min_matches:
            reason = f"too few matches: {keep_idx.size} usable < {self.cfg.min_matches}"
            return m, keep_idx, None, None, None, _failure(n, n, reason)
        X = np.ascontiguousarray(X_all[keep_idx])
        hw = np.ascontiguousarray(w_all[keep_idx])
        obs = np.ascontiguousarray(m[keep_idx, 4:8])
        return m, keep_idx, X, hw, obs, None

    def _finish(self, m, keep_idx, X, hw, obs, R, t, camera, idx0=None) -> MotionEstimate:
        n = m.shape[0]
        prev = None
        if self.cfg.floor_policy == "signed" and self.cfg.refine_disparity:
            prev = np.ascontiguousarray(m[keep_idx, 0:4])
        R, t, inl, ok = self._refine(X, hw, obs, R, t, camera, idx0, prev)
        n_inl = int(inl.sum())
        inliers = np.zeros(n, dtype=bool)
        inliers[keep_idx[inl]] = True
        T = _as_T(R, t)
        if not ok or not np.all(np.isfinite(T)):
            return _failure(n, n, "final refinement diverged")
        if n_inl < self.cfg.min_matches:
            return MotionEstimate(
                np.eye(4), False, n, n_inl, inliers,
                f"no consensus: {n_inl} inliers < {self.cfg.min_matches}",
            )
        return MotionEstimate(_invert(T), True, n, n_inl, inliers, "")


class GaussNewtonEstimator(_StereoBase):
    """RANSAC (3-point samples) over Gauss-Newton, final weighted refinement on the inliers."""

    def estimate(
        self, matches: np.ndarray, camera: StereoCamera, rng: np.random.Generator | None = None
    ) -> MotionEstimate:
        cfg = self.cfg
        m, keep_idx, X, hw, obs, failure = self._usable(matches, camera)
        if failure is not None:
            return failure
        n = m.shape[0]
        rng = rng if rng is not None else np.random.default_rng(cfg.seed)
        samples = rng.integers(0, keep_idx.size, size=(cfg.ransac_iterations, cfg.sample_size))
        R, t, n_best = gn_kernels.ransac(
            X, hw, obs, samples, camera.f_px, camera.cx_px, camera.cy_px, camera.baseline_m,
            cfg.inlier_threshold_px**2, cfg.gn_max_iterations, cfg.gn_step_tolerance,
            cfg.ransac_confidence or 0.0, cfg.ransac_min_iterations,
        )
        if n_best < cfg.min_matches:
            return MotionEstimate(
                np.eye(4), False, n, max(n_best, 0), np.zeros(n, dtype=bool),
                f"no consensus: best sample has {max(n_best, 0)} inliers < {cfg.min_matches}",
            )
        return self._finish(m, keep_idx, X, hw, obs, R, t, camera)


class PnPEstimator(_StereoBase):
    """OpenCV solvePnPRansac (current left image), then the stereo Gauss-Newton refinement."""

    def estimate(
        self, matches: np.ndarray, camera: StereoCamera, rng: np.random.Generator | None = None
    ) -> MotionEstimate:
        cfg = self.cfg
        m, keep_idx, X, hw, obs, failure = self._usable(matches, camera)
        if failure is not None:
            return failure
        n = m.shape[0]
        rng = rng if rng is not None else np.random.default_rng(cfg.seed)
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
        K = np.array(
            [[camera.f_px, 0, camera.cx_px], [0, camera.f_px, camera.cy_px], [0, 0, 1]], float
        )
        # PnP needs Cartesian points: the signed policy's w != 1 ones enter as X itself
        # (depth f b / max(|d|, floor), on this side of infinity) for the RANSAC start,
        # and with their sign in the stereo refinement
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, np.ascontiguousarray(obs[:, :2]), K, None,
            iterationsCount=cfg.ransac_iterations,
            reprojectionError=float(cfg.inlier_threshold_px),
            confidence=0.999, flags=cv2.SOLVEPNP_EPNP,
        )
        if not ok or inl is None or len(inl) < cfg.min_matches:
            n_inl = 0 if inl is None else len(inl)
            return MotionEstimate(
                np.eye(4), False, n, n_inl, np.zeros(n, dtype=bool),
                f"no consensus: solvePnPRansac found {n_inl} inliers < {cfg.min_matches}",
            )
        R, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3).astype(float)
        return self._finish(m, keep_idx, X, hw, obs, R, t, camera, inl.reshape(-1))


def make_estimator(cfg: EstimatorConfig | None = None) -> MotionEstimator:
    """The estimator named by cfg.kind: "gn" (default) or "pnp"."""
    cfg = cfg or EstimatorConfig()
    if cfg.kind == "gn":
        return GaussNewtonEstimator(cfg)
    if cfg.kind == "pnp":
        return PnPEstimator(cfg)
    raise ConfigError(f"estimator.kind: expected 'gn' or 'pnp', found {cfg.kind!r}")
