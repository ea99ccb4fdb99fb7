"""What a stereo feature tracker would deliver: projections, visibility, noise, tracks, matches.

Per key-frame every street point is projected into both rectified cameras; it is
visible when it lies in front of both, inside both images, not nearer than
`min_distance_m` and not hidden behind a facade quad. A tracker state per point
(alive / lost, geometric lifetimes, re-acquisition) makes tracks enter and
leave like a real tracker's. Each key-frame has ONE noisy observation per point
that serves both as "current" of pair (k-1, k) and "previous" of pair (k, k+1),
as a tracker's would. Matches are bucketed like METHOD §6.4 and come out as
(N, 8) rows [u_l_prev, v_l_prev, u_r_prev, v_r_prev, u_l_cur, v_l_cur, u_r_cur,
v_r_cur], the estimator's input.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numba import njit

from geovo.errors import DataError
from geovo.sim.config import ObservationConfig
from geovo.sim.world import Facades, Street
from geovo.types import StereoCamera

_OCCLUSION_RANGE_M = 400.0  # facade quads farther than this from the camera cannot matter here


@dataclass(frozen=True)
class Observation:
    """Noise-free projections of all points into one stereo key-frame."""

    uv_left_px: np.ndarray  # (N, 2)
    uv_right_px: np.ndarray  # (N, 2)
    visible: np.ndarray  # (N,) bool


def occluded(points_h: np.ndarray, origin_m: np.ndarray, facades: Facades) -> np.ndarray:
    """(N,) True where the segment camera -> point crosses a facade quad before the point.

    The ray is o + t d with d = X - o W, so the point sits at t = 1/W (infinity for
    W = 0); a quad hit at t_q hides it when 0 < t_q W < 1 - 1e-6 (no division by W).
    """
    n = points_h.shape[0]
    hidden = np.zeros(n, dtype=bool)
    if len(facades) == 0 or n == 0:
        return hidden
    near = np.linalg.norm(facades.origin_m - origin_m[None, :], axis=1) < _OCCLUSION_RANGE_M
    if not near.any():
        return hidden
    o_q, u_q, n_q = facades.origin_m[near], facades.u_axis[near], facades.normal[near]
    len_q, h_q = facades.length_m[near], facades.height_m[near]
    w = points_h[:, 3]
    d = points_h[:, :3] - origin_m[None, :] * w[:, None]  # (N, 3)
    denom = d @ n_q.T  # (N, Q)
    num = np.einsum("qi,qi->q", o_q - origin_m[None, :], n_q)  # (Q,)  n.(p0 - o)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num[None, :] / denom
    ok = np.isfinite(t) & (t > 1e-9) & (t * w[:, None] < 1.0 - 1e-6)
    # hit point relative to each quad origin, in the quad's (along, up) coordinates
    rel0 = origin_m[None, :] - o_q  # (Q, 3)
    along0 = np.einsum("qi,qi->q", rel0, u_q)
    up0 = rel0[:, 2]
    d_along = d @ u_q.T  # (N, Q)
    a = along0[None, :] + t * d_along
    z = up0[None, :] + t * d[:, 2:3]
    ok &= (a >= 0) & (a <= len_q[None, :]) & (z >= 0) & (z <= h_q[None, :])
    hidden = ok.any(axis=1)
    return hidden


def observe(
    street: Street,
    pose_wc: np.ndarray,
    cam: StereoCamera,
    min_distance_m: float,
    unoccluded: np.ndarray | None = None,
) -> Observation:
    """Project every street point into the stereo pair at camera-to-world pose `pose_wc`.

    `unoccluded` (N,) may carry a previous `occluded` result for this pose (it
    does not depend on the baseline; the baseline study reuses it). Occlusion is
    tested from the left camera centre: the baseline is far below facade distances.
    """
    r_cw = pose_wc[:3, :3].T
    o = pose_wc[:3, 3]
    p = street.points_h
    w = p[:, 3]
    xc = (p[:, :3] - o[None, :] * w[:, None]) @ r_cw.T  # camera coords scaled by W
    z = xc[:, 2]
    # in front of both cameras and not nearer than min_distance (W-scaled comparisons)
    front = z > min_distance_m * w
    front &= z > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ul = cam.f_px * xc[:, 0] / z + cam.cx_px
        v = cam.f_px * xc[:, 1] / z + cam.cy_px
        ur = cam.f_px * (xc[:, 0] - cam.baseline_m * w) / z + cam.cx_px
    inside = (
        front
        & (ul >= 0) & (ul <= cam.width_px - 1)
        & (ur >= 0) & (ur <= cam.width_px - 1)
        & (v >= 0) & (v <= cam.height_px - 1)
    )
    if unoccluded is not None:
        vis = inside & unoccluded
    else:
        vis = inside.copy()
        idx = np.flatnonzero(inside)
        vis[idx] = ~occluded(p[idx], o, street.facades)
    uvl = np.column_stack([ul, v])
    uvr = np.column_stack([ur, v])
    return Observation(uvl, uvr, vis)


def unoccluded_masks(street: Street, poses_wc: np.ndarray, cam: StereoCamera,
                     workers: int | None = None) -> np.ndarray:
    """(K, N) occlusion-free flags per pose, tested for the points inside the left image.

    A match needs the point in both images, so the left image bounds the set to
    test whatever the baseline; the study computes this once per seed.
    """
    out = np.zeros((poses_wc.shape[0], street.points_h.shape[0]), dtype=bool)
    p = street.points_h

    def one(k: int) -> None:
        pose = poses_wc[k]
        r_cw, o = pose[:3, :3].T, pose[:3, 3]
        xc = (p[:, :3] - o[None, :] * p[:, 3:4]) @ r_cw.T
        with np.errstate(divide="ignore", invalid="ignore"):
            ul = cam.f_px * xc[:, 0] / xc[:, 2] + cam.cx_px
            v = cam.f_px * xc[:, 1] / xc[:, 2] + cam.cy_px
        cand = (xc[:, 2] > 0) & (ul >= 0) & (ul <= cam.width_px - 1)
        cand &= (v >= 0) & (v <= cam.height_px - 1)
        idx = np.flatnonzero(cand)
        out[k, idx] = ~occluded(p[idx], o, street.facades)

    # Poses are independent and numpy's array work releases the GIL: threads share the
    # cores; each writes its own row, so the result does not depend on the thread count.
    n_threads = max(1, min(workers or os.cpu_count() or 1, poses_wc.shape[0]))
    if n_threads == 1:
        for k in range(poses_wc.shape[0]):
            one(k)
    else:
        with ThreadPoolExecutor(max_workers=n_threads) as pool:
            list(pool.map(one, range(poses_wc.shape[0])))
    return out


def bucket(uv_px: np.ndarray, cell_px: int, per_cell: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of at most `per_cell` randomly chosen rows per cell_px x cell_px image cell.

    The rows are visited in the order of one rng.permutation; a row is kept while its cell
    has fewer than per_cell kept rows (the first per_cell of each cell in that order)."""
    if uv_px.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    cu = (uv_px[:, 0] // cell_px).astype(np.int64)
    cv = (uv_px[:, 1] // cell_px).astype(np.int64)
    order = rng.permutation(uv_px.shape[0])
    return np.flatnonzero(_first_per_cell(cu, cv, order, per_cell))


@njit(cache=True, nogil=True)
def _first_per_cell(cu, cv, order, per_cell):
    """Mask of the rows among the first per_cell of their cell (cu, cv) in `order`: one
    pass with a dense count grid (a stable sort by cell gave the same rows, ~3x slower)."""
    n = cu.shape[0]
    u0, u1, v0, v1 = cu.min(), cu.max(), cv.min(), cv.max()
    nu = u1 - u0 + 1
    count = np.zeros((v1 - v0 + 1) * nu, np.int64)
    keep = np.zeros(n, np.bool_)
    for i in range(n):
        r = order[i]
        c = (cv[r] - v0) * nu + (cu[r] - u0)
        if count[c] < per_cell:
            count[c] += 1
            keep[r] = True
    return keep


class TrackerModel:
    """Alive/lost state per point: tracks end with p = 1/lifetime, lost points may be re-found."""

    def __init__(self, n_points: int, cfg: ObservationConfig, rng: np.random.Generator):
        self._alive = np.zeros(n_points, dtype=bool)
        self._first = True
        self._cfg = cfg
        self._rng = rng

    def step(self, visible: np.ndarray) -> np.ndarray:
        """Advance one key-frame; returns which points are tracked into this key-frame."""
        if self._first:
            alive = visible.copy()
            self._first = False
        else:
            r = self._rng.random(visible.shape[0])
            lose = r < 1.0 / self._cfg.mean_lifetime_keyframes
            found = r < self._cfg.reacquire_probability
            # a continuing track survives; a lost (or new) visible point may be (re)acquired
            alive = visible & np.where(self._alive, ~lose, found)
        continuing = alive & self._alive
        self._alive = alive
        return continuing


def noisy(uv_px: np.ndarray, noise: np.ndarray, cfg: ObservationConfig) -> np.ndarray:
    out = uv_px + cfg.noise_px * noise
    if cfg.quantise_px is not None:
        out = np.round(out / cfg.quantise_px) * cfg.quantise_px
    return out


def iter_matches(
    street: Street,
    poses_wc: np.ndarray,
    cam: StereoCamera,
    cfg: ObservationConfig,
    rng_noise: np.random.Generator,
    rng_track: np.random.Generator,
    min_matches: int = 6,
    unoccluded: np.ndarray | None = None,
) -> Iterator[np.ndarray]:
    """(N, 8) matches for every consecutive key-frame pair of `poses_wc`.

    `unoccluded` (K, N): optional `unoccluded_masks` of these poses (a cache).

    Raises DataError naming the key-frame when the camera sees fewer than
    `min_matches` points there (nothing to estimate from).
    """
    n = street.points_h.shape[0]
    tracker = TrackerModel(n, cfg, rng_track)
    prev_obs: np.ndarray | None = None
    for k, pose in enumerate(poses_wc):
        mask = None if unoccluded is None else unoccluded[k]
        ob = observe(street, pose, cam, cfg.min_distance_m, mask)
        if ob.visible.sum() < min_matches:
            raise DataError(
                f"simulation: key-frame {k}: the camera sees {int(ob.visible.sum())} street "
                f"points, expected at least {min_matches} (check rig, street and motion)"
            )
        # one noise draw per point and key-frame, used in both pairs that share the key-frame;
        # left and right share the row noise: a rectified matcher searches one row
        noise = rng_noise.standard_normal((n, 3))
        obs = np.column_stack(
            [
                noisy(ob.uv_left_px, noise[:, 0:2], cfg),
                noisy(ob.uv_right_px, np.column_stack([noise[:, 2], noise[:, 1]]), cfg),
            ]
        )
        tracked = tracker.step(ob.visible)
        if prev_obs is not None:
            idx = np.flatnonzero(tracked)
            cur = obs[idx]
            sel = idx[bucket(cur[:, 0:2], cfg.bucket_px, cfg.bucket_max_features, rng_track)]
            yield np.column_stack([prev_obs[sel], obs[sel]])
        prev_obs = obs
