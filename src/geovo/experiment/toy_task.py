"""The "toy" task kind: a cheap, deterministic stand-in for a VO run (tests, benchmarks)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from geovo.experiment.grid import Run, nest
from geovo.experiment.records import write_track
from geovo.experiment.registry import TaskKind, register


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
        # no fit: both start at the same pose and heading, so the raw error is the APE with
        # the first pose pinned (the vo task's "origin")
        "ape_origin_rmse_m": float(np.sqrt(np.mean(err**2))),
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
