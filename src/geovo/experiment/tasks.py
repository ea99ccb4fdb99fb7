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

import json
import os
import platform
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from geovo.errors import ConfigError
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
from geovo.io.atomic import atomic_write_text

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
    """Run one grid point into out_dir/<name>; never raises for a task failure."""
    run = Run.from_json(run_json)
    run_dir = Path(out_dir) / run.name
    if _already_finished(run, run_dir):
        # Dask may execute a task twice (its result was lost with a dying worker): keep it.
        return {"name": run.name, "status": "ok", "message": ""}
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in (ERROR, RESULT):
        (run_dir / stale).unlink(missing_ok=True)
    for tmp in run_dir.glob(".*.tmp"):  # left by a process killed mid-write
        tmp.unlink(missing_ok=True)
    atomic_write_text(run_dir / RUN, dump_json(run.to_json()))
    started = datetime.now(UTC)
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        kind = get_kind(run.task)
        validate_params(run)
        out = kind.run(run, run_dir)
    except Exception as err:  # a crashing run is recorded; the grid goes on
        record_error(run, run_dir, err, traceback.format_exc(), time.perf_counter() - t0)
        return {"name": run.name, "status": "error", "message": one_line(err)}
    result = {
        "name": run.name,
        "status": "ok",
        "task": run.task,
        "dataset": run.dataset.name,
        "swept": run.swept,
        "params": run.params,
        "metrics": out.get("metrics", {}),
        "better": out.get("better", {}),
        "outputs": out.get("outputs", {}),
        "warnings": out.get("warnings", []),
        "started_utc": started.isoformat(timespec="seconds"),
        "elapsed_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - cpu0,
        "host": platform.node(),
        "pid": os.getpid(),
    }
    atomic_write_text(run_dir / RESULT, dump_json(result))  # last: its presence = finished
    return {"name": run.name, "status": "ok", "message": ""}


def _already_finished(run: Run, run_dir: Path) -> bool:
    if not (run_dir / RESULT).exists() or not (run_dir / RUN).exists():
        return False
    try:
        old = Run.from_json(json.loads((run_dir / RUN).read_text(encoding="utf-8")))
    except (ValueError, KeyError):
        return False
    return old.identity() == run.identity()


def one_line(err: BaseException, max_chars: int = 300) -> str:
    """`Type: message` on one line (pydantic and tracebacks span several)."""
    text = " ".join(f"{type(err).__name__}: {err}".split())
    return text if len(text) <= max_chars else text[: max_chars - 3] + "..."


def record_error(run: Run, run_dir: Path, err: BaseException, tb: str, elapsed_s: float) -> None:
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
    atomic_write_text(Path(run_dir) / ERROR, dump_json(info))


