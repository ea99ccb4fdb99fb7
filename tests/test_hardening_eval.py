"""Issue 9, the evaluation side: each class of hostile input gets its own tests here.

1 memory/time follow the data (long GPS gaps, huge offset ranges), 2 GPS without heights,
3 clocks of any magnitude, 4 conflicting clocks refused, 5 a parked GPS refused,
7 compare's result folders never collide or escape --out, 10 errors name the input.
"""

from __future__ import annotations

import json
import re
import tracemalloc
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from geovo import sync
from geovo.config import AlignConfig, EvaluateConfig, SyncConfig
from geovo.errors import AlignmentError, DataError, SyncError
from geovo.evaluation import evaluate, load_inputs
from geovo.geo import from_local_m, track_to_local_m
from geovo.io.gps import nmea_checksum, read_gps
from geovo.io.poses import write_kitti_poses, write_tum_trajectory
from geovo.sync import estimate_offset, interpolate_positions, scan_curve, sync_cost
from geovo.types import GpsTrack, Trajectory
from test_evaluate_cli import assert_one_line_error, run_geovo

YEAR_S = 365 * 86400.0
EPOCH_S = 1.7e9  # a Unix time in 2023
ORIGIN = (45.8, 15.97, 120.0)
FRAME_INTERVAL_S = 0.04  # fer-bumble: 25 Hz camera (data README)


def _world(t_end_s: float = 400.0, hill_m: float = 0.0):
    """A smooth drive with speed changes and turns (x east, y north, z up), 20 Hz samples."""
    tf = np.arange(-20.0, t_end_s, 0.05)
    speed = 10.0 + 3.0 * np.sin(tf / 9.0) + 2.0 * np.sin(tf / 3.7)
    yaw = np.cumsum(0.04 * np.sin(tf / 6.0) + 0.015 * np.cos(tf / 2.3))
    x = np.cumsum(speed * np.cos(yaw)) * 0.05
    y = np.cumsum(speed * np.sin(yaw)) * 0.05
    z = hill_m * np.sin(x / 150.0)
    return tf, np.stack([x, y, z], axis=1)


def _vo(tf, world, gps_time_of_frame0_s: float, duration_s: float = 60.0):
    """VO at 25/3 Hz in camera axes (x right, y down, z forward), frame 0 at the origin."""
    vo_t = np.arange(0.0, duration_s, 0.12)
    level = interpolate_positions(vo_t + gps_time_of_frame0_s, tf, world)[0]
    return vo_t, np.stack([level[:, 0], -level[:, 2], level[:, 1]], axis=1) - level[0]


def _gps(tf, world, gps_t, seed=0, noise_m=0.3):
    rng = np.random.default_rng(seed)
    return interpolate_positions(gps_t, tf, world)[0] + rng.normal(0, noise_m, (gps_t.size, 3))


def _track(gps_t, gps_p, heights: bool = True) -> GpsTrack:
    lat, lon, h = from_local_m(gps_p, ORIGIN, "enu")
    return GpsTrack(gps_t, lat, lon, h if heights else np.full(gps_t.size, np.nan),
                    source="synthetic.gpx")


def _traj(vo_t, vo_p) -> Trajectory:
    poses = np.broadcast_to(np.eye(4), (vo_t.size, 4, 4)).copy()
    poses[:, :3, 3] = vo_p
    return Trajectory(poses, vo_t)


# ------------------------------------------------ class 1: memory follows the data


def _year_gap_case():
    """128 fixes at 1 Hz with a one-year gap after fix 63; the VO drove during fixes 70..130."""
    tf, world = _world(200.0)
    g_drive = np.arange(128.0)
    gp = _gps(tf, world, g_drive)
    g = g_drive.copy()
    g[64:] += YEAR_S
    vo_t, vo_p = _vo(tf, world, 70.0, duration_s=50.0)
    return vo_t, vo_p, g, gp, YEAR_S + 70.0


