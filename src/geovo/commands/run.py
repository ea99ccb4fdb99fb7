"""Run geovo's stereo visual odometry on a dataset folder and write poses, timings, summary."""

from __future__ import annotations

import json
import sys
from datetime import datetime
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from geovo.errors import ConfigError


class FrontendName(StrEnum):
    viso = "viso"
    klt = "klt"


class EstimatorName(StrEnum):
    gn = "gn"
    pnp = "pnp"


class FloorPolicy(StrEnum):
    clamp = "clamp"
    drop = "drop"
    signed = "signed"


class KeyframePolicy(StrEnum):
    step = "step"
    parallax = "parallax"


class SubpixelMethod(StrEnum):
    parabola = "parabola"
    lk = "lk"
    lk_slow = "lk-slow"


class RematchMode(StrEnum):
    wide = "wide"
    rotation = "rotation"
    five_point = "5-point"


def _load_config(path: Path | None) -> dict:
    if path is None:
        return {}
    import yaml

    from geovo.io.text import read_text

    text = read_text(path, "VO configuration")
    try:
        is_yaml = path.suffix.lower() in (".yaml", ".yml")
        data = yaml.safe_load(text) if is_yaml else json.loads(text)
    except (yaml.YAMLError, json.JSONDecodeError) as err:
        why = " ".join(str(getattr(err, "problem", None) or err).split())
        raise ConfigError(f"{path}: not valid {path.suffix.lstrip('.') or 'JSON'}: {why}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of VO settings, found {type(data).__name__}")
    return data


