"""The GPS error model shared by the simulator and `geovo gps degrade` (METHOD §8).

Per axis (E, N, U): a first-order Gauss-Markov bias
``b_k = b_{k-1} exp(-dt_k / tau) + w_k``, ``w_k ~ N(0, sigma_b^2 (1 - exp(-2 dt_k / tau)))``,
started from its stationary distribution, plus white noise of sigma_w. The
vertical axis is scaled by a factor (consumer GPS heights are ~1.5x worse than
horizontal positions). Irregular sample times are fine: each step uses its own dt.
"""

from __future__ import annotations

import numpy as np


def gauss_markov(t_s: np.ndarray, tau_s: float, sigma: float,
                 rng: np.random.Generator) -> np.ndarray:
    """Stationary first-order Gauss-Markov samples at times t_s (variance sigma^2)."""
    t = np.asarray(t_s, dtype=float)
    n = t.size
    out = np.empty(n)
    if n == 0:
        return out
    w = rng.standard_normal(n)
    out[0] = sigma * w[0]
    if n > 1:
        phi = np.exp(-np.diff(t) / tau_s)
        q = sigma * np.sqrt(1.0 - phi * phi)
        for i in range(1, n):  # a recursion over ~10^3 fixes: a plain loop is clearest
            out[i] = phi[i - 1] * out[i - 1] + q[i - 1] * w[i]
    return out


def gps_error_enu(
    t_s: np.ndarray,
    bias_sigma_m: float,
    bias_tau_s: float,
    white_sigma_m: float,
    vertical_factor: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """(N, 3) E, N, U error: Gauss-Markov bias plus white noise per axis, U scaled."""
    t = np.asarray(t_s, dtype=float)
    scale = np.array([1.0, 1.0, vertical_factor])
    bias = np.column_stack([gauss_markov(t, bias_tau_s, bias_sigma_m, rng) for _ in range(3)])
    white = white_sigma_m * rng.standard_normal((t.size, 3))
    return (bias + white) * scale
