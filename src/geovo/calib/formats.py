"""Stereo calibration files written by other tools, read into a `StereoCalibration`.

- OpenCV FileStorage YAML (`%YAML:1.0`, `!!opencv-matrix`) or XML (`<opencv_storage>`),
  read with cv2.FileStorage (the reference reader), as OpenCV's stereo_calib sample
  writes them: `intrinsics.yml` (M1 D1 M2 D2) and `extrinsics.yml` (R T R1 R2 P1 P2
  Q), a pair of files (given one, its sibling is read too) or one file with all.
  K1/K2 are accepted for M1/M2. The sample records no image size.
- ROS `camera_calibration` (image_pipeline) YAML: one camera per file, `left.yaml` +
  `right.yaml` (given one, the other is read too), or one file with a left and a
  right block; camera_matrix, distortion_model, distortion_coefficients,
  rectification_matrix, projection_matrix (rows/cols/data), image_width/height. The
  rig's R, T follow from the rectification: x_rect1 = R1 x1, x_rect2 = R2 x2 and
  x_rect2 = x_rect1 + t with t = P2[:, 3] / f, so R = R2^T R1 and T = R2^T t.
- Kalibr camchain YAML: cam0/cam1 with camera_model pinhole, intrinsics [fu fv pu pv],
  distortion_model radtan (k1 k2 p1 p2) / equidistant (k1..k4, cv2.fisheye) / none,
  distortion_coeffs, resolution [w h], and cam1's T_cn_cnm1 (x_cam1 = T x_cam0, i.e.
  OpenCV's R, T). Kalibr has no rectification: it is computed with stereoRectify
  (alpha 0, as `geovo calibrate` does).

Where the file has no image size, the caller's `image_size` (taken from the images)
is used; without either the file is refused with a line saying so.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import yaml

from geovo.calib.rectify import StereoCalibration, stereo_rectify
from geovo.errors import DataError
from geovo.io.text import read_text


class NoImageSizeError(DataError):
    """The file records no image size and none was given (OpenCV's stereo_calib)."""


OPENCV_SIBLING_SUFFIXES = (".yml", ".yaml", ".xml")
ROS_MODELS = {"plumb_bob": False, "rational_polynomial": False, "equidistant": True,
              "fisheye": True}


def is_opencv_storage(text: str) -> bool:
    """OpenCV FileStorage YAML or XML (which plain YAML readers cannot parse)."""
    head = text.lstrip("\ufeff \t\r\n")[:200]
    return (head.startswith("%YAML:") or "!!opencv-matrix" in text
            or "<opencv_storage>" in head or (head.startswith("<?xml")
                                              and "<opencv_storage" in text[:1000]))


def _node_value(node: cv2.FileNode):
    """A FileNode as plain Python: matrices as arrays, maps as dicts, sequences as lists."""
    if node.isMap():
        keys = node.keys()
        if {"rows", "cols", "dt", "data"} <= set(keys) or {"sizes", "dt", "data"} <= set(keys):
            return np.asarray(node.mat(), dtype=np.float64)
        return {k: _node_value(node.getNode(k)) for k in keys}
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


def read_opencv_storage(path: Path, text: str) -> dict:
    """Every top-level node of an OpenCV FileStorage document (read by cv2.FileStorage)."""
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error as err:
        why = str(err).strip().splitlines()[-1][:120]
        raise DataError(f"{path}: not a readable OpenCV FileStorage file ({why})") from None
    try:
        root = fs.root()
        if not root.isMap():
            raise DataError(f"{path}: expected a mapping of calibration fields at the top")
        return {k: _node_value(root.getNode(k)) for k in root.keys()}
    finally:
        fs.release()


def load_document(path: Path) -> dict:
    """A calibration file's top-level mapping: FileStorage via OpenCV, else YAML/JSON."""
    if not path.is_file():
        raise DataError(f"{path}: calibration file not found")
    text = read_text(path, "calibration")
    if is_opencv_storage(text):
        return read_opencv_storage(path, text)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        line = getattr(getattr(err, "problem_mark", None), "line", None)
        where = f":{line + 1}" if line is not None else ""
        raise DataError(f"{path}{where}: not a readable YAML/JSON calibration file") from None
    if not isinstance(data, dict):
        raise DataError(
            f"{path}: expected a mapping of calibration fields, found {type(data).__name__}"
        )
    return data


def _array(where: str, value, name: str, shape: tuple[int, ...] | None) -> np.ndarray:
    """A matrix field: an array, a list (of lists) or a ROS/OpenCV rows/cols/data block."""
    if isinstance(value, dict):
        if "data" not in value:
            raise DataError(f"{where}: field {name!r} has no 'data' (expected rows/cols/data)")
        data = value["data"]
        try:
            arr = np.asarray(data, dtype=np.float64)
            if "rows" in value and "cols" in value:
                arr = arr.reshape(int(value["rows"]), int(value["cols"]))
        except (TypeError, ValueError):
            raise DataError(f"{where}: field {name!r}: data must be rows x cols numbers, "
                            f"found {repr(data)[:60]}") from None
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError(f"{where}: field {name!r} must hold numbers, "
                            f"found {repr(value)[:60]}") from None
    if shape is not None and arr.size != int(np.prod(shape)):
        raise DataError(f"{where}: field {name!r} must have shape {shape}, found {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{where}: field {name!r} holds non-finite values")
    return arr.ravel() if shape is None else arr.reshape(shape)


def _need(where: str, data: dict, names: tuple[str, ...], what: str):
    for n in names:
        if n in data and data[n] is not None:
            return data[n]
    raise DataError(f"{where}: missing field {' or '.join(repr(n) for n in names)} ({what})")


def _size(where: str, value, name: str) -> tuple[int, int]:
    arr = _array(where, value, name, (2,))
    if np.any(arr <= 0) or np.any(arr != np.round(arr)) or np.any(arr > 1e6):
        raise DataError(f"{where}: field {name!r} must be [width, height] in whole pixels, "
                        f"found {arr.tolist()}")
    return int(arr[0]), int(arr[1])


def _image_size(where: str, file_size: tuple[int, int] | None,
                image_size: tuple[int, int] | None) -> tuple[int, int]:
    if file_size is not None:
        return file_size
    if image_size is not None:
        return (int(image_size[0]), int(image_size[1]))
    raise NoImageSizeError(f"{where}: the file records no image size (OpenCV's stereo_calib writes "
                    "none); it is taken from the images where there are some (geovo rectify, "
                    "geovo run), or from the other file of calibrate --compare")


def q_from_projections(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """The disparity-to-depth matrix stereoRectify returns with its P1, P2 (horizontal rig)."""
    f, cx1, cy = P1[0, 0], P1[0, 2], P1[1, 2]
    cx2, tx = P2[0, 2], P2[0, 3] / P2[0, 0]
    return np.array([[1.0, 0, 0, -cx1], [0, 1.0, 0, -cy], [0, 0, 0, f],
                     [0, 0, -1.0 / tx, (cx1 - cx2) / tx]])


# ---- OpenCV stereo_calib -----------------------------------------------------------------

_INTRINSIC_KEYS = ("M1", "K1", "D1", "M2", "K2", "D2")
_EXTRINSIC_KEYS = ("R", "T")


def _opencv_sibling(path: Path, data: dict) -> Path | None:
    """intrinsics.yml <-> extrinsics.yml (same stem pattern, any FileStorage suffix)."""
    has_intr = any(k in data for k in _INTRINSIC_KEYS)
    has_extr = all(k in data for k in _EXTRINSIC_KEYS)
    if has_intr and has_extr:
        return None
    a, b = ("intrinsics", "extrinsics") if has_intr else ("extrinsics", "intrinsics")
    stems = []
    if re.search(a, path.stem, re.IGNORECASE):
        stems.append(re.sub(a, b, path.stem, flags=re.IGNORECASE))
    stems.append(b)
    for stem in stems:
        for suffix in (path.suffix, *OPENCV_SIBLING_SUFFIXES):
            cand = path.with_name(stem + suffix)
            if cand != path and cand.is_file():
                return cand
    return None


def read_opencv_stereo(path: Path, data: dict,
                       image_size: tuple[int, int] | None) -> StereoCalibration:
    """OpenCV stereo_calib's intrinsics + extrinsics (one file, or the pair)."""
    sources = [path]
    sibling = _opencv_sibling(path, data)
    if sibling is not None:
        other = load_document(sibling)
        data = {**other, **data}
        sources.append(sibling)
    where = " + ".join(str(p) for p in sources)
    missing_what = ("M1 D1 M2 D2 from intrinsics.yml" if not any(k in data for k in
                                                                 _INTRINSIC_KEYS)
                    else "R T from extrinsics.yml")
    K1 = _array(where, _need(where, data, ("M1", "K1"), missing_what), "M1", (3, 3))
    D1 = _array(where, _need(where, data, ("D1",), missing_what), "D1", None)
    K2 = _array(where, _need(where, data, ("M2", "K2"), missing_what), "M2", (3, 3))
    D2 = _array(where, _need(where, data, ("D2",), missing_what), "D2", None)
    R = _array(where, _need(where, data, ("R",), missing_what), "R", (3, 3))
    T = _array(where, _need(where, data, ("T",), missing_what), "T", (3,))
    file_size = None
    for key in ("image_size", "imageSize"):
        if key in data:
            file_size = _size(where, data[key], key)
    if file_size is None and "image_width" in data and "image_height" in data:
        file_size = _size(where, [data["image_width"], data["image_height"]], "image_width")
    size = _image_size(where, file_size, image_size)
    meta = {"tool": "OpenCV FileStorage (stereo_calib)", "files": [str(p) for p in sources]}
    rect = [k for k in ("R1", "R2", "P1", "P2") if k in data]
    if len(rect) == 4:
        R1 = _array(where, data["R1"], "R1", (3, 3))
        R2 = _array(where, data["R2"], "R2", (3, 3))
        P1 = _array(where, data["P1"], "P1", (3, 4))
        P2 = _array(where, data["P2"], "P2", (3, 4))
        Q = (_array(where, data["Q"], "Q", (4, 4)) if "Q" in data
             else q_from_projections(P1, P2))
        meta["rectification"] = "from the file"
        return _build(where, K1, D1, K2, D2, R, T, size, R1, R2, P1, P2, Q, meta)
    meta["rectification"] = "stereoRectify alpha 0 (the file has none)"
    meta["alpha"] = 0.0
    return _rectified(where, K1, D1, K2, D2, R, T, size, meta, fisheye=False)


def _build(where: str, *args, fisheye: bool = False) -> StereoCalibration:
    try:
        return StereoCalibration(*args, fisheye=fisheye)
    except DataError as err:
        raise DataError(f"{where}: {err}") from None


def _rectified(where: str, K1, D1, K2, D2, R, T, size, meta: dict,
               fisheye: bool) -> StereoCalibration:
    try:
        return stereo_rectify(K1, D1, K2, D2, R, T, size, alpha=0.0, meta=meta,
                              fisheye=fisheye)
    except DataError as err:
        raise DataError(f"{where}: {err}") from None
    except cv2.error as err:
        why = str(err).strip().splitlines()[-1][:120]
        raise DataError(f"{where}: OpenCV cannot rectify this rig ({why})") from None


# ---- ROS camera_calibration ---------------------------------------------------------------

def _is_ros_camera(block) -> bool:
    return isinstance(block, dict) and "camera_matrix" in block


def _ros_side(path: Path, block: dict, key: str = "") -> str | None:
    """'left' or 'right' from a block's key, its camera_name, or the file name."""
    for text in (key, str(block.get("camera_name", "")), path.stem):
        low = text.lower()
        if "left" in low and "right" not in low:
            return "left"
        if "right" in low and "left" not in low:
            return "right"
    return None


def _ros_pair(path: Path, data: dict) -> tuple[dict, dict, list[Path]]:
    """The left and right camera blocks, from one file or from left.yaml + right.yaml."""
    if _is_ros_camera(data):
        side = _ros_side(path, data)
        if side is None:
            raise DataError(f"{path}: one ROS camera that is neither 'left' nor 'right' (by "
                            "file name or camera_name); a stereo rig needs left.yaml + "
                            "right.yaml, or one file with a left and a right block")
        other = "right" if side == "left" else "left"
        stem = re.sub(side, other, path.stem, flags=re.IGNORECASE)
        cands = [path.with_name(stem + s) for s in (path.suffix, ".yaml", ".yml")]
        sib = next((c for c in cands if c != path and c.is_file()), None)
        if sib is None:
            raise DataError(f"{path}: the ROS {side} camera's file; its {other} camera "
                            f"{cands[0].name} was not found beside it")
        other_data = load_document(sib)
        if not _is_ros_camera(other_data):
            raise DataError(f"{sib}: expected the ROS {other} camera (camera_matrix, ...)")
        pair = {side: (data, path), other: (other_data, sib)}
        return pair["left"][0], pair["right"][0], [pair["left"][1], pair["right"][1]]
    blocks = {k: v for k, v in data.items() if _is_ros_camera(v)}
    sides: dict[str, dict] = {}
    for k, v in blocks.items():
        side = _ros_side(Path(""), v, str(k))
        if side is not None and side not in sides:
            sides[side] = v
    if len(sides) < 2 and len(blocks) == 2:  # two unnamed cameras: in file order
        sides = dict(zip(("left", "right"), blocks.values(), strict=True))
    if len(sides) < 2:
        raise DataError(f"{path}: expected a left and a right ROS camera block "
                        f"(camera_matrix, ...), found {len(blocks)} camera block(s)")
    return sides["left"], sides["right"], [path]


def _ros_camera(where: str, block: dict):
    K = _array(where, _need(where, block, ("camera_matrix",), "3x3"), "camera_matrix", (3, 3))
    model = str(block.get("distortion_model", "plumb_bob")).strip().lower()
    if model not in ROS_MODELS:
        raise DataError(f"{where}: distortion_model {model!r} is not one geovo can use "
                        f"(expected {', '.join(ROS_MODELS)})")
    D = _array(where, _need(where, block, ("distortion_coefficients", "D"), "1xN"),
               "distortion_coefficients", None)
    R = _array(where, _need(where, block, ("rectification_matrix", "R"), "3x3"),
               "rectification_matrix", (3, 3))
    P = _array(where, _need(where, block, ("projection_matrix", "P"), "3x4"),
               "projection_matrix", (3, 4))
    size = None
    if "image_width" in block and "image_height" in block:
        size = _size(where, [block["image_width"], block["image_height"]], "image_width")
    return K, D, R, P, ROS_MODELS[model], size


def read_ros(path: Path, data: dict, image_size: tuple[int, int] | None) -> StereoCalibration:
    """ROS camera_calibration's stereo result (see the module docstring for R, T)."""
    left, right, sources = _ros_pair(path, data)
    where = " + ".join(str(p) for p in sources)
    K1, D1, R1, P1, fish1, size1 = _ros_camera(where, left)
    K2, D2, R2, P2, fish2, size2 = _ros_camera(where, right)
    if fish1 != fish2:
        raise DataError(f"{where}: the left and right cameras have different distortion models")
    if size1 is not None and size2 is not None and size1 != size2:
        raise DataError(f"{where}: left is {size1[0]}x{size1[1]}, right {size2[0]}x{size2[1]}; "
                        "geovo needs one image size for both")
    size = _image_size(where, size1 or size2, image_size)
    if P1[0, 0] == 0 or P2[0, 0] == 0:
        raise DataError(f"{where}: projection_matrix has f = 0")
    t_rect = np.array([P2[0, 3] / P2[0, 0], P2[1, 3] / P2[1, 1], P2[2, 3]])
    R = R2.T @ R1
    T = R2.T @ t_rect
    meta = {"tool": "ROS camera_calibration", "files": [str(p) for p in sources],
            "rectification": "from the file"}
    return _build(where, K1, D1, K2, D2, R, T, size, R1, R2, P1, P2,
                  q_from_projections(P1, P2), meta, fisheye=fish1)


# ---- Kalibr camchain ------------------------------------------------------------------------

KALIBR_MODELS = {"radtan": False, "equidistant": True, "none": False}


def _kalibr_camera(where: str, name: str, cam) -> tuple[np.ndarray, np.ndarray, bool, tuple]:
    if not isinstance(cam, dict):
        raise DataError(f"{where}: {name} must be a mapping of camera fields")
    w = f"{where}: {name}"
    model = str(cam.get("camera_model", "pinhole")).strip().lower()
    if model != "pinhole":
        raise DataError(f"{w}: camera_model {model!r}; geovo reads Kalibr's pinhole cameras")
    fu, fv, pu, pv = _array(w, _need(w, cam, ("intrinsics",), "[fu fv pu pv]"), "intrinsics",
                            (4,))
    K = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
    dmodel = str(cam.get("distortion_model", "radtan")).strip().lower()
    if dmodel not in KALIBR_MODELS:
        raise DataError(f"{w}: distortion_model {dmodel!r} is not one geovo can use (expected "
                        f"{', '.join(KALIBR_MODELS)})")
    D = _array(w, cam.get("distortion_coeffs", [0.0] * 4), "distortion_coeffs", None)
    if dmodel == "none":
        D = np.zeros(4)
    if D.size != 4:
        raise DataError(f"{w}: distortion_coeffs must have 4 numbers for {dmodel}, "
                        f"found {D.size}")
    # Kalibr radtan is [k1 k2 r1 r2] = OpenCV's (k1, k2, p1, p2); equidistant is cv2.fisheye.
    size = _size(w, _need(w, cam, ("resolution",), "[width height]"), "resolution")
    return K, D, KALIBR_MODELS[dmodel], size


def read_kalibr(path: Path, data: dict) -> StereoCalibration:
    """Kalibr camchain: cam0 is camera 1, cam1 (with T_cn_cnm1) camera 2."""
    where = str(path)
    if "cam1" not in data:
        raise DataError(f"{path}: Kalibr camchain with cam0 only; a stereo rig needs cam1")
    K1, D1, fish1, size1 = _kalibr_camera(where, "cam0", data["cam0"])
    K2, D2, fish2, size2 = _kalibr_camera(where, "cam1", data["cam1"])
    if fish1 != fish2:
        raise DataError(f"{where}: cam0 and cam1 have different distortion models")
    if size1 != size2:
        raise DataError(f"{where}: cam0 is {size1[0]}x{size1[1]}, cam1 {size2[0]}x{size2[1]}; "
                        "geovo needs one image size for both")
    T_10 = _array(f"{where}: cam1", _need(f"{where}: cam1", data["cam1"], ("T_cn_cnm1",),
                                          "4x4 transform from cam0 to cam1"), "T_cn_cnm1",
                  (4, 4))
    R, T = T_10[:3, :3], T_10[:3, 3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise DataError(f"{where}: cam1.T_cn_cnm1 rotation is not orthonormal")
    meta = {"tool": "Kalibr camchain", "files": [str(path)],
            "rectification": "stereoRectify alpha 0 (Kalibr writes none)", "alpha": 0.0}
    return _rectified(where, K1, D1, K2, D2, R, T, size1, meta, fisheye=fish1)


def foreign_kind(data: dict) -> str | None:
    """Which other tool's layout a parsed calibration document has, or None."""
    if "cam0" in data and isinstance(data["cam0"], dict) and "intrinsics" in data["cam0"]:
        return "kalibr"
    if _is_ros_camera(data) or any(_is_ros_camera(v) for v in data.values()):
        return "ros"
    if any(k in data for k in (*_INTRINSIC_KEYS, *_EXTRINSIC_KEYS)):
        return "opencv"
    return None


def read_foreign(path: Path, data: dict,
                 image_size: tuple[int, int] | None = None) -> StereoCalibration:
    kind = foreign_kind(data)
    if kind == "kalibr":
        return read_kalibr(path, data)
    if kind == "ros":
        return read_ros(path, data, image_size)
    if kind == "opencv":
        return read_opencv_stereo(path, data, image_size)
    raise DataError(f"{path}: not a stereo calibration geovo knows: expected geovo's (K1 ... "
                    "rectified), OpenCV's (M1 D1 M2 D2 R T), ROS camera_calibration's "
                    "(camera_matrix ...) or Kalibr's (cam0, cam1)")