@pytest.mark.parametrize("offset_range", [None, (-1e9, 1e9)])
def test_one_year_gap_and_huge_range_allocate_little(offset_range):
    vo_t, vo_p, g, gp, true_tau = _year_gap_case()
    tracemalloc.start()
    try:
        res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=offset_range))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # Before the fix: 4 GB (default range) and 253 GB (this range). The data are 128 fixes x
    # 417 poses; 50 MB is generous for them and far below anything proportional to a year.
    assert peak < 50e6, peak
    # The minimum of J by brute force (the direct formula, 5 ms steps) near the truth; with
    # 0.3 m noise on 49 intervals the minimum itself sits ~0.1 s from the true offset.
    assert res.curve_offset_s.size < 20_000  # only offsets where the two can overlap
    if offset_range is None:
        taus = np.arange(true_tau - 1.0, true_tau + 1.0, 0.005)
        costs = [sync_cost(t, vo_t, vo_p, g, gp)[0] for t in taus]
        # within the coarse step (half a 0.12 s frame interval) of the brute-force minimum
        assert abs(res.offset_s - taus[int(np.nanargmin(costs))]) < 0.06
        assert abs(res.offset_s - true_tau) < 0.3
    else:
        # the wide range scans a superset of the default range's grid, with equal costs
        ref = estimate_offset(vo_t, vo_p, g, gp)
        idx = np.searchsorted(res.curve_offset_s, ref.curve_offset_s)
        np.testing.assert_allclose(res.curve_offset_s[idx], ref.curve_offset_s, rtol=0,
                                   atol=1e-6)
        np.testing.assert_array_equal(res.curve_cost_m2[idx], ref.curve_cost_m2)


def test_scan_blocks_equal_the_direct_cost_everywhere():
    """Offsets the scan leaves out have no overlap; the ones it keeps equal sync_cost."""
    tf, world = _world(400.0)
    g = np.concatenate([np.arange(0.0, 90.0), np.arange(300.0, 390.0)])  # a 210 s gap
    gp = _gps(tf, world, g, seed=3)
    vo_t, vo_p = _vo(tf, world, 310.0, duration_s=40.0)
    rng_s = (-500.0, 800.0)
    for force in ("fft", "loop", "direct"):
        off, cost, n, h = scan_curve(rng_s, 0.06, vo_t, vo_p, g, gp, 1, force=force)
        assert np.all(np.diff(off) > 0)
        for k in np.linspace(0, off.size - 1, 40).astype(int):
            c, nk = sync_cost(off[k], vo_t, vo_p, g, gp)
            assert nk == n[k]
            if nk:
                assert cost[k] == pytest.approx(c, rel=1e-9)  # FFT round-off, test_sync
    # every grid offset of the range that the scan skipped has no interval inside
    grid = np.arange(np.ceil(rng_s[0] / h), np.floor(rng_s[1] / h)) * h
    skipped = grid[(grid < off[0]) | (grid > off[-1])
                   | ((grid > off[np.argmax(np.diff(off))]) & (grid < off[np.argmax(np.diff(off))
                                                                          + 1]))]
    for t in skipped[:: max(1, skipped.size // 200)]:
        assert sync_cost(t, vo_t, vo_p, g, gp)[1] == 0


def test_unreasonable_scans_are_refused_with_the_reason(monkeypatch):
    vo_t, vo_p, g, gp, _ = _year_gap_case()
    monkeypatch.setattr(sync.scan, "_MAX_GRID_OFFSETS", 1000)
    with pytest.raises(SyncError, match=r"grid offsets .* narrow --offset-range or give --offset"):
        estimate_offset(vo_t, vo_p, g, gp)
    monkeypatch.undo()
    # VO poses with a year between two of them: the scan would sample the VO for a year
    vo_t2 = vo_t.copy()
    vo_t2[200:] += YEAR_S
    with pytest.raises(SyncError, match=r"largest gap is 3\.1536e\+07 s after pose 199"):
        estimate_offset(vo_t2, vo_p, g, gp)
    with pytest.raises(SyncError, match=r"given offset must be a finite number .* got nan"):
        estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_s=float("nan")))


def test_cli_refuses_a_scan_over_a_year_of_vo_in_one_line(tmp_path):
    vo_t, vo_p, g, gp, _ = _year_gap_case()
    vo_t = vo_t.copy()
    vo_t[200:] += YEAR_S
    write_tum_trajectory(tmp_path / "gap_tum.txt", _traj(vo_t, vo_p))
    lat, lon, h = from_local_m(gp, ORIGIN, "enu")
    (tmp_path / "gps.csv").write_text("".join(
        f"{t},{a:.9f},{o:.9f},{z:.3f}\n" for t, a, o, z in zip(g, lat, lon, h, strict=True)))
    r = run_geovo("evaluate", "--poses", tmp_path / "gap_tum.txt", "--gps", tmp_path / "gps.csv",
                  "--out", tmp_path / "out")
    assert_one_line_error(r, "gap_tum.txt", "largest gap", "after pose 199")


