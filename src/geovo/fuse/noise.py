"""Noise models of the fusion graph (METHOD §8, §9): VO steps, GPS fixes, the GPS bias chain.

VO: per key-frame step, sigma_t = a_t |dp| + c_t per axis [m] (the forward axis,
camera z, may have its own a_t: the Δs residuals estimate that one) and
sigma_r = a_r |dtheta| + c_r per axis [deg]. GPS: white noise per fix from its
own accuracy (accuracy_m), else HDOP x UERE, the vertical scaled; plus a
first-order Gauss-Markov bias b_{j+1} = phi b_j + w, phi = exp(-dt/tau),
w ~ N(0, sigma_b^2 (1 - phi^2)) per axis. Pure numpy: no gtsam here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from geovo.config import FuseConfig
from geovo.types import GpsTrack


@dataclass(frozen=True)
class VoNoise:
    """sigma_t = a_t |dp| + c_t [m], sigma_r = a_r |dtheta| + c_r [deg], per axis."""

    a_t: float
    c_t_m: float
    a_r: float
    c_r_deg: float
    source: str = "config"  # "config" or "estimated" (a_t_forward from the Δs residuals)
    a_t_forward: float | None = None  # the forward axis's a_t (camera z); None: a_t

    def sigmas(self, step_m: np.ndarray, step_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sigma_t (N, 3) [m] on the camera axes x, y, z, sigma_r (N,) [rad]) per step."""
        step = np.asarray(step_m, float)
        a = np.array([self.a_t, self.a_t, self.a_t if self.a_t_forward is None
                      else self.a_t_forward])
        st = step[:, None] * a[None] + self.c_t_m
        sr = np.radians(self.a_r * np.asarray(step_deg, float) + self.c_r_deg)
        return st, sr

    def to_dict(self) -> dict:
        fwd = self.a_t if self.a_t_forward is None else self.a_t_forward
        return {"a_t_m_per_m": self.a_t, "a_t_forward_m_per_m": fwd, "c_t_m": self.c_t_m,
                "a_r_deg_per_deg": self.a_r, "c_r_deg": self.c_r_deg, "source": self.source}


