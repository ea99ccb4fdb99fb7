"""Bumblebee raw round trip on the real fer-bumble material (sample pair, frame times)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from geovo.io.datasets.bumblebee import cycle_time_to_seconds, unwrap_times

CYCLE_TICK_S = 1 / (8000 * 3072)  # resolution of the cycle-time stamp


def encode(t_s: np.ndarray) -> np.ndarray:
    """Camera clock time -> cycle-time words (METHOD §1 fields), wrapping every 128 s."""
    ticks = np.round(np.asarray(t_s) / CYCLE_TICK_S).astype(np.int64)
    sec = (ticks // (8000 * 3072)) % 128
    rem = ticks % (8000 * 3072)
    return ((sec << 25) | ((rem // 3072) << 12) | (rem % 3072)).astype(np.uint32)


def test_real_frame_times_survive_rollover(fer_bumble: Path):
    t = np.loadtxt(fer_bumble / "frame_times.txt")
    assert t.shape == (2786,)
    start_s = 100.0  # the 111 s drive then crosses the 128 s roll-over once
    words = encode(start_s + t)
    secs = cycle_time_to_seconds(words)
    assert np.sum(np.diff(secs) < 0) == 1
    # Only the encoding's rounding (half a tick) separates the decoded times from the file.
    np.testing.assert_allclose(unwrap_times(secs), t, rtol=0, atol=CYCLE_TICK_S)


def test_real_pair_through_raw_and_extract(fer_bumble: Path, tmp_path: Path):
    left = cv2.imread(str(fer_bumble / "sample_left.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(fer_bumble / "sample_right.png"), cv2.IMREAD_GRAYSCALE)
    assert left.shape == right.shape == (480, 640)
    raw = tmp_path / "raw"
    raw.mkdir()
    words = encode(np.array([127.98, 128.02]))  # two frames either side of the roll-over
    for k, w in enumerate(words):
        pix = np.empty(640 * 480 * 2, np.uint8)
        pix[0::2], pix[1::2] = left.ravel(), right.ravel()
        w = int(w)
        pix[:4] = [(w >> 16) & 0xFF, (w >> 24) & 0xFF, w & 0xFF, (w >> 8) & 0xFF]
        (raw / f"{k:05d}.pgm").write_bytes(b"P5\n640 480\n65535\n" + pix.tobytes())
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "geovo", "extract", str(raw), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    np.testing.assert_allclose(np.loadtxt(out / "frame_times.txt"), [0, 0.04], atol=1e-7)
    got = cv2.imread(str(out / "left" / "000001.png"), cv2.IMREAD_UNCHANGED)
    want = left.copy()
    want[0, :2] = left[1, :2]
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(got[1:], left[1:]) and np.array_equal(got[0, 2:], left[0, 2:])
