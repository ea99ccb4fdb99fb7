"""KITTI and TUM pose files, read and written exactly as evo does.

evo (`evo.tools.file_interface`) is the reference tool users compare against, so
the files geovo writes are byte-identical to evo's (`numpy.savetxt` defaults:
`%.18e`, one space, `\\n`) and every file evo reads is read to the same numbers.
Reading rules taken from evo: a UTF-8 BOM is skipped (UTF-16 with a BOM is read
too, via geovo.io.text); a line whose first
character is `#` is a comment; any other line is data, so a blank line or an
indented `#` is an error (evo refuses those files too); `\\r\\n` and `\\r` end
lines like `\\n`. Deliberately more lenient than evo in one way: numbers may be
separated by any run of spaces/tabs and a line may end in whitespace, because
real VO outputs (libviso2, the fer-bumble files) end every line with a space.
TUM quaternions are `qx qy qz qw` in the file; rotations use evo's formulas
(normalised on reading; written via the eigenvector method of
`transformations.quaternion_from_matrix`, w >= 0). geovo also rejects what evo
accepts silently: NaN/inf values, zero quaternions and TUM timestamps that do
not strictly increase.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from geovo.errors import ConfigError, DataError
from geovo.io.atomic import atomic_write_bytes
from geovo.io.text import read_text, strip_bom
from geovo.types import Trajectory

KITTI_COLUMNS = 12
TUM_COLUMNS = 8
_EPS_QUAT = np.finfo(float).eps * 4.0  # evo's transformations._EPS
PoseFormat = Literal["kitti", "tum"]


@dataclass(frozen=True)
class TumTrajectory(Trajectory):
    """A Trajectory read from a TUM file that remembers its quaternions exactly as read.

    evo keeps the file's quaternions, so writing a TUM file it read reproduces the
    input byte for byte; geovo does the same, but only while `poses` still hold
    exactly the rotations of those quaternions (otherwise they are recomputed).
    """

    quat_xyzw: np.ndarray | None = None  # (N, 4) as in the file, not normalised

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.quat_xyzw is not None:
            q = np.asarray(self.quat_xyzw, dtype=np.float64)
            if q.shape != (len(self), 4):
                raise ValueError(f"quat_xyzw must have shape ({len(self)}, 4), got {q.shape}")
            object.__setattr__(self, "quat_xyzw", q)


# ----------------------------------------------------------------------------- text tables


def _diagnose(
    path: Path, lines: list[str], line_no: np.ndarray, ncols: int, what: str
) -> np.ndarray:
    """Slow, exact per-line parse: raises on the first bad line, else returns the table."""
    rows = np.empty((len(lines), ncols))
    for i, line in enumerate(lines):
        fields = line.split()
        ln = int(line_no[i])
        if not fields:
            raise DataError(f"{path}: line {ln}: blank line; expected {ncols} numbers ({what})")
        if len(fields) != ncols:
            raise DataError(
                f"{path}: line {ln}: expected {ncols} number{'s' * (ncols != 1)} ({what}), "
                f"found {len(fields)}"
            )
        for j, tok in enumerate(fields):
            try:
                rows[i, j] = float(tok)
            except ValueError:
                raise DataError(
                    f"{path}: line {ln}, field {j + 1}: expected a number, found {tok!r}"
                ) from None
    return rows


def read_number_table(
    path: str | os.PathLike, ncols: int | None, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """Parse a whitespace-separated table of numbers with evo's comment/blank-line rules.

    Returns (values (L, ncols), 1-based file line number of every row). With
    `ncols=None` the column count is taken from the first data line. NaN/inf are
    rejected naming the line. Fast path: numpy's C parser; on any doubt an exact
    per-line parse finds the offending line for the message.
    """
    p = Path(path)
    text = read_text(p, what)
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()  # the newline that ends the last line
    if "#" in text:
        keep = [i for i, s in enumerate(lines) if not s.startswith("#")]
        lines = [lines[i] for i in keep]
        line_no = np.asarray(keep, dtype=np.int64) + 1
    else:
        line_no = np.arange(1, len(lines) + 1, dtype=np.int64)
    if not lines:
        raise DataError(f"{p}: no data lines ({what}); the file is empty or only comments")
    if ncols is None:
        ncols = len(lines[0].split())
        if ncols == 0:
            raise DataError(f"{p}: line {int(line_no[0])}: blank line ({what})")
    try:
        # numpy's C parser over a list of lines is faster than over one stream
        values = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
        ok = values.shape == (len(lines), ncols)  # loadtxt skips blank lines: caught here
    except ValueError:
        ok = False
    if not ok:
        values = _diagnose(p, lines, line_no, ncols, what)
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise DataError(f"{p}: line {int(line_no[i])}: NaN or inf value ({what})")
    return values, line_no


def check_strictly_increasing(path: Path, t_s: np.ndarray, line_no: np.ndarray, what: str) -> None:
    bad = np.nonzero(np.diff(t_s) <= 0)[0]
    if bad.size:
        i = int(bad[0])
        kind = "duplicated" if t_s[i + 1] == t_s[i] else "decreasing"
        raise DataError(
            f"{path}: {kind} {what}: line {int(line_no[i + 1])} has t={float(t_s[i + 1])!r} s "
            f"after line {int(line_no[i])} with t={float(t_s[i])!r} s; times must strictly "
            "increase"
        )


def _format_rows(mat: np.ndarray) -> bytes:
    """numpy.savetxt(fmt='%.18e', delimiter=' ') output, built in large chunks."""
    if mat.shape[0] == 0:
        return b""
    row_fmt = " ".join(["%.18e"] * mat.shape[1]) + "\n"
    chunk_rows = 20000
    parts = []
    for start in range(0, mat.shape[0], chunk_rows):
        block = mat[start : start + chunk_rows]
        parts.append((row_fmt * block.shape[0]) % tuple(block.ravel().tolist()))
    return "".join(parts).encode("ascii")


# ----------------------------------------------------------------------------- rotations


def quat_wxyz_to_rotation(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions -> (N, 3, 3) rotations, evo's `quaternion_matrix` vectorised.

    Quaternions are normalised (as in evo); a (near) zero quaternion is the caller's problem.
    """
    q = np.array(q_wxyz, dtype=np.float64)
    n = np.einsum("ij,ij->i", q, q)
    q *= np.sqrt(2.0 / n)[:, None]
    o = q[:, :, None] * q[:, None, :]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1.0 - o[:, 2, 2] - o[:, 3, 3]
    r[:, 0, 1] = o[:, 1, 2] - o[:, 3, 0]
    r[:, 0, 2] = o[:, 1, 3] + o[:, 2, 0]
    r[:, 1, 0] = o[:, 1, 2] + o[:, 3, 0]
    r[:, 1, 1] = 1.0 - o[:, 1, 1] - o[:, 3, 3]
    r[:, 1, 2] = o[:, 2, 3] - o[:, 1, 0]
    r[:, 2, 0] = o[:, 1, 3] - o[:, 2, 0]
    r[:, 2, 1] = o[:, 2, 3] + o[:, 1, 0]
    r[:, 2, 2] = 1.0 - o[:, 1, 1] - o[:, 2, 2]
    return r


