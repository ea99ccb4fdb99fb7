"""The drive's windowed simulated VO (sim.window) against the plain full-street computation.

The reference below is the straightforward route: every street point projected
at every key-frame with `sim.project.observe` (numpy, all points, the occlusion
test of `sim.project.occluded`), ordinary points beyond DRIVE_RANGE_M dropped,
and the tracker written out over all points with the documented per-key-frame
draws. The window must give the same visible sets and the same matches; the
VO must not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
import pytest

from geovo.sim.config import DriveConfig, MotionConfig
from geovo.sim.drive import (
    STREAM_NOISE,
    STREAM_RANSAC,
    STREAM_TRACK,
    _rng,
    simulate_drive,
    simulated_vo,
)
from geovo.sim.project import bucket, noisy, observe
from geovo.sim.study import chain
from geovo.sim.window import DRIVE_RANGE_M, index_street, iter_window_matches, observe_window
from geovo.vo.config import EstimatorConfig
from geovo.vo.estimate import make_estimator


def _drive(duration_s: float, seed: int = 0):
    motion = MotionConfig(**(DriveConfig().motion.model_dump() | {"duration_s": duration_s}))
    return simulate_drive(DriveConfig(seed=seed, motion=motion))


def _reference_visible(data, pose, range_m=DRIVE_RANGE_M):
    """observe() over the whole street, then the range rule for ordinary (W = 1) points."""
    p = data.street.points_h
    ob = observe(data.street, pose, data.camera, data.config.observation.min_distance_m)
    dist = np.linalg.norm(p[:, :3] - pose[:3, 3], axis=1)
    vis = ob.visible & ((p[:, 3] != 1.0) | (dist <= range_m))
    return vis, ob


def _reference_matches(data):
    """The tracker over all N points (as sim.project.TrackerModel), with the window's draws."""
    cfg, seed = data.config.observation, data.config.seed
    n = data.street.points_h.shape[0]
    alive_prev = np.zeros(n, dtype=bool)
    obs_prev = None
    for k, pose in enumerate(data.poses_world[data.key_indices]):
        vis, ob = _reference_visible(data, pose)
        idx = np.flatnonzero(vis)
        noise = np.zeros((n, 3))
        noise[idx] = np.random.default_rng([seed, STREAM_NOISE, k]).standard_normal((idx.size, 3))
        obs = np.column_stack([
            noisy(ob.uv_left_px, noise[:, 0:2], cfg),
            noisy(ob.uv_right_px, np.column_stack([noise[:, 2], noise[:, 1]]), cfg),
        ])
        if obs_prev is None:
            alive = vis.copy()
        else:
            g = np.random.default_rng([seed, STREAM_TRACK, k])
            r = np.ones(n)
            r[idx] = g.random(idx.size)
            alive = vis & np.where(alive_prev, r >= 1.0 / cfg.mean_lifetime_keyframes,
                                   r < cfg.reacquire_probability)
            cont = np.flatnonzero(alive & alive_prev)
            sel = cont[bucket(obs[cont, 0:2], cfg.bucket_px, cfg.bucket_max_features, g)]
            yield np.column_stack([obs_prev[sel], obs[sel]])
        alive_prev, obs_prev = alive, obs


def test_window_sees_exactly_what_the_whole_street_projection_sees():
    data = _drive(20.0, seed=2)
    index = index_street(data.street)
    poses = data.poses_world[data.key_indices]
    n_far = 0
    # a short range, so that the cut acts on this short drive; every 30th key-frame: the
    # reference costs ~0.1 s per pose
    range_m = 120.0
    for pose in poses[::30]:
        vis, ob = _reference_visible(data, pose, range_m)
        idx, ul, v, ur = observe_window(index, pose, data.camera,
                                        data.config.observation.min_distance_m, range_m)
        np.testing.assert_array_equal(idx, np.flatnonzero(vis))
        # the same formulas; the reference's matrix product may round the last bit differently
        np.testing.assert_allclose(ul, ob.uv_left_px[idx, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(v, ob.uv_left_px[idx, 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ur, ob.uv_right_px[idx, 0], rtol=0, atol=1e-9)
        p = data.street.points_h
        far = (p[:, 3] == 1.0) & (np.linalg.norm(p[:, :3] - pose[:3, 3], axis=1) > range_m)
        n_far += int((ob.visible & far).sum())
    # the range rule did act on this drive (else the test would not check the cut)
    assert n_far > 0


def test_window_matches_and_vo_equal_the_full_street_reference_for_any_thread_count():
    data = _drive(4.0, seed=1)
    poses = data.poses_world[data.key_indices]
    cfg = data.config
    ref = list(_reference_matches(data))
    got = list(iter_window_matches(index_street(data.street), poses, data.camera,
                                   cfg.observation, cfg.seed, STREAM_NOISE, STREAM_TRACK))
    assert len(got) == len(ref) == poses.shape[0] - 1
    for a, b in zip(got, ref, strict=True):
        assert a.shape == b.shape and a.shape[0] > 20
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)  # see the projection note above
    # the paper's estimator, as simulated_vo pins it (clamp, RANSAC's fixed 200 samples)
    est = make_estimator(EstimatorConfig(seed=cfg.seed, floor_policy="clamp",
                                         ransac_confidence=None))
    ref_vo = chain([est.estimate(m, data.camera, _rng(cfg.seed, STREAM_RANSAC, k)).T_prev_cur
                    for k, m in enumerate(ref, start=1)])
    one = simulated_vo(data, workers=1)
    np.testing.assert_array_equal(simulated_vo(data, workers=3), one)
    np.testing.assert_allclose(one, ref_vo, rtol=0, atol=1e-9)


def test_a_camera_that_sees_nothing_is_named_by_key_frame():
    from geovo.errors import DataError

    data = _drive(4.0)
    poses = data.poses_world[data.key_indices].copy()
    poses[1, :3, 3] += np.array([1e5, 0.0, 0.0])  # key-frame 1 far off the street: no points
    with pytest.raises(DataError, match=r"key-frame 1: the camera sees \d+ street points"):
        list(iter_window_matches(index_street(data.street), poses, data.camera,
                                 data.config.observation, 0, STREAM_NOISE, STREAM_TRACK))
