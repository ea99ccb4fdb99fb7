"""Atomic output: write to a temporary file (or folder) beside the target, then rename.

An interrupted run therefore never leaves a half-written file under the final
name, and an existing file is replaced only once the new one is complete. Files
get the permissions a plain `open()` would give (0666 minus the umask), not
mkstemp's private 0600. `replace_dir` does the same for a whole output folder,
so a folder never holds files of two runs; it records what it wrote in
`manifest.json`. JSON is written without NaN/Infinity (they become null), so
every file is valid JSON for any reader.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import IO


def current_umask() -> int:
    """The process umask, read without changing it where Linux allows (threads may be running)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file for writing that becomes `path` only if the block succeeds."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports 'w' and 'wb', got {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    with atomic_open(path, "w", encoding=encoding, newline="") as fh:
        fh.write(text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def jsonable(obj):
    """Plain JSON types: numpy scalars/arrays to Python, NaN/inf to None (null)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str):
        return jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def json_text(obj, indent: int | None = 2) -> str:
    """Strict JSON text (never NaN/Infinity) ending in a newline."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False) + "\n"


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_text(path, json_text(obj))


MANIFEST = "manifest.json"


def _check_parent(p: Path) -> None:
    from geovo.errors import ConfigError

    parent = p.parent if str(p.parent) else Path(".")
    for anc in (parent, *parent.parents):
        if anc.exists():
            if not anc.is_dir():
                raise ConfigError(f"--out {p}: {anc} is a file, not a folder")
            if not os.access(anc, os.W_OK | os.X_OK):
                raise ConfigError(f"--out {p}: cannot write in {anc} (permission denied)")
            return


def check_out_file(path: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse an output file path before any work: an existing folder or an unwritable place."""
    from geovo.errors import ConfigError

    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{option} {p}: is a folder; give a file name")
    _check_parent(p)
    return p


def check_out_dir(path: str | os.PathLike, own_files: tuple[str, ...] | None = None) -> Path:
    """Refuse an output folder before any work: a file, an unwritable place, or someone's folder.

    With `own_files` (the folder is replaced whole, see `replace_dir`), an existing
    folder is ours only when it is empty, holds a geovo manifest, or holds nothing
    but names a run writes (e.g. one written before manifests existed).
    """
    from geovo.errors import ConfigError

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"--out {p}: exists and is not a folder; give a folder name")
    if own_files is not None and p.is_dir():
        names = {c.name for c in p.iterdir()}
        if names and MANIFEST not in names and not names <= set(own_files):
            raise ConfigError(
                f"--out {p}: folder holds other files ({sorted(names - set(own_files))[0]}, "
                f"...) and no geovo {MANIFEST}; give a new or empty folder so nothing of yours "
                "is replaced"
            )
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {p}: cannot write in this folder (permission denied)")
    _check_parent(p)
    return p


@contextlib.contextmanager
def replace_dir(path: str | os.PathLike, what: str = "run") -> Iterator[Path]:
    """Yield an empty temporary sibling folder that replaces `path` whole if the block succeeds.

    On an error or Ctrl-C the temporary folder is removed and `path` is untouched,
    so a failed rerun never leaves new files beside an old summary.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~current_umask())
    try:
        yield tmp
        files = sorted(str(f.relative_to(tmp)) for f in tmp.rglob("*") if f.is_file())
        manifest = {"what": what, "written_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                    "files": files}
        atomic_write_json(tmp / MANIFEST, manifest)
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old",
                                        dir=target.parent))
            os.replace(target, old / "x")
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def atomic_write_fsspec(fs, path: str, data: bytes) -> None:
    """The same promise on an fsspec file system (S3, GCS, ...): a temporary key, then a move.

    Object stores have no rename: `fs.mv` copies the finished temporary object to the
    final key and deletes it, so a reader sees either the old object or the whole new one.
    """
    import uuid

    parent, _, name = path.rstrip("/").rpartition("/")
    tmp = f"{parent}/.{name}.{uuid.uuid4().hex[:12]}.tmp" if parent else f".{name}.tmp"
    try:
        fs.pipe_file(tmp, data)
        fs.mv(tmp, path)
    except BaseException:
        with contextlib.suppress(Exception):
            fs.rm_file(tmp)
        raise
