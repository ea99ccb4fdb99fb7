"""geovo.fuse (METHOD §9): the graph's covariance is honest, the CLI writes what it promises,
bad inputs fail in one line."""

from __future__ import annotations

import json

import geojson
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from fuse_samples import drive
from geovo import cli
from geovo.config import FuseConfig
from geovo.errors import DataError
from geovo.fuse import fuse
from geovo.fuse.attitude import heading_pitch_roll_deg
from geovo.io.geoexport import FUSED_COLUMNS
from geovo.io.gps import write_gpx
from geovo.io.poses import read_tum_trajectory, write_kitti_poses
from geovo.io.timestamps import write_frame_times

MODEL = FuseConfig(vo_noise="config", gps_sigma_m=0.5, bias_sigma_m=0.5, bias_tau_s=60.0)
# a wrong initial rotation (the alignment is only the initial guess)
TILT = Rotation.from_euler("xyz", [1.0, 1.0, 3.0], degrees=True).as_matrix()


def _fuse(d: dict, cfg: FuseConfig = MODEL, **kw):
    return fuse(d["traj"], d["gps"], d["timing"], TILT @ d["truth_rot"][0],
                d["truth_p"][0] + 1.0, cfg, **kw)


def test_position_error_matches_covariance_straight_drive():
    """NEES of the middle key-frame's position over independent drives: the sum of N of them
    is chi-square with 3N dof when the covariance is honest (the drives are independent, the
    key-frames of one drive are not). Two-sided 99.8 % interval of that chi-square."""
    n = 8
    nees = []
    for seed in range(n):
        d = drive(seed, duration_s=15.0)
        r = _fuse(d)
        k = len(r.key_t_cam_s) // 2
        e = r.key_poses[k, :3, 3] - d["truth_p"][k]
        nees.append(float(e @ np.linalg.solve(r.key_cov_enu_m2[k], e)))
    lo, hi = chi2.ppf([0.001, 0.999], 3 * n)
    assert lo < sum(nees) < hi, (sum(nees), lo, hi)


def test_fusion_beats_gps_and_follows_a_turn():
    """In a steady turn the fused positions are closer to the truth than the fixes (white
    0.5 m per axis plus bias), and the heading follows the truth within a few sigma."""
    d = drive(1, duration_s=30.0, yaw_rate_dps=6.0, bias_m=0.0, white_m=0.5)
    r = _fuse(d, MODEL.model_copy(update={"bias_sigma_m": 0.0}))
    err = np.linalg.norm((r.key_poses[:, :3, 3] - d["truth_p"])[:, :2], axis=1)
    # white GPS alone: horizontal RMS sqrt(2) x 0.5 = 0.71 m; fusing ~8 fixes per VO-smooth
    # stretch must do far better (the exact factor depends on the VO noise)
    assert np.sqrt(np.mean(err**2)) < 0.4
    h_fused, _, _ = heading_pitch_roll_deg(r.key_poses[:, :3, :3])
    h_true, _, _ = heading_pitch_roll_deg(d["truth_rot"])
    dh = (h_fused - h_true + 180.0) % 360.0 - 180.0
    assert np.sqrt(np.mean(dh**2)) < 0.5


