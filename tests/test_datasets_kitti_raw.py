"""KITTI raw reader on a small synthetic drive folder built to the devkit layout."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np
import pytest

from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.kitti_raw import KittiRawSequence

F_PX, CX, CY, B_M = 721.5377, 609.5593, 172.854, 0.5372

STAMPS = [
    "2011-09-26 13:02:25.964389445",
    "2011-09-26 13:02:26.074318142",
    "2011-09-26 13:02:26.184264755",
    "2011-09-26 13:02:59.999999999",
    "2011-09-26 13:03:00.100000000",  # across a minute boundary
]
OXTS = [
    "49.015003823272 8.4342971002335 116.43032836914 0.035752 0.00903 -1.4 "
    + " ".join(["0.1"] * 17) + " 0.0123 0.02 4 10 4 4 0",
    "49.015003823275 8.4342971002360 116.43045043945 0.035 0.009 -1.4 "
    + " ".join(["0.1"] * 17) + " 0.0123 0.02 4 9 4 4 0",
]


def make_drive(tmp_path: Path, n: int = 5, with_oxts: bool = True) -> Path:
    date = tmp_path / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    rng = np.random.default_rng(0)
    for cam in ("image_00", "image_01"):
        (drive / cam / "data").mkdir(parents=True)
        for i in range(n):
            img = rng.integers(0, 256, (10, 24), dtype=np.uint8)
            cv2.imwrite(str(drive / cam / "data" / f"{i:010d}.png"), img)
        (drive / cam / "timestamps.txt").write_text("\n".join(STAMPS[:n]) + "\n")
    p0 = [F_PX, 0, CX, 0, 0, F_PX, CY, 0, 0, 0, 1, 0]
    p1 = list(p0)
    p1[3] = -F_PX * B_M
    p2 = list(p0)
    p2[3] = 44.85728  # colour cameras carry their own offsets; not used for 00/01
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n"
        + "".join(f"P_rect_0{k}: " + " ".join(f"{v:.12e}" for v in p) + "\n"
                  for k, p in enumerate([p0, p1, p2]))
    )
    if with_oxts:
        (drive / "oxts" / "data").mkdir(parents=True)
        for i, line in enumerate(OXTS):
            (drive / "oxts" / "data" / f"{i:010d}.txt").write_text(line + "\n")
        (drive / "oxts" / "timestamps.txt").write_text(
            "2011-09-26 13:02:25.951199337\n2011-09-26 13:02:26.061146720\n"
        )
    return drive


def expected_seconds(stamps: list[str]) -> np.ndarray:
    """Independent of the reader: datetime for the whole seconds, the digits for the rest."""
    whole = [datetime.strptime(s[:19], "%Y-%m-%d %H:%M:%S").replace(tzinfo=UTC) for s in stamps]
    frac = [int(s[20:]) for s in stamps]
    return np.array([(w - whole[0]).total_seconds() + (f - frac[0]) * 1e-9
                     for w, f in zip(whole, frac, strict=True)])


def test_kitti_raw_synthetic(tmp_path: Path):
    drive = make_drive(tmp_path)
    seq = open_sequence(drive)
    assert isinstance(seq, KittiRawSequence) and len(seq) == 5
    assert seq.camera.f_px == pytest.approx(F_PX, abs=1e-9)
    assert (seq.camera.cx_px, seq.camera.cy_px) == (pytest.approx(CX), pytest.approx(CY))
    assert seq.camera.baseline_m == pytest.approx(B_M, rel=1e-12)
    assert (seq.camera.width_px, seq.camera.height_px) == (24, 10)
    # Nanosecond digits survive: 1e-9 s tolerance is the stamps' own resolution.
    np.testing.assert_allclose(seq.timestamps_s, expected_seconds(STAMPS), rtol=0, atol=1e-9)
    assert seq.timestamps_s[1] == pytest.approx(0.109928697, abs=1e-9)
    left = cv2.imread(str(drive / "image_00/data/0000000003.png"), 0)
    np.testing.assert_array_equal(seq[3].left, left)

    gps = seq.gps
    assert gps is not None and len(gps) == 2
    np.testing.assert_allclose(gps.lat_deg, [49.015003823272, 49.015003823275], rtol=0, atol=1e-12)
    np.testing.assert_allclose(gps.lon_deg, [8.4342971002335, 8.4342971002360], rtol=0, atol=1e-12)
    np.testing.assert_allclose(gps.height_m, [116.43032836914, 116.43045043945])
    np.testing.assert_array_equal(gps.sats, [10, 9])
    assert np.all(np.isnan(gps.hdop))
    np.testing.assert_allclose(gps.t_s, [0.0, 0.109947383], atol=1e-9)
    assert gps.t0_utc == datetime(2011, 9, 26, 13, 2, 25, 951199, tzinfo=UTC)


def test_kitti_raw_without_oxts_and_calib_in_drive(tmp_path: Path):
    drive = make_drive(tmp_path, n=3, with_oxts=False)
    (drive.parent / "calib_cam_to_cam.txt").rename(drive / "calib_cam_to_cam.txt")
    seq = open_sequence(drive)
    assert seq.gps is None and len(seq) == 3


def test_kitti_raw_errors(tmp_path: Path):
    drive = make_drive(tmp_path, n=3)
    (drive / "image_00" / "timestamps.txt").write_text("2011-09-26 13:02:25.9\nyesterday\n")
    with pytest.raises(DataError, match=r"image_00/timestamps.txt:2: expected 'YYYY-MM-DD"):
        open_sequence(drive)
    (drive / "image_00" / "timestamps.txt").write_text("\n".join(STAMPS[:2]) + "\n")
    # line i holds the stamp of file i (devkit): a 2-line file cannot time image 2
    with pytest.raises(DataError, match=r"image_00/timestamps.txt: has 2 timestamp lines, but "
                       r"0000000002.png \(index 2\) needs line 3"):
        open_sequence(drive)
    (drive / "image_00" / "timestamps.txt").write_text("\n".join(STAMPS[:3]) + "\n")
    (drive / "image_01/data/0000000001.png").unlink()
    with pytest.raises(DataError, match=r"image_01/data/0000000001.png: right image missing"):
        open_sequence(drive)
    drive2 = make_drive(tmp_path / "b", n=2)
    (drive2.parent / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(DataError, match="calib_cam_to_cam.txt not found"):
        open_sequence(drive2)
