"""Tests of geovo.metrics: interval scores, drift, APE/RPE against evo, KITTI segments."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PosePath3D
from scipy.spatial.transform import Rotation

from geovo.errors import DataError
from geovo.metrics import (
    absolute_position_errors_m,
    ape,
    ape_fields,
    ape_keys,
    final_drift_percent,
    ground_truth_ape_fields,
    interval_metrics,
    kitti_segment_errors,
    rpe,
    rpe_percent,
)
from geovo.types import Trajectory


def _gps_path(n: int = 50, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    heading = 0.2 * t + 0.4 * np.sin(t / 4)
    speed = 6 + 5 * np.sin(t / 6)  # dips below 1 m/s -> some low-speed intervals
    step = np.stack([speed * np.cos(heading), speed * np.sin(heading), 0.2 * np.cos(t)], 1)
    return np.cumsum(step, axis=0) + rng.normal(0, 0.2, (n, 3))


def _random_poses(n: int, seed: int) -> np.ndarray:
    """A smooth-ish random trajectory of SE(3) poses."""
    rng = np.random.default_rng(seed)
    rv = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    pos = np.cumsum(rng.normal(0, 1.0, (n, 3)) + [1.0, 0, 0], axis=0)
    p = np.tile(np.eye(4), (n, 1, 1))
    p[:, :3, :3] = Rotation.from_rotvec(rv).as_matrix()
    p[:, :3, 3] = pos
    return p


def _perturb(poses: np.ndarray, seed: int, scale: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = poses.copy()
    q[:, :3, 3] = scale * q[:, :3, 3] + rng.normal(0, 0.3, (len(q), 3))
    dr = Rotation.from_rotvec(rng.normal(0, 0.03, (len(q), 3))).as_matrix()
    q[:, :3, :3] = q[:, :3, :3] @ dr
    # a global rigid offset so that alignment matters
    g = np.eye(4)
    g[:3, :3] = Rotation.from_euler("zyx", [40, -10, 5], degrees=True).as_matrix()
    g[:3, 3] = [10, -5, 3]
    return g @ q


# ------------------------------------------------------------------ vs GPS


def test_interval_metrics_invariant_under_rigid_transform():
    rng = np.random.default_rng(1)
    gps = _gps_path()
    vo = gps + rng.normal(0, 0.5, gps.shape)
    r = Rotation.random(random_state=rng).as_matrix()
    moved = vo @ r.T + rng.normal(0, 1000, 3)
    a = interval_metrics(gps, vo)
    b = interval_metrics(gps, moved)
    np.testing.assert_allclose(b.ds_vo_m, a.ds_vo_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.dphi_vo_deg, a.dphi_vo_deg, rtol=0, atol=1e-9, equal_nan=True)


def test_interval_metrics_of_a_uniformly_scaled_trajectory():
    """VO = 1.25 x GPS about any point: Δs_vo = 1.25 Δs_gps, Δφ identical."""
    gps = _gps_path()
    vo = 1.25 * (gps - gps[3]) + gps[3]
    m = interval_metrics(gps, vo, low_speed_threshold_m=1.0)
    ds = np.linalg.norm(np.diff(gps, axis=0), axis=1)
    assert m.ds_vo_m.shape == (gps.shape[0] - 1,) and np.isnan(m.dphi_gps_deg[-1])
    np.testing.assert_allclose(m.scale, 0.8)
    s = m.summary()
    assert s["n_intervals"] == 49
    assert s["mse_trans_m2"] == pytest.approx(np.mean((0.25 * ds) ** 2))
    assert s["mae_trans_m"] == pytest.approx(np.mean(0.25 * ds))
    assert s["mse_rot_deg2"] == pytest.approx(0.0, abs=1e-12)
    assert s["mae_rot_deg"] == pytest.approx(0.0, abs=1e-9)
    assert s["scale_error_median"] == pytest.approx(0.8)
    assert s["scale_error_iqr"] == pytest.approx(0.0, abs=1e-12)
    low = ds < 1.0
    assert low.any() and s["n_low_speed"] == low.sum()
    assert s["mae_trans_m_highspeed"] == pytest.approx(np.mean(0.25 * ds[~low]))
    # Δφ[t] spans intervals t and t+1: low-speed if either is
    np.testing.assert_array_equal(m.low_speed_rot[:-1], low[:-1] | low[1:])


def test_position_error_and_final_drift():
    gps = np.array([[0, 0, 0], [3, 4, 0], [6, 8, 0], [6, 8, 10]], float)  # 5 + 5 + 10 m
    vo = gps + np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    np.testing.assert_allclose(absolute_position_errors_m(gps, vo), [0, 1, 2, 3])
    assert final_drift_percent(gps, vo) == pytest.approx(3 / 20 * 100)
    with pytest.raises(DataError, match=r"must both be \(K, 3\), got \(4, 3\) and \(3, 3\)"):
        absolute_position_errors_m(gps, vo[:3])


# --------------------------------------------------------- APE/RPE vs evo


def _evo_ape(gt, est, relation, align):
    ref, e = PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(est))
    e = copy.deepcopy(e)
    if align == "se3":
        e.align(ref)
    elif align == "sim3":
        e.align(ref, correct_scale=True)
    elif align == "origin":
        e.align_origin(ref)
    m = evo_metrics.APE(relation)
    m.process_data((ref, e))
    return m


_REL = {
    "translation": evo_metrics.PoseRelation.translation_part,
    "rotation_angle_deg": evo_metrics.PoseRelation.rotation_angle_deg,
    "rotation_angle_rad": evo_metrics.PoseRelation.rotation_angle_rad,
    "rotation_part": evo_metrics.PoseRelation.rotation_part,
    "full": evo_metrics.PoseRelation.full_transformation,
}


def _assert_same(ours, theirs):
    np.testing.assert_allclose(ours.errors, theirs.error, rtol=1e-9, atol=1e-12)
    st = theirs.get_all_statistics()
    for k in ("rmse", "mean", "median", "std", "min", "max", "sse"):
        assert getattr(ours, k) == pytest.approx(st[k], rel=1e-9, abs=1e-12), k


@pytest.mark.parametrize("relation", list(_REL))
@pytest.mark.parametrize("align", [None, "se3", "sim3", "origin"])
def test_ape_equals_evo(relation, align):
    gt = _random_poses(120, 0)
    est = _perturb(gt, 1, scale=1.3)
    ours = ape(Trajectory(gt), Trajectory(est), relation=relation, align=align)
    _assert_same(ours, _evo_ape(gt, est, _REL[relation], align))


def test_ground_truth_ape_fields_are_evo_se3_and_origin_under_their_names():
    gt = _random_poses(120, 0)
    est = _perturb(gt, 1, scale=1.3)
    got = ground_truth_ape_fields(Trajectory(gt), Trajectory(est))
    assert set(got) == {f"ape_{a}_{s}_m" for a in ("se3", "origin")
                        for s in ("rmse", "mean", "max")}
    for align in ("se3", "origin"):
        st = _evo_ape(gt, est, _REL["translation"], align).get_all_statistics()
        for s in ("rmse", "mean", "max"):
            assert got[f"ape_{align}_{s}_m"] == pytest.approx(st[s], rel=1e-9), (align, s)
    # a perturbed trajectory: the alignments differ, which is why the names carry them
    assert got["ape_se3_rmse_m"] < got["ape_origin_rmse_m"]


def test_ape_fields_names_and_order():
    errors = np.array([3.0, 4.0])
    # first-n is spelt first_n; rmse of (3, 4) = sqrt(12.5), mean 3.5, max 4
    assert ape_fields(errors, "first-n") == {"ape_first_n_rmse_m": pytest.approx(12.5 ** 0.5),
                                             "ape_first_n_mean_m": 3.5,
                                             "ape_first_n_max_m": 4.0}
    with pytest.raises(DataError, match="no pose pairs"):
        ape_fields(np.array([]), "se3")
    record = {"ape_se3_rmse_m": 1.0, "offset_s": 2.0, "ape_alignment": "auto",
              "ape_auto_max_m": 3.0, "ape_auto_rmse_m": 2.0, "ape_rmse_m": 9.0}
    # the record's own alignment first (rmse, mean, max order), then the others; the
    # unnamed ape_rmse_m of an older version is not one of them
    assert ape_keys(record) == ["ape_auto_rmse_m", "ape_auto_max_m", "ape_se3_rmse_m"]


@pytest.mark.parametrize("relation", list(_REL))
@pytest.mark.parametrize("delta,all_pairs", [(1, False), (5, False), (7, True)])
def test_rpe_equals_evo(relation, delta, all_pairs):
    gt = _random_poses(100, 2)
    est = _perturb(gt, 3)
    m = evo_metrics.RPE(_REL[relation], delta=delta, all_pairs=all_pairs)
    m.process_data((PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(est))))
    ours = rpe(Trajectory(gt), Trajectory(est), delta_frames=delta, relation=relation,
               all_pairs=all_pairs)
    _assert_same(ours, m)


def _straight(n: int, step_m: float) -> np.ndarray:
    p = np.tile(np.eye(4), (n, 1, 1))
    p[:, 2, 3] = step_m * np.arange(n)  # camera drives along its z (forward) axis
    return p


def test_rpe_percent_of_scaled_translation():
    gt = _straight(200, 0.5)
    est = gt.copy()
    est[:, :3, 3] *= 1.02  # 2 % too long everywhere
    d = rpe_percent(Trajectory(gt), Trajectory(est), delta_frames=10)
    np.testing.assert_allclose(d.translation_percent.errors, 2.0, rtol=1e-9)
    np.testing.assert_allclose(d.rotation_deg_per_m.errors, 0.0, atol=1e-12)
    np.testing.assert_allclose(d.distance_m, 5.0)


# ------------------------------------------------------------ KITTI devkit


def test_kitti_segments_scaled_translation():
    """est translations = (1+e) gt on a straight 0.5 m/frame path.

    Error pose E = (est_f^-1 est_l)^-1 (gt_f^-1 gt_l) has R = I and |t| = e * chord;
    the devkit's last frame is the first whose distance *exceeds* first + L, so the
    chord is L + 0.5 m and t_err = e (L + 0.5) / L.
    """
    e = 0.03
    gt = _straight(1000, 0.5)
    est = gt.copy()
    est[:, :3, 3] *= 1 + e
    lengths = (100.0, 200.0, 400.0)
    res = kitti_segment_errors(gt, est, lengths, step_frames=10)
    assert res.lengths_used == lengths
    for length in lengths:
        t_pct, r_deg, count = res.per_length[length]
        assert t_pct == pytest.approx(100 * e * (length + 0.5) / length, rel=1e-9)
        assert r_deg == pytest.approx(0.0, abs=1e-9)
        # first frames 0, 10, ... whose last frame (first + 2L + 1) exists in 1000 frames
        assert count == len(range(0, 1000 - int(2 * length) - 1, 10))
    all_t = [100 * e * (seg_len + 0.5) / seg_len for seg_len in res.segments[:, 1]]
    assert res.translation_percent == pytest.approx(np.mean(all_t), rel=1e-9)


def test_kitti_segments_constant_yaw_rate_error():
    """est heading drifts by w per frame: E's rotation angle is w * (frames in segment).

    With 0.5 m/frame, a segment of L metres spans 2L + 1 frames, so
    r_err = w (2L + 1) / L in deg/m.
    """
    w_deg = 0.01
    gt = _straight(900, 0.5)
    est = gt.copy()
    yaw_deg = w_deg * np.arange(900)[:, None]
    est[:, :3, :3] = Rotation.from_euler("y", yaw_deg, degrees=True).as_matrix()
    res = kitti_segment_errors(gt, est, (50.0, 100.0, 300.0), step_frames=7)
    for length in (50.0, 100.0, 300.0):
        _, r_deg, _ = res.per_length[length]
        assert r_deg == pytest.approx(w_deg * (2 * length + 1) / length, rel=1e-9)


def test_kitti_segments_too_short_sequence():
    gt = _straight(50, 0.5)
    with pytest.raises(DataError, match="shorter than every segment length"):
        kitti_segment_errors(gt, gt, (100.0, 200.0))
    res = kitti_segment_errors(gt, gt, (10.0, 100.0))
    assert res.lengths_used == (10.0,)


# ---- per-metre ratios over too short a path (issue 19, point 9) ----

def test_short_path_warning_thresholds():
    from geovo.metrics import short_path_warning

    assert short_path_warning(0.004) == ("path 0.004 m is shorter than 1 m: RPE %, drift % and "
                                         "deg/m are not meaningful")
    assert short_path_warning(1.0) is None and short_path_warning(250.0) is None
    # a known translation noise of 0.5 m raises the bar to 10 x 0.5 = 5 m
    w = short_path_warning(4.0, noise_m=0.5, ratios="drift %")
    assert w == ("path 4 m is shorter than 5 m (10x the translation noise 0.5 m): drift % is "
                 "not meaningful")
    assert short_path_warning(6.0, noise_m=0.5) is None
    assert short_path_warning(0.5, noise_m=0.01) is not None  # 1 m still applies
    assert short_path_warning(float("nan")) is not None


def _creeping(n: int, step_m: float, wobble_m: float = 0.0) -> Trajectory:
    """Forward by step_m per frame, zigzagging step_m / 2 sideways (not collinear: the SE(3)
    ATE alignment needs that), plus a wobble of the estimate."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n) * step_m
    poses[:, 1, 3] = 0.5 * step_m * (np.arange(n) % 2)
    poses[:, 0, 3] = wobble_m * np.sin(np.arange(n))
    return Trajectory(poses, np.arange(n) * 0.05)


