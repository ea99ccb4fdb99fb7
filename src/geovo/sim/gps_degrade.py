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

Outages of the input are kept, not bridged: an output epoch is interpolated only
when the input has a fix on each side of it within `outage_tolerance_s` (the
larger of one input period, the median input interval, and 1.5 output
periods); otherwise the epoch is an outage, written as no fix and counted in
the truth as `n_outage` (apart from `n_dropped`, the emulated random losses). A
height is only written where both input fixes around the epoch have one, so a
fix without height stays without height.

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
# Bounds of the options, so that a typo (1e7 Hz, an infinite noise) is refused in one line
# instead of allocating billions of fixes or writing lat/lon off the globe. 1 kHz is ten
# times the fastest receivers; a 1 km error is no receiver's; 1e9 s (31 years) holds a GPS
# week-rollover clock error of 619315200 s, and keeps the microsecond clock inside int64.
MAX_RATE_HZ = 1000.0
MAX_ERROR_M = 1000.0
MAX_VERTICAL_FACTOR = 100.0
MAX_OFFSET_S = 1e9
# The error model's recursion and the GPX writer take ~1 s per 10^5 fixes: 10^6 fixes (11 days
# at 1 Hz) is the most a degraded log may have.
MAX_OUTPUT_FIXES = 1_000_000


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
        """Refuse NaN, infinite and out-of-range options, naming the option."""
        bounds = {  # name: (low, low is allowed, high)
            "rate_hz": (0.0, False, MAX_RATE_HZ),
            "noise_m": (0.0, True, MAX_ERROR_M),
            "bias_m": (0.0, True, MAX_ERROR_M),
            "bias_tau_s": (0.0, False, None),
            "vertical_factor": (0.0, False, MAX_VERTICAL_FACTOR),
            "offset_s": (-MAX_OFFSET_S, True, MAX_OFFSET_S),
        }
        for name, (lo, lo_ok, hi) in bounds.items():
            v = float(getattr(self, name))
            opt = f"--{name.replace('_', '-')}"
            if not np.isfinite(v):
                raise ConfigError(f"{opt} must be a finite number, got {v}")
            if not (v >= lo if lo_ok else v > lo):
                raise ConfigError(f"{opt} must be {'>=' if lo_ok else '>'} {lo:g}, got {v:g}")
            if hi is not None and v > hi:
                raise ConfigError(f"{opt} must be <= {hi:g}, got {v:g}")
        if not 0 <= self.dropout_p < 1:
            raise ConfigError(f"--dropout-p must be in [0, 1), got {self.dropout_p}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ConfigError(f"--seed must be an integer >= 0, got {self.seed}")


@dataclass(frozen=True)
class DegradeTruth:
    """What was done, for the truth file: the options and the resulting clock relation.

    Of the output epochs inside the input's span, `n_output` are written, `n_outage`
    fell into an outage of the input (no input fix within `outage_tolerance_s` on
    each side) and `n_dropped` were removed at random (`dropout_p`).
    """

    options: dict
    input_source: str
    n_input: int
    n_output: int
    n_dropped: int
    n_outage: int
    outage_tolerance_s: float
    hdop: float
    gps_time_of_input_start_s: float
    first_fix_utc: str | None

    def to_dict(self) -> dict:
        return asdict(self)


def outage_tolerance_s(track: GpsTrack, rate_hz: float) -> float:
    """The longest distance to an input fix an interpolated epoch may have [s].

    One input period (the median interval, robust to the outages themselves) or 1.5
    output periods, whichever is larger: a 10 Hz input degraded to 1 Hz bridges a
    missing second, a 1 Hz input a single missing fix, and nothing longer.
    """
    return float(max(np.median(np.diff(track.t_s)), 1.5 / rate_hz))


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
    span_s = float(track.t_s[-1] - track.t_s[0])
    if k1 - k0 + 1 < 2:
        raise DataError(f"{track.source}: spans {span_s:.3f} s, fewer "
                        f"than two fixes at {opts.rate_hz} Hz")
    if k1 - k0 + 1 > MAX_OUTPUT_FIXES:  # before anything of that size is allocated
        raise ConfigError(f"--rate-hz {opts.rate_hz:g} over the input's {span_s:.0f} s makes "
                          f"{k1 - k0 + 1} fixes, more than {MAX_OUTPUT_FIXES}; lower --rate-hz "
                          f"or degrade a shorter input")
    clock_us = np.arange(k0, k1 + 1, dtype=np.int64) * period_us  # receiver clock
    rel_s = (clock_us - base_us).astype(np.float64) * 1e-6  # receiver clock - input base
    t_in = np.clip(rel_s - opts.offset_s, track.t_s[0], track.t_s[-1])
    clock_s = rel_s

    # An epoch is interpolated only between two input fixes each within the tolerance of
    # it; inside a longer gap of the input it is an outage (a receiver has no fix there
    # either, and interpolating would invent positions the input never had).
    tol_s = outage_tolerance_s(track, opts.rate_hz)
    nxt = np.clip(np.searchsorted(track.t_s, t_in, side="left"), 0, len(track) - 1)
    prv = np.clip(np.searchsorted(track.t_s, t_in, side="right") - 1, 0, len(track) - 1)
    slack_s = 1e-6  # the clock's microsecond rounding
    outage = ((t_in - track.t_s[prv] > tol_s + slack_s)
              | (track.t_s[nxt] - t_in > tol_s + slack_s))

    h_in = track.height_m
    has_h = np.isfinite(h_in)
    h0 = float(h_in[has_h][0]) if has_h.any() else 0.0
    origin = (float(track.lat_deg[0]), float(track.lon_deg[0]), h0)
    local = track_to_local_m(track, "enu", origin)
    local[~has_h, 2] = 0.0  # only to place east/north; these epochs get no height below
    p = np.column_stack([np.interp(t_in, track.t_s, local[:, k]) for k in range(3)])
    # A height only between two fixes that both have one: the interpolated indicator is 1
    # exactly when every fix with a non-zero weight has a height.
    h_ok = np.interp(t_in, track.t_s, has_h.astype(np.float64)) == 1.0
    rng = np.random.default_rng(opts.seed)
    err = gps_error_enu(clock_s - clock_s[0], opts.bias_m, opts.bias_tau_s, opts.noise_m,
                        opts.vertical_factor, rng)
    lost = rng.random(clock_s.size) < opts.dropout_p
    valid = ~outage
    if valid.sum() < 2:
        raise DataError(f"{track.source}: only {int(valid.sum())} of {clock_s.size} epochs at "
                        f"{opts.rate_hz:g} Hz have input fixes within {tol_s:.3f} s; the rest "
                        f"fall into the input's outages")
    lost[np.argmax(valid)] = False  # the first fix anchors the log's time origin
    keep = valid & ~lost
    if keep.sum() < 2:
        raise DataError(f"--dropout-p {opts.dropout_p} left fewer than two fixes")
    lat, lon, h = from_local_m(p + err, origin, "enu")
    h = np.where(h_ok, h, np.nan)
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
        n_dropped=int((valid & lost).sum()), n_outage=int(outage.sum()),
        outage_tolerance_s=tol_s, hdop=round(hdop, 2),
        # input t_s[0] on the receiver clock, minus the first kept fix's clock
        gps_time_of_input_start_s=float(opts.offset_s + track.t_s[0] - clock_kept[0]),
        first_fix_utc=first_utc.isoformat() if first_utc else None,
    )
    return out, truth
