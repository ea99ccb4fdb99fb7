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
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from geovo import cli
from geovo.io.atomic import atomic_write_text, replace_dir
from geovo.io.bag_write import BagWriter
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
    _used_folders(w)
    _bags(w)
    _gps_files(w)
    return w


def _owned(folder: Path, command: str, files: dict[str, str], inputs=None) -> None:
    """A folder as `command` leaves it: its files and a manifest.json naming it, written by
    the same replace_dir the commands use (cheaper than running them, same ownership)."""
    with replace_dir(folder, command, inputs) as tmp:
        for name, text in files.items():
            atomic_write_text(tmp / name, text)


def _used_folders(w: Path) -> None:
    """Issue 21: outputs of other commands, for reruns into used folders. A case that is
    refused must leave them byte for byte (the workspace checksums cover them)."""
    u = w / "used"
    inputs = {"poses": str(w / "poses.txt"), "gps": str(w / "gps.gpx"),
              "frame_times": str(w / "times.txt")}
    _owned(u / "run", "geovo run", {"summary.json": "{}\n", "config.json": "{}\n",
                                   "poses_kitti.txt": KITTI_POSES, "frames.csv": "i\n"},
           {"DATASET": w / "kitti"})
    # an evaluate folder georef/fuse --from can read: config.json and metrics.json as
    # evaluate writes them (inputs, settings, offset)
    _owned(u / "ev", "geovo evaluate",
           {"config.json": json.dumps({"inputs": inputs, "evaluate": {"frame_step": 1}}),
            "metrics.json": json.dumps({"offset_s": 0.05}), "report.html": "<html/>\n",
            "frames_georef.csv": "frame\n"},
           {"--poses": inputs["poses"], "--gps": inputs["gps"]})
    _owned(u / "georef", "geovo georef", {"georef.json": "{}\n", "map.html": "<html/>\n"})
    _owned(u / "fuse", "geovo fuse", {"fused_poses.txt": TUM_POSES, "metrics.json": "{}\n"})
    _owned(u / "drive", "geovo simulate drive",
           {"truth.json": '{"offset_s": 3.1}\n', "gps.gpx": GPX, "frame_times.txt": TIMES})
    _owned(u / "exp", "geovo experiment", {"experiment.json": "{}\n"})
    _owned(u / "run_stray", "geovo run", {"summary.json": "{}\n"})
    (u / "run_stray" / "notes.md").write_text("my notes, not geovo's\n")