def rotation_to_quat_wxyz(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 4) unit quaternions w >= 0, evo's eigenvector method.

    Same K matrix (lower triangle, /3) and `numpy.linalg.eigh` as evo's
    `quaternion_from_matrix(isprecise=False)`, so the digits written agree with evo.
    """
    r = np.asarray(r, dtype=np.float64)
    m00, m01, m02 = r[:, 0, 0], r[:, 0, 1], r[:, 0, 2]
    m10, m11, m12 = r[:, 1, 0], r[:, 1, 1], r[:, 1, 2]
    m20, m21, m22 = r[:, 2, 0], r[:, 2, 1], r[:, 2, 2]
    k = np.zeros((r.shape[0], 4, 4))
    k[:, 0, 0] = m00 - m11 - m22
    k[:, 1, 0] = m01 + m10
    k[:, 1, 1] = m11 - m00 - m22
    k[:, 2, 0] = m02 + m20
    k[:, 2, 1] = m12 + m21
    k[:, 2, 2] = m22 - m00 - m11
    k[:, 3, 0] = m21 - m12
    k[:, 3, 1] = m02 - m20
    k[:, 3, 2] = m10 - m01
    k[:, 3, 3] = m00 + m11 + m22
    k /= 3.0
    w, v = np.linalg.eigh(k)
    best = np.argmax(w, axis=1)
    q = v[np.arange(r.shape[0]), :, best][:, [3, 0, 1, 2]]
    return np.where(q[:, :1] < 0.0, -q, q)


# ----------------------------------------------------------------------------- KITTI


def read_kitti_poses(path: str | os.PathLike) -> Trajectory:
    """KITTI pose file: 12 numbers a line (row-major 3x4 [R|t]); no timestamps."""
    values, _ = read_number_table(path, KITTI_COLUMNS, "KITTI pose: row-major 3x4 [R|t]")
    poses = np.zeros((values.shape[0], 4, 4))
    poses[:, :3, :] = values.reshape(-1, 3, 4)
    poses[:, 3, 3] = 1.0
    return Trajectory(poses)


def _check_writable(traj: Trajectory, path: str | os.PathLike) -> None:
    bad = ~np.isfinite(traj.poses).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"{path}: refusing to write pose {int(np.argmax(bad))}: NaN or inf")


def write_kitti_poses(path: str | os.PathLike, traj: Trajectory) -> None:
    """Write the first 3 rows of every pose, byte-identical to evo's write_kitti_poses_file."""
    _check_writable(traj, path)
    atomic_write_bytes(path, _format_rows(traj.poses[:, :3, :].reshape(-1, 12)))