# ------------------------------------------------ class 3: clocks of any magnitude


def test_epoch_camera_clock_gives_the_same_offset_and_metrics():
    tf, world = _world(200.0)
    g = np.arange(0.0, 150.0)
    gp = _gps(tf, world, g, seed=5)
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=90.0)
    cfg = EvaluateConfig()
    rel = evaluate(_traj(vo_t, vo_p), _track(g, gp), cfg)
    for shift in (EPOCH_S, EPOCH_S + 0.123456):
        epoch = evaluate(_traj(vo_t + shift, vo_p), _track(g, gp), cfg)
        # offset_s is the GPS time of camera frame 0 whatever the clock's origin (issue 20)
        assert abs(epoch.metrics["offset_s"] - rel.metrics["offset_s"]) < 1e-4
        assert epoch.metrics["camera_t0_s"] == vo_t[0] + shift
        # epoch times carry ~2.4e-7 s rounding (float64 spacing at 1.7e9): at ~12 m/s that is
        # ~3 um per position, so the metrics agree to ~1e-6 relative, not to the last bit
        for key in ("mse_trans_m2", "mae_rot_deg", "ape_auto_rmse_m", "final_drift_percent",
                    "scale_error_median", "sync_cost"):
            assert epoch.metrics[key] == pytest.approx(rel.metrics[key], rel=1e-5), key


@pytest.mark.parametrize("shift_vo, shift_gps", [(EPOCH_S, EPOCH_S), (0.0, EPOCH_S),
                                                 (EPOCH_S, 1e6)])
def test_sync_offset_is_independent_of_clock_origins(shift_vo, shift_gps):
    tf, world = _world(200.0)
    g = np.arange(0.0, 150.0)
    gp = _gps(tf, world, g, seed=6)
    vo_t, vo_p = _vo(tf, world, 33.3, duration_s=90.0)
    base = estimate_offset(vo_t, vo_p, g, gp)
    moved = estimate_offset(vo_t + shift_vo, vo_p, g + shift_gps, gp)
    # before the fix the refinement stopped on the coarse grid at these magnitudes (~17 ms)
    assert abs(moved.offset_s - (base.offset_s + shift_gps - shift_vo)) < 1e-4
    assert moved.cost_m2 == pytest.approx(base.cost_m2, rel=1e-5)


def test_fer_frame_times_in_epoch_seconds_give_the_same_answer(fer_bumble, tmp_path):
    """Real drive: the frame-time file shifted to Unix epoch seconds (written to 1 us)."""
    times = np.loadtxt(fer_bumble / "frame_times.txt")
    (tmp_path / "epoch.txt").write_text("".join(f"{t + EPOCH_S:.6f}\n" for t in times))
    poses = fer_bumble / "vo" / "libviso2_lcd_corrected.txt"
    cfg = EvaluateConfig(frame_step=3)
    rel = evaluate(*load_inputs(poses, fer_bumble / "gps_track.gpx",
                                fer_bumble / "frame_times.txt", cfg)[:2], cfg).metrics
    epo = evaluate(*load_inputs(poses, fer_bumble / "gps_track.gpx", tmp_path / "epoch.txt",
                                cfg)[:2], cfg).metrics
    # the file's own 1 us rounding bounds the difference; the issue asks < 0.1 ms
    assert abs(epo["offset_s"] - rel["offset_s"]) < 1e-4  # GPS time of frame 0 (issue 20)
    for key in ("mse_trans_m2", "mae_rot_deg", "ape_auto_rmse_m", "scale_error_median"):
        assert epo[key] == pytest.approx(rel[key], rel=1e-4), key


# ------------------------------------------------ class 2: GPS without heights


