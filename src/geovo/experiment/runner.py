"""Execute an experiment grid on Dask distributed: a local process cluster or a given scheduler.

The parent validates every run, prepares datasets once (the synthetic drive),
writes `experiment.json`, then submits one task per unfinished run and shows
live progress while results arrive. Each run writes its own folder (see
`geovo.experiment.tasks.execute`), so with an external scheduler the output
folder must be on a file system the workers share. A worker that dies (a
segfault, the OOM killer) is reported by Dask as a failed future; the parent
then writes that run's `error.json` itself and the grid goes on.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from geovo.errors import ConfigError
from geovo.experiment.grid import Run, expand
from geovo.experiment.spec import ExperimentSpec
from geovo.experiment.tasks import (
    ERROR,
    RESULT,
    RUN,
    dump_json,
    execute,
    get_kind,
    one_line,
    record_error,
    validate_params,
)
from geovo.io.atomic import atomic_write_text

EXPERIMENT_FILE = "experiment.json"

# Called with (run name, status) after every run; the CLI drives its progress bar with it.
ProgressFn = Callable[[str, str], None]


@dataclass
class Outcome:
    out_dir: Path
    total: int
    skipped: list[str] = field(default_factory=list)
    ok: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # name -> one-line message


def plan(spec: ExperimentSpec, out_dir: Path, resume: bool) -> tuple[list[Run], list[Run]]:
    """(all runs, runs still to do), after checking the grid and what out_dir already holds."""
    runs = expand(spec)
    for r in runs:
        validate_params(r)
    finished = [r for r in runs if (out_dir / r.name / RESULT).exists()]
    if finished and not resume:
        raise ConfigError(
            f"{out_dir}: already holds {len(finished)} finished run(s) of this grid "
            f"(e.g. {finished[0].name}); pass --resume to continue or choose another --out"
        )
    return runs, [r for r in runs if not (out_dir / r.name / RESULT).exists()]


def _check_resumable(runs: list[Run], out_dir: Path) -> None:
    """A finished folder must have been made by the same run, else resuming would mix grids."""
    for r in runs:
        f = out_dir / r.name / RUN
        if (out_dir / r.name / RESULT).exists() and f.exists():
            try:
                old = Run.from_json(json.loads(f.read_text(encoding="utf-8")))
            except (ValueError, KeyError) as err:
                raise ConfigError(f"{f}: unreadable run description ({err})") from None
            if old.identity() != r.identity():
                raise ConfigError(
                    f"{f}: finished run {r.name} was made with other parameters or data than "
                    "this experiment file; use another --out"
                )


# Called with (dataset name, frames done, frames total) while a dataset is generated.
PrepareFn = Callable[[str, int, int], None]


def prepare_datasets(
    spec: ExperimentSpec, out_dir: Path, on_prepare: PrepareFn | None = None
) -> ExperimentSpec:
    """Materialise synthetic datasets under out_dir/_datasets (once; reused on --resume)."""
    kind = get_kind(spec.task)
    if kind.prepare is None:
        return spec
    datasets = []
    for d in spec.datasets:
        cb = None if on_prepare is None else (lambda i, n, name=d.name: on_prepare(name, i, n))
        datasets.append(kind.prepare(d, out_dir / "_datasets" / d.name, cb))
    return spec.model_copy(update={"datasets": datasets})


def run_experiment(
    spec: ExperimentSpec,
    out_dir: str | os.PathLike,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = False,
    on_progress: ProgressFn | None = None,
    on_start: Callable[[int, int], None] | None = None,
    on_prepare: PrepareFn | None = None,
) -> Outcome:
    """Run the grid; workers=0 runs serially in this process (no Dask), for debugging/reference."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    plan(spec, out, resume)  # fail early, before any (possibly slow) dataset preparation
    spec = prepare_datasets(spec, out, on_prepare)
    runs, todo = plan(spec, out, resume)
    _check_resumable(runs, out)
    atomic_write_text(
        out / EXPERIMENT_FILE,
        dump_json({"spec": spec.model_dump(), "runs": [r.name for r in runs]}),
    )
    outcome = Outcome(out, len(runs), skipped=[r.name for r in runs if r not in todo])
    if on_start:
        on_start(len(runs), len(outcome.skipped))

    def done(name: str, status: dict) -> None:
        if status["status"] == "ok":
            outcome.ok.append(name)
        else:
            outcome.failed[name] = status["message"]
        if on_progress:
            on_progress(name, status["status"])

    if not todo:
        return outcome
    if workers == 0 and scheduler is None:
        for r in todo:
            done(r.name, execute(r.to_json(), str(out)))
        return outcome
    _run_dask(todo, out, workers, scheduler, spec.retries, done)
    return outcome


def _run_dask(
    todo: list[Run],
    out: Path,
    workers: int,
    scheduler: str | None,
    retries: int,
    done: Callable[[str, dict], None],
) -> None:
    import dask
    from distributed import Client, LocalCluster, as_completed

    if workers < 1 and scheduler is None:
        raise ConfigError(f"--workers: expected >= 1 (or 0 for serial), found {workers}")
    # A task that kills its worker is marked failed after `retries` extra attempts. One task
    # per worker thread at a time, so a dying worker takes only the run it was executing
    # with it (queued runs would otherwise count as suspects too).
    with dask.config.set({"distributed.scheduler.allowed-failures": retries,
                          "distributed.scheduler.worker-saturation": 1.0}):
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as err:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect ({err})") from None
            cluster = None
        else:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
        try:
            futures = {}
            # Keys unique per output folder: two experiments may share one scheduler.
            tag = hashlib.sha1(str(out).encode()).hexdigest()[:8]
            for i, r in enumerate(todo):
                fut = client.submit(
                    execute, r.to_json(), str(out), key=f"geovo-run-{tag}-{r.name}", pure=False,
                    priority=len(todo) - i,
                )
                futures[fut] = r
            for fut in as_completed(futures):
                r = futures.pop(fut)  # dropping the future frees its result on the worker
                try:
                    status = fut.result()
                except Exception as err:  # the worker died or the task could not run at all
                    record_error(r, out / r.name, err, f"{type(err).__name__}: {err}\n", 0.0)
                    status = {"status": "error", "message": one_line(err)}
                done(r.name, status)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def failed_error_files(outcome: Outcome) -> list[Path]:
    return [outcome.out_dir / n / ERROR for n in outcome.failed]