def _bags(w: Path) -> None:
    """A tiny NavSatFix bag in each ROS 2 storage, files that only look like bags by name,
    truncated storage files and broken metadata.yaml."""
    for form in ("mcap", "sqlite3"):
        with BagWriter(w / f"fix_{form}", form) as wr:
            for i in range(5):
                wr.add_navsatfix("/fix", T0_NS + i * 10**9, 45.0 + 1e-5 * i, 16.0, 100.0)
        storage = next(p for p in (w / f"fix_{form}").iterdir() if p.suffix in (".mcap", ".db3"))
        data = storage.read_bytes()
        (w / f"cut{storage.suffix}").write_bytes(data[: len(data) // 2])  # killed half-way
    for ext in ("bag", "mcap", "db3"):
        (w / f"text.{ext}").write_text("lat,lon\n45,16\n")
    for name, text in (("meta_syntax", "rosbag2_bagfile_information: [\n  version: 5\n"),
                       ("meta_shape", "just a string\n")):
        shutil.copytree(w / "fix_sqlite3", w / name)
        (w / name / "metadata.yaml").write_text(text)


def _gps_files(w: Path) -> None:
    deg = w / "deg"
    deg.mkdir()
    (deg / "c.truth.json").write_text('{"offset_s": 2.5}\n')  # an earlier truth, no GPX
    # two fixes 12 days apart: 1 Hz over the span is more than 10^6 fixes
    (w / "long.gpx").write_text(GPX.replace("2020-05-01T12:00:02Z", "2020-05-13T12:00:02Z"))
    (w / "few_gps.gpx").write_text(GPX)


@pytest.fixture(scope="module")
def kraw(tmp_path_factory) -> Path:
    """Copies of the real KITTI raw sample (never modified in shared/), each broken one way."""
    from conftest import require_data

    src = require_data("kitti-raw", "2011_09_26")
    k = tmp_path_factory.mktemp("kraw")
    drive = "2011_09_26_drive_0001_sync"

    def copy(name: str, fit: bool = True) -> Path:
        date = k / name / "2011_09_26"
        shutil.copytree(src, date)
        if fit:  # the sample's images are downscaled to 497x150: say so in the calibration
            calib = date / "calib_cam_to_cam.txt"
            calib.write_text(calib.read_text().replace("1.242000e+03 3.750000e+02",
                                                       "4.970000e+02 1.500000e+02"))
        return date / drive

    copy("as_is", fit=False)
    d = copy("short_ts")
    ts = d / "image_00" / "timestamps.txt"
    ts.write_text("".join(ts.read_text().splitlines(keepends=True)[:3]))
    d = copy("bad_stamp")
    ts = d / "image_00" / "timestamps.txt"
    lines = ts.read_text().splitlines(keepends=True)
    ts.write_text("".join([lines[0], "yesterday\n", *lines[2:]]))
    d = copy("nocalib")
    (d.parent / "calib_cam_to_cam.txt").unlink()
    d = copy("no_right")
    (d / "image_01" / "data" / "0000000002.png").unlink()
    d = copy("no_oxts")
    shutil.rmtree(d / "oxts")
    d = copy("oxts_short")
    ts = d / "oxts" / "timestamps.txt"
    ts.write_text("".join(ts.read_text().splitlines(keepends=True)[:50]))
    return k


# (id, argv with {w} = workspace and {o} = a fresh output folder, exit code, the words the
# one stderr line must contain: the file or option and what was wrong with it)
T0_NS = 1_317_600_000 * 10**9  # 2011-10-03, a plausible bag start
KR = "2011_09_26/2011_09_26_drive_0001_sync"  # the drive inside each {k}/NAME copy

CASES_9 = [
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
     1, ("--square nan", "expected a finite number")),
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
     1, ("binary.bin", "not a GPS log geovo can read")),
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

EV_IN = "--poses {w}/poses.txt --gps {w}/gps.gpx --frame-times {w}/times.txt"
# Issue 21: georef, gps degrade, bags, fuse, KITTI raw and reruns into used folders. {k} is
# the folder of KITTI raw copies; {w}/used holds other commands' outputs.
CASES_21 = [
    # georef
    ("georef-from-missing", "georef --from {w}/nope --out {o}",
     1, ("nope", "not a folder", "`geovo evaluate` output folder")),
    ("georef-from-file", "georef --from {w}/a_file --out {o}", 1, ("a_file", "not a folder")),
    ("georef-from-run-folder", "georef --from {w}/used/run --out {o}",
     1, ("used/run", "holds the output of `geovo run`", "expected a `geovo evaluate`")),
    ("georef-from-dataset", "georef --from {w}/kitti --out {o}",
     1, ("kitti/config.json", "missing", "`geovo evaluate` output folder")),
    ("georef-no-inputs", "georef --out {o}", 1, ("georef needs --poses and --gps",)),
    ("georef-no-offset", "georef --poses {w}/poses.txt --gps {w}/gps.gpx --out {o}",
     1, ("--offset", "does not search the offset")),
    ("georef-missing-poses", "georef --poses {w}/nope.txt --gps {w}/gps.gpx --frame-times "
     "{w}/times.txt --offset 0 --out {o}", 1, ("--poses", "nope.txt", "file not found")),
    ("georef-missing-gps", "georef --poses {w}/poses.txt --gps {w}/nope.gpx --frame-times "
     "{w}/times.txt --offset 0 --out {o}", 1, ("--gps", "nope.gpx", "file not found")),
    ("georef-out-into-run", "georef --from {w}/used/ev --out {w}/used/run",
     1, ("--out", "holds the output of `geovo run`", "`geovo georef` only replaces")),
    ("georef-out-holds-from", "georef --from {w}/used/ev --out {w}/used",
     1, ("--out", "holds the input", "(--from)")),
    ("georef-out-is-from", "georef --from {w}/used/ev --out {w}/used/ev",
     1, ("--out", "holds the input", "(--from)")),
    ("georef-crs-unknown", "georef --from {w}/used/ev --crs EPSG:999999 --out {o}",
     1, ("--crs", "EPSG:999999")),
    ("georef-crs-geographic", "georef --from {w}/used/ev --crs EPSG:4326 --out {o}",
     1, ("--crs", "EPSG:4326", "not a projected CRS")),
    ("georef-gps-never-moves", f"georef {EV_IN} --offset 0 --out {{o}}",
     1, ("gps.gpx", "the GPS never moves horizontally")),
    ("georef-offset-nan", f"georef {EV_IN} --offset nan --out {{o}}",
     1, ("--offset nan", "expected a finite number")),
    # gps degrade
    ("degrade-truth-exists", "gps degrade {w}/gps.gpx --out {w}/deg/c.gpx",
     1, ("truth file", "c.truth.json", "already exists", "--force")),
    ("degrade-out-into-run", "gps degrade {w}/gps.gpx --out {w}/used/run/c.gpx",
     1, ("--out", "holds the output of `geovo run`", "mix two commands' outputs")),
    ("degrade-out-into-evaluate", "gps degrade {w}/gps.gpx --out {w}/used/ev/c.gpx --force",
     1, ("--out", "holds the output of `geovo evaluate`")),
    ("degrade-out-over-drive-gps", "gps degrade {w}/gps.gpx --out {w}/used/drive/gps.gpx "
     "--force", 1, ("--out", "holds the output of `geovo simulate drive`")),
    ("degrade-out-not-gpx", "gps degrade {w}/gps.gpx --out {o}/c.csv",
     1, ("--out", "c.csv", "expected a .gpx file name")),
    ("degrade-input-not-oxts", "gps degrade {w}/raw_empty --out {o}/c.gpx",
     1, ("raw_empty", "OXTS")),
    ("degrade-input-missing", "gps degrade {w}/nope.gpx --out {o}/c.gpx",
     1, ("nope.gpx", "not found")),
    ("degrade-rate-inf", "gps degrade {w}/gps.gpx --out {o}/c.gpx --rate-hz inf",
     1, ("--rate-hz inf", "expected a finite number")),
    ("degrade-rate-huge", "gps degrade {w}/gps.gpx --out {o}/c.gpx --rate-hz 1e7",
     1, ("--rate-hz", "1e+07")),
    ("degrade-rate-zero", "gps degrade {w}/gps.gpx --out {o}/c.gpx --rate-hz 0",
     1, ("--rate-hz", "0")),
    ("degrade-seed-negative", "gps degrade {w}/gps.gpx --out {o}/c.gpx --seed=-1",
     1, ("--seed", "-1")),
    ("degrade-noise-inf", "gps degrade {w}/gps.gpx --out {o}/c.gpx --noise-m inf",
     1, ("--noise-m inf", "expected a finite number")),
    ("degrade-noise-negative", "gps degrade {w}/gps.gpx --out {o}/c.gpx --noise-m=-1",
     1, ("--noise-m", "-1")),
    ("degrade-offset-huge", "gps degrade {w}/gps.gpx --out {o}/c.gpx --offset-s 1e12",
     1, ("--offset-s", "1e+12")),
    ("degrade-too-many-fixes", "gps degrade {w}/long.gpx --out {o}/c.gpx",
     1, ("--rate-hz 1", "fixes, more than 1000000")),
    ("degrade-bag-unknown-topic", "gps degrade {w}/fix_mcap --topic /nope --out {o}/c.gpx",
     1, ("fix_mcap", "'/nope' is not a NavSatFix or nmea_msgs/Sentence topic")),
    ("degrade-no-oxts-drive", "gps degrade {k}/no_oxts/" + KR + " --out {o}/c.gpx",
     1, ("2011_09_26_drive_0001_sync", "oxts")),
    ("degrade-oxts-short-stamps", "gps degrade {k}/oxts_short/" + KR + "/oxts --out {o}/c.gpx",
     1, ("oxts/timestamps.txt", "50")),
    # bags: bag info, run BAG, evaluate --gps BAG
    ("bag-info-text-named-bag", "bag info {w}/text.bag", 1, ("text.bag", "ROS bag")),
    ("bag-info-text-named-mcap", "bag info {w}/text.mcap", 1, ("text.mcap", "ROS bag")),
    ("bag-info-text-named-db3", "bag info {w}/text.db3", 1, ("text.db3", "ROS bag")),
    ("bag-info-missing", "bag info {w}/nope.mcap", 1, ("nope.mcap", "not found")),
    ("bag-info-truncated-mcap", "bag info {w}/cut.mcap",
     1, ("cut.mcap", "cannot read ROS bag (truncated or corrupt?)")),
    ("bag-info-truncated-db3", "bag info {w}/cut.db3",
     1, ("cut.db3", "cannot read ROS bag (truncated or corrupt?)")),
    ("bag-info-metadata-syntax", "bag info {w}/meta_syntax",
     1, ("meta_syntax", "cannot read ROS bag")),
    ("run-bag-metadata-shape", "run {w}/meta_shape --out {o}",
     1, ("meta_shape", "cannot read ROS bag")),
    ("run-bag-text-named-db3", "run {w}/text.db3 --out {o}", 1, ("text.db3", "ROS bag")),
    ("run-bag-truncated", "run {w}/cut.mcap --out {o}",
     1, ("cut.mcap", "cannot read ROS bag (truncated or corrupt?)")),
    ("run-bag-no-images", "run {w}/fix_mcap --out {o}",
     1, ("fix_mcap", "found 0 image topics with a camera_info")),
    ("run-bag-unknown-topic", "run {w}/fix_mcap --left-topic /nope --right-topic /fix "
     "--out {o}", 1, ("fix_mcap", "'/nope' is not an image topic")),
    ("evaluate-gps-text-named-bag", "evaluate --poses {w}/poses.txt --gps {w}/text.bag "
     "--frame-times {w}/times.txt --out {o}", 1, ("text.bag", "ROS bag")),
    ("evaluate-gps-truncated-db3", "evaluate --poses {w}/poses.txt --gps {w}/cut.db3 "
     "--frame-times {w}/times.txt --out {o}",
     1, ("cut.db3", "cannot read ROS bag (truncated or corrupt?)")),
    ("evaluate-gps-metadata-syntax", "evaluate --poses {w}/poses.txt --gps {w}/meta_syntax "
     "--frame-times {w}/times.txt --out {o}", 1, ("meta_syntax", "cannot read ROS bag")),
    ("evaluate-gps-unknown-topic", "evaluate --poses {w}/poses.txt --gps {w}/fix_mcap "
     "--gps-topic /nope --frame-times {w}/times.txt --out {o}",
     1, ("fix_mcap", "'/nope' is not a NavSatFix or nmea_msgs/Sentence topic")),
    # fuse
    ("fuse-no-poses", "fuse --gps {w}/gps.gpx --out {o}",
     1, ("fuse needs --poses and --gps",)),
    ("fuse-missing-poses", "fuse --poses {w}/nope.txt --gps {w}/gps.gpx --frame-times "
     "{w}/times.txt --offset 0 --out {o}", 1, ("--poses", "nope.txt", "file not found")),
    ("fuse-from-run-folder", "fuse --from {w}/used/run --out {o}",
     1, ("used/run", "holds the output of `geovo run`", "expected a `geovo evaluate`")),
    ("fuse-from-missing", "fuse --from {w}/nope --out {o}", 1, ("nope", "not a folder")),
    ("fuse-offset-and-from", "fuse --from {w}/used/ev --offset 0 --out {o}",
     1, ("--offset or --from, not both",)),
    # a ranged option: click's range check answers first (usage error, exit 2)
    ("fuse-bias-sigma-nan", f"fuse {EV_IN} --offset 0 --bias-sigma nan --out {{o}}",
     2, ("'--bias-sigma'",)),
    ("fuse-gps-sigma-inf", f"fuse {EV_IN} --offset 0 --gps-sigma inf --out {{o}}",
     1, ("--gps-sigma inf", "expected a finite number")),
    ("fuse-offset-inf", f"fuse {EV_IN} --offset inf --out {{o}}",
     1, ("--offset inf", "expected a finite number")),
    ("fuse-lever-arm-nan", f"fuse {EV_IN} --offset 0 --lever-arm nan 0 0 --out {{o}}",
     1, ("--lever-arm", "nan")),
    ("fuse-out-into-georef", "fuse --from {w}/used/ev --out {w}/used/georef",
     1, ("--out", "holds the output of `geovo georef`", "`geovo fuse` only replaces")),
    ("fuse-out-holds-from", "fuse --from {w}/used/ev --out {w}/used",
     1, ("--out", "holds the input", "(--from)")),
    ("fuse-too-few-fixes", f"fuse {EV_IN} --offset 0 --out {{o}}", 1, ("fixes",)),
    ("fuse-nan-poses", "fuse --poses {w}/nan_poses.txt --gps {w}/gps.gpx --frame-times "
     "{w}/times.txt --offset 0 --out {o}", 1, ("nan_poses.txt", "line 1", "NaN or inf")),
    # run on KITTI raw (copies of the real sample)
    ("run-kraw-images-fit-no-calib", "run {k}/as_is/" + KR + " --out {o}",
     1, ("0000000000.png", "image is 497x150", "S_rect_00 (sync) 1242x375")),
    ("run-kraw-short-timestamps", "run {k}/short_ts/" + KR + " --out {o}",
     1, ("image_00/timestamps.txt", "has 3 timestamp lines", "(index 5) needs line 6")),
    ("run-kraw-bad-stamp", "run {k}/bad_stamp/" + KR + " --out {o}",
     1, ("image_00/timestamps.txt:2", "expected 'YYYY-MM-DD")),
    ("run-kraw-missing-calib", "run {k}/nocalib/" + KR + " --out {o}",
     1, ("calib_cam_to_cam.txt not found",)),
    ("run-kraw-missing-right", "run {k}/no_right/" + KR + " --out {o}",
     1, ("image_01/data/0000000002.png", "right image missing")),
    # reruns into used folders: refused, the other command's folder unchanged by checksum
    ("rerun-run-into-evaluate", "run {w}/kitti --out {w}/used/ev",
     1, ("--out", "holds the output of `geovo evaluate`", "`geovo run` only replaces")),
    ("rerun-run-into-drive", "run {w}/kitti --out {w}/used/drive",
     1, ("--out", "holds the output of `geovo simulate drive`")),
    ("rerun-evaluate-into-run", f"evaluate {EV_IN} --out {{w}}/used/run",
     1, ("--out", "holds the output of `geovo run`", "`geovo evaluate` only replaces")),
    ("rerun-evaluate-into-fuse", f"evaluate {EV_IN} --out {{w}}/used/fuse",
     1, ("--out", "holds the output of `geovo fuse`")),
    ("rerun-georef-into-fuse", "georef --from {w}/used/ev --out {w}/used/fuse",
     1, ("--out", "holds the output of `geovo fuse`", "`geovo georef` only replaces")),
    ("rerun-fuse-into-run", f"fuse {EV_IN} --offset 0 --out {{w}}/used/run",
     1, ("--out", "holds the output of `geovo run`", "`geovo fuse` only replaces")),
    ("rerun-simulate-into-run", "simulate drive --no-render --out {w}/used/run",
     1, ("--out", "holds the output of `geovo run`", "`geovo simulate drive` only replaces")),
    ("rerun-experiment-into-evaluate", "experiment {w}/exp.yaml --workers 0 --out "
     "{w}/used/ev", 1, ("--out", "holds the output of `geovo evaluate`")),
    ("rerun-evaluate-into-experiment", f"evaluate {EV_IN} --out {{w}}/used/exp",
     1, ("--out", "holds the output of `geovo experiment`")),
    ("rerun-stray-user-file", "run {w}/kitti --out {w}/used/run_stray",
     1, ("notes.md is not among the files `geovo run` wrote", "move it")),
    ("rerun-run-out-is-dataset", "run {w}/kitti --out {w}/kitti",
     1, ("--out", "holds the input", "(DATASET)")),
    ("rerun-run-out-above-dataset", "run {w}/kitti --out {w}",
     1, ("--out", "holds the input", "(DATASET)")),
    ("rerun-evaluate-out-above-inputs", f"evaluate {EV_IN} --out {{w}}",
     1, ("--out", "holds the input", "(--poses)")),
    ("rerun-simulate-into-dataset", "simulate drive --no-render --out {w}/kitti",
     1, ("--out", "kitti", "holds other files")),
]
CASES = CASES_9 + CASES_21


def _checksums(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_enough_cases():
    assert len(CASES_9) >= 40
    assert len(CASES_21) >= 40  # issue 21's acceptance: at least 40 more
    assert len({c[0] for c in CASES}) == len(CASES)


def test_every_case_names_its_words():
    assert all(len(c) == 4 and c[3] and all(isinstance(w, str) and w for w in c[3])
               for c in CASES)


@pytest.mark.parametrize(("argv", "code", "words"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_input(ws: Path, tmp_path: Path, request, monkeypatch, capsys, argv: str,
                   code: int, words: tuple[str, ...]):
    # the KITTI raw copies only for the cases that use them (real data: skipped without it)
    k = request.getfixturevalue("kraw") if "{k}" in argv else tmp_path / "no-kraw"
    before = _checksums(ws), _checksums(k) if k.exists() else None
    args = argv.format(w=ws, o=tmp_path / "out", k=k).split()
    monkeypatch.setattr("sys.argv", ["geovo", *args])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert ex.value.code == code, err
    for word in words:
        assert word in err, (word, err)
    assert (_checksums(ws), _checksums(k) if k.exists() else None) == before
    assert not (tmp_path / "out").exists() or code == 2
