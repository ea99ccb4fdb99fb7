"""Pairing of calibration photos by file name."""

from __future__ import annotations

from pathlib import Path

import pytest

from geovo.calib.calibrate import find_pairs, parse_board
from geovo.errors import ConfigError, DataError


def touch(folder: Path, *names: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"")


def test_pairs_by_name(tmp_path: Path):
    touch(tmp_path, "left01.jpg", "right01.jpg", "left02.jpg", "right02.jpg", "notes.txt")
    pairs = find_pairs(tmp_path)
    assert [(p.left.name, p.right.name) for p in pairs] == [
        ("left01.jpg", "right01.jpg"), ("left02.jpg", "right02.jpg")]


def test_pairs_mixed_case_and_folders(tmp_path: Path):
    touch(tmp_path / "a", "cam_Left_3.png", "cam_Right_3.png")
    assert [p.right.name for p in find_pairs(tmp_path / "a")] == ["cam_Right_3.png"]
    touch(tmp_path / "b" / "left", "000.png", "001.png")
    touch(tmp_path / "b" / "right", "000.png", "001.png")
    assert [p.right for p in find_pairs(tmp_path / "b")] == [
        tmp_path / "b" / "right" / "000.png", tmp_path / "b" / "right" / "001.png"]


def test_pairing_errors(tmp_path: Path):
    touch(tmp_path / "a", "left01.jpg", "right01.jpg", "left02.jpg")
    with pytest.raises(DataError, match=r"right02.jpg: right image missing"):
        find_pairs(tmp_path / "a")
    touch(tmp_path / "b", "left01.jpg", "right01.jpg", "right05.jpg")
    with pytest.raises(DataError, match=r"b/right05.jpg: right image has no matching left"):
        find_pairs(tmp_path / "b")
    touch(tmp_path / "c" / "left", "1.png")
    touch(tmp_path / "c" / "right", "1.png", "2.png")
    with pytest.raises(DataError, match=r"c/right/2.png: right image has no matching left"):
        find_pairs(tmp_path / "c")
    touch(tmp_path / "d", "img1.png")
    with pytest.raises(DataError, match="no left/right photo pairs found"):
        find_pairs(tmp_path / "d")


@pytest.mark.parametrize("text", ["9", "9x", "1x6", "axb", "9x6x2"])
def test_bad_board(text: str):
    with pytest.raises(ConfigError, match="--board"):
        parse_board(text)
    assert parse_board(" 9X6 ") == (9, 6)
