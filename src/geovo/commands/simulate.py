"""Artificial dataset: the baseline study and a synthetic drive with GPS and a known truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from geovo.errors import ConfigError
from geovo.io.atomic import check_out_dir, replace_dir
from geovo.io.text import read_text

app = typer.Typer(
    rich_markup_mode=None,  # help texts write units as [s], [m], [px]: not markup
    name="simulate",
    help=__doc__,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _numbers(text: str, option: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(
            f"{option}: expected comma-separated numbers like 0.03,0.12, found {text!r}"
        ) from None
    if not values:
        raise ConfigError(f"{option}: expected at least one number, found {text!r}")
    return values


# What `simulate baseline-study` writes.
STUDY_FILES = ("results.csv", "results.json", "trajectories.png", "error_vs_baseline.png",
               "config.json")
# What `simulate drive` writes at the top of its folder (sim.drive.generate_drive).
DRIVE_FILES = ("left", "right", "frame_times.txt", "calib.yaml", "gps.gpx", "poses_true.txt",
               "poses_true_tum.txt", "vo_sim.txt", "config.json", "truth.json", "truth_frames.csv",
               "truth_gps_error.csv")


def _load_config(path: Path | None) -> dict:
    """A YAML/JSON mapping of config fields, or {} without a file."""
    if path is None:
        return {}
    try:
        data = yaml.safe_load(read_text(path, "simulation config"))
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: not a readable YAML/JSON file") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of settings, found {type(data).__name__}")
    return data


def _merge(base: dict, section: str, updates: dict) -> None:
    sub = dict(base.get(section) or {})
    sub.update({k: v for k, v in updates.items() if v is not None})
    if sub:
        base[section] = sub


def _progress(console: Console) -> Progress:
    # only on a terminal: piped stderr must stay one line per error
    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), console=console, transient=False, disable=not console.is_terminal,
    )


@app.command("baseline-study")
def baseline_study(
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/baseline-study"),
    baselines: Annotated[
        str | None, typer.Option(help="Comma-separated baselines [m] (default 0.03..0.50).")
    ] = None,
    floors: Annotated[
        str | None, typer.Option(help="Comma-separated disparity floors [px] (default 1.0,0.01).")
    ] = None,
    seeds: Annotated[int | None, typer.Option(help="Number of seeds (default 5).")] = None,
    noise_px: Annotated[
        float | None, typer.Option(help="Pixel noise sigma [px] (default 0.5).")
    ] = None,
    length_m: Annotated[
        float | None, typer.Option(help="Length of the straight drive [m] (default 170).")
    ] = None,
    frame_rate_hz: Annotated[
        float | None, typer.Option(help="Camera frame rate [Hz] (default 25).")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="YAML/JSON file with StudyConfig fields (options win).")
    ] = None,
) -> None:
    """Every baseline x disparity floor over N seeds: results.csv, results.json, two figures."""
    from geovo.io.atomic import atomic_write_bytes, atomic_write_text, json_text
    from geovo.sim.config import StudyConfig

    check_out_dir(out, STUDY_FILES, "geovo simulate baseline-study", {"--config": config})
    data = _load_config(config)
    if baselines is not None:
        data["baselines_m"] = _numbers(baselines, "--baselines")
    if floors is not None:
        data["floors_px"] = _numbers(floors, "--floors")
    if seeds is not None:
        data["seeds"] = seeds
    _merge(data, "observation", {"noise_px": noise_px})
    _merge(data, "motion", {"length_m": length_m, "frame_rate_hz": frame_rate_hz})
    cfg = StudyConfig.model_validate(data)

    from geovo.sim import figures
    from geovo.sim.study import aggregate, results_csv, results_json, run_study

    err = Console(stderr=True)
    with _progress(err) as bar:
        task = bar.add_task("baseline study", total=cfg.seeds * len(cfg.baselines_m))
        result = run_study(cfg, on_step=lambda _label: bar.advance(task))
    # One folder swapped in whole: a rerun never mixes old figures with new tables.
    with replace_dir(out, "geovo simulate baseline-study", {"config": config}) as tmp:
        atomic_write_text(tmp / "results.csv", results_csv(result))
        atomic_write_text(tmp / "results.json", results_json(result))
        for name, fig in (
            ("trajectories.png", figures.trajectories_figure(result)),
            ("error_vs_baseline.png", figures.error_figure(result)),
        ):
            atomic_write_bytes(tmp / name, figures.png_bytes(fig))
        atomic_write_text(tmp / "config.json", json_text(cfg.model_dump(mode="json")))

    agg = aggregate(result)
    table = Table(title=f"baseline study: final position error, {cfg.seeds} seed(s)")
    table.add_column("baseline [m]", justify="right")
    for f in cfg.floors_px:
        table.add_column(f"floor {f:g} px: err % (mean ± std)", justify="right")
    if "floor_margin" in agg:
        table.add_column("margin [m]", justify="right")
    margins = {m["baseline_m"]: m for m in agg.get("floor_margin", {}).get("per_baseline", [])}
    for b in cfg.baselines_m:
        row = [f"{b:g}"]
        for f in cfg.floors_px:
            g = next(x for x in agg["groups"] if x["baseline_m"] == b and x["floor_px"] == f)
            e = g["final_error_pct"]
            row.append(f"{e['mean']:.2f} ± {e['std']:.2f}")
        if margins:
            m = margins[b]
            row.append(f"{m['mean_margin_m']:.2f} ({m['seeds_lower_floor_better']}/{cfg.seeds})")
        table.add_row(*row)
    Console().print(table)
    Console().print(
        f"wrote {out}/results.csv, results.json, trajectories.png, error_vs_baseline.png"
    )


@app.command("drive")
def drive(
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/sim-drive"),
    seed: Annotated[int | None, typer.Option(help="Seed of everything random (default 0).")] = None,
    duration_s: Annotated[
        float | None, typer.Option(help="Drive duration [s] (default 40).")
    ] = None,
    baseline_m: Annotated[
        float | None, typer.Option(help="Stereo baseline [m] (default 0.119744).")
    ] = None,
    frame_rate_hz: Annotated[
        float | None, typer.Option(help="Camera frame rate [Hz] (default 25).")
    ] = None,
    render: Annotated[
        bool, typer.Option("--render/--no-render", help="Render the stereo images.")
    ] = True,
    config: Annotated[
        Path | None, typer.Option(help="YAML/JSON file with DriveConfig fields (options win).")
    ] = None,
    # --- GPS error model, antenna, clock and straight start (METHOD §8), kept together
    gps_bias_sigma: Annotated[
        float | None,
        typer.Option(min=0.0, help="GPS Gauss-Markov bias sigma per axis, metres "
                     "(default: drawn per drive, horizontal RMS 0.5..2 m)."),
    ] = None,
    gps_bias_tau: Annotated[
        float | None,
        typer.Option(min=0.01, help="Correlation time of the GPS bias, seconds (default 1800)."),
    ] = None,
    gps_white_sigma: Annotated[
        float | None,
        typer.Option(min=0.0, help="White GPS noise sigma per axis, metres (default 0.02)."),
    ] = None,
    gps_vertical_factor: Annotated[
        float | None,
        typer.Option(min=0.0, help="GPS vertical error / horizontal error (default 1.5)."),
    ] = None,
    lever_arm: Annotated[
        tuple[float, float, float] | None,
        typer.Option(metavar="X Y Z", help="GPS antenna in the left-camera frame, metres "
                     "(x right, y down, z forward; default 0 0 0)."),
    ] = None,
    clock_drift_ppm: Annotated[
        float | None,
        typer.Option(help="Camera clock rate error in ppm: frame i at GPS time "
                     "tau + (1 + rho) t_cam,i (default 0)."),
    ] = None,
    start_straight: Annotated[
        float | None,
        typer.Option(min=0.0, help="Metres of straight road before the first turn (default 0: "
                     "the drive starts in a turn)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(help="Render threads, each rendering whole frames (default: every "
                     "core, at most NUMBA_NUM_THREADS), also the simulated VO's threads; the "
                     "files are the same for any number."),
    ] = None,
) -> None:
    """A synthetic recording: stereo images, frame times, 1 Hz GPS (GPX), truth.json."""
    from geovo.sim.config import DriveConfig

    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected at least 1 render thread, found {workers}")
    check_out_dir(out, DRIVE_FILES, "geovo simulate drive", {"--config": config})
    data = _load_config(config)
    if seed is not None:
        data["seed"] = seed
    motion = DriveConfig().motion.model_dump()
    motion.update(data.get("motion") or {})
    if duration_s is not None:
        motion.update(duration_s=duration_s, length_m=None)
    if frame_rate_hz is not None:
        motion["frame_rate_hz"] = frame_rate_hz
    if start_straight is not None:
        motion["start_straight_m"] = start_straight
    data["motion"] = motion
    _merge(data, "gps", {
        "bias_sigma_m": gps_bias_sigma, "error_correlation_s": gps_bias_tau,
        "jitter_sigma_m": gps_white_sigma, "vertical_factor": gps_vertical_factor,
        "lever_arm_m": lever_arm, "clock_drift_ppm": clock_drift_ppm,
    })
    _merge(data, "rig", {"baseline_m": baseline_m})
    if not render:
        _merge(data, "render", {"enabled": False})
    cfg = DriveConfig.model_validate(data)

    from geovo.sim.drive import generate_drive

    err = Console(stderr=True)
    # Rendered into a fresh sibling folder that replaces --out at the end, so Ctrl-C or an
    # error never leaves a half-rendered drive (or new frames beside an old truth.json).
    with _progress(err) as bar, replace_dir(out, "geovo simulate drive", {"config": config}) as tmp:
        task = bar.add_task("rendering" if cfg.render.enabled else "simulating", total=None)

        def on_frame(i: int, n: int) -> None:
            bar.update(task, completed=i, total=n)

        info = generate_drive(tmp, cfg, on_frame=on_frame, workers=workers)
        bar.update(task, completed=info.n_frames, total=info.n_frames)
    Console().print(
        f"wrote {info.n_frames} frames to {out} (gps.gpx, frame_times.txt, calib.yaml, "
        f"poses_true.txt, vo_sim.txt); the hidden offset and rotation are in {out}/truth.json"
    )


# `geovo simulate` is registered as a sub-app; `main` keeps the one-module-per-command shape
main = app
