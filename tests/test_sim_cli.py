"""`geovo simulate`: bad input gives one line and exit 1; a small study writes its files."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run_geovo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "geovo", *args], capture_output=True, text=True, timeout=300
    )


def _one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("geovo: error:"), r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["baseline-study", "--baselines=-0.1,0.12"], ["baselines", "-0.1"]),
        (["baseline-study", "--baselines", ",".join(f"{0.01 * i:.2f}" for i in range(1, 30))],
         ["baselines", "29"]),
        (["baseline-study", "--baselines", "0.1,abc"], ["--baselines", "abc"]),
        (["baseline-study", "--floors", "0"], ["floors"]),
        (["baseline-study", "--frame-rate-hz", "0"], ["frame_rate_hz"]),
        (["drive", "--frame-rate-hz", "0"], ["frame_rate_hz"]),
        (["drive", "--baseline-m=-0.2"], ["baseline_m"]),
        (["drive", "--workers", "0"], ["--workers", "0"]),
    ],
)
def test_bad_parameters_are_one_line_and_exit_1(tmp_path, args, words):
    _one_line_error(run_geovo("simulate", *args, "--out", str(tmp_path / "o")), *words)


def test_camera_that_sees_no_points_is_one_line(tmp_path):
    cfg = tmp_path / "empty.yaml"
    cfg.write_text(
        "street:\n  road_density_per_m2: 0\n  facade_density_per_m2: 0\n  distant_count: 0\n"
    )
    r = run_geovo("simulate", "drive", "--no-render", "--config", str(cfg),
                  "--out", str(tmp_path / "o"))
    _one_line_error(r, "key-frame 0", "sees 0 street points")
    r = run_geovo("simulate", "baseline-study", "--config", str(cfg), "--seeds", "1",
                  "--out", str(tmp_path / "s"))
    _one_line_error(r, "sees 0 street points")


def test_unknown_config_key_is_one_line(tmp_path):
    cfg = tmp_path / "typo.yaml"
    cfg.write_text("motion:\n  speed_kmhh: 40\n")
    r = run_geovo("simulate", "drive", "--no-render", "--config", str(cfg),
                  "--out", str(tmp_path / "o"))
    _one_line_error(r, "speed_kmhh")


def test_small_study_writes_all_outputs_deterministically(tmp_path):
    args = ["simulate", "baseline-study", "--baselines", "0.12,0.5", "--floors", "1.0,0.01",
            "--seeds", "1", "--length-m", "30"]
    r1 = run_geovo(*args, "--out", str(tmp_path / "a"))
    assert r1.returncode == 0, r1.stderr
    r2 = run_geovo(*args, "--out", str(tmp_path / "b"))
    assert r2.returncode == 0, r2.stderr
    names = ["results.csv", "results.json", "trajectories.png", "error_vs_baseline.png",
             "config.json"]
    for name in names:
        a, b = (tmp_path / "a" / name).read_bytes(), (tmp_path / "b" / name).read_bytes()
        assert a == b, name
    doc = json.loads((tmp_path / "a" / "results.json").read_text())
    assert doc["config"]["baselines_m"] == [0.12, 0.5]
