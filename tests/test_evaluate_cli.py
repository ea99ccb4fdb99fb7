"""`geovo evaluate` / `geovo compare` end to end on the real fer-bumble drive, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from geovo import sync
from geovo.config import AlignConfig, EvaluateConfig
from geovo.evaluation import evaluate, load_inputs
from geovo.geo import track_to_local_m

FRAME_INTERVAL_S = 0.04  # 25 Hz camera (data README)


def run_geovo(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "geovo", *map(str, args)],
        capture_output=True, text=True, timeout=300, cwd=cwd,
    )


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture(scope="module")
def fer_result(request):
    from conftest import require_data

    root = require_data("fer-bumble")
    # the paper's alignment, kept exactly (issue 10); auto is tested in test_evaluate_beyond_paper
    cfg = EvaluateConfig(frame_step=3, align=AlignConfig(method="first-n"))
    traj, gps, _ = load_inputs(
        root / "vo" / "libviso2_lcd_corrected.txt", root / "gps_track.gpx",
        root / "frame_times.txt", cfg,
    )
    return root, traj, gps, evaluate(traj, gps, cfg)


def test_fer_offset_is_global_minimum_of_cost_curve(fer_result):
    _, traj, gps, res = fer_result
    # Independent brute-force scan of J(tau) at 5 ms over the whole default range.
    gps_p = track_to_local_m(gps, "enu")
    a, b = res.sync.range_s
    taus = np.arange(a, b, 0.005)
    costs = np.array([
        sync.sync_cost(t, traj.timestamps_s, traj.positions_m, gps.t_s, gps_p)[0] for t in taus
    ])
    best = taus[np.nanargmin(costs)]
    # The acceptance: within one frame interval of the curve's true minimum.
    assert abs(res.sync.offset_s - best) < FRAME_INTERVAL_S
    assert res.metrics["n_intervals"] >= 90  # ~111 s of VO inside 127 s of 1 Hz GPS


def test_fer_table_one_of_the_study(fer_result):
    """Table I of the reference study on fer-bumble (libviso2, LCD calibration, every 3rd
    frame, --align first-n): the study's own printed numbers are the reference, not a value
    geovo once produced. Tolerance: the study prints 4-5 significant digits; 0.1 %
    relative is about one unit in that last digit (the issue allowed ~1 %), and the offset
    must round to the printed 3.054 s (half a unit of the third decimal)."""
    m = fer_result[3].metrics
    assert m["align_method"] == "first-n"
    table_one = {"mse_trans_m2": 0.1018, "mae_trans_m": 0.2493, "mse_rot_deg2": 24.118,
                 "mae_rot_deg": 2.882}
    for key, printed in table_one.items():
        assert m[key] == pytest.approx(printed, rel=1e-3), (key, m[key])
    assert abs(m["offset_s"] - 3.054) <= 0.0005, m["offset_s"]


def test_fer_trajectory_follows_gps_loop(fer_result):
    _, _, _, res = fer_result
    # A loop of ~1 km: after a 4-interval first-n alignment the libviso2 run stays within tens
    # of metres of the GPS (its published drift on this drive is a few %); far worse = broken.
    assert res.metrics["gps_distance_m"] > 500
    assert np.median(res.position_errors_m) < 30
    assert 0.8 < res.metrics["scale_error_median"] < 1.25


def test_evaluate_cli_writes_all_outputs(fer_bumble, tmp_path):
    out = tmp_path / "out"
    r = run_geovo(
        "evaluate", "--poses", fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
        "--frame-times", fer_bumble / "frame_times.txt", "--gps", fer_bumble / "gps_track.gpx",
        "--frame-step", 3, "--out", out,
    )
    assert r.returncode == 0, r.stderr
    for f in ("metrics.json", "intervals.csv", "aligned_vo.csv", "sync_curve.csv",
              "report.html", "config.json"):
        assert (out / f).is_file(), f
    for f in ("trajectory", "distance", "rotation", "sync_curve", "sync_rate", "gps_hdop"):
        assert (out / "figures" / f"{f}.png").stat().st_size > 1000
    m = json.loads((out / "metrics.json").read_text())
    for k in ("offset_s", "sync_cost", "n_intervals", "mse_trans_m2", "mae_trans_m",
              "mse_rot_deg2", "mae_rot_deg", "scale_error_median", "align_rotation_deg",
              "warnings"):
        assert k in m, k
    rows = (out / "intervals.csv").read_text().splitlines()
    assert rows[0] == "t_s,ds_gps_m,ds_vo_m,dphi_gps_deg,dphi_vo_deg,scale,low_speed"
    assert len(rows) - 1 == m["n_intervals"]
    assert "offset_s" in r.stdout
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 6
    # issue 20: the absolute errors say their alignment (default auto, and its se3 check)
    assert m["ape_alignment"] == "auto" and m["align_check_method"] == "se3"
    assert "ape_rmse_m" not in m and "ape_check_rmse_m" not in m
    for a in ("auto", "se3"):
        assert m[f"ape_{a}_mean_m"] <= m[f"ape_{a}_rmse_m"] <= m[f"ape_{a}_max_m"]
    # se3 over the whole overlap is the least-squares minimum over rigid transforms; auto's
    # fit is one (scale 1), so it cannot be below
    assert m["align_scale"] == 1.0 and m["ape_se3_rmse_m"] <= m["ape_auto_rmse_m"]
    for key in ("ape_alignment", "ape_auto_rmse_m", "ape_auto_max_m", "ape_se3_rmse_m"):
        assert f"<td>{key}</td>" in html, key  # the report's summary table
    assert "ape_auto_rmse_m" in r.stdout and "ape_se3_rmse_m" in r.stdout


def test_given_offset_skips_search(fer_bumble, tmp_path):
    r = run_geovo(
        "evaluate", "--poses", fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
        "--frame-times", fer_bumble / "frame_times.txt", "--gps", fer_bumble / "gps_track.gpx",
        "--frame-step", 3, "--offset", 12.5, "--out", tmp_path / "o",
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["offset_s"] == 12.5


def test_compare_table(fer_bumble, tmp_path):
    files = sorted((fer_bumble / "vo").glob("*.txt"))
    r = run_geovo("compare", *files, "--frame-times", fer_bumble / "frame_times.txt",
                  "--gps", fer_bumble / "gps_track.gpx", "--frame-step", 3,
                  "--out", tmp_path / "c")
    assert r.returncode == 0, r.stderr
    lines = (tmp_path / "c" / "compare.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header == ["metric"] + [f.stem for f in files]
    # the APE rows name their alignment: auto's own and its se3 check, no unnamed one
    rows = {line.split(",")[0]: line.split(",")[1:] for line in lines[1:]}
    assert rows["ape_alignment"] == ["auto"] * len(files) and "ape_rmse_m" not in rows
    for i, f in enumerate(files):
        m = json.loads((tmp_path / "c" / f.stem / "metrics.json").read_text())
        for key in ("ape_auto_rmse_m", "ape_se3_rmse_m"):
            # the table prints 6 significant digits
            assert float(rows[key][i]) == pytest.approx(m[key], rel=1e-5), key


# ---------------------------------------------------------------- bad input


@pytest.fixture
def small_inputs(tmp_path, fer_bumble):
    """A copy-free setup: real GPS + frame times, poses written by the test."""
    return fer_bumble / "gps_track.gpx", fer_bumble / "frame_times.txt", tmp_path


def _kitti_lines(n: int) -> str:
    rows = []
    for i in range(n):
        rows.append(f"1 0 0 0 0 1 0 0 0 0 1 {0.3 * i}")
    return "\n".join(rows) + "\n"


def test_missing_file(small_inputs):
    gps, times, tmp = small_inputs
    r = run_geovo("evaluate", "--poses", tmp / "nope.txt", "--frame-times", times, "--gps", gps)
    assert_one_line_error(r, "nope.txt")


BAD_POSE_LINE = {
    # (line index replaced, replacement, line number the message must name)
    "wrong_column_count": (3, "1 0 0 0 0 1 0 0 0 0 1", "4"),
    "nan_pose": (2, "1 0 0 nan 0 1 0 0 0 0 1 0", "3"),
}


@pytest.mark.parametrize("case", sorted(BAD_POSE_LINE))
def test_bad_pose_line_is_named(small_inputs, case):
    gps, times, tmp = small_inputs
    index, text, line_no = BAD_POSE_LINE[case]
    lines = _kitti_lines(5).splitlines()
    lines[index] = text
    p = tmp / "poses.txt"
    p.write_text("\n".join(lines) + "\n")
    r = run_geovo("evaluate", "--poses", p, "--frame-times", times, "--gps", gps)
    assert_one_line_error(r, "poses.txt", line_no)


BAD_TIMES = {
    "non_monotonic": ("0.0\n0.04\n0.08\n0.06\n0.16\n", "4"),
    "duplicated": ("0.0\n0.04\n0.04\n0.12\n0.16\n", "3"),
}


@pytest.mark.parametrize("case", sorted(BAD_TIMES))
def test_bad_frame_times_name_the_line(small_inputs, case):
    gps, _, tmp = small_inputs
    text, line_no = BAD_TIMES[case]
    p = tmp / "poses.txt"
    p.write_text(_kitti_lines(5))
    t = tmp / "times.txt"
    t.write_text(text)
    r = run_geovo("evaluate", "--poses", p, "--frame-times", t, "--gps", gps)
    assert_one_line_error(r, "times.txt", line_no)


def test_pose_count_does_not_fit_times(small_inputs):
    gps, _, tmp = small_inputs
    p = tmp / "poses.txt"
    p.write_text(_kitti_lines(5))
    t = tmp / "times.txt"
    t.write_text("".join(f"{0.04 * i:.2f}\n" for i in range(10)))
    r = run_geovo("evaluate", "--poses", p, "--frame-times", t, "--gps", gps, "--frame-step", 3)
    assert_one_line_error(r, "5 poses", "frame step 3", "13", "10")


def _short_vo(tmp_path, seconds: float):
    t = np.arange(int(seconds / 0.12) + 1) * 0.12
    times = tmp_path / "times.txt"
    times.write_text("".join(f"{x:.6f}\n" for x in t))
    p = tmp_path / "poses.txt"
    p.write_text("".join(f"1 0 0 0 0 1 0 0 0 0 1 {5 * x:.6f}\n" for x in t))
    return p, times


def test_too_few_fixes_for_sync(fer_bumble, tmp_path):
    # 3 s of VO overlaps at most 3 one-second GPS intervals; J(tau) needs 5 (SyncConfig).
    p, times = _short_vo(tmp_path, 3.0)
    r = run_geovo("evaluate", "--poses", p, "--frame-times", times,
                  "--gps", fer_bumble / "gps_track.gpx", "--offset", 20.0)
    assert_one_line_error(r, "GPS intervals", "at least 5")


def test_too_few_fixes_for_first_n(fer_bumble, tmp_path):
    # 7.2 s of VO overlaps 7 or 8 fixes: enough for sync, not for first-n with N=8 (needs 9).
    p, times = _short_vo(tmp_path, 7.2)
    r = run_geovo("evaluate", "--poses", p, "--frame-times", times,
                  "--gps", fer_bumble / "gps_track.gpx", "--offset", 20.0, "--align", "first-n",
                  "--align-n", 8)
    assert_one_line_error(r, "GPS fixes", "at least 9")


def test_gps_gaps_are_reported(fer_bumble, tmp_path):
    # Remove three fixes from the real GPX (a copy the test writes, the input is untouched).
    text = (fer_bumble / "gps_track.gpx").read_text()
    parts = text.split("<trkpt ")
    kept = parts[:40] + parts[43:]
    gpx = tmp_path / "gaps.gpx"
    gpx.write_text("<trkpt ".join(kept))
    r = run_geovo(
        "evaluate", "--poses", fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
        "--frame-times", fer_bumble / "frame_times.txt", "--gps", gpx,
        "--frame-step", 3, "--out", tmp_path / "o",
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert len(m["gps_gaps"]) == 1
    assert m["gps_gaps"][0][1] == pytest.approx(4.0)


def test_forgotten_frame_step_is_refused_with_the_step_to_give(fer_bumble, tmp_path):
    """Issue 20: fer-bumble's 929 poses of every 3rd frame against its 2786 frame times,
    without --frame-step, warned about coverage and then reported an offset of 108 s."""
    args = ("evaluate", "--poses", fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
            "--frame-times", fer_bumble / "frame_times.txt", "--gps",
            fer_bumble / "gps_track.gpx")
    r = run_geovo(*args, "--out", tmp_path / "o")
    assert_one_line_error(r, "libviso2_lcd_corrected.txt", "929 poses for 2786 frame times",
                          "one pose every 3 frames", "give --frame-step 3")
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_frame_step_check_covers_1_over_k_and_trusts_an_explicit_step(fer_bumble, tmp_path):
    from geovo.errors import DataError
    from geovo.io.poses import read_kitti_poses, write_kitti_poses
    from geovo.types import Trajectory

    gpx, times = fer_bumble / "gps_track.gpx", fer_bumble / "frame_times.txt"
    poses = read_kitti_poses(fer_bumble / "vo" / "libviso2_lcd_corrected.txt").poses
    n_frames = 2786  # data README

    def load(n_poses, **cfg):
        f = tmp_path / f"p{n_poses}.txt"
        reps = -(-n_poses // len(poses))
        write_kitti_poses(f, Trajectory(np.concatenate([poses] * reps)[:n_poses]))
        return load_inputs(f, gpx, times, EvaluateConfig(**cfg))

    # ceil(2786/K) poses, or one fewer/more, for K = 2, 3, 7: refused, naming K
    for k in (2, 3, 7):
        for n in (-(-n_frames // k) - 1, -(-n_frames // k), -(-n_frames // k) + 1):
            with pytest.raises(DataError, match=rf"{n} poses for {n_frames} frame times: .*"
                               rf"give --frame-step {k} \(or --frame-step 1 if"):
                load(n)
    # an explicit step is trusted: step 1 warns about coverage, step 3 is the right timing
    _, _, warnings = load(929, frame_step=1)
    assert any("929 poses cover only the first 929 of 2786 frames" in w for w in warnings)
    traj, _, warnings = load(929, frame_step=3)
    assert not warnings and traj.timestamps_s[1] == np.loadtxt(times)[3]
    # poses that stopped early, not near any 1/K: a coverage warning, not an error
    _, _, warnings = load(1200)  # 2786/1200 = 2.3: ceil(2786/2) = 1393 is 193 off
    assert any("1200 poses cover only" in w for w in warnings)


def test_tum_epoch_stamps_give_the_gps_time_of_frame_0(fer_bumble, tmp_path):
    """Issue 20: TUM poses stamped in Unix epoch seconds gave offset_s = -1432235497.9 (GPS
    time minus the absolute camera time); offset_s is the GPS time of camera frame 0, the
    value the same poses give with relative stamps, for every pose format."""
    from geovo.io.poses import write_tum_trajectory

    epoch_s = 1432235497.9  # the camera clock of the log (2015-05-21)
    cfg = EvaluateConfig(frame_step=3)
    traj, gps, _ = load_inputs(fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
                               fer_bumble / "gps_track.gpx", fer_bumble / "frame_times.txt", cfg)
    rel_file, epoch_file = tmp_path / "rel.txt", tmp_path / "epoch.txt"
    write_tum_trajectory(rel_file, traj)
    write_tum_trajectory(epoch_file, traj.with_timestamps(traj.timestamps_s + epoch_s))
    rel = evaluate(*load_inputs(rel_file, fer_bumble / "gps_track.gpx", None,
                                EvaluateConfig())[:2], EvaluateConfig()).metrics
    r = run_geovo("evaluate", "--poses", epoch_file, "--gps", fer_bumble / "gps_track.gpx",
                  "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    # float64 spacing at 1.4e9 s is 2.4e-7 s: the stamps lose that much, nothing more
    assert m["offset_s"] == pytest.approx(rel["offset_s"], abs=1e-5)
    assert abs(m["offset_s"] - 3.054) < 0.05  # Table I's offset, not -1.4e9
    assert m["camera_t0_s"] == epoch_s
    lo, hi = m["offset_ci_s"]
    assert lo <= m["offset_s"] <= hi and hi - lo < 1.0
    assert m["mse_trans_m2"] == pytest.approx(rel["mse_trans_m2"], rel=1e-4)
    # the outputs map the user's epoch camera times to GPS time with that one offset
    aligned = np.genfromtxt(tmp_path / "o" / "aligned_vo.csv", delimiter=",", names=True)
    assert aligned["t_camera_s"][0] == pytest.approx(epoch_s, abs=1e-6)
    assert aligned["t_gps_s"][0] == pytest.approx(m["offset_s"], abs=1e-6)
    # and georef with that offset by hand (GPS time of frame 0) reproduces the evaluation
    r = run_geovo("georef", "--poses", epoch_file, "--gps", fer_bumble / "gps_track.gpx",
                  "--offset", m["offset_s"], "--out", tmp_path / "g")
    assert r.returncode == 0, r.stderr
    geo = json.loads((tmp_path / "g" / "georef.json").read_text())
    assert geo["offset_s"] == m["offset_s"] and geo["camera_t0_s"] == epoch_s
    # the same absolute errors under the same names (issue 20: names say their alignment)
    assert geo["ape_alignment"] == m["ape_alignment"] == "auto"
    for key in ("ape_auto_rmse_m", "ape_auto_max_m", "ape_se3_rmse_m"):  # se3: auto's check
        assert geo[key] == pytest.approx(m[key], rel=1e-6), key


def test_tum_poses_carry_their_own_times(fer_bumble, tmp_path):
    # The same VO written as TUM with its key-frame times must give the same offset as the
    # KITTI file + frame-time file: format detected by column count, no --frame-times.
    from geovo.io.poses import write_tum_trajectory

    cfg = EvaluateConfig(frame_step=3)
    traj, gps, _ = load_inputs(fer_bumble / "vo" / "libviso2_lcd_corrected.txt",
                               fer_bumble / "gps_track.gpx", fer_bumble / "frame_times.txt", cfg)
    tum = tmp_path / "vo.txt"
    write_tum_trajectory(tum, traj)
    r = run_geovo("evaluate", "--poses", tum, "--gps", fer_bumble / "gps_track.gpx",
                  "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    ref = evaluate(traj, gps, cfg).metrics
    # TUM is written like numpy.savetxt %.18e (evo's format): times and positions read back
    # exactly, so the answer is the same to float round-off (it was checked to 1e-3 under a
    # wrong "9 significant digits" rationale, loose enough to hide a real difference)
    assert m["offset_s"] == pytest.approx(ref["offset_s"], abs=1e-9)
    assert m["mse_trans_m2"] == pytest.approx(ref["mse_trans_m2"], rel=1e-9)
