"""The "vo" task's scoring plumbing on real data, with the VO replaced by known trajectories.

A stand-in `run_to_dir` writes either the ground truth itself (a perfect VO: every
error must vanish) or the published libviso2 output of the FER drive (the GPS
metrics must equal those of `evaluate_files` called directly on the same files).
"""

from __future__ import annotations

import json
import shutil
import sys
import textwrap
import types

import numpy as np
import pytest

from geovo.experiment.runner import run_experiment
from geovo.experiment.spec import load_experiment
from geovo.io.poses import read_kitti_poses, write_kitti_poses
from geovo.types import Trajectory


@pytest.fixture
def fake_vo(monkeypatch):
    """Install geovo.vo.pipeline.run_to_dir writing poses chosen by the dataset folder."""
    calls = []

    def run_to_dir(dataset_dir, out_dir, cfg):
        calls.append(cfg)
        out_dir.mkdir(parents=True, exist_ok=True)
        gt = dataset_dir / "poses.txt"
        if gt.exists():  # KITTI: the ground truth at the key-frames = a perfect VO
            poses = read_kitti_poses(gt).poses[:: cfg.frame_step]
            write_kitti_poses(out_dir / "poses_kitti.txt", Trajectory(poses))
        else:
            shutil.copy(dataset_dir / "vo" / "libviso2_lcd_corrected.txt",
                        out_dir / "poses_kitti.txt")

    mod = types.ModuleType("geovo.vo.pipeline")
    mod.run_to_dir = run_to_dir
    monkeypatch.setitem(sys.modules, "geovo.vo.pipeline", mod)
    return calls


def test_perfect_vo_on_kitti06_scores_zero(tmp_path, kitti06, fake_vo):
    exp = tmp_path / "e.yaml"
    exp.write_text(textwrap.dedent(f"""
        task: vo
        datasets:
          - name: kitti06
            path: {kitti06}
            ground_truth: {kitti06 / "poses.txt"}
        axes:
          disparity_floor_px: [1.0, 0.01]
          frame_step: [2]
    """))
    out = run_experiment(load_experiment(exp), tmp_path / "out", workers=0)
    assert not out.failed, out.failed
    # The short alias reached the nested VO config field.
    assert sorted(c.estimator.disparity_floor_px for c in fake_vo) == [0.01, 1.0]
    r = json.loads((tmp_path / "out" / "kitti06__disparity_floor_px=1.0__frame_step=2"
                    / "result.json").read_text())
    m = r["metrics"]
    # Identical trajectories: every error is zero up to float round-off of the file format.
    for k in ("gt.ape_se3_rmse_m", "gt.ape_se3_max_m", "gt.ape_origin_rmse_m",
              "gt.ape_origin_max_m", "gt.rpe_trans_rmse_m", "gt.kitti_t_err_percent"):
        assert m[k] == pytest.approx(0, abs=1e-6), k
    assert m["gt.rpe_rot_rmse_deg"] == pytest.approx(0, abs=1e-4)
    assert m["gt.n_poses"] == 26  # frames 0, 2, ..., 50
    gt = read_kitti_poses(kitti06 / "poses.txt").positions_m[::2]
    assert m["gt.distance_m"] == pytest.approx(np.sum(np.linalg.norm(np.diff(gt, axis=0),
                                                                     axis=1)), rel=1e-9)
    ref = np.loadtxt(tmp_path / "out" / r["name"] / "track_reference_gt.csv", delimiter=",",
                     skiprows=1)
    assert np.allclose(ref[:, 1], gt[:, 2], atol=1e-6)  # plan y = camera z (forward)


