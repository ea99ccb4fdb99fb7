"""Per-frame camera timestamps: one number (seconds) per line, e.g. KITTI `times.txt`.

Same text rules as the pose files (`#` comment lines, no blank lines, UTF-8 BOM
and CRLF accepted). Times must strictly increase: a repeated or decreasing time
is reported with both line numbers, because every later step (pose i at frame
i*k, interpolation at GPS times) silently goes wrong otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from geovo.errors import DataError
from geovo.io.atomic import atomic_write_text
from geovo.io.poses import check_strictly_increasing, read_number_table


def read_frame_times(path: str | os.PathLike) -> np.ndarray:
    """(F,) frame times in seconds, strictly increasing, from a one-column text file."""
    p = Path(path)
    values, line_no = read_number_table(p, 1, "frame time: one number of seconds per line")
    t_s = values[:, 0].copy()
    check_strictly_increasing(p, t_s, line_no, "frame time")
    return t_s


def write_frame_times(path: str | os.PathLike, t_s: np.ndarray) -> None:
    """One time per line in Python's shortest round-trip form, so reading it back is exact."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise DataError(f"{path}: frame times must be a 1-D array, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise DataError(f"{path}: refusing to write frame {int(np.argmin(np.isfinite(t)))}: "
                        "NaN or inf time")
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{path}: refusing to write frame times that do not strictly increase: "
                        f"frame {i + 1} t={t[i + 1]!r} s after frame {i} t={t[i]!r} s")
    atomic_write_text(path, "".join(f"{x!r}\n" for x in t.tolist()))
