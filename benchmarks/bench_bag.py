"""Peak memory of `geovo run` on ROS bags of 100 and 1,000 stereo frames (flat = streamed).

Writes ROS 1 bags (mono8 Image + camera_info) from KITTI 06 frames played
forward and back (0..50..0..., so the motion stays continuous), runs
`python -m geovo run BAG` in a child process for each and prints the child's
peak RSS (ru_maxrss) and wall time. The 1,000-frame bag is ~0.9 GB; the VO on
it takes minutes on a loaded machine, so run this once.

    GEOVO_DATA=/work/shared/data python benchmarks/bench_bag.py [--frames 100 1000]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from geovo.io.bag_write import write_stereo_bag
from geovo.io.datasets.kitti_odometry import KittiOdometrySequence


def _frames(src: KittiOdometrySequence, n: int):
    period = 2 * (len(src) - 1)
    t0 = 1_317_600_000 * 10**9
    for k in range(n):
        j = k % period
        i = j if j < len(src) else period - j
        yield t0 + k * 100_000_000, *src.load_pair(i)


def _peak_rss_child_mb(cmd: list[str]) -> tuple[float, float]:
    """(peak RSS of the child in MB, wall seconds); one fresh child per call."""
    t = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # grandchild so ru_maxrss of RUSAGE_CHILDREN is this run's alone
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if r.returncode != 0:
            sys.stderr.write(r.stderr[-2000:])
        os._exit(r.returncode)
    _, status, usage = os.wait4(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"run failed: {' '.join(cmd)}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "GEOVO_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")))
    args = ap.parse_args()
    src = KittiOdometrySequence(args.data / "kitti-odometry" / "06")
    calib = np.loadtxt(src.root / "calib.txt", usecols=range(1, 13))
    p0, p1 = calib[0].reshape(3, 4), calib[1].reshape(3, 4)
    print(f"machine: {os.cpu_count()} cores, shared with other jobs (timings are noisy)")
    with tempfile.TemporaryDirectory(prefix="geovo-bench-bag-") as tmp:
        for n in args.frames:
            bag = Path(tmp) / f"kitti06_x{n}.bag"
            t = time.perf_counter()
            write_stereo_bag(bag, "ros1", _frames(src, n), p0, p1)
            w_s = time.perf_counter() - t
            rss_mb, run_s = _peak_rss_child_mb(
                [sys.executable, "-m", "geovo", "run", str(bag), "--out", str(Path(tmp) / f"o{n}")])
            size_mb = bag.stat().st_size / 2**20
            print(f"{n:5d} frames: bag {size_mb:7.1f} MB (written in {w_s:5.1f} s), geovo run "
                  f"peak RSS {rss_mb:7.1f} MB, {run_s:6.1f} s ({run_s / n * 1e3:.0f} ms/frame)")
            bag.unlink()
    self_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"self peak RSS (writer) {self_mb:.1f} MB")


if __name__ == "__main__":
    main()
