"""The car's motion: a planar path (straight or with turns), a speed profile, small jitter.

The path is parametrised by arc length s (s = 0 at camera frame 0; s < 0 is a
straight run-up along the initial heading, so the GPS can log before the camera
starts). Distance over time follows a sinusoidal speed profile, which keeps
speed > 0 and gives the accelerations that make a clock offset observable.
Poses are camera-to-world 4x4 matrices in the simulator's ENU world (see
`geovo.sim`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from geovo.errors import ConfigError
from geovo.sim.config import MotionConfig, RigConfig

_DS_M = 0.05  # path integration step; position error of the Euler-free scheme << 1 mm


@dataclass(frozen=True)
class Motion:
    """A sampled path plus speed profile; evaluate poses at any time."""

    s_grid_m: np.ndarray  # (G,) arc length, from the run-up start to beyond the end
    xy_grid_m: np.ndarray  # (G, 2)
    heading_grid_rad: np.ndarray  # (G,) math angle of travel (0 = east, ccw)
    speed_mps: float
    speed_variation: float
    speed_omegas_rad_s: np.ndarray  # (S,) angular frequencies of the speed variation
    speed_phases_rad: np.ndarray  # (S,)
    duration_s: float
    length_m: float
    mount_height_m: float
    jitter_freqs_hz: np.ndarray  # (J,)
    jitter_phases_rad: np.ndarray  # (2, J)
    jitter_amps_rad: np.ndarray  # (2,) pitch, roll sigma

    def distance_m(self, t_s: np.ndarray) -> np.ndarray:
        """Arc length travelled at time t (t = 0: camera frame 0), closed form."""
        return _distance(
            np.asarray(t_s, dtype=np.float64), self.speed_mps, self.speed_variation,
            self.speed_omegas_rad_s, self.speed_phases_rad,
        )

    def speed_at(self, t_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, dtype=np.float64)[..., None]
        wave = np.sin(self.speed_omegas_rad_s * t + self.speed_phases_rad).mean(axis=-1)
        return self.speed_mps * (1 + self.speed_variation * wave)

    def poses(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 4, 4) left-camera-to-world poses at times t_s."""
        s = self.distance_m(t_s)
        if s.min() < self.s_grid_m[0] or s.max() > self.s_grid_m[-1]:
            raise ConfigError(
                f"motion: time range [{np.min(t_s):.2f}, {np.max(t_s):.2f}] s leaves the built "
                f"path [{self.s_grid_m[0]:.0f}, {self.s_grid_m[-1]:.0f}] m"
            )
        x = np.interp(s, self.s_grid_m, self.xy_grid_m[:, 0])
        y = np.interp(s, self.s_grid_m, self.xy_grid_m[:, 1])
        th = np.interp(s, self.s_grid_m, self.heading_grid_rad)
        pitch, roll = self._jitter(np.asarray(t_s, dtype=np.float64))
        return poses_from_heading(x, y, th, self.mount_height_m, pitch, roll)

    def _jitter(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for i in range(2):
            if self.jitter_amps_rad[i] == 0 or self.jitter_freqs_hz.size == 0:
                out.append(np.zeros_like(t))
                continue
            arg = 2 * math.pi * self.jitter_freqs_hz[None, :] * t[:, None]
            wave = np.sin(arg + self.jitter_phases_rad[i][None, :]).sum(axis=1)
            # a sum of J unit sines with random phases has variance J/2
            out.append(self.jitter_amps_rad[i] * wave / math.sqrt(self.jitter_freqs_hz.size / 2))
        return out[0], out[1]


def _distance(t: np.ndarray, v: float, a: float, w: np.ndarray, ph: np.ndarray) -> np.ndarray:
    """Integral of v (1 + a mean_i sin(w_i t + ph_i)); speed stays >= v (1 - a) > 0."""
    tt = t[..., None]
    integ = -(np.cos(w * tt + ph) - np.cos(ph)) / w
    return v * (t + a * integ.mean(axis=-1))


def poses_from_heading(
    x_m: np.ndarray,
    y_m: np.ndarray,
    heading_rad: np.ndarray,
    height_m: float,
    pitch_rad: np.ndarray,
    roll_rad: np.ndarray,
) -> np.ndarray:
    """Camera-to-world poses of a camera looking along the heading, level, then jittered.

    Columns of the level rotation: camera x = right of travel, y = down (-z up),
    z = direction of travel. Pitch turns about camera x, roll about camera z.
    """
    n = np.asarray(x_m).shape[0]
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    r_level = np.zeros((n, 3, 3))
    r_level[:, :, 0] = np.stack([s, -c, np.zeros(n)], axis=1)
    r_level[:, 2, 1] = -1.0
    r_level[:, :, 2] = np.stack([c, s, np.zeros(n)], axis=1)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    rx = np.zeros((n, 3, 3))
    rx[:, 0, 0] = 1
    rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = cp, -sp, sp, cp
    rz = np.zeros((n, 3, 3))
    rz[:, 2, 2] = 1
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = cr, -sr, sr, cr
    poses = np.zeros((n, 4, 4))
    poses[:, :3, :3] = r_level @ rx @ rz
    poses[:, 0, 3] = x_m
    poses[:, 1, 3] = y_m
    poses[:, 2, 3] = height_m
    poses[:, 3, 3] = 1.0
    return poses


def _curvature_segments(cfg: MotionConfig, total_m: float) -> list[tuple[float, float]]:
    """(length m, curvature 1/m) pieces from s = 0 covering total_m."""
    if cfg.kind == "straight" or not cfg.turn_angles_deg:
        return [(total_m, 0.0)]
    pieces: list[tuple[float, float]] = []
    covered, i = 0.0, 0
    if cfg.start_straight_m > 0:
        pieces.append((cfg.start_straight_m, 0.0))
        covered = cfg.start_straight_m
    while covered < total_m:
        ang = math.radians(cfg.turn_angles_deg[i % len(cfg.turn_angles_deg)])
        arc = abs(ang) * cfg.turn_radius_m
        pieces.append((arc, math.copysign(1.0 / cfg.turn_radius_m, ang)))
        pieces.append((max(cfg.straight_m, _DS_M), 0.0))
        covered += arc + max(cfg.straight_m, _DS_M)
        i += 1
    return pieces


def _heading_function(pieces: list[tuple[float, float]], theta0: float):
    """Heading at arc lengths s: theta0 + sum_i k_i clip(s - start_i, 0, L_i), the exact
    integral of the piecewise-constant curvature, in time linear in len(s) + len(pieces).

    Summed in piece order like the plain loop over all pieces (so bit for bit the same):
    pieces wholly behind s add k_i L_i (a prefix sum, accumulated in the same order), those
    wholly ahead add zero; only the piece holding s and its two neighbours (where rounding
    of the piece starts can make a term partial) are evaluated per s. The plain loop
    clipped the whole s array once per piece: quadratic in the drive's length.
    """
    lengths = np.array([p[0] for p in pieces], dtype=np.float64)
    curv = np.array([p[1] for p in pieces], dtype=np.float64)
    starts = np.empty(len(pieces))
    prefix = np.empty(len(pieces) + 1)  # prefix[m] = theta0 + sum_{i < m} k_i L_i, in order
    start, acc = 0.0, theta0
    for i, (length_piece, k) in enumerate(pieces):
        starts[i] = start
        prefix[i] = acc
        acc += k * length_piece
        start += length_piece
    prefix[-1] = acc
    n = len(pieces)

    def heading(s_m: np.ndarray) -> np.ndarray:
        j = np.clip(np.searchsorted(starts, s_m, side="right") - 1, 0, n - 1)
        first = np.maximum(j - 1, 0)
        th = prefix[first].copy()
        for off in (-1, 0, 1):
            i = j + off
            ok = (i >= first) & (i < n)
            ii = i[ok]
            th[ok] += curv[ii] * np.clip(s_m[ok] - starts[ii], 0.0, lengths[ii])
        return th

    return heading


def make_motion(
    cfg: MotionConfig,
    rig: RigConfig,
    rng: np.random.Generator,
    before_s: float = 0.0,
    after_s: float = 0.0,
    margin_m: float = 0.0,
) -> Motion:
    """Build the drive; the path covers [-before_s, duration + after_s] plus margin_m each end.

    The margin is street the car never drives (what the camera sees ahead/behind).
    """
    v = cfg.speed_kmh / 3.6
    a = cfg.speed_variation
    omegas = 2 * math.pi / np.asarray(cfg.speed_periods_s, dtype=np.float64)
    phases = rng.uniform(0, 2 * math.pi, size=omegas.size)

    def dist(t: float) -> float:
        return float(_distance(np.asarray(t, dtype=np.float64), v, a, omegas, phases))

    if cfg.length_m is not None:
        length = cfg.length_m
        duration = brentq(lambda t: dist(t) - length, 0.0, length / (v * (1 - a)) + 1.0)
    else:
        duration = float(cfg.duration_s)
        length = dist(duration)
    s_lo = dist(-before_s) - 1.0 - margin_m
    s_hi = dist(duration + after_s) + 1.0 + margin_m
    pieces = _curvature_segments(cfg, s_hi)
    n_fwd = int(math.ceil(s_hi / _DS_M)) + 1
    s_fwd = np.arange(n_fwd) * _DS_M
    theta0 = math.radians(90.0 - cfg.heading_deg)

    heading = _heading_function(pieces, theta0)

    theta = heading(s_fwd)
    # midpoint heading per step: positions second-order accurate (error ~ ds^2 kappa^2)
    th_mid = heading(s_fwd[:-1] + 0.5 * _DS_M)
    xy = np.zeros((n_fwd, 2))
    xy[1:, 0] = np.cumsum(np.cos(th_mid) * _DS_M)
    xy[1:, 1] = np.cumsum(np.sin(th_mid) * _DS_M)
    # straight run-up before s = 0
    n_back = int(math.ceil(-s_lo / _DS_M)) if s_lo < 0 else 0
    s_back = -np.arange(n_back, 0, -1) * _DS_M
    xy_back = s_back[:, None] * np.array([math.cos(theta0), math.sin(theta0)])[None, :]
    s_grid = np.concatenate([s_back, s_fwd])
    xy_grid = np.vstack([xy_back, xy])
    th_grid = np.concatenate([np.full(n_back, theta0), theta])
    n_j = 4
    freqs = (1.0 / cfg.jitter_period_s) * rng.uniform(0.5, 2.0, size=n_j)
    j_phases = rng.uniform(0, 2 * math.pi, size=(2, n_j))
    amps = np.radians([cfg.jitter_pitch_deg, cfg.jitter_roll_deg])
    return Motion(
        s_grid_m=s_grid,
        xy_grid_m=xy_grid,
        heading_grid_rad=th_grid,
        speed_mps=v,
        speed_variation=a,
        speed_omegas_rad_s=omegas,
        speed_phases_rad=phases,
        duration_s=float(duration),
        length_m=float(length),
        mount_height_m=rig.mount_height_m,
        jitter_freqs_hz=freqs,
        jitter_phases_rad=j_phases,
        jitter_amps_rad=amps,
    )


def frame_count(duration_s: float, frame_rate_hz: float) -> int:
    """Frames of a drive: one at t = 0 and one every 1/rate up to the end."""
    n = int(math.floor(duration_s * frame_rate_hz + 1e-9)) + 1
    if n < 2:
        raise ConfigError(
            f"motion: a {duration_s:.3f} s drive at {frame_rate_hz} Hz gives {n} frame(s); "
            "expected at least 2"
        )
    return n


def relative_poses(poses_w: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses in the frame of the first: inv(P0) @ Pk (the VO's reference frame)."""
    return np.linalg.inv(poses_w[0])[None] @ poses_w
