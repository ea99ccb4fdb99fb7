"""Scaling of `geovo experiment` (prints numbers only; take final figures on a quiet machine).

1. Grid: 64 cheap CPU-bound toy runs on 1 and on 2 Dask workers, into a local folder
   and into a local S3 server (moto, 127.0.0.1); wall time, runs/s, speed-up.
2. Dataset (`--dataset`): an experiment's 250-frame synthetic drive rendered as
   chunks on 2 Dask workers vs in the parent process (numba on every core).

Clusters are started before the clock starts, so grid numbers measure the grid
(scheduling, run folders, atomic result files), not process start-up.

    .venv/bin/python benchmarks/bench_experiment.py [--dataset] [--no-s3] [--no-grid]
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from geovo.experiment.datasets import SerialMap, prepare_synthetic
from geovo.experiment.runner import RESOURCE, DaskMap, run_experiment
from geovo.experiment.spec import DatasetSpec, load_experiment
from geovo.experiment.toy_task import _cpu_work
from geovo.io.store import Store

N_RUNS = 64
RUN_CPU_S = 0.25  # target CPU time of one run
DATASET_FRAMES = 250


def calibrate_units() -> int:
    t0 = time.perf_counter()
    _cpu_work(10)
    per_unit_s = (time.perf_counter() - t0) / 10
    return max(1, round(RUN_CPU_S / per_unit_s))


@contextlib.contextmanager
def s3_server():
    """A moto S3 server on 127.0.0.1 (a test dependency); yields an s3:// prefix."""
    import boto3
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    os.environ.update(AWS_ACCESS_KEY_ID="bench", AWS_SECRET_ACCESS_KEY="bench",
                      AWS_ENDPOINT_URL=f"http://{host}:{port}", AWS_DEFAULT_REGION="us-east-1")
    boto3.client("s3").create_bucket(Bucket="geovo-bench")
    try:
        yield "s3://geovo-bench"
    finally:
        server.stop()


def _cluster(workers: int):
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        host="127.0.0.1", dashboard_address=None, resources={RESOURCE: 1})


def grid(tmp: Path, s3: str | None) -> None:
    units = calibrate_units()
    exp = tmp / "bench.yaml"
    exp.write_text(
        "task: toy\ndatasets: [{name: b, path: .}]\n"
        f"axes: {{seed: {list(range(N_RUNS))}}}\nfixed: {{work_units: {units}}}\n",
        encoding="utf-8",
    )
    spec = load_experiment(exp)
    targets = [("local folder", str(tmp / "grid"))] + ([("S3 (moto)", f"{s3}/grid")] if s3
                                                       else [])
    wall: dict[tuple[str, int], float] = {}
    for label, base in targets:
        for workers in (1, 2):
            load = os.getloadavg()[0]
            out = f"{base}-w{workers}"
            with _cluster(workers) as cluster:
                t0 = time.perf_counter()
                outcome = run_experiment(spec, out, scheduler=cluster.scheduler_address)
                wall[label, workers] = w = time.perf_counter() - t0
            assert len(outcome.ok) == N_RUNS, outcome.failed
            store = Store(out)
            cpu_s = sum(json.loads(store.read_text(f"{d}/result.json"))["cpu_s"]
                        for d in store.subdirs())
            print(f"GRID {N_RUNS} runs x ~{RUN_CPU_S:.2f} s CPU -> {label}, {workers} "
                  f"worker(s): {w:.2f} s wall ({N_RUNS / w:.1f} runs/s), run CPU / wall = "
                  f"{cpu_s / w:.2f} busy cores (load before: {load:.1f} on {os.cpu_count()})")
        print(f"GRID {label}: SPEED-UP 1 -> 2 workers {wall[label, 1] / wall[label, 2]:.2f}x "
              "(ideal 2.00x; other processes on the machine lower it)")
    if s3:
        for workers in (1, 2):
            print(f"GRID S3 / local wall time, {workers} worker(s): "
                  f"{wall['S3 (moto)', workers] / wall['local folder', workers]:.2f}x")


def dataset(tmp: Path) -> None:
    ds = DatasetSpec(name="sim", synthetic={"motion": {"duration_s": DATASET_FRAMES / 25.0,
                                                       "length_m": None}})
    t0 = time.perf_counter()
    prepare_synthetic(ds, str(tmp / "parent"), SerialMap())
    parent_s = time.perf_counter() - t0
    n = len(list((tmp / "parent" / "left").glob("*.png")))
    print(f"DATASET {n} frames in the parent (numba on every core): {parent_s:.1f} s")
    from distributed import Client

    with _cluster(2) as cluster, Client(cluster) as client:
        t0 = time.perf_counter()
        prepare_synthetic(ds, str(tmp / "workers"), DaskMap(client, "bench"))
        workers_s = time.perf_counter() - t0
    print(f"DATASET {n} frames as chunks on 2 Dask workers: {workers_s:.1f} s "
          f"(parent / workers = {parent_s / workers_s:.2f}x; load {os.getloadavg()[0]:.1f})")


def main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if "--no-grid" in argv:
            pass
        elif "--no-s3" in argv:
            grid(tmp, None)
        else:
            with s3_server() as s3:
                grid(tmp, s3)
        if "--dataset" in argv:
            dataset(tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
