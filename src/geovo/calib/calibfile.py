"""Read and write the stereo calibration file (YAML; JSON is read too, being valid YAML).

Fields: K1, D1, K2, D2, R, T, image_size [w, h], R1, R2, P1, P2, Q, and
`rectified: {f_px, cx_px, cy_px, baseline_m, width_px, height_px}` (what the VO
consumes); an optional `meta` block records how it was made (RMS, flags, ...).
`images_rectified: true` marks a copy stored beside images that were already
rectified with it (by `geovo extract --calib` / `geovo rectify`), so readers
must not rectify them again.
`fisheye: true` marks cv2.fisheye's equidistant model (written only then).
A missing or malformed field is a DataError naming the file and the field.

`read_calibration` also reads other tools' stereo calibrations (OpenCV
FileStorage from stereo_calib, ROS camera_calibration, Kalibr camchain; see
geovo.calib.formats), told apart by content, not by name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from geovo.calib.formats import is_opencv_storage, load_document, read_foreign
from geovo.calib.rectify import StereoCalibration
from geovo.errors import DataError
from geovo.io.atomic import atomic_write_text, json_text
from geovo.io.text import read_text

GEOVO_MARKERS = ("rectified", "image_size", "images_rectified")

MATRIX_FIELDS: dict[str, tuple[int, ...] | None] = {
    "K1": (3, 3), "D1": None, "K2": (3, 3), "D2": None, "R": (3, 3), "T": (3,),
    "R1": (3, 3), "R2": (3, 3), "P1": (3, 4), "P2": (3, 4), "Q": (4, 4),
}
RECTIFIED_FIELDS = ("f_px", "cx_px", "cy_px", "baseline_m", "width_px", "height_px")


def _plain(value):
    """numpy -> nested lists/floats so YAML stays readable and tool-independent."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def calibration_to_dict(calib: StereoCalibration, images_rectified: bool = False) -> dict:
    d = {name: _plain(getattr(calib, name)) for name in MATRIX_FIELDS}
    if images_rectified:
        d["images_rectified"] = True
    d["image_size"] = list(calib.image_size)
    if calib.fisheye:
        d["fisheye"] = True
    d["rectified"] = _plain(calib.camera.to_dict())
    if calib.meta:
        d["meta"] = _plain(calib.meta)
    order = ["images_rectified", "image_size", "fisheye", "rectified", *MATRIX_FIELDS, "meta"]
    return {k: d[k] for k in order if k in d}


def write_calibration(
    path: str | os.PathLike, calib: StereoCalibration, images_rectified: bool = False
) -> None:
    """Write atomically; `.json` gives JSON, anything else YAML."""
    p = Path(path)
    d = calibration_to_dict(calib, images_rectified)
    if p.suffix.lower() == ".json":
        text = json_text(d)
    else:
        text = "# geovo stereo calibration (x_right = R x_left + T; rectified = what VO uses)\n"
        text += yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=100)
    atomic_write_text(p, text)


def _matrix(p: Path, data: dict, name: str, shape: tuple[int, ...] | None) -> np.ndarray:
    if name not in data:
        what = f"shape {shape}" if shape else "a list of distortion coefficients"
        raise DataError(f"{p}: missing field {name!r} (expected {what})")
    try:
        arr = np.asarray(data[name], dtype=np.float64)
    except (TypeError, ValueError):
        found = repr(data[name])[:60]
        raise DataError(f"{p}: field {name!r} must hold numbers, found {found}") from None
    if shape is not None and arr.size != int(np.prod(shape)):
        raise DataError(f"{p}: field {name!r} must have shape {shape}, found {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{p}: field {name!r} holds non-finite values")
    return arr if shape is None else arr.reshape(shape)


def _load(p: Path) -> dict:
    return load_document(p)


def is_geovo_file(path: str | os.PathLike) -> bool:
    """Whether a calibration file is geovo's own layout (not another tool's)."""
    p = Path(path)
    if is_opencv_storage(read_text(p, "calibration")):
        return False
    return any(k in _load(p) for k in GEOVO_MARKERS)


def images_rectified(path: str | os.PathLike) -> bool:
    """Whether the file marks the images beside it as already rectified (geovo files only)."""
    p = Path(path)
    if not is_geovo_file(p):
        return False
    flag = _load(p).get("images_rectified", False)
    if not isinstance(flag, bool):
        raise DataError(f"{p}: field 'images_rectified' must be true or false, found {flag!r}")
    return flag


def read_calibration(
    path: str | os.PathLike, image_size: tuple[int, int] | None = None
) -> StereoCalibration:
    """Read a geovo calibration file (from `write_calibration`, or by hand in its shape),
    or another tool's (geovo.calib.formats).

    `image_size` (width, height of the images it will rectify) is only used for files that
    record none (OpenCV's stereo_calib); without it such a file is refused in one line.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: calibration file not found")
    text = read_text(p, "calibration")
    data = _load(p)
    if is_opencv_storage(text) or not any(k in data for k in GEOVO_MARKERS):
        return read_foreign(p, data, image_size)
    return _read_geovo(p, data)


def _read_geovo(p: Path, data: dict) -> StereoCalibration:
    mats = {name: _matrix(p, data, name, shape) for name, shape in MATRIX_FIELDS.items()}
    size = _matrix(p, data, "image_size", (2,))
    rect = data.get("rectified")
    if not isinstance(rect, dict):
        raise DataError(f"{p}: missing field 'rectified' (expected {', '.join(RECTIFIED_FIELDS)})")
    for key in RECTIFIED_FIELDS:
        if key not in rect:
            raise DataError(f"{p}: missing field 'rectified.{key}'")
    meta = data.get("meta") or {}
    if not isinstance(meta, dict):
        raise DataError(f"{p}: field 'meta' must be a mapping, found {type(meta).__name__}")
    fisheye = data.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise DataError(f"{p}: field 'fisheye' must be true or false, found {fisheye!r}")
    if not isinstance(meta.get("swapped", False), bool):
        raise DataError(f"{p}: field 'meta.swapped' must be true or false, "
                        f"found {meta['swapped']!r}")
    try:
        calib = StereoCalibration(
            image_size=(int(size[0]), int(size[1])), meta=dict(meta), fisheye=fisheye, **mats
        )
        cam = calib.camera.to_dict()
    except DataError as err:
        raise DataError(f"{p}: {err}") from None
    for key in RECTIFIED_FIELDS:
        try:
            given = float(rect[key])
        except (TypeError, ValueError):
            raise DataError(f"{p}: field 'rectified.{key}' must be a number") from None
        if not np.isclose(given, cam[key], rtol=1e-6, atol=1e-9):
            raise DataError(
                f"{p}: field 'rectified.{key}' = {given} disagrees with P1/P2/image_size "
                f"({cam[key]}); edit both or neither"
            )
    return calib
