"""geovo's VO against libviso2, one core each, interleaved in one run (issue 23, point 1).

Per sequence and repeat: libviso2 (a C++ reference binary, `taskset -c CORE`) runs over the
frames, then geovo (this process, pinned to the same core, numba/BLAS/OpenCV one thread)
over the same frames. The table gives the median ms/frame of each over the repeats
(min..max), the ratio geovo/libviso2 (issue 23 asks <= 0.5) and both trajectories'
accuracy against the ground truth with geovo's own metrics (`evaluate_against`: RPE over
10-frame windows in % and deg/m, ATE after an SE(3) fit).

What is timed, per frame, medians over frames 1.. (frame 0 has nothing to match):
- libviso2: one `VisualOdometryStereo::process()` call (feature extraction of both images,
  quad matching, bucketing, RANSAC + Gauss-Newton), images already in memory;
- geovo: the VO's own work, `VOResult.frame_ms` = detection + matching + estimation +
  windowed BA, image decoding excluded (the figure benchmarks/bench_vo.py reports).
Both as wall time (steady clock / perf_counter) and as the thread's CPU time; the ratio is
given for each. Why interleaved: the machine is shared and noisy (the same run varies by
20-30 % from minute to minute), so the two are measured in the same minutes, repeat after
repeat, and the ratio is also given per repeat (median of the per-repeat ratios).

Sequences: `kitti06` = KITTI odometry 06 frames 0-50 ($GEOVO_DATA/kitti-odometry/06);
`raw` = $GEOVO_DATA/kitti-raw/2011_09_26/2011_09_26_drive_0001_sync, all frames. That
sample's images were downscaled to 497x150 by its publisher and geovo's KITTI raw reader
refuses them (they disagree with S_rect 1242x375); the bench then scales the calibration to
the image size (a labelled fallback, 6 frames: a smoke check, not the issue's 1242x375
drive) with the OXTS-derived camera poses of geovo's reader as ground truth. Full-size
drives: `--drive PATH` (repeatable; anything `geovo.io.datasets.open_sequence` reads).

Building the libviso2 reference (GPL: keep it OUTSIDE this repository, never commit it):
1. Sources: Andreas Geiger's libviso2 (the 2012 release: src/matcher.{h,cpp},
   viso.{h,cpp}, viso_stereo.{h,cpp}, matrix.{h,cpp}, filter.{h,cpp}, triangle.{h,cpp};
   the SSE version, not a NEON port) in e.g. /work/libviso2-ref/src/. Upstream's
   triangle.cpp is Shewchuk's Triangle 1.6 with REAL=float; the original triangle.c 1.6
   (e.g. from the PyPI `triangle` sdist) does the same compiled as C with
   `-DTRILIBRARY -DSINGLE -DREAL=float -DANSI_DECLARATORS -DNO_TIMER -DVOID=void`, behind a
   header that declares `triangulateio` (float) and `triangulate()`/`trifree()` extern "C".
2. Compile every .cpp with upstream's flags, `g++ -O3 -msse3 -c` (gcc 12 here), and link
   with a driver of your own (libpng is only for upstream's demo, not needed).
3. The driver (`viso_bench f cu cv base list.txt out.txt`): reads list.txt (one frame per
   line, "left.pgm right.pgm", 8-bit binary PGM), loads ALL images first, then for each frame
   calls `VisualOdometryStereo::process(left, right, dims)` with libviso2's default
   parameters (only `calib.f/cu/cv` and `base` set, as upstream's demo), timing each call
   with std::chrono::steady_clock and CLOCK_THREAD_CPUTIME_ID, accumulates
   `pose = pose * Matrix::inv(viso.getMotion())` on success (as the demo; a failed frame
   keeps the pose) and writes one line per frame to out.txt:
   `wall_ms cpu_ms r00 r01 r02 t0 r10 r11 r12 t1 r20 r21 r22 t2 ok` (ok = 1/0).
This bench writes the PGMs itself (from `load_pair`, the images geovo sees) into a
temporary folder.

    taskset -c 0 .venv/bin/python benchmarks/bench_vs_libviso2.py \
        --libviso2 /work/libviso2-ref/viso_bench [--repeats 5] [--sequences kitti06,raw]
"""

