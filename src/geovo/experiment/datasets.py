"""Datasets of an experiment: synthetic drives rendered as chunks of frames on the workers,
cached in the output folder, and remote (fsspec) datasets copied to a local cache for a run.

A synthetic drive lives in `<out>/_datasets/<name>/`. While it is made the folder holds
`.geovo-synthetic-partial` (the configuration's hash); every frame is an independent task
(`render_chunk`, its own random stream per frame) and the rest of the recording is one
more (`write_meta`); `.geovo-synthetic` with the same hash is written last, so its
presence means the drive is complete. An interrupted preparation continues where it
stopped: only chunks with missing frames are rendered again.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

from geovo.errors import ConfigError
from geovo.experiment.spec import DatasetSpec
from geovo.io.store import Store, is_url

MARKER = ".geovo-synthetic"
PARTIAL = ".geovo-synthetic-partial"
CHUNK_FRAMES = 25
FILE_FIELDS = ("gps", "frame_times", "ground_truth")


class TaskMap(Protocol):
    """Runs fn(*args) for every args tuple, yields the results as they complete."""

    distributed: bool

    def __call__(self, fn: Callable[..., Any], arg_list: list[tuple]) -> Iterator[Any]: ...


class SerialMap:
    """In this process, one call after the other (workers=0, tests)."""

    distributed = False

    def __call__(self, fn: Callable[..., Any], arg_list: list[tuple]) -> Iterator[Any]:
        for args in arg_list:
            yield fn(*args)


def stamp_of(synthetic: dict[str, Any]) -> str:
    return hashlib.sha1(json.dumps(synthetic, sort_keys=True).encode()).hexdigest()


def drive_config(ds: DatasetSpec):
    """The DriveConfig of a synthetic dataset; ConfigError names the dataset and field."""
    from pydantic import ValidationError

    from geovo.sim.config import DriveConfig

    raw = dict(ds.synthetic or {})
    # Ground truth must cover every frame so any frame step can be scored against it.
    if raw.setdefault("keyframe_step", 1) != 1:
        raise ConfigError(
            f"dataset {ds.name}: synthetic.keyframe_step must be 1 (or left out) in an "
            f"experiment, found {raw['keyframe_step']}; sweep frame_step instead"
        )
    try:
        return DriveConfig.model_validate(raw)
    except ValidationError as err:
        e = err.errors()[0]
        loc = ".".join(str(x) for x in e["loc"])
        raise ConfigError(f"dataset {ds.name}: synthetic.{loc}: {e['msg']}") from None


@functools.lru_cache(maxsize=1)  # a scene is ~50 MB of textures
def _drive(config_json: str):
    """(DriveData, scene) of a config, once per process: chunks on one worker share it."""
    from geovo.sim.config import DriveConfig
    from geovo.sim.drive import scene_of, simulate_drive

    data = simulate_drive(DriveConfig.model_validate_json(config_json))
    return data, (scene_of(data) if data.config.render.enabled else None)


def render_chunk(target: str, config_json: str, start: int, stop: int,
                 threads: int | None) -> int:
    """Render frames [start, stop) into target/left, target/right; returns the frame count."""
    from geovo.sim.drive import render_frames
    from geovo.sim.render import render_threads

    data, scene = _drive(config_json)
    store = Store(target)
    with render_threads(threads):
        if not store.remote:
            render_frames(store.local_path(), data, scene, range(start, stop))
        else:
            with tempfile.TemporaryDirectory(prefix="geovo-chunk-") as tmp:
                render_frames(tmp, data, scene, range(start, stop))
                store.upload(Path(tmp))
    return stop - start


def write_meta(target: str, config_json: str) -> int:
    """Everything of the drive but the images (frame times, calib, GPS, truth); returns 0."""
    from geovo.sim.drive import write_drive_files

    data, _ = _drive(config_json)
    store = Store(target)
    if not store.remote:
        write_drive_files(store.local_path(), data)
    else:
        with tempfile.TemporaryDirectory(prefix="geovo-meta-") as tmp:
            write_drive_files(tmp, data)
            store.upload(Path(tmp))
    return 0


def _missing_chunks(store: Store, n_frames: int, chunk: int) -> list[tuple[int, int]]:
    have = {side: set(store.listdir(side)) for side in ("left", "right")}
    out = []
    for a in range(0, n_frames, chunk):
        b = min(a + chunk, n_frames)
        names = {f"{i:06d}.png" for i in range(a, b)}
        if not (names <= have["left"] and names <= have["right"]):
            out.append((a, b))
    return out


def prepare_synthetic(
    ds: DatasetSpec,
    target: str,
    run_tasks: TaskMap,
    progress: Callable[[int, int], None] | None = None,
    chunk_frames: int = CHUNK_FRAMES,
) -> DatasetSpec:
    """Make the synthetic drive of `ds` in `target` once; the dataset with its files set."""
    if ds.synthetic is None:
        return ds
    store = Store(target)
    stamp = stamp_of(ds.synthetic)
    cfg = drive_config(ds)
    if not (store.exists(MARKER) and store.read_text(MARKER) == stamp):
        partial = store.exists(PARTIAL) and store.read_text(PARTIAL) == stamp
        if store.exists() and store.listdir() and not partial:
            raise ConfigError(
                f"{target}: holds a synthetic drive made with another configuration; "
                "use another --out"
            )
        store.makedirs()
        store.write_text(PARTIAL, stamp)
        from geovo.sim.drive import simulate_drive

        n = int(simulate_drive(cfg).frame_times_s.shape[0])
        cfg_json = cfg.model_dump_json()
        jobs: list[tuple[Callable[..., Any], tuple]] = [(write_meta, (target, cfg_json))]
        total = done = 0
        if cfg.render.enabled:
            # one render thread per worker process on a cluster (the workers fill the cores)
            threads = 1 if run_tasks.distributed else None
            todo = _missing_chunks(store, n, chunk_frames)
            jobs += [(render_chunk, (target, cfg_json, a, b, threads)) for a, b in todo]
            total = n
            done = n - sum(b - a for a, b in todo)
        if progress is not None and total:
            progress(done, total)
        for frames in run_tasks(_call, jobs):
            done += frames
            if progress is not None and total:
                progress(done, total)
        store.write_text(MARKER, stamp)  # last: the drive is complete
        store.remove(PARTIAL)
    return ds.model_copy(update=_drive_files(ds, store))


def _call(fn: Callable[..., Any], args: tuple) -> Any:
    return fn(*args)


def _drive_files(ds: DatasetSpec, store: Store) -> dict[str, str | None]:
    """Locations of what the drive holds; explicit dataset entries win."""
    names = set(store.listdir())

    def first(*candidates: str) -> str | None:
        return next((store.location(n) for n in candidates if n in names), None)

    return {
        "path": store.location(),
        "gps": ds.gps or first("gps.gpx"),
        "frame_times": ds.frame_times or first("frame_times.txt"),
        "ground_truth": ds.ground_truth or first("poses_true.txt", "poses.txt"),
    }


# ----------------------------------------------------------------------------- local copies


def cache_root() -> Path:
    """Where remote datasets are copied for a run: $GEOVO_CACHE, else the temp folder."""
    return Path(os.environ.get("GEOVO_CACHE") or Path(tempfile.gettempdir()) / "geovo-cache")


def _fetch_dir(url: str) -> Path:
    """A complete local copy of a remote folder (once per version of its marker)."""
    store = Store(url)
    version = store.read_text(MARKER) if store.exists(MARKER) else ""
    key = hashlib.sha1(f"{store.url}\n{version}".encode()).hexdigest()[:20]
    local = cache_root() / key
    if (local / ".geovo-complete").exists():
        return local
    local.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=local.parent))
    try:
        store.download("", tmp)
        (tmp / ".geovo-complete").write_text(store.url, encoding="utf-8")
        try:
            tmp.rename(local)
        except OSError:  # another process on this host finished the same copy first
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return local


def _fetch_file(url: str) -> str:
    parent, _, name = url.rstrip("/").rpartition("/")
    data = Store(parent).read_bytes(name)
    key = hashlib.sha1(url.encode() + hashlib.sha1(data).digest()).hexdigest()[:20]
    local = cache_root() / "files" / key / name
    if not local.exists():
        from geovo.io.atomic import atomic_write_bytes

        atomic_write_bytes(local, data)
    return str(local)


def localise_dataset(ds: DatasetSpec) -> DatasetSpec:
    """The dataset with every fsspec URL replaced by a local copy (runs read local files)."""
    fields = ("path", *FILE_FIELDS)
    if not any(getattr(ds, f) and is_url(getattr(ds, f)) for f in fields):
        return ds
    upd: dict[str, str] = {}
    root = ds.path.rstrip("/") if ds.path and is_url(ds.path) else None
    local_root = _fetch_dir(root) if root else None
    if local_root is not None:
        upd["path"] = str(local_root)
    for f in FILE_FIELDS:
        v = getattr(ds, f)
        if not v or not is_url(v):
            continue
        if root and local_root is not None and v.startswith(root + "/"):
            upd[f] = str(local_root / v[len(root) + 1:])
        else:
            upd[f] = _fetch_file(v)
    return ds.model_copy(update=upd)

