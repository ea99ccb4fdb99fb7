"""Synchronise, align and score a VO trajectory against a 1 Hz GPS log (METHOD §3-5, §8)."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from geovo.config import AlignConfig, EvaluateConfig, MetricsConfig, SyncConfig
from geovo.errors import DataError


class PosesFormat(StrEnum):
    kitti = "kitti"
    tum = "tum"


class Clock(StrEnum):
    offset = "offset"
    affine = "affine"


class Geo(StrEnum):
    enu = "enu"
    spherical = "spherical"


class AlignMethod(StrEnum):
    auto = "auto"
    first_n = "first-n"
    se3 = "se3"
    sim3 = "sim3"
    yaw = "yaw"


def default_out_dir(prefix: str = "") -> Path:
    return Path("results") / (prefix + datetime.now().strftime("%Y%m%d-%H%M%S"))


# What `geovo evaluate` writes (report.evaluation_output, report.georef_output).
EVALUATE_FILES = ("metrics.json", "intervals.csv", "aligned_vo.csv", "sync_curve.csv",
                  "config.json", "figures", "report.html", "frames_georef.csv",
                  "tracks.geojson", "tracks.kml", "vo.gpx", "fused_poses.txt",
                  "fused_kitti.txt")


def check_out_dir(out_dir: Path, command: str = "geovo evaluate",
                  own_files: tuple[str, ...] = EVALUATE_FILES,
                  inputs: dict[str, Path | None] | None = None) -> None:
    """Refuse an --out before any work: not a folder, unwritable, another command's output
    or a folder holding the inputs (it is replaced whole, see io.atomic.replace_dir)."""
    from geovo.io.atomic import check_out_dir as check

    check(out_dir, own_files, command, inputs)


def check_inputs_exist(**paths: Path | None) -> None:
    """Every named input exists (checked before any work, named by its option).

    A folder is accepted too: --gps may be a KITTI OXTS folder (or its drive); the readers
    say what they expected inside it."""
    for opt, p in paths.items():
        if p is not None and not Path(p).exists():
            raise DataError(f"--{opt.replace('_', '-')} {p}: file not found")


def evaluate_to_folder(poses: Path, gps: Path, frame_times: Path | None, cfg: EvaluateConfig,
                       out_dir: Path, status: str, crs: str | None = None,
                       gps_topic: str | None = None, fuse_cfg=None) -> dict:
    """Read, evaluate and write one output folder behind a status line: the block that
    `evaluate` and `compare` share. Returns metrics.json's dict."""
    from geovo.report.evaluation_output import evaluate_files

    with Console(stderr=True).status(status):
        return evaluate_files(poses, gps, frame_times, cfg, out_dir, crs=crs,
                              gps_topic=gps_topic, fuse_cfg=fuse_cfg)


def build_config(
    poses_format: PosesFormat | None,
    frame_step: int | None,
    offset: float | None,
    offset_range: tuple[float, float] | None,
    geo: Geo,
    align_n: int,
    align_start: int,
    align: AlignMethod,
    low_speed: float,
    lever_arm: tuple[float, float, float] | None = None,
    clock: Clock = Clock.offset,
    align_distance: float | None = 300.0,
    max_drift_ppm: float = 300.0,
    clock_window: float = 120.0,
) -> EvaluateConfig:
    fmt = poses_format.value if poses_format else None
    # a frame step only when given: load_inputs refuses poses covering ~1/K of the frames
    # unless the user set one (EvaluateConfig.model_fields_set)
    step = {} if frame_step is None else {"frame_step": frame_step}
    return EvaluateConfig(
        geo=geo.value,
        **step,
        poses_format=fmt,
        lever_arm_m=lever_arm or (0.0, 0.0, 0.0),
        sync=SyncConfig(offset_s=offset, offset_range_s=offset_range, clock=clock.value,
                        max_drift_ppm=max_drift_ppm, clock_window_s=clock_window),
        align=AlignConfig(method=align.value, n_intervals=align_n, start_interval=align_start,
                          refine_distance_m=align_distance or None),
        metrics=MetricsConfig(low_speed_threshold_m=low_speed),
    )


