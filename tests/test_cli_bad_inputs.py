"""Issue 9: table-driven bad inputs across the commands, run in-process through geovo.cli.main.

Every case must exit 1 (bad input) or 2 (usage), print exactly one line on stderr that
contains the case's words (what was wrong, and where), never a traceback, and leave every
input file byte for byte as it was (checksums). The words make sure a case fails for the
reason it was written for (issue 20: two NaN-calibration cases failed on a YAML syntax
error instead, and the table could not tell).
"""

from __future__ import annotations

import codecs
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from geovo import cli
from reader_samples import CALIB_TXT, CSV, EXPERIMENT, GPX, KITTI_POSES, TIMES, TUM_POSES
from test_bumblebee_raw import encode_word, write_raw
from test_datasets_kitti_odometry import make_kitti
from test_datasets_plain import make_plain


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> Path:
    """A workspace of valid and broken inputs (never written to by a case)."""
    w = tmp_path_factory.mktemp("ws")
    make_kitti(w / "kitti")
    same = make_kitti(w / "same")
    shutil.rmtree(same / "image_1")
    shutil.copytree(same / "image_0", same / "image_1")
    nan = make_kitti(w / "nancx")
    (nan / "calib.txt").write_text(CALIB_TXT.replace("1.500000e+01", "nan", 1))
    dup = make_kitti(w / "duptimes")
    (dup / "times.txt").write_text("0.0\n0.1\n0.1\n")
    bom = make_kitti(w / "bomcalib")
    (bom / "calib.txt").write_bytes(codecs.BOM_UTF8 + b"P0: nan\n")
    make_plain(w / "plain")
    (w / "poses.txt").write_text(KITTI_POSES)
    (w / "tum.txt").write_text(TUM_POSES)
    (w / "times.txt").write_text(TIMES)
    (w / "gps.gpx").write_text(GPX)
    (w / "gps.csv").write_text(CSV)
    (w / "exp.yaml").write_text(EXPERIMENT)
    (w / "bad.yaml").write_text("name: [unclosed\n")
    (w / "list.yaml").write_text("- 1\n- 2\n")
    (w / "nan_poses.txt").write_text(KITTI_POSES.replace("1.000000e+00", "nan", 1))
    (w / "short_poses.txt").write_text("1 2 3\n")
    (w / "empty.txt").write_text("")
    (w / "binary.bin").write_bytes(bytes(range(256)))
    (w / "utf16_nobom.txt").write_bytes(TIMES.encode("utf-16-le"))
    # a NaN principal point in K1, written by the YAML library so the file stays valid YAML
    # (a hand-made `.nan #...` inside a flow mapping commented out the rest of it)
    calib = yaml.safe_load((w / "plain" / "calib.yaml").read_text())
    calib["K1"][0][2] = float("nan")
    (w / "calib.yaml").write_text(yaml.safe_dump(calib, sort_keys=False))
    assert np.isnan(yaml.safe_load((w / "calib.yaml").read_text())["K1"][0][2])
    raw = w / "raw_dup"
    raw.mkdir()
    img = np.zeros((4, 4), np.uint8)
    for k, word in enumerate([encode_word(1, 0, 0), encode_word(1, 0, 0)]):
        write_raw(raw / f"f{k}.pgm", img, img, word)
    (w / "raw_empty").mkdir()
    res = w / "exp_bad"
    (res / "r1").mkdir(parents=True)
    (res / "r1" / "run.json").write_text("[1, 2]")
    (res / "r1" / "result.json").write_text('"just a string"')
    (w / "a_file").write_text("not a folder")
    (w / "sim.yaml").write_text("motion: {duration_s: nan}\n")
    (w / "names").mkdir()
    for side in ("left", "right"):
        (w / "names" / side).mkdir()
        for n in ("a.png", "a.jpg"):
            shutil.copy(w / "kitti" / "image_0" / "000000.png", w / "names" / side / n)
    return w


