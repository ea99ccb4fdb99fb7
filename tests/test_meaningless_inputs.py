"""Issue 9, class 5: inputs with no meaning are refused with one line naming the file.

Identical left/right images, NaN/inf in calibration and timestamps, duplicate
dataset times, Bumblebee stamps that cannot be ordered, image size != calibration.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from geovo.calib.calibfile import read_calibration
from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.bumblebee import scan_raw_folder
from test_bumblebee_raw import encode_word, write_raw
from test_datasets_kitti_odometry import make_kitti
from test_datasets_plain import make_plain


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_identical_left_right_refused(tmp_path: Path):
    root = make_kitti(tmp_path / "k")
    shutil.rmtree(root / "image_1")
    shutil.copytree(root / "image_0", root / "image_1")
    seq = open_sequence(root)
    with pytest.raises(DataError, match="identical") as err:
        seq.load_pair(0)
    assert "frame 0" in _one_line(err)


def test_uniform_frame_equal_on_both_sides_is_not_refused(tmp_path: Path):
    # A black frame (lens cap) is equal on both sides for a real rig too.
    root = make_kitti(tmp_path / "k")
    for cam in ("image_0", "image_1"):
        cv2.imwrite(str(root / cam / "000001.png"), np.zeros((20, 30), np.uint8))
    left, right = open_sequence(root).load_pair(1)
    assert left.max() == 0 and right.max() == 0


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_kitti_calib_nan_refused(tmp_path: Path, bad: str):
    root = make_kitti(tmp_path / "k")
    text = (root / "calib.txt").read_text().splitlines()
    fields = text[0].split()
    fields[3] = bad  # P0[0,2] = cx
    text[0] = " ".join(fields)
    (root / "calib.txt").write_text("\n".join(text) + "\n")
    with pytest.raises(DataError) as err:
        open_sequence(root)
    assert "calib.txt" in _one_line(err)


@pytest.mark.parametrize("line", ["nan", "inf", "0.1"])  # 0.1 repeats the time before it
def test_dataset_times_nan_or_duplicate_refused(tmp_path: Path, line: str):
    root = make_kitti(tmp_path / "k")
    (root / "times.txt").write_text(f"0.0\n0.1\n{line}\n")
    with pytest.raises(DataError) as err:
        open_sequence(root)
    assert "times.txt" in _one_line(err)


@pytest.mark.parametrize("field", ["cx_px", "f_px"])
def test_calib_yaml_nan_refused(tmp_path: Path, field: str):
    root = make_plain(tmp_path / "p")
    path = root / "calib.yaml"
    text = path.read_text()
    key = f"{field}: "
    start = text.index(key) + len(key)
    end = text.index(",", start) if text[start:].find(",") < text[start:].find("\n") else \
        text.index("\n", start)
    path.write_text(text[:start] + ".nan" + text[end:])
    with pytest.raises(DataError) as err:
        read_calibration(path)
    assert "calib.yaml" in _one_line(err)


def test_calib_matrix_nan_refused(tmp_path: Path):
    root = make_plain(tmp_path / "p")
    path = root / "calib.yaml"
    text = path.read_text()
    i = text.index("P1:")
    j = text.index("[", text.index("[", i) + 1) + 1  # first number of P1
    k = text.index(",", j)
    path.write_text(text[:j] + ".inf" + text[k:])
    with pytest.raises(DataError, match="P1") as err:
        read_calibration(path)
    assert "calib.yaml" in _one_line(err)


def test_image_size_differs_from_calibration(tmp_path: Path):
    root = make_plain(tmp_path / "p")
    img = np.random.default_rng(1).integers(0, 256, (40, 50), dtype=np.uint8)
    for side in ("left", "right"):
        cv2.imwrite(str(root / side / "000001.png"), img)
    seq = open_sequence(root)
    with pytest.raises(DataError) as err:
        seq.load_pair(1)
    msg = _one_line(err)
    assert "000001.png" in msg and "50x40" in msg


def _bumble_folder(root: Path, seconds: list[float]) -> Path:
    root.mkdir()
    img = np.zeros((4, 4), np.uint8)
    for k, s in enumerate(seconds):
        s = s % 128.0
        sec, rest = int(s), (s - int(s)) * 8000
        write_raw(root / f"frame_{k:04d}.pgm", img, img, encode_word(sec, int(rest), 0))
    return root


def test_bumblebee_duplicate_stamp_refused(tmp_path: Path):
    root = _bumble_folder(tmp_path / "raw", [1.0, 1.04, 1.04, 1.12])
    with pytest.raises(DataError, match="same camera stamp") as err:
        scan_raw_folder(root)
    assert "frame_0002.pgm" in _one_line(err)


def test_bumblebee_gap_over_64s_refused(tmp_path: Path):
    # 100 s of no frames looks like a frame 28 s early after the 128 s wrap.
    root = _bumble_folder(tmp_path / "raw", [1.0, 1.04, 101.04, 101.08])
    with pytest.raises(DataError, match="64 s") as err:
        scan_raw_folder(root)
    assert "frame_0002.pgm" in _one_line(err)


def test_bumblebee_late_frame_still_reordered(tmp_path: Path):
    root = _bumble_folder(tmp_path / "raw", [1.0, 1.08, 1.04, 1.12])
    frames, t, late = scan_raw_folder(root)
    assert [f.name for f in late] == ["frame_0002.pgm"]
    assert np.all(np.diff(t) > 0)
