"""Kill `geovo experiment` (SIGKILL) mid-grid, re-run with --resume: nothing finished repeats."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

N_RUNS = 12


def geovo(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "geovo", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _running(p: psutil.Process) -> bool:
    """Alive and not a zombie (an orphan reparented to a PID 1 that never reaps it)."""
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def finished(out: Path) -> set[str]:
    return {p.parent.name for p in out.glob("*/result.json")}


def test_kill_then_resume_finishes_grid_without_repeating(tmp_path):
    log = tmp_path / "starts.log"
    exp = tmp_path / "grid.yaml"
    exp.write_text(
        "task: toy\n"
        "datasets: [{name: d, path: .}]\n"
        f"axes: {{seed: {list(range(N_RUNS))}}}\n"
        f"fixed: {{sleep_s: 0.4, start_log: '{log}'}}\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    proc = geovo("experiment", str(exp), "--workers", "2", "--out", str(out))
    deadline = time.monotonic() + 120
    while len(finished(out)) < 3:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no runs finished in time"
        time.sleep(0.05)
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert workers, "the experiment started no worker processes"
    os.kill(proc.pid, signal.SIGKILL)  # only the parent: its workers must not live on
    proc.wait(timeout=30)
    done_at_kill = finished(out)
    starts_before = log.read_text().split()
    assert 3 <= len(done_at_kill) < N_RUNS
    # Dask's worker processes exit when their nanny (in the killed parent) is gone: wait for
    # that event itself (every process the parent had started is gone), with a deadline,
    # instead of sleeping and hoping an orphan would have shown itself by then.
    deadline = time.monotonic() + 60
    while alive := [p for p in workers if _running(p)]:
        assert time.monotonic() < deadline, f"workers outlived the killed parent: {alive}"
        time.sleep(0.05)
    assert log.read_text().split() == starts_before, "a worker started a run after the kill"
    assert finished(out) == done_at_kill
    done_after_wait = done_at_kill

    second = geovo("experiment", str(exp), "--workers", "2", "--out", str(out), "--resume")
    _, err = second.communicate(timeout=180)
    assert second.returncode == 0, err
    assert f"{len(done_after_wait)} skipped" in err

    starts_after = log.read_text().split()[len(starts_before):]
    assert not set(starts_after) & done_after_wait, "a finished run was repeated"
    assert sorted(set(starts_before) | set(starts_after)) == sorted(finished(out))
    assert len(finished(out)) == N_RUNS
    for f in out.glob("*/result.json"):
        r = json.loads(f.read_text())
        assert r["status"] == "ok" and r["name"] == f.parent.name
    # Every run started exactly once, except those interrupted by the kill (at most 2 workers).
    repeated = [n for n in set(starts_before) if starts_before.count(n) + starts_after.count(n) > 1]
    assert len(repeated) <= 2
    assert not list(out.glob("*/.result.json*.tmp"))