def _write_drive_files(tmp_path, heights="all"):
    """Synthetic drive as KITTI poses + frame times + GPX; heights "all", "none" or "some"."""
    tf, world = _world(200.0, hill_m=4.0)
    g = np.arange(0.0, 150.0)
    gp = _gps(tf, world, g, seed=7)
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=90.0)
    write_kitti_poses(tmp_path / "poses.txt", _traj(vo_t, vo_p))
    (tmp_path / "times.txt").write_text("".join(f"{t:.6f}\n" for t in vo_t))
    lat, lon, h = from_local_m(gp, ORIGIN, "enu")
    t0 = datetime(2024, 5, 1, 12, 0, 0, tzinfo=UTC)
    pts = []
    for i, (t, la, lo, hh) in enumerate(zip(g, lat, lon, h, strict=True)):
        ele = "" if heights == "none" or (heights == "some" and i % 10 == 3) else \
            f"<ele>{hh:.3f}</ele>"
        stamp = (t0 + timedelta(seconds=float(t))).strftime("%Y-%m-%dT%H:%M:%SZ")
        pts.append(f'<trkpt lat="{la:.9f}" lon="{lo:.9f}">{ele}<time>{stamp}</time></trkpt>')
    (tmp_path / "gps.gpx").write_text(
        '<?xml version="1.0"?><gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1">'
        "<trk><trkseg>" + "".join(pts) + "</trkseg></trk></gpx>")
    return tmp_path / "poses.txt", tmp_path / "times.txt", tmp_path / "gps.gpx"


def _nmea_rmc(track: GpsTrack, path):
    """The track as RMC-only NMEA (RMC has no altitude field)."""
    lines = []
    t0 = datetime(2012, 10, 31, 15, 11, 13, tzinfo=UTC)
    for t, la, lo in zip(track.t_s, track.lat_deg, track.lon_deg, strict=True):
        ts = t0 + timedelta(seconds=float(t))
        lat = f"{int(abs(la)):02d}{(abs(la) % 1) * 60:09.6f}"
        lon = f"{int(abs(lo)):03d}{(abs(lo) % 1) * 60:09.6f}"
        body = (f"GPRMC,{ts:%H%M%S}.00,A,{lat},{'N' if la >= 0 else 'S'},{lon},"
                f"{'E' if lo >= 0 else 'W'},10.0,90.0,{ts:%d%m%y},,,A")
        lines.append(f"${body}*{nmea_checksum(body):02X}")
    path.write_text("\n".join(lines) + "\n")


def test_readers_give_nan_heights_for_logs_without_altitude(tmp_path):
    _, _, gpx = _write_drive_files(tmp_path, heights="none")
    track = read_gps(gpx)
    assert np.isnan(track.height_m).all() and len(track) == 150
    _nmea_rmc(track, tmp_path / "rmc.nmea")
    rmc = read_gps(tmp_path / "rmc.nmea")
    assert np.isnan(rmc.height_m).all()
    np.testing.assert_allclose(rmc.lat_deg, track.lat_deg, atol=1e-7)  # 6 minute decimals
    rows = [f"{t},{a:.9f},{o:.9f}" for t, a, o in zip(track.t_s, track.lat_deg, track.lon_deg,
                                                      strict=True)]
    variants = {
        "empty.csv": "t,lat,lon,h\n" + "".join(f"{r},\n" for r in rows),
        "nan.csv": "".join(f"{r},nan\n" for r in rows),
        "noh.csv": "time,latitude,longitude\n" + "".join(f"{r}\n" for r in rows),
        "three.csv": "".join(f"{r}\n" for r in rows),
    }
    for name, text in variants.items():
        (tmp_path / name).write_text(text)
        c = read_gps(tmp_path / name)
        assert np.isnan(c.height_m).all(), name
        np.testing.assert_array_equal(c.lat_deg, np.round(track.lat_deg, 9))
    gga = []
    for i, (la, lo) in enumerate(zip(track.lat_deg[:3], track.lon_deg[:3], strict=True)):
        alt = "" if i == 1 else "120.5"  # a GGA whose altitude field is empty
        body = (f"GPGGA,1200{i:02d}.00,{int(la):02d}{(la % 1) * 60:09.6f},N,"
                f"{int(lo):03d}{(lo % 1) * 60:09.6f},E,1,08,0.9,{alt},M,,M,,")
        gga.append(f"${body}*{nmea_checksum(body):02X}")
    (tmp_path / "gga.nmea").write_text("\n".join(gga) + "\n")
    h_gga = read_gps(tmp_path / "gga.nmea").height_m
    assert h_gga[0] == 120.5 and np.isnan(h_gga[1])
    (tmp_path / "inf.csv").write_text(f"{rows[0]},inf\n{rows[1]},1\n")
    with pytest.raises(DataError, match=r"inf\.csv: line 1: fix 0 has height inf"):
        read_gps(tmp_path / "inf.csv")


