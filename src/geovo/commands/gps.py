"""GPS tools: emulate a consumer 1 Hz receiver with its own clock from a precise track."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from geovo.errors import ConfigError

app = typer.Typer(
    rich_markup_mode=None,  # help texts write units as [s], [m], [px]: not markup
    name="gps",
    help=__doc__,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command("degrade")
def degrade(
    gps_in: Annotated[Path, typer.Argument(
        help="Input GPS: OXTS folder (or KITTI raw drive), GPX, NMEA, CSV, or a ROS bag.")],
    out: Annotated[Path, typer.Option(
        "--out", help="Output GPX file; its truth goes beside it (OUT.gpx -> OUT.truth.json).")],
    topic: Annotated[str | None, typer.Option(
        "--topic", help="Bag topic (NavSatFix or nmea_msgs/Sentence); default: the only one.")
    ] = None,
    rate_hz: Annotated[float, typer.Option(
        help="Output rate; fixes at whole multiples of 1/rate of the new clock.")] = 1.0,
    offset_s: Annotated[float, typer.Option(
        help="Receiver clock error: output time = input time + offset [s].")] = 0.0,
    noise_m: Annotated[float, typer.Option(help="White noise sigma per axis [m].")] = 0.3,
    bias_m: Annotated[float, typer.Option(
        help="Gauss-Markov bias sigma per axis [m] (slowly wandering error).")] = 1.0,
    bias_tau_s: Annotated[float, typer.Option(help="Gauss-Markov correlation time [s].")] = 30.0,
    vertical_factor: Annotated[float, typer.Option(
        help="Up-axis error scale (consumer heights are ~1.5x worse).")] = 1.5,
    dropout_p: Annotated[float, typer.Option(
        help="Probability that a fix is missing (independent per fix).")] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the noise and the dropouts.")] = 0,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing output GPX and its truth file.")] = False,
) -> None:
    """Degrade a precise GPS track into a consumer-grade GPX log plus OUT.truth.json.

    Epochs inside the input's outages get no fix (counted as n_outage in the truth).
    """
    from geovo.io.atomic import atomic_write_text, check_out_file
    from geovo.io.gps import read_gps, write_gpx
    from geovo.sim.gps_degrade import DegradeOptions
    from geovo.sim.gps_degrade import degrade as run_degrade

    if out.suffix.lower() != ".gpx":
        raise ConfigError(f"--out {out}: expected a .gpx file name")
    if out.exists() and gps_in.exists() and out.resolve() == gps_in.resolve():
        raise ConfigError(f"--out {out}: is the input; geovo never overwrites an input")
    truth_path = truth_path_for(out)
    if gps_in.exists() and truth_path.exists() and truth_path.resolve() == gps_in.resolve():
        raise ConfigError(f"--out {out}: its truth file {truth_path} is the input; geovo "
                          f"never overwrites an input")
    if not force:  # a truth file may be the only record of a hidden offset: never lost silently
        for path, what in ((truth_path, "truth file"), (out, "output")):
            if path.exists():
                raise ConfigError(f"--out {out}: the {what} {path} already exists; --force "
                                  f"replaces it")
    opts = DegradeOptions(rate_hz, offset_s, noise_m, bias_m, bias_tau_s, vertical_factor,
                          dropout_p, seed)
    opts.check()
    check_out_file(out)  # not a folder, not into another command's output folder
    track = read_gps(gps_in, topic=topic)
    result, truth = run_degrade(track, opts)
    out.parent.mkdir(parents=True, exist_ok=True)
    # Both files are finished under temporary names first, then renamed together: Ctrl-C
    # never leaves a GPX without its truth (or a new truth beside the old GPX).
    parts = [out.with_name(f".{p.name}.{os.getpid()}.part") for p in (out, truth_path)]
    try:
        write_gpx(parts[0], result, name=f"geovo gps degrade {gps_in.name}")
        atomic_write_text(parts[1], json.dumps({"output": os.path.abspath(out),
                                                **truth.to_dict()}, indent=2) + "\n")
        os.replace(parts[1], truth_path)
        os.replace(parts[0], out)
    finally:
        for part in parts:
            part.unlink(missing_ok=True)
    Console(stderr=True).print(
        f"{truth.n_input} fixes -> {truth.n_output} at {rate_hz:g} Hz ({truth.n_outage} in "
        f"the input's outages, {truth.n_dropped} dropped), offset {offset_s:+g} s, hdop "
        f"{truth.hdop:g}; GPS time of the input's start {truth.gps_time_of_input_start_s:.3f}"
        f" s -> {out}, {truth_path}", markup=False, highlight=False, soft_wrap=True)


def truth_path_for(out: Path) -> Path:
    """The truth file of a degraded GPX: named after it, so two degradations never collide."""
    return out.with_name(out.stem + ".truth.json")
