"""Speed of the evaluation maths at scale: 1,000,000 VO poses (25/3 Hz) vs 100,000 GPS fixes.

Times geovo.sync.estimate_offset, geovo.align.align and geovo.metrics.interval_metrics
separately and together and prints seconds and the ratio to the 5 s target of
`geovo evaluate` (which also reads files and draws figures). Not a test: it asserts nothing
about time. Run: .venv/bin/python benchmarks/bench_evaluate.py

Issue 9 case (`year-gap`, run first in its own process so its peak RSS is its own): a
128-fix 1 Hz log with a one-year gap after fix 63, evaluated with the default range, with
--offset-range -1e9 1e9 and with an epoch camera clock; prints time and peak RSS against
the 1 GB / 10 s target. Alone: .venv/bin/python benchmarks/bench_evaluate.py year-gap
"""

from __future__ import annotations

import resource
import subprocess
import sys
import time

import numpy as np
from scipy.ndimage import gaussian_filter1d

from geovo.align import align
from geovo.config import AlignConfig, SyncConfig
from geovo.metrics import interval_metrics
from geovo.sync import estimate_offset, interpolate_positions

TARGET_S = 5.0
N_VO = 1_000_000
N_GPS = 100_000
TRUE_OFFSET_S = 1234.567


def _smooth_noise(rng: np.random.Generator, n: int, width: int) -> np.ndarray:
    """Unit-variance Gaussian-smoothed white noise (correlation ~width samples)."""
    x = gaussian_filter1d(rng.normal(size=n), width)
    return x / np.std(x)


def synthetic(seed: int = 0):
    """Smooth drive with speed changes and turns; VO frame jitter; noisy 1 Hz GPS with dropouts."""
    rng = np.random.default_rng(seed)
    dt_vo = 3.0 / 25.0
    vo_t = np.cumsum(np.full(N_VO, dt_vo) + rng.normal(0.0, 0.002, N_VO))
    vo_t -= vo_t[0]
    t_end = max(vo_t[-1] + TRUE_OFFSET_S, N_GPS) + 10.0
    tf = np.arange(-10.0, t_end, 0.05)
    # smoothed white noise: not periodic, so J(tau) has one clear minimum
    speed = 12 + 6 * _smooth_noise(rng, tf.size, 100)
    yaw = np.cumsum(0.2 * _smooth_noise(rng, tf.size, 200)) * 0.05
    x = np.cumsum(speed * np.cos(yaw)) * 0.05
    y = np.cumsum(speed * np.sin(yaw)) * 0.05
    world = np.stack([x, y, np.zeros_like(x)], axis=1)

    def at(t):
        return interpolate_positions(t, tf, world)[0]

    gps_t = np.delete(np.arange(N_GPS + 20, dtype=float), rng.choice(N_GPS, 20, replace=False))
    gps_p = at(gps_t) + rng.normal(0.0, 0.5, (gps_t.size, 3))
    # camera frame: x right, y down, z forward; world east/north/up, so use the inverse map
    level = at(vo_t + TRUE_OFFSET_S)
    vo_p = np.stack([level[:, 0], -level[:, 2], level[:, 1]], axis=1) - level[0]
    return vo_t, vo_p, gps_t, gps_p


YEAR_S = 365 * 86400.0
GAP_TARGET_S, GAP_TARGET_RSS_MB = 10.0, 1024.0