def test_no_heights_evaluates_in_the_horizontal_plane(tmp_path):
    poses, times, gpx = _write_drive_files(tmp_path, heights="none")
    cfg = EvaluateConfig()
    traj, track, _ = load_inputs(poses, gpx, times, cfg)
    res = evaluate(traj, track, cfg)
    m = res.metrics
    assert m["gps_dims"] == 2 and res.gps_dims == 2 and not any("height" in w
                                                                for w in m["warnings"])
    # Independent check of the 2-D offset: brute force J(tau) against the horizontal GPS
    # (z = 0) at 5 ms; the refined minimum must be within a frame step of it.
    gp = track_to_local_m(track, "enu")
    gp[:, 2] = 0.0
    taus = np.arange(m["offset_s"] - 1.0, m["offset_s"] + 1.0, 0.005)
    costs = [sync_cost(t, traj.timestamps_s, traj.positions_m, track.t_s, gp)[0] for t in taus]
    assert abs(m["offset_s"] - taus[int(np.nanargmin(costs))]) < 0.12
    assert abs(m["offset_s"] - 40.0) < 0.05  # the true offset (4 m hills: g^2/2 < 0.1 %)
    # 2-D scores: Δs and errors from east/north only, the VO height is not evaluated
    np.testing.assert_allclose(res.intervals.ds_gps_m,
                               np.linalg.norm(np.diff(gp[res.overlap, :2], axis=0), axis=1))
    assert np.all(res.vo_at_gps_aligned_m[:, 2] == 0) and np.isnan(res.vo_aligned_m[:, 2]).all()
    # se3 on noise-free VO: the errors are the GPS noise, 0.3 m per axis -> 0.42 m RMS in
    # the plane (plus its share in the fit); 3-D residuals would add the 4 m hills
    se3 = evaluate(traj, track, EvaluateConfig(align=AlignConfig(method="se3"))).metrics
    assert se3["ape_se3_rmse_m"] < 2 * 0.3 * np.sqrt(2)


def test_partial_heights_fall_back_to_2d_and_warn_once(tmp_path):
    poses, times, gpx = _write_drive_files(tmp_path, heights="some")
    cfg = EvaluateConfig()
    traj, track, _ = load_inputs(poses, gpx, times, cfg)
    some = evaluate(traj, track, cfg)
    none = evaluate(traj, GpsTrack(track.t_s, track.lat_deg, track.lon_deg,
                                   np.full(len(track), np.nan), source=track.source), cfg)
    hw = [w for w in some.metrics["warnings"] if "height" in w]
    assert len(hw) == 1 and "15 of 150 fixes have no height (first: fix 3)" in hw[0]
    assert some.metrics["gps_dims"] == 2
    # a mix is 2-D as a whole: exactly the answer without any height
    for key in ("offset_s", "mse_trans_m2", "mae_rot_deg", "ape_auto_rmse_m"):
        assert some.metrics[key] == none.metrics[key], key


def test_fer_drive_without_heights_in_three_formats(fer_bumble, tmp_path):
    """Real drive: GPX without <ele>, RMC-only NMEA and CSV with empty h all evaluate in 2-D
    and agree (the same horizontal fixes); the CLI writes gps_dims and the report note."""
    gpx = tmp_path / "noele.gpx"
    gpx.write_text(re.sub(r"\s*<ele>[^<]*</ele>", "", (fer_bumble / "gps_track.gpx").read_text()))
    track = read_gps(gpx)
    _nmea_rmc(track, tmp_path / "rmc.nmea")
    (tmp_path / "noh.csv").write_text("t,lat,lon,h\n" + "".join(
        f"{t},{a:.9f},{o:.9f},\n" for t, a, o in zip(track.t_s, track.lat_deg, track.lon_deg,
                                                 strict=True)))
    poses, times = fer_bumble / "vo" / "libviso2_lcd_corrected.txt", fer_bumble / "frame_times.txt"
    cfg = EvaluateConfig(frame_step=3)
    offsets = []
    for gps_file in (gpx, tmp_path / "rmc.nmea"):
        traj, trk, _ = load_inputs(poses, gps_file, times, cfg)
        m = evaluate(traj, trk, cfg).metrics
        assert m["gps_dims"] == 2
        offsets.append(m["offset_s"])
    out = tmp_path / "out"
    r = run_geovo("evaluate", "--poses", poses, "--frame-times", times, "--frame-step", 3,
                  "--gps", tmp_path / "noh.csv", "--out", out)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["gps_dims"] == 2
    assert "2-D evaluation" in (out / "report.html").read_text()
    offsets.append(m["offset_s"])
    # NMEA keeps 6 decimals of minutes (~2 mm): the same offset to well under a frame
    assert max(offsets) - min(offsets) < FRAME_INTERVAL_S / 10