def main(
    dataset_dir: Annotated[Path, typer.Argument(
        help="Stereo dataset folder (KITTI odometry/raw, EuRoC, plain, Bumblebee) or a ROS bag "
        "(.bag, .mcap or .db3 file, ROS 2 bag folder).")],
    frame_step: Annotated[
        int | None, typer.Option(help="Key-frame step K: use frames 0, K, 2K, ...")
    ] = None,
    disparity_floor: Annotated[
        float | None, typer.Option(help="Zero-disparity floor in px (libviso2 original: 1.0).")
    ] = None,
    floor_policy: Annotated[
        FloorPolicy | None,
        typer.Option(help="signed (default): far points keep their inverse depth with its "
                     "sign, so their matching noise averages out; clamp: d = max(d, floor), "
                     "the paper's; drop: discard d < floor."),
    ] = None,
    frontend: Annotated[FrontendName | None, typer.Option(help="Feature front end.")] = None,
    estimator: Annotated[EstimatorName | None, typer.Option(help="Motion estimator.")] = None,
    ba: Annotated[bool | None, typer.Option(
        "--ba/--no-ba", help="Windowed bundle adjustment of the last key-frames (default on; "
        "--no-ba: frame-to-frame only, as before issue 13).")] = None,
    keyframes: Annotated[KeyframePolicy | None, typer.Option(
        help="step: every K-th frame is a key-frame (the paper; default); parallax: every "
        "frame is matched to the last key-frame, which moves on once the image motion or "
        "the translation is large enough (steadier when creeping or stopped).")] = None,
    subpixel: Annotated[SubpixelMethod | None, typer.Option(
        help="Sub-pixel refinement: parabola (libviso2), lk (Lucas-Kanade, no pixel "
        "locking), lk-slow (lk only in slow frames; see VOConfig.matcher).")] = None,
    rematch: Annotated[RematchMode | None, typer.Option(
        help="When the predicted matches give no trustworthy motion (a turn starting "
        "between key-frames): wide search, or rotation-first from the left images "
        "(rotation: homography at infinity; 5-point: essential matrix), then wide.")] = None,
    max_frames: Annotated[
        int | None, typer.Option(help="Process at most N key-frames.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default: results/run-<YYYYmmdd-HHMMSS>).")
    ] = None,
    evaluate: Annotated[
        bool, typer.Option("--evaluate", help="Score against the dataset's ground truth.")
    ] = False,
    config: Annotated[
        Path | None, typer.Option(help="VO configuration file (JSON or YAML); options override.")
    ] = None,
    left_topic: Annotated[str | None, typer.Option(
        help="ROS bag: left image topic (default: found when one stereo pair has camera_info).")
    ] = None,
    right_topic: Annotated[str | None, typer.Option(help="ROS bag: right image topic.")] = None,
    workers: Annotated[int | None, typer.Option(
        min=1, help="Threads: the next frames are loaded and their features detected while "
        "this one is matched and estimated (default: all cores this process may use; 1: one "
        "thread, in turn). The poses do not depend on it.")] = None,
) -> None:
    from geovo.io.atomic import check_out_dir
    from geovo.vo.config import VOConfig
    from geovo.vo.pipeline import RUN_FILES, run_to_dir
    from geovo.vo.readahead import available_cores

    out_dir = out if out is not None else Path("results") / datetime.now().strftime(
        "run-%Y%m%d-%H%M%S"
    )
    # Before any work: `--out FILE`, another command's folder or --out holding the dataset
    # fail now, not after the VO.
    check_out_dir(out_dir, RUN_FILES, "geovo run", {"DATASET": dataset_dir, "--config": config})
    data = _load_config(config)
    if frame_step is not None:
        data["frame_step"] = frame_step
    if max_frames is not None:
        data["max_frames"] = max_frames
    if frontend is not None:
        data["frontend"] = frontend.value
    if ba is not None:
        data["ba"] = {**(data.get("ba") or {}), "enabled": ba}
    if keyframes is not None:
        data["keyframes"] = {**(data.get("keyframes") or {}), "policy": keyframes.value}
    matcher = dict(data.get("matcher") or {})
    if subpixel is not None:
        matcher["subpixel_method"] = subpixel.value
    if rematch is not None:
        matcher["rematch"] = rematch.value
    if matcher:
        data["matcher"] = matcher
    est = dict(data.get("estimator") or {})
    if estimator is not None:
        est["kind"] = estimator.value
    if disparity_floor is not None:
        est["disparity_floor_px"] = disparity_floor
    if floor_policy is not None:
        est["floor_policy"] = floor_policy.value
    data["estimator"] = est
    cfg = VOConfig.model_validate(data)
    console = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]vo"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=console, disable=not console.is_terminal,  # piped stderr: one line per error
    )
    task = None

    def on_start(total: int) -> None:
        nonlocal task
        progress.start()
        task = progress.add_task("vo", total=total)

    def on_progress(done: int, total: int) -> None:
        progress.update(task, completed=done)

    try:
        topics = {k: v for k, v in (("left_topic", left_topic), ("right_topic", right_topic))
                  if v is not None}
        summary = run_to_dir(dataset_dir, out_dir, cfg, on_progress, evaluate, on_start,
                             sequence_options=topics,
                             workers=available_cores() if workers is None else workers)
    finally:
        progress.stop()
    line = (
        f"{summary['frames']} key-frames, {summary['failures']} failed, median "
        f"{summary['median_ms_per_frame']:.1f} ms/frame"
    )
    if summary.get("workers", 1) > 1:  # the stages overlapped: the loop's own pace too
        line += (f" of stages, {summary['wall_ms_per_frame']:.1f} ms/frame wall on "
                 f"{summary['workers']} threads")
    ev = summary.get("evaluation")
    if ev:  # absolute errors say their alignment (summary.json: ape_se3_*, ape_origin_*)
        ape = (f"APE (se3) {ev['ape_se3_rmse_m']:.3f} m, "
               f"APE (origin) {ev['ape_origin_rmse_m']:.3f} m")
    if ev and ev.get("rpe_translation_percent") is None:  # too short a path (warned)
        line += f"; RPE %, drift % and deg/m null (path {ev['distance_m']:.3g} m), {ape}"
    elif ev:
        line += (
            f"; RPE {ev['rpe_translation_percent']['mean']:.2f} % "
            f"{ev['rpe_rotation_deg_per_m']['mean']:.4f} deg/m, {ape}"
        )
    print(f"{line} -> {out_dir}", file=sys.stderr)
