"""`geovo report`: comparison table, best value per row, summary.csv, map, headless Chromium."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from html.parser import HTMLParser

import pytest

from geovo.experiment.runner import run_experiment
from geovo.experiment.spec import load_experiment
from geovo.report.experiment_report import best_columns, write_report

GRID = """
    name: rep
    task: toy
    datasets: [{name: loop, path: .}]
    axes:
      scale_error: [0.0, 0.1, -0.02]
      fail: ["no", "raise"]
    fixed: {n_poses: 30}
"""


@pytest.fixture(scope="module")
def exp_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rep")
    (tmp / "exp.yaml").write_text(textwrap.dedent(GRID), encoding="utf-8")
    out = tmp / "out"
    run_experiment(load_experiment(tmp / "exp.yaml"), out, workers=0)
    return out


class Tables(HTMLParser):
    """Cells of every <table class='comparison'>: list of rows of (text, class)."""

    def __init__(self):
        super().__init__()
        self.tables, self._cell, self._in = [], None, False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and a.get("class") == "comparison":
            self.tables.append([])
            self._in = True
        elif self._in and tag == "tr":
            self.tables[-1].append([])
        elif self._in and tag in ("td", "th"):
            self._cell = [a.get("class") or "", ""]

    def handle_data(self, data):
        if self._cell is not None:
            self._cell[1] += data

    def handle_endtag(self, tag):
        if self._in and tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append((self._cell[1].strip(), self._cell[0]))
            self._cell = None
        elif tag == "table":
            self._in = False


def test_best_value_rules():
    assert best_columns([3.0, 1.0, 2.0], "lower") == {1}
    assert best_columns([3.0, 1.0, 3.0], "higher") == {0, 2}  # ties all win
    assert best_columns([0.9, 1.2, 1.05], 1.0) == {2}  # target: closest wins
    assert best_columns([2.0, None, 1.0], "lower") == {2}  # missing values never win
    assert best_columns([1.0, 1.0], "lower") == set()  # no difference, nothing to mark
    assert best_columns([1.0, 2.0], "none") == set()


def test_report_table_summary_and_map(exp_dir):
    html_path = write_report(exp_dir)
    text = html_path.read_text(encoding="utf-8")
    # Self-contained: figures inline, nothing fetched from the network by report.html.
    assert "data:image/png;base64," in text
    assert not re.search(r"""(src|href)=["']?https?://""", text)
    p = Tables()
    p.feed(text)
    assert len(p.tables) == 1
    rows = {r[0][0].split()[0]: r[1:] for r in p.tables[0]}
    header = [c[0] for c in p.tables[0][0][1:]]
    assert len(header) == 6  # columns = configurations
    status = [c[0] for c in rows["status"]]
    assert status.count("ok") == 3 and status.count("error") == 3
    # ape_origin_rmse_m: scale error 0 retraces the reference, so its column must be the best.
    ape = rows["ape_origin_rmse_m"]
    best = [i for i, (_, cls) in enumerate(ape) if cls == "best"]
    assert len(best) == 1 and "scale_error=0.0" in header[best[0]]
    assert "fail=no" in header[best[0]]
    # scale_ratio has target 1.0: the -0.02 run (0.98) beats 1.1 but 1.0 wins.
    sr = rows["scale_ratio"]
    assert [header[i] for i, (_, c) in enumerate(sr) if c == "best"] == [header[best[0]]]
    with open(exp_dir / "summary.csv", newline="") as fh:
        summary = list(csv.DictReader(fh))
    assert len(summary) == 6
    by_run = {r["run"]: r for r in summary}
    ok = by_run["loop__scale_error=0.1__fail=no"]
    result = json.loads((exp_dir / ok["run"] / "result.json").read_text())
    assert float(ok["ape_origin_rmse_m"]) == result["metrics"]["ape_origin_rmse_m"]
    assert by_run["loop__scale_error=0.1__fail=raise"]["status"] == "error"
    assert "toy task asked to fail" in by_run["loop__scale_error=0.1__fail=raise"]["message"]
    # The map page draws the tracks with Leaflet and also carries the offline SVG.
    map_html = (exp_dir / "map_loop.html").read_text(encoding="utf-8")
    assert "L.polyline" in map_html and 'id="offline-tracks"' in map_html
    assert map_html.count("<polyline") == 4  # GPS + 3 finished configurations