def year_gap() -> None:
    """The one-year-gap log through geovo.evaluation.evaluate (WGS84 -> ENU, sync, align)."""
    from geovo.config import EvaluateConfig
    from geovo.evaluation import evaluate
    from geovo.geo import from_local_m
    from geovo.types import GpsTrack, Trajectory

    rng = np.random.default_rng(1)
    tf = np.arange(-10.0, 200.0, 0.05)
    speed = 10 + 3 * np.sin(tf / 9) + 2 * np.sin(tf / 3.7)
    yaw = np.cumsum(0.04 * np.sin(tf / 6) + 0.015 * np.cos(tf / 2.3))
    world = np.stack([np.cumsum(speed * np.cos(yaw)) * 0.05,
                      np.cumsum(speed * np.sin(yaw)) * 0.05, np.zeros_like(tf)], axis=1)
    g = np.arange(128.0)
    gp = interpolate_positions(g, tf, world)[0] + rng.normal(0, 0.3, (128, 3))
    g[64:] += YEAR_S
    vo_t = np.arange(0.0, 50.0, 0.12)
    level = interpolate_positions(vo_t + 70.0, tf, world)[0]
    vo_p = np.stack([level[:, 0], -level[:, 2], level[:, 1]], axis=1) - level[0]
    lat, lon, h = from_local_m(gp, (45.8, 15.97, 120.0), "enu")
    track = GpsTrack(g, lat, lon, h)
    poses = np.broadcast_to(np.eye(4), (vo_t.size, 4, 4)).copy()
    poses[:, :3, 3] = vo_p
    cases = (("default range", 0.0, None), ("--offset-range -1e9 1e9", 0.0, (-1e9, 1e9)),
             ("camera clock at 1.7e9 s", 1.7e9, None))
    t_all = time.perf_counter()
    for name, clock_s, rng_s in cases:
        cfg = EvaluateConfig.model_validate({"sync": {"offset_range_s": rng_s}})
        t0 = time.perf_counter()
        res = evaluate(Trajectory(poses, vo_t + clock_s), track, cfg)
        sec = time.perf_counter() - t0
        print(f"year gap, {name:>24}: {sec:6.3f} s, offset {res.metrics['offset_s'] + clock_s:.4f}"
              f" s (true {YEAR_S + 70.0:.1f} + clock), {res.sync.curve_offset_s.size} offsets"
              + "".join(f"\n    warning: {w}" for w in res.warnings if w.startswith("sync")))
    total = time.perf_counter() - t_all
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux
    print(f"year gap: total {total:.3f} s / {GAP_TARGET_S:.0f} s target = "
          f"{total / GAP_TARGET_S:.3f}; peak RSS {rss_mb:.0f} MB (process, imports included) / "
          f"{GAP_TARGET_RSS_MB:.0f} MB target = {rss_mb / GAP_TARGET_RSS_MB:.2f}")


def main() -> None:
    subprocess.run([sys.executable, __file__, "year-gap"], check=True)
    t0 = time.perf_counter()
    vo_t, vo_p, gps_t, gps_p = synthetic()
    print(f"synthetic data: {vo_t.size} VO poses, {gps_t.size} GPS fixes "
          f"({time.perf_counter() - t0:.2f} s to build, not counted)")

    c1, t1 = time.process_time(), time.perf_counter()
    res = estimate_offset(vo_t, vo_p, gps_t, gps_p, SyncConfig())
    t2 = time.perf_counter()
    vo_at_gps, inside = interpolate_positions(gps_t - res.offset_s, vo_t, vo_p)
    al = align("first-n", vo_at_gps[inside], gps_p[inside], AlignConfig())
    t3 = time.perf_counter()
    im = interval_metrics(gps_p[inside], al.apply(vo_at_gps[inside]))
    summary = im.summary()
    t4, c4 = time.perf_counter(), time.process_time()

    total = t4 - t1
    print(f"offset: {res.offset_s:.4f} s (true {TRUE_OFFSET_S}), {res.curve_offset_s.size} grid "
          f"offsets at {res.step_s * 1000:.1f} ms, {res.n_intervals} intervals")
    print(f"MSE trans {summary['mse_trans_m2']:.3f} m^2, MAE rot {summary['mae_rot_deg']:.3f} deg")
    for name, sec in (("estimate_offset", t2 - t1), ("interpolate+align", t3 - t2),
                      ("interval_metrics", t4 - t3), ("total", total)):
        print(f"{name:>18}: {sec:7.3f} s")
    print(f"{'total CPU':>18}: {c4 - c1:7.3f} s (all threads; wall > CPU means a busy machine)")
    print(f"total / {TARGET_S:.0f} s target = {total / TARGET_S:.2f}")
    full_pipeline(vo_t, vo_p, gps_t, gps_p)


def full_pipeline(vo_t, vo_p, gps_t, gps_p) -> None:
    """The same data through geovo.evaluation.evaluate: WGS84 input, ENU conversion included."""
    from geovo.config import EvaluateConfig
    from geovo.evaluation import evaluate
    from geovo.geo import from_local_m
    from geovo.types import GpsTrack, Trajectory

    poses = np.broadcast_to(np.eye(4), (vo_t.size, 4, 4)).copy()
    poses[:, :3, 3] = vo_p
    traj = Trajectory(poses, vo_t)
    lat, lon, h = from_local_m(gps_p, (45.8, 15.97, 120.0), "enu")
    track = GpsTrack(gps_t, lat, lon, h)
    t0 = time.perf_counter()
    res = evaluate(traj, track, EvaluateConfig())
    sec = time.perf_counter() - t0
    print(f"geovo.evaluation.evaluate (WGS84 -> ENU, sync, align, metrics): {sec:.3f} s, "
          f"offset {res.metrics['offset_s']:.4f} s; / {TARGET_S:.0f} s target = "
          f"{sec / TARGET_S:.2f}")


if __name__ == "__main__":
    if sys.argv[1:] == ["year-gap"]:
        year_gap()
    else:
        main()