@dataclass(frozen=True)
class BiasModel:
    """The GPS bias chain: sigma per horizontal axis, correlation time, vertical factor."""

    sigma_m: float
    tau_s: float
    vertical_factor: float

    @property
    def axis_sigma_m(self) -> np.ndarray:
        return self.sigma_m * np.array([1.0, 1.0, self.vertical_factor])

    def step(self, dt_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(phi, sigma of w per axis (n, 3)) of each step dt."""
        phi = np.exp(-np.asarray(dt_s, float) / self.tau_s)
        q = np.sqrt(np.maximum(1.0 - phi * phi, 1e-12))[:, None] * self.axis_sigma_m[None]
        return phi, q

    def to_dict(self) -> dict:
        return {"sigma_m": self.sigma_m, "tau_s": self.tau_s,
                "vertical_factor": self.vertical_factor}


def fix_sigmas_m(gps: GpsTrack, cfg: FuseConfig) -> np.ndarray:
    """(M, 3) white sigma per fix and axis (E, N, U): accuracy_m, else HDOP x UERE."""
    if cfg.gps_sigma_m is not None:
        h = np.full(len(gps), cfg.gps_sigma_m)
    else:
        h = np.where(np.isfinite(gps.accuracy_m), gps.accuracy_m, gps.hdop * cfg.gps_uere_m)
        h = np.where(np.isfinite(h) & (h > 0), h, cfg.gps_uere_m)  # neither known: HDOP 1
    return h[:, None] * np.array([1.0, 1.0, cfg.gps_vertical_factor])[None]


def bad_fixes(gps: GpsTrack, cfg: FuseConfig) -> tuple[np.ndarray, dict[str, int]]:
    """(mask of fixes to leave out, count per reason): no fix, huge HDOP or accuracy."""
    no_fix = ~(np.isfinite(gps.lat_deg) & np.isfinite(gps.lon_deg))
    hdop = np.isfinite(gps.hdop) & (gps.hdop > cfg.max_hdop)
    acc = np.isfinite(gps.accuracy_m) & (gps.accuracy_m > cfg.max_accuracy_m)
    counts = {"no_fix": int(no_fix.sum()), "hdop": int((hdop & ~no_fix).sum()),
              "accuracy": int((acc & ~no_fix & ~hdop).sum())}
    return no_fix | hdop | acc, counts


def estimate_vo_noise(ds_vo_m: np.ndarray, ds_gps_m: np.ndarray, steps_per_interval: float,
                      gps_sigma_m: float, bias: BiasModel, dt_s: float,
                      cfg: FuseConfig) -> tuple[VoNoise, str | None]:
    """a_t from the Δs residuals of the GPS intervals (METHOD §3), c_t and rotation from cfg.

    Var(Δs_vo - Δs_gps) = n (a_t d + c_t)^2 + Var(Δs_gps), n key-frame steps of length d
    per interval; the GPS share along the track is 2 sigma_w^2 + 2 sigma_b^2 (1 - phi).
    The residual variance is a robust mean square about zero, (1.4826 median |r|)^2: a VO
    scale error (the residuals' mean) is VO error too, unless cfg.estimate_scale: then the
    scale state absorbs it and the residuals are taken after the ratio of the total
    distances, sum Δs_gps / sum Δs_vo, has scaled the VO's. When
    the VO's share is not above twice the standard error of that variance, the GPS hides
    it: the config's a_t is kept and the reason returned.
    """
    base = VoNoise(cfg.vo_sigma_t_per_m, cfg.vo_sigma_t_m, cfg.vo_sigma_r_per_deg,
                   cfg.vo_sigma_r_deg)
    ds_vo_m = np.asarray(ds_vo_m, float)
    r = ds_vo_m - np.asarray(ds_gps_m, float)
    ok = np.isfinite(r)
    if cfg.estimate_scale and ok.any() and np.sum(ds_vo_m[ok]) > 0:
        ratio = float(np.sum(np.asarray(ds_gps_m, float)[ok]) / np.sum(ds_vo_m[ok]))
        ds_vo_m = ds_vo_m * ratio
        r = ds_vo_m - np.asarray(ds_gps_m, float)
    r = r[ok]
    if r.size < 20:
        return base, f"only {r.size} GPS intervals to estimate the VO noise from (need 20)"
    var = (1.4826 * float(np.median(np.abs(r)))) ** 2
    phi = math.exp(-dt_s / bias.tau_s) if bias.sigma_m > 0 else 1.0
    var_gps = 2.0 * gps_sigma_m**2 + 2.0 * bias.sigma_m**2 * (1.0 - phi)
    var_vo = var - var_gps
    se = var * math.sqrt(2.0 / r.size) * 1.36  # the MAD's variance is ~1.36x the SD's
    n = max(steps_per_interval, 1.0)
    d = float(np.nanmedian(np.asarray(ds_vo_m, float)[ok])) / n
    if var_vo <= 2.0 * se or d <= 0:
        return base, (f"the VO noise is hidden by the GPS's: Δs residual variance "
                      f"{var:.3g} m^2, GPS model share {var_gps:.3g} m^2 (+-{se:.2g}); the "
                      "configured VO noise is used")
    a_t = max((math.sqrt(var_vo / n) - cfg.vo_sigma_t_m) / d, 0.0)
    # Δs is the distance along the track: it measures the forward axis's noise; the
    # lateral axes keep the config's (a VO's scale errors are along the track)
    return VoNoise(cfg.vo_sigma_t_per_m, cfg.vo_sigma_t_m, cfg.vo_sigma_r_per_deg,
                   cfg.vo_sigma_r_deg, "estimated", a_t_forward=a_t), None
