"""What runs write: strict JSON documents and small track CSVs (no task kinds here)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from geovo.errors import DataError
from geovo.io.atomic import atomic_write_text

RESULT = "result.json"
ERROR = "error.json"
RUN = "run.json"


def jsonable(obj: Any) -> Any:
    """Plain JSON types; NaN/inf become null so the file stays strict JSON."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dump_json(obj: Any) -> str:
    return json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_track(path: Path, columns: dict[str, np.ndarray]) -> None:
    """A small CSV (header + rows) of equally long numeric columns, written atomically."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    lines = [",".join(names)] + [",".join(f"{v:.9g}" for v in row) for row in data]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_track(path: Path) -> dict[str, np.ndarray]:
    return parse_track(Path(path).read_text(encoding="utf-8"), str(path))


def parse_track(text: str, where: str) -> dict[str, np.ndarray]:
    """The columns of a track CSV written by write_track; DataError names the file."""
    lines = text.splitlines()
    if not lines:
        raise DataError(f"{where}: empty track file, expected a header line")
    header = lines[0].strip().split(",")
    try:
        data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    except ValueError as err:
        raise DataError(f"{where}: not a numeric CSV track ({err})") from None
    if data.size and data.shape[1] != len(header):
        raise DataError(f"{where}: {len(header)} header names but {data.shape[1]} columns")
    return {n: data[:, i] if data.size else np.zeros(0) for i, n in enumerate(header)}
