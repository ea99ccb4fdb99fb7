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
from scipy.linalg import solve_triangular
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
    window: tuple[int, int] | None = None  # first and last interval of the conditioned window
    stretch: tuple[int, int] | None = None  # first and last interval of the refinement fit
    rotation_ci_deg: float | None = None  # 95 % radius of the rotation error (auto)
    heading_ci_deg: float | None = None
    tilt_ci_deg: float | None = None
    # auto only: "window" (the stretch from the window was well conditioned), "grown" (the
    # stretch had to grow until it was) or "level-yaw" (it never was: levelled camera + yaw)
    auto_path: str | None = None

    @property
    def heading_deg(self) -> float:
        """Compass heading [deg, 0 = north, 90 = east] of the frame-0 camera's optical axis."""
        return heading_of(self.rotation)

    @property
    def tilt_deg(self) -> float:
        """Angle [deg] between the frame-0 camera's up axis (-y) and the GPS frame's up."""
        return tilt_of(self.rotation)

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


def heading_of(rotation: np.ndarray) -> float:
    """Compass heading [deg] of the camera z axis mapped by a VO -> ENU rotation."""
    z = np.asarray(rotation)[:, 2]
    return float(np.degrees(np.arctan2(z[0], z[1])) % 360.0)


def tilt_of(rotation: np.ndarray) -> float:
    """Angle [deg] between the camera's up axis (-y) mapped by the rotation and ENU up."""
    up = -np.asarray(rotation)[:, 1]
    return float(np.degrees(np.arccos(np.clip(up[2] / np.linalg.norm(up), -1.0, 1.0))))


def rotation_errors_deg(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """(total angle, heading difference, angle between up axes) of two VO -> ENU rotations."""
    total = float(np.degrees(Rotation.from_matrix(estimate.T @ truth).magnitude()))
    dh = (heading_of(estimate) - heading_of(truth) + 180.0) % 360.0 - 180.0
    ue, ut = -estimate[:, 1], -truth[:, 1]
    tilt = float(np.degrees(np.arccos(np.clip(ue @ ut, -1.0, 1.0))))
    return total, abs(dh), tilt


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


def umeyama_poses(src_poses: np.ndarray, dst_poses: np.ndarray, with_scale: bool) -> Alignment:
    """SE(3)/Sim(3) of whole poses: Umeyama on positions, or, where those lie on one line,
    the line's direction from the positions and the roll about it from the orientations.

    A straight drive leaves the rotation about its line unobservable from positions
    alone (`umeyama` refuses it); poses still carry it. The roll is the circular mean of
    the twist about the line of R_dst_i (R_line R_src_i)^T (swing-twist decomposition).
    """
    x, y = src_poses[:, :3, 3], dst_poses[:, :3, 3]
    try:
        return umeyama(x, y, with_scale)
    except AlignmentError:
        if x.shape[0] < 2:
            raise
    xc, yc = x - x.mean(axis=0), y - y.mean(axis=0)
    if np.linalg.norm(xc) < _MIN_STEP_M or np.linalg.norm(yc) < _MIN_STEP_M:
        # no line at all (standing still): the rotation is the mean relative orientation
        rel = dst_poses[:, :3, :3] @ np.transpose(src_poses[:, :3, :3], (0, 2, 1))
        rot = Rotation.from_matrix(rel).mean().as_matrix()
    else:
        u_src, u_dst = np.linalg.svd(xc)[2][0], np.linalg.svd(yc)[2][0]
        if (x[-1] - x[0]) @ u_src < 0:
            u_src = -u_src
        if (y[-1] - y[0]) @ u_dst < 0:
            u_dst = -u_dst
        r_line = _kabsch(u_src[None, :], u_dst[None, :])  # a rotation taking u_src to u_dst
        rel = dst_poses[:, :3, :3] @ np.transpose(r_line @ src_poses[:, :3, :3], (0, 2, 1))
        q = Rotation.from_matrix(rel).as_quat()  # (x, y, z, w)
        twist = 2.0 * np.arctan2(q[:, :3] @ u_dst, q[:, 3])
        roll = float(np.arctan2(np.mean(np.sin(twist)), np.mean(np.cos(twist))))
        rot = Rotation.from_rotvec(roll * u_dst).as_matrix() @ r_line
    rx = xc @ rot.T
    c = float(np.sum(rx * yc) / np.sum(xc * xc)) if with_scale and np.sum(xc * xc) > 0 else 1.0
    t = y.mean(axis=0) - c * rot @ x.mean(axis=0)
    return Alignment(rot, t, c, "sim3" if with_scale else "se3", degenerate=True, warnings=[
        "align: the positions lie on one line; the rotation about it comes from the poses' "
        "orientations"])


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
    method: Literal["auto", "first-n", "se3", "sim3", "yaw"],
    vo_p_m: np.ndarray,
    gps_p_m: np.ndarray,
    cfg: AlignConfig | None = None,
    **auto_inputs,
) -> Alignment:
    """Dispatch to the alignment named by `method` (cfg supplies the first-n window).

    auto_inputs (t_s, sigma_rel, low_speed_threshold_m) go to `align_auto`.
    """
    cfg = cfg or AlignConfig()
    if method == "auto":
        return align_auto(vo_p_m, gps_p_m, cfg=cfg, **auto_inputs)
    if method == "first-n":
        return align_first_n(vo_p_m, gps_p_m, cfg.n_intervals, cfg.start_interval,
                             cfg.collinear_threshold_deg)
    if method in ("se3", "sim3"):
        return umeyama(vo_p_m, gps_p_m, with_scale=method == "sim3")
    if method == "yaw":
        return align_yaw(vo_p_m, gps_p_m)
    raise AlignmentError(f"unknown alignment method {method!r}; expected auto, first-n, se3, sim3 "
                         "or yaw")


