"""Per-frame CPU of two geovo source trees, interleaved, with a pose identity check (issue 23).

On a shared machine a before/after comparison is only fair when both run under the
same load: this alternates subprocesses of the two trees (each with its own
PYTHONPATH, pinned with taskset), reverses the order every round, and reports the
median and the minimum over rounds of each stage's per-frame median (CPU ms from the
thread clock, and wall ms), then whether the poses of the two trees are bit for bit
the same (np.array_equal) and the largest difference if not.

    .venv/bin/python benchmarks/bench_vo_ab.py --base /work/main/src --new src --rounds 5

Sequences: KITTI 06 frames 0-50 (1226x370) and the KITTI raw sample drive 0001 at
the size of its calibration (1242x375): the published sample's 6 frames were
downscaled to 497x150, so they are scaled back up (bicubic) into a temporary copy
with the real calibration; the images are blurred, the feature counts real-sized.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

STAGES = ("detection_ms", "matching_ms", "estimation_ms", "ba_ms", "frame_ms", "load_ms")

WORKER = r"""
import json, os, sys
import cv2, numpy as np
from geovo.io.datasets import open_sequence
from geovo.vo import timing
from geovo.vo.config import VOConfig
from geovo.vo.pipeline import run_vo
path, n, reps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
cv2.setNumThreads(1)
seq = open_sequence(path)
run_vo(seq, VOConfig(max_frames=3))  # numba cache load outside the timing
res = {}
for clock in ("cpu", "wall"):
    timing.use_cpu_clock(clock == "cpu")
    runs = []
    for _ in range(reps):
        r = run_vo(seq, VOConfig(max_frames=n))
        d = {k: float(np.median(getattr(r, k)[1:])) for k in
             ("detection_ms", "matching_ms", "estimation_ms", "ba_ms", "load_ms")}
        d["frame_ms"] = float(np.median(r.frame_ms[1:]))
        runs.append(d)
    res[clock] = {k: float(np.median([d[k] for d in runs])) for k in runs[0]}
np.save(out + ".npy", r.trajectory.poses)
with open(out + ".json", "w") as fh:
    json.dump(res, fh)
"""


def raw_at_calibration_size(data: Path, tmp: Path) -> Path:
    """The raw sample drive with its images scaled up to S_rect (1242x375)."""
    import cv2

    src = data / "kitti-raw" / "2011_09_26"
    dst = tmp / "2011_09_26"
    dst.mkdir(parents=True)
    for f in src.glob("*.txt"):
        shutil.copy(f, dst / f.name)
    d0 = src / "2011_09_26_drive_0001_sync"
    d1 = dst / d0.name
    shutil.copytree(d0 / "oxts", d1 / "oxts")
    for cam in ("image_00", "image_01"):
        (d1 / cam / "data").mkdir(parents=True)
        shutil.copy(d0 / cam / "timestamps.txt", d1 / cam / "timestamps.txt")
        for p in sorted((d0 / cam / "data").glob("*.png")):
            im = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            cv2.imwrite(str(d1 / cam / "data" / p.name),
                        cv2.resize(im, (1242, 375), interpolation=cv2.INTER_CUBIC))
    return d1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="src folder of the reference")
    ap.add_argument("--new", type=Path, required=True, help="src folder of the candidate")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cpu", default="0", help="taskset core list")
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "GEOVO_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")))
    args = ap.parse_args()
    trees = {"base": args.base.resolve(), "new": args.new.resolve()}
    env0 = {**os.environ, **{v: "1" for v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS",
                                                "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}}
    with tempfile.TemporaryDirectory(prefix="geovo-ab-") as tmp:
        tmp = Path(tmp)
        worker = tmp / "worker.py"
        worker.write_text(WORKER)
        seqs = {"KITTI 06 0-50 (1226x370)": (args.data / "kitti-odometry" / "06", 51, 3),
                "KITTI raw 0001 (1242x375)": (raw_at_calibration_size(args.data, tmp), 6, 9)}
        out = {s: {k: [] for k in trees} for s in seqs}
        poses = {}
        for rnd in range(args.rounds):
            order = list(trees) if rnd % 2 == 0 else list(trees)[::-1]
            for s, (path, n, reps) in seqs.items():
                for k in order:
                    stem = str(tmp / f"{k}-{len(poses)}")
                    subprocess.run(["taskset", "-c", args.cpu, sys.executable, str(worker),
                                    str(path), str(n), str(reps), stem],
                                   env={**env0, "PYTHONPATH": str(trees[k])}, check=True)
                    out[s][k].append(json.loads(Path(stem + ".json").read_text()))
                    poses[(s, k)] = np.load(stem + ".npy")
    for s in seqs:
        print(f"\n{s}: per-frame medians, {args.rounds} interleaved rounds")
        print(f"{'':16}" + "".join(f"{k[:-3]:>11}" for k in STAGES))
        for label, clock, agg in (("cpu median", "cpu", np.median), ("cpu min", "cpu", np.min),
                                  ("wall median", "wall", np.median)):
            v = {k: {st: float(agg([x[clock][st] for x in out[s][k]])) for st in STAGES}
                 for k in trees}
            for k in trees:
                print(f"{label + ' ' + k:16}" + "".join(f"{v[k][st]:11.2f}" for st in STAGES))
            print(f"{label + ' new/base':16}" + "".join(
                f"{v['new'][st] / max(v['base'][st], 1e-9):11.3f}" for st in STAGES))
        a, b = poses[(s, "base")], poses[(s, "new")]
        print(f"poses bit for bit: {np.array_equal(a, b)}; max |dt| "
              f"{np.abs(a[:, :3, 3] - b[:, :3, 3]).max():.3g} m, max |dR| "
              f"{np.abs(a[:, :3, :3] - b[:, :3, :3]).max():.3g}")


if __name__ == "__main__":
    main()
