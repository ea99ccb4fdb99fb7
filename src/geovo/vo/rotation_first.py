"""Rotation-first motion prediction from the left images (issue 13, turn handling).

The viso front end searches each temporal match in a small window around the
position the constant-velocity prediction gives. When a turn starts or ends
between key-frames that prediction is off by f * dyaw (3 deg at f = 700 px is
~37 px) and the small window holds only wrong features. The older remedy is a
wide re-search (match_radius_px, 200 px), which accepts many more ambiguous
candidates. Rotation dominates the image motion of a car between key-frames
(0.1-1 m of translation moves a point 10 m away by a few px; a 3 deg turn
moves every point ~f * 0.05 rad), so the rotation alone, measured directly,
is a good centre for the small window again:

1. Shi-Tomasi corners of left(t-1) tracked to left(t) by pyramidal Lucas-Kanade
   (OpenCV), kept if the backward track returns within 0.5 px: handles ~100 px
   shifts through the pyramid, needs no prediction.
2. The homography at infinity H = K R K^-1 (a pure rotation): 2-point RANSAC on
   the unit bearings (closed-form Kabsch rotation per sample), inlier angle
   ~3 px / f; far points agree exactly and near ones within their parallax.
   Or (matcher.rematch "5-point") Nister's 5-point essential matrix (OpenCV),
   which models the near points' parallax too and also gives the direction of
   travel.
3. The prediction becomes [R | t_cv]: this rotation with the constant-velocity
   translation (its length; the essential matrix's direction for 5-point), and
   the quad matching runs again with the small window. The frame loop falls back
   to the wide search when the result is still untrustworthy.

Measured (benchmarks/bench_vo.py --turns, yaw onsets of 3-15 deg on a plane
12 m away): 5-point is as accurate as the wide search and ~30 % cheaper when it
works; the homography at infinity has no far points there and always falls
back. On the drives and KITTI the modes differ by < 3 % ATE, so the default
stays "wide". Everything is numpy/OpenCV, only on the frames that need it.
The batched Kabsch here is the vo layer's own (geovo.align runs after the VO).
"""

from __future__ import annotations

import cv2
import numpy as np

from geovo.types import StereoCamera

_MAX_CORNERS = 300
_FB_TOL_PX = 0.5
_INLIER_PX = 3.0
_HYPOTHESES = 100
_MIN_INLIERS = 20


def _bearings(uv: np.ndarray, cam: StereoCamera) -> np.ndarray:
    b = np.column_stack([(uv[:, 0] - cam.cx_px) / cam.f_px, (uv[:, 1] - cam.cy_px) / cam.f_px,
                         np.ones(len(uv))])
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations R (..., 3, 3) minimising sum |b - R a|^2 over point sets (..., n, 3)."""
    h = np.swapaxes(a, -1, -2) @ b
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    fix = np.ones(u.shape[:-2] + (3,))
    fix[..., 2] = d
    return np.swapaxes(vt, -1, -2) @ (fix[..., :, None] * np.swapaxes(u, -1, -2))


def track_left(prev: np.ndarray, cur: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners of `prev` and where pyramidal LK finds them in `cur` (forward-backward checked)."""
    pts = cv2.goodFeaturesToTrack(prev, _MAX_CORNERS, 0.01, 10, blockSize=7)
    if pts is None or len(pts) < _MIN_INLIERS:
        return np.zeros((0, 2)), np.zeros((0, 2))
    pts = pts.astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts, None, winSize=(21, 21), maxLevel=4,
                                          criteria=crit)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, None, winSize=(21, 21),
                                            maxLevel=4, criteria=crit)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1)
    ok &= np.linalg.norm((back - pts)[:, 0, :], axis=1) < _FB_TOL_PX
    return pts[ok, 0, :].astype(np.float64), nxt[ok, 0, :].astype(np.float64)


def rotation_cur_prev(
    uv_prev: np.ndarray, uv_cur: np.ndarray, cam: StereoCamera, rng: np.random.Generator
) -> np.ndarray | None:
    """R with bearing_cur ~ R bearing_prev (the homography at infinity), or None.

    2-point RANSAC over Kabsch rotations, then Kabsch on all inliers. None when fewer
    than _MIN_INLIERS tracks agree (a blank view, or translation dominates everything).
    """
    n = len(uv_prev)
    if n < _MIN_INLIERS:
        return None
    a, b = _bearings(uv_prev, cam), _bearings(uv_cur, cam)
    pick = np.stack([rng.choice(n, 2, replace=False) for _ in range(_HYPOTHESES)])
    R = _kabsch(a[pick], b[pick])  # (H, 3, 3)
    cos_tol = np.cos(_INLIER_PX / cam.f_px)
    agree = np.einsum("hij,nj,ni->hn", R, a, b) > cos_tol
    best = int(np.argmax(agree.sum(axis=1)))
    inl = agree[best]
    if inl.sum() < _MIN_INLIERS:
        return None
    R1 = _kabsch(a[inl], b[inl])
    inl = np.einsum("ij,nj,ni->n", R1, a, b) > cos_tol
    return _kabsch(a[inl], b[inl]) if inl.sum() >= _MIN_INLIERS else R1


def essential_motion(
    uv_prev: np.ndarray, uv_cur: np.ndarray, cam: StereoCamera
) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, t_unit) with X_cur = R X_prev + s t_unit, from Nister's 5-point RANSAC (OpenCV).

    Unlike the homography at infinity it holds for near points too (their parallax is
    what the essential matrix models). None with too few tracks or inliers.
    """
    if len(uv_prev) < _MIN_INLIERS:
        return None
    K = np.array([[cam.f_px, 0.0, cam.cx_px], [0.0, cam.f_px, cam.cy_px], [0.0, 0.0, 1.0]])
    E, mask = cv2.findEssentialMat(uv_prev, uv_cur, K, cv2.RANSAC, 0.999, 1.0)
    if E is None or E.shape != (3, 3) or mask is None or int(mask.sum()) < _MIN_INLIERS:
        return None
    n_good, R, t, _ = cv2.recoverPose(E, uv_prev, uv_cur, K, mask=mask)
    if n_good < _MIN_INLIERS:
        return None
    return R, t[:, 0]


def predict(
    prev: np.ndarray, cur: np.ndarray, cam: StereoCamera, T_prev_cur_cv: np.ndarray | None,
    rng: np.random.Generator, model: str = "essential",
) -> np.ndarray | None:
    """T_prev_cur from the left images: the measured rotation, the translation of the
    constant-velocity prediction (its length; its direction from the essential matrix
    when model is "essential"), or None when the images give no rotation."""
    uv0, uv1 = track_left(prev, cur)
    t_len = 0.0 if T_prev_cur_cv is None else float(np.linalg.norm(T_prev_cur_cv[:3, 3]))
    T_cur_prev = np.eye(4)
    if model == "essential":
        got = essential_motion(uv0, uv1, cam)
        if got is None:
            return None
        T_cur_prev[:3, :3] = got[0]
        T_cur_prev[:3, 3] = t_len * got[1]
    else:
        R = rotation_cur_prev(uv0, uv1, cam, rng)
        if R is None:
            return None
        T_cur_prev[:3, :3] = R
        if T_prev_cur_cv is not None:
            T_cur_prev[:3, 3] = -R @ T_prev_cur_cv[:3, 3]
    return np.linalg.inv(T_cur_prev)