# ------------------------------------------------ class 4: two clocks refused


def test_tum_stamps_and_frame_times_are_refused(tmp_path):
    poses, times, gpx = _write_drive_files(tmp_path)
    traj, _, _ = load_inputs(poses, gpx, times, EvaluateConfig())
    write_tum_trajectory(tmp_path / "poses_tum.txt", traj)
    before = (tmp_path / "poses_tum.txt").read_bytes()
    r = run_geovo("evaluate", "--poses", tmp_path / "poses_tum.txt", "--frame-times", times,
                  "--gps", gpx, "--out", tmp_path / "out")
    assert_one_line_error(r, "poses_tum.txt", "own timestamps", "--frame-times")
    assert not (tmp_path / "out").exists()
    assert (tmp_path / "poses_tum.txt").read_bytes() == before
    # either clock alone is fine: the TUM stamps time the poses as the frame times did
    tum, _, _ = load_inputs(tmp_path / "poses_tum.txt", gpx, None, EvaluateConfig())
    np.testing.assert_allclose(tum.timestamps_s, traj.timestamps_s, atol=1e-6)


# ------------------------------------------------ class 5: a GPS that never moves


def test_parked_gps_is_refused(tmp_path):
    tf, world = _world(200.0)
    g = np.arange(0.0, 150.0)
    rng = np.random.default_rng(9)
    parked = np.tile(world[2000], (g.size, 1)) + rng.normal(0, 1.5, (g.size, 3))  # receiver noise
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=90.0)
    with pytest.raises(DataError, match=r"synthetic\.gpx: the GPS never moves horizontally: "
                                        r"all 150 fixes lie within"):
        evaluate(_traj(vo_t, vo_p), _track(g, parked), EvaluateConfig())
    # a drive that parks only while the VO runs is refused too, naming the offset
    moving = _gps(tf, world, g)
    moving[30:140] = moving[30] + rng.normal(0, 0.5, (110, 3))
    with pytest.raises(DataError, match=r"never moves horizontally while the VO runs"):
        evaluate(_traj(vo_t, vo_p), _track(g, moving),
                 EvaluateConfig(sync=SyncConfig(offset_s=40.0)))


# ------------------------------------------------ class 7: compare folders


def test_compare_gives_every_input_its_own_folder_inside_out(tmp_path):
    poses, times, gpx = _write_drive_files(tmp_path)
    traj, _, _ = load_inputs(poses, gpx, times, EvaluateConfig())
    a, b, dots = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b, dots):
        d.mkdir()
    scaled = Trajectory(traj.poses.copy())
    scaled.poses[:, :3, 3] *= 1.1  # a different result, so a mix-up would show
    write_kitti_poses(a / "poses.txt", traj)
    write_kitti_poses(b / "poses.txt", scaled)
    (dots / "...txt").write_bytes((a / "poses.txt").read_bytes())  # stem ".."
    out = tmp_path / "work" / "out"
    r = run_geovo("compare", a / "poses.txt", b / "poses.txt", dots / "...txt",
                  "--frame-times", times, "--gps", gpx, "--out", out)
    assert r.returncode == 0, r.stderr
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert folders == ["a_poses", "b_poses", "c_poses"], folders
    assert sorted(p.name for p in (tmp_path / "work").iterdir()) == ["out"]  # nothing escaped
    header = (out / "compare.csv").read_text().splitlines()[0]
    assert header == "metric,a_poses,b_poses,c_poses"
    ma = json.loads((out / "a_poses" / "metrics.json").read_text())
    mb = json.loads((out / "b_poses" / "metrics.json").read_text())
    # the 10 % longer VO has a ~9 % lower Δs_gps/Δs_vo: the folders hold their own results
    assert mb["scale_error_median"] < 0.95 * ma["scale_error_median"]


