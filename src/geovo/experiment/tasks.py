"""What one run does: task kinds, their parameter models, and crash-safe execution.

A task kind is a function `(run, run_dir) -> dict` plus a pydantic model of its
parameters (so the whole grid is validated before anything starts) and an
optional `prepare` step that materialises a dataset once per experiment (the
synthetic drive). `execute` wraps one call: it writes `run.json` first,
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
import math
import os
import platform
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from geovo.errors import ConfigError
from geovo.experiment.grid import Run, nest
from geovo.experiment.spec import DatasetSpec
from geovo.io.atomic import atomic_write_text

RESULT = "result.json"
ERROR = "error.json"
RUN = "run.json"


ProgressCb = Callable[[int, int], None]


@dataclass(frozen=True)
class TaskKind:
    name: str
    params_model: type[BaseModel]
    run: Callable[[Run, Path], dict[str, Any]]
    # (dataset, target folder, progress(done, total)) -> the dataset with its files filled in
    prepare: Callable[[DatasetSpec, Path, ProgressCb | None], DatasetSpec] | None = None
    # Maps the user's flat parameter names (short aliases allowed) to dotted model paths.
    normalise: Callable[[dict[str, Any]], dict[str, Any]] | None = None

    def params(self, flat: dict[str, Any]) -> BaseModel:
        """The validated parameter model of one run."""
        if self.normalise is not None:
            flat = self.normalise(flat)
        return self.params_model.model_validate(nest(flat))


_KINDS: dict[str, TaskKind] = {}


def register(kind: TaskKind) -> TaskKind:
    _KINDS[kind.name] = kind
    return kind


def get_kind(name: str) -> TaskKind:
    if name == "vo" and name not in _KINDS:
        import geovo.experiment.vo_task  # noqa: F401  (registers itself; heavy imports)
    if name not in _KINDS:
        raise ConfigError(f"task: unknown task kind {name!r}, expected one of {sorted(_KINDS)}")
    return _KINDS[name]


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


# ----------------------------------------------------------------------------- helpers


def jsonable(obj: Any) -> Any:
    """Plain JSON types; NaN/inf become null so the file stays strict JSON."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dump_json(obj: Any) -> str:
    return json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_track(path: Path, columns: dict[str, np.ndarray]) -> None:
    """A small CSV (header + rows) of equally long numeric columns, written atomically."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    lines = [",".join(names)] + [",".join(f"{v:.9g}" for v in row) for row in data]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_track(path: Path) -> dict[str, np.ndarray]:
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(header)}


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


# ----------------------------------------------------------------------------- toy task


class ToyParams(BaseModel):
    """A cheap, deterministic stand-in for a VO run, for tests and benchmarks."""

    model_config = ConfigDict(extra="forbid")

    n_poses: int = Field(60, ge=2)
    radius_m: float = Field(30.0, gt=0)
    scale_error: float = Field(0.0, description="Relative scale error of the estimate.")
    yaw_drift_deg_per_m: float = 0.0
    noise_m: float = Field(0.0, ge=0)
    seed: int = 0
    sleep_s: float = Field(0.0, ge=0, description="Wall time to wait (tests of resume).")
    work_units: int = Field(0, ge=0, description="Fixed CPU work, ~10 ms a unit (benchmarks).")
    fail: Literal["no", "raise", "exit"] = Field(
        "no", description="'raise' an exception, or 'exit' the worker process abruptly."
    )
    start_log: str | None = Field(None, description="File to append '<run name>' to at start.")


def _cpu_work(units: int) -> int:
    # Pure-Python integer work: a fixed amount of CPU, independent of the wall clock.
    x = 0
    for i in range(units * 100_000):
        x = (x * 31 + i) % 1_000_003
    return x


ORIGIN_LAT_DEG, ORIGIN_LON_DEG = 45.8, 15.97
EARTH_R_M = 6378137.0


def local_to_wgs84(xy_m: np.ndarray, lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """Inverse of METHOD §1's local spherical approximation: (east, north) m -> (lat, lon) deg."""
    lat0 = math.radians(lat0_deg)
    lat = lat0_deg + np.degrees(xy_m[:, 1] / EARTH_R_M)
    lon = lon0_deg + np.degrees(xy_m[:, 0] / (EARTH_R_M * math.cos(lat0)))
    return np.column_stack([lat, lon])


def toy_run(run: Run, run_dir: Path) -> dict[str, Any]:
    p = ToyParams.model_validate(nest(run.params))
    if p.start_log:
        with open(p.start_log, "a", encoding="utf-8") as fh:
            fh.write(run.name + "\n")
    if p.fail == "raise":
        raise RuntimeError(f"toy task asked to fail (run {run.name})")
    if p.fail == "exit":
        os._exit(3)
    checksum = _cpu_work(p.work_units)
    if p.sleep_s:
        time.sleep(p.sleep_s)
    # Reference: a circle driven once; estimate: same steps with scale and heading errors.
    ang = np.linspace(0.0, 2 * np.pi, p.n_poses)
    ref = p.radius_m * np.column_stack([np.sin(ang), 1 - np.cos(ang)])
    steps = np.diff(ref, axis=0)
    step_len = np.linalg.norm(steps, axis=1)
    dist = np.concatenate([[0.0], np.cumsum(step_len)])
    yaw = np.radians(p.yaw_drift_deg_per_m) * dist[:-1]
    c, s = np.cos(yaw), np.sin(yaw)
    rot_steps = np.column_stack(
        [c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]]
    )
    est = np.vstack([[0.0, 0.0], np.cumsum((1 + p.scale_error) * rot_steps, axis=0)])
    if p.noise_m:
        est = est + np.random.default_rng(p.seed).normal(0, p.noise_m, est.shape)
    err = np.linalg.norm(est - ref, axis=1)
    z = np.zeros(p.n_poses)
    write_track(run_dir / "track_reference.csv", {"x_m": ref[:, 0], "y_m": ref[:, 1], "z_m": z})
    write_track(run_dir / "track_estimate.csv", {"x_m": est[:, 0], "y_m": est[:, 1], "z_m": z})
    ref_ll = local_to_wgs84(ref, ORIGIN_LAT_DEG, ORIGIN_LON_DEG)
    est_ll = local_to_wgs84(est, ORIGIN_LAT_DEG, ORIGIN_LON_DEG)
    write_track(run_dir / "track_reference_wgs84.csv", {"lat_deg": ref_ll[:, 0],
                                                        "lon_deg": ref_ll[:, 1]})
    write_track(run_dir / "track_estimate_wgs84.csv", {"lat_deg": est_ll[:, 0],
                                                       "lon_deg": est_ll[:, 1]})
    metrics = {
        "ape_rmse_m": float(np.sqrt(np.mean(err**2))),
        "final_drift_pct": float(100 * err[-1] / dist[-1]),
        "path_length_m": float(dist[-1]),
        "scale_ratio": float(1 + p.scale_error),
    }
    if p.work_units:
        metrics["work_checksum"] = checksum
    return {
        "metrics": metrics,
        "better": {"path_length_m": "none", "scale_ratio": 1.0, "work_checksum": "none"},
        "outputs": {
            "track_reference": "track_reference.csv",
            "track_estimate": "track_estimate.csv",
            "track_reference_wgs84": "track_reference_wgs84.csv",
            "track_estimate_wgs84": "track_estimate_wgs84.csv",
        },
    }


register(TaskKind("toy", ToyParams, toy_run))