# (id, argv with {w} = workspace and {o} = a fresh output folder, exit code, the words the
# one stderr line must contain: the file or option and what was wrong with it)
CASES = [
    # extract
    ("extract-missing-dir", "extract {w}/nope --out {o}",
     1, ("nope", "raw frame folder not found")),
    ("extract-empty-dir", "extract {w}/raw_empty --out {o}", 1, ("raw_empty", "no raw frames")),
    ("extract-dup-stamps", "extract {w}/raw_dup --out {o}",
     1, ("f1.pgm", "same camera stamp as f0.pgm")),
    ("extract-out-is-file", "extract {w}/raw_dup --out {w}/a_file",
     1, ("--out", "a_file", "not a folder")),
    ("extract-no-out", "extract {w}/raw_dup", 2, ("Missing option '--out'",)),
    ("extract-bad-calib", "extract {w}/raw_dup --out {o} --calib {w}/bad.yaml",
     1, ("bad.yaml", "not a readable YAML/JSON calibration file")),
    # calibrate
    ("calibrate-square-nan", "calibrate {w}/kitti --square nan --out {o}/c.yaml",
     1, ("--square", "positive finite", "got nan")),
    ("calibrate-square-neg", "calibrate {w}/kitti --square=-2 --out {o}/c.yaml",
     1, ("--square", "positive finite", "got -2.0")),
    ("calibrate-board-huge", "calibrate {w}/kitti --board 99999999999x6 --out {o}/c.yaml",
     1, ("--board", "each from 2 to 200", "99999999999x6")),
    ("calibrate-board-text", "calibrate {w}/kitti --board nine --out {o}/c.yaml",
     1, ("--board", "COLSxROWS", "'nine'")),
    ("calibrate-alpha-5", "calibrate {w}/kitti --alpha 5 --out {o}/c.yaml",
     1, ("--alpha", "[0, 1]", "got 5.0")),
    ("calibrate-square-text", "calibrate {w}/kitti --square abc",
     2, ("'--square'", "valid number")),
    ("calibrate-out-is-dir", "calibrate {w}/kitti --out {w}/kitti",
     1, ("--out", "kitti", "expected a .yaml, .yml or .json file name")),
    ("calibrate-no-input", "calibrate --out {o}/c.yaml", 1, ("give IMAGES_DIR", "--compare")),
    ("calibrate-compare-nan", "calibrate --compare {w}/calib.yaml {w}/plain/calib.yaml",
     1, ("calib.yaml", "'K1'", "non-finite")),
    ("calibrate-compare-missing", "calibrate --compare {w}/nope.yaml {w}/plain/calib.yaml",
     1, ("nope.yaml", "calibration file not found")),
    # rectify
    ("rectify-same-name", "rectify {w}/names --calib {w}/plain/calib.yaml --out {o}",
     1, ("a.png", "a.jpg", "rename one")),
    ("rectify-nan-calib", "rectify {w}/names --calib {w}/calib.yaml --out {o}",
     1, ("calib.yaml", "'K1'", "non-finite")),
    ("rectify-out-is-file", "rectify {w}/names --calib {w}/plain/calib.yaml --out {w}/a_file",
     1, ("--out", "a_file", "not a folder")),
    ("rectify-no-calib", "rectify {w}/names --out {o}", 2, ("Missing option '--calib'",)),
    # run
    ("run-missing-dataset", "run {w}/nope --out {o}", 1, ("nope", "dataset folder not found")),
    ("run-out-is-file", "run {w}/kitti --out {w}/a_file", 1, ("--out", "a_file", "not a folder")),
    ("run-identical-lr", "run {w}/same --out {o}",
     1, ("frame 0", "left and right images are identical")),
    ("run-nan-cx", "run {w}/nancx --out {o}", 1, ("nancx/calib.txt", "P0: NaN or inf")),
    ("run-dup-times", "run {w}/duptimes --out {o}",
     1, ("duptimes/times.txt", "frame 2", "duplicates frame 1")),
    ("run-bom-nan-calib", "run {w}/bomcalib --out {o}",
     1, ("bomcalib/calib.txt:1", "P0: NaN or inf")),
    ("run-bad-config", "run {w}/kitti --out {o} --config {w}/bad.yaml",
     1, ("bad.yaml", "not valid yaml")),
    ("run-list-config", "run {w}/kitti --out {o} --config {w}/list.yaml",
     1, ("list.yaml", "mapping of VO settings", "found list")),
    ("run-frame-step-text", "run {w}/kitti --frame-step two",
     2, ("'--frame-step'", "valid integer")),
    ("run-frontend-bad", "run {w}/kitti --frontend sift", 2, ("'--frontend'", "'sift'")),
    ("run-out-holds-user-files", "run {w}/kitti --out {w}/plain",
     1, ("--out", "plain", "holds other files", "manifest.json")),
    # evaluate (only cases that hold on this branch; i9a owns the rest)
    ("evaluate-missing-gps", "evaluate --poses {w}/poses.txt --gps {w}/nope.gpx --frame-times "
     "{w}/times.txt --out {o}",
     1, ("--gps", "nope.gpx", "file not found")),
    ("evaluate-nan-poses", "evaluate --poses {w}/nan_poses.txt --gps {w}/gps.gpx --frame-times "
     "{w}/times.txt --out {o}",
     1, ("nan_poses.txt", "line 1", "NaN or inf")),
    ("evaluate-short-poses", "evaluate --poses {w}/short_poses.txt --gps {w}/gps.gpx "
     "--frame-times {w}/times.txt --out {o}",
     1, ("short_poses.txt", "line 1", "expected 12 numbers (KITTI) or 8 (TUM), found 3")),
    ("evaluate-empty-times", "evaluate --poses {w}/poses.txt --gps {w}/gps.gpx --frame-times "
     "{w}/empty.txt --out {o}",
     1, ("empty.txt", "no data lines")),
    ("evaluate-utf16-nobom-times", "evaluate --poses {w}/poses.txt --gps {w}/gps.gpx "
     "--frame-times {w}/utf16_nobom.txt --out {o}",
     1, ("utf16_nobom.txt", "UTF-16 without a byte-order mark")),
    ("evaluate-binary-gps", "evaluate --poses {w}/poses.txt --gps {w}/binary.bin --frame-times "
     "{w}/times.txt --out {o}",
     1, ("binary.bin", "not UTF-8 text")),
    ("evaluate-no-gps", "evaluate --poses {w}/poses.txt", 2, ("Missing option '--gps'",)),
    ("evaluate-bad-align", "evaluate --poses {w}/poses.txt --gps {w}/gps.gpx --align foo",
     2, ("'--align'", "'foo'")),
    # compare
    ("compare-missing-poses", "compare {w}/nope.txt --gps {w}/gps.gpx --out {o}",
     1, ("--poses", "nope.txt", "file not found")),
    ("compare-no-gps", "compare {w}/poses.txt", 2, ("Missing option '--gps'",)),
    # experiment
    ("experiment-missing", "experiment {w}/nope.yaml --out {o}",
     1, ("nope.yaml", "experiment YAML file not found")),
    ("experiment-bad-yaml", "experiment {w}/bad.yaml --out {o}",
     1, ("bad.yaml:2", "not valid YAML")),
    ("experiment-list-yaml", "experiment {w}/list.yaml --out {o}",
     1, ("list.yaml", "expected a mapping at the top level, found list")),
    ("experiment-binary", "experiment {w}/binary.bin --out {o}",
     1, ("binary.bin", "not UTF-8 or UTF-16 text")),
    ("experiment-out-is-file", "experiment {w}/exp.yaml --out {w}/a_file --workers 0",
     1, ("--out", "a_file", "not a folder")),
    # report
    ("report-missing", "report {w}/nope", 1, ("nope", "not a folder")),
    ("report-not-experiment", "report {w}/kitti --no-map", 1, ("kitti", "no run folders")),
    ("report-wrong-shape-only", "report {w}/exp_bad --no-map",
     1, ("exp_bad", "1 skipped", "r1", "expected a JSON object")),
    # simulate
    ("simulate-drive-nan", "simulate drive --out {o} --config {w}/sim.yaml",
     1, ("motion.duration_s",)),
    ("simulate-drive-out-file", "simulate drive --out {w}/a_file",
     1, ("--out", "a_file", "not a folder")),
    ("simulate-drive-out-user-folder", "simulate drive --out {w}/kitti",
     1, ("--out", "kitti", "holds other files")),
    ("simulate-drive-bad-config", "simulate drive --out {o} --config {w}/bad.yaml",
     1, ("bad.yaml:2", "not a readable YAML/JSON file")),
    ("simulate-study-seeds-text", "simulate baseline-study --seeds many",
     2, ("'--seeds'", "valid integer")),
    ("simulate-study-out-file", "simulate baseline-study --out {w}/a_file",
     1, ("--out", "a_file", "not a folder")),
    ("unknown-command", "frobnicate", 2, ("No such command 'frobnicate'",)),
]


def _checksums(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_enough_cases():
    assert len(CASES) >= 40


def test_every_case_names_its_words():
    assert all(len(c) == 4 and c[3] and all(isinstance(w, str) and w for w in c[3])
               for c in CASES)


@pytest.mark.parametrize(("argv", "code", "words"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_input(ws: Path, tmp_path: Path, monkeypatch, capsys, argv: str, code: int,
                   words: tuple[str, ...]):
    before = _checksums(ws)
    args = argv.format(w=ws, o=tmp_path / "out").split()
    monkeypatch.setattr("sys.argv", ["geovo", *args])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert ex.value.code == code, err
    for word in words:
        assert word in err, (word, err)
    assert _checksums(ws) == before
    assert not (tmp_path / "out").exists() or code == 2
