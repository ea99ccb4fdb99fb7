"""`geovo gps degrade`: a precise track made consumer-grade, and the offset recovered from it.

The offset is only observable where speed changes: J(tau) compares travelled
distances per GPS interval, and at constant speed every shift gives the same
distances. The real KITTI OXTS drive is 11 s of nearly constant speed, so it is
used for the bookkeeping (rate, whole seconds, the clock shift, quality); the
round trip runs on a 5-minute OXTS log written here with stop-and-go speed.
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from geovo.io.gps import read_gps
from geovo.sim.gps_degrade import DegradeOptions, degrade
from test_evaluate_cli import assert_one_line_error, run_geovo

DRIVE = "2011_09_26_drive_0001_sync"
ORIGIN = (49.0150, 8.4343, 116.0)


def test_degrade_real_oxts_bookkeeping(kitti_raw: Path, tmp_path: Path):
    src = read_gps(kitti_raw / DRIVE / "oxts")
    out = tmp_path / "consumer.gpx"
    r = run_geovo("gps", "degrade", kitti_raw / DRIVE / "oxts", "--out", out,
                  "--offset-s", 17.3, "--seed", 3)
    assert r.returncode == 0, r.stderr
    g = read_gps(out)
    truth = json.loads((tmp_path / "truth.json").read_text())
    # whole seconds of the receiver clock = input UTC + 17.3 s
    first = src.t0_utc + timedelta(seconds=17.3)
    want_first = first.replace(microsecond=0) + timedelta(seconds=1)
    assert g.t0_utc == want_first
    np.testing.assert_array_equal(g.t_s, np.arange(len(g), dtype=float))
    span = src.t_s[-1]
    assert len(g) == math.floor(17.3 + 25.964389 + span) - math.ceil(17.3 + 25.964389) + 1
    assert truth["gps_time_of_input_start_s"] == pytest.approx(
        (first - want_first).total_seconds(), abs=1e-6)
    # hdop from the noise level: sqrt(2 (1^2 + 0.3^2)) = 1.4765 -> 1.48
    assert np.all(g.hdop == 1.48) and truth["hdop"] == 1.48
    assert truth["n_output"] == len(g) and truth["options"]["offset_s"] == 17.3

    # Without noise the fixes lie on the input track at input time = output time - tau.
    clean, clean_truth = degrade(src, DegradeOptions(offset_s=17.3, noise_m=0.0, bias_m=0.0))
    t_in = clean.t_s - clean_truth.gps_time_of_input_start_s
    # 1e-9 deg = 0.1 mm; linear interpolation in ENU vs in degrees differs by far less
    # over 0.1 s steps (curvature of a ~1 m chord).
    np.testing.assert_allclose(clean.lat_deg, np.interp(t_in, src.t_s, src.lat_deg),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(clean.lon_deg, np.interp(t_in, src.t_s, src.lon_deg),
                               rtol=0, atol=1e-9)
    # With the default noise the fixes scatter around it by about the model's sigma
    # sqrt(1 + 0.3^2) = 1.04 m per axis: a bound of 5 sigma in the horizontal.
    from geovo.geo import to_local_m

    d = to_local_m(g.lat_deg, g.lon_deg, g.height_m, origin=(
        clean.lat_deg[0], clean.lon_deg[0], clean.height_m[0])) - to_local_m(
        clean.lat_deg, clean.lon_deg, clean.height_m, origin=(
            clean.lat_deg[0], clean.lon_deg[0], clean.height_m[0]))
    assert np.all(np.hypot(d[:, 0], d[:, 1]) < 5 * 1.04 * math.sqrt(2))
    assert np.std(d[:, 0]) > 0.05  # noise was applied


def test_degrade_bad_options(kitti_raw: Path, tmp_path: Path):
    oxts = kitti_raw / DRIVE / "oxts"
    assert_one_line_error(run_geovo("gps", "degrade", oxts, "--out", tmp_path / "a.gpx",
                                    "--dropout-p", 1.0), "--dropout-p must be in [0, 1)")
    assert_one_line_error(run_geovo("gps", "degrade", oxts, "--out", tmp_path / "a.gpx",
                                    "--rate-hz", 0), "--rate-hz must be > 0")
    assert_one_line_error(run_geovo("gps", "degrade", oxts, "--out", tmp_path / "a.txt"),
                          "expected a .gpx file name")
    assert_one_line_error(run_geovo("gps", "degrade", tmp_path / "none.gpx", "--out",
                                    tmp_path / "a.gpx"), "none.gpx: GPS file not found")


def _write_oxts(folder: Path, t_s: np.ndarray, enu: np.ndarray, yaw: np.ndarray) -> None:
    (folder / "data").mkdir(parents=True)
    lat, lon, h = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], *ORIGIN)
    t0 = datetime(2011, 9, 26, 13, 0, 0, 123456, tzinfo=UTC)
    stamps = []
    for k in range(t_s.size):
        fields = [lat[k], lon[k], h[k], 0.0, 0.0, yaw[k]] + [0.0] * 17 + [0.02, 0.01, 4, 10,
                                                                          5, 5, 6]
        (folder / "data" / f"{k:010d}.txt").write_text(" ".join(repr(float(x)) for x in fields))
        stamps.append((t0 + timedelta(microseconds=round(t_s[k] * 1e6)))
                      .strftime("%Y-%m-%d %H:%M:%S.%f") + "000")
    (folder / "timestamps.txt").write_text("\n".join(stamps) + "\n")


def test_degrade_round_trip_recovers_offset(tmp_path: Path):
    # 5 min at 10 Hz (irregular: +-2 ms jitter), stop-and-go ~1..16 m/s, gentle curves. The
    # speed must not repeat (a periodic profile gives J(tau) a minimum every period):
    # incommensurate periods.
    rng = np.random.default_rng(7)
    t = np.arange(3000) * 0.1 + rng.uniform(-0.002, 0.002, 3000)
    t -= t[0]
    speed = (8.5 + 4.0 * np.sin(2 * np.pi * t / 15.0) + 2.5 * np.sin(2 * np.pi * t / 37.3 + 1.0)
             + 1.0 * np.sin(2 * np.pi * t / 83.1 + 2.0))
    yaw = 0.6 * np.sin(2 * np.pi * t / 90.0)
    dt = np.diff(t, prepend=t[0])
    enu = np.column_stack([np.cumsum(speed * np.cos(yaw) * dt),
                           np.cumsum(speed * np.sin(yaw) * dt), 0.5 * np.sin(t / 40.0)])
    _write_oxts(tmp_path / "oxts", t, enu, yaw)
    out = tmp_path / "deg" / "consumer.gpx"
    r = run_geovo("gps", "degrade", tmp_path / "oxts", "--out", out, "--offset-s", 17.3)
    assert r.returncode == 0, r.stderr
    truth = json.loads((out.parent / "truth.json").read_text())
    # The VO: the true poses at the OXTS sample times (camera clock = input clock).
    poses = np.tile(np.eye(4)[:3].ravel(), (t.size, 1))
    poses[:, [3, 7, 11]] = enu
    np.savetxt(tmp_path / "vo.txt", poses)
    np.savetxt(tmp_path / "times.txt", t, fmt="%.6f")
    r = run_geovo("evaluate", "--poses", tmp_path / "vo.txt", "--frame-times",
                  tmp_path / "times.txt", "--gps", out, "--align", "se3",
                  "--out", tmp_path / "ev")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    err_s = m["offset_s"] - truth["gps_time_of_input_start_s"]
    print(f"offset recovered {m['offset_s']:.4f} s, truth "
          f"{truth['gps_time_of_input_start_s']:.4f} s, error {err_s * 1e3:.1f} ms")
    assert abs(err_s) < 0.050
