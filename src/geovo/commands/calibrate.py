"""Stereo-calibrate from left/right board photos, or compare two calibration files."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import cv2
import typer

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.calib.calibrate import (
    CalibrationFlags,
    calibrate_stereo,
    check_alpha,
    parse_board,
    rectified_check_image,
)
from geovo.calib.compare import compare_calibrations, format_diff
from geovo.calib.formats import NoImageSizeError
from geovo.commands.extract import progress_bar
from geovo.errors import CalibrationError, ConfigError
from geovo.io.atomic import atomic_write_bytes, check_out_file
from geovo.io.datasets.base import read_gray


def _warn(msg: str) -> None:
    print(f"geovo: warning: {msg}", file=sys.stderr)


def _parse_fix_k(text: str) -> tuple[int, ...]:
    if not text.strip():
        return ()
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(
            f"--fix-k: expected comma-separated numbers like 4,5, got {text!r}"
        ) from None


def read_pair_for_compare(path_a: Path, path_b: Path):
    """Both calibrations; one that records no image size (OpenCV's stereo_calib) takes the
    other's, as both describe the same rig."""
    got: dict[int, object] = {}
    missing: dict[int, NoImageSizeError] = {}
    for k, p in enumerate((path_a, path_b)):
        try:
            got[k] = read_calibration(p)
        except NoImageSizeError as err:
            missing[k] = err
    if len(missing) == 2:
        raise missing[0]
    for k in missing:
        got[k] = read_calibration((path_a, path_b)[k], got[1 - k].image_size)
    return got[0], got[1]


def main(
    images_dir: Annotated[
        Path | None, typer.Argument(help="Folder of left/right board photo pairs.")
    ] = None,
    board: Annotated[
        str, typer.Option(help="Board size COLSxROWS: inner corners (chessboard) or circles.")
    ] = "9x6",
    square: Annotated[
        float, typer.Option(help="Board square (or circle spacing) size; sets the length unit.")
    ] = 1.0,
    pattern: Annotated[
        str, typer.Option(help="Board type: chessboard, circles or acircles (asymmetric).")
    ] = "chessboard",
    out: Annotated[Path, typer.Option(help="Calibration file to write (.yaml or .json).")] = Path(
        "calib.yaml"
    ),
    figure: Annotated[
        Path | None,
        typer.Option(help="Rectified check image; default: <out>_rectified.png beside --out."),
    ] = None,
    alpha: Annotated[
        float, typer.Option(help="stereoRectify alpha: 0 crops to valid pixels, 1 keeps all.")
    ] = 0.0,
    fix_aspect_ratio: Annotated[
        bool, typer.Option(help="CALIB_FIX_ASPECT_RATIO (fx = fy).")
    ] = False,
    same_focal_length: Annotated[
        bool, typer.Option(help="CALIB_SAME_FOCAL_LENGTH: both cameras share f.")
    ] = False,
    rational_model: Annotated[
        bool, typer.Option(help="CALIB_RATIONAL_MODEL: 8 distortion coefficients.")
    ] = False,
    zero_tangent_dist: Annotated[
        bool, typer.Option(help="CALIB_ZERO_TANGENT_DIST: no tangential distortion.")
    ] = False,
    fix_k: Annotated[
        str, typer.Option(help="Radial coefficients to hold at 0, e.g. '4,5' (CALIB_FIX_Kn).")
    ] = "",
    swap: Annotated[
        bool, typer.Option(help="Use the photos named 'right' as the left camera.")
    ] = False,
    compare: Annotated[
        tuple[Path, Path] | None,
        typer.Option(help="Compare two calibration files A B instead of calibrating (geovo, "
                          "OpenCV FileStorage, ROS camera_calibration or Kalibr camchain)."),
    ] = None,
) -> None:
    if compare is not None:
        a, b = read_pair_for_compare(*compare)
        na, nb = compare[0].name, compare[1].name
        print(format_diff(compare_calibrations(a, b, na, nb), na, nb))
        return
    if images_dir is None:
        raise ConfigError("calibrate: give IMAGES_DIR (board photos) or --compare A B")
    # Every number and output path is checked before the (slow) board search.
    board_size = parse_board(board)
    if not (math.isfinite(square) and square > 0):
        raise ConfigError(f"--square: expected a positive finite board square size, got {square}")
    check_alpha(alpha)
    if out.suffix.lower() not in (".yaml", ".yml", ".json"):
        raise ConfigError(f"--out {out}: expected a .yaml, .yml or .json file name")
    check_out_file(out)
    fig_path = figure if figure is not None else out.with_name(out.stem + "_rectified.png")
    check_out_file(fig_path, "--figure")
    flags = CalibrationFlags(
        fix_aspect_ratio=fix_aspect_ratio,
        same_focal_length=same_focal_length,
        rational_model=rational_model,
        zero_tangent_dist=zero_tangent_dist,
        fix_k=_parse_fix_k(fix_k),
    )
    with progress_bar() as bar:
        task = bar.add_task("finding the board", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        result = calibrate_stereo(
            images_dir, board_size, square, pattern,  # type: ignore[arg-type]
            flags, alpha, swap, progress,
        )
    calib = result.calibration
    if calib.rectified_baseline <= 0:
        raise CalibrationError(
            f"{images_dir}: the photos named 'right' come from the camera left of the 'left' "
            f"one (baseline {calib.rectified_baseline:.4g}); rerun with --swap"
        )
    for pair, why in result.skipped:
        _warn(f"skipped pair {pair.left.name}/{pair.right.name}: {why}")
    for w in result.warnings:
        _warn(w)

    print(f"pairs: {len(result.used)} used of {len(result.used) + len(result.skipped)}")
    print(
        f"RMS reprojection error: stereo {result.rms_px:.4f} px "
        f"(single-camera: left {result.rms_left_px:.4f}, right {result.rms_right_px:.4f})"
    )
    print("per-view RMS [px]   left    right")
    for name, (el, er) in result.per_view_px.items():
        print(f"  {name:<16} {el:7.4f} {er:7.4f}")
    cam = calib.camera
    print(
        f"rectified: f = {cam.f_px:.4f} px, cx = {cam.cx_px:.4f}, cy = {cam.cy_px:.4f}, "
        f"baseline = {cam.baseline_m:.6g} (unit of --square), {cam.width_px}x{cam.height_px}"
    )
    write_calibration(out, calib)
    first = result.used[0]
    check = rectified_check_image(calib, read_gray(first.left), read_gray(first.right))
    ok, png = cv2.imencode(".png", check)
    if not ok:
        raise CalibrationError(f"{fig_path}: could not encode the check image")
    atomic_write_bytes(fig_path, png.tobytes())
    print(f"wrote {out} and {fig_path} (rectified {first.name}: rows must line up)")