def test_run_evaluation_nulls_ratios_over_a_near_static_path():
    from types import SimpleNamespace

    from geovo.vo.pipeline import evaluate_against

    # ground truth creeps 0.2 mm per frame with a 0.1 mm zigzag (19 x 0.2236 mm = 4.25 mm in
    # 20 frames), the estimate wobbles by 1 mm: per-metre ratios would divide millimetres
    # by millimetres
    gt = _creeping(20, 0.0002)
    est = _creeping(20, 0.0002, wobble_m=0.001)
    seq = SimpleNamespace(ground_truth=gt, name="static",
                          ground_truth_at=lambda frames: gt.poses[frames])
    res = SimpleNamespace(frame_index=np.arange(20), trajectory=est)
    with pytest.warns(UserWarning, match=r"path 0.00425 m is shorter than 1 m: RPE %, drift % "
                                         r"and deg/m are not meaningful") as rec:
        ev = evaluate_against(seq, res)
    assert len(rec) == 1
    assert ev["rpe_translation_percent"] is None and ev["rpe_rotation_deg_per_m"] is None
    assert ev["final_drift_percent"] is None and ev["kitti_segments"] is None
    assert ev["distance_m"] == pytest.approx(19 * np.hypot(0.0002, 0.0001))
    assert len(ev["warnings"]) == 1
    # what it was before: a ratio of the same errors over the same path, tens of percent
    from geovo.metrics import rpe_percent

    assert rpe_percent(gt, est, 10).translation_percent.mean > 10
    # and a 19 m path keeps its numbers, without a warning
    gt, est = _creeping(20, 1.0), _creeping(20, 1.0, wobble_m=0.001)
    ev = evaluate_against(SimpleNamespace(ground_truth=gt, name="moving",
                                          ground_truth_at=lambda frames: gt.poses[frames]),
                          SimpleNamespace(frame_index=np.arange(20), trajectory=est))
    assert ev["warnings"] == [] and ev["rpe_translation_percent"]["mean"] > 0
    # final error: the wobble at frame 19; path 19 x hypot(1, 0.5) m
    assert ev["final_drift_percent"] == pytest.approx(
        100 * 0.001 * abs(np.sin(19)) / (19 * np.hypot(1.0, 0.5)))