# ----------------------------------------------------------------- auto alignment
#
# Why (METHOD §8): four 1 s increments at the start of a drive are a few metres
# long, so consumer GPS height noise decides the pitch of R, and a straight start
# leaves the roll about the driving direction unobservable. `align_auto` therefore
# (1) finds the first window that is well conditioned on its own (it turns, it is
# long enough, it is driven above the low-speed threshold), and (2) refines R and
# T on the *positions* of a longer stretch from that window's start: positions
# rather than 1 s increments, because the slowly wandering GPS bias is then mostly
# absorbed by T and the lever of the fit is the stretch length, not 1 s of travel.
# Residuals are divided by each fix's sigma (HDOP-scaled) and the vertical by the
# vertical factor, under a Huber loss (outlier fixes lose their pull). The stretch
# trades GPS noise (rotation error ~ sigma / L) against VO drift (grows ~ L): the
# default 300 m suits VO drift of a few percent; set `refine_distance_m` longer for
# a good VO, shorter for a poor one.
#
# Uncertainty: a parametric bootstrap. The residuals cannot show the part of the
# GPS bias that looks like a rotation (the fit absorbed it), so a residual
# bootstrap under-covers; instead each replicate adds the METHOD §8 error model
# (Gauss-Markov bias sigma_b, tau_b plus white sigma_w, vertical x factor, scaled
# by HDOP) to the fitted track and refits. sigma_b and sigma_w are the configured
# values or what the residuals show, whichever is larger, so VO drift widens the
# interval too. align_rotation_ci_deg is the 95 % quantile of the replicate
# rotation angles about the estimate (a radius: the truth is inside when the
# rotation between truth and estimate is smaller).

_CONSISTENT_RATIO = 1.25  # whole-overlap residual RMS within this x the GPS model: no drift seen
_HUBER_SCALE = 2.0  # residuals in sigma units beyond this get linear (Huber) weight
_CI_LEVEL = 0.95
_BOOT_MAX_FIXES = 2000
_GLS_MAX_FIXES = 2000  # the GLS whitener is a dense K x K triangle (32 MB at 2000)
_X_SCALE = np.array([1e-2, 1e-2, 1e-2, 1.0, 1.0, 1.0])  # rotation vector [rad], T [m]


