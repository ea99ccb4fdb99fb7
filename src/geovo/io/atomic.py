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
# Names a recording or dataset folder has: a folder without a manifest that holds one of
# them is someone's data, even when a command writes the same names.
DATASET_NAMES = frozenset({"left", "right", "image_0", "image_1", "image_00", "image_01",
                           "frame_times.txt", "times.txt", "calib.yaml", "calib.txt",
                           "gps.gpx", "poses_true.txt", "truth.json", "oxts", "mav0"})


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
    owner = folder_owner(p.parent) if p.parent.is_dir() else None
    if owner is not None:
        raise ConfigError(f"{option} {p}: {p.parent} holds the output of `{owner}` "
                          f"({MANIFEST}); a file written into it would mix two commands' "
                          "outputs; give a file elsewhere")
    _check_parent(p)
    return p


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The manifest.json of a geovo output folder, None when there is none.

    A manifest that is not a JSON object is a one-line DataError: the folder's owner is
    then unknown, and guessing could replace someone's data.
    """
    from geovo.errors import DataError

    p = Path(folder) / MANIFEST
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DataError(f"{p}: not readable JSON ({err}); cannot tell which command owns "
                        f"{p.parent}, so it is left alone") from None
    if not isinstance(data, dict):
        raise DataError(f"{p}: expected a JSON object, found {type(data).__name__}; cannot "
                        f"tell which command owns {p.parent}, so it is left alone")
    return data


def folder_owner(folder: str | os.PathLike) -> str | None:
    """The command that wrote a folder ("geovo run", ...) from its manifest, else None."""
    m = read_manifest(folder)
    if m is None:
        return None
    owner = m.get("command", m.get("what"))
    return owner if isinstance(owner, str) else "an unknown command"


def _inside(child: Path, parent: Path) -> bool:
    try:
        child.relative_to(parent)
    except ValueError:
        return False
    return True


def check_inputs_outside(out: Path, inputs: dict[str, str | os.PathLike | None],
                         option: str = "--out") -> None:
    """Refuse an --out that holds (or is) one of the inputs: replacing it would delete it."""
    from geovo.errors import ConfigError

    o = Path(os.path.abspath(out))
    for name, value in inputs.items():
        if value is None or str(value) == "":
            continue
        p = Path(os.path.abspath(value))
        if _inside(p, o):
            raise ConfigError(
                f"{option} {out}: holds the input {value} ({name}); the output folder is "
                "replaced whole, which would delete it; give another output folder")


def check_out_dir(path: str | os.PathLike, own_files: tuple[str, ...] | None = None,
                  command: str | None = None,
                  inputs: dict[str, str | os.PathLike | None] | None = None) -> Path:
    """Refuse an output folder before any work: a file, an unwritable place, or someone's folder.

    With `own_files` (the folder is replaced whole, see `replace_dir`), an existing
    folder is ours only when it is empty, holds a geovo manifest, or holds nothing
    but names a run writes (e.g. one written before manifests existed). With
    `command`, a manifest must also name that command: a folder another command
    wrote (a simulated drive, an evaluation, a run) is refused with a line naming its
    owner, so one command never replaces another's output. `inputs` (option name ->
    path) must lie outside the folder.
    """
    from geovo.errors import ConfigError

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"--out {p}: exists and is not a folder; give a folder name")
    if inputs:
        check_inputs_outside(p, inputs)
    if p.is_dir() and (own_files is not None or command is not None):
        names = {c.name for c in p.iterdir()}
        owner = folder_owner(p) if MANIFEST in names else None
        if command is not None and owner is not None and owner != command:
            raise ConfigError(
                f"--out {p}: holds the output of `{owner}` ({MANIFEST}); `{command}` only "
                "replaces a folder it wrote itself; give another output folder")
        if owner is not None and owner == command:
            listed = read_manifest(p) or {}
            files = listed.get("files") if isinstance(listed.get("files"), list) else []
            known = {str(f).split("/")[0] for f in files} | {MANIFEST}
            stray = sorted(names - known)
            if stray:
                raise ConfigError(
                    f"--out {p}: {stray[0]} is not among the files `{owner}` wrote there "
                    f"({MANIFEST}); replacing the folder would delete it; move it or give "
                    "another output folder")
        if own_files is not None and names and MANIFEST not in names:
            foreign = sorted(names - set(own_files)) or sorted(names & DATASET_NAMES)
            if foreign:
                raise ConfigError(
                    f"--out {p}: folder holds other files ({foreign[0]}, ...) and no geovo "
                    f"{MANIFEST}; give a new or empty folder so nothing of yours is replaced")
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {p}: cannot write in this folder (permission denied)")
    _check_parent(p)
    return p


@contextlib.contextmanager
def replace_dir(path: str | os.PathLike, what: str = "run",
                inputs: dict[str, str | os.PathLike | None] | None = None) -> Iterator[Path]:
    """Yield an empty temporary sibling folder that replaces `path` whole if the block succeeds.

    On an error or Ctrl-C the temporary folder is removed and `path` is untouched,
    so a failed rerun never leaves new files beside an old summary. The manifest
    names the command (`what`), its inputs as absolute paths and every file written.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~current_umask())
    try:
        yield tmp
        files = sorted(str(f.relative_to(tmp)) for f in tmp.rglob("*") if f.is_file())
        manifest = {"what": what, "command": what,
                    "written_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                    "inputs": {k: os.path.abspath(v) for k, v in (inputs or {}).items()
                               if v is not None and str(v) != ""},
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
