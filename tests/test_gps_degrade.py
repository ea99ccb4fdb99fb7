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
import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from geovo.errors import ConfigError
from geovo.io.gps import read_gps
from geovo.sim.gps_degrade import DegradeOptions, degrade
from geovo.types import GpsTrack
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
    truth = json.loads((tmp_path / "consumer.truth.json").read_text())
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
    # the OXTS log is gap-free at 10 Hz: no outage, and the terminal line says so
    assert truth["n_outage"] == 0 and truth["n_dropped"] == 0
    assert "(0 in the input's outages, 0 dropped)" in r.stderr
    assert "consumer.truth.json" in r.stderr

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
    truth = json.loads((out.parent / "consumer.truth.json").read_text())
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


# ---- outages, heights, the truth file and the options (issue 19, point 7) ----

T0 = datetime(2020, 5, 4, 10, 0, 0, tzinfo=UTC)


def _track(t_s: np.ndarray, height_m: np.ndarray | None = None) -> GpsTrack:
    """A straight 5 m/s drive north at times t_s (whole-second UTC), heights as given."""
    lat, lon, h = pymap3d.enu2geodetic(np.zeros_like(t_s), 5.0 * t_s, np.zeros_like(t_s),
                                       *ORIGIN)
    return GpsTrack(t_s - t_s[0], lat, lon, h if height_m is None else height_m,
                    t0_utc=T0, source="made")


def _write_gpx(path: Path, track: GpsTrack) -> Path:
    """The input written with gpxpy (the reference writer), not with geovo."""
    import gpxpy.gpx

    g = gpxpy.gpx.GPX()
    seg = gpxpy.gpx.GPXTrackSegment()
    g.tracks.append(gpxpy.gpx.GPXTrack())
    g.tracks[0].segments.append(seg)
    for k in range(len(track)):
        h = float(track.height_m[k])
        seg.points.append(gpxpy.gpx.GPXTrackPoint(
            float(track.lat_deg[k]), float(track.lon_deg[k]),
            elevation=h if math.isfinite(h) else None,
            time=track.t0_utc + timedelta(seconds=float(track.t_s[k]))))
    path.write_text(g.to_xml())
    return path


def test_outage_not_interpolated_cli(tmp_path: Path):
    # 1 Hz input for 0..100 s with the fixes of 31..82 s missing: a 52 s gap 30 -> 82 s.
    t = np.concatenate([np.arange(0.0, 31.0), np.arange(82.0, 101.0)])
    gpx = _write_gpx(tmp_path / "in.gpx", _track(t))
    out = tmp_path / "consumer.gpx"
    r = run_geovo("gps", "degrade", gpx, "--out", out, "--noise-m", 0, "--bias-m", 0)
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "consumer.truth.json").read_text())
    # Tolerance max(1 s median interval, 1.5 output periods) = 1.5 s. Output epochs are the
    # whole seconds 0..100; those of 31..81 s have the fix at 30 s or 82 s more than 1.5 s
    # away on one side: 51 outages, the other 50 epochs are the input's own fixes.
    assert truth["outage_tolerance_s"] == 1.5
    assert truth["n_outage"] == 51 and truth["n_dropped"] == 0
    assert truth["n_output"] == 50 == t.size
    assert "(51 in the input's outages, 0 dropped)" in r.stderr
    g = read_gps(out)
    np.testing.assert_array_equal(g.t_s, t)  # no fix invented inside the gap
    assert "output" in truth and truth["output"] == str(out)


def test_outage_tolerance_bridges_short_gaps():
    # 10 Hz input with 1.0 s missing (9 samples) at 20 s and 3.0 s missing at 40 s, at 1 Hz
    # out: tolerance max(0.1 s, 1.5 s) = 1.5 s. The 1.1 s gap is bridged (every epoch in
    # it has a fix within 1.5 s on both sides); in the 3.1 s gap 40.0 -> 43.1 s the epochs
    # 41, 42, 43 s have 43.1 - 41 = 2.1 s, 42 - 40 = 2 s and 43 - 40 = 3 s to one side:
    # three outages.
    t = np.round(np.arange(0.0, 60.0, 0.1), 6)
    t = t[~(((t > 20.0) & (t < 21.1)) | ((t > 40.0) & (t < 43.1)))]
    deg, truth = degrade(_track(t), DegradeOptions(noise_m=0.0, bias_m=0.0))
    assert truth.n_outage == 3
    np.testing.assert_array_equal(deg.t_s, [k for k in range(60) if k not in (41, 42, 43)])
    # the bridged epoch at 21 s lies on the straight track: 5 m/s x 21 s north
    n = pymap3d.geodetic2enu(deg.lat_deg, deg.lon_deg, deg.height_m, *ORIGIN)[1]
    assert n[21] == pytest.approx(105.0, abs=1e-6)  # 1e-6 m: float ENU round trip


