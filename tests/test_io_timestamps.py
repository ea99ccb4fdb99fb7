"""One-column frame-time files (geovo's own and KITTI times.txt)."""

from __future__ import annotations

import numpy as np
import pytest

from geovo.errors import DataError
from geovo.io.timestamps import read_frame_times, write_frame_times


def test_fer_bumble_frame_times(fer_bumble):
    t = read_frame_times(fer_bumble / "frame_times.txt")
    assert t.shape == (2786,)  # data README: 2786 camera timestamps, first frame = 0
    assert t[0] == 0.0
    assert np.all(np.diff(t) > 0)
    # ~25 Hz camera: the median frame interval is 40 ms (to 10 %)
    assert abs(np.median(np.diff(t)) - 0.04) < 0.004


def test_kitti_times_txt(kitti06):
    f = kitti06 / "times.txt"
    t = read_frame_times(f)
    expected = [float(s) for s in f.read_text().split()]  # Python's parser as reference
    np.testing.assert_array_equal(t, expected)
    assert t.shape == (51,)  # frames 0-50


def test_round_trip_is_exact(tmp_path):
    t = np.cumsum(np.random.default_rng(0).uniform(1e-3, 0.1, 1000)) + 1e9 / 3
    write_frame_times(tmp_path / "t.txt", t)
    np.testing.assert_array_equal(read_frame_times(tmp_path / "t.txt"), t)


def test_comments_skipped_and_line_numbers_kept(tmp_path):
    f = tmp_path / "t.txt"
    f.write_text("# camera clock\n0.0\n0.04\n#\n0.04\n")
    with pytest.raises(DataError, match="duplicated frame time: line 5 .* after line 3"):
        read_frame_times(f)


def test_decreasing(tmp_path):
    f = tmp_path / "t.txt"
    f.write_text("0\n1\n0.5\n")
    with pytest.raises(DataError, match="decreasing frame time: line 3 .* after line 2"):
        read_frame_times(f)


@pytest.mark.parametrize("text, msg", [
    ("0\n1 2\n", "line 2: expected 1 number .*found 2"),
    ("0\nabc\n", "line 2, field 1.*'abc'"),
    ("0\nnan\n", "line 2: NaN or inf"),
    ("0\n\n1\n", "line 2: blank line"),
    ("", "no data lines"),
])
def test_bad_files(tmp_path, text, msg):
    f = tmp_path / "t.txt"
    f.write_text(text)
    with pytest.raises(DataError, match=msg):
        read_frame_times(f)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_frame_times(tmp_path / "none.txt")


def test_writer_refuses_bad_times(tmp_path):
    with pytest.raises(DataError, match="strictly increase"):
        write_frame_times(tmp_path / "t.txt", np.array([0.0, 1.0, 1.0]))
    with pytest.raises(DataError, match="NaN"):
        write_frame_times(tmp_path / "t.txt", np.array([0.0, np.nan]))
    assert not (tmp_path / "t.txt").exists()
