"""Which street points one key-frame sees, in time independent of the street's length.

The simulated VO of a drive (`sim.drive.simulated_vo`) asks, per key-frame,
which points are visible in both images and where they project. Testing every
point of the street at every key-frame costs (points x key-frames), quadratic
in the drive's length: a 20-minute drive took over 20 CPU minutes. Here:

- ordinary points (W = 1, road and facades) are observed up to `range_m` from
  the camera (`DRIVE_RANGE_M`, the occlusion test's own quad range: farther
  than that the model cannot tell a hidden point from a visible one), found
  through a 2-D grid of the street, so a key-frame touches only the points
  around it; the distant points (W < 1, the far field) are always candidates;
- a candidate is visible when in front of both cameras, inside both images,
  not nearer than `min_distance_m`, and no facade quad within the occlusion
  range crosses the segment camera -> point: the test of `sim.project.occluded`,
  the same arithmetic per (point, quad), but only against quads whose azimuth
  interval seen from the camera contains the point's (a hit lies on the quad's
  bottom segment in plan view, so no other quad can hide it; one bin of margin
  keeps rounding from dropping a quad).

The kernel (numba, no GIL) returns the visible points in increasing index order.
`iter_window_matches` turns them into the estimator's (N, 8) matches like
`sim.project.iter_matches` (one noisy observation per point and key-frame,
tracker lifetimes, bucketing), with its random draws made per key-frame, from
the stream [seed, STREAM, k], and only for the points that key-frame sees: a
single stream drawing for every street point at every key-frame is itself
quadratic in the drive's length.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
from numba import njit

from geovo.errors import DataError
from geovo.sim.config import ObservationConfig
from geovo.sim.project import _OCCLUSION_RANGE_M, bucket, noisy
from geovo.sim.world import Street
from geovo.types import StereoCamera

DRIVE_RANGE_M = _OCCLUSION_RANGE_M  # ordinary points farther than this are not observed
_CELL_M = 50.0  # grid cell of the point index
_AZ_BINS = 720  # azimuth bins of the quad culling (0.5 deg)
_LOOKAHEAD = 4  # key-frames whose visibility is computed ahead on the pool (bounded memory)


@dataclass(frozen=True)
class StreetIndex:
    """The street's ordinary points sorted into a plan-view grid; the distant points apart."""

    street: Street
    order: np.ndarray  # (N1,) indices of the W = 1 points, cell by cell
    starts: np.ndarray  # (nx * ny + 1,) CSR offsets into `order`
    x0_m: float
    y0_m: float
    nx: int
    ny: int
    distant: np.ndarray  # (N2,) indices of the W != 1 points
    z_lo_m: float  # height range of the W = 1 points (cell boxes for the culling)
    z_hi_m: float