# ----------------------------------------------------------------------------- TUM


def read_tum_trajectory(path: str | os.PathLike) -> TumTrajectory:
    """TUM file `t tx ty tz qx qy qz qw`; timestamps must strictly increase."""
    p = Path(path)
    values, line_no = read_number_table(p, TUM_COLUMNS, "TUM: t tx ty tz qx qy qz qw")
    t_s = values[:, 0].copy()
    check_strictly_increasing(p, t_s, line_no, "TUM timestamp")
    quat_xyzw = values[:, 4:8].copy()
    zero = np.einsum("ij,ij->i", quat_xyzw, quat_xyzw) < _EPS_QUAT
    if zero.any():
        ln = int(line_no[int(np.argmax(zero))])
        raise DataError(f"{p}: line {ln}: zero quaternion (qx qy qz qw); expected a rotation")
    poses = np.zeros((values.shape[0], 4, 4))
    poses[:, :3, :3] = quat_wxyz_to_rotation(np.roll(quat_xyzw, 1, axis=1))
    poses[:, :3, 3] = values[:, 1:4]
    poses[:, 3, 3] = 1.0
    return TumTrajectory(poses, t_s, quat_xyzw)


def _quat_xyzw_for_writing(traj: Trajectory) -> np.ndarray:
    stored = getattr(traj, "quat_xyzw", None)
    if stored is not None and stored.shape == (len(traj), 4):
        # Reuse the file's quaternions only if they still give exactly these rotations.
        if np.array_equal(quat_wxyz_to_rotation(np.roll(stored, 1, axis=1)), traj.rotations):
            return stored
    return np.roll(rotation_to_quat_wxyz(traj.rotations), -1, axis=1)


def write_tum_trajectory(path: str | os.PathLike, traj: Trajectory) -> None:
    """Write `t tx ty tz qx qy qz qw`, byte-identical to evo's write_tum_trajectory_file."""
    if traj.timestamps_s is None:
        raise DataError(f"{path}: a TUM file needs timestamps; the trajectory has none")
    _check_writable(traj, path)
    mat = np.column_stack((traj.timestamps_s, traj.positions_m, _quat_xyzw_for_writing(traj)))
    atomic_write_bytes(path, _format_rows(mat))


# ----------------------------------------------------------------------------- either


def read_poses(path: str | os.PathLike, fmt: PoseFormat | None = None) -> Trajectory:
    """Read KITTI or TUM poses; `fmt=None` detects by column count (12 KITTI, 8 TUM)."""
    if fmt == "kitti":
        return read_kitti_poses(path)
    if fmt == "tum":
        return read_tum_trajectory(path)
    if fmt is not None:
        raise ConfigError(f"pose format must be 'kitti', 'tum' or None (detect), got {fmt!r}")
    p = Path(path)
    first = _first_data_line(p)
    n = len(first[1].split())
    if n == KITTI_COLUMNS:
        return read_kitti_poses(p)
    if n == TUM_COLUMNS:
        return read_tum_trajectory(p)
    raise DataError(
        f"{p}: line {first[0]}: cannot detect the pose format: expected 12 numbers (KITTI) "
        f"or 8 (TUM), found {n}"
    )


def _first_data_line(path: Path) -> tuple[int, str]:
    if not path.is_file():
        raise DataError(f"{path}: pose file not found")
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    body, enc = strip_bom(head)
    text = body.decode(enc, "replace").replace("\r\n", "\n").replace("\r", "\n")
    for i, line in enumerate(text.split("\n")):
        if not line.startswith("#"):
            return i + 1, line
    raise DataError(f"{path}: no data line in the first 64 KiB (only comments?)")
