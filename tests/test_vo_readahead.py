"""The VO's read-ahead (issue 23): --workers N gives the poses of --workers 1, bit for bit.

Loading and detection of later frames run on threads; everything that depends on the
order runs on the calling thread in the same order, so equality here is exact (no
tolerance): any difference would mean a stage saw other inputs. Also: a worker's error
reaches the caller as the sequential loop's error, an interrupt stops the threads, the
read-ahead stays bounded, a streamed reader is loaded one frame at a time in order, and
the CLI refuses bad --workers values in words.
"""

from __future__ import annotations

import json
import textwrap
import threading
import time

import numpy as np
import pytest

from geovo.errors import ConfigError, DataError
from geovo.io.datasets import StereoSequence, open_sequence
from geovo.vo import VOConfig
from geovo.vo.pipeline import run_to_dir, run_vo
from geovo.vo.readahead import ReadAhead, available_cores
from test_evaluate_cli import assert_one_line_error, run_geovo
from test_interrupt import _interrupt


def _assert_same(a, b) -> None:
    np.testing.assert_array_equal(a.trajectory.poses, b.trajectory.poses)
    for name in ("frame_index", "n_matches", "n_inliers", "failed", "rematched", "key_frame"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.reasons == b.reasons
    if a.smoothed is not None:
        np.testing.assert_array_equal(a.smoothed.poses, b.smoothed.poses)


class _Recording(StereoSequence):
    """A real sequence's frames, recording load order and overlap; optionally failing."""

    def __init__(self, base: StereoSequence, n: int, concurrent: bool, fail_at: int | None = None,
                 delay_s: float = 0.0):
        super().__init__("recording", base.camera, base.timestamps_s[:n], None)
        self.base, self.fail_at, self.delay_s = base, fail_at, delay_s
        self.concurrent_loads = concurrent
        self.order: list[int] = []
        self.active = 0
        self.max_active = 0
        self._lock = threading.Lock()

    def _load_pair(self, i):
        with self._lock:
            self.order.append(i)
            self.active += 1
            self.max_active = max(self.max_active, self.active)
        try:
            time.sleep(self.delay_s)
            if i == self.fail_at:
                raise DataError(f"frame{i:06d}.png: cannot decode image (test)")
            return self.base.load_pair(i)
        finally:
            with self._lock:
                self.active -= 1


def _readahead_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("geovo-readahead")]


def test_kitti06_workers_give_identical_poses(kitti06):
    seq = open_sequence(kitti06)
    cfg = VOConfig(max_frames=20)
    one = run_vo(seq, cfg, workers=1)
    assert one.failures == 0
    _assert_same(run_vo(seq, cfg, workers=2), one)
    assert not _readahead_threads()


def test_klt_and_parallax_identical(kitti06):
    # the klt front end's detect() and the parallax policy's non-key-frames go the same way
    seq = open_sequence(kitti06)
    # thresholds above KITTI 06's ~1.2 m per frame: frames 2, 4 are matched to the frame before
    kf = {"policy": "parallax", "parallax_px": 100.0, "min_motion_m": 2.0, "max_skipped": 1}
    for cfg in (VOConfig(max_frames=5, frontend="klt"),
                VOConfig.model_validate({"max_frames": 6, "keyframes": kf})):
        one = run_vo(seq, cfg, workers=1)
        _assert_same(run_vo(seq, cfg, workers=2), one)
    assert not one.key_frame.all()


def test_demo_drive_identical(tmp_path):
    # the demo's embedded synthetic street, rendered small (0.5 s, 320x240), every 3rd frame
    from geovo.sim.config import DriveConfig
    from geovo.sim.drive import generate_drive

    base = DriveConfig()
    cfg = DriveConfig.model_validate({
        "rig": {**base.rig.model_dump(), "width_px": 320, "height_px": 240, "f_px": 245.61,
                "cx_px": 160.0, "cy_px": 120.0},
        "motion": {**base.motion.model_dump(), "duration_s": 0.5}})
    generate_drive(tmp_path / "drive", cfg)
    vo = VOConfig(frame_step=3)
    s1 = run_to_dir(tmp_path / "drive", tmp_path / "w1", vo, workers=1)
    s2 = run_to_dir(tmp_path / "drive", tmp_path / "w2", vo, workers=2)
    assert s1["frames"] == s2["frames"] == 5 and s1["failures"] == 0
    for name in ("poses_kitti.txt", "poses_tum.txt"):
        assert (tmp_path / "w2" / name).read_bytes() == (tmp_path / "w1" / name).read_bytes()


@pytest.mark.parametrize("concurrent", [True, False])
def test_worker_error_reaches_the_caller(kitti06, concurrent):
    seq = _Recording(open_sequence(kitti06), 12, concurrent, fail_at=6)
    with pytest.raises(DataError, match=r"frame000006\.png: cannot decode image"):
        run_vo(seq, VOConfig(), workers=2)
    assert not _readahead_threads()  # the pool is shut down, nothing left running


