"""Calibration file: round trip, JSON, and one clear error per bad field."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.calib.rectify import stereo_rectify
from geovo.errors import CalibrationError, DataError


def calib(t_x: float = -0.12):
    K1 = np.array([[480.0, 0, 320], [0, 481.0, 240], [0, 0, 1]])
    K2 = np.array([[482.0, 0, 318], [0, 482.5, 242], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.002, 0.01, -0.003]))[0]
    return stereo_rectify(K1, [-0.3, 0.1, 0.001, 0.0, 0.0], K2, [-0.29, 0.09, 0, 0.001, 0.0],
                          R, [t_x, 0.001, 0.002], (640, 480), meta={"rms_px": 0.2})


@pytest.mark.parametrize("name", ["c.yaml", "c.json"])
def test_round_trip(tmp_path: Path, name: str):
    c = calib()
    write_calibration(tmp_path / name, c)
    back = read_calibration(tmp_path / name)
    for field in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        np.testing.assert_array_equal(getattr(back, field), getattr(c, field))
    assert back.image_size == (640, 480) and back.camera == c.camera
    assert back.meta["rms_px"] == 0.2
    data = yaml.safe_load((tmp_path / name).read_text())
    assert data["rectified"]["baseline_m"] == pytest.approx(0.12, rel=0.01)
    assert data["rectified"]["f_px"] == c.P1[0, 0]


def test_bad_fields(tmp_path: Path):
    write_calibration(tmp_path / "c.yaml", calib())
    good = yaml.safe_load((tmp_path / "c.yaml").read_text())

    def check(data, pattern: str) -> None:
        p = tmp_path / "bad.yaml"
        p.write_text(yaml.safe_dump(data))
        with pytest.raises(DataError, match=pattern):
            read_calibration(p)

    check({k: v for k, v in good.items() if k != "K2"}, r"bad.yaml: missing field 'K2'")
    check(good | {"P1": [[1, 2], [3, 4]]}, r"bad.yaml: field 'P1' must have shape \(3, 4\)")
    check(good | {"T": ["a", "b", "c"]}, r"bad.yaml: field 'T' must hold numbers")
    check(good | {"rectified": {**good["rectified"], "f_px": 1.0}},
          r"'rectified.f_px' = 1.0 disagrees")
    check({k: v for k, v in good.items() if k != "rectified"}, r"missing field 'rectified'")
    check(good | {"D1": [0.1, 0.2, 0.3]}, r"bad.yaml: calibration field D1: expected 4, 5, 8")
    (tmp_path / "bad.yaml").write_text("K1: [1, 2\n")
    with pytest.raises(DataError, match="not a readable YAML"):
        read_calibration(tmp_path / "bad.yaml")
    with pytest.raises(DataError, match="nothere.yaml: calibration file not found"):
        read_calibration(tmp_path / "nothere.yaml")


def test_swapped_rig_is_refused():
    c = calib(t_x=+0.12)  # 'right' camera sits at -x of the left one
    assert c.rectified_baseline < 0
    with pytest.raises(CalibrationError, match="swap"):
        _ = c.camera


def test_rectify_pair_size_check():
    c = calib()
    img = np.zeros((240, 320), np.uint8)
    with pytest.raises(DataError, match="320x240, the calibration is for 640x480"):
        c.rectify_pair(img, img)
