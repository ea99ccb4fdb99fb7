"""Spatial alignment of the synchronised VO positions to the local GPS frame (METHOD §4).

All functions take positions already matched 1:1 at GPS times (VO interpolated at
``t - tau``) and return an `Alignment` ``p -> s R p + T``. The reference method
fits the rotation to the directions of the first N increments only (later ones
carry accumulated drift); Umeyama SE(3)/Sim(3) over all points and a yaw-only fit
are the alternatives users expect. Alignment never changes the Δs/Δφ metrics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from geovo.config import AlignConfig
from geovo.errors import AlignmentError

# Camera (x right, y down, z forward) -> level frame (x east, y north, z up) when the
# camera looks north: east = right, north = forward, up = -down.
CAMERA_TO_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# Increments shorter than this carry no direction.
_MIN_STEP_M = 1e-9
# All directions within this angle of one line: rank deficient, not only ill-conditioned.
_ZERO_RANK_RAD = 1e-9


@dataclass(frozen=True)
class Alignment:
    """p_gps ≈ scale * rotation @ p_vo + translation_m."""

    rotation: np.ndarray
    translation_m: np.ndarray
    scale: float = 1.0
    method: str = ""
    degenerate: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def rotation_deg(self) -> float:
        """Angle of the rotation R in degrees."""
        return float(np.degrees(Rotation.from_matrix(self.rotation).magnitude()))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (K,3) VO points into the GPS frame: s R p + T."""
        p = np.asarray(points, dtype=np.float64)
        return self.scale * p @ self.rotation.T + self.translation_m

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous form [[s R, T], [0, 1]]."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation_m
        return m


