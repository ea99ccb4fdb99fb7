"""A real external cluster: `dask scheduler` and two `dask worker` processes on 127.0.0.1.

One worker is killed (SIGKILL) mid-grid; the grid still finishes with every run ok,
and `--resume` repeats nothing. The workers are started as README tells users to.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

N_RUNS = 12
BIN = Path(sys.executable).parent


def _start(*args: str, log: Path) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "dask"), *args], stdout=log.open("w"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def finished(out: Path) -> set[str]:
    return {p.parent.name for p in out.glob("*/result.json")}


def test_killed_worker_of_external_cluster_all_runs_ok(tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs = [_start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                    "--scheduler-file", str(sched_file), log=tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(_start("worker", "--scheduler-file", str(sched_file), "--host",
                                "127.0.0.1", "--nthreads", "2", "--resources", "geovo-run=1",
                                "--no-nanny", "--no-dashboard", "--name", f"w{i}",
                                log=tmp_path / f"worker{i}.log"))
        exp = tmp_path / "grid.yaml"
        exp.write_text("task: toy\ndatasets: [{name: d, path: .}]\nretries: 1\n"
                       f"axes: {{seed: {list(range(N_RUNS))}}}\nfixed: {{sleep_s: 0.5}}\n",
                       encoding="utf-8")
        out = tmp_path / "out"
        cmd = [sys.executable, "-m", "geovo", "experiment", str(exp), "--scheduler", address,
               "--out", str(out)]
        grid = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while len(finished(out)) < 3:
            assert grid.poll() is None, grid.communicate()
            assert time.monotonic() < deadline, "no runs finished in time"
            time.sleep(0.05)
        os.killpg(procs[1].pid, signal.SIGKILL)  # worker w0 dies mid-grid
        _, err = grid.communicate(timeout=180)
        assert grid.returncode == 0, err
        assert procs[1].wait(timeout=10) == -signal.SIGKILL  # it really died
        assert len(finished(out)) == N_RUNS and "0 failed" in err
        results = [json.loads(f.read_text()) for f in out.glob("*/result.json")]
        assert all(r["status"] == "ok" for r in results)
        again = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=120)
        assert again.returncode == 0, again.stderr
        assert f"{N_RUNS} skipped" in again.stderr
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
