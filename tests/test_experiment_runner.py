"""Runner: serial and real Dask LocalCluster give the same results; crashes are recorded."""

from __future__ import annotations

import json
import os
import textwrap

import numpy as np
import pytest

from geovo.errors import ConfigError
from geovo.experiment.runner import run_experiment
from geovo.experiment.spec import load_experiment

GRID = """
    name: grid
    task: toy
    datasets:
      - {name: a, path: .}
      - {name: b, path: ., params: {radius_m: 12}}
    axes:
      scale_error: [0.0, 0.05]
      noise_m: [0.0, 0.3]
    fixed: {seed: 7, n_poses: 40}
"""


def spec_from(tmp_path, text=GRID, name="exp.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return load_experiment(p)


def results(out_dir) -> dict[str, dict]:
    """run name -> metrics of every finished run (every result.json must be strict JSON)."""
    out = {}
    for f in sorted(out_dir.glob("*/result.json")):
        text = f.read_text()
        assert "NaN" not in text and "Infinity" not in text, f
        r = json.loads(text)
        assert r["status"] == "ok"
        out[r["name"]] = r["metrics"]
    return out


def test_dask_local_cluster_equals_serial_run(tmp_path):
    spec = spec_from(tmp_path)
    serial = run_experiment(spec, tmp_path / "serial", workers=0)
    parallel = run_experiment(spec, tmp_path / "dask", workers=2)
    assert sorted(serial.ok) == sorted(parallel.ok) and len(serial.ok) == 8
    assert not serial.failed and not parallel.failed
    a, b = results(tmp_path / "serial"), results(tmp_path / "dask")
    # Same deterministic computation in another process: bit-identical numbers expected.
    assert a == b and len(a) == 8
    # The toy run with no scale error and no noise retraces its reference exactly.
    assert a["a__scale_error=0.0__noise_m=0.0"]["ape_origin_rmse_m"] == pytest.approx(0, abs=1e-9)
    # Scale error s, no noise: the estimate is the reference scaled by (1+s) about the start,
    # so the error of pose i is s*|p_i| with |p_i| = 2R sin(a_i/2) on the circle (chord).
    ang = np.linspace(0, 2 * np.pi, 40)
    rms_chord = np.sqrt(np.mean((2 * 30.0 * np.sin(ang / 2)) ** 2))
    got = a["a__scale_error=0.05__noise_m=0.0"]["ape_origin_rmse_m"]
    assert got == pytest.approx(0.05 * rms_chord, rel=1e-9)


def test_crashing_runs_are_recorded_and_the_rest_go_on(tmp_path):
    spec = spec_from(tmp_path, """
        task: toy
        datasets: [{name: a, path: .}]
        axes: {fail: ["no", "raise", "exit"], seed: [1, 2]}
    """)
    outcome = run_experiment(spec, tmp_path / "out", workers=2)
    assert sorted(outcome.ok) == ["a__fail=no__seed=1", "a__fail=no__seed=2"]
    assert set(outcome.failed) == {f"a__fail={f}__seed={s}" for f in ("raise", "exit")
                                   for s in (1, 2)}
    raised = json.loads((tmp_path / "out" / "a__fail=raise__seed=1" / "error.json").read_text())
    assert raised["error_type"] == "RuntimeError"
    assert "Traceback" in raised["traceback"] and "toy task asked to fail" in raised["traceback"]
    # A run that kills its worker process is reported by Dask; the parent records it.
    died = json.loads((tmp_path / "out" / "a__fail=exit__seed=2" / "error.json").read_text())
    assert died["status"] == "error" and died["error_type"]
    for name in outcome.failed:
        assert not (tmp_path / "out" / name / "result.json").exists()


def test_serial_crash_capture_and_resume_reruns_only_failures(tmp_path):
    spec = spec_from(tmp_path, """
        task: toy
        datasets: [{name: a, path: .}]
        axes: {fail: ["no", "raise"]}
    """)
    first = run_experiment(spec, tmp_path / "out", workers=0)
    assert first.ok == ["a__fail=no"] and list(first.failed) == ["a__fail=raise"]
    with pytest.raises(ConfigError, match="--resume"):
        run_experiment(spec, tmp_path / "out", workers=0)
    again = run_experiment(spec, tmp_path / "out", workers=0, resume=True)
    assert again.skipped == ["a__fail=no"] and list(again.failed) == ["a__fail=raise"]


def test_resume_refuses_a_folder_made_by_other_parameters(tmp_path):
    spec = spec_from(tmp_path, "task: toy\ndatasets: [{name: a, path: .}]\naxes: {seed: [1]}\n")
    run_experiment(spec, tmp_path / "out", workers=0)
    other = spec_from(tmp_path, "task: toy\ndatasets: [{name: a, path: .}]\naxes: {seed: [1]}\n"
                      "fixed: {noise_m: 1.0}\n", "other.yaml")
    with pytest.raises(ConfigError, match="other parameters"):
        run_experiment(other, tmp_path / "out", workers=0, resume=True)


def test_external_scheduler_is_used(tmp_path):
    from distributed import Client, LocalCluster

    spec = spec_from(tmp_path, "task: toy\ndatasets: [{name: a, path: .}]\naxes: {seed: [1, 2]}\n")
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                      dashboard_address=None, resources={"geovo-run": 1}) as cluster:
        outcome = run_experiment(spec, tmp_path / "out", scheduler=cluster.scheduler_address)
        with Client(cluster) as client:
            worker_pids = set(client.run(os.getpid).values())
    assert sorted(outcome.ok) == ["a__seed=1", "a__seed=2"]
    pids = {json.loads(f.read_text())["pid"] for f in (tmp_path / "out").glob("*/result.json")}
    assert pids <= worker_pids


def test_external_scheduler_without_the_worker_resource_is_one_clear_error(tmp_path,
                                                                          monkeypatch):
    from distributed import LocalCluster

    import geovo.experiment.runner as runner

    monkeypatch.setattr(runner, "WORKER_WAIT_S", 1.0)
    spec = spec_from(tmp_path, "task: toy\ndatasets: [{name: a, path: .}]\naxes: {seed: [1]}\n")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        with pytest.raises(ConfigError, match="--resources geovo-run=1") as err:
            run_experiment(spec, tmp_path / "out", scheduler=cluster.scheduler_address)
    assert "1 worker(s), none with it" in str(err.value)


def test_real_vo_grid_on_dask_equals_serial(tmp_path, kitti06):
    """The VO itself is deterministic across processes: same scores serial and on 2 workers."""
    spec = spec_from(tmp_path, f"""
        task: vo
        datasets: [{{name: k06, path: {kitti06}}}]
        axes: {{disparity_floor_px: [1.0, 0.01]}}
        fixed: {{frame_step: 3, max_frames: 6}}
        evaluation: {{gps: false}}
    """)
    run_experiment(spec, tmp_path / "serial", workers=0)
    run_experiment(spec, tmp_path / "dask", workers=2)
    a, b = results(tmp_path / "serial"), results(tmp_path / "dask")
    assert len(a) == 2 and a.keys() == b.keys()
    for name in a:
        scores_a = {k: v for k, v in a[name].items() if "_ms" not in k}  # timings differ
        scores_b = {k: v for k, v in b[name].items() if "_ms" not in k}
        assert scores_a == scores_b
        assert "gt.ape_se3_rmse_m" in scores_a and "gt.ape_origin_rmse_m" in scores_a
