"""Rectify a folder of left/right image pairs with a stereo calibration file.

The file is geovo's (`geovo calibrate`) or another tool's (OpenCV FileStorage, ROS
camera_calibration, Kalibr camchain); one without an image size takes the images'.
A calibration made with `calibrate --swap` takes the photos named 'right' as its
camera 1, so they are written to the output's left/.
"""

# The output is a plain stereo folder: left/NAME.png, right/NAME.png, the input's
# timestamps file when it has one, and calib.yaml marked images_rectified (and no
# longer swapped: its left/ now holds camera 1).

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Annotated

import typer

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.calib.calibrate import find_pairs
from geovo.commands.extract import progress_bar, write_png
from geovo.errors import DataError
from geovo.io.atomic import atomic_write_bytes, check_out_dir, replace_dir
from geovo.io.datasets.base import read_gray, read_gray_pair
from geovo.io.datasets.plain import TIME_FILES


def output_name(left: Path, right: Path) -> str:
    """One file name for both sides, so the output is a plain folder (left/X, right/X)."""
    if left.name == right.name:
        return left.stem + ".png"
    key = re.sub("left", "", left.stem, count=1, flags=re.IGNORECASE).strip("_-. ")
    return (key or left.stem) + ".png"


def unique_output_names(pairs: list) -> list[str]:
    """Output names of all pairs; two inputs that would write the same file are refused.

    `a.png` and `a.jpg`, or `left_01`/`01`, both map to one PNG name: writing both would
    silently keep only the last, so the user is asked to rename one.
    """
    seen: dict[str, Path] = {}
    names = []
    for pair in pairs:
        name = output_name(pair.left, pair.right)
        key = name.lower()  # case-insensitive file systems would merge them too
        if key in seen:
            raise DataError(
                f"{pair.left}: would be written as {name}, like {seen[key]}; rename one of them"
            )
        seen[key] = pair.left
        names.append(name)
    return names


def main(
    images_dir: Annotated[
        Path, typer.Argument(help="left/ + right/ folders, or leftNN/rightNN image pairs.")
    ],
    calib: Annotated[Path, typer.Option(
        help="Calibration file: geovo calibrate's, OpenCV FileStorage (intrinsics.yml + "
             "extrinsics.yml), ROS camera_calibration (left.yaml + right.yaml) or Kalibr "
             "camchain.yaml.")],
    out: Annotated[Path, typer.Option(help="Output folder for rectified left/ and right/.")],
) -> None:
    if out.resolve() == images_dir.resolve():
        raise DataError(f"{out}: output folder must differ from the input folder")
    check_out_dir(out, ("left", "right", "calib.yaml", *TIME_FILES), "geovo rectify",
                  {"IMAGES_DIR": images_dir, "--calib": calib})
    pairs = find_pairs(images_dir)
    first = read_gray(pairs[0].left) if pairs else None
    size = None if first is None else (first.shape[1], first.shape[0])
    calibration = read_calibration(calib, image_size=size)
    calibration.camera  # noqa: B018 - refuses a vertical or negative-baseline rig up front
    names = unique_output_names(pairs)
    # Written into a fresh sibling folder that replaces --out at the end (no half folder).
    with progress_bar() as bar, replace_dir(out, "geovo rectify",
                                                 {"images": images_dir, "calib": calib}) as tmp:
        for pair, name in bar.track(list(zip(pairs, names, strict=True)),
                                    description="rectifying"):
            left, right = read_gray_pair(pair.left, pair.right)
            try:
                rl, rr = calibration.rectify_files_pair(left, right)
            except DataError as err:
                raise DataError(f"{pair.left}: {err}") from None
            write_png(tmp / "left" / name, rl)
            write_png(tmp / "right" / name, rr)
        for tname in TIME_FILES:
            if (images_dir / tname).is_file():
                atomic_write_bytes(tmp / tname, (images_dir / tname).read_bytes())
        written = calibration
        if calibration.swapped:
            meta = {**calibration.meta, "swapped": False,
                    "rectified_from": "photos named 'right' written to left/ (swapped)"}
            written = dataclasses.replace(calibration, meta=meta)
        write_calibration(tmp / "calib.yaml", written, images_rectified=True)
    note = " (swapped calibration: the photos named 'right' are in left/)" \
        if calibration.swapped else ""
    print(f"wrote {len(pairs)} rectified pairs to {out}{note}")
