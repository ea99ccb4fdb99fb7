"""Plain CSV GPS logs: `t,lat,lon[,h]` (optional header naming the columns, hdop, sats).

A height may be missing (no column, an empty field or NaN): such logs are evaluated
in the horizontal plane (geovo.evaluation).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from geovo.errors import DataError
from geovo.io.gps.common import _finish, _read
from geovo.types import GpsTrack

_CSV_NAMES = {
    "t": ("t", "t_s", "time", "time_s", "timestamp", "stamp"),
    "lat": ("lat", "lat_deg", "latitude"),
    "lon": ("lon", "lon_deg", "lng", "long", "longitude"),
    "h": ("h", "h_m", "height", "height_m", "alt", "alt_m", "altitude", "ele", "elevation"),
    "hdop": ("hdop",),
    "sats": ("sats", "sat", "satellites", "num_sats", "nsat"),
    "accuracy": ("accuracy", "accuracy_m", "acc", "acc_m", "pos_accuracy", "hacc", "h_acc"),
}
_CSV_ALIAS = {alias: key for key, names in _CSV_NAMES.items() for alias in names}


def read_gps_csv(path: str | os.PathLike) -> GpsTrack:
    """CSV `t,lat,lon,h` (seconds, any origin; degrees; metres); optional header.

    A header (first data line that is not all numbers) names the columns, which
    may then be in any order and may add `hdop`, `sats` and `accuracy` (the
    receiver's 1-sigma position accuracy, m; weights the auto alignment); unknown columns are
    ignored. Lines starting with `#` and blank lines are skipped. Without a header,
    three columns are `t,lat,lon`. The height may be absent, empty or NaN (NaN in
    the track).
    """
    p, data = _read(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise DataError(f"{p}: line {line}: not UTF-8 text") from None
    rows: list[tuple[int, list[str]]] = [
        (i, [c.strip() for c in s.split(",")])
        for i, s in enumerate(text.splitlines(), start=1)
        if s.strip() and not s.lstrip().startswith("#")
    ]
    if not rows:
        raise DataError(f"{p}: no GPS fixes found (empty CSV)")
    cols = {"t": 0, "lat": 1, "lon": 2, "h": 3}
    names = ["t", "lat", "lon", "h"]
    ncols = 4
    first_ln, first = rows[0]
    if _all_numbers(first) and len(first) == 3:
        cols, names, ncols = {"t": 0, "lat": 1, "lon": 2}, ["t", "lat", "lon"], 3
    elif not _all_numbers(first):
        cols, names = {}, []
        for j, name in enumerate(first):
            key = _CSV_ALIAS.get(name.lower())
            names.append(key or name)
            if key is not None and key not in cols:
                cols[key] = j
        missing = [k for k in ("t", "lat", "lon") if k not in cols]
        if missing:
            raise DataError(f"{p}: line {first_ln}: header {','.join(first)!r} lacks column(s) "
                            f"{', '.join(missing)}; expected t,lat,lon[,h,hdop,sats,accuracy]")
        ncols = len(first)
        rows = rows[1:]
    n = len(rows)
    out = {k: np.full(n, np.nan) for k in _CSV_NAMES}
    line_no = np.empty(n, dtype=np.int64)
    for i, (ln, fields) in enumerate(rows):
        line_no[i] = ln
        if len(fields) != ncols:
            raise DataError(f"{p}: line {ln}: expected {ncols} comma-separated fields "
                            f"({','.join(names)}), found {len(fields)}")
        for key, j in cols.items():
            s = fields[j]
            if s == "" and key in ("h", "hdop", "sats", "accuracy"):
                continue
            try:
                out[key][i] = float(s)
            except ValueError:
                raise DataError(f"{p}: line {ln}, field {j + 1} ({key}): expected a number, "
                                f"found {s!r}") from None
    bad_t = ~np.isfinite(out["t"])
    if bad_t.any():
        raise DataError(f"{p}: line {int(line_no[int(np.argmax(bad_t))])}: time is not finite")
    acc = out["accuracy"]
    bad_acc = np.isfinite(acc) & (acc <= 0) | np.isinf(acc)
    if bad_acc.any():
        i = int(np.argmax(bad_acc))
        raise DataError(f"{p}: line {int(line_no[i])}: accuracy {float(acc[i])}: expected a "
                        "positive position accuracy in metres")
    track = _finish(p, "CSV", out["t"], out["lat"], out["lon"], out["h"], out["hdop"],
                    out["sats"], line_no, None)
    return dataclasses.replace(track, accuracy_m=acc) if "accuracy" in cols else track


def _all_numbers(fields: list[str]) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------- any