def test_report_cli_errors_on_missing_folder(tmp_path):
    r = subprocess.run([sys.executable, "-m", "geovo", "report", str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "not a folder" in r.stderr


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        msg = "chromium not installed (apt-get install chromium)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(msg)
        pytest.skip(msg)
    return exe


def run_chromium(exe: str, tmp_path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile{len(list(tmp_path.glob('profile*')))}"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
           *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_report_opens_in_headless_chromium(exp_dir, tmp_path):
    exe = chromium()
    report = write_report(exp_dir, with_map=False)
    url = report.resolve().as_uri()
    shot = tmp_path / "report.png"
    r = run_chromium(exe, tmp_path, f"--screenshot={shot}", "--window-size=1280,1600", url)
    assert r.returncode == 0, r.stderr[-2000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    # Console messages and load failures of the page show up in Chromium's log.
    bad = [ln for ln in r.stderr.splitlines()
           if "CONSOLE" in ln or "Uncaught" in ln or "net::ERR" in ln]
    assert not bad, bad
    dom = run_chromium(exe, tmp_path, "--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    p = Tables()
    p.feed(dom.stdout)
    assert len(p.tables) == 1 and len(p.tables[0]) >= 4  # header, status, metrics
    assert "<img" in dom.stdout and "<svg" in dom.stdout


def test_map_page_works_offline_in_headless_chromium(exp_dir, tmp_path):
    exe = chromium()
    write_report(exp_dir)
    page = exp_dir / "map_loop.html"
    text = page.read_text(encoding="utf-8")
    # Leaflet is inlined: no script or stylesheet from anywhere (it used to come from a CDN).
    assert not re.search(r"<script[^>]*\bsrc=", text) and "<link" not in text
    offline = ("--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
               "--virtual-time-budget=5000")
    r = run_chromium(exe, tmp_path, *offline, f"--screenshot={tmp_path / 'map.png'}",
                     "--window-size=1000,1200", page.resolve().as_uri())
    assert r.returncode == 0, r.stderr[-2000:]
    bad = [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln
           or ("net::ERR" in ln and "tile.openstreetmap.org" not in ln)]
    assert not bad, bad
    dom = run_chromium(exe, tmp_path, *offline, "--dump-dom", page.resolve().as_uri())
    assert re.search(r'<pre id="map-errors"[^>]*></pre>', dom.stdout), "script errors logged"
    # Leaflet drew GPS + the 3 finished configurations.
    assert dom.stdout.count('class="leaflet-interactive"') == 4


def test_report_lists_the_runs_warnings_once_each(exp_dir, tmp_path):
    """A warning a run's task wrote into result.json reaches report.html: each text once,
    with the runs that gave it (the VO task warns, e.g., that a swept floor has no effect)."""
    out = tmp_path / "out"
    shutil.copytree(exp_dir, out)
    ok = sorted(p for p in out.glob("*/result.json"))
    assert len(ok) == 3
    for i, path in enumerate(ok):
        doc = json.loads(path.read_text())
        doc["warnings"] = ["vo: same for two runs <b>"] if i < 2 else ["gps: only this one"]
        path.write_text(json.dumps(doc))
    text = write_report(out).read_text(encoding="utf-8")
    assert "Warnings of the runs (3)" in text
    assert text.count("vo: same for two runs &lt;b&gt;") == 1  # once, and escaped
    assert "(2 of 6 runs: " in text and "(1 of 6 runs: " in text
    assert ok[2].parent.name in text.split("gps: only this one")[1].split("</div>")[0]


# Issue 20: only scores get a direction. The names are those of a VO-task run (metrics.json
# flattened under gps., gt., vo.); the settings and nuisance figures the issue found marked
# with an arrow and a best cell come first.
NOT_SCORES = ("vo.key_frames", "vo.ba_window", "gps.align_heading_deg", "gps.clock_t0_s",
              "gps.clock_rate", "gps.clock_drift_ppm", "gps.offset_s", "gps.camera_t0_s",
              "gps.align_rotation_deg", "gps.align_tilt_ci_deg", "gps.n_intervals",
              "gps.gps_distance_m", "vo.frames", "vo.first_frame_ms", "gps.sync_step_s",
              # the offset's second opinion: diagnostics, though they hold "cost" and "rms"
              "gps.offset_runner_up_cost_ratio", "gps.offset_runner_up_s",
              "gps.offset_runner_up_position_rms_m", "gps.offset_position_rms_m",
              "gps.offset_decided_by")
# APE under the names that say their alignment (gps.ape_auto_*, its se3 check, gt.ape_se3_*,
# gt.ape_origin_*), and gt.ape_rmse_m of records written before the names
SCORES = ("gps.ape_auto_rmse_m", "gps.ape_auto_max_m", "gps.ape_se3_rmse_m",
          "gps.ape_first_n_mean_m", "gps.mse_trans_m2", "gps.mae_rot_deg",
          "gps.mse_rot_deg2_highspeed", "gps.final_drift_percent", "gps.sync_cost",
          "gps.scale_error_iqr", "gt.ape_se3_rmse_m", "gt.ape_se3_max_m", "gt.ape_origin_rmse_m",
          "gt.ape_origin_mean_m", "gt.ape_rmse_m", "gt.rpe_trans_rmse_m", "gt.rpe_rot_rmse_deg",
          "gt.kitti_t_err_percent", "gt.kitti_r_err_deg_per_m", "gt.final_drift_percent",
          "vo.median_ms_per_frame", "vo.failures")


def test_only_scores_get_a_direction(tmp_path):
    from geovo.experiment.vo_task import BETTER
    from geovo.report.experiment_report import is_score

    assert not [m for m in NOT_SCORES if is_score(m)]
    assert [m for m in SCORES if is_score(m)] == list(SCORES)
    # a small experiment of three runs; each metric has a distinct minimum in run 1, so a
    # row that is ranked at all would show a best cell there
    names = ("k=1", "k=2", "k=3")
    values = (2.0, 1.0, 3.0)
    extra = {"gps.scale_error_median": (0.9, 1.3, 1.02), "vo.median_inliers": (50, 40, 80)}
    for name, i in zip(names, range(3), strict=True):
        metrics = {m: values[i] for m in NOT_SCORES + SCORES}
        metrics.update({m: v[i] for m, v in extra.items()})
        d = tmp_path / name
        d.mkdir()
        (d / "run.json").write_text(json.dumps({"name": name, "dataset": {"name": "ds"}}))
        (d / "result.json").write_text(json.dumps(
            {"name": name, "dataset": "ds", "swept": {"k": i + 1}, "metrics": metrics,
             "better": BETTER}))
    p = Tables()
    p.feed(write_report(tmp_path, with_map=False).read_text(encoding="utf-8"))
    rows = {r[0][0].split()[0]: (r[0][0], [cls for _, cls in r[1:]]) for r in p.tables[0][2:]}
    for m in NOT_SCORES:
        label, classes = rows[m]
        assert label == m and "best" not in classes, (m, label, classes)  # no arrow, no best
    for m in SCORES:
        label, classes = rows[m]
        assert label == f"{m} ↓" and classes == ["", "best", ""], (m, label, classes)
    # a run's explicit direction still wins: a target (closest to 1) and "higher"
    assert rows["gps.scale_error_median"][1] == ["", "", "best"]
    assert rows["gps.scale_error_median"][0] == "gps.scale_error_median →1.0"
    assert rows["vo.median_inliers"] == ("vo.median_inliers ↑", ["", "", "best"])


def test_every_named_ape_is_a_score():
    """Each name an absolute error can be written under (any --align, the ground truth's
    se3/origin, flattened under gps./gt. or a task's own) is ranked lower-is-better."""
    from typing import get_args

    from geovo.config import AlignConfig
    from geovo.metrics import APE_STATS, GT_APE_ALIGNMENTS, ape_key
    from geovo.report.experiment_report import is_score

    methods = get_args(AlignConfig.model_fields["method"].annotation)
    assert "first-n" in methods and "auto" in methods  # the Literal is what was read
    names = [prefix + ape_key(a, s) for prefix in ("gps.", "gt.", "")
             for a in (*methods, *GT_APE_ALIGNMENTS) for s in APE_STATS]
    assert "gps.ape_first_n_max_m" in names and "gt.ape_origin_rmse_m" in names
    assert [n for n in names if not is_score(n)] == []
