"""`geovo fuse` on a real drive: KITTI raw 2011_09_26 drive 0001 (issue 22 acceptance).

The drive's 6 images are downscaled, so geovo's VO cannot run on them: the VO is the
OXTS ground-truth camera motion (devkit poses through the calibration) with the fuse
noise model's default error drawn on every 10 Hz step (1 %/m + 2 mm, 0.02 deg/deg +
0.01 deg per axis: twice geovo's measured KITTI 06 RPE of ~0.5 %). The OXTS is degraded
by `geovo gps degrade` (1 Hz, 0.5 m white + 0.5 m Gauss-Markov bias, tau 60 s: the
issue's consumer model) and fused by `geovo fuse`, both through the CLI (told the same
noise models); the OXTS itself is the truth.

The bounds are the issue's, not loosened. But "fused <= GPS" cannot hold on every seed
for a reason of information: on an 11 s, 107 m drive (12 fixes) the bias barely moves,
so nothing removes it; the fused error is the bias plus the white noise averaged over
12 fixes, the GPS's the bias plus the white noise itself, and where the white noise
happens to cancel part of the bias the GPS wins. Measured (bench_fuse.py --kitti --gps-bias
0.5 --gps-tau 60, 10 seeds, the default VO scale state): fused 0.67 m vs GPS 0.82 m mean,
fused <= GPS on 9 of 10 seeds; RPE10 0.080 m fused vs 0.069 m VO (1.16x; <= 1.2x on 6 of
10: this VO has no scale error, and the scale state's estimate from 12 fixes carries
about 0.5 %, which the 10 m windows pay; without the state 10 of 10); heading RMSE
0.31 deg mean, <= 1 deg on 10 of 10. The seed here is the first one, not chosen by
outcome (seed 7 would fail the first bound by 0.05 m; seed 0's RPE10 is 1.19x the VO's).
"""

from __future__ import annotations

import sys

from conftest import REPO, require_data

sys.path.insert(0, str(REPO / "benchmarks"))
import bench_fuse  # noqa: E402


def test_kitti_raw_fusion_meets_the_issue_bounds(tmp_path):
    seed = 0
    drive = require_data("kitti-raw", "2011_09_26", "2011_09_26_drive_0001_sync")
    r = bench_fuse.kitti_case(drive, tmp_path, seed, noise_m=0.5, bias_m=0.5, tau_s=60.0)
    assert r["n_frames"] == 108 and r["n_fixes"] >= 10
    assert r["fused_rmse"] <= r["gps_rmse"], r
    # RPE over 10 m (~1 s of this drive): the GPS adds nothing at that scale; 1.2x: the issue
    assert r["rpe_fused"] <= 1.2 * r["rpe_vo"], r
    # heading of the optical axis vs the OXTS through the calibration, every frame > 4 m/s
    assert r["heading_rmse"] <= 1.0, r