def _as_points(name: str, p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise AlignmentError(f"{name} positions must have shape (K, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        row = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
        raise AlignmentError(f"{name} positions contain NaN/inf at row {row}")
    return p


def _pair(vo_p_m, gps_p_m) -> tuple[np.ndarray, np.ndarray]:
    vo = _as_points("VO", vo_p_m)
    gps = _as_points("GPS", gps_p_m)
    if vo.shape != gps.shape:
        raise AlignmentError(
            f"VO and GPS positions must be matched 1:1, got {vo.shape[0]} and {gps.shape[0]}"
        )
    return vo, gps


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rotation R maximising sum <R src_i, dst_i> (rows are vectors)."""
    u, _, vt = np.linalg.svd(dst.T @ src)
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _angles_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between matching rows, atan2 form (accurate near 0 and pi)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))


def _max_off_line_deg(u: np.ndarray) -> float:
    """Largest angle between unit vectors u and their best common line (sign-free)."""
    w, v = np.linalg.eigh(u.T @ u)
    axis = v[:, -1]
    c = np.clip(np.abs(u @ axis), 0.0, 1.0)
    return float(np.degrees(np.max(np.arctan2(np.sqrt(np.maximum(0.0, 1 - c * c)), c))))


def align_first_n(
    vo_p_m: np.ndarray,
    gps_p_m: np.ndarray,
    n: int = 4,
    start: int = 0,
    collinear_threshold_deg: float = 3.0,
) -> Alignment:
    """Rotation from the directions of n increments starting at interval `start` (METHOD §4).

    R minimises sum angle(R Δp_vo, Δp_gps)^2 (least squares on a rotation vector,
    started from Kabsch on unit increments); T = p_gps(start) - R p_vo(start).
    Zero-length increments are skipped, so the window takes the next n usable ones.
    """
    vo, gps = _pair(vo_p_m, gps_p_m)
    if n < 1:
        raise AlignmentError(f"align n must be >= 1, got {n}")
    if start < 0 or vo.shape[0] < start + n + 1:
        raise AlignmentError(
            f"first-n alignment needs at least {start + n + 1} matched GPS fixes "
            f"(start interval {start} + {n} increments), got {vo.shape[0]}"
        )
    d_vo = np.diff(vo[start:], axis=0)
    d_gps = np.diff(gps[start:], axis=0)
    usable = np.flatnonzero(
        (np.linalg.norm(d_vo, axis=1) > _MIN_STEP_M) & (np.linalg.norm(d_gps, axis=1) > _MIN_STEP_M)
    )
    if usable.size < n:
        raise AlignmentError(
            f"first-n alignment needs {n} non-zero increments from interval {start}, "
            f"found {usable.size}"
        )
    used = usable[:n]
    a = d_vo[used] / np.linalg.norm(d_vo[used], axis=1, keepdims=True)
    b = d_gps[used] / np.linalg.norm(d_gps[used], axis=1, keepdims=True)
    last = start + int(used[-1])

    r0 = _kabsch(a, b)
    spread_deg = min(_max_off_line_deg(a), _max_off_line_deg(b))
    warnings: list[str] = []
    degenerate = spread_deg < collinear_threshold_deg
    if degenerate:
        warnings.append(
            f"align: intervals {start}..{last} are nearly straight (all increments within "
            f"{spread_deg:.2f} deg of one line, threshold {collinear_threshold_deg} deg): the "
            "rotation about the driving direction is not observable; choose another window "
            "(start interval) or a larger N (--align-n)"
        )
    if np.radians(spread_deg) < _ZERO_RANK_RAD:
        rot = r0
    else:
        def residuals(rv: np.ndarray) -> np.ndarray:
            return _angles_rad(a @ Rotation.from_rotvec(rv).as_matrix().T, b)

        # Levenberg-Marquardt needs at least as many residuals as the 3 unknowns.
        fit = least_squares(residuals, Rotation.from_matrix(r0).as_rotvec(),
                            method="lm" if n >= 3 else "trf", xtol=1e-15, ftol=1e-15,
                            gtol=1e-15)
        rot = Rotation.from_rotvec(fit.x).as_matrix()
        if np.sum(residuals(fit.x) ** 2) > np.sum(_angles_rad(a @ r0.T, b) ** 2):
            rot = r0
    t = gps[start] - rot @ vo[start]
    return Alignment(rot, t, 1.0, "first-n", degenerate, warnings)


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> Alignment:
    """Least-squares SE(3) (or Sim(3) with with_scale) mapping src onto dst (Umeyama 1991)."""
    x, y = _pair(src, dst)
    if x.shape[0] < 3:
        raise AlignmentError(f"Umeyama alignment needs at least 3 matched points, got {x.shape[0]}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sigma_x = np.sum(xc * xc) / x.shape[0]
    cov = yc.T @ xc / x.shape[0]
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise AlignmentError(
            "Umeyama alignment is degenerate: the matched points are (nearly) collinear"
        )
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[2, 2] = -1.0
    rot = u @ s @ vt
    c = float(np.trace(np.diag(d) @ s) / sigma_x) if with_scale else 1.0
    t = my - c * rot @ mx
    return Alignment(rot, t, c, "sim3" if with_scale else "se3")


def align_yaw(vo_p_m: np.ndarray, gps_p_m: np.ndarray) -> Alignment:
    """Level the camera frame (forward->north, right->east, down->-up), then fit yaw + T."""
    vo, gps = _pair(vo_p_m, gps_p_m)
    if vo.shape[0] < 2:
        raise AlignmentError(f"yaw alignment needs at least 2 matched points, got {vo.shape[0]}")
    q = vo @ CAMERA_TO_LEVEL.T
    qc = q - q.mean(axis=0)
    gc = gps - gps.mean(axis=0)
    sin_sum = np.sum(qc[:, 0] * gc[:, 1] - qc[:, 1] * gc[:, 0])
    cos_sum = np.sum(qc[:, 0] * gc[:, 0] + qc[:, 1] * gc[:, 1])
    warnings: list[str] = []
    degenerate = bool(np.hypot(sin_sum, cos_sum) < 1e-12)
    if degenerate:
        warnings.append("align: yaw is unobservable: the matched points do not move horizontally")
    yaw = float(np.arctan2(sin_sum, cos_sum))
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0, 0, 1.0]])
    rot = rz @ CAMERA_TO_LEVEL
    t = gps.mean(axis=0) - rot @ vo.mean(axis=0)
    return Alignment(rot, t, 1.0, "yaw", degenerate, warnings)


def align(
    method: Literal["first-n", "se3", "sim3", "yaw"],
    vo_p_m: np.ndarray,
    gps_p_m: np.ndarray,
    cfg: AlignConfig | None = None,
) -> Alignment:
    """Dispatch to the alignment named by `method` (cfg supplies the first-n window)."""
    cfg = cfg or AlignConfig()
    if method == "first-n":
        return align_first_n(vo_p_m, gps_p_m, cfg.n_intervals, cfg.start_interval,
                             cfg.collinear_threshold_deg)
    if method in ("se3", "sim3"):
        return umeyama(vo_p_m, gps_p_m, with_scale=method == "sim3")
    if method == "yaw":
        return align_yaw(vo_p_m, gps_p_m)
    raise AlignmentError(f"unknown alignment method {method!r}; expected first-n, se3, sim3 or yaw")
