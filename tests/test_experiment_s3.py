"""Experiments on object storage: a local S3 server (moto), a toy grid and a real VO grid.

Everything (run folders, result.json, resume state, the report) goes through
fsspec/s3fs to s3://<bucket>/...; only 127.0.0.1 is contacted.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from tests.s3server import s3_server

from geovo.experiment.runner import run_experiment
from geovo.experiment.spec import load_experiment
from geovo.io.store import Store

TOY = """
    name: toy
    task: toy
    datasets: [{name: a, path: .}]
    axes: {scale_error: [0.0, 0.05], seed: [1, 2]}
    fixed: {n_poses: 30}
"""


@pytest.fixture(scope="module")
def bucket():
    with s3_server() as name:
        yield name


def spec_from(tmp_path, text, name="exp.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return load_experiment(p)


def metrics(store: Store) -> dict[str, dict]:
    out = {}
    for d in store.subdirs():
        if store.exists(f"{d}/result.json"):
            r = json.loads(store.read_text(f"{d}/result.json"))
            out[r["name"]] = {k: v for k, v in r["metrics"].items() if "_ms" not in k}
    return out


def test_store_writes_atomically_and_leaves_no_temporary_keys(bucket):
    s = Store(f"s3://{bucket}/atomic")
    s.write_text("a/b.json", "{}")
    s.write_text("a/b.json", '{"x": 1}')  # replaced in one piece
    assert s.read_text("a/b.json") == '{"x": 1}'
    assert s.files() == ["a/b.json"] and s.subdirs() == ["a"]
    s.remove("a/b.json")
    s.remove("a/b.json")  # missing is fine
    assert not s.exists("a/b.json")


def test_toy_grid_on_s3_equals_local_resumes_and_reports(tmp_path, bucket):
    spec = spec_from(tmp_path, TOY)
    url = f"s3://{bucket}/toy"
    local = run_experiment(spec, tmp_path / "local", workers=0)
    remote = run_experiment(spec, url, workers=2)
    assert len(remote.ok) == 4 and not remote.failed
    store = Store(url)
    assert metrics(store) == metrics(Store(tmp_path / "local")) and len(local.ok) == 4
    assert not [k for k in store.files() if k.endswith(".tmp")]
    name = "a__scale_error=0.05__seed=2"
    assert {"run.json", "result.json", "track_estimate.csv"} <= set(store.listdir(name))
    # resume: nothing repeated; a removed result is the only run done again
    again = run_experiment(spec, url, workers=0, resume=True)
    assert len(again.skipped) == 4 and not again.ok
    store.remove(f"{name}/result.json")
    third = run_experiment(spec, url, workers=0, resume=True)
    assert third.ok == [name] and len(third.skipped) == 3
    with pytest.raises(Exception, match="--resume"):
        run_experiment(spec, url, workers=0)
    # the report, through the CLI as a user runs it (the server is found via AWS_* env)
    r = subprocess.run([sys.executable, "-m", "geovo", "report", url], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    html = store.read_text("report.html")
    assert "Dataset a" in html and "scale_error=0.05" in html
    csv_lines = store.read_text("summary.csv").splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("run,dataset,status")
    assert store.exists("map_a.html")


def test_experiment_cli_on_s3_and_bad_url_is_one_line(tmp_path, bucket):
    exp = tmp_path / "e.yaml"
    exp.write_text(textwrap.dedent(TOY), encoding="utf-8")
    url = f"s3://{bucket}/cli"
    r = subprocess.run([sys.executable, "-m", "geovo", "experiment", str(exp), "--out", url,
                        "--workers", "0"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert len(metrics(Store(url))) == 4
    r = subprocess.run([sys.executable, "-m", "geovo", "report", "nosuchproto://x/y"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("geovo: error: nosuchproto://x/y")


def test_real_vo_grid_on_s3_equals_local(tmp_path, bucket, kitti06):
    spec = spec_from(tmp_path, f"""
        task: vo
        datasets: [{{name: k06, path: {kitti06}}}]
        axes: {{disparity_floor_px: [1.0, 0.01]}}
        fixed: {{frame_step: 3, max_frames: 6}}
        evaluation: {{gps: false}}
    """)
    url = f"s3://{bucket}/vo"
    run_experiment(spec, tmp_path / "local", workers=0)
    out = run_experiment(spec, url, workers=0)
    assert len(out.ok) == 2 and not out.failed
    a, b = metrics(Store(tmp_path / "local")), metrics(Store(url))
    assert a == b and all("gt.ape_se3_rmse_m" in m for m in b.values())
    assert Store(url).exists("k06__disparity_floor_px=0.01/vo/poses_kitti.txt")


def test_synthetic_drive_on_s3_renders_in_chunks_and_localises(tmp_path, bucket, monkeypatch):
    """Chunks uploaded to S3 equal generate_drive's files; a run gets a local copy of them."""
    from geovo.experiment.datasets import (
        MARKER,
        SerialMap,
        drive_config,
        localise_dataset,
        prepare_synthetic,
    )
    from geovo.experiment.spec import DatasetSpec
    from geovo.sim.drive import generate_drive

    ds = DatasetSpec(name="sim", synthetic={"seed": 4, "motion": {"duration_s": 0.2,
                                                                  "length_m": None}})
    ref = tmp_path / "ref"
    generate_drive(ref, drive_config(ds))
    url = f"s3://{bucket}/synthetic/_datasets/sim"
    cache = tmp_path / "cache"
    monkeypatch.setenv("GEOVO_CACHE", str(cache))
    ready = prepare_synthetic(ds, url, SerialMap(), chunk_frames=2)
    assert ready.path == url and ready.gps == f"{url}/gps.gpx"
    store = Store(url)
    assert store.exists(MARKER)
    names = sorted(str(p.relative_to(ref)) for p in ref.rglob("*") if p.is_file())
    for n in names:
        assert store.read_bytes(n) == (ref / n).read_bytes(), n
    local = localise_dataset(ready)
    assert local.path.startswith(str(cache)) and local.gps.endswith("gps.gpx")
    for n in names:
        assert (Path(local.path) / n).read_bytes() == (ref / n).read_bytes(), n
    assert localise_dataset(ready).path == local.path  # cached: copied once
