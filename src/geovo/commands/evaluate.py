"""Synchronise, align and score a VO trajectory against a 1 Hz GPS log (METHOD §3-5)."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from geovo.config import AlignConfig, EvaluateConfig, MetricsConfig, SyncConfig


class PosesFormat(StrEnum):
    kitti = "kitti"
    tum = "tum"


class Geo(StrEnum):
    enu = "enu"
    spherical = "spherical"


class AlignMethod(StrEnum):
    first_n = "first-n"
    se3 = "se3"
    sim3 = "sim3"
    yaw = "yaw"


def default_out_dir(prefix: str = "") -> Path:
    return Path("results") / (prefix + datetime.now().strftime("%Y%m%d-%H%M%S"))


def build_config(
    poses_format: PosesFormat | None,
    frame_step: int,
    offset: float | None,
    offset_range: tuple[float, float] | None,
    geo: Geo,
    align_n: int,
    align_start: int,
    align: AlignMethod,
    low_speed: float,
    poses: Path | None = None,
) -> EvaluateConfig:
    fmt = poses_format.value if poses_format else None
    return EvaluateConfig(
        geo=geo.value,
        frame_step=frame_step,
        poses_format=fmt,
        sync=SyncConfig(offset_s=offset, offset_range_s=offset_range),
        align=AlignConfig(method=align.value, n_intervals=align_n, start_interval=align_start),
        metrics=MetricsConfig(low_speed_threshold_m=low_speed),
    )


FramesOpt = Annotated[
    Path | None,
    typer.Option("--frame-times", help="One camera timestamp [s] per frame (not needed for TUM)."),
]
GpsOpt = Annotated[
    Path, typer.Option("--gps", help="GPS log: .gpx, NMEA (.nmea/.log), CSV t,lat,lon,h, a KITTI "
                       "OXTS folder (or its drive) or a ROS bag.")
]
FormatOpt = Annotated[
    PosesFormat | None,
    typer.Option(
        "--poses-format", help="Pose file format (default: detect, 12 columns KITTI, 8 TUM)."
    ),
]
StepOpt = Annotated[int, typer.Option("--frame-step", min=1, help="Pose i belongs to frame i*K.")]
OffsetOpt = Annotated[
    float | None,
    typer.Option("--offset", help="Known GPS time [s] of camera frame 0; skips the search."),
]
RangeOpt = Annotated[
    tuple[float, float] | None,
    typer.Option(
        "--offset-range", help="Search range A B [s] (default: keep half the VO inside GPS)."
    ),
]
GeoOpt = Annotated[
    Geo, typer.Option("--geo", help="WGS84 -> metres: ENU tangent plane or reference sphere.")
]
AlignNOpt = Annotated[
    int, typer.Option("--align-n", min=1, help="GPS intervals for first-n rotation.")
]
AlignStartOpt = Annotated[
    int, typer.Option("--align-start", min=0, help="First interval of the first-n window.")
]
AlignOpt = Annotated[AlignMethod, typer.Option("--align", help="Spatial alignment method.")]
LowSpeedOpt = Annotated[
    float,
    typer.Option("--low-speed", min=0.0, help="Δs_gps below this [m] flags a low-speed interval."),
]
OutOpt = Annotated[
    Path | None, typer.Option("--out", help="Output folder (default results/<timestamp>/).")
]


def print_summary(metrics: dict, console: Console, title: str) -> None:
    t = Table(title=title, show_header=True, header_style="bold")
    t.add_column("metric")
    t.add_column("value", justify="right")
    from geovo.report.evaluation_output import SUMMARY_KEYS

    for k in SUMMARY_KEYS:
        v = metrics.get(k)
        t.add_row(k, f"{v:.6g}" if isinstance(v, float) else str(v))
    console.print(t)
    for w in metrics.get("warnings", []):
        console.print(f"[yellow]warning:[/yellow] {w}")


def main(
    poses: Annotated[Path, typer.Option("--poses", help="VO poses (KITTI 3x4 rows or TUM).")],
    gps: GpsOpt,
    frame_times: FramesOpt = None,
    poses_format: FormatOpt = None,
    frame_step: StepOpt = 1,
    offset: OffsetOpt = None,
    offset_range: RangeOpt = None,
    geo: GeoOpt = Geo.enu,
    align_n: AlignNOpt = 4,
    align_start: AlignStartOpt = 0,
    align: AlignOpt = AlignMethod.first_n,
    low_speed: LowSpeedOpt = 1.0,
    out: OutOpt = None,
    gps_topic: Annotated[str | None, typer.Option(
        "--gps-topic", help="Bag topic with NavSatFix or nmea_msgs/Sentence (default: the only "
        "one).")] = None,
) -> None:
    """Synchronise, align and score a VO trajectory against a 1 Hz GPS log (METHOD §3-5)."""
    from geovo.report.evaluation_output import evaluate_files

    cfg = build_config(poses_format, frame_step, offset, offset_range, geo, align_n,
                       align_start, align, low_speed, poses)
    out_dir = out or default_out_dir()
    with Console(stderr=True).status("reading, synchronising, aligning, scoring, writing"):
        metrics = evaluate_files(poses, gps, frame_times, cfg, out_dir, gps_topic=gps_topic)
    console = Console()
    print_summary(metrics, console, f"geovo evaluate: {poses.name}")
    console.print(f"results in {out_dir}/ (report.html, metrics.json, intervals.csv, figures/)")
