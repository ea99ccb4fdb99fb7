"""Issue 21, classes 1, 3 and 7: a command owns its output folder through its manifest.

It replaces only a folder it wrote itself, refuses one that holds another command's
output, a dataset or one of its inputs (one line naming the owner or the input), leaves
the previous folder whole when it is interrupted, and saves absolute input paths so
`georef --from` works from any directory. Every refusal is checked by its words and by
the checksums of what was there before.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from geovo import cli
from geovo.io.atomic import MANIFEST, atomic_write_text, check_out_dir, replace_dir
from test_datasets_kitti_odometry import make_kitti


def checksums(folder: Path) -> dict[str, str]:
    return {str(f.relative_to(folder)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.rglob("*")) if f.is_file()}


def geovo(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """Run the CLI in-process as the console script does: (exit code, stdout, stderr)."""
    monkeypatch.setattr("sys.argv", ["geovo", *map(str, args)])
    code = 0
    try:
        cli.main()
    except SystemExit as ex:
        code = int(ex.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def fer(fer_bumble: Path, tmp_path: Path) -> dict[str, Path]:
    """fer-bumble's libviso2 poses, frame times and GPX, copied so relative paths work."""
    d = tmp_path / "inputs"
    d.mkdir()
    for name in ("gps_track.gpx", "frame_times.txt"):
        shutil.copy(fer_bumble / name, d / name)
    shutil.copy(fer_bumble / "vo" / "libviso2_lcd_corrected.txt", d / "poses.txt")
    return {"poses": d / "poses.txt", "gps": d / "gps_track.gpx",
            "times": d / "frame_times.txt"}


def evaluate_args(fer: dict[str, Path], out: Path) -> list[str]:
    return ["evaluate", "--poses", fer["poses"], "--gps", fer["gps"], "--frame-times",
            fer["times"], "--frame-step", "3", "--align", "first-n", "--out", out]


def fake_output(folder: Path, command: str, files: dict[str, str]) -> Path:
    with replace_dir(folder, command) as tmp:
        for name, text in files.items():
            atomic_write_text(tmp / name, text)
    return folder


def test_a_folder_of_another_command_is_refused_naming_its_owner(tmp_path: Path):
    run = fake_output(tmp_path / "run", "geovo run", {"summary.json": "{}",
                                                      "config.json": "{}"})
    before = checksums(run)
    from geovo.commands.evaluate import check_out_dir as evaluate_check
    from geovo.errors import ConfigError

    with pytest.raises(ConfigError, match=r"holds the output of `geovo run`.*`geovo evaluate` "
                       r"only replaces a folder it wrote itself"):
        evaluate_check(run)
    with pytest.raises(ConfigError, match="holds the output of `geovo run`"):
        check_out_dir(run, ("frames_georef.csv",), "geovo georef")
    check_out_dir(run, ("summary.json", "config.json"), "geovo run")  # its own: fine
    assert checksums(run) == before


def test_a_file_dropped_into_an_owned_folder_is_not_replaced(tmp_path: Path):
    from geovo.errors import ConfigError

    run = fake_output(tmp_path / "run", "geovo run", {"summary.json": "{}"})
    (run / "notes.md").write_text("mine")
    with pytest.raises(ConfigError, match=r"notes.md is not among the files `geovo run` wrote"):
        check_out_dir(run, ("summary.json", "notes.md"), "geovo run")


def test_a_dataset_without_manifest_is_never_ours(tmp_path: Path):
    """A plain dataset has only names rectify/extract/simulate write themselves: still not
    theirs to replace."""
    from geovo.commands.simulate import DRIVE_FILES
    from geovo.errors import ConfigError

    data = tmp_path / "data"
    (data / "left").mkdir(parents=True)
    (data / "right").mkdir()
    (data / "frame_times.txt").write_text("0\n")
    with pytest.raises(ConfigError, match=r"folder holds other files \(frame_times.txt"):
        check_out_dir(data, DRIVE_FILES, "geovo simulate drive")


def test_a_broken_manifest_leaves_the_folder_alone(tmp_path: Path):
    from geovo.errors import DataError

    d = tmp_path / "d"
    d.mkdir()
    (d / MANIFEST).write_text("{not json")
    with pytest.raises(DataError, match="manifest.json: not readable JSON.*left alone"):
        check_out_dir(d, ("summary.json",), "geovo run")


def test_run_into_its_own_dataset_is_refused(tmp_path: Path, monkeypatch, capsys):
    root = make_kitti(tmp_path / "k")
    before = checksums(root)
    code, _, err = geovo(monkeypatch, capsys, "run", root, "--out", root)
    assert code == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "holds the input" in err and "(DATASET)" in err
    assert checksums(root) == before
    # and a folder above the dataset, which would delete it too
    code, _, err = geovo(monkeypatch, capsys, "run", root, "--out", tmp_path)
    assert code == 1 and "holds the input" in err
    assert checksums(root) == before


