"""Fuse the VO and the GPS into one georeferenced pose per frame (factor graph, METHOD §9).

The clock (offset, rate) comes from --offset, --from an evaluate folder, or the
offset search; the spatial alignment at that offset is only the initial guess.
Writes fused_poses.txt (TUM, GPS time), fused_kitti.txt (local ENU),
frames_georef.csv with the fused columns, tracks.geojson/.kml and vo.gpx with
a fused track, map.html, figures/fused_residuals.png and metrics.json.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from geovo.commands.evaluate import (
    CrsOpt,
    FormatOpt,
    FramesOpt,
    LeverArmOpt,
    check_inputs_exist,
    check_out_dir,
    default_out_dir,
)
from geovo.commands.georef import FromOpt

VoNoiseOpt = Annotated[
    str | None,
    typer.Option("--vo-noise", help="estimate (default): the per-metre VO translation noise "
                 "from the Δs residuals against the GPS; config: the FuseConfig values."),
]


def fuse_config(vo_noise: str | None, bias_sigma: float | None, bias_tau: float | None,
                gps_sigma: float | None, estimate_scale: bool | None = None,
                scale_walk: float | None = None):
    from geovo.config import FuseConfig

    opts = {"vo_noise": vo_noise, "bias_sigma_m": bias_sigma, "bias_tau_s": bias_tau,
            "gps_sigma_m": gps_sigma, "estimate_scale": estimate_scale,
            "scale_walk_per_sqrt_m": scale_walk}
    return FuseConfig.model_validate({k: v for k, v in opts.items() if v is not None})


BiasSigmaOpt = Annotated[float | None, typer.Option(
    "--bias-sigma", min=0.0, help="GPS Gauss-Markov bias sigma per horizontal axis, metres "
    "(default 1; 0: white GPS error only).")]
BiasTauOpt = Annotated[float | None, typer.Option(
    "--bias-tau", min=0.01, help="Correlation time of the GPS bias, seconds (default 30).")]
GpsSigmaOpt = Annotated[float | None, typer.Option(
    "--gps-sigma", min=0.001, help="White GPS sigma per horizontal axis for every fix, metres "
    "(default: each fix's accuracy, else HDOP x 0.5 m).")]

EstimateScaleOpt = Annotated[bool | None, typer.Option(
    "--estimate-scale/--no-estimate-scale", help="A VO scale state per key-frame (a random "
    "walk along the distance; default on): a VO whose scale is off does not bend the fusion; "
    "metrics.json gets fused_vo_scale (true step / VO step) and its sigma.",
    show_default=False)]
ScaleWalkOpt = Annotated[float | None, typer.Option(
    "--scale-walk", min=1e-9, help="Sigma of the VO scale state's change per sqrt metre "
    "driven (default 1e-3: 3 % per km; smaller: closer to one global scale).")]

# What `geovo fuse` writes (report.fuse_output.fuse_files).
FUSE_FILES = ("fused_poses.txt", "fused_kitti.txt", "frames_georef.csv", "tracks.geojson",
              "tracks.kml", "vo.gpx", "map.html", "figures", "metrics.json", "config.json")

def main(
    poses: Annotated[Path | None, typer.Option(
        "--poses", help="VO poses (KITTI 3x4 rows or TUM); default: from --from.")] = None,
    frame_times: FramesOpt = None,
    gps: Annotated[Path | None, typer.Option(
        "--gps", help="GPS log (.gpx, NMEA, CSV, OXTS, bag); default: from --from.")] = None,
    frame_step: Annotated[int | None, typer.Option(
        "--frame-step", min=1, help="Pose i belongs to frame i*K (default 1 or --from's).")] = None,
    offset: Annotated[float | None, typer.Option(
        "--offset", help="GPS time of camera frame 0, s after the first fix (default: "
        "--from's, else searched).")] = None,
    from_dir: FromOpt = None,
    lever_arm: LeverArmOpt = None,
    poses_format: FormatOpt = None,
    vo_noise: VoNoiseOpt = None,
    bias_sigma: BiasSigmaOpt = None,
    bias_tau: BiasTauOpt = None,
    gps_sigma: GpsSigmaOpt = None,
    estimate_scale: EstimateScaleOpt = None,
    scale_walk: ScaleWalkOpt = None,
    crs: CrsOpt = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="Output folder (default results/fuse-<time>/).")] = None,
) -> None:
    """Fuse the VO and the GPS into one georeferenced pose per frame (factor graph, METHOD §9)."""
    from geovo.config import EvaluateConfig
    from geovo.errors import ConfigError
    from geovo.report.fuse_output import fuse_files
    from geovo.report.georef_output import resolve_inputs

    if offset is not None and from_dir is not None:
        raise ConfigError("fuse: give --offset or --from, not both (--from carries its offset)")
    poses, gps, frame_times, saved, metrics = resolve_inputs(
        "fuse", from_dir, poses, gps, frame_times)
    if scale_walk is not None and estimate_scale is False:
        raise ConfigError("fuse: --scale-walk is the VO scale state's walk, and "
                          "--no-estimate-scale leaves that state out: give one of them")
    fcfg = fuse_config(vo_noise, bias_sigma, bias_tau, gps_sigma, estimate_scale, scale_walk)
    overrides = {"frame_step": frame_step, "poses_format": poses_format and poses_format.value,
                 "lever_arm_m": lever_arm}
    cfg = EvaluateConfig.model_validate(
        {**saved, **{k: v for k, v in overrides.items() if v is not None}})
    from geovo.io.atomic import replace_dir

    out_dir = out or default_out_dir("fuse-")
    in_paths = {"--poses": poses, "--gps": gps, "--frame-times": frame_times,
                "--from": from_dir}
    check_out_dir(out_dir, "geovo fuse", FUSE_FILES, in_paths)
    check_inputs_exist(poses=poses, gps=gps, frame_times=frame_times)
    if crs:
        from geovo.georef import projector

        projector(crs)
    # One folder swapped in whole at the end, owned by `geovo fuse` (manifest.json).
    with Console(stderr=True).status("synchronising, fusing VO and GPS, writing"), \
            replace_dir(out_dir, "geovo fuse", in_paths) as tmp:
        m, files = fuse_files(poses, gps, frame_times, cfg, fcfg, tmp, crs=crs,
                              offset_s=offset, metrics=metrics or None)
    files = [out_dir / f.relative_to(tmp) for f in files]
    console = Console()
    console.print(
        f"{m['fused_n_frames']} frames fused from {m['fused_n_keyframes']} key-frames and "
        f"{m['fused_n_fixes_used']} GPS fixes: residual RMS {m['fused_gps_residual_rms_m']:.3f} "
        f"m, chi2/dof {m['fused_nees']:.2f}, median horizontal sigma "
        f"{m['fused_sigma_h_median_m']:.3f} m")
    if "fused_vo_scale" in m:
        console.print(f"VO scale (true step / VO step): {m['fused_vo_scale']:.4f} +- "
                      f"{m['fused_vo_scale_sigma']:.4f}")
    for w in m.get("warnings", []):
        console.print(f"[yellow]warning:[/yellow] {w}")
    console.print(f"results in {out_dir}/ ({', '.join(p.name for p in files)})")