def test_compare_names_are_distinct_safe_components():
    from geovo.commands.compare import _unique_names

    names = _unique_names([Path(".."), Path("x/.."), Path("compare.csv.txt"), Path("A/run.txt"),
                           Path("a/RUN.txt"), Path("run.txt"), Path("d/run.txt")])
    assert len({n.lower() for n in names}) == len(names)
    assert all(n and n not in (".", "..") and "/" not in n and not n.startswith(".")
               for n in names)
    assert "compare.csv" not in names  # the table's own file name stays free


def test_evaluate_and_compare_check_out_before_working(tmp_path):
    poses, times, gpx = _write_drive_files(tmp_path)
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    for cmd, extra in (("evaluate", ["--poses", poses]), ("compare", [poses, poses])):
        r = run_geovo(cmd, *extra, "--frame-times", times, "--gps", gpx, "--out", blocker)
        assert_one_line_error(r, "--out", "not a folder")
        r = run_geovo(cmd, *extra, "--frame-times", times, "--gps", gpx,
                      "--out", blocker / "sub")
        assert_one_line_error(r, "--out", "is a file")
    assert blocker.read_text() == "not a folder"
    r = run_geovo("compare", poses, tmp_path / "missing.txt", "--frame-times", times,
                  "--gps", gpx, "--out", tmp_path / "o")
    assert_one_line_error(r, "--poses", "missing.txt", "not found")
    assert not (tmp_path / "o").exists()  # refused before the first file was evaluated


# ------------------------------------------------ class 10: errors name the input


def test_maths_errors_name_the_files(tmp_path):
    poses, times, gpx = _write_drive_files(tmp_path)
    cfg = EvaluateConfig()
    traj, track, _ = load_inputs(poses, gpx, times, cfg)
    one = Trajectory(traj.poses[:1], traj.timestamps_s[:1])
    with pytest.raises(DataError, match=r"^p\.txt: the trajectory has 1 pose\(s\)"):
        evaluate(one, track, cfg, poses_name="p.txt")
    short = Trajectory(traj.poses[:100], traj.timestamps_s[:100])  # 12 s: ~12 fixes
    with pytest.raises(AlignmentError, match=r"^p\.txt vs .*gps\.gpx \(GPX.*\): only \d+ GPS "
                                             r"fixes .*first-n alignment needs at least 21"):
        evaluate(short, track, EvaluateConfig(align=AlignConfig(method="first-n", n_intervals=20)),
                 poses_name="p.txt")
    # a drive along one straight line: Umeyama cannot fix the roll about it; say which data
    def dist_m(t):
        return 10.0 * t + 3.0 * np.sin(t)

    vo_t = np.arange(0.0, 90.0, 0.12)
    vo_p = np.zeros((vo_t.size, 3))
    vo_p[:, 2] = dist_m(vo_t + 40.0) - dist_m(40.0)  # camera forward
    g = np.arange(0.0, 150.0)
    gp = np.column_stack([dist_m(g), np.zeros(g.size), np.zeros(g.size)])  # due east
    with pytest.raises(AlignmentError, match=r"^v\.txt vs synthetic\.gpx, \d+ GPS fixes inside "
                                             r".*degenerate.*lie on one straight line"):
        evaluate(_traj(vo_t, vo_p), _track(g, gp),
                 EvaluateConfig(align=AlignConfig(method="se3")), poses_name="v.txt")


def test_range_errors_print_plain_numbers(tmp_path):
    (tmp_path / "bad.csv").write_text("0,95.0,15.0,100\n1,45.0,15.0,100\n")
    with pytest.raises(DataError) as err:
        read_gps(tmp_path / "bad.csv")
    assert "lat=95.0," in str(err.value) and "np.float64" not in str(err.value)
    with pytest.raises(SyncError) as err:
        estimate_offset(np.array([0.0, 2.0, 1.0]), np.zeros((3, 3)), np.arange(5.0),
                        np.zeros((5, 3)))
    assert "has 1.0 after 2.0" in str(err.value)


def test_reports_print_epoch_scale_offsets_to_the_millisecond():
    """Epoch-scale numbers (clock_t0_s of an epoch camera clock, offsets of old metrics)
    must still read to the millisecond: 6 significant digits would hide them."""
    from geovo.report.html import fmt_value

    assert fmt_value(-1699999996.9462) == "-1699999996.946"
    assert fmt_value(3.0538123) == "3.05381"  # ordinary values keep 6 significant digits
