"""Compile the VO's numba kernels once, in two processes, before the xdist workers start.

Cold (a fresh clone, CI), the VO kernels take ~95 s to compile, in every process that
needs them before the first one has written its cache: both xdist workers at once, and
the `geovo run` subprocesses of the first tests. tests/conftest.py runs this file twice
side by side: `front` (detection and matching) on KITTI 06's first frames, and `back`
(the motion estimator and the windowed BA) on a synthetic window, so the two halves
compile on the two cores and the workers then load them from numba's cache. Warm, each
half only loads its kernels (a few seconds). The arguments have the dtypes and layouts
the pipeline passes, so these are the signatures the tests use.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def front(kitti06: Path) -> None:
    from geovo.io.datasets import open_sequence
    from geovo.vo import VOConfig
    from geovo.vo.frontend import make_frontend

    seq = open_sequence(kitti06)
    fe = make_frontend(seq.camera, VOConfig())
    for i in range(3):
        left, right = seq.load_pair(i)
        fe.process(left, right, None, detected=fe.detect(left, right))


def back() -> None:
    from geovo.types import StereoCamera
    from geovo.vo import VOConfig
    from geovo.vo.estimate import make_estimator
    from geovo.vo.window_ba import WindowBA

    cam = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)  # KITTI 06's
    cfg = VOConfig()
    rng = np.random.default_rng(0)
    n = 300
    X = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-3, 2, n), rng.uniform(6, 40, n)])

    def observe(z_m: float) -> np.ndarray:  # (n, 4) [u_l, v_l, u_r, v_r], camera at z_m
        x, y, z = X[:, 0], X[:, 1], X[:, 2] - z_m
        u = cam.f_px * x / z + cam.cx_px
        v = cam.f_px * y / z + cam.cy_px
        ur = cam.f_px * (x - cam.baseline_m) / z + cam.cx_px
        return np.column_stack([u, v, ur, v]) + rng.normal(0.0, 0.3, (n, 4))

    estimator = make_estimator(cfg.estimator)
    ba = WindowBA(cfg.ba, cam, cfg.estimator)
    ba.add(0, np.eye(4), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 4)))
    ids = np.arange(n, dtype=np.int64)
    prev = observe(0.0)
    for k in range(1, 4):
        cur = observe(float(k))
        est = estimator.estimate(np.hstack([prev, cur]), cam, rng)
        pose = np.eye(4)
        pose[2, 3] = float(k)
        inl = est.inliers
        ba.add(k, pose, ids[inl], prev[inl], cur[inl])
        prev = cur


if __name__ == "__main__":
    part = sys.argv[1]
    if part == "front":
        front(Path(sys.argv[2]))
    else:
        back()