def test_run_into_a_simulated_drive_is_refused(tmp_path: Path, monkeypatch, capsys):
    root = make_kitti(tmp_path / "k")
    drive = fake_output(tmp_path / "drive", "geovo simulate drive",
                        {"truth.json": '{"offset_s": 3.1}', "gps.gpx": "<gpx/>"})
    before = checksums(drive)
    code, _, err = geovo(monkeypatch, capsys, "run", root, "--out", drive)
    assert code == 1
    assert "holds the output of `geovo simulate drive`" in err
    assert checksums(drive) == before


def test_run_evaluate_run_keeps_each_folder_whole(fer, tmp_path: Path, monkeypatch, capsys):
    """run -> evaluate into the run folder (refused) -> evaluate elsewhere -> georef into the
    evaluation folder (refused) -> evaluate again into its own folder (replaced whole)."""
    root = make_kitti(tmp_path / "k")
    run = tmp_path / "run"
    code, _, err = geovo(monkeypatch, capsys, "run", root, "--out", run)
    assert code == 0, err
    run_sums = checksums(run)
    code, _, err = geovo(monkeypatch, capsys, *evaluate_args(fer, run))
    assert code == 1 and "holds the output of `geovo run`" in err
    assert checksums(run) == run_sums
    ev = tmp_path / "ev"
    code, _, err = geovo(monkeypatch, capsys, *evaluate_args(fer, ev))
    assert code == 0, err
    manifest = json.loads((ev / MANIFEST).read_text())
    assert manifest["command"] == "geovo evaluate"
    assert manifest["inputs"]["--poses"] == str(fer["poses"].resolve())
    assert {"metrics.json", "report.html", "frames_georef.csv"} <= set(manifest["files"])
    ev_sums = checksums(ev)
    offset_s = json.loads((ev / "metrics.json").read_text())["offset_s"]
    code, _, err = geovo(monkeypatch, capsys, "georef", "--from", ev, "--out", ev)
    assert code == 1 and "holds the input" in err  # --from is inside --out
    code, _, err = geovo(monkeypatch, capsys, "georef", "--from", ev, "--out", tmp_path / "g")
    assert code == 0, err
    g_sums = checksums(tmp_path / "g")
    code, _, err = geovo(monkeypatch, capsys, *evaluate_args(fer, tmp_path / "g"))
    assert code == 1 and "holds the output of `geovo georef`" in err
    assert checksums(tmp_path / "g") == g_sums
    assert checksums(ev) == ev_sums
    # the same command again: the folder is replaced whole, the numbers are the same
    code, _, err = geovo(monkeypatch, capsys, *evaluate_args(fer, ev))
    assert code == 0, err
    assert set(checksums(ev)) == set(ev_sums)  # the same files, none left over
    assert json.loads((ev / "metrics.json").read_text())["offset_s"] == offset_s


def test_interrupted_evaluate_leaves_the_previous_folder(fer, tmp_path: Path, monkeypatch,
                                                         capfd):
    """(capfd: `geovo: interrupted` goes straight to fd 2.)"""
    capsys = capfd
    from geovo.report import evaluation_output

    ev = tmp_path / "ev"
    code, _, err = geovo(monkeypatch, capsys, *evaluate_args(fer, ev))
    assert code == 0, err
    before = checksums(ev)
    real = evaluation_output.atomic_write_text

    def write_then_ctrl_c(path, text, *a, **k):
        real(path, text, *a, **k)
        if Path(path).name == "intervals.csv":  # metrics.json is already written
            raise KeyboardInterrupt

    monkeypatch.setattr(evaluation_output, "atomic_write_text", write_then_ctrl_c)
    code, _, err = geovo(monkeypatch, capsys, *evaluate_args(fer, ev))
    assert code == 130 and err.strip() == "geovo: interrupted"
    assert checksums(ev) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ev", "inputs"]  # no .tmp left


def test_georef_from_works_from_another_directory(fer, tmp_path: Path, monkeypatch, capsys):
    """config.json keeps absolute input paths: relative inputs given in one directory are
    found from another."""
    monkeypatch.chdir(fer["poses"].parent)
    ev = tmp_path / "ev"
    code, _, err = geovo(monkeypatch, capsys, "evaluate", "--poses", "poses.txt", "--gps",
                         "gps_track.gpx", "--frame-times", "frame_times.txt", "--frame-step",
                         "3", "--out", ev)
    assert code == 0, err
    inputs = json.loads((ev / "config.json").read_text())["inputs"]
    assert inputs["poses"] == str(fer["poses"].resolve())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    code, out, err = geovo(monkeypatch, capsys, "georef", "--from", ev, "--out", "g")
    assert code == 0, err
    assert (elsewhere / "g" / "frames_georef.csv").is_file()
