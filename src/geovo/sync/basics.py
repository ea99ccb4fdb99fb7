"""Helpers of the offset search: interpolation, step lengths and turn angles, input checks."""

from __future__ import annotations

import numpy as np

from geovo.errors import SyncError

# Query times within this distance of the VO span still count as inside: the fast
# scan and the direct formula compute the same time in two float orders.
_TIME_TOL_S = 1e-9


def _interp(
    t_query_s: np.ndarray, t_s: np.ndarray, cols_m: np.ndarray, tol_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of (3, N) position columns: ((3, *Q) positions, inside mask).

    NaN outside [t0 - tol, tN + tol]. np.interp per axis (a binary search per
    query, like searchsorted: O((N + Q) log N)) on contiguous columns is ~4x faster
    than gathering (N, 3) rows with searchsorted indices.
    """
    tq = np.asarray(t_query_s, dtype=np.float64)
    inside = (tq >= t_s[0] - tol_s) & (tq <= t_s[-1] + tol_s)
    flat = tq.ravel()
    out = np.empty((3, flat.size))
    for axis in range(3):
        out[axis] = np.interp(flat, t_s, cols_m[axis])
    out = out.reshape((3,) + tq.shape)
    out[:, ~inside] = np.nan
    return out, inside


def _norm0(d: np.ndarray) -> np.ndarray:
    """Euclidean norm over axis 0 of (3, ...) columns."""
    return np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


def interpolate_positions(
    t_query_s: np.ndarray, t_s: np.ndarray, positions_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (Q,3) linearly interpolated at t_query_s and an inside mask (Q,).

    O((N + Q) log N) via searchsorted; NaN rows outside [t_s[0], t_s[-1]].
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    p = np.asarray(positions_m, dtype=np.float64)
    if t_s.shape[0] < 2:
        raise SyncError(f"need at least 2 timed positions to interpolate, got {t_s.shape[0]}")
    out, inside = _interp(t_query_s, t_s, np.ascontiguousarray(p.T), 0.0)
    return np.moveaxis(out, 0, -1).copy(), inside


def increments(p: np.ndarray) -> np.ndarray:
    """Displacements between consecutive positions, (K-1, 3)."""
    return np.diff(np.asarray(p, dtype=np.float64), axis=0)


def step_lengths_m(p: np.ndarray) -> np.ndarray:
    """Travelled distance per interval, ||Δp||, (K-1,)."""
    return np.linalg.norm(increments(p), axis=1)


def turn_angles_deg(p: np.ndarray) -> np.ndarray:
    """Angle between Δp(t) and Δp(t+1) in degrees, (K-2,); NaN if a step has zero length."""
    d = increments(p)
    a, b = d[:-1], d[1:]
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    denom = na * nb
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.einsum("ij,ij->i", a, b) / denom
    ang = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    ang[denom == 0] = np.nan
    return ang


def _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m):
    vo_t = np.asarray(vo_t_s, dtype=np.float64)
    vo_p = np.asarray(vo_p_m, dtype=np.float64)
    g_t = np.asarray(gps_t_s, dtype=np.float64)
    g_p = np.asarray(gps_p_m, dtype=np.float64)
    if vo_t.ndim != 1 or vo_p.shape != (vo_t.shape[0], 3):
        raise SyncError(
            f"VO times (N,) and positions (N,3) expected, got {vo_t.shape}, {vo_p.shape}"
        )
    if g_t.ndim != 1 or g_p.shape != (g_t.shape[0], 3):
        raise SyncError(
            f"GPS times (M,) and positions (M,3) expected, got {g_t.shape}, {g_p.shape}"
        )
    if vo_t.shape[0] < 2:
        raise SyncError(f"VO has {vo_t.shape[0]} poses; at least 2 are needed to synchronise")
    if g_t.shape[0] < 2:
        raise SyncError(f"GPS has {g_t.shape[0]} fixes; at least 2 are needed to synchronise")
    for name, t in (("VO", vo_t), ("GPS", g_t)):
        if not np.all(np.isfinite(t)):
            i = int(np.argmin(np.isfinite(t)))
            raise SyncError(f"{name} times contain NaN/inf at index {i}")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(bad[0])
            raise SyncError(
                f"{name} times must be strictly increasing; index {i + 1} has {float(t[i + 1])!r} "
                f"after {float(t[i])!r}"
            )
    for name, p in (("VO", vo_p), ("GPS", g_p)):
        if not np.all(np.isfinite(p)):
            row = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
            raise SyncError(f"{name} positions contain NaN/inf at index {row}")
    return vo_t, np.ascontiguousarray(vo_p.T), g_t, g_p



def _fmt_s(t_s: float) -> str:
    """Seconds for messages: microseconds at any clock magnitude, exponent beyond 1e12 s."""
    return f"{t_s:.6f}" if abs(t_s) < 1e12 else f"{t_s:.6g}"