def _straight_poses(n: int, rng) -> np.ndarray:
    """A camera driving along its z axis (a straight road), small pitch/roll wobble."""
    from scipy.spatial.transform import Rotation

    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.linspace(0.0, 50.0, n)
    poses[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.01, (n, 3))).as_matrix()
    return poses


@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_straight_trajectory_aligns_with_the_orientations(align):
    """Positions on one line leave the roll about it to the orientations (was: 'collinear').

    est is gt seen from another frame (a known rotation and translation, scale 2 for
    sim3): the alignment must give it back, so the APE is 0 up to round-off.
    """
    from scipy.spatial.transform import Rotation

    from geovo.align import umeyama_poses

    rng = np.random.default_rng(3)
    gt = _straight_poses(40, rng)
    g = np.eye(4)
    g[:3, :3] = Rotation.from_euler("xyz", [25, -40, 70], degrees=True).as_matrix()
    g[:3, 3] = [5.0, -2.0, 7.0]
    scale = 2.0 if align == "sim3" else 1.0
    est = np.linalg.inv(g) @ gt
    est[:, :3, 3] *= scale
    a = umeyama_poses(est, gt, with_scale=align == "sim3")
    assert a.degenerate and "one line" in a.warnings[0]
    np.testing.assert_allclose(a.rotation, g[:3, :3], atol=1e-9)
    assert a.scale == pytest.approx(1.0 / scale, rel=1e-12)
    with pytest.warns(UserWarning, match="the positions lie on one line; the rotation about "
                      "it comes from the poses' orientations"):
        stats = ape(Trajectory(gt), Trajectory(est), "full", align)
    assert stats.rmse < 1e-9


def test_pose_alignment_equals_umeyama_when_positions_span_a_plane():
    """Off a line the positions decide, exactly as before (evo's Umeyama)."""
    from geovo.align import umeyama, umeyama_poses

    rng = np.random.default_rng(4)
    gt = _straight_poses(30, rng)
    gt[:, 0, 3] = np.sin(np.linspace(0, 3, 30)) * 5.0  # a curve
    est = gt.copy()
    est[:, :3, 3] += rng.normal(0, 0.1, (30, 3))
    a, b = umeyama_poses(est, gt, False), umeyama(est[:, :3, 3], gt[:, :3, 3], False)
    assert not a.degenerate
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.translation_m, b.translation_m)