FramesOpt = Annotated[
    Path | None,
    typer.Option("--frame-times", help="One camera timestamp per frame, in seconds (KITTI "
                 "poses; TUM poses carry their own stamps and refuse a second clock)."),
]
GpsOpt = Annotated[
    Path, typer.Option("--gps", help="GPS log: GPX, NMEA, u-blox UBX, CSV t,lat,lon,h (found "
                       "from the content, any file name), a KITTI OXTS folder (or its drive) "
                       "or a ROS bag. Without heights it is evaluated in the horizontal "
                       "plane (2-D).")
]
FormatOpt = Annotated[
    PosesFormat | None,
    typer.Option(
        "--poses-format", help="Pose file format (default: detect, 12 columns KITTI, 8 TUM)."
    ),
]
StepOpt = Annotated[int | None, typer.Option(
    "--frame-step", min=1, help="Pose i belongs to frame i*K (default 1; poses covering ~1/K "
    "of the frame times without --frame-step are refused).")]
OffsetOpt = Annotated[
    float | None,
    typer.Option("--offset", help="Known GPS time of camera frame 0, in seconds; skips the "
                 "search."),
]
RangeOpt = Annotated[
    tuple[float, float] | None,
    typer.Option(
        "--offset-range", help="Search range A B in seconds (default: keep half the VO inside "
        "GPS); only offsets where GPS and VO can overlap are scanned."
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
AlignOpt = Annotated[
    AlignMethod,
    typer.Option(
        "--align",
        help="Spatial alignment. auto (default): the first window that turns by 20 deg over "
        ">= 30 m above the low-speed threshold, then a robust fit (Huber, HDOP weights, heights "
        "weighted 1/1.5) of the positions over --align-distance; writes align_window, "
        "align_rotation_ci_deg (95 %, bootstrap), align_heading_deg, align_tilt_deg. first-n: "
        "the paper's first --align-n increments. se3/sim3: Umeyama over all. yaw: heading only.",
    ),
]
AlignDistanceOpt = Annotated[
    float,
    typer.Option(
        "--align-distance", min=0.0,
        help="auto: metres of GPS track (from the window start) in the robust fit; longer "
        "averages GPS noise, shorter lets in less VO drift; 0 = the whole overlap.",
    ),
]
LeverArmOpt = Annotated[
    tuple[float, float, float] | None,
    typer.Option(
        "--lever-arm", metavar="X Y Z",
        help="GPS antenna position in the camera frame, metres (x right, y down, z forward); the "
        "VO is compared as p_vo + R_vo l. E.g. 0 -0.5 -1.2 = 0.5 m above, 1.2 m behind.",
    ),
]
ClockOpt = Annotated[
    Clock,
    typer.Option(
        "--clock",
        help="offset (default): t_gps = tau + t_cam, warns when the residuals trend in time. "
        "affine: t_gps = tau + (1 + rho) t_cam, writes clock_drift_ppm and its 95 % interval: a "
        "Δs profile first, then refined on positions (one rigid VO-to-GPS fit per "
        "--clock-window, all sharing tau and rho; clock_stage says which was used, the Δs one "
        "with a warning when the position stage is ill-conditioned). offset_s is tau either "
        "way (offset mode keeps the Δs offset of METHOD §3); offset_ci_s is always its 95 % "
        "interval.",
    ),
]
MaxDriftOpt = Annotated[
    float,
    typer.Option("--max-drift-ppm", min=1.0, help="affine: rate search range +- this many ppm."),
]
ClockWindowOpt = Annotated[
    float,
    typer.Option("--clock-window", min=1.0, max=86_400.0,
                 help="affine: seconds of GPS time per rigid fit of the position refinement; "
                 "at least 4 windows of 10 fixes are needed. Longer sees more speed variation, "
                 "shorter lets in less VO drift."),
]
LowSpeedOpt = Annotated[
    float,
    typer.Option("--low-speed", min=0.0, help="Δs_gps below this many metres flags a low-speed "
                 "interval."),
]
CrsOpt = Annotated[
    str | None,
    typer.Option("--crs", help="Projected CRS (e.g. EPSG:3765 HTRS96/TM, EPSG:32633 UTM 33N): "
                 "adds easting/northing in metres to frames_georef.csv."),
]
OutOpt = Annotated[
    Path | None, typer.Option("--out", help="Output folder (default results/<timestamp>/).")
]


def print_summary(metrics: dict, console: Console, title: str) -> None:
    t = Table(title=title, show_header=True, header_style="bold")
    t.add_column("metric")
    t.add_column("value", justify="right")
    from geovo.report.evaluation_output import SUMMARY_KEYS, expand_keys
    from geovo.report.html import fmt_number

    for k in expand_keys(SUMMARY_KEYS, metrics):
        v = metrics.get(k)
        t.add_row(k, fmt_number(v) if isinstance(v, float) else str(v))
    console.print(t)
    if metrics.get("gps_dims") == 2:
        console.print("note: the GPS log has no (complete) heights; evaluated in the horizontal "
                      "plane (2-D)")
    for w in metrics.get("warnings", []):
        console.print(f"[yellow]warning:[/yellow] {w}")


def main(
    poses: Annotated[Path, typer.Option("--poses", help="VO poses (KITTI 3x4 rows or TUM).")],
    gps: GpsOpt,
    frame_times: FramesOpt = None,
    poses_format: FormatOpt = None,
    frame_step: StepOpt = None,
    offset: OffsetOpt = None,
    offset_range: RangeOpt = None,
    geo: GeoOpt = Geo.enu,
    align_n: AlignNOpt = 4,
    align_start: AlignStartOpt = 0,
    align: AlignOpt = AlignMethod.auto,
    align_distance: AlignDistanceOpt = 300.0,
    lever_arm: LeverArmOpt = None,
    clock: ClockOpt = Clock.offset,
    max_drift_ppm: MaxDriftOpt = 300.0,
    clock_window: ClockWindowOpt = 120.0,
    low_speed: LowSpeedOpt = 1.0,
    crs: CrsOpt = None,
    out: OutOpt = None,
    gps_topic: Annotated[str | None, typer.Option(
        "--gps-topic", help="Bag topic with NavSatFix or nmea_msgs/Sentence (default: the only "
        "one).")] = None,
    fuse: Annotated[bool, typer.Option(
        "--fuse", help="Also fuse VO and GPS (factor graph, METHOD §9; the outputs of geovo "
        "fuse in this folder, default fusion settings).")] = False,
    fuse_scale: Annotated[bool | None, typer.Option(
        "--fuse-scale/--no-fuse-scale", help="With --fuse: a VO scale state in the fusion "
        "(geovo fuse --estimate-scale; default on).", show_default=False)] = None,
) -> None:
    """Synchronise, align and score a VO trajectory against a 1 Hz GPS log (METHOD §3-5, §8).

    Beyond the paper: a conditioned alignment (--align auto), the antenna lever arm, a
    drifting camera clock (--clock affine) and a 95 % interval for the offset.

    GPS without heights (GPX without <ele>, RMC-only NMEA, CSV without h) is evaluated in
    the horizontal plane ("gps_dims": 2 in metrics.json). TUM poses carry their own
    timestamps: give --frame-times only with KITTI poses.
    """
    cfg = build_config(poses_format, frame_step, offset, offset_range, geo, align_n,
                       align_start, align, low_speed, lever_arm=lever_arm, clock=clock,
                       align_distance=align_distance, max_drift_ppm=max_drift_ppm,
                       clock_window=clock_window)
    from geovo.io.atomic import replace_dir

    out_dir = out or default_out_dir()
    inputs = {"--poses": poses, "--gps": gps, "--frame-times": frame_times}
    check_out_dir(out_dir, inputs=inputs)
    check_inputs_exist(poses=poses, gps=gps, frame_times=frame_times)
    fuse_cfg = None
    if fuse_scale is not None and not fuse:
        from geovo.errors import ConfigError

        raise ConfigError("evaluate: --fuse-scale/--no-fuse-scale set the fusion's VO scale "
                          "state: give it with --fuse")
    if fuse:
        from geovo.config import FuseConfig

        fuse_cfg = FuseConfig() if fuse_scale is None else FuseConfig(estimate_scale=fuse_scale)
    # Written into a fresh sibling folder that replaces --out whole at the end: a rerun or
    # Ctrl-C never leaves files of two evaluations mixed, or a half-written folder.
    with replace_dir(out_dir, "geovo evaluate", inputs) as tmp:
        metrics = evaluate_to_folder(poses, gps, frame_times, cfg, tmp,
                                     "reading, synchronising, aligning, scoring, writing",
                                     crs=crs, gps_topic=gps_topic, fuse_cfg=fuse_cfg)
    console = Console()
    print_summary(metrics, console, f"geovo evaluate: {poses.name}")
    if fuse:
        console.print(f"fused: GPS residual RMS {metrics['fused_gps_residual_rms_m']:.3f} m, "
                      f"chi2/dof {metrics['fused_nees']:.2f} (fused_poses.txt, fused_kitti.txt)")
        if "fused_vo_scale" in metrics:
            console.print(f"fused VO scale (true step / VO step): "
                          f"{metrics['fused_vo_scale']:.4f} +- "
                          f"{metrics['fused_vo_scale_sigma']:.4f}")
    console.print(f"results in {out_dir}/ (report.html with map, metrics.json, intervals.csv, "
                  "frames_georef.csv, tracks.geojson/.kml, vo.gpx, figures/)")
