"""Issue 10 end to end: simulator options, evaluate CLI options, fer-bumble straight start."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from geovo.config import EvaluateConfig
from geovo.evaluation import evaluate, load_inputs
from geovo.io.gps import write_gpx
from geovo.io.poses import write_kitti_poses
from geovo.io.timestamps import write_frame_times
from geovo.sim.config import DriveConfig, GpsConfig, MotionConfig, RenderConfig
from geovo.sim.drive import simulate_drive, truth_document
from geovo.types import Trajectory


def run_geovo(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "geovo", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def test_straight_start_drive_is_straight_then_turns():
    cfg = DriveConfig(motion=MotionConfig(kind="turns", length_m=200, start_straight_m=80,
                                          turn_angles_deg=(90.0,), straight_m=500),
                      render=RenderConfig(enabled=False))
    d = simulate_drive(cfg)
    s = d.motion.distance_m(d.frame_times_s)
    head = d.motion.poses(d.frame_times_s)[:, :3, 2]  # optical axis = direction of travel
    before, after = head[s < 79.0], head[s > 80.0 + np.pi / 2 * 25.0 + 1.0]
    np.testing.assert_allclose(before, before[:1].repeat(len(before), 0), atol=1e-9)
    turn = np.degrees(np.arccos(np.clip(before[0] @ after[-1], -1, 1)))
    assert abs(turn - 90.0) < 1e-6


def test_simulate_drive_cli_records_gps_model_lever_arm_and_clock(tmp_path):
    out = tmp_path / "sim"
    r = run_geovo("simulate", "drive", "--out", out, "--no-render", "--duration-s", 2,
                  "--gps-bias-sigma", 1.0, "--gps-bias-tau", 30, "--gps-white-sigma", 0.3,
                  "--gps-vertical-factor", 1.5, "--lever-arm", 0, -0.5, -1.2,
                  "--clock-drift-ppm", 60, "--start-straight", 50)
    assert r.returncode == 0, r.stderr
    truth = json.loads((out / "truth.json").read_text())
    assert truth["clock_drift_ppm"] == 60.0
    g = truth["gps"]
    assert (g["bias_sigma_per_axis_m"], g["bias_tau_s"], g["white_sigma_m"],
            g["vertical_factor"]) == (1.0, 30.0, 0.3, 1.5)
    assert g["lever_arm_m"] == [0.0, -0.5, -1.2]
    assert truth["drive"]["start_straight_m"] == 50.0
    r = run_geovo("simulate", "drive", "--out", tmp_path / "bad", "--no-render",
                  "--gps-bias-sigma", -1)
    assert r.returncode == 2 and "Traceback" not in r.stderr  # a usage error, in words:
    assert "'--gps-bias-sigma'" in r.stderr and "greater than or equal to 0" in r.stderr


def test_evaluate_cli_new_options_and_outputs(tmp_path):
    # the simulator's files without its feature-track VO run (the slow part of simulate drive)
    sim = tmp_path / "sim"
    sim.mkdir()
    d = simulate_drive(DriveConfig(gps=GpsConfig(lever_arm_m=(0.0, -0.5, -1.2)),
                                   render=RenderConfig(enabled=False)))
    write_kitti_poses(sim / "poses_true.txt",
                      Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices]))
    write_frame_times(sim / "frame_times.txt", d.frame_times_s)
    write_gpx(sim / "gps.gpx", d.gps)
    (sim / "truth.json").write_text(json.dumps(truth_document(d, {})))
    out = tmp_path / "ev"
    r = run_geovo("evaluate", "--poses", sim / "poses_true.txt", "--frame-times",
                  sim / "frame_times.txt", "--frame-step", 3, "--gps", sim / "gps.gpx",
                  "--lever-arm", 0, -0.5, -1.2, "--clock", "affine", "--align-distance", 200,
                  "--out", out)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    truth = json.loads((sim / "truth.json").read_text())
    lo, hi = m["offset_ci_s"]
    assert lo < m["offset_s"] < hi
    assert m["clock_model"] == "affine" and isinstance(m["clock_drift_ppm"], float)
    assert m["align_method"] == "auto" and len(m["align_window"]) == 2
    assert m["align_rotation_ci_deg"] > 0 and m["lever_arm_m"] == [0.0, -0.5, -1.2]
    assert abs(m["offset_s"] - truth["offset_s"]) < 0.02
    cfg = json.loads((out / "config.json").read_text())["evaluate"]
    assert cfg["align"]["refine_distance_m"] == 200.0 and cfg["sync"]["clock"] == "affine"
    assert (out / "figures" / "sync_rate.png").stat().st_size > 1000
    help_text = run_geovo("evaluate", "--help").stdout
    for opt in ("--lever-arm", "--clock", "--align-distance", "auto"):
        assert opt in help_text
    bad = run_geovo("evaluate", "--poses", sim / "poses_true.txt", "--frame-times",
                    sim / "frame_times.txt", "--gps", sim / "gps.gpx", "--clock", "linear")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "'--clock'" in bad.stderr and "'linear' is not one of 'offset', 'affine'" in bad.stderr


def test_fer_bumble_straight_start_default_alignment(fer_bumble):
    """Issue acceptance: cut to start on its longest straight, the default stays on the GPS."""
    cfg = EvaluateConfig(frame_step=3)
    traj, gps, _ = load_inputs(fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
                               fer_bumble / "gps_track.gpx", fer_bumble / "frame_times.txt", cfg)
    ft = np.loadtxt(fer_bumble / "frame_times.txt")[1410:]
    poses = traj.poses[470:]
    cut = Trajectory(np.linalg.inv(poses[0])[None] @ poses, (ft - ft[0])[: 3 * len(poses) - 2: 3])
    res = evaluate(cut, gps, cfg)
    assert res.metrics["ape_auto_rmse_m"] <= 20.0
    assert res.metrics["final_drift_percent"] <= 5.0
    assert res.metrics["align_window"][0] == 0
