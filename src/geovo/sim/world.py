"""The synthetic street along the drive: road surface, facade blocks both sides, distant points.

Facades are built per block (random lateral distance and height, some blocks
are gaps = side streets) from planar quads at most `_QUAD_M` long, so they
follow turns. The same quads serve occlusion (projection) and rendering.
Points are homogeneous 4-vectors (X, Y, Z, W): W = 1 for ordinary points and
W = 1/depth -> 0 for distant ones, so "effectively infinite" is exactly
representable (W = 0) instead of a large made-up number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from geovo.sim.config import StreetConfig
from geovo.sim.motion import Motion

_SAGITTA_M = 0.1  # largest gap between a facade quad and the curved facade it stands for

ROAD, FACADE, DISTANT = 0, 1, 2


@dataclass(frozen=True)
class Facades:
    """Vertical planar quads: bottom edge from origin along u_axis for length_m, up to height_m."""

    origin_m: np.ndarray  # (Q, 3) bottom start corner
    u_axis: np.ndarray  # (Q, 3) unit vector along the facade (horizontal)
    normal: np.ndarray  # (Q, 3) unit horizontal normal, pointing to the road
    length_m: np.ndarray  # (Q,)
    height_m: np.ndarray  # (Q,)
    tex_u0_m: np.ndarray  # (Q,) texture coordinate of the start corner along the side
    side: np.ndarray  # (Q,) +1 left of travel, -1 right
    block: np.ndarray | None = None  # (Q,) building block id (quads of one facade share it)

    def __len__(self) -> int:
        return self.origin_m.shape[0]


@dataclass(frozen=True)
class Street:
    points_h: np.ndarray  # (N, 4) homogeneous world points
    kind: np.ndarray  # (N,) ROAD / FACADE / DISTANT
    facades: Facades
    road_half_width_m: float
    centre_m: np.ndarray  # (3,) centre used for the distant points


def _path_at(motion: Motion, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centreline xy and unit left normal at arc lengths s."""
    x = np.interp(s_m, motion.s_grid_m, motion.xy_grid_m[:, 0])
    y = np.interp(s_m, motion.s_grid_m, motion.xy_grid_m[:, 1])
    th = np.interp(s_m, motion.s_grid_m, motion.heading_grid_rad)
    left = np.stack([-np.sin(th), np.cos(th)], axis=1)
    return np.stack([x, y], axis=1), left


def build_facades(cfg: StreetConfig, motion: Motion, rng: np.random.Generator) -> Facades:
    s0, s1 = float(motion.s_grid_m[0]), float(motion.s_grid_m[-1])
    n_blocks = int(math.ceil((s1 - s0) / cfg.block_length_m))
    parts: dict[str, list] = {
        k: [] for k in ("o", "u", "n", "len", "h", "tex", "side", "block")
    }
    # the block starts and the heading at both ends of every block, once (one interp over
    # the path grid per quantity: per-block calls copied the grid each time, quadratic in
    # the drive's length); the per-block arithmetic below is unchanged
    b0s = s0 + np.arange(n_blocks) * cfg.block_length_m
    th_lo = np.interp(b0s, motion.s_grid_m, motion.heading_grid_rad)
    th_hi = np.interp(b0s + cfg.block_length_m, motion.s_grid_m, motion.heading_grid_rad)
    for side in (1.0, -1.0):
        dist = rng.uniform(*cfg.facade_distance_m, size=n_blocks)
        height = rng.uniform(*cfg.facade_height_m, size=n_blocks)
        gap = rng.random(n_blocks) < cfg.gap_probability
        sub_starts, sub_ends = [], []
        for b in range(n_blocks):
            b0 = float(b0s[b])
            # one quad on a straight block; split where the street turns so that the chord
            # stays within _SAGITTA_M of the offset curve: n chords of an arc of length L
            # (offset curve, up to L (1 + d kappa)) turning dtheta have sagitta L dtheta / (8 n^2)
            turn = abs(float(th_hi[b] - th_lo[b]))
            arc = cfg.block_length_m + dist[b] * turn
            n_sub = max(1, int(math.ceil(math.sqrt(arc * turn / (8 * _SAGITTA_M)))))
            sub_len = cfg.block_length_m / n_sub
            starts = b0 + sub_len * np.arange(n_sub)
            ends = np.minimum(starts + sub_len, s1)
            keep = ends > starts
            sub_starts.append(starts[keep])
            sub_ends.append(ends[keep])
        bounds = np.cumsum([0] + [a.size for a in sub_starts])
        c0_all, l0_all = _path_at(motion, np.concatenate(sub_starts))
        c1_all, l1_all = _path_at(motion, np.concatenate(sub_ends))
        tex = 0.0
        for b in range(n_blocks):
            sl = slice(bounds[b], bounds[b + 1])
            c0, l0, c1, l1 = c0_all[sl], l0_all[sl], c1_all[sl], l1_all[sl]
            p0 = c0 + side * dist[b] * l0
            p1 = c1 + side * dist[b] * l1
            seg = p1 - p0
            seg_len = np.linalg.norm(seg, axis=1)
            ok = seg_len > 1e-6
            if not gap[b]:
                u2 = seg[ok] / seg_len[ok, None]
                # normal towards the centreline: rotate u by -90 deg for the left side
                n2 = side * np.stack([u2[:, 1], -u2[:, 0]], axis=1)
                q = int(ok.sum())
                parts["o"].append(np.column_stack([p0[ok], np.zeros(q)]))
                parts["u"].append(np.column_stack([u2, np.zeros(q)]))
                parts["n"].append(np.column_stack([n2, np.zeros(q)]))
                parts["len"].append(seg_len[ok])
                parts["h"].append(np.full(q, height[b]))
                parts["tex"].append(tex + np.concatenate([[0.0], np.cumsum(seg_len[ok])[:-1]]))
                parts["side"].append(np.full(q, side))
                parts["block"].append(np.full(q, b if side > 0 else n_blocks + b))
            tex += float(seg_len.sum())
    if not parts["o"]:
        z3, z1 = np.zeros((0, 3)), np.zeros(0)
        return Facades(z3, z3, z3, z1, z1, z1, z1, np.zeros(0, np.int64))
    return Facades(
        origin_m=np.vstack(parts["o"]),
        u_axis=np.vstack(parts["u"]),
        normal=np.vstack(parts["n"]),
        length_m=np.concatenate(parts["len"]),
        height_m=np.concatenate(parts["h"]),
        tex_u0_m=np.concatenate(parts["tex"]),
        side=np.concatenate(parts["side"]),
        block=np.concatenate(parts["block"]).astype(np.int64),
    )