def test_detect_error_in_worker(kitti06):
    # a right image of another size: the front end's check runs on the worker thread
    class Cropped(_Recording):
        def _load_pair(self, i):
            left, right = super()._load_pair(i)
            return (left, right[:, :-4]) if i == 3 else (left, right)

    seq = Cropped(open_sequence(kitti06), 6, True)
    with pytest.raises(DataError, match="left is 1226x370 but right is 1222x370"):
        run_vo(seq, VOConfig(), workers=2)


def test_interrupt_stops_the_threads(kitti06):
    seq = _Recording(open_sequence(kitti06), 30, True)

    def progress(done, total):
        if done == 4:
            raise KeyboardInterrupt

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        run_vo(seq, VOConfig(), progress, workers=2)
    assert not _readahead_threads()
    # read-ahead bounded: 4 frames consumed, at most 2 x 2 more started
    assert len(seq.order) <= 4 + 4
    assert time.perf_counter() - t0 < 60  # no hang (a frame takes ~0.1 s here)


def test_streamed_reader_loads_one_at_a_time_in_order(kitti06):
    seq = _Recording(open_sequence(kitti06), 10, False, delay_s=0.01)
    res = run_vo(seq, VOConfig(), workers=3)
    assert seq.order == list(range(10)) and seq.max_active == 1
    _assert_same(res, run_vo(_Recording(open_sequence(kitti06), 10, False), VOConfig()))


def test_readahead_bounded_and_in_order(kitti06):
    seq = _Recording(open_sequence(kitti06), 16, True)
    seen = []
    with ReadAhead(seq, range(0, 16, 2), lambda left, right: None, workers=2, ahead=3) as feed:
        for frame in feed:
            time.sleep(0.02)  # a slow consumer: the workers must not run away
            seen.append(frame.index)
            assert len(seq.order) <= len(seen) + 3
    assert seen == list(range(0, 16, 2))
    assert sorted(seq.order) == seen


def test_bad_workers_in_library(kitti06):
    seq = open_sequence(kitti06)
    for bad in (0, -1, 1.5, "2"):
        with pytest.raises(ConfigError, match=r"workers: expected an integer >= 1"):
            run_vo(seq, VOConfig(max_frames=2), workers=bad)
    assert available_cores() >= 1


@pytest.mark.parametrize("value, words", [  # typer's range and type checks, in its words
    ("0", "greater than or equal to 1"),
    ("-1", "greater than or equal to 1"),
    ("abc", "should be a valid integer"),
])
def test_cli_bad_workers(kitti06, tmp_path, value, words):
    r = run_geovo("run", kitti06, "--workers", value, "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "'--workers'" in lines[0] and words in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


def test_cli_workers_and_corrupt_frame(kitti06, tmp_path):
    # a KITTI folder of 6 real frames whose frame 4 is not a PNG: one line, exit 1
    ds = tmp_path / "ds"
    for cam in ("image_0", "image_1"):
        (ds / cam).mkdir(parents=True)
        for i in range(6):
            (ds / cam / f"{i:06d}.png").symlink_to(kitti06 / cam / f"{i:06d}.png")
    (ds / "calib.txt").symlink_to(kitti06 / "calib.txt")
    (ds / "times.txt").write_text("".join(f"{0.1 * i:.1f}\n" for i in range(6)))
    ok = run_geovo("run", ds, "--workers", "2", "--out", tmp_path / "ok")
    assert ok.returncode == 0, ok.stderr
    assert "6 key-frames" in ok.stderr and "ms/frame wall on 2 threads" in ok.stderr
    summary = json.loads((tmp_path / "ok" / "summary.json").read_text())
    assert summary["workers"] == 2 and summary["wall_ms_per_frame"] > 0
    (ds / "image_1" / "000004.png").unlink()
    (ds / "image_1" / "000004.png").write_bytes(b"not a png")
    r = run_geovo("run", ds, "--workers", "2", "--out", tmp_path / "bad")
    assert_one_line_error(r, "image_1/000004.png", "cannot decode image")
    assert not (tmp_path / "bad").exists()


# geovo run --workers 2 whose loads from frame 3 on are slow (a worker is inside a load
# and the main thread waits for a frame when SIGINT comes): one line, exit 130, no hang.
SLOW_LOADS = textwrap.dedent("""
    import sys, time
    from geovo import cli
    from geovo.io.datasets.kitti_odometry import KittiOdometrySequence as K

    real = K._load_pair

    def slow(self, i):
        if i == 3:
            print("ready", flush=True)
        if i >= 3:
            time.sleep(0.5)
        return real(self, i)

    K._load_pair = slow
    sys.argv = ["geovo", "run", sys.argv[1], "--workers", "2", "--out", sys.argv[2]]
    cli.main()
""")


def test_ctrl_c_with_workers(kitti06, tmp_path):
    t0 = time.perf_counter()
    r = _interrupt(SLOW_LOADS, str(kitti06), str(tmp_path / "run"), timeout_s=60)
    assert r.returncode == 130, r.stderr
    assert [ln for ln in r.stderr.splitlines() if ln.strip()] == ["geovo: interrupted"]
    assert list(tmp_path.iterdir()) == []
    assert time.perf_counter() - t0 < 60
