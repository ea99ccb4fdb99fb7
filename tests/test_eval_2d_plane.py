"""2-D is 2-D (issue 20 point 3): without GPS heights the scores live in the horizontal
plane of the local tangent frame, with no Earth-curvature term on either side.

The old code put height-less fixes at height 0 and kept their ENU up, which falls by
~d^2/2R with the distance d from the origin, while the VO height was zeroed: a VO that
equals the GPS scored metres of APE on a 7.7 km drive.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pymap3d
import pytest

from geovo.align import CAMERA_TO_LEVEL
from geovo.config import AlignConfig, EvaluateConfig
from geovo.evaluation import evaluate
from geovo.io.gps import read_gps
from geovo.types import Trajectory

LAT0, LON0 = 45.80, 15.97  # Zagreb, like fer-bumble
OFFSET_S = 40.0  # GPS time of camera frame 0


def _long_drive(tmp_path):
    """A curvy ~8 km drive at 5 Hz with changing speed (so the Δs offset is observable),
    its 1 Hz fixes written as GPX without <ele>, read back through the reader."""
    t = np.arange(0.0, 770.0, 0.2)
    heading = 0.6 * np.sin(t / 90.0) + 0.3 * np.sin(t / 23.0)
    v = 10.0 + 4.0 * np.sin(t / 37.0) + 2.0 * np.sin(t / 11.0)
    x, y = np.cumsum(v * 0.2 * np.cos(heading)), np.cumsum(v * 0.2 * np.sin(heading))
    lat, lon, _ = pymap3d.enu2geodetic(x, y, np.zeros_like(x), LAT0, LON0, 0.0)
    gi = np.arange(0, t.size, 5)
    t0 = datetime(2024, 5, 1, 12, 0, 0, tzinfo=UTC)
    pts = "".join(
        f'<trkpt lat="{lat[i]:.12f}" lon="{lon[i]:.12f}">'
        f"<time>{(t0 + timedelta(seconds=float(t[i]))).strftime('%Y-%m-%dT%H:%M:%SZ')}</time>"
        "</trkpt>" for i in gi)
    gpx = tmp_path / "noele.gpx"
    gpx.write_text('<?xml version="1.0"?><gpx version="1.1" '
                   'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>'
                   f"{pts}</trkseg></trk></gpx>")
    track = read_gps(gpx)
    assert np.isnan(track.height_m).all() and len(track) == gi.size
    return t, np.asarray(lat), np.asarray(lon), track


def _pseudo_vo(t, lat, lon, track, keep_up: bool) -> Trajectory:
    """VO = the GPS track in ENU (pymap3d, the reference tool, origin the first fix, height
    0), in camera axes (x right, y down, z forward), timed on the camera clock. keep_up:
    keep the ENU up (the curvature drop a car on a level road really has in a fixed frame)."""
    e, n, u = pymap3d.geodetic2enu(lat, lon, np.zeros_like(lat), track.lat_deg[0],
                                   track.lon_deg[0], 0.0)
    enu = np.column_stack((e, n, u if keep_up else np.zeros_like(u)))
    poses = np.tile(np.eye(4), (t.size, 1, 1))
    poses[:, :3, :3] = CAMERA_TO_LEVEL.T
    poses[:, :3, 3] = enu @ CAMERA_TO_LEVEL  # = CAMERA_TO_LEVEL.T @ p per row
    # the camera starts OFFSET_S after the first fix, its clock at 0 (offset_s is the GPS
    # time of camera frame 0)
    keep = t >= OFFSET_S
    return Trajectory(poses[keep], t[keep] - OFFSET_S)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    return _long_drive(tmp_path_factory.mktemp("drive2d"))


def test_drive_is_long_and_the_old_curvature_term_was_metres(drive):
    t, lat, lon, track = drive
    e, n, u = pymap3d.geodetic2enu(track.lat_deg, track.lon_deg, 0 * track.lat_deg,
                                   track.lat_deg[0], track.lon_deg[0], 0.0)
    length_m = float(np.sum(np.hypot(np.diff(e), np.diff(n))))
    assert length_m >= 7000.0
    # what the old code compared the zeroed VO height with: -d^2/2R, metres at the far end
    d = np.hypot(e, n)
    np.testing.assert_allclose(u, -d**2 / (2 * 6.371e6), rtol=5e-3, atol=1e-3)
    assert u.min() < -3.0


@pytest.mark.parametrize(("method", "keep_up"), [
    ("se3", False), ("se3", True), ("auto", True), ("first-n", True), ("yaw", True)])
def test_pseudo_vo_equal_to_the_gps_scores_zero_in_2d(drive, method, keep_up):
    t, lat, lon, track = drive
    traj = _pseudo_vo(t, lat, lon, track, keep_up)
    res = evaluate(traj, track, EvaluateConfig(align=AlignConfig(method=method)))
    m = res.metrics
    assert m["gps_dims"] == 2
    assert abs(m["offset_s"] - OFFSET_S) < 1e-3
    # issue 20 acceptance: 2-D APE of a VO that equals the GPS below 1 cm. With keep_up the
    # VO bowl (4 m deep) is fitted onto the plane: the tilt that best fits it is
    # ~L/2R = 6e-4 rad, which moves points horizontally by tilt x height ~ 3 mm at most.
    # flat VO: only the GPX rounding to 1e-12 deg (0.1 um) remains, which first-n's 40 m
    # lever would amplify ~200x over 7 km
    bound_m = 0.01 if keep_up else 1e-4
    # the absolute errors are named by the alignment that was used (first-n: first_n)
    assert m["ape_alignment"] == method
    name = {"se3": "se3", "auto": "auto", "first-n": "first_n", "yaw": "yaw"}[method]
    rmse, worst = m[f"ape_{name}_rmse_m"], m[f"ape_{name}_max_m"]
    assert rmse < bound_m and worst < bound_m, worst
    assert m["final_drift_percent"] < bound_m / 7000.0 * 100.0  # the same bound over 7 km
    # the interval scores (Table I's MSE/MAE) and every figure's arrays: horizontal only
    assert m["mse_trans_m2"] < bound_m**2
    assert np.nanmax(res.position_errors_m) < bound_m
    assert np.isnan(res.gps_local_m[:, 2]).all() and np.isnan(res.vo_aligned_m[:, 2]).all()
    gps_xy = res.gps_local_m[res.overlap, :2]
    assert np.max(np.linalg.norm(res.vo_at_gps_aligned_m[:, :2] - gps_xy, axis=1)) < bound_m