def make_street(cfg: StreetConfig, motion: Motion, rng: np.random.Generator) -> Street:
    """The point cloud and the facade quads of the street around `motion`'s path."""
    facades = build_facades(cfg, motion, rng)
    s0, s1 = float(motion.s_grid_m[0]), float(motion.s_grid_m[-1])
    # road surface: uniform over the strip around the centreline
    area = (s1 - s0) * 2 * cfg.road_half_width_m
    n_road = int(rng.poisson(cfg.road_density_per_m2 * area))
    s = rng.uniform(s0, s1, size=n_road)
    lat = rng.uniform(-cfg.road_half_width_m, cfg.road_half_width_m, size=n_road)
    c, left = _path_at(motion, s)
    road = np.column_stack([c + lat[:, None] * left, np.zeros(n_road), np.ones(n_road)])
    # facades: uniform over every quad's area
    areas = facades.length_m * facades.height_m
    counts = rng.poisson(cfg.facade_density_per_m2 * areas) if len(facades) else np.zeros(0, int)
    q_idx = np.repeat(np.arange(len(facades)), counts)
    a = rng.random(q_idx.size) * facades.length_m[q_idx]
    z = rng.random(q_idx.size) * facades.height_m[q_idx]
    fac_xyz = facades.origin_m[q_idx] + a[:, None] * facades.u_axis[q_idx]
    fac_xyz[:, 2] = z
    fac = np.column_stack([fac_xyz, np.ones(q_idx.size)])
    # distant points: any azimuth, an elevation band, and a distance d beyond the driven
    # path with 1/d uniform in [1/max, 1/min] (so d = infinity, W = 0, is included)
    driven = (motion.s_grid_m >= 0) & (motion.s_grid_m <= motion.length_m)
    centre_xy = motion.xy_grid_m[driven].mean(axis=0)
    reach_m = float(np.linalg.norm(motion.xy_grid_m[driven] - centre_xy, axis=1).max())
    centre = np.array([*centre_xy, motion.mount_height_m])
    n_d = cfg.distant_count
    az = rng.uniform(0, 2 * math.pi, size=n_d)
    lo, hi = np.radians(cfg.distant_elevation_deg)
    el = np.arcsin(rng.uniform(math.sin(lo), math.sin(hi), size=n_d))
    direction = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    inv_max = 0.0 if cfg.distant_max_m is None else 1.0 / cfg.distant_max_m
    inv_d = rng.uniform(inv_max, 1.0 / cfg.distant_min_m, size=n_d)
    rho = inv_d / (1.0 + reach_m * inv_d)  # 1 / (reach + d): at least d from every camera
    dist_h = np.column_stack([direction + rho[:, None] * centre[None, :], rho])
    points = np.vstack([road, fac, dist_h])
    kind = np.concatenate(
        [np.full(n_road, ROAD), np.full(q_idx.size, FACADE), np.full(n_d, DISTANT)]
    ).astype(np.int8)
    return Street(points, kind, facades, cfg.road_half_width_m, centre)
