"""Rectify a folder of left/right image pairs with a calibration file from `geovo calibrate`."""

# The output is a plain stereo folder: left/NAME.png, right/NAME.png, the input's
# timestamps file when it has one, and calib.yaml marked images_rectified.

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

import typer

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.calib.calibrate import find_pairs
from geovo.commands.extract import progress_bar, write_png
from geovo.errors import DataError
from geovo.io.atomic import atomic_write_bytes
from geovo.io.datasets.base import read_gray_pair
from geovo.io.datasets.plain import TIME_FILES


def output_name(left: Path, right: Path) -> str:
    """One file name for both sides, so the output is a plain folder (left/X, right/X)."""
    if left.name == right.name:
        return left.stem + ".png"
    key = re.sub("left", "", left.stem, count=1, flags=re.IGNORECASE).strip("_-. ")
    return (key or left.stem) + ".png"


def main(
    images_dir: Annotated[
        Path, typer.Argument(help="left/ + right/ folders, or leftNN/rightNN image pairs.")
    ],
    calib: Annotated[Path, typer.Option(help="Calibration file written by geovo calibrate.")],
    out: Annotated[Path, typer.Option(help="Output folder for rectified left/ and right/.")],
) -> None:
    calibration = read_calibration(calib)
    if out.resolve() == images_dir.resolve():
        raise DataError(f"{out}: output folder must differ from the input folder")
    pairs = find_pairs(images_dir)
    with progress_bar() as bar:
        for pair in bar.track(pairs, description="rectifying"):
            left, right = read_gray_pair(pair.left, pair.right)
            try:
                rl, rr = calibration.rectify_pair(left, right)
            except DataError as err:
                raise DataError(f"{pair.left}: {err}") from None
            name = output_name(pair.left, pair.right)
            write_png(out / "left" / name, rl)
            write_png(out / "right" / name, rr)
    for name in TIME_FILES:
        if (images_dir / name).is_file():
            atomic_write_bytes(out / name, (images_dir / name).read_bytes())
    write_calibration(out / "calib.yaml", calibration, images_rectified=True)
    print(f"wrote {len(pairs)} rectified pairs to {out}")