def _forward_fill(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Values at valid positions carried forward over invalid ones (back-filled at the start)."""
    idx = np.where(valid, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = x[idx]
    first = int(np.argmax(valid))
    out[:first] = x[first]
    return out


def find_window(
    gps_p_m: np.ndarray,
    valid: np.ndarray,
    min_heading_change_deg: float,
    min_distance_m: float,
    max_intervals: int,
) -> tuple[int, int] | None:
    """First interval window [i, j] that turns, is long enough and is driven (valid).

    Intervals are GPS increments; `valid` marks those above the low-speed threshold.
    The heading range is taken over the valid intervals' horizontal GPS directions
    (unwrapped). The first start i whose max_intervals-long window qualifies wins;
    j is then the shortest end that still qualifies. None when no window does.
    """
    d = np.diff(np.asarray(gps_p_m, dtype=np.float64), axis=0)
    n = d.shape[0]
    valid = np.asarray(valid, dtype=bool) & (np.hypot(d[:, 0], d[:, 1]) > _MIN_STEP_M)
    if np.count_nonzero(valid) < 3:
        return None
    head = np.zeros(n)
    head[valid] = np.unwrap(np.arctan2(d[valid, 0], d[valid, 1]))
    head = _forward_fill(head, valid)
    dist = np.where(valid, np.linalg.norm(d, axis=1), 0.0)
    cum_d = np.concatenate([[0.0], np.cumsum(dist)])
    cum_n = np.concatenate([[0], np.cumsum(valid)])
    w = min(max_intervals, n)
    pad = np.concatenate([head, np.full(w - 1, head[-1])])
    view = np.lib.stride_tricks.sliding_window_view(pad, w)
    rng = np.degrees(view.max(axis=1) - view.min(axis=1))
    end = np.minimum(np.arange(n) + w, n)
    ok = (valid & (rng >= min_heading_change_deg) & (cum_d[end] - cum_d[:n] >= min_distance_m)
          & (cum_n[end] - cum_n[:n] >= 3))
    if not ok.any():
        return None
    i = int(np.argmax(ok))
    h = head[i:end[i]]
    run_rng = np.degrees(np.maximum.accumulate(h) - np.minimum.accumulate(h))
    run_d = cum_d[i + 1:end[i] + 1] - cum_d[i]
    run_n = cum_n[i + 1:end[i] + 1] - cum_n[i]
    good = (run_rng >= min_heading_change_deg) & (run_d >= min_distance_m) & (run_n >= 3)
    return i, i + int(np.argmax(good))


def _whitener(t_s: np.ndarray, rel: np.ndarray, cfg: AlignConfig):
    """e (..., K, 3) -> residuals in units of the GPS error model (see the section comment).

    "white": each fix divided by its sigma (gps_sigma_m x sigma_rel), heights by the vertical
    factor too. "gauss-markov": generalised least squares with the METHOD §8 covariance per
    axis, sigma_b^2 exp(-|t_i - t_j| / tau_b) + diag(sigma_w^2 rel_i^2 + max(rel_i^2 - 1, 0)
    sigma_b^2), whitened by the inverse Cholesky factor: a fix worse than the median
    (rel > 1: multipath, a bad HDOP) gets an error of its own on top of the shared bias, not
    a larger copy of the bias (which would tie it to its good neighbours); a better one has
    less white noise. Above _GLS_MAX_FIXES fixes the white form.
    """
    vf = np.array([1.0, 1.0, 1.0 / cfg.vertical_factor])
    k = t_s.shape[0]
    if cfg.gps_error_model == "white" or k > _GLS_MAX_FIXES:
        inv = vf[None, :] / (cfg.gps_sigma_m * rel)[:, None]
        return lambda e: e * inv
    sb2, sw2 = cfg.gps_sigma_m ** 2, cfg.gps_white_sigma_m ** 2
    cov = sb2 * np.exp(-np.abs(t_s[:, None] - t_s[None, :]) / cfg.gps_bias_tau_s)
    cov[np.diag_indices(k)] += sw2 * rel ** 2 + np.maximum(rel ** 2 - 1.0, 0.0) * sb2
    w = solve_triangular(np.linalg.cholesky(cov), np.eye(k), lower=True)  # L^-1
    return lambda e: np.einsum("ij,...jk->...ik", w, e) * vf


def _fit_positions(vo: np.ndarray, gps: np.ndarray, whiten, r0: np.ndarray,
                   t0: np.ndarray, loss: str = "huber") -> tuple[np.ndarray, np.ndarray]:
    """R, T minimising a robust sum of the whitened residuals R p + T - g (see above)."""
    def residuals(x: np.ndarray) -> np.ndarray:
        rot = Rotation.from_rotvec(x[:3]).as_matrix() @ r0
        return whiten(vo @ rot.T + x[3:] - gps).ravel()

    fit = least_squares(residuals, np.concatenate([np.zeros(3), t0]), loss=loss,
                        f_scale=_HUBER_SCALE, method="trf", x_scale=_X_SCALE)
    return Rotation.from_rotvec(fit.x[:3]).as_matrix() @ r0, fit.x[3:]


def _gm_replicates(t_s: np.ndarray, n_rep: int, sigma_b: float, tau_s: float,
                   rng: np.random.Generator) -> np.ndarray:
    """(n_rep, K, 3) stationary Gauss-Markov samples (METHOD §8), vectorised over replicates."""
    k = t_s.shape[0]
    out = np.empty((n_rep, k, 3))
    w = rng.standard_normal((n_rep, k, 3))
    out[:, 0] = sigma_b * w[:, 0]
    phi = np.exp(-np.diff(t_s) / tau_s)
    q = sigma_b * np.sqrt(1.0 - phi * phi)
    for i in range(1, k):  # a recursion in time; each step is vectorised over replicates
        out[:, i] = phi[i - 1] * out[:, i - 1] + q[i - 1] * w[:, i]
    return out


def _linear_bootstrap(p, rot, trans, g, whiten, err):
    """Rotation, heading and tilt deviations [deg] of the refit for each error replicate.

    One Gauss-Newton step from the estimate with the Huber (IRLS) weights held at the
    solution: delta = (J'WJ)^-1 J'W D e_b, J_k = D_k [-[R p_k]x, I] for a left rotation
    vector. Exact for the weighted linear problem, and 10^3 replicates cost one product.
    """
    q = p @ rot.T
    n = q.shape[0]
    jac = np.zeros((n, 3, 6))
    # -[q]x: d(exp([d]x) q)/dd at d = 0
    jac[:, 0, 1], jac[:, 0, 2] = q[:, 2], -q[:, 1]
    jac[:, 1, 0], jac[:, 1, 2] = -q[:, 2], q[:, 0]
    jac[:, 2, 0], jac[:, 2, 1] = q[:, 1], -q[:, 0]
    jac[:, :, 3:] = np.eye(3)[None]
    jac = np.moveaxis(whiten(np.moveaxis(jac, 2, 0)), 0, 2)
    r = np.abs(whiten(q + trans - g))
    w = np.where(r <= _HUBER_SCALE, 1.0, _HUBER_SCALE / np.maximum(r, 1e-300))
    jw = (jac * w[:, :, None]).reshape(3 * n, 6)
    normal = jw.T @ jac.reshape(3 * n, 6)
    rhs = whiten(err).reshape(err.shape[0], 3 * n) @ jw  # (B, 6)
    if np.linalg.cond(normal) > 1e12:
        # a straight stretch: the rotation about the driving direction is not observable
        full = np.full(err.shape[0], 180.0)
        return full, full, full
    delta = np.linalg.solve(normal, rhs.T).T
    rv = Rotation.from_rotvec(delta[:, :3])
    rb = rv.as_matrix() @ rot
    ang = np.degrees(rv.magnitude())
    z_b, z = rb[:, :, 2], rot[:, 2]
    dhead = np.abs((np.degrees(np.arctan2(z_b[:, 0], z_b[:, 1]) - np.arctan2(z[0], z[1]))
                    + 180.0) % 360.0 - 180.0)
    dtilt = np.degrees(np.arccos(np.clip(rb[:, :, 1] @ rot[:, 1], -1.0, 1.0)))
    return ang, dhead, dtilt


def _rms(e: np.ndarray) -> float:
    """RMS length of (K, 3) residuals."""
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def _expected_rms_m(cfg: AlignConfig) -> float:
    """RMS 3-D length of a median-quality fix's error under the configured GPS model:
    sqrt((2 + vf^2) (sigma_b^2 + sigma_w^2)) (bias and white per axis, vertical x vf)."""
    return float(np.sqrt((2.0 + cfg.vertical_factor ** 2)
                         * (cfg.gps_sigma_m ** 2 + cfg.gps_white_sigma_m ** 2)))


def _robust_sigma(x: np.ndarray) -> float:
    """Normal-consistent MAD of x (0 for fewer than 2 values)."""
    if x.size < 2:
        return 0.0
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def _fit_stretch(vo, gps, t, rel, i0: int, e: int, r0: np.ndarray, cfg: AlignConfig,
                 rng: np.random.Generator):
    """Robust fit over fixes i0..e and its parametric bootstrap: R, T and the 95 % radii
    [deg] of the rotation, its heading and its tilt (see the section comment)."""
    stretch = slice(i0, e + 1)
    p, g = vo[stretch], gps[stretch]
    rot, trans = _fit_positions(p, g, _whitener(t[stretch], rel[stretch], cfg), r0,
                                np.mean(g - p @ r0.T, axis=0))
    res = g - (p @ rot.T + trans)
    white = max(cfg.gps_white_sigma_m,
                _robust_sigma(np.diff(res[:, :2], axis=0).ravel()) / np.sqrt(2.0))
    bias = max(cfg.gps_sigma_m, float(np.sqrt(np.mean(res[:, :2] ** 2))))
    n_rep = cfg.bootstrap_samples
    # long stretches: the bootstrap runs on evenly spaced fixes (fewer fixes = a wider,
    # i.e. conservative, interval) so memory stays ~n_rep x _BOOT_MAX_FIXES x 3
    sub = np.unique(np.linspace(0, p.shape[0] - 1, min(p.shape[0], _BOOT_MAX_FIXES)).astype(int))
    rel_s, t_s_sub = rel[stretch][sub], t[stretch][sub]
    scale = np.array([1.0, 1.0, cfg.vertical_factor])[None, None, :] * rel_s[None, :, None]
    err = (_gm_replicates(t_s_sub, n_rep, bias, cfg.gps_bias_tau_s, rng)
           + white * rng.standard_normal((n_rep, sub.size, 3))) * scale
    ang, dhead, dtilt = _linear_bootstrap(p[sub], rot, trans, g[sub],
                                          _whitener(t_s_sub, rel_s, cfg), err)
    ci, ci_h, ci_t = (float(np.quantile(x, _CI_LEVEL)) for x in (ang, dhead, dtilt))
    return rot, trans, ci, ci_h, ci_t


def align_auto(
    vo_p_m: np.ndarray,
    gps_p_m: np.ndarray,
    t_s: np.ndarray | None = None,
    sigma_rel: np.ndarray | None = None,
    low_speed_threshold_m: float = 1.0,
    cfg: AlignConfig | None = None,
    seed: int = 0,
) -> Alignment:
    """Well-conditioned window, then a robust weighted position fit over a stretch (see above).

    t_s: GPS times of the matched fixes (for the bias correlation of the CI; default
    1 Hz). sigma_rel: per-fix error relative to the median (HDOP / median HDOP);
    NaN or None = 1.
    """
    cfg = cfg or AlignConfig()
    vo, gps = _pair(vo_p_m, gps_p_m)
    k = vo.shape[0]
    if k < 3:
        raise AlignmentError(f"auto alignment needs at least 3 matched GPS fixes, got {k}")
    t = np.arange(k, dtype=np.float64) if t_s is None else np.asarray(t_s, dtype=np.float64)
    rel = np.ones(k) if sigma_rel is None else np.asarray(sigma_rel, dtype=np.float64)
    rel = np.where(np.isfinite(rel) & (rel > 0), rel, 1.0)
    warnings: list[str] = []
    d_gps = np.diff(gps, axis=0)
    d_vo = np.diff(vo, axis=0)
    valid = ((np.linalg.norm(d_gps, axis=1) >= max(low_speed_threshold_m, _MIN_STEP_M))
             & (np.linalg.norm(d_vo, axis=1) > _MIN_STEP_M))
    window = find_window(gps, valid, cfg.window_heading_change_deg, cfg.window_distance_m,
                         cfg.window_max_intervals)
    degenerate = False
    if window is None:
        window = (0, k - 2)
        use = valid if valid.any() else np.ones(k - 1, dtype=bool)
        # like first-n: the less noisy of the two tracks decides whether it is one line
        spread = min(_max_off_line_deg(x[use] / np.maximum(
            np.linalg.norm(x[use], axis=1, keepdims=True), _MIN_STEP_M)) for x in (d_vo, d_gps))
        degenerate = spread < cfg.collinear_threshold_deg
        warnings.append(
            f"align: no well-conditioned window (a turn of {cfg.window_heading_change_deg:g} deg "
            f"within {cfg.window_max_intervals} intervals and {cfg.window_distance_m:g} m above "
            f"the low-speed threshold); fitted over the whole overlap, the rotation about the "
            "driving direction may be poorly determined"
        )
    i0, j0 = window
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(d_gps, axis=1))])

    def stretch_end(distance_m: float | None) -> int:
        """e: the first fix that reaches distance_m of GPS travel from i0 (None: the last)."""
        e = k - 1
        if distance_m is not None:
            far = np.flatnonzero(cum - cum[i0] >= distance_m)
            if far.size:
                e = int(far[0])
        return max(e, j0 + 1)

    # initial rotation: Kabsch on the window's valid increments (length-weighted)
    sel = np.arange(i0, j0 + 1)
    sel = sel[valid[sel]] if valid[sel].sum() >= 2 else sel
    r0 = _kabsch(d_vo[sel], d_gps[sel])
    rng = np.random.default_rng(seed)
    bound = cfg.max_rotation_ci_deg

    # Conditioning is judged on every degree of freedom the fit has: the rotation radius
    # and its tilt part must be below the bound, and the rotation's lever over the whole
    # overlap (radius x RMS distance of all fixes from the stretch's centroid: what a
    # rotation error does to the APE far from the stretch) below 2 gps_sigma_m (the radius
    # is ~2 sigma, so ~1 GPS sigma of APE). Otherwise the stretch grows (its distance
    # doubled, at last the whole overlap) until both hold.
    e = stretch_end(cfg.refine_distance_m)
    start, path = i0, "window"
    while True:
        fit = _fit_stretch(vo, gps, t, rel, start, e, r0, cfg, rng)
        rot, trans, ci, ci_h, ci_t = fit
        centre = gps[start:e + 1].mean(axis=0)
        lever_m = np.radians(ci) * float(np.sqrt(np.mean(np.sum((gps - centre) ** 2, axis=1))))
        if ((max(ci, ci_t) <= bound and lever_m <= 2.0 * cfg.gps_sigma_m)
                or (start == 0 and e == k - 1)):
            break
        dist = float(cum[e] - cum[start])
        e = stretch_end(2.0 * max(dist, cfg.window_distance_m))
        if e == k - 1:
            start = 0  # the last try is the whole overlap
        path = "grown"
    # A stretch that had to grow stops at the first length that is conditioned, often part of
    # a long drive; the rest of it is then extrapolated, and the GPS bias over the part is
    # averaged less than over the whole (a 30-minute drive with a near-perfect VO: APE against
    # the truth 1.9x se3's). When the VO agrees with the GPS over the whole overlap to within
    # the GPS's own error (no drift to avoid), the whole overlap is the better stretch.
    if path == "grown" and not (start == 0 and e == k - 1):
        whole = _fit_stretch(vo, gps, t, rel, 0, k - 1, r0, cfg, rng)
        if _rms((vo @ whole[0].T + whole[1] - gps) / rel[:, None]) <= (
                _CONSISTENT_RATIO * _expected_rms_m(cfg)):
            rot, trans, ci, ci_h, ci_t = whole
            start, e = 0, k - 1
            centre = gps.mean(axis=0)
            lever_m = np.radians(ci) * float(np.sqrt(np.mean(np.sum((gps - centre) ** 2,
                                                                    axis=1))))
    lev = align_yaw(vo, gps) if max(ci, ci_t) > bound else None
    # level + yaw only where the data agree with a level camera frame (its APE within 1.25x
    # of the whole-overlap fit's); a VO in another frame keeps the fit and its warning
    if lev is not None and _rms(lev.apply(vo) - gps) > 1.25 * _rms(vo @ rot.T + trans - gps):
        warnings.append(
            f"align: the rotation stays poorly conditioned: its 95 % uncertainty is {ci:.1f} deg "
            f"(> {bound:g} deg; heading {ci_h:.1f}, tilt {ci_t:.1f}) even over the whole "
            "overlap, and a levelled camera does not fit; absolute errors and figures are "
            "unreliable; try a drive with a turn"
        )
        lev = None
    if lev is not None:
        warnings.append(
            f"align: the rotation stays poorly conditioned: its 95 % uncertainty is {ci:.1f} deg "
            f"(> {bound:g} deg; heading {ci_h:.1f}, tilt {ci_t:.1f}) even over the whole "
            "overlap; auto fell back to a levelled camera and a yaw fit (as --align yaw); "
            "absolute errors assume the camera's frame 0 was level"
        )
        return Alignment(lev.rotation, lev.translation_m, 1.0, "auto", degenerate or lev.degenerate,
                         warnings + lev.warnings, window=(i0, j0), stretch=(0, k - 2),
                         rotation_ci_deg=ci, heading_ci_deg=ci_h, tilt_ci_deg=ci_t,
                         auto_path="level-yaw")
    if path == "grown":
        warnings.append(
            f"align: the stretch from the window was poorly conditioned for the whole track; "
            f"it grew to intervals {start}..{e - 1}, where the rotation's 95 % uncertainty is "
            f"{ci:.2f} deg (tilt {ci_t:.2f}, lever {lever_m:.2f} m over the track)"
        )
    i0 = start
    return Alignment(rot, trans, 1.0, "auto", degenerate, warnings, window=window,
                     stretch=(i0, e - 1), rotation_ci_deg=ci, heading_ci_deg=ci_h,
                     tilt_ci_deg=ci_t, auto_path=path)