def index_street(street: Street) -> StreetIndex:
    p = street.points_h
    ordinary = np.flatnonzero(p[:, 3] == 1.0)
    distant = np.flatnonzero(p[:, 3] != 1.0)
    xy = p[ordinary, :2]
    if xy.shape[0]:
        x0, y0 = float(xy[:, 0].min()), float(xy[:, 1].min())
        nx = int((xy[:, 0].max() - x0) // _CELL_M) + 1
        ny = int((xy[:, 1].max() - y0) // _CELL_M) + 1
    else:
        x0 = y0 = 0.0
        nx = ny = 1
    cx = np.minimum(((xy[:, 0] - x0) // _CELL_M).astype(np.int64), nx - 1)
    cy = np.minimum(((xy[:, 1] - y0) // _CELL_M).astype(np.int64), ny - 1)
    cell = cy * nx + cx
    srt = np.argsort(cell, kind="stable")
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell, minlength=nx * ny), out=starts[1:])
    z = p[ordinary, 2]
    z_lo, z_hi = (float(z.min()), float(z.max())) if z.size else (0.0, 0.0)
    return StreetIndex(street, ordinary[srt].astype(np.int64), starts, x0, y0, nx, ny,
                       distant.astype(np.int64), z_lo, z_hi)


def observe_window(
    index: StreetIndex, pose_wc: np.ndarray, cam: StereoCamera, min_distance_m: float,
    range_m: float = DRIVE_RANGE_M,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(idx, ul, v, ur) of the points visible from `pose_wc`, idx increasing."""
    f = index.street.facades
    idx, ul, v, ur, n = _observe_kernel(
        index.street.points_h, index.order, index.starts, index.x0_m, index.y0_m,
        index.nx, index.ny, _CELL_M, index.distant, index.z_lo_m, index.z_hi_m,
        np.ascontiguousarray(pose_wc, dtype=np.float64),
        float(cam.f_px), float(cam.cx_px), float(cam.cy_px), float(cam.baseline_m),
        float(cam.width_px - 1), float(cam.height_px - 1), float(min_distance_m), float(range_m),
        f.origin_m, f.u_axis, f.normal, f.length_m, f.height_m, _OCCLUSION_RANGE_M, _AZ_BINS,
    )
    idx, ul, v, ur = idx[:n], ul[:n], v[:n], ur[:n]
    srt = np.argsort(idx)  # the kernel visits cell by cell; callers want index order
    return idx[srt], ul[srt], v[srt], ur[srt]


_NOISE_COLUMNS = np.array([0, 1, 2, 1])  # both images share the row noise


def iter_window_matches(
    index: StreetIndex,
    poses_wc: np.ndarray,
    cam: StereoCamera,
    cfg: ObservationConfig,
    seed: int,
    stream_noise: int,
    stream_track: int,
    min_matches: int = 6,
    range_m: float = DRIVE_RANGE_M,
    pool: Executor | None = None,
) -> Iterator[np.ndarray]:
    """(N, 8) matches for every consecutive key-frame pair of `poses_wc`.

    Key-frame k draws, from np.random.default_rng([seed, stream_noise, k]), one
    standard normal triple per visible point (increasing index: left u, shared
    row v, right u) and, from [seed, stream_track, k], the tracker's uniform per
    visible point, then the bucketing permutation. So the draws of a key-frame
    depend only on which points it sees, never on how the candidates were found.

    `pool`: the visibility of the next key-frames is computed on its threads
    (the kernel releases the GIL) while this one is tracked; same matches.

    Raises DataError naming the key-frame when the camera sees fewer than
    `min_matches` points there (nothing to estimate from).
    """
    n_points = index.street.points_h.shape[0]
    slot = np.full(n_points, -1, dtype=np.int64)  # scratch: point -> row of the previous key-frame
    prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    lose_p = 1.0 / cfg.mean_lifetime_keyframes
    for k, (idx, ul, v, ur) in enumerate(_observations(index, poses_wc, cam, cfg.min_distance_m,
                                                        range_m, pool)):
        if idx.size < min_matches:
            raise DataError(
                f"simulation: key-frame {k}: the camera sees {int(idx.size)} street "
                f"points, expected at least {min_matches} (check rig, street and motion)"
            )
        noise = np.random.default_rng([seed, stream_noise, k]).standard_normal((idx.size, 3))
        # (u_l, v, u_r, v) + noise (n0, n1, n2, n1), quantised: `noisy` on the (N, 4) block
        obs = np.empty((idx.size, 4))
        obs[:, 0], obs[:, 1], obs[:, 2], obs[:, 3] = ul, v, ur, v
        obs = noisy(obs, noise[:, _NOISE_COLUMNS], cfg)
        if prev is None:
            alive = np.ones(idx.size, dtype=bool)  # every visible point starts a track
        else:
            p_idx, p_obs, p_alive = prev
            slot[p_idx] = np.arange(p_idx.size)
            row = slot[idx]
            slot[p_idx] = -1
            was = row >= 0
            was[was] = p_alive[row[was]]
            g = np.random.default_rng([seed, stream_track, k])
            r = g.random(idx.size)
            # a continuing track survives; a lost (or new) visible point may be (re)acquired
            alive = np.where(was, r >= lose_p, r < cfg.reacquire_probability)
            cont = np.flatnonzero(alive & was)
            sel = cont[bucket(obs[cont, 0:2], cfg.bucket_px, cfg.bucket_max_features, g)]
            yield np.column_stack([p_obs[row[sel]], obs[sel]])
        prev = (idx, obs, alive)


def _observations(index: StreetIndex, poses_wc: np.ndarray, cam: StereoCamera,
                  min_distance_m: float, range_m: float, pool: Executor | None):
    """observe_window of every pose in order; with a pool, a few poses ahead (bounded)."""
    if pool is None:
        for pose in poses_wc:
            yield observe_window(index, pose, cam, min_distance_m, range_m)
        return
    ahead: deque = deque()
    try:
        for pose in poses_wc:
            ahead.append(pool.submit(observe_window, index, pose, cam, min_distance_m, range_m))
            if len(ahead) > _LOOKAHEAD:
                yield ahead.popleft().result()
        while ahead:
            yield ahead.popleft().result()
    finally:
        for fut in ahead:
            fut.cancel()


@njit(cache=True, nogil=True)
def _az_bin(az: float, n_bins: int) -> int:
    b = int(math.floor((az + math.pi) / (2.0 * math.pi) * n_bins))
    return b % n_bins


@njit(cache=True, nogil=True)
def _observe_kernel(points, order, starts, x0, y0, nx, ny, cell_m, distant, z_lo, z_hi, pose,
                    f_px, cx_px, cy_px, baseline_m, umax, vmax, min_d, range_m,
                    q_origin, q_u, q_n, q_len, q_h, occ_range_m, n_bins):
    o0, o1, o2 = pose[0, 3], pose[1, 3], pose[2, 3]
    # r_cw = R_wc^T: camera coordinate j = sum_i R_wc[i, j] d_i
    r = pose[:3, :3]
    n_q = q_origin.shape[0]
    # --- occluders: quads within the occlusion range (as sim.project.occluded), by azimuth
    near = np.empty(n_q, dtype=np.int64)
    n_near = 0
    for q in range(n_q):
        dx = q_origin[q, 0] - o0
        dy = q_origin[q, 1] - o1
        dz = q_origin[q, 2] - o2
        if math.sqrt(dx * dx + dy * dy + dz * dz) < occ_range_m:
            near[n_near] = q
            n_near += 1
    lo = np.empty(n_near, dtype=np.int64)
    span = np.empty(n_near, dtype=np.int64)
    counts = np.zeros(n_bins + 1, dtype=np.int64)
    for j in range(n_near):
        q = near[j]
        ax = q_origin[q, 0] - o0
        ay = q_origin[q, 1] - o1
        bx = ax + q_len[q] * q_u[q, 0]
        by = ay + q_len[q] * q_u[q, 1]
        a0 = math.atan2(ay, ax)
        delta = math.atan2(ax * by - ay * bx, ax * bx + ay * by)  # signed angle a -> b
        if abs(delta) > 0.9 * math.pi or (ax * ax + ay * ay) < 1e-12 or (bx * bx + by * by) < 1e-12:
            lo[j] = 0
            span[j] = n_bins  # seen nearly edge-on through the camera: every direction
        else:
            a_lo = a0 if delta >= 0 else a0 + delta
            b_lo = _az_bin(a_lo, n_bins) - 1  # one bin of margin either side
            b_hi = _az_bin(a_lo + abs(delta), n_bins) + 1
            if b_hi < b_lo:
                b_hi += n_bins
            lo[j] = b_lo
            span[j] = min(b_hi - b_lo + 1, n_bins)
        for s in range(span[j]):
            counts[(lo[j] + s) % n_bins + 1] += 1
    for b in range(n_bins):
        counts[b + 1] += counts[b]
    members = np.empty(counts[n_bins], dtype=np.int64)
    fill = counts[:n_bins].copy()
    for j in range(n_near):
        for s in range(span[j]):
            b = (lo[j] + s) % n_bins
            members[fill[b]] = near[j]
            fill[b] += 1
    # --- candidates: grid cells around the camera, then the distant points
    gx0 = max(int(math.floor((o0 - range_m - x0) / cell_m)), 0)
    gx1 = min(int(math.floor((o0 + range_m - x0) / cell_m)), nx - 1)
    gy0 = max(int(math.floor((o1 - range_m - y0) / cell_m)), 0)
    gy1 = min(int(math.floor((o1 + range_m - y0) / cell_m)), ny - 1)
    # a cell is skipped when no point in it can pass: its box lies wholly behind the camera
    # (camera z <= 0 at all 8 corners) or wholly beyond range_m in plan view
    n_cells_x = max(gx1 - gx0 + 1, 0)
    use = np.zeros(max(n_cells_x * (gy1 - gy0 + 1), 0), dtype=np.bool_)
    n_cand = distant.shape[0]
    for gy in range(gy0, gy1 + 1):
        for gx in range(gx0, gx1 + 1):
            bx0 = x0 + gx * cell_m
            by0 = y0 + gy * cell_m
            ex = max(bx0 - o0, 0.0, o0 - (bx0 + cell_m))
            ey = max(by0 - o1, 0.0, o1 - (by0 + cell_m))
            if ex * ex + ey * ey > range_m * range_m * (1.0 + 1e-9):
                continue
            zmax = -np.inf
            for cxm in (bx0 - o0, bx0 + cell_m - o0):
                for cym in (by0 - o1, by0 + cell_m - o1):
                    for czm in (z_lo - o2, z_hi - o2):
                        zmax = max(zmax, r[0, 2] * cxm + r[1, 2] * cym + r[2, 2] * czm)
            if zmax <= -1e-6 * (1.0 + abs(o0) + abs(o1) + abs(o2)):
                continue
            use[(gy - gy0) * n_cells_x + (gx - gx0)] = True
            c = gy * nx + gx
            n_cand += starts[c + 1] - starts[c]
    out_i = np.empty(n_cand, dtype=np.int64)
    out_ul = np.empty(n_cand)
    out_v = np.empty(n_cand)
    out_ur = np.empty(n_cand)
    n_out = 0
    r2 = range_m * range_m
    n_ord_cells = use.shape[0]
    for part in range(n_ord_cells + 1):
        if part < n_ord_cells:
            if not use[part]:
                continue
            gy = gy0 + part // n_cells_x
            gx = gx0 + part % n_cells_x
            c = gy * nx + gx
            seq = order[starts[c]:starts[c + 1]]
        else:
            seq = distant
        for i in seq:
            w = points[i, 3]
            d0 = points[i, 0] - o0 * w
            d1 = points[i, 1] - o1 * w
            d2 = points[i, 2] - o2 * w
            if w == 1.0 and d0 * d0 + d1 * d1 + d2 * d2 > r2:
                continue
            xc0 = r[0, 0] * d0 + r[1, 0] * d1 + r[2, 0] * d2
            xc1 = r[0, 1] * d0 + r[1, 1] * d1 + r[2, 1] * d2
            z = r[0, 2] * d0 + r[1, 2] * d1 + r[2, 2] * d2
            if not (z > min_d * w and z > 0):
                continue
            ul = f_px * xc0 / z + cx_px
            v = f_px * xc1 / z + cy_px
            ur = f_px * (xc0 - baseline_m * w) / z + cx_px
            if not (ul >= 0 and ul <= umax and ur >= 0 and ur <= umax and v >= 0 and v <= vmax):
                continue
            # occlusion (sim.project.occluded, per quad): ray o + t d, the point at t = 1/W
            hidden = False
            dxy = math.sqrt(d0 * d0 + d1 * d1)
            if dxy > 1e-9 * (dxy + abs(d2)):
                b = _az_bin(math.atan2(d1, d0), n_bins)
                cand_q = members[counts[b]:counts[b + 1]]
            else:
                cand_q = near[:n_near]  # a vertical ray: no azimuth, test every quad
            for q in cand_q:
                nq0, nq1, nq2 = q_n[q, 0], q_n[q, 1], q_n[q, 2]
                denom = d0 * nq0 + d1 * nq1 + d2 * nq2
                num = ((q_origin[q, 0] - o0) * nq0 + (q_origin[q, 1] - o1) * nq1
                       + (q_origin[q, 2] - o2) * nq2)
                if denom == 0.0:
                    continue
                t = num / denom
                if not (math.isfinite(t) and t > 1e-9 and t * w < 1.0 - 1e-6):
                    continue
                rel0 = o0 - q_origin[q, 0]
                rel1 = o1 - q_origin[q, 1]
                rel2 = o2 - q_origin[q, 2]
                along0 = rel0 * q_u[q, 0] + rel1 * q_u[q, 1] + rel2 * q_u[q, 2]
                d_along = d0 * q_u[q, 0] + d1 * q_u[q, 1] + d2 * q_u[q, 2]
                a = along0 + t * d_along
                zz = rel2 + t * d2
                if a >= 0 and a <= q_len[q] and zz >= 0 and zz <= q_h[q]:
                    hidden = True
                    break
            if hidden:
                continue
            out_i[n_out] = i
            out_ul[n_out] = ul
            out_v[n_out] = v
            out_ur[n_out] = ur
            n_out += 1
    return out_i, out_ul, out_v, out_ur, n_out
