"""Scaling of `geovo experiment`: 64 cheap CPU-bound runs on 1 and on 2 Dask workers.

Prints wall time per worker count and the speed-up (ideal 2.0 on two free cores).
The clusters are started before the clock starts, so the numbers measure the grid
(scheduling, run folders, atomic result files), not process start-up.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from geovo.experiment.runner import run_experiment
from geovo.experiment.spec import load_experiment
from geovo.experiment.toy_task import _cpu_work

N_RUNS = 64
RUN_CPU_S = 0.25  # target CPU time of one run


def calibrate_units() -> int:
    t0 = time.perf_counter()
    _cpu_work(10)
    per_unit_s = (time.perf_counter() - t0) / 10
    return max(1, round(RUN_CPU_S / per_unit_s))


def main() -> None:
    from distributed import LocalCluster

    units = calibrate_units()
    with tempfile.TemporaryDirectory() as tmp:
        exp = Path(tmp) / "bench.yaml"
        exp.write_text(
            "task: toy\ndatasets: [{name: b, path: .}]\n"
            f"axes: {{seed: {list(range(N_RUNS))}}}\nfixed: {{work_units: {units}}}\n",
            encoding="utf-8",
        )
        spec = load_experiment(exp)
        wall = {}
        for workers in (1, 2):
            load = os.getloadavg()[0]
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address=None) as cluster:
                t0 = time.perf_counter()
                out = run_experiment(spec, Path(tmp) / f"w{workers}",
                                     scheduler=cluster.scheduler_address)
                wall[workers] = time.perf_counter() - t0
            assert len(out.ok) == N_RUNS, out.failed
            cpu_s = sum(json.loads(f.read_text())["cpu_s"]
                        for f in (Path(tmp) / f"w{workers}").glob("*/result.json"))
            print(f"{N_RUNS} runs x ~{RUN_CPU_S:.2f} s CPU, {workers} worker(s): "
                  f"{wall[workers]:.2f} s wall ({N_RUNS / wall[workers]:.1f} runs/s), "
                  f"run CPU / wall = {cpu_s / wall[workers]:.2f} busy cores "
                  f"(machine load before: {load:.1f} on {os.cpu_count()} cores)")
        print(f"speed-up 1 -> 2 workers: {wall[1] / wall[2]:.2f}x (ideal 2.00x; other "
              "processes on the machine lower it)")


if __name__ == "__main__":
    main()
