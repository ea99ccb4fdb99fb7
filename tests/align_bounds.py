"""The width a 95 % rotation interval must have under a GPS error model (for the tests).

Independent of geovo.align's bootstrap: the linearised rigid fit g = R q + T + e, small
rotation delta about the fitted points q (d(R q) = -[q]x delta), with the error model's
covariance per axis written out (Gauss-Markov bias sigma_b, tau + white sigma_w, heights
x vertical factor, per-fix scale rel), gives the covariance C of delta: GLS (J' S^-1 J)^-1
or, for the white-weighted fit, the sandwich A^-1 J'W S W J A^-1. For a Gaussian delta the
95 % quantile of |delta| lies between sqrt(chi2_1) and sqrt(chi2_3) times sqrt(lambda_max(C)).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2


def rotation_ci_bounds_deg(q: np.ndarray, t_s: np.ndarray, sigma_b_m: float, tau_s: float,
                           sigma_w_m: float, vertical_factor: float, gls: bool,
                           rel: np.ndarray | None = None) -> tuple[float, float]:
    """(lower, upper) bound of the 95 % radius of the rotation error [deg]."""
    k = q.shape[0]
    rel = np.ones(k) if rel is None else np.asarray(rel, float)
    jac = np.zeros((3, k, 6))  # axis, fix, (rotation vector, translation)
    x, y, z = q.T
    jac[0, :, 1], jac[0, :, 2] = z, -y
    jac[1, :, 0], jac[1, :, 2] = -z, x
    jac[2, :, 0], jac[2, :, 1] = y, -x
    for a in range(3):
        jac[a, :, 3 + a] = 1.0
    base = sigma_b_m**2 * np.exp(-np.abs(t_s[:, None] - t_s[None, :]) / tau_s)
    base = (base + sigma_w_m**2 * np.eye(k)) * np.outer(rel, rel)
    info, middle = np.zeros((6, 6)), np.zeros((6, 6))
    for a, vf in enumerate((1.0, 1.0, vertical_factor)):
        cov_a, ja = vf**2 * base, jac[a]
        if gls:
            info += ja.T @ np.linalg.solve(cov_a, ja)
        else:
            jw = ja / ((vf * rel) ** 2)[:, None]
            info += ja.T @ jw
            middle += jw.T @ cov_a @ jw
    inv = np.linalg.inv(info)
    cov = inv if gls else inv @ middle @ inv
    lam = float(np.linalg.eigvalsh(cov[:3, :3]).max())
    return (float(np.degrees(np.sqrt(chi2.ppf(0.95, 1) * lam))),
            float(np.degrees(np.sqrt(chi2.ppf(0.95, 3) * lam))))
