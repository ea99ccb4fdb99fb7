"""Read and write the stereo calibration file (YAML; JSON is read too, being valid YAML).

Fields: K1, D1, K2, D2, R, T, image_size [w, h], R1, R2, P1, P2, Q, and
`rectified: {f_px, cx_px, cy_px, baseline_m, width_px, height_px}` (what the VO
consumes); an optional `meta` block records how it was made (RMS, flags, ...).
`images_rectified: true` marks a copy stored beside images that were already
rectified with it (by `geovo extract --calib` / `geovo rectify`), so readers
must not rectify them again.
A missing or malformed field is a DataError naming the file and the field.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from geovo.calib.rectify import StereoCalibration
from geovo.errors import DataError
from geovo.io.atomic import atomic_write_text, json_text
from geovo.io.text import read_text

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
    d["rectified"] = _plain(calib.camera.to_dict())
    if calib.meta:
        d["meta"] = _plain(calib.meta)
    order = ["images_rectified", "image_size", "rectified", *MATRIX_FIELDS, "meta"]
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
    if not p.is_file():
        raise DataError(f"{p}: calibration file not found")
    try:
        data = yaml.safe_load(read_text(p, "calibration"))
    except yaml.YAMLError as err:
        line = getattr(getattr(err, "problem_mark", None), "line", None)
        where = f":{line + 1}" if line is not None else ""
        raise DataError(f"{p}{where}: not a readable YAML/JSON calibration file") from None
    if not isinstance(data, dict):
        raise DataError(
            f"{p}: expected a mapping of calibration fields, found {type(data).__name__}"
        )
    return data


def images_rectified(path: str | os.PathLike) -> bool:
    """Whether the file marks the images beside it as already rectified."""
    p = Path(path)
    flag = _load(p).get("images_rectified", False)
    if not isinstance(flag, bool):
        raise DataError(f"{p}: field 'images_rectified' must be true or false, found {flag!r}")
    return flag


def read_calibration(path: str | os.PathLike) -> StereoCalibration:
    """Read a file written by `write_calibration` (or by hand in the same shape)."""
    p = Path(path)
    data = _load(p)
    mats = {name: _matrix(p, data, name, shape) for name, shape in MATRIX_FIELDS.items()}
    size = _matrix(p, data, "image_size", (2,))
    rect = data.get("rectified")
    if not isinstance(rect, dict):
        raise DataError(f"{p}: missing field 'rectified' (expected {', '.join(RECTIFIED_FIELDS)})")
    for key in RECTIFIED_FIELDS:
        if key not in rect:
            raise DataError(f"{p}: missing field 'rectified.{key}'")
    meta = data.get("meta") or {}
    try:
        calib = StereoCalibration(
            image_size=(int(size[0]), int(size[1])), meta=dict(meta), **mats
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
