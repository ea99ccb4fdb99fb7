"""Georeference every frame from a known offset: frames_georef.csv, GeoJSON/KML/GPX, map.

For an existing `geovo evaluate` folder (--from DIR: its inputs, offset,
alignment settings) or an offset given by hand (--offset). The time offset
search is not run; the spatial alignment is recomputed at that offset.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from geovo.commands.evaluate import (
    AlignMethod,
    CrsOpt,
    FormatOpt,
    FramesOpt,
    Geo,
    check_inputs_exist,
    default_out_dir,
)

# What `geovo georef` writes (report.georef_output.georef_files).
GEOREF_FILES = ("frames_georef.csv", "tracks.geojson", "tracks.kml", "vo.gpx", "map.html",
                "georef.json")

FromOpt = Annotated[
    Path | None,
    typer.Option("--from", help="A `geovo evaluate` output folder: take its inputs, offset "
                 "and alignment settings (options given here override them)."),
]


def main(
    poses: Annotated[Path | None, typer.Option(
        "--poses", help="VO poses (KITTI 3x4 rows or TUM); default: from --from.")] = None,
    gps: Annotated[Path | None, typer.Option(
        "--gps", help="GPS log (.gpx, NMEA, CSV); default: from --from.")] = None,
    frame_times: FramesOpt = None,
    offset: Annotated[float | None, typer.Option(
        "--offset", help="GPS time of camera frame 0, in s after the first fix; "
        "default: offset_s of --from.")] = None,
    from_dir: FromOpt = None,
    poses_format: FormatOpt = None,
    frame_step: Annotated[int | None, typer.Option(
        "--frame-step", min=1, help="Pose i belongs to frame i*K (default 1 or --from's).")] = None,
    geo: Annotated[Geo | None, typer.Option(
        "--geo", help="Local metric frame: ENU tangent plane (default) or reference sphere.")
    ] = None,
    align: Annotated[AlignMethod | None, typer.Option(
        "--align", help="Spatial alignment method (default first-n or --from's).")] = None,
    align_n: Annotated[int | None, typer.Option(
        "--align-n", min=1, help="GPS intervals of the first-n rotation (default 4).")] = None,
    align_start: Annotated[int | None, typer.Option(
        "--align-start", min=0, help="First interval of the first-n window (default 0).")
    ] = None,
    crs: CrsOpt = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="Output folder (default results/georef-<time>/; --from is only read).")
    ] = None,
) -> None:
    """Georeference every frame from a known offset: frames_georef.csv, GeoJSON/KML/GPX, map."""
    from geovo.config import EvaluateConfig
    from geovo.errors import ConfigError
    from geovo.georef import timing_from_metrics
    from geovo.report.georef_output import georef_files, resolve_inputs

    poses, gps, frame_times, saved, metrics = resolve_inputs(
        "georef", from_dir, poses, gps, frame_times)
    if offset is None and "offset_s" not in metrics:
        raise ConfigError("georef needs --offset S (GPS time of camera frame 0) or --from an "
                          "evaluate folder; it does not search the offset (use geovo evaluate)")
    overrides = {"geo": geo and geo.value, "frame_step": frame_step,
                 "poses_format": poses_format and poses_format.value}
    cfg_dict = {**saved, **{k: v for k, v in overrides.items() if v is not None}}
    align_dict = {**cfg_dict.get("align", {}), **{k: v for k, v in (
        ("method", align and align.value), ("n_intervals", align_n),
        ("start_interval", align_start)) if v is not None}}
    cfg = EvaluateConfig.model_validate({**cfg_dict, "align": align_dict})
    # Given by hand: the offset, rate 0 and the window of the chosen alignment settings.
    timing = timing_from_metrics(
        metrics if offset is None else {"offset_s": offset, "camera_t0_s": None},
        cfg.align.method,
        cfg.align.n_intervals, cfg.align.start_interval)
    from geovo.io.atomic import check_out_dir, replace_dir

    out_dir = out or default_out_dir("georef-")
    in_paths = {"--poses": poses, "--gps": gps, "--frame-times": frame_times,
                "--from": from_dir}
    check_out_dir(out_dir, GEOREF_FILES, "geovo georef", in_paths)
    check_inputs_exist(poses=poses, gps=gps, frame_times=frame_times)
    # One folder swapped in whole at the end (never georef.json of one VO beside the
    # tracks of another, nothing half-written on Ctrl-C).
    with Console(stderr=True).status("aligning at the given offset, georeferencing, "
                                     "writing"), replace_dir(out_dir, "geovo georef",
                                                             in_paths) as tmp:
        prod, files = georef_files(poses, gps, frame_times, cfg, timing, tmp, crs)
    files = [out_dir / f.relative_to(tmp) for f in files]
    console = Console()
    console.print(f"{len(prod.frames)} frames georeferenced at offset {prod.timing.offset_s:.4f} s"
                  + (f", projected to {crs}" if crs else ""))
    console.print(f"results in {out_dir}/ ({', '.join(p.name for p in files)})")

