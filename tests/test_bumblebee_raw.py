"""Bumblebee2 raw frames: de-interleaving, stamp decoding, roll-over, out-of-order, extract."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from geovo.calib.calibfile import write_calibration
from geovo.calib.rectify import stereo_rectify
from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.bumblebee import (
    BumblebeeSequence,
    cycle_time_to_seconds,
    read_bumblebee_raw,
    unwrap_times,
)


def encode_word(sec: int, cycles: int, offset: int) -> int:
    """METHOD §1 layout, built from the fields (the inverse of what the reader decodes)."""
    assert 0 <= sec < 128 and 0 <= cycles < 8000 and 0 <= offset < 3072
    return (sec << 25) | (cycles << 12) | offset


def stamp_bytes(word: int) -> bytes:
    # w = b1<<24 | b0<<16 | b3<<8 | b2  =>  b0..b3 as stored in the file:
    return bytes([(word >> 16) & 0xFF, (word >> 24) & 0xFF, word & 0xFF, (word >> 8) & 0xFF])


def write_raw(path: Path, left: np.ndarray, right: np.ndarray, word: int) -> None:
    h, w = left.shape
    pix = np.empty(h * w * 2, np.uint8)
    pix[0::2] = left.ravel()
    pix[1::2] = right.ravel()
    data = bytearray(pix.tobytes())
    data[0:4] = stamp_bytes(word)
    path.write_bytes(f"P5\n{w} {h}\n65535\n".encode() + bytes(data))


def expected_seconds(sec: int, cycles: int, offset: int) -> float:
    return sec + (cycles + offset / 3072) / 8000


def masked(img: np.ndarray) -> np.ndarray:
    """Documented masking: the two stamp pixels take the value of the pixel below them."""
    out = img.copy()
    out[0, :2] = img[1, :2]
    return out


def test_cycle_time_fields():
    assert cycle_time_to_seconds(encode_word(0, 0, 0)) == 0.0
    assert cycle_time_to_seconds(encode_word(1, 0, 0)) == 1.0
    assert cycle_time_to_seconds(encode_word(0, 4000, 0)) == 0.5
    assert cycle_time_to_seconds(encode_word(0, 0, 1536)) == pytest.approx(0.5 / 8000, abs=1e-15)
    words = np.array([encode_word(127, 7999, 3071), encode_word(5, 123, 456)], dtype=np.uint32)
    np.testing.assert_allclose(
        cycle_time_to_seconds(words),
        [expected_seconds(127, 7999, 3071), expected_seconds(5, 123, 456)],
        rtol=0, atol=1e-12,
    )


def test_unwrap_rollover_and_out_of_order():
    raw = np.array([126.0, 127.5, 0.5, 1.0, 0.96, 1.2])  # wrap after 127.5; 0.96 is late
    np.testing.assert_allclose(unwrap_times(raw), [0, 1.5, 2.5, 3.0, 2.96, 3.2], atol=1e-12)
    np.testing.assert_allclose(unwrap_times([3.0, 3.0, 3.04]), [0, 0, 0.04], atol=1e-12)
    assert unwrap_times(np.array([])).shape == (0,)


def test_read_raw_exact_640x480(tmp_path: Path):
    rng = np.random.default_rng(1)
    left = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    right = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    word = encode_word(77, 1234, 2048)
    p = tmp_path / "frame.pgm"
    write_raw(p, left, right, word)
    assert p.read_bytes()[:17] == b"P5\n640 480\n65535\n"
    got_l, got_r, got_w = read_bumblebee_raw(p)
    assert got_w == word
    np.testing.assert_array_equal(got_l, masked(left))
    np.testing.assert_array_equal(got_r, masked(right))
    # The stamp must not leak: pixels (0,0),(0,1) of both images equal their neighbour below.
    np.testing.assert_array_equal(got_l[0, :2], left[1, :2])
    np.testing.assert_array_equal(got_r[0, :2], right[1, :2])


def test_truncated_and_8bit_frames(tmp_path: Path):
    p = tmp_path / "short.pgm"
    p.write_bytes(b"P5\n4 4\n65535\n" + bytes(10))
    with pytest.raises(DataError, match="short.pgm: truncated"):
        read_bumblebee_raw(p)
    q = tmp_path / "gray8.pgm"
    q.write_bytes(b"P5\n4 4\n255\n" + bytes(16))
    with pytest.raises(DataError, match="gray8.pgm: expected a 16-bit PGM"):
        read_bumblebee_raw(q)


# file order: (sec, cycles, offset); a roll-over after frame 2, frame 5 is out of order.
STAMPS = [(126, 7200, 0), (126, 7520, 1000), (127, 7840, 30), (0, 160, 3000),
          (0, 800, 5), (0, 480, 100), (0, 1120, 2999)]
H, W = 12, 16


def make_raw_dir(root: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    root.mkdir()
    rng = np.random.default_rng(7)
    lefts, rights = [], []
    for k, st in enumerate(STAMPS):
        left = rng.integers(0, 256, (H, W), dtype=np.uint8)
        right = rng.integers(0, 256, (H, W), dtype=np.uint8)
        write_raw(root / f"frame_{k:04d}.pgm", left, right, encode_word(*st))
        lefts.append(left)
        rights.append(right)
    return lefts, rights


def expected_order_and_times() -> tuple[list[int], np.ndarray]:
    t_abs = np.array([expected_seconds(*s) + (128 if i >= 3 else 0) for i, s in enumerate(STAMPS)])
    order = [0, 1, 2, 3, 5, 4, 6]  # frame 5 was taken before frame 4
    return order, t_abs[order] - t_abs[0]


def run_geovo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "geovo", *args], capture_output=True, text=True, timeout=120
    )


def test_extract_exact_images_and_times(tmp_path: Path):
    lefts, rights = make_raw_dir(tmp_path / "raw")
    out = tmp_path / "out"
    r = run_geovo("extract", str(tmp_path / "raw"), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "frame_0005.pgm" in r.stderr and "camera-time order" in r.stderr
    order, times = expected_order_and_times()
    got_t = np.loadtxt(out / "frame_times.txt")
    # Written with 9 decimals; the stamp resolution is 1/24.576 MHz = 4e-8 s.
    np.testing.assert_allclose(got_t, times, rtol=0, atol=1e-9)
    assert (out / "frame_sources.txt").read_text().split() == [
        f"frame_{k:04d}.pgm" for k in order
    ]
    for i, k in enumerate(order):
        got_l = cv2.imread(str(out / "left" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        got_r = cv2.imread(str(out / "right" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(got_l, masked(lefts[k]))
        np.testing.assert_array_equal(got_r, masked(rights[k]))
    assert sorted(p.name for p in (out / "left").iterdir()) == [f"{i:06d}.png" for i in range(7)]


def identity_calibration(baseline: float = 0.12):
    """A distortion-free rig with R = I: rectification must leave pixels where they are."""
    K = np.array([[20.0, 0, (W - 1) / 2], [0, 20.0, (H - 1) / 2], [0, 0, 1]])
    return stereo_rectify(K, np.zeros(5), K, np.zeros(5), np.eye(3), [-baseline, 0, 0], (W, H))


def test_extract_rectified_and_sequence(tmp_path: Path):
    lefts, _ = make_raw_dir(tmp_path / "raw")
    calib = identity_calibration()
    write_calibration(tmp_path / "calib.yaml", calib)
    out = tmp_path / "out"
    r = run_geovo("extract", str(tmp_path / "raw"), "--out", str(out),
                  "--calib", str(tmp_path / "calib.yaml"))
    assert r.returncode == 0, r.stderr
    order, times = expected_order_and_times()
    got = cv2.imread(str(out / "left" / "000004.png"), cv2.IMREAD_UNCHANGED)
    # Identity rectification: bilinear remap at (near-)integer positions, so within 1 grey level.
    assert np.abs(got.astype(int) - masked(lefts[order[4]]).astype(int)).max() <= 1
    seq = open_sequence(out)  # a plain folder whose calib.yaml says images_rectified
    assert len(seq) == 7 and seq.camera.baseline_m == pytest.approx(0.12, rel=1e-9)
    np.testing.assert_array_equal(seq[4].left, got)
    np.testing.assert_allclose(seq.timestamps_s, times, atol=1e-9)

    # The raw folder itself opens as a Bumblebee sequence once a calib.yaml sits in it.
    write_calibration(tmp_path / "raw" / "calib.yaml", calib)
    raw_seq = open_sequence(tmp_path / "raw")
    assert isinstance(raw_seq, BumblebeeSequence)
    assert raw_seq.out_of_order == [tmp_path / "raw" / "frame_0005.pgm"]
    np.testing.assert_allclose(raw_seq.timestamps_s, times, atol=1e-12)
    np.testing.assert_array_equal(raw_seq[4].left, got)


def test_extract_errors_are_one_line(tmp_path: Path):
    make_raw_dir(tmp_path / "raw")
    bad = tmp_path / "raw" / "frame_0003.pgm"
    bad.write_bytes(bad.read_bytes()[:40])
    r = run_geovo("extract", str(tmp_path / "raw"), "--out", str(tmp_path / "out"))
    assert r.returncode == 1
    assert r.stderr.startswith("geovo: error:") and r.stderr.count("\n") == 1
    assert "Traceback" not in r.stderr
    assert "frame_0003.pgm" in r.stderr
    r = run_geovo("extract", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out2"))
    assert r.returncode == 1 and "nowhere" in r.stderr and r.stderr.count("\n") == 1


def test_mixed_raw_sizes_named(tmp_path: Path):
    make_raw_dir(tmp_path / "raw")
    odd = np.zeros((H + 2, W), np.uint8)
    write_raw(tmp_path / "raw" / "frame_0002.pgm", odd, odd, encode_word(127, 7840, 30))
    with pytest.raises(DataError, match=r"frame_0002\.pgm: raw frame is 16x14, expected 16x12"):
        open_sequence(tmp_path / "raw")
