"""Bumblebee2 raw frames -> left/*.png, right/*.png and frame_times.txt (optionally rectified)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import typer
from rich.console import Console
from rich.progress import Progress

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.errors import DataError
from geovo.io.atomic import atomic_write_bytes, atomic_write_text, check_out_dir, replace_dir
from geovo.io.datasets.bumblebee import read_bumblebee_raw, scan_raw_folder

EXTRACT_FILES = ("left", "right", "frame_times.txt", "frame_sources.txt", "calib.yaml")


def progress_bar() -> Progress:
    """A progress bar on stderr, shown only on a terminal (so logs and pipes stay clean)."""
    console = Console(stderr=True)
    return Progress(console=console, transient=True, disable=not console.is_terminal)


def write_png(path: Path, img: np.ndarray) -> None:
    """Encode and write a PNG atomically."""
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise DataError(f"{path}: could not encode image")
    atomic_write_bytes(path, buf.tobytes())


def main(
    raw_dir: Annotated[Path, typer.Argument(help="Folder of Bumblebee2 raw *.pgm frames.")],
    out: Annotated[Path, typer.Option(help="Output folder (left/, right/, frame_times.txt).")],
    calib: Annotated[
        Path | None, typer.Option(help="Calibration file: write rectified images.")
    ] = None,
) -> None:
    if out.resolve() == raw_dir.resolve():
        raise DataError(f"{out}: output folder must differ from the raw folder")
    check_out_dir(out, EXTRACT_FILES, "geovo extract", {"RAW_DIR": raw_dir, "--calib": calib})
    calibration = read_calibration(calib) if calib is not None else None
    frames, times_s, late = scan_raw_folder(raw_dir)
    for p in late:
        print(
            f"geovo: warning: {p}: stamp earlier than the frame before it in file order; "
            "frame written in camera-time order",
            file=sys.stderr,
        )
    # Written into a fresh sibling folder that replaces --out at the end (no half folder).
    with progress_bar() as bar, replace_dir(out, "geovo extract", {"raw": raw_dir}) as tmp:
        for k in bar.track(range(len(frames)), description="extracting"):
            left, right, _ = read_bumblebee_raw(frames[k])
            if calibration is not None:
                try:
                    left, right = calibration.rectify_pair(left, right)
                except DataError as err:
                    raise DataError(f"{frames[k]}: {err}") from None
            write_png(tmp / "left" / f"{k:06d}.png", left)
            write_png(tmp / "right" / f"{k:06d}.png", right)
        atomic_write_text(tmp / "frame_times.txt", "".join(f"{t:.9f}\n" for t in times_s))
        atomic_write_text(tmp / "frame_sources.txt", "".join(f"{p.name}\n" for p in frames))
        if calibration is not None:
            write_calibration(tmp / "calib.yaml", calibration, images_rectified=True)
    span = float(times_s[-1]) if len(times_s) else 0.0
    print(f"wrote {len(frames)} frames ({span:.3f} s) to {out}"
          + (" (rectified)" if calibration is not None else ""))
