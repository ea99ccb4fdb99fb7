"""simulate drive truth for scoring a fusion (issue 22): per-frame true poses in ENU and WGS84,
the GPS error drawn split into bias and white parts, and the bias RMS (the fusion's floor)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.geo import to_local_m
from geovo.sim.config import DriveConfig
from geovo.sim.drive import simulate_drive, write_drive_files


def test_truth_frames_and_gps_error(tmp_path):
    cfg = DriveConfig.model_validate({
        "motion": {**DriveConfig().motion.model_dump(), "duration_s": 6.0},
        "gps": {"bias_sigma_m": 0.5, "error_correlation_s": 60.0, "jitter_sigma_m": 0.5},
        "render": {"enabled": False}})
    data = simulate_drive(cfg)
    # the VO is not what is checked here: the true key-frame poses stand in for it (fast)
    write_drive_files(tmp_path, data, vo_sim=data.true_vo_poses)
    rows = list(csv.DictReader((tmp_path / "truth_frames.csv").open()))
    assert len(rows) == data.frame_times_s.size
    p = np.array([[float(r[k]) for k in ("x_east_m", "y_north_m", "z_up_m")] for r in rows])
    np.testing.assert_allclose(p, data.poses_world[:, :3, 3], atol=1e-9)
    lat = np.array([float(r["lat_deg"]) for r in rows])
    lon = np.array([float(r["lon_deg"]) for r in rows])
    h = np.array([float(r["h_m"]) for r in rows])
    back = to_local_m(lat, lon, h, "enu", origin=(cfg.gps.origin_lat_deg,
                                                  cfg.gps.origin_lon_deg, cfg.gps.origin_height_m))
    np.testing.assert_allclose(back, p, atol=1e-6)  # pymap3d round trip: sub-micrometre
    q = np.array([[float(r[k]) for k in ("qx", "qy", "qz", "qw")] for r in rows])
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), data.poses_world[:, :3, :3],
                               atol=1e-9)
    t_gps = np.array([float(r["t_gps_s"]) for r in rows])
    np.testing.assert_allclose(t_gps, data.offset_s + data.frame_times_s, atol=1e-9)

    err_rows = list(csv.DictReader((tmp_path / "truth_gps_error.csv").open()))
    assert len(err_rows) == len(data.gps)

    def col(*names):
        return np.array([[float(r[n]) for n in names] for r in err_rows])

    true = col("true_e_m", "true_n_m", "true_u_m")
    bias = col("bias_e_m", "bias_n_m", "bias_u_m")
    white = col("white_e_m", "white_n_m", "white_u_m")
    np.testing.assert_allclose(true + bias + white, data.gps_local_m, atol=1e-9)
    doc = json.loads((tmp_path / "truth.json").read_text())
    drawn = doc["gps_error_drawn"]
    floor = np.sqrt(np.mean(np.sum(bias[:, :2] ** 2, axis=1)))
    assert drawn["bias_rms_horizontal_m"] == pytest.approx(floor, rel=1e-12)
    assert doc["files"]["truth_frames"] == "truth_frames.csv"
    assert "offset_s" in doc and "vo_to_enu" in doc  # the old fields stay