from __future__ import annotations

import os
import sys

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from geovo.errors import DataError  # noqa: E402
from geovo.io.datasets import StereoSequence, open_sequence  # noqa: E402
from geovo.types import StereoCamera, Trajectory  # noqa: E402
from geovo.vo import timing  # noqa: E402
from geovo.vo.config import VOConfig  # noqa: E402
from geovo.vo.pipeline import evaluate_against, run_vo  # noqa: E402

TARGET_RATIO = 0.5  # issue 23: geovo <= 0.5x libviso2's median ms/frame
RAW_SAMPLE = Path("kitti-raw") / "2011_09_26" / "2011_09_26_drive_0001_sync"


class ScaledRawSample(StereoSequence):
    """A KITTI raw sync drive whose images were downscaled after rectification: the
    rectified camera scaled to the image size, OXTS ground truth from geovo's reader."""

    concurrent_loads = True

    def __init__(self, drive: Path) -> None:
        from geovo.io.datasets.base import list_images, read_gray
        from geovo.io.datasets.kitti_odometry import (
            camera_from_projections,
            projection,
            read_kitti_calib,
        )
        from geovo.io.datasets.kitti_raw import kitti_raw_ground_truth
        from geovo.io.gps.oxts import read_stamps_ns

        calib_path = drive.parent / "calib_cam_to_cam.txt"
        calib = read_kitti_calib(calib_path)
        w_rect, h_rect = (int(v) for v in calib["S_rect_00"])
        cam = camera_from_projections(projection(calib, "P_rect_00", calib_path),
                                      projection(calib, "P_rect_01", calib_path),
                                      w_rect, h_rect, calib_path)
        self.left_paths = list_images(drive / "image_00" / "data")
        self.right_paths = list_images(drive / "image_01" / "data")
        h, w = read_gray(self.left_paths[0]).shape
        sx, sy = w / w_rect, h / h_rect
        self.scale = (sx, sy)
        camera = StereoCamera(cam.f_px * sx, cam.cx_px * sx, cam.cy_px * sy, cam.baseline_m,
                              w, h)
        ns = read_stamps_ns(drive / "image_00" / "timestamps.txt")[: len(self.left_paths)]
        t_s = (ns - ns[0]).astype(np.float64) * 1e-9
        gt = Trajectory(kitti_raw_ground_truth(drive, ns), t_s)
        super().__init__(f"kitti-raw/{drive.name} (downscaled sample)", camera, t_s, gt)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        from geovo.io.datasets.base import read_gray

        return read_gray(self.left_paths[i]), read_gray(self.right_paths[i])


def open_raw(drive: Path) -> tuple[StereoSequence, str]:
    """geovo's reader; for the downscaled shared sample, the labelled scaled fallback."""
    try:
        return open_sequence(drive), ""
    except DataError as err:
        if "resized images?" not in str(err):
            raise
        seq = ScaledRawSample(drive)
        sx, sy = seq.scale
        return seq, (f"geovo's reader refuses it ({err}); this bench scales the rectified "
                     f"calibration by {sx:.4f} x {sy:.4f} to the images")


def export_pgm(seq: StereoSequence, n: int, folder: Path) -> Path:
    """The first n stereo pairs as 8-bit PGMs (the images geovo sees) + the driver's list."""
    lines = []
    for i in range(n):
        left, right = seq.load_pair(i)
        pair = []
        for side, img in (("l", left), ("r", right)):
            p = folder / f"{side}{i:06d}.pgm"
            if not cv2.imwrite(str(p), img):
                sys.exit(f"cannot write {p}")
            pair.append(str(p))
        lines.append(" ".join(pair))
    listing = folder / "list.txt"
    listing.write_text("\n".join(lines) + "\n")
    return listing


