"""`geovo experiment` at the command line: one-line errors, failed runs -> exit 1, help."""

from __future__ import annotations

import json
import subprocess
import sys


def geovo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "geovo", *args], capture_output=True,
                          text=True, timeout=300)


def test_help_lists_experiment_and_report():
    r = geovo("--help")
    assert r.returncode == 0 and "experiment" in r.stdout and "report" in r.stdout


def test_unknown_key_is_one_line_and_exit_1(tmp_path):
    p = tmp_path / "e.yaml"
    p.write_text("task: toy\ndatasets: [{name: a, path: .}]\naxis: {seed: [1]}\n")
    r = geovo("experiment", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "axis" in r.stderr and str(p) in r.stderr
    assert "Traceback" not in r.stderr


def test_failed_run_gives_exit_1_but_the_grid_finishes(tmp_path):
    p = tmp_path / "e.yaml"
    p.write_text("task: toy\ndatasets: [{name: a, path: .}]\naxes: {fail: ['no', 'raise']}\n")
    out = tmp_path / "o"
    r = geovo("experiment", str(p), "--workers", "0", "--out", str(out))
    assert r.returncode == 1, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("geovo: error: 1 run(s) failed") and "error.json" in last
    assert json.loads((out / "a__fail=no" / "result.json").read_text())["status"] == "ok"
    assert (out / "a__fail=raise" / "error.json").exists()
    r = geovo("report", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "report.html").exists() and (out / "summary.csv").exists()
