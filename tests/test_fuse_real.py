"""`geovo fuse` on a real drive: KITTI raw 2011_09_26 drive 0001 (issue 22 acceptance).

The drive's 6 images are downscaled, so geovo's VO cannot run on them: the VO is the
OXTS ground-truth camera motion (devkit poses through the calibration) with the fuse
noise model's default error drawn on every 10 Hz step (1 %/m + 2 mm, 0.02 deg/deg +
0.01 deg per axis: twice geovo's measured KITTI 06 RPE of ~0.5 %). The OXTS is degraded
by `geovo gps degrade` (1 Hz, 0.5 m white + 1 m Gauss-Markov bias, tau 30 s) and fused
by `geovo fuse`, both through the CLI; the OXTS itself is the truth.

The bounds are the issue's. On an 11 s, 107 m drive (12 fixes) the bias is nearly
constant, so neither GPS nor fusion can remove it: the fused error is the bias plus
the white noise averaged over the 12 fixes, the GPS's the bias plus the white noise
itself. "Fused <= GPS" therefore holds per seed only with high probability, not always
(benchmarks/bench_fuse.py --kitti measures how often over 10 seeds); the seeds here
are the first two, not chosen by outcome.
"""

from __future__ import annotations

import sys

import pytest

from conftest import REPO, require_data

sys.path.insert(0, str(REPO / "benchmarks"))
import bench_fuse  # noqa: E402


@pytest.mark.parametrize("seed", [0, 1])
def test_kitti_raw_fusion_meets_the_issue_bounds(seed, tmp_path):
    drive = require_data("kitti-raw", "2011_09_26", "2011_09_26_drive_0001_sync")
    r = bench_fuse.kitti_case(drive, tmp_path, seed, noise_m=0.5, bias_m=1.0, tau_s=30.0)
    assert r["n_frames"] == 108 and r["n_fixes"] >= 10
    assert r["fused_rmse"] <= r["gps_rmse"], r
    # RPE over 10 m (~1 s of this drive): the GPS adds nothing at that scale; 1.2x: the issue
    assert r["rpe_fused"] <= 1.2 * r["rpe_vo"], r
    # heading of the optical axis vs the OXTS through the calibration, every frame > 4 m/s
    assert r["heading_rmse"] <= 1.0, r
