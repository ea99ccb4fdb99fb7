"""KITTI OXTS GPS/INS logs: a GPS source, and the ground-truth pose of camera 0 (METHOD §8).

An OXTS folder holds `data/NNNNNNNNNN.txt` (one sample of 30 numbers each) and
`timestamps.txt` (one `YYYY-MM-DD HH:MM:SS.fffffffff` line per index: sample
file i has its stamp on line i, 0-based, as the devkit reads it, so a missing
sample file leaves its line unused), at 10 Hz in sync drives, 100 Hz in
extract drives, or irregular; only strictly increasing times are required.
As GPS, fields 0-2 (lat, lon, alt) become a GpsTrack whose quality is numsats
(field 26) and pos_accuracy (field 23, m).

As ground truth the devkit convention is followed: Mercator with the scale
s = cos(lat0) of the first sample, x = s r lon, y = s r ln tan(pi (90 + lat) / 360),
z = alt, R = Rz(yaw) Ry(pitch) Rx(roll): that is T_w_imu. Camera 0 (rectified)
is T_cam0_imu = R_rect_00 T_velo_cam T_imu_velo, so T_w_cam0 = T_w_imu T_cam0_imu^-1.
Poses at frame times are interpolated between samples, linearly for the
position and by slerp for the rotation (scipy), then expressed relative to
the first frame.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from geovo.errors import DataError
from geovo.types import GpsTrack

EARTH_RADIUS_M = 6378137.0  # devkit latlonToMercator
POS_ACCURACY_COLUMN = 23
NUMSATS_COLUMN = 26
N_FIELDS = 30
_STAMP_RE = re.compile(r"(\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2})(?:\.(\d{1,9}))?")


NO_STAMP = np.iinfo(np.int64).min  # a blank line of a timestamps file


def read_stamp_lines_ns(path: Path) -> np.ndarray:
    """KITTI date-time lines -> absolute int64 ns since the Unix epoch (UTC), one per line.

    Element i is line i + 1 (file i of the devkit); blank lines are NO_STAMP, trailing
    blank lines are dropped.
    """
    if not path.is_file():
        raise DataError(f"{path}: timestamps file not found")
    ns: list[int] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip()
            if not s:
                ns.append(NO_STAMP)
                continue
            m = _STAMP_RE.fullmatch(s)
            if m is None:
                raise DataError(
                    f"{path}:{lineno}: expected 'YYYY-MM-DD HH:MM:SS.fffffffff', found {s[:60]!r}"
                )
            try:
                dt = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S").replace(tzinfo=UTC)
            except ValueError:
                raise DataError(f"{path}:{lineno}: not a valid date-time: {s!r}") from None
            frac = (m.group(2) or "").ljust(9, "0")
            ns.append(int(dt.timestamp()) * 1_000_000_000 + int(frac))
    while ns and ns[-1] == NO_STAMP:
        ns.pop()
    if not ns:
        raise DataError(f"{path}: no timestamps")
    return np.asarray(ns, dtype=np.int64)


def read_stamps_ns(path: Path) -> np.ndarray:
    """The stamps of a KITTI timestamps file in order, blank lines skipped."""
    ns = read_stamp_lines_ns(path)
    return ns[ns != NO_STAMP]


def file_index(path: Path) -> int | None:
    """The devkit index of a data file (`0000000042.png` -> 42), None for other names."""
    return int(path.stem) if path.stem.isdigit() else None


def stamps_of_files(stamps_path: Path, files: list[Path], strict: bool = True) -> np.ndarray:
    """Absolute ns of each data file: line i of `stamps_path` for the file numbered i.

    This is how the devkit reads a drive: real extract drives lose files (a camera
    missed a frame) but keep one timestamp line per index. Files whose names are not
    numbers are matched by position instead, which needs one line per file. The
    stamps of the files must increase (`strict`), or at least never go back.
    """
    lines = read_stamp_lines_ns(stamps_path)
    idx = [file_index(f) for f in files]
    if any(i is None for i in idx):
        valid = lines[lines != NO_STAMP]
        if valid.shape[0] != len(files):
            raise DataError(f"{stamps_path}: expected {len(files)} timestamps (one per file, "
                            f"the names are not frame numbers), found {valid.shape[0]}")
        out, line_of = valid, [int(k) + 1 for k in np.nonzero(lines != NO_STAMP)[0]]
    else:
        ii = np.asarray(idx, dtype=np.int64)
        if ii.size and int(ii.max()) >= lines.shape[0]:
            k = int(np.argmax(ii))
            raise DataError(f"{stamps_path}: has {lines.shape[0]} timestamp lines, but "
                            f"{files[k].name} (index {int(ii[k])}) needs line {int(ii[k]) + 1}; "
                            "line i holds the stamp of file i")
        out = lines[ii]
        blank = np.nonzero(out == NO_STAMP)[0]
        if blank.size:
            k = int(blank[0])
            raise DataError(f"{stamps_path}:{int(ii[k]) + 1}: blank line, but it is the "
                            f"timestamp of {files[k].name}")
        line_of = [int(i) + 1 for i in ii]
    step = np.diff(out)
    back = np.nonzero(step <= 0 if strict else step < 0)[0]
    if back.size:
        k = int(back[0])
        raise DataError(f"{stamps_path}: line {line_of[k + 1]} ({files[k + 1].name}) "
                        f"{'is not after' if strict else 'goes back in time from'} line "
                        f"{line_of[k]} ({files[k].name}); times must "
                        f"{'strictly increase' if strict else 'not go back'}")
    return out


def ns_to_datetime(t_ns: int) -> datetime:
    """Absolute ns -> UTC datetime (microsecond resolution)."""
    return datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=int(t_ns) // 1000)


def oxts_dir(path: str | os.PathLike) -> Path | None:
    """The OXTS folder for `path` (the folder itself or DRIVE/oxts), or None."""
    p = Path(path)
    for cand in (p, p / "oxts"):
        if (cand / "data").is_dir() and (cand / "timestamps.txt").is_file():
            return cand
    return None


@dataclass(frozen=True)
class OxtsLog:
    """Raw OXTS samples: absolute times (ns since epoch) and the (N, 30) field table."""

    t_ns: np.ndarray
    fields: np.ndarray
    path: Path


def read_oxts_log(path: str | os.PathLike) -> OxtsLog:
    """Read data/*.txt + timestamps.txt of an OXTS folder (or of DRIVE/oxts)."""
    root = oxts_dir(path)
    if root is None:
        raise DataError(f"{path}: not an OXTS folder (expected data/*.txt and timestamps.txt, "
                        "or oxts/ inside a drive)")
    files = sorted((root / "data").glob("*.txt"))
    if not files:
        raise DataError(f"{root / 'data'}: no OXTS sample files (*.txt) found")
    t_ns = stamps_of_files(root / "timestamps.txt", files)  # sample i: line i
    fields = np.empty((len(files), N_FIELDS))
    for k, f in enumerate(files):
        text = f.read_text(encoding="utf-8", errors="replace").split()
        if len(text) != N_FIELDS:
            raise DataError(f"{f}: expected {N_FIELDS} OXTS fields, found {len(text)}")
        try:
            fields[k] = [float(x) for x in text]
        except ValueError:
            bad = next(x for x in text if not _is_number(x))
            raise DataError(f"{f}: expected numbers, found {bad[:30]!r}") from None
    return OxtsLog(t_ns, fields, root)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_oxts(path: str | os.PathLike) -> GpsTrack:
    """An OXTS folder as a GpsTrack: lat/lon/alt, numsats as sats, pos_accuracy as accuracy_m."""
    log = read_oxts_log(path)
    f = log.fields
    t_s = (log.t_ns - log.t_ns[0]).astype(np.float64) * 1e-9
    bad = ~((np.abs(f[:, 0]) <= 90) & (np.abs(f[:, 1]) <= 180) & np.isfinite(f[:, :3]).all(1))
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(f"{log.path / 'data'}: sample {i} has lat={f[i, 0]!r}, lon={f[i, 1]!r}; "
                        "expected latitude within [-90, 90] and longitude within [-180, 180]")
    return GpsTrack(t_s, f[:, 0], f[:, 1], f[:, 2], None, f[:, NUMSATS_COLUMN],
                    ns_to_datetime(log.t_ns[0]), f"{log.path} (OXTS)",
                    accuracy_m=f[:, POS_ACCURACY_COLUMN])


# ----------------------------------------------------------------------------- poses


POSE_FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw")


def rigid(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 [R t; 0 1]."""
    out = np.eye(4)
    out[:3, :3] = np.asarray(r, dtype=float).reshape(3, 3)
    out[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return out


def inv_rigid(t: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4, 4) rigid transforms as [R^T, -R^T t]: exact where LU is not
    (Mercator translations are ~5e6 m, and a general inverse loses micrometres)."""
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def imu_poses(fields: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_w_imu of every sample (devkit Mercator + Rz Ry Rx), not yet relative."""
    lat, lon, alt = fields[:, 0], fields[:, 1], fields[:, 2]
    roll, pitch, yaw = fields[:, 3], fields[:, 4], fields[:, 5]
    scale = np.cos(lat[0] * np.pi / 180.0)
    x = scale * EARTH_RADIUS_M * lon * np.pi / 180.0
    y = scale * EARTH_RADIUS_M * np.log(np.tan(np.pi * (90.0 + lat) / 360.0))
    from scipy.spatial.transform import Rotation

    # "ZYX" intrinsic = Rz(yaw) Ry(pitch) Rx(roll)
    r = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    out = np.tile(np.eye(4), (fields.shape[0], 1, 1))
    out[:, :3, :3] = r
    out[:, :3, 3] = np.column_stack([x, y, alt])
    return out


def interpolate_poses(t_src: np.ndarray, poses: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Poses at t_query: positions linearly, rotations by slerp (t_query inside t_src)."""
    from scipy.spatial.transform import Rotation, Slerp

    t_src = np.asarray(t_src, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    out = np.tile(np.eye(4), (t_query.size, 1, 1))
    for k in range(3):
        out[:, k, 3] = np.interp(t_query, t_src, poses[:, k, 3])
    out[:, :3, :3] = Slerp(t_src, Rotation.from_matrix(poses[:, :3, :3]))(t_query).as_matrix()
    return out


def cam0_ground_truth(log: OxtsLog, t_cam0_imu: np.ndarray, frame_t_ns: np.ndarray,
                      tolerance_ns: int | None = None) -> np.ndarray:
    """(N, 4, 4) pose of rectified camera 0 at the frame times, relative to the first frame.

    Frames up to `tolerance_ns` (default half the median OXTS period) outside
    the log are clamped to its end; further out is a DataError.
    """
    pose_fields = log.fields[:, :6]
    bad = ~np.isfinite(pose_fields)
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        raise DataError(f"{log.path / 'data'}: sample {i}: field {j} ({POSE_FIELDS[j]}) is "
                        f"{float(pose_fields[i, j])!r}; expected a finite number for the "
                        "ground-truth pose")
    t_ref = log.t_ns[0]
    t_src = (log.t_ns - t_ref).astype(np.float64) * 1e-9
    t_q = (np.asarray(frame_t_ns, dtype=np.int64) - t_ref).astype(np.float64) * 1e-9
    tol_s = (float(np.median(np.diff(t_src))) / 2 if t_src.size > 1 else 0.0) \
        if tolerance_ns is None else tolerance_ns * 1e-9
    if t_q.min() < t_src[0] - tol_s or t_q.max() > t_src[-1] + tol_s:
        raise DataError(
            f"{log.path}: frames span {t_q.min():.3f}..{t_q.max():.3f} s but the OXTS log only "
            f"{t_src[0]:.3f}..{t_src[-1]:.3f} s (relative to its first sample); no ground truth "
            "outside it"
        )
    if t_src.size < 2:
        raise DataError(f"{log.path}: one OXTS sample; ground truth needs at least two")
    t_w_cam = imu_poses(log.fields) @ inv_rigid(t_cam0_imu)
    g = interpolate_poses(t_src, t_w_cam, np.clip(t_q, t_src[0], t_src[-1]))
    return inv_rigid(g[0]) @ g
