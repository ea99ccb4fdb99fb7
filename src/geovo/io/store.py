"""An output folder addressed by a local path or any fsspec URL (s3://bucket/prefix, ...).

Experiments write run folders, result files and reports through this one small
interface, so the same code serves a local disk, a shared file system and object
storage. Local folders keep the plain os/pathlib code path (fsync + rename);
remote ones go through fsspec with a temporary key then a move. Credentials and
endpoints come from the usual environment (AWS_ACCESS_KEY_ID, AWS_ENDPOINT_URL, ...).
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

from geovo.errors import ConfigError, DataError
from geovo.io.atomic import atomic_write_bytes, atomic_write_fsspec, atomic_write_text


def is_url(location: str | os.PathLike) -> bool:
    """True for fsspec URLs with a remote protocol (file:// and plain paths are local)."""
    text = str(location)
    return "://" in text and not text.startswith("file://")


class Store:
    """A folder: local (`Path`) or remote (fsspec), with relative keys like 'run/result.json'."""

    def __init__(self, location: str | os.PathLike):
        text = str(location)
        if text.startswith("file://"):
            text = text[len("file://"):]
        self.remote = is_url(text)
        if self.remote:
            import fsspec

            try:
                # no listing cache: other processes (the workers) write here too
                self.fs, root = fsspec.core.url_to_fs(text, use_listings_cache=False)
            except (ImportError, ValueError) as err:
                raise ConfigError(f"{text}: cannot open this storage URL ({err})") from None
            self.root = root.rstrip("/")
            self.url = text.rstrip("/")
        else:
            self.fs = None
            self.root = str(Path(text).expanduser().resolve())
            self.url = self.root

    def __str__(self) -> str:
        return self.url

    def __repr__(self) -> str:
        return f"Store({self.url!r})"

    @property
    def name(self) -> str:
        return self.url.rstrip("/").rsplit("/", 1)[-1]

    def child(self, *parts: str) -> Store:
        return Store(self.location(*parts))

    def location(self, *parts: str) -> str:
        """URL (remote) or absolute path (local) of a key."""
        rel = "/".join(p.strip("/") for p in parts if p)
        return f"{self.url}/{rel}" if rel else self.url

    def _key(self, rel: str) -> str:
        return f"{self.root}/{rel}" if rel else self.root

    def local_path(self, rel: str = "") -> Path:
        if self.remote:
            raise ValueError(f"{self.url} is not a local folder")
        return Path(self._key(rel))

    # ------------------------------------------------------------------ queries

    def exists(self, rel: str = "") -> bool:
        if not self.remote:
            return self.local_path(rel).exists()
        return bool(self.fs.exists(self._key(rel)))

    def isdir(self, rel: str = "") -> bool:
        if not self.remote:
            return self.local_path(rel).is_dir()
        return bool(self.fs.isdir(self._key(rel)))

    def listdir(self, rel: str = "") -> list[str]:
        """Names of the entries of a folder (empty when it does not exist)."""
        if not self.remote:
            p = self.local_path(rel)
            return sorted(x.name for x in p.iterdir()) if p.is_dir() else []
        try:
            entries = self.fs.ls(self._key(rel), detail=False, refresh=True)
        except FileNotFoundError:
            return []
        return sorted(e.rstrip("/").rsplit("/", 1)[-1] for e in entries)

    def subdirs(self) -> list[str]:
        if not self.remote:
            return [n for n in self.listdir() if (self.local_path(n)).is_dir()]
        try:
            entries = self.fs.ls(self.root, detail=True, refresh=True)
        except FileNotFoundError:
            return []
        return sorted(e["name"].rstrip("/").rsplit("/", 1)[-1] for e in entries
                      if e.get("type") == "directory")

    def files(self, rel: str = "") -> list[str]:
        """Every file under `rel`, as keys relative to this store, sorted."""
        if not self.remote:
            base = self.local_path(rel)
            if not base.is_dir():
                return []
            top = Path(self.root)
            return sorted(str(p.relative_to(top)) for p in base.rglob("*") if p.is_file())
        try:
            found = self.fs.find(self._key(rel))
        except FileNotFoundError:
            return []
        return sorted(f[len(self.root) + 1:] for f in found)

    # ------------------------------------------------------------------ read / write

    def read_bytes(self, rel: str) -> bytes:
        try:
            if not self.remote:
                return self.local_path(rel).read_bytes()
            return self.fs.cat_file(self._key(rel))
        except FileNotFoundError:
            raise DataError(f"{self.location(rel)}: not found") from None

    def read_text(self, rel: str) -> str:
        data = self.read_bytes(rel)
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as err:
            raise DataError(f"{self.location(rel)}: not UTF-8 text ({err})") from None

    def write_bytes(self, rel: str, data: bytes) -> None:
        """Atomic: the key holds the old content or all of the new, never a part."""
        if not self.remote:
            atomic_write_bytes(self.local_path(rel), data)
        else:
            atomic_write_fsspec(self.fs, self._key(rel), data)

    def write_text(self, rel: str, text: str) -> None:
        if not self.remote:
            atomic_write_text(self.local_path(rel), text)
        else:
            self.write_bytes(rel, text.encode("utf-8"))

    def remove(self, rel: str) -> None:
        """Delete one file if it exists."""
        if not self.remote:
            self.local_path(rel).unlink(missing_ok=True)
            return
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm_file(self._key(rel))

    def makedirs(self, rel: str = "") -> None:
        if not self.remote:
            self.local_path(rel).mkdir(parents=True, exist_ok=True)
        # object stores have no folders: a key's prefix exists once a file is written

    def upload(self, local_dir: Path, rel: str = "", skip: tuple[str, ...] = ()) -> None:
        """Copy every file of `local_dir` to `rel/...`, except names in skip.

        For bulk outputs whose folder is committed by a marker written afterwards (a
        run's result.json, a drive's .geovo-synthetic): on object storage one PUT each,
        which is itself all-or-nothing, instead of the temporary key and move.
        """
        for p in sorted(local_dir.rglob("*")):
            if p.is_file() and p.name not in skip:
                key = "/".join(x for x in (rel, str(p.relative_to(local_dir))) if x)
                if self.remote:
                    self.fs.pipe_file(self._key(key), p.read_bytes())
                else:
                    target = self.local_path(key)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(p, target)

    def download(self, rel: str, local_dir: Path) -> None:
        """Copy every file under `rel` into `local_dir` (keeping the layout)."""
        prefix = f"{rel.strip('/')}/" if rel else ""
        for key in self.files(rel):
            target = local_dir / key[len(prefix):]
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(self.read_bytes(key))