def test_heights_only_from_fixes_with_height():
    t = np.arange(0.0, 20.0)
    h = np.full(t.size, 120.0)
    h[5] = np.nan  # one fix without height
    h[12:] = np.nan  # and no heights from 12 s on
    deg, truth = degrade(_track(t, h), DegradeOptions(offset_s=0.5, noise_m=0.0, bias_m=0.0))
    # epochs at input time k + 0.5: between fixes k and k+1; a height needs both
    want = np.array([np.isfinite(h[k]) and np.isfinite(h[k + 1]) for k in range(19)])
    np.testing.assert_array_equal(np.isfinite(deg.height_m), want)
    np.testing.assert_allclose(deg.height_m[want], 120.0, atol=1e-6)
    # no height at all in the input: none in the output (was: heights invented around 0 m)
    deg, _ = degrade(_track(t, np.full(t.size, np.nan)), DegradeOptions())
    assert not np.isfinite(deg.height_m).any()


def test_truth_file_named_after_output_and_never_overwritten(tmp_path: Path):
    gpx = _write_gpx(tmp_path / "in.gpx", _track(np.arange(0.0, 30.0)))
    a, b = tmp_path / "a.gpx", tmp_path / "b.gpx"
    assert run_geovo("gps", "degrade", gpx, "--out", a, "--offset-s", 3).returncode == 0
    assert run_geovo("gps", "degrade", gpx, "--out", b, "--offset-s", 7).returncode == 0
    ta = json.loads((tmp_path / "a.truth.json").read_text())
    tb = json.loads((tmp_path / "b.truth.json").read_text())
    assert (ta["options"]["offset_s"], tb["options"]["offset_s"]) == (3.0, 7.0)
    assert not (tmp_path / "truth.json").exists()
    # an existing truth file refuses the run (and nothing is touched) ...
    before = a.read_bytes()
    a.unlink()
    assert_one_line_error(run_geovo("gps", "degrade", gpx, "--out", a, "--offset-s", 9),
                          "a.truth.json already exists", "--force replaces it")
    assert not a.exists()
    assert json.loads((tmp_path / "a.truth.json").read_text())["options"]["offset_s"] == 3.0
    # ... so does an existing output without a truth file
    (tmp_path / "b.truth.json").unlink()
    assert_one_line_error(run_geovo("gps", "degrade", gpx, "--out", b),
                          "the output", "b.gpx already exists", "--force replaces it")
    # --force replaces both
    r = run_geovo("gps", "degrade", gpx, "--out", a, "--offset-s", 9, "--force")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "a.truth.json").read_text())["options"]["offset_s"] == 9.0
    assert a.read_bytes() != before


@pytest.mark.parametrize(("opt", "value", "words"), [
    ("rate_hz", math.inf, "--rate-hz must be a finite number, got inf"),
    ("rate_hz", math.nan, "--rate-hz must be a finite number, got nan"),
    ("rate_hz", 1e7, "--rate-hz must be <= 1000, got 1e+07"),
    ("noise_m", math.inf, "--noise-m must be a finite number, got inf"),
    ("bias_m", -1.0, "--bias-m must be >= 0, got -1"),
    ("bias_tau_s", math.inf, "--bias-tau-s must be a finite number"),
    ("vertical_factor", 0.0, "--vertical-factor must be > 0"),
    ("offset_s", -math.inf, "--offset-s must be a finite number, got -inf"),
    ("offset_s", 1e12, "--offset-s must be <= 1e+09"),
    ("dropout_p", math.nan, "--dropout-p must be in [0, 1), got nan"),
    ("seed", -1, "--seed must be an integer >= 0, got -1"),
])
def test_degrade_options_refuse_bad_numbers(opt, value, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        DegradeOptions(**{opt: value}).check()


def test_degrade_cli_refuses_bad_numbers(tmp_path: Path):
    # from the command line: NaN/inf stop at the CLI's check of every float option (cli.py),
    # the other bounds at DegradeOptions.check; one line each
    gpx = _write_gpx(tmp_path / "in.gpx", _track(np.arange(0.0, 5.0)))
    for args, words in ((("--rate-hz", "inf"), "--rate-hz inf: expected a finite number"),
                        (("--rate-hz", "1e7"), "--rate-hz must be <= 1000, got 1e+07"),
                        (("--seed", "-1"), "--seed must be an integer >= 0, got -1")):
        assert_one_line_error(run_geovo("gps", "degrade", gpx, "--out", tmp_path / "o.gpx",
                                        *args), words)
    assert not (tmp_path / "o.gpx").exists() and not (tmp_path / "o.truth.json").exists()


def test_degrade_bounds_the_number_of_fixes():
    # two fixes 30 days apart at 1 kHz would be 2.6e9 fixes (~100 GB): refused before any
    # array of that size exists (this test would run out of memory otherwise)
    t = np.array([0.0, 30 * 86400.0])
    with pytest.raises(ConfigError, match=r"--rate-hz 1000 over the input's 2592000 s makes "
                                          r"2592000001 fixes, more than 1000000"):
        degrade(_track(t), DegradeOptions(rate_hz=1000.0))
