"""Issue 9, class 7: outputs never collide, never mix, honour the umask, are checked first."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from geovo.calib.calibfile import write_calibration
from geovo.commands.rectify import unique_output_names
from geovo.errors import ConfigError, DataError
from geovo.io.atomic import (
    MANIFEST,
    atomic_write_text,
    check_out_dir,
    check_out_file,
    json_text,
    replace_dir,
)
from geovo.io.poses import write_kitti_poses
from geovo.types import Trajectory
from test_datasets_kitti_odometry import make_kitti


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_files_honour_umask(tmp_path: Path, umask022):
    from test_datasets_plain import rig

    atomic_write_text(tmp_path / "metrics.json", "{}\n")
    write_calibration(tmp_path / "calib.yaml", rig())
    write_kitti_poses(tmp_path / "poses.txt", Trajectory(np.eye(4)[None]))
    with replace_dir(tmp_path / "run") as d:
        atomic_write_text(d / "report.html", "<p>x</p>")
    for p in ("metrics.json", "calib.yaml", "poses.txt", "run/report.html", "run/" + MANIFEST):
        assert _mode(tmp_path / p) == 0o644, p
    assert _mode(tmp_path / "run") == 0o755


def test_umask_077_gives_private_files(tmp_path: Path):
    old = os.umask(0o077)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "a.txt") == 0o600


def test_json_never_holds_nan(tmp_path: Path):
    text = json_text({"a": float("nan"), "b": [np.float64("inf"), 1.5], "c": np.int64(3)})
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": 3}
    assert "NaN" not in text and "Infinity" not in text


def test_replace_dir_never_mixes_two_runs(tmp_path: Path):
    out = tmp_path / "run"
    with replace_dir(out) as d:
        atomic_write_text(d / "poses.txt", "old\n")
        atomic_write_text(d / "summary.json", "{}\n")
    # A rerun that fails half-way leaves the first run whole, and no temporary folder.
    with pytest.raises(KeyboardInterrupt), replace_dir(out) as d:
        atomic_write_text(d / "poses.txt", "new\n")
        raise KeyboardInterrupt
    assert (out / "poses.txt").read_text() == "old\n" and (out / "summary.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    # A finished rerun replaces the whole folder: nothing of the old run stays beside it.
    with replace_dir(out) as d:
        atomic_write_text(d / "poses.txt", "new\n")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "poses.txt"]
    assert json.loads((out / MANIFEST).read_text())["files"] == ["poses.txt"]


def test_check_out_dir_refuses_before_work(tmp_path: Path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(ConfigError, match="not a folder"):
        check_out_dir(f)
    with pytest.raises(ConfigError, match="is a file"):
        check_out_dir(f / "sub")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("x")
    with pytest.raises(ConfigError, match="thesis.tex"):
        check_out_dir(mine, ("poses_kitti.txt",))
    check_out_dir(mine)  # without own_files only the path kind is checked
    with pytest.raises(ConfigError, match="is a folder"):
        check_out_file(mine)


def test_run_out_file_fails_before_vo(tmp_path: Path, monkeypatch, capsys):
    from geovo import cli
    from geovo.vo import pipeline

    root = make_kitti(tmp_path / "k")
    out = tmp_path / "out.txt"
    out.write_text("mine")
    monkeypatch.setattr(pipeline, "run_vo", lambda *a, **k: pytest.fail("VO ran"))
    monkeypatch.setattr("sys.argv", ["geovo", "run", str(root), "--out", str(out)])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    assert ex.value.code == 1
    assert "not a folder" in capsys.readouterr().err
    assert out.read_text() == "mine"


def test_rectify_refuses_two_inputs_with_one_output_name(tmp_path: Path):
    from geovo.calib.calibrate import find_pairs

    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for name in ("a.png", "a.jpg"):
            (tmp_path / side / name).write_bytes(b"")
    with pytest.raises(DataError, match="a.png") as err:
        unique_output_names(find_pairs(tmp_path))
    assert "rename" in str(err.value)


def test_run_folder_from_before_manifests_is_still_replaced(tmp_path: Path):
    from geovo.vo.pipeline import RUN_FILES

    old = tmp_path / "run"
    old.mkdir()
    (old / "summary.json").write_text("{}")
    check_out_dir(old, RUN_FILES)  # only names a run writes: ours to replace
    (old / "notes.md").write_text("mine")
    with pytest.raises(ConfigError, match="notes.md"):
        check_out_dir(old, RUN_FILES)
