"""Run an experiment grid (YAML) on local cores or a Dask cluster, one folder per run."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from geovo.errors import GeovoError


def main(
    file: Annotated[Path, typer.Argument(help="Experiment file (YAML).")],
    workers: Annotated[
        int | None,
        typer.Option(help="Local worker processes (default: CPU count); 0 = serial, no Dask."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(help="Address of a running Dask scheduler, e.g. tcp://HOST:8786; its "
                     "workers must be started with --resources geovo-run=1 (see README)."),
    ] = None,
    out: Annotated[
        str | None,
        typer.Option(help="Output folder or fsspec URL, e.g. s3://bucket/prefix (default: "
                     "results/<experiment name>); every worker must reach it. S3 credentials "
                     "and endpoint come from the AWS_* environment (AWS_ENDPOINT_URL, ...)."),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Skip runs whose folder already has result.json.")
    ] = False,
) -> None:
    from geovo.experiment.runner import failed_error_files, run_experiment
    from geovo.experiment.spec import load_experiment
    from geovo.io.atomic import check_out_dir

    spec = load_experiment(file)
    out_dir = out if out is not None else str(Path("results") / spec.name)
    if "://" not in out_dir:  # object storage has no folder to check
        check_out_dir(out_dir, command="geovo experiment", inputs={"FILE": file})
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    console = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[state]}"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    )
    counts = {"ok": 0, "error": 0}
    task_id = None

    def on_start(total: int, skipped: int) -> None:
        nonlocal task_id
        progress.start()
        task_id = progress.add_task(
            spec.name, total=total, completed=skipped, state=f"{skipped} skipped"
        )

    prep_ids: dict[str, object] = {}

    def on_prepare(name: str, done: int, total: int) -> None:
        if name not in prep_ids:
            progress.start()
            prep_ids[name] = progress.add_task(f"generating {name}", total=total, state="frames")
        progress.update(prep_ids[name], completed=done)

    def on_progress(name: str, status: str) -> None:
        counts[status] = counts.get(status, 0) + 1
        state = f"ok {counts['ok']}  failed {counts['error']}  last {name}"
        progress.update(task_id, advance=1, state=state)

    try:
        outcome = run_experiment(
            spec, out_dir, workers=n_workers, scheduler=scheduler, resume=resume,
            on_progress=on_progress, on_start=on_start, on_prepare=on_prepare,
        )
    finally:
        progress.stop()
    print(
        f"{outcome.total} runs: {len(outcome.ok)} done, {len(outcome.skipped)} skipped, "
        f"{len(outcome.failed)} failed -> {outcome.out_dir}",
        file=sys.stderr,
    )
    if outcome.failed:
        first = failed_error_files(outcome)[0]
        raise GeovoError(
            f"{len(outcome.failed)} run(s) failed; the others finished. First: "
            f"{first}: {next(iter(outcome.failed.values()))}"
        )
