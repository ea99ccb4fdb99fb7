"""Make a precise GPS track (RTK/INS, OXTS) look like a cheap receiver with its own clock.

The receiver's clock reads the input clock plus `offset_s`. It logs at
`rate_hz` on whole multiples of 1/rate_hz of that clock (absolute UTC seconds
when the input has absolute time, else seconds of the input's relative clock),
inside the input's span; positions are the input interpolated linearly in a
local ENU frame at the matching input time. The error model is the simulator's
(METHOD §8, geovo.sim.gps_noise): per axis a Gauss-Markov bias plus white
noise, the vertical scaled. Fixes are then dropped independently with
`dropout_p`. HDOP is written from the noise level: the horizontal 2-D RMS error
sqrt(2 (sigma_b^2 + sigma_w^2)) over a nominal 1 m user range error, so a fix's
hdop reads as its expected horizontal error in metres.

`DegradeTruth.gps_time_of_input_start_s` is what `geovo evaluate` should find
for a VO whose frame 0 is at the input's first sample: the output log's time
(seconds after its first fix) of the input's first sample.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from datetime import UTC, datetime, timedelta

import numpy as np

from geovo.errors import ConfigError, DataError
from geovo.geo import from_local_m, track_to_local_m
from geovo.sim.gps_noise import gps_error_enu
from geovo.types import GpsTrack

UERE_M = 1.0  # nominal user range error that turns the model's sigma into an HDOP


@dataclass(frozen=True)
class DegradeOptions:
    rate_hz: float = 1.0
    offset_s: float = 0.0
    noise_m: float = 0.3
    bias_m: float = 1.0
    bias_tau_s: float = 30.0
    vertical_factor: float = 1.5
    dropout_p: float = 0.0
    seed: int = 0

    def check(self) -> None:
        for name in ("rate_hz", "bias_tau_s", "vertical_factor", "noise_m", "bias_m"):
            v, strict = getattr(self, name), name in ("rate_hz", "bias_tau_s", "vertical_factor")
            if not (v > 0 if strict else v >= 0):
                op = ">" if strict else ">="
                raise ConfigError(f"--{name.replace('_', '-')} must be {op} 0, got {v}")
        if not 0 <= self.dropout_p < 1:
            raise ConfigError(f"--dropout-p must be in [0, 1), got {self.dropout_p}")
        if not np.isfinite(self.offset_s):
            raise ConfigError(f"--offset-s must be finite, got {self.offset_s}")


@dataclass(frozen=True)
class DegradeTruth:
    """What was done, for truth.json: the options and the resulting clock relation."""

    options: dict
    input_source: str
    n_input: int
    n_output: int
    n_dropped: int
    hdop: float
    gps_time_of_input_start_s: float
    first_fix_utc: str | None

    def to_dict(self) -> dict:
        return asdict(self)


def degrade(track: GpsTrack, opts: DegradeOptions) -> tuple[GpsTrack, DegradeTruth]:
    """The emulated consumer track and its truth (see the module docstring)."""
    opts.check()
    if len(track) < 2:
        raise DataError(f"{track.source}: {len(track)} fix(es); degrading needs at least two")
    # The receiver clock in integer microseconds (absolute when the input has UTC), so a
    # 1.3e9 s epoch does not cost the offset its sub-microsecond digits.
    period_us = int(round(1e6 / opts.rate_hz))
    base_us = 0
    if track.t0_utc is not None:
        delta = track.t0_utc.astimezone(UTC) - datetime(1970, 1, 1, tzinfo=UTC)
        base_us = (delta.days * 86400 + delta.seconds) * 1_000_000 + delta.microseconds
    shift0_us = (opts.offset_s + track.t_s[0]) * 1e6  # floats, exact to far below 1 us
    shift1_us = (opts.offset_s + track.t_s[-1]) * 1e6
    k0 = -(-(base_us + int(np.ceil(shift0_us - 1e-3))) // period_us)
    k1 = (base_us + int(np.floor(shift1_us + 1e-3))) // period_us
    if k1 - k0 + 1 < 2:
        raise DataError(f"{track.source}: spans {track.t_s[-1] - track.t_s[0]:.3f} s, fewer "
                        f"than two fixes at {opts.rate_hz} Hz")
    clock_us = np.arange(k0, k1 + 1, dtype=np.int64) * period_us  # receiver clock
    rel_s = (clock_us - base_us).astype(np.float64) * 1e-6  # receiver clock - input base
    t_in = np.clip(rel_s - opts.offset_s, track.t_s[0], track.t_s[-1])
    clock_s = rel_s

    origin = (float(track.lat_deg[0]), float(track.lon_deg[0]),
              float(track.height_m[0]) if np.isfinite(track.height_m[0]) else 0.0)
    local = track_to_local_m(track, "enu", origin)
    if not np.isfinite(local[:, 2]).all():
        local[:, 2] = np.where(np.isfinite(local[:, 2]), local[:, 2], 0.0)
    p = np.column_stack([np.interp(t_in, track.t_s, local[:, k]) for k in range(3)])
    rng = np.random.default_rng(opts.seed)
    err = gps_error_enu(clock_s - clock_s[0], opts.bias_m, opts.bias_tau_s, opts.noise_m,
                        opts.vertical_factor, rng)
    keep = rng.random(clock_s.size) >= opts.dropout_p
    keep[0] = True  # the first fix anchors the log's time origin
    if keep.sum() < 2:
        raise DataError(f"--dropout-p {opts.dropout_p} left fewer than two fixes")
    lat, lon, h = from_local_m(p + err, origin, "enu")
    if not np.isfinite(track.height_m).any():
        h = np.full_like(h, np.nan)
    hdop = float(np.sqrt(2.0 * (opts.bias_m ** 2 + opts.noise_m ** 2)) / UERE_M)
    clock_kept = clock_s[keep]
    t_rel = clock_kept - clock_kept[0]
    first_utc = None
    if track.t0_utc is not None:
        first_us = int(clock_us[keep][0])
        first_utc = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=first_us)
    n = int(keep.sum())
    sigma = float(np.hypot(opts.bias_m, opts.noise_m))
    out = GpsTrack(t_rel, lat[keep], lon[keep], h[keep], np.full(n, round(hdop, 2)), None,
                   first_utc, f"degraded {track.source}", accuracy_m=np.full(n, sigma))
    truth = DegradeTruth(
        options=asdict(opts), input_source=track.source, n_input=len(track), n_output=n,
        n_dropped=int((~keep).sum()), hdop=round(hdop, 2),
        # input t_s[0] on the receiver clock, minus the first kept fix's clock
        gps_time_of_input_start_s=float(opts.offset_s + track.t_s[0] - clock_kept[0]),
        first_fix_utc=first_utc.isoformat() if first_utc else None,
    )
    return out, truth
