"""KITTI/TUM pose files: evo is the reference (its writers for bytes, its readers for values)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from evo.core.trajectory import PosePath3D, PoseTrajectory3D
from evo.tools import file_interface as evo_fi
from evo.tools.file_interface import FileInterfaceException

from geovo.errors import ConfigError, DataError
from geovo.io.poses import (
    TumTrajectory,
    read_kitti_poses,
    read_poses,
    read_tum_trajectory,
    write_kitti_poses,
    write_tum_trajectory,
)
from geovo.types import Trajectory

# Values parsed from the same decimal text must agree to the last bit; 1e-12 leaves room
# only for the different (but equivalent) quaternion -> matrix arithmetic order.
TOL = 1e-12


def random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    r = np.empty((n, 3, 3))
    r[:, 0] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], 1)
    r[:, 1] = np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], 1)
    r[:, 2] = np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = r
    poses[:, :3, 3] = rng.normal(scale=50.0, size=(n, 3))
    return poses


def random_stamps(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 1000)
    return 1.3e9 + np.cumsum(rng.uniform(0.01, 0.2, n))


def evo_poses(traj) -> np.ndarray:
    return np.array(traj.poses_se3)


# ----------------------------------------------------------------------------- writers


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kitti_writer_bytes_equal_evo(tmp_path, seed):
    poses = random_poses(200, seed)
    evo_fi.write_kitti_poses_file(str(tmp_path / "evo.txt"), PosePath3D(poses_se3=list(poses)))
    write_kitti_poses(tmp_path / "geovo.txt", Trajectory(poses))
    assert (tmp_path / "geovo.txt").read_bytes() == (tmp_path / "evo.txt").read_bytes()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tum_writer_bytes_equal_evo(tmp_path, seed):
    poses, t = random_poses(200, seed), random_stamps(200, seed)
    evo_traj = PoseTrajectory3D(poses_se3=list(poses), timestamps=t)
    evo_fi.write_tum_trajectory_file(str(tmp_path / "evo.txt"), evo_traj)
    write_tum_trajectory(tmp_path / "geovo.txt", Trajectory(poses, t))
    assert (tmp_path / "geovo.txt").read_bytes() == (tmp_path / "evo.txt").read_bytes()


def test_tum_writer_needs_timestamps(tmp_path):
    with pytest.raises(DataError, match="timestamps"):
        write_tum_trajectory(tmp_path / "x.txt", Trajectory(random_poses(3, 0)))


def test_writers_refuse_nan(tmp_path):
    poses = random_poses(3, 0)
    poses[1, 0, 3] = np.nan
    with pytest.raises(DataError, match="pose 1"):
        write_kitti_poses(tmp_path / "x.txt", Trajectory(poses))


# ----------------------------------------------------------------------------- readers


def test_kitti_read_equals_evo_and_round_trips(tmp_path):
    poses = random_poses(300, 5)
    f = tmp_path / "evo.txt"
    evo_fi.write_kitti_poses_file(str(f), PosePath3D(poses_se3=list(poses)))
    ours = read_kitti_poses(f)
    assert ours.timestamps_s is None
    np.testing.assert_allclose(ours.poses, evo_poses(evo_fi.read_kitti_poses_file(str(f))),
                               rtol=0, atol=TOL)
    write_kitti_poses(tmp_path / "again.txt", ours)
    assert (tmp_path / "again.txt").read_bytes() == f.read_bytes()


def test_tum_read_equals_evo_and_round_trips(tmp_path):
    # Quaternions as users write them: not normalised, either sign; evo keeps them verbatim.
    rng = np.random.default_rng(7)
    n = 300
    q_wxyz = rng.normal(size=(n, 4)) * rng.uniform(0.5, 2.0, (n, 1))
    xyz, t = rng.normal(size=(n, 3)), random_stamps(n, 7)
    f = tmp_path / "evo.txt"
    evo_fi.write_tum_trajectory_file(str(f), PoseTrajectory3D(xyz, q_wxyz, t))
    ours = read_tum_trajectory(f)
    ref = evo_fi.read_tum_trajectory_file(str(f))
    np.testing.assert_array_equal(ours.timestamps_s, ref.timestamps)
    np.testing.assert_allclose(ours.poses, evo_poses(ref), rtol=0, atol=TOL)
    write_tum_trajectory(tmp_path / "again.txt", ours)
    assert (tmp_path / "again.txt").read_bytes() == f.read_bytes()


def test_tum_changed_poses_are_written_from_the_matrices(tmp_path):
    # A TumTrajectory whose poses were replaced must not reuse the file's quaternions.
    f = tmp_path / "a.txt"
    t = random_stamps(50, 3)
    evo_fi.write_tum_trajectory_file(
        str(f), PoseTrajectory3D(poses_se3=list(random_poses(50, 3)), timestamps=t))
    other = random_poses(50, 4)
    changed = dataclasses.replace(read_tum_trajectory(f), poses=other)
    assert isinstance(changed, TumTrajectory)
    write_tum_trajectory(tmp_path / "ours.txt", changed)
    evo_fi.write_tum_trajectory_file(
        str(tmp_path / "evo.txt"), PoseTrajectory3D(poses_se3=list(other), timestamps=t))
    assert (tmp_path / "ours.txt").read_bytes() == (tmp_path / "evo.txt").read_bytes()


KITTI_LINES = [
    "1 0 0 0 0 1 0 0 0 0 1 0",
    "9.999978e-01 5.272628e-04 -2.066935e-03 -4.690294e-02 -5.296506e-04 9.999992e-01 "
    "-1.154865e-03 -2.839928e-02 2.066324e-03 1.155958e-03 9.999971e-01 8.586941e-01",
    "0.999989 0.00110723 0.0046139 -0.000748753 -0.00109879 0.999998 -0.00183129 "
    "-0.0305425 -0.00461591 0.0018262 0.999988 0.355145",
]
TUM_LINES = [  # TUM RGB-D benchmark style
    "1305031102.175304 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248",
    "1305031102.211214 1.3303 0.6256 1.6464 0.6579 0.6161 -0.2932 -0.3189",
    "1305031102.275326 1.3160 0.6254 1.6302 0.6609 0.6199 -0.2893 -0.3086",
]


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_hand_written_files_with_comments_read_like_evo(tmp_path, eol):
    for name, lines, ours_fn, evo_fn in [
        ("k.txt", KITTI_LINES, read_kitti_poses, evo_fi.read_kitti_poses_file),
        ("t.txt", TUM_LINES, read_tum_trajectory, evo_fi.read_tum_trajectory_file),
    ]:
        text = eol.join(["# header comment", lines[0], "#mid", *lines[1:], "# tail"]) + eol
        f = tmp_path / name
        f.write_bytes(b"\xef\xbb\xbf" + text.encode())  # evo skips a UTF-8 BOM
        ref = evo_fn(str(f))
        ours = ours_fn(f)
        assert len(ours) == len(lines)
        np.testing.assert_allclose(ours.poses, evo_poses(ref), rtol=0, atol=TOL)


@pytest.mark.parametrize("text, line", [
    (KITTI_LINES[0] + "\n\n" + KITTI_LINES[1] + "\n", 2),  # blank line
    (KITTI_LINES[0] + "\n" + KITTI_LINES[1] + "\n\n", 3),  # trailing blank line
    ("#c\n" + KITTI_LINES[0] + "\n  # indented is not a comment\n", 3),
])
def test_blank_and_indented_comment_lines_rejected_like_evo(tmp_path, text, line):
    f = tmp_path / "bad.txt"
    f.write_text(text)
    with pytest.raises(FileInterfaceException):
        evo_fi.read_kitti_poses_file(str(f))
    with pytest.raises(DataError, match=f"line {line}"):
        read_kitti_poses(f)


def test_trailing_whitespace_accepted_unlike_evo(tmp_path):
    # Real VO outputs end lines with a space; evo refuses them, geovo reads the numbers.
    f = tmp_path / "k.txt"
    f.write_text("".join(s + " \n" for s in KITTI_LINES))
    ours = read_kitti_poses(f)
    expected = np.array([[float(v) for v in s.split()] for s in KITTI_LINES]).reshape(-1, 3, 4)
    np.testing.assert_array_equal(ours.poses[:, :3, :], expected)
    np.testing.assert_array_equal(ours.poses[:, 3, :], np.tile([0.0, 0, 0, 1], (3, 1)))


def test_real_vo_file(fer_bumble):
    f = fer_bumble / "vo" / "libviso2_lcd_corrected.txt"
    traj = read_poses(f)
    assert len(traj) == 929  # data README: 929 poses
    ref = np.loadtxt(f)  # numpy's own parser as the reference for the numbers
    np.testing.assert_array_equal(traj.poses[:, :3, :].reshape(-1, 12), ref)
    np.testing.assert_array_equal(traj.poses[0], np.eye(4))  # the file starts at identity


def test_real_kitti_ground_truth_equals_evo(kitti06):
    f = kitti06 / "poses.txt"
    np.testing.assert_allclose(read_poses(f, "kitti").poses,
                               evo_poses(evo_fi.read_kitti_poses_file(str(f))), rtol=0, atol=TOL)


def test_real_tum_ground_truth_equals_evo(euroc_v101):
    f = euroc_v101 / "groundtruth_tum.txt"
    ours = read_poses(f)
    ref = evo_fi.read_tum_trajectory_file(str(f))
    np.testing.assert_array_equal(ours.timestamps_s, ref.timestamps)
    np.testing.assert_allclose(ours.poses, evo_poses(ref), rtol=0, atol=TOL)


# ----------------------------------------------------------------------------- detection


def test_read_poses_detects_format(tmp_path):
    (tmp_path / "k.txt").write_text("# c\n" + "\n".join(KITTI_LINES) + "\n")
    (tmp_path / "t.txt").write_text("\n".join(TUM_LINES) + "\n")
    (tmp_path / "x.txt").write_text("1 2 3\n")
    assert read_poses(tmp_path / "k.txt").timestamps_s is None
    assert read_poses(tmp_path / "t.txt").timestamps_s is not None
    with pytest.raises(DataError, match="line 1.*found 3"):
        read_poses(tmp_path / "x.txt")
    with pytest.raises(ConfigError, match="kitti"):
        read_poses(tmp_path / "k.txt", "euroc")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- errors


def _write(tmp_path, lines: list[str]):
    f = tmp_path / "p.txt"
    f.write_text("\n".join(lines) + "\n")
    return f


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_kitti_poses(tmp_path / "nope.txt")
    with pytest.raises(DataError, match="not found"):
        read_poses(tmp_path / "nope.txt")


def test_empty_or_only_comments(tmp_path):
    with pytest.raises(DataError, match="no data lines"):
        read_kitti_poses(_write(tmp_path, ["# only a comment"]))


def test_wrong_column_count_names_line(tmp_path):
    f = _write(tmp_path, ["# c", KITTI_LINES[0], KITTI_LINES[1] + " 7"])
    with pytest.raises(DataError, match="line 3: expected 12 numbers.*found 13"):
        read_kitti_poses(f)


def test_unparseable_number_names_line_and_field(tmp_path):
    bad = KITTI_LINES[0].split()
    bad[4] = "1.0x"
    f = _write(tmp_path, [KITTI_LINES[0], "#", " ".join(bad)])
    with pytest.raises(DataError, match="line 3, field 5.*'1.0x'"):
        read_kitti_poses(f)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_nan_inf_rejected_names_line(tmp_path, value):
    bad = KITTI_LINES[1].split()
    bad[3] = value
    with pytest.raises(DataError, match="line 2: NaN or inf"):
        read_kitti_poses(_write(tmp_path, [KITTI_LINES[0], " ".join(bad)]))


@pytest.mark.parametrize("i, kind", [(1, "duplicated"), (0, "decreasing")])
def test_tum_times_must_increase(tmp_path, i, kind):
    lines = list(TUM_LINES)
    t_prev = lines[i].split()[0]
    fields = lines[2].split()
    fields[0] = t_prev
    lines[2] = " ".join(fields)
    # line 4 repeats (or goes back before) the time of line 3, the line just above it
    with pytest.raises(DataError, match=f"{kind}.*line 4 has t=.* after line 3 with"):
        read_tum_trajectory(_write(tmp_path, ["# t x y z qx qy qz qw", *lines]))


def test_tum_zero_quaternion(tmp_path):
    with pytest.raises(DataError, match="line 2: zero quaternion"):
        read_tum_trajectory(_write(tmp_path, [TUM_LINES[0], "1305031103 0 0 0 0 0 0 0"]))