def run_libviso2(binary: Path, cam: StereoCamera, listing: Path, out: Path, core: int,
                 n: int) -> dict:
    cmd = ["taskset", "-c", str(core), str(binary), repr(cam.f_px), repr(cam.cx_px),
           repr(cam.cy_px), repr(cam.baseline_m), str(listing), str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{binary} failed (exit {proc.returncode}): {proc.stderr.strip()}")
    rows = np.loadtxt(out, ndmin=2)
    if rows.shape != (n, 15):
        sys.exit(f"{out}: expected {n} rows of 15 numbers from {binary}, got {rows.shape}")
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :4] = rows[:, 2:14].reshape(n, 3, 4)
    return {"wall": rows[:, 0], "cpu": rows[:, 1], "poses": poses, "ok": rows[:, 14] > 0.5}


def run_geovo(seq: StereoSequence, cfg: VOConfig, cpu_clock: bool):
    timing.use_cpu_clock(cpu_clock)
    try:
        return run_vo(seq, cfg)
    finally:
        timing.use_cpu_clock(False)


def accuracy(seq: StereoSequence, res) -> tuple[dict, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ev = evaluate_against(seq, res)
    return ev, [str(w.message) for w in caught]


def _fmt(v: float | None, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def _acc_cells(ev: dict) -> str:
    rpe = ev.get("rpe_translation_percent")
    rot = ev.get("rpe_rotation_deg_per_m")
    return (f"{_fmt(rpe and rpe['mean'], '6.2f'):>6} {_fmt(rot and rot['mean'], '7.4f'):>7} "
            f"{ev['ape_se3_rmse_m']:6.3f}")


def _span(x: list[float]) -> str:
    return f"{np.median(x):6.1f} [{min(x):5.1f}..{max(x):5.1f}]"


def bench_sequence(title: str, seq: StereoSequence, n: int, note: str, args) -> None:
    cfg = VOConfig(max_frames=n)
    run_vo(seq, VOConfig(max_frames=min(n, 4)))  # numba cache load outside the timing
    with tempfile.TemporaryDirectory(prefix="geovo-libviso2-") as tmp:
        listing = export_pgm(seq, n, Path(tmp))
        out = Path(tmp) / "out.txt"
        run_libviso2(args.libviso2, seq.camera, listing, out, args.core, n)  # warm caches
        t: dict[str, list[float]] = {k: [] for k in ("lv_wall", "lv_cpu", "gv_wall", "gv_cpu",
                                                      "r_wall", "r_cpu")}
        stages: dict[str, list[float]] = {}
        for _ in range(args.repeats):
            lv = run_libviso2(args.libviso2, seq.camera, listing, out, args.core, n)
            gv = run_geovo(seq, cfg, False)
            gv_cpu = run_geovo(seq, cfg, True)
            t["lv_wall"].append(float(np.median(lv["wall"][1:])))
            t["lv_cpu"].append(float(np.median(lv["cpu"][1:])))
            t["gv_wall"].append(float(np.median(gv.frame_ms[1:])))
            t["gv_cpu"].append(float(np.median(gv_cpu.frame_ms[1:])))
            t["r_wall"].append(t["gv_wall"][-1] / t["lv_wall"][-1])
            t["r_cpu"].append(t["gv_cpu"][-1] / t["lv_cpu"][-1])
            for name in ("detection_ms", "matching_ms", "estimation_ms", "ba_ms"):
                v = getattr(gv_cpu, name)
                if v is not None:
                    stages.setdefault(name, []).append(float(np.median(v[1:])))
    if len(gv.frame_index) != n or not np.array_equal(gv.frame_index, np.arange(n)):
        sys.exit(f"{title}: geovo used frames {gv.frame_index}, libviso2 0..{n - 1}")
    lv_res = replace(gv, trajectory=Trajectory(lv["poses"], gv.trajectory.timestamps_s))
    gv_ev, gv_warn = accuracy(seq, gv)
    lv_ev, lv_warn = accuracy(seq, lv_res)

    cam = seq.camera
    print(f"\n{title}: {n} frames {cam.width_px}x{cam.height_px}, f={cam.f_px:.1f} px, "
          f"b={cam.baseline_m:.4f} m; {args.repeats} interleaved repeat(s), core {args.core}")
    if note:
        print(f"  note: {note}")
    hdr = (f"{'':9} | {'wall ms/frame [min..max]':>25} | {'cpu ms/frame [min..max]':>25} | "
           f"{'fail':>4} | {'RPE10%':>6} {'deg/m':>7} {'ATE m':>6}")
    print(hdr)
    print("-" * len(hdr))
    lv_fail = int((~lv["ok"][1:]).sum())
    print(f"{'libviso2':9} | {_span(t['lv_wall']):>25} | {_span(t['lv_cpu']):>25} | "
          f"{lv_fail:4d} | {_acc_cells(lv_ev)}")
    print(f"{'geovo':9} | {_span(t['gv_wall']):>25} | {_span(t['gv_cpu']):>25} | "
          f"{gv.failures:4d} | {_acc_cells(gv_ev)}")
    for clock in ("wall", "cpu"):
        r = t[f"r_{clock}"]
        of_medians = np.median(t[f"gv_{clock}"]) / np.median(t[f"lv_{clock}"])
        verdict = "meets" if np.median(r) <= TARGET_RATIO else "misses"
        print(f"  ratio geovo/libviso2 ({clock}): x{of_medians:.2f} of the medians; per repeat "
              f"median x{np.median(r):.2f} [{min(r):.2f}..{max(r):.2f}] -> {verdict} the "
              f"issue-23 target <= {TARGET_RATIO}")
    print("  geovo stages (cpu ms, median of repeats): " + ", ".join(
        f"{k.removesuffix('_ms')} {np.median(v):.1f}" for k, v in stages.items()))
    for who, msgs in (("geovo", gv_warn), ("libviso2", lv_warn)):
        for m in dict.fromkeys(msgs):
            print(f"  accuracy warning ({who}): {m}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--libviso2", type=Path, required=True,
                    help="the libviso2 driver binary (built outside the repo, see the top of "
                         "this file)")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved repeats per sequence")
    ap.add_argument("--sequences", default="kitti06,raw",
                    help="comma-separated: kitti06 (KITTI 06 frames 0-50), raw (the shared "
                         "KITTI raw sample, all frames)")
    ap.add_argument("--drive", type=Path, action="append", default=[],
                    help="another sequence geovo reads (e.g. a full-size KITTI raw drive); "
                         "repeatable")
    ap.add_argument("--max-frames", type=int, default=None,
                    help="frames used of each --drive and of raw (default: all)")
    ap.add_argument("--core", type=int, default=0, help="the one core both run on")
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "GEOVO_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")))
    args = ap.parse_args()
    if not (args.libviso2.is_file() and os.access(args.libviso2, os.X_OK)):
        print(f"libviso2 binary not found or not executable: {args.libviso2} -- build it outside "
              "the repository as the top of benchmarks/bench_vs_libviso2.py describes",
              file=sys.stderr)
        sys.exit(1)
    args.libviso2 = args.libviso2.resolve()
    wanted = [s.strip() for s in args.sequences.split(",") if s.strip()]
    unknown = set(wanted) - {"kitti06", "raw"}
    if unknown:
        sys.exit(f"--sequences: unknown {sorted(unknown)}; expected kitti06 and/or raw")
    if args.repeats < 1:
        sys.exit("--repeats must be >= 1")
    os.sched_setaffinity(0, {args.core})
    cv2.setNumThreads(1)
    print(f"one core ({args.core}) for both; numba/BLAS/OpenCV threads 1; "
          f"libviso2 binary {args.libviso2}")
    sets = []
    if "kitti06" in wanted:
        sets.append(("KITTI 06 frames 0-50", open_sequence(args.data / "kitti-odometry" / "06"),
                     51, ""))
    if "raw" in wanted:
        seq, note = open_raw(args.data / RAW_SAMPLE)
        sets.append((seq.name, seq, len(seq), note))
    for drive in args.drive:
        seq = open_sequence(drive)
        sets.append((seq.name, seq, len(seq), ""))
    for title, seq, n, note in sets:
        if args.max_frames is not None and not title.startswith("KITTI 06"):
            n = min(n, args.max_frames)
        bench_sequence(title, seq, min(n, len(seq)), note, args)


if __name__ == "__main__":
    main()