def test_attitude_conventions():
    """Heading clockwise from north, pitch nose up, roll right side down (METHOD §9)."""
    from fuse_samples import LEVEL_NORTH

    east = Rotation.from_euler("z", -90, degrees=True).as_matrix() @ LEVEL_NORTH
    up = Rotation.from_euler("x", 10, degrees=True).as_matrix() @ LEVEL_NORTH  # nose up
    # roll about the optical axis (camera z): right side (camera +x) goes down
    right_down = LEVEL_NORTH @ Rotation.from_euler("z", 5, degrees=True).as_matrix()
    h, p, r = heading_pitch_roll_deg(np.stack([LEVEL_NORTH, east, up, right_down]))
    np.testing.assert_allclose(h[:3], [0.0, 90.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(p[:3], [0.0, 0.0, 10.0], atol=1e-9)
    assert r[3] == pytest.approx(5.0)  # camera y is down: +z rotation tips +x towards +y (down)


def test_outage_is_bridged_with_growing_sigma():
    """A 15 s GPS outage: the VO carries the poses through and the covariance grows inside
    it (largest mid-outage, where the VO has drifted furthest from both ends)."""
    d = drive(2, duration_s=30.0, yaw_rate_dps=3.0)
    full = _fuse(d)
    g = d["gps"]
    d["gps"] = g.subset((g.t_s < 8.0) | (g.t_s > 23.0))
    r = _fuse(d)
    sig = np.sqrt(r.key_cov_enu_m2[:, 0, 0] + r.key_cov_enu_m2[:, 1, 1])
    sig_full = np.sqrt(full.key_cov_enu_m2[:, 0, 0] + full.key_cov_enu_m2[:, 1, 1])
    t_gps = d["timing"].gps_time_s(r.key_t_cam_s)
    mid = int(np.argmin(np.abs(t_gps - 15.5)))
    edge = int(np.argmin(np.abs(t_gps - 8.0)))
    assert sig[mid] > sig[edge] and sig[mid] > sig_full[mid]
    err = np.linalg.norm(r.key_poses[mid, :3, 3] - d["truth_p"][mid])
    assert err < 3 * sig[mid] * 1.6  # 3 sigma of a 3-D error (radius; 1.6 ~ sqrt(3 dof)/1.1)
    assert len(r.frame) == len(r.key_t_cam_s)


def test_vo_gap_warns_and_bad_fixes_are_left_out():
    d = drive(3, duration_s=30.0, yaw_rate_dps=6.0)
    tr = d["traj"]
    t = tr.timestamps_s.copy()
    t[120:] += 3.0  # the VO lost 3 s
    d["traj"] = tr.with_timestamps(t)
    g = d["gps"]
    hdop = g.hdop.copy()
    hdop[5] = 50.0
    d["gps"] = type(g)(g.t_s, g.lat_deg, g.lon_deg, g.height_m, hdop)
    r = _fuse(d)
    assert any("gap" in w and "bridged by the GPS" in w for w in r.warnings)
    assert any("left out as bad" in w and "HDOP > 10" in w for w in r.warnings)
    assert 5 not in r.fix_index


def test_epoch_camera_stamps_fuse_like_stamps_from_zero():
    """The same drive with the camera clock at epoch seconds (frame 0 at 1.7e9 s, the
    timing's camera_t0_s saying so, as evaluate's metrics do) fuses to the same poses as
    with the clock from 0, with and without a clock rate: the fix -> camera time inverse
    must undo gps_time_s exactly (it once left c0 out, and epoch frame times found no fix).
    Tolerance: 1.7e9 s carries ~2e-7 s of float resolution, ~3e-6 m at 14 m/s."""
    from dataclasses import replace

    from geovo.types import Trajectory

    d = drive(3, duration_s=20.0, yaw_rate_dps=4.0)
    epoch = 1.7e9
    for rate in (0.0, 50e-6):
        # 13 ms off the drive's own offset: no fix exactly midway between two key-frames,
        # where rounding at epoch magnitudes may pick the other neighbour (mm apart)
        zero = replace(d["timing"], offset_s=d["timing"].offset_s + 0.013, clock_rate=rate)
        shifted = replace(zero, camera_t0_s=epoch, clock_t0_s=epoch)
        a = fuse(d["traj"], d["gps"], zero, TILT @ d["truth_rot"][0], d["truth_p"][0] + 1.0,
                 MODEL)
        t_epoch = Trajectory(d["traj"].poses, d["traj"].timestamps_s + epoch)
        b = fuse(t_epoch, d["gps"], shifted, TILT @ d["truth_rot"][0], d["truth_p"][0] + 1.0,
                 MODEL)
        assert len(b.fix_index) == len(a.fix_index) > 10
        np.testing.assert_allclose(b.key_poses[:, :3, 3], a.key_poses[:, :3, 3], atol=1e-4)


def test_too_few_fixes_is_one_line():
    d = drive(4)
    d["gps"] = d["gps"].subset(np.arange(len(d["gps"])) < 2)
    with pytest.raises(DataError, match=r"only \d+ good GPS fixes .* at least 3"):
        _fuse(d)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict:
    w = tmp_path_factory.mktemp("fuse")
    d = drive(5, duration_s=40.0, yaw_rate_dps=4.0, speed_mps=12.0)
    write_kitti_poses(w / "poses.txt", d["traj"])
    write_frame_times(w / "times.txt", d["traj"].timestamps_s)
    write_gpx(w / "gps.gpx", d["gps"])
    return {"dir": w, "offset": d["timing"].offset_s, "n": len(d["traj"])}


def _run(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    monkeypatch.setattr("sys.argv", ["geovo", *argv])
    code = 0
    try:
        cli.main()
    except SystemExit as e:
        code = int(e.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_fuse_outputs(inputs, tmp_path, monkeypatch, capsys):
    w = inputs["dir"]
    out = tmp_path / "out"
    code, _, err = _run(monkeypatch, capsys, "fuse", "--poses", str(w / "poses.txt"),
                        "--frame-times", str(w / "times.txt"), "--gps", str(w / "gps.gpx"),
                        "--offset", repr(float(inputs["offset"])), "--crs", "EPSG:32633",
                        "--bias-sigma", "0.5", "--bias-tau", "60", "--out", str(out))
    assert code == 0, err
    for name in ("fused_poses.txt", "fused_kitti.txt", "frames_georef.csv", "tracks.geojson",
                 "tracks.kml", "vo.gpx", "map.html", "metrics.json", "figures/fused_residuals.png"):
        assert (out / name).is_file(), name
    fc = geojson.loads((out / "tracks.geojson").read_text())
    assert fc.is_valid, fc.errors()
    kinds = [f["properties"]["kind"] for f in fc["features"]]
    assert "fused_track" in kinds
    header = (out / "frames_georef.csv").read_text().splitlines()[0].split(",")
    assert set(FUSED_COLUMNS) <= set(header)
    assert {"fused_easting_m", "fused_northing_m"} <= set(header)
    tum = read_tum_trajectory(out / "fused_poses.txt")
    assert len(tum) == inputs["n"]
    # TUM times are GPS times: camera time + offset
    np.testing.assert_allclose(tum.timestamps_s[0], inputs["offset"], atol=1e-9)
    m = json.loads((out / "metrics.json").read_text())
    for k in ("fused_gps_residual_rms_m", "fused_nees", "fused_vo_noise", "fused_gps_bias"):
        assert k in m
    assert "fused (VO + GPS)" in (out / "vo.gpx").read_text()
    assert "fused (VO + GPS)" in (out / "map.html").read_text()


@pytest.mark.parametrize(("extra", "words"), [
    (("--offset", "1", "--from", "{w}"), "give --offset or --from, not both"),
    (("--frame-times", "{w}/missing.txt"), "--frame-times {w}/missing.txt: file not found"),
    (("--bias-tau", "0"), "Invalid value for '--bias-tau'"),
    (("--no-estimate-scale", "--scale-walk", "1e-3"),
     "--scale-walk is the VO scale state's walk, and --no-estimate-scale leaves that state "
     "out: give one of them"),
])
def test_cli_bad_inputs_one_line(inputs, tmp_path, monkeypatch, capsys, extra, words):
    w = inputs["dir"]
    argv = ["fuse", "--poses", str(w / "poses.txt"), "--gps", str(w / "gps.gpx"),
            "--out", str(tmp_path / "o")]
    if "--frame-times" not in extra:
        argv += ["--frame-times", str(w / "times.txt")]
    argv += [a.format(w=w) for a in extra]
    code, _, err = _run(monkeypatch, capsys, *argv)
    assert code in (1, 2)
    assert len(err.strip().splitlines()) == 1, err
    assert words.format(w=w) in err
    assert "Traceback" not in err


def test_evaluate_fuse_writes_fused_outputs(inputs, tmp_path, monkeypatch, capsys):
    w = inputs["dir"]
    out = tmp_path / "ev"
    code, _, err = _run(monkeypatch, capsys, "evaluate", "--poses", str(w / "poses.txt"),
                        "--frame-times", str(w / "times.txt"), "--gps", str(w / "gps.gpx"),
                        "--offset", repr(float(inputs["offset"])), "--fuse", "--fuse-scale",
                        "--out", str(out))
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    # the initial alignment's APE under its name (default auto), no unnamed one
    assert "fused_nees" in m and m["ape_alignment"] == "auto" and "ape_auto_rmse_m" in m
    assert "ape_rmse_m" not in m
    assert m["fused_vo_scale_sigma"] > 0  # --fuse-scale: the scale state is in the fusion
    assert (out / "fused_poses.txt").is_file() and (out / "figures/fused_residuals.png").is_file()
    assert "Fusion (VO + GPS factor graph)" in (out / "report.html").read_text()
    header = (out / "frames_georef.csv").read_text().splitlines()[0].split(",")
    assert header[-len(FUSED_COLUMNS):] == list(FUSED_COLUMNS)


def test_cli_fuse_estimate_scale(inputs, tmp_path, monkeypatch, capsys):
    """--estimate-scale: metrics.json carries the scale state (a VO of the right scale here:
    1 within 3 sigma) and config.json the setting; the console line prints it."""
    w = inputs["dir"]
    out = tmp_path / "out"
    code, stdout, err = _run(monkeypatch, capsys, "fuse", "--poses", str(w / "poses.txt"),
                             "--frame-times", str(w / "times.txt"), "--gps", str(w / "gps.gpx"),
                             "--offset", repr(float(inputs["offset"])), "--estimate-scale",
                             "--scale-walk", "5e-4", "--out", str(out))
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert abs(m["fused_vo_scale"] - 1.0) < 3 * m["fused_vo_scale_sigma"], m["fused_vo_scale"]
    assert m["fused_vo_scale_walk_per_sqrt_m"] == 5e-4
    assert json.loads((out / "config.json").read_text())["fuse"]["estimate_scale"] is True
    assert "VO scale (true step / VO step)" in stdout


def test_cli_fuse_scale_state_is_the_default(inputs, tmp_path, monkeypatch, capsys):
    """No flag: the scale state is in the fusion (FuseConfig's default since a 0.4 % short VO
    fused no better than the GPS without it); --no-estimate-scale leaves it out."""
    w = inputs["dir"]
    base = ["fuse", "--poses", str(w / "poses.txt"), "--frame-times", str(w / "times.txt"),
            "--gps", str(w / "gps.gpx"), "--offset", repr(float(inputs["offset"]))]
    code, stdout, err = _run(monkeypatch, capsys, *base, "--out", str(tmp_path / "on"))
    assert code == 0, err
    m = json.loads((tmp_path / "on" / "metrics.json").read_text())
    assert m["fused_vo_scale_sigma"] > 0 and "VO scale (true step / VO step)" in stdout
    assert json.loads((tmp_path / "on" / "config.json").read_text())["fuse"]["estimate_scale"]
    code, stdout, err = _run(monkeypatch, capsys, *base, "--no-estimate-scale", "--out",
                             str(tmp_path / "off"))
    assert code == 0, err
    m = json.loads((tmp_path / "off" / "metrics.json").read_text())
    assert "fused_vo_scale" not in m and "VO scale" not in stdout
    cfg = json.loads((tmp_path / "off" / "config.json").read_text())["fuse"]
    assert cfg["estimate_scale"] is False


def test_evaluate_fuse_scale_needs_fuse(inputs, tmp_path, monkeypatch, capsys):
    w = inputs["dir"]
    code, _, err = _run(monkeypatch, capsys, "evaluate", "--poses", str(w / "poses.txt"),
                        "--frame-times", str(w / "times.txt"), "--gps", str(w / "gps.gpx"),
                        "--fuse-scale", "--out", str(tmp_path / "ev"))
    assert code == 1
    assert len(err.strip().splitlines()) == 1, err
    assert "--fuse-scale/--no-fuse-scale set the fusion's VO scale state: give it with --fuse" \
        in err
