"""`geovo simulate drive --no-render` time for 10/20/40-minute drives, and the ratios.

Issue 23's targets: the 1200 s drive (10,000 key-frames of simulated VO) in <= 60 s,
and the time linear in the drive's length (ratios 20/10 and 40/20 near 2). Each
drive runs end to end in a fresh process (`python -m geovo simulate drive
--no-render --duration-s D`, start-up and file writing included), wall and CPU
time. Other processes change the numbers: each line shows the load average;
take final figures on a quiet machine.

    .venv/bin/python benchmarks/bench_sim_drive.py [DURATION_S ...]   (default 600 1200 2400)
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


def run(duration_s: float, out: Path) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one drive."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "geovo", "simulate", "drive", "--no-render",
         "--duration-s", str(duration_s), "--out", str(out)],
        check=True, stdout=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("durations_s", nargs="*", type=float, default=[600.0, 1200.0, 2400.0],
                    help="drive durations [s] (default 600 1200 2400)")
    durations = ap.parse_args(argv).durations_s
    with tempfile.TemporaryDirectory() as tmp:
        run(10.0, Path(tmp) / "warm")  # numba's compile / cache load, once
        rows = []
        for d in durations:
            wall, cpu = run(d, Path(tmp) / f"d{d:g}")
            rows.append((d, wall, cpu))
            print(f"{d:7.0f} s drive: wall {wall:7.1f} s  cpu {cpu:7.1f} s  "
                  f"(load {os.getloadavg()[0]:.1f})", flush=True)
    for (d0, w0, c0), (d1, w1, c1) in zip(rows, rows[1:], strict=False):
        print(f"{d1:g} s / {d0:g} s: length x{d1 / d0:.2f}, wall x{w1 / w0:.2f}, "
              f"cpu x{c1 / c0:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
