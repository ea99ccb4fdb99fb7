"""Execute an experiment grid on Dask distributed: a local process cluster or a given scheduler.

The parent validates every run, starts (or connects to) the cluster, prepares the
datasets on it (a synthetic drive renders as chunks of frames spread over the
workers, see `geovo.experiment.datasets`), writes `experiment.json`, then submits
one task per unfinished run and shows live progress while results arrive. Each
run writes its own folder (see `geovo.experiment.tasks.execute`); the output may
be a local folder, a file system the workers share, or any fsspec URL
(s3://bucket/prefix) they can all reach.

Cluster settings travel with every task, so they hold on an external scheduler
too: each heavy task asks for the worker resource `geovo-run=1` (workers are
started with `--resources geovo-run=1`, so a worker runs one at a time whatever
its thread count), and the retry policy is the parent's: a run whose worker died
while executing it is submitted again up to `retries` times; runs that only
waited in a dying worker's queue are submitted again without using a retry.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from geovo.errors import ConfigError, DataError
from geovo.experiment.datasets import SerialMap, TaskMap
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
from geovo.io.store import Store

EXPERIMENT_FILE = "experiment.json"
RESOURCE = "geovo-run"  # one heavy task (a run, a chunk of frames) per worker at a time
WORKER_WAIT_S = 30.0
MAX_REQUEUE = 10  # a run lost this often before it even started: give up on it

# Called with (run name, status) after every run; the CLI drives its progress bar with it.
ProgressFn = Callable[[str, str], None]


@dataclass
class Outcome:
    out_dir: Path | str
    total: int
    skipped: list[str] = field(default_factory=list)
    ok: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # name -> one-line message


def _store(out_dir: str | Path | Store) -> Store:
    return out_dir if isinstance(out_dir, Store) else Store(out_dir)


def plan(spec: ExperimentSpec, out_dir: str | Path | Store,
         resume: bool) -> tuple[list[Run], list[Run]]:
    """(all runs, runs still to do), after checking the grid and what out_dir already holds."""
    out = _store(out_dir)
    runs = expand(spec)
    for r in runs:
        validate_params(r)
    finished = set(_finished(out, runs))
    if finished and not resume:
        first = next(r.name for r in runs if r.name in finished)
        raise ConfigError(
            f"{out}: already holds {len(finished)} finished run(s) of this grid "
            f"(e.g. {first}); pass --resume to continue or choose another --out"
        )
    return runs, [r for r in runs if r.name not in finished]


def _finished(out: Store, runs: list[Run]) -> list[str]:
    names = {r.name for r in runs}
    return [d for d in out.subdirs() if d in names and out.exists(f"{d}/{RESULT}")]


def _check_resumable(runs: list[Run], out: Store, finished: set[str]) -> None:
    """A finished folder must have been made by the same run, else resuming would mix grids."""
    for r in runs:
        if r.name not in finished or not out.exists(f"{r.name}/{RUN}"):
            continue
        where = out.location(r.name, RUN)
        try:
            old = Run.from_json(json.loads(out.read_text(f"{r.name}/{RUN}")))
        except (ValueError, KeyError, DataError) as err:
            raise ConfigError(f"{where}: unreadable run description ({err})") from None
        if old.identity() != r.identity():
            raise ConfigError(
                f"{where}: finished run {r.name} was made with other parameters or data than "
                "this experiment file; use another --out"
            )


# Called with (dataset name, frames done, frames total) while a dataset is generated.
PrepareFn = Callable[[str, int, int], None]


def prepare_datasets(
    spec: ExperimentSpec, out_dir: str | Path | Store, on_prepare: PrepareFn | None = None,
    run_tasks: TaskMap | None = None,
) -> ExperimentSpec:
    """Materialise synthetic datasets under out_dir/_datasets (once; reused on --resume)."""
    kind = get_kind(spec.task)
    if kind.prepare is None:
        return spec
    out = _store(out_dir)
    run_tasks = run_tasks or SerialMap()
    datasets = []
    for d in spec.datasets:
        cb = None if on_prepare is None else (lambda i, n, name=d.name: on_prepare(name, i, n))
        datasets.append(kind.prepare(d, out.location("_datasets", d.name), run_tasks, cb))
    return spec.model_copy(update={"datasets": datasets})


def run_experiment(
    spec: ExperimentSpec,
    out_dir: str | Path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = False,
    on_progress: ProgressFn | None = None,
    on_start: Callable[[int, int], None] | None = None,
    on_prepare: PrepareFn | None = None,
) -> Outcome:
    """Run the grid; workers=0 runs serially in this process (no Dask), for debugging/reference.

    `out_dir` is a folder or an fsspec URL (s3://bucket/prefix).
    """
    out = _store(out_dir)
    out.makedirs()
    plan(spec, out, resume)  # fail early, before any (possibly slow) dataset preparation
    if workers == 0 and scheduler is None:
        return _run(spec, out, resume, SerialMap(), None, on_progress, on_start, on_prepare)
    with _cluster(workers, scheduler) as client:
        tag = hashlib.sha1(str(out).encode()).hexdigest()[:8]
        return _run(spec, out, resume, DaskMap(client, tag), client, on_progress, on_start,
                    on_prepare)


def _run(spec, out: Store, resume, run_tasks, client, on_progress, on_start,
         on_prepare) -> Outcome:
    spec = prepare_datasets(spec, out, on_prepare, run_tasks)
    runs, todo = plan(spec, out, resume)
    _check_resumable(runs, out, {r.name for r in runs} - {r.name for r in todo})
    out.write_text(EXPERIMENT_FILE,
                   dump_json({"spec": spec.model_dump(), "runs": [r.name for r in runs]}))
    outcome = Outcome(out.local_path() if not out.remote else out.url, len(runs),
                      skipped=[r.name for r in runs if r not in todo])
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
    if client is None:
        for r in todo:
            done(r.name, execute(r.to_json(), str(out)))
        return outcome
    _run_dask(client, todo, out, spec.retries, done)
    return outcome


class _cluster:
    """A Dask client: to `scheduler`, or to a new local process cluster of `workers`."""

    def __init__(self, workers: int, scheduler: str | None):
        if workers < 1 and scheduler is None:
            raise ConfigError(f"--workers: expected >= 1 (or 0 for serial), found {workers}")
        self.workers, self.scheduler = workers, scheduler
        self.cluster = None

    def __enter__(self):
        import dask
        from distributed import Client, LocalCluster

        if self.scheduler:
            try:
                client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError) as err:
                raise ConfigError(f"--scheduler {self.scheduler}: cannot connect ({err})") from None
            try:
                _check_workers(client, self.scheduler)
            except BaseException:
                client.close()
                raise
        else:
            # The parent owns the retry policy: the local scheduler gives up on a task at
            # the first dead worker and reports it (see _run_dask).
            with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
                self.cluster = LocalCluster(
                    n_workers=self.workers, threads_per_worker=1, processes=True,
                    host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
                    resources={RESOURCE: 1},
                )
            client = Client(self.cluster)
        self.client = client
        return client

    def __exit__(self, *exc) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _check_workers(client, address: str) -> None:
    """Wait for a worker that offers the geovo-run resource; a clear error if none does."""
    deadline = time.monotonic() + WORKER_WAIT_S
    while True:
        workers = client.scheduler_info(n_workers=-1).get("workers", {})
        if any(w.get("resources", {}).get(RESOURCE, 0) >= 1 for w in workers.values()):
            return
        if time.monotonic() > deadline:
            found = f"{len(workers)} worker(s), none with it" if workers else "no workers"
            raise ConfigError(
                f"--scheduler {address}: needs workers started with "
                f"`dask worker {address} --nthreads 1 --resources {RESOURCE}=1`, found {found}"
            )
        time.sleep(0.5)


def _submit(client, fn, *args, key: str, priority: int = 0, retries: int = 0):
    # resources and retries are task annotations: the scheduler enforces them, wherever it runs
    return client.submit(fn, *args, key=key, pure=False, priority=priority,
                         resources={RESOURCE: 1}, retries=retries)


class DaskMap:
    """Dataset tasks (render chunks) on the cluster, as many at a time as workers allow."""

    distributed = True

    def __init__(self, client, tag: str):
        self.client, self.tag = client, tag
        self.n = 0

    def __call__(self, fn: Callable[..., Any], arg_list: list[tuple]) -> Iterator[Any]:
        from distributed import as_completed

        futures = []
        for args in arg_list:
            self.n += 1
            # an I/O error (object store hiccup) or a dead worker: try the chunk again
            futures.append(_submit(self.client, fn, *args, key=f"geovo-data-{self.tag}-"
                                   f"{self.n}-{getattr(args[0], '__name__', 'task')}",
                                   priority=1_000_000, retries=2))
        for fut in as_completed(futures):
            yield fut.result()  # a chunk that still fails stops the experiment with its error


def _started(out: Store, name: str, attempt: str) -> bool:
    """Did the attempt `attempt` of this run begin (its run.json carries the attempt id)?"""
    try:
        return json.loads(out.read_text(f"{name}/{RUN}")).get("attempt") == attempt
    except (DataError, ValueError):
        return False


def _recorded_error(out: Store, name: str, attempt: str) -> str | None:
    """The one-line message of error.json when this attempt wrote it, else None."""
    try:
        e = json.loads(out.read_text(f"{name}/{ERROR}"))
    except (DataError, ValueError):
        return None
    if e.get("attempt") != attempt:
        return None
    return " ".join(f"{e.get('error_type', 'Error')}: {e.get('message', '')}".split())[:300]


def _run_dask(client, todo: list[Run], out: Store, retries: int,
              done: Callable[[str, dict], None]) -> None:
    from distributed import as_completed

    # Keys unique per output folder: two experiments may share one scheduler.
    tag = hashlib.sha1(str(out).encode()).hexdigest()[:8]
    futures: dict[Any, tuple[Run, str]] = {}
    used: dict[str, int] = {}  # retries spent (attempts that started and lost their worker)
    queued: dict[str, int] = {}  # attempts lost before they started
    order = {r.name: len(todo) - i for i, r in enumerate(todo)}
    serial = 0

    def submit(r: Run) -> Any:
        nonlocal serial
        serial += 1
        attempt = f"{tag}-{serial}"
        fut = _submit(client, execute, {**r.to_json(), "attempt": attempt}, str(out),
                      key=f"geovo-run-{tag}-{r.name}-{serial}", priority=order[r.name])
        futures[fut] = (r, attempt)
        return fut

    pending = as_completed([submit(r) for r in todo])
    for fut in pending:
        r, attempt = futures.pop(fut)  # dropping the future frees its result on the worker
        try:
            status = fut.result()
        except Exception as err:  # the worker died or the task could not run at all
            if out.exists(f"{r.name}/{RESULT}"):
                # it finished; only its small status reply was lost with the worker
                done(r.name, {"status": "ok", "message": ""})
                continue
            ran = _started(out, r.name, attempt)
            recorded = _recorded_error(out, r.name, attempt)
            if recorded is not None:  # the run itself failed and said why; the reply was lost
                done(r.name, {"status": "error", "message": recorded})
                continue
            queued[r.name] = queued.get(r.name, 0) + (0 if ran else 1)
            if (not ran and queued[r.name] <= MAX_REQUEUE) or (ran and used.get(r.name, 0)
                                                               < retries):
                used[r.name] = used.get(r.name, 0) + (1 if ran else 0)
                pending.add(submit(r))
                continue
            record_error(r, out.child(r.name), err, f"{type(err).__name__}: {err}\n", 0.0)
            status = {"status": "error", "message": one_line(err)}
        done(r.name, status)


def failed_error_files(outcome: Outcome) -> list[str]:
    return [Store(outcome.out_dir).location(n, ERROR) for n in outcome.failed]
