"""Issue 19 point 10: a simulated drive has ground truth at every frame, so
`run DRIVE --evaluate` works with any --frame-step (truth_frames.csv), and the
every-frame truth equals poses_true.txt at the key-frames it holds."""

from __future__ import annotations

import numpy as np
import pytest

from geovo.io.datasets.plain import _ground_truth
from geovo.io.poses import read_kitti_poses
from geovo.io.timestamps import read_frame_times
from geovo.sim.config import DriveConfig
from geovo.sim.drive import generate_drive


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("drive")
    cfg = DriveConfig.model_validate({"motion": {"duration_s": 6.0, "length_m": None},
                                      "render": {"enabled": False}})
    generate_drive(out, cfg)
    return out


def test_every_frame_truth_matches_the_key_frame_truth(drive):
    t = read_frame_times(drive / "frame_times.txt")
    gt, frames = _ground_truth(drive, t, drive / "frame_times.txt")
    np.testing.assert_array_equal(frames, np.arange(t.size))
    key = read_kitti_poses(drive / "poses_true.txt").poses
    step = round((t.size - 1) / (key.shape[0] - 1)) if key.shape[0] > 1 else 1
    # the same poses through two files: positions written with repr (exact), rotations as
    # quaternions (1e-15 rounding), so 1e-9 m / 1e-9 covers both
    np.testing.assert_allclose(gt.poses[::step][: key.shape[0]], key, atol=1e-9)
    np.testing.assert_array_equal(gt.timestamps_s, t)


def test_a_stale_truth_frames_file_falls_back_to_the_key_frames(drive, tmp_path):
    import shutil

    d = tmp_path / "d"
    shutil.copytree(drive, d)
    lines = (d / "truth_frames.csv").read_text().splitlines()
    (d / "truth_frames.csv").write_text("\n".join(lines[:-5]) + "\n")  # frames missing
    t = read_frame_times(d / "frame_times.txt")
    gt, frames = _ground_truth(d, t, d / "frame_times.txt")
    assert frames.size == read_kitti_poses(d / "poses_true.txt").poses.shape[0]
