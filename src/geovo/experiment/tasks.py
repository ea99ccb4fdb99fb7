"""What one run does: crash-safe execution of a task kind (see `registry`).

`execute` wraps one call: it writes `run.json` first,
`error.json` with the traceback when the task raises, and `result.json`
atomically and LAST on success, so the presence of `result.json` means the
run finished. It runs the same way in-process and on a Dask worker.

The task's dict has `metrics` (name -> number), optional `better`
(name -> "lower" | "higher" | "none" | target number; default lower), and
`outputs` (name -> path relative to the run folder). Trajectories for the
report are written with `write_track` under the conventional names
`track_estimate`, `track_reference` (plan view, metres) and
`track_estimate_wgs84`, `track_reference_wgs84` (lat/lon) for the map.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import tempfile
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from geovo.errors import ConfigError, DataError
from geovo.experiment.datasets import localise_dataset
from geovo.experiment.grid import Run
from geovo.experiment.kinds import get_kind
from geovo.experiment.records import (
    ERROR,
    RESULT,
    RUN,
    dump_json,
    jsonable,
    read_track,
    write_track,
)
from geovo.experiment.registry import ProgressCb, TaskKind, register
from geovo.io.store import Store

__all__ = ["ERROR", "RESULT", "RUN", "ProgressCb", "TaskKind", "dump_json", "execute",
           "get_kind", "jsonable", "one_line", "read_track", "record_error", "register",
           "validate_params", "write_track"]


def validate_params(run: Run) -> BaseModel:
    """The run's parameters as the task's model; ConfigError names the run and the field."""
    kind = get_kind(run.task)
    try:
        return kind.params(run.params)
    except (ValidationError, ValueError) as err:
        if isinstance(err, ValidationError):
            e = err.errors()[0]
            loc = ".".join(str(x) for x in e["loc"])
            msg = f"parameter {loc!r}: {e['msg']}"
            if e.get("type") == "extra_forbidden":
                fields = sorted(kind.params_model.model_fields)
                msg = f"unknown parameter {loc!r} for task {run.task!r} (known: {fields})"
        else:
            msg = str(err)
        raise ConfigError(f"run {run.name}: {msg}") from None


# ----------------------------------------------------------------------------- execution


def execute(run_json: dict[str, Any], out_dir: str) -> dict[str, Any]:
    """Run one grid point into out_dir/<name>; never raises for a task failure.

    `out_dir` may be an fsspec URL: the task then runs in a local scratch folder whose
    files are uploaded when it succeeds, result.json last.
    """
    run = Run.from_json(run_json)
    out = Store(out_dir)
    folder = out.child(run.name)
    if _already_finished(run, folder):
        # Dask may execute a task twice (its result was lost with a dying worker): keep it.
        return {"name": run.name, "status": "ok", "message": ""}
    folder.makedirs()
    for name in folder.listdir():  # an old outcome, or left by a process killed mid-write
        if name in (ERROR, RESULT) or (name.startswith(".") and name.endswith(".tmp")):
            folder.remove(name)
    # the attempt id lets the parent tell a run that started on a dying worker from one that
    # only waited in its queue (geovo.experiment.runner)
    attempt = {"attempt": run_json["attempt"]} if "attempt" in run_json else {}
    folder.write_text(RUN, dump_json({**run.to_json(), **attempt}))
    scratch = Path(tempfile.mkdtemp(prefix=f"geovo-{run.name[:40]}-")) if out.remote else None
    run_dir = scratch if scratch is not None else folder.local_path()
    started = datetime.now(UTC)
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        try:
            kind = get_kind(run.task)
            validate_params(run)
            local_run = dataclasses.replace(run, dataset=localise_dataset(run.dataset))
            result_out = kind.run(local_run, run_dir)
        except Exception as err:  # a crashing run is recorded; the grid goes on
            record_error(run, folder, err, traceback.format_exc(), time.perf_counter() - t0,
                         attempt.get("attempt"))
            return {"name": run.name, "status": "error", "message": one_line(err)}
        result = {
            "name": run.name,
            "status": "ok",
            "task": run.task,
            "dataset": run.dataset.name,
            "swept": run.swept,
            "params": run.params,
            "metrics": result_out.get("metrics", {}),
            "better": result_out.get("better", {}),
            "outputs": result_out.get("outputs", {}),
            "warnings": result_out.get("warnings", []),
            "started_utc": started.isoformat(timespec="seconds"),
            "elapsed_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - cpu0,
            "host": platform.node(),
            "pid": os.getpid(),
        }
        if scratch is not None:
            folder.upload(scratch, skip=(RUN, RESULT, ERROR))
        folder.write_text(RESULT, dump_json(result))  # last: its presence = finished
        return {"name": run.name, "status": "ok", "message": ""}
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def _already_finished(run: Run, folder: Store) -> bool:
    if not folder.exists(RESULT):
        return False
    try:
        old = Run.from_json(json.loads(folder.read_text(RUN)))
    except (ValueError, KeyError, DataError):
        return False
    return old.identity() == run.identity()


def one_line(err: BaseException, max_chars: int = 300) -> str:
    """`Type: message` on one line (pydantic and tracebacks span several)."""
    text = " ".join(f"{type(err).__name__}: {err}".split())
    return text if len(text) <= max_chars else text[: max_chars - 3] + "..."


def record_error(run: Run, run_dir: Store | str | Path, err: BaseException, tb: str,
                 elapsed_s: float, attempt: str | None = None) -> None:
    info = {
        "name": run.name,
        "status": "error",
        "dataset": run.dataset.name,
        "swept": run.swept,
        "params": run.params,
        "error_type": type(err).__name__,
        "message": str(err),
        "traceback": tb,
        "elapsed_s": elapsed_s,
        "host": platform.node(),
    }
    if attempt is not None:
        info["attempt"] = attempt
    folder = run_dir if isinstance(run_dir, Store) else Store(run_dir)
    folder.write_text(ERROR, dump_json(info))