def test_fer_gps_metrics_equal_evaluate_files(tmp_path, fer_bumble, fake_vo):
    from geovo.config import EvaluateConfig
    from geovo.report.evaluation_output import evaluate_files

    exp = tmp_path / "e.yaml"
    exp.write_text(textwrap.dedent(f"""
        task: vo
        datasets:
          - name: fer
            path: {fer_bumble}
            gps: {fer_bumble / "gps_track.gpx"}
            frame_times: {fer_bumble / "frame_times.txt"}
        axes: {{frame_step: [3]}}
        evaluation: {{ground_truth: false}}
    """))
    out = run_experiment(load_experiment(exp), tmp_path / "out", workers=0)
    assert not out.failed, out.failed
    r = json.loads((tmp_path / "out" / "fer__frame_step=3" / "result.json").read_text())
    direct = evaluate_files(fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
                            fer_bumble / "gps_track.gpx", fer_bumble / "frame_times.txt",
                            EvaluateConfig(frame_step=3), tmp_path / "direct")
    # the default alignment (auto) names its APE, and its se3 check names its own
    assert direct["ape_alignment"] == "auto"
    for k in ("mse_trans_m2", "mae_rot_deg", "offset_s", "ape_auto_rmse_m", "ape_auto_max_m",
              "ape_se3_rmse_m"):
        assert r["metrics"][f"gps.{k}"] == pytest.approx(direct[k], rel=1e-12), k
    assert "gps.ape_rmse_m" not in r["metrics"]  # no unnamed APE left
    run_dir = tmp_path / "out" / "fer__frame_step=3"
    ll = np.loadtxt(run_dir / "track_estimate_wgs84.csv", delimiter=",", skiprows=1)
    gps_ll = np.loadtxt(run_dir / "track_reference_wgs84.csv", delimiter=",", skiprows=1)
    # The aligned VO lies on the drive: within 100 m (0.001 deg) of the GPS bounding box.
    assert ll[:, 0].min() > gps_ll[:, 0].min() - 1e-3 and ll[:, 0].max() < gps_ll[:, 0].max() + 1e-3
    assert r["outputs"]["figures"], "evaluation figures are listed for the report"


def test_run_evaluate_and_the_experiment_give_one_ape(tmp_path, kitti06, monkeypatch):
    """Issue 20: `geovo run --evaluate` and the experiment's gt.* scores of the same VO run
    (KITTI 06, frames 0, 2, 4) give the same APE under the same names."""
    from geovo.vo.config import VOConfig
    from geovo.vo.pipeline import run_to_dir as real_run_to_dir

    cfg = VOConfig(frame_step=2, max_frames=3)
    ev = real_run_to_dir(kitti06, tmp_path / "run", cfg, evaluate=True)["evaluation"]

    def run_to_dir(dataset_dir, out_dir, cfg):  # the experiment's VO: that run's files
        assert (cfg.frame_step, cfg.max_frames) == (2, 3)
        shutil.copytree(tmp_path / "run", out_dir)

    mod = types.ModuleType("geovo.vo.pipeline")
    mod.run_to_dir = run_to_dir
    monkeypatch.setitem(sys.modules, "geovo.vo.pipeline", mod)
    exp = tmp_path / "e.yaml"
    exp.write_text(textwrap.dedent(f"""
        task: vo
        datasets: [{{name: k06, path: {kitti06}}}]
        axes: {{frame_step: [2]}}
        fixed: {{max_frames: 3}}
        evaluation: {{gps: false}}
    """))
    out = run_experiment(load_experiment(exp), tmp_path / "out", workers=0)
    assert not out.failed, out.failed
    m = json.loads((tmp_path / "out" / "k06__frame_step=2" / "result.json").read_text())["metrics"]
    assert m["gt.n_poses"] == 3
    for align in ("se3", "origin"):
        for stat in ("rmse", "mean", "max"):
            key = f"ape_{align}_{stat}_m"
            # poses_kitti.txt is written with 18 digits: the same floats, the same sums
            assert m[f"gt.{key}"] == pytest.approx(ev[key], rel=1e-12), key
    # se3 is the least-squares minimum over rigid transforms, origin one of them
    assert 0 < ev["ape_se3_rmse_m"] <= ev["ape_origin_rmse_m"]
    # and no unnamed APE beside them
    assert {k for k in m if k.startswith("gt.ape")} == {
        f"gt.ape_{a}_{s}_m" for a in ("se3", "origin") for s in ("rmse", "mean", "max")}
