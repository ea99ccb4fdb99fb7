"""Speed, memory and accuracy of geovo's VO on KITTI 06 frames 0-50 (issue 4 targets).

Prints ms per frame per stage (median over frames, excluding image decoding),
the ratio to libviso2's 22 ms, first-call (numba load/compile) time separately,
peak RSS and RSS growth over the sequence, and RPE / ATE against ground truth
for every front end / estimator / floor requested. One core by default:

    taskset -c 0 .venv/bin/python benchmarks/bench_vo.py            # default config
    taskset -c 0 .venv/bin/python benchmarks/bench_vo.py --grid     # 2x2x2 grid
    .venv/bin/python benchmarks/bench_vo.py --cold                  # numba compile time
    taskset -c 0 .venv/bin/python benchmarks/bench_vo.py --issue13 \
        --drive DRIVE --drive-truth TRUTH/poses_true.txt [--drive D2 --drive-truth T2 ...]
    taskset -c 0 .venv/bin/python benchmarks/bench_vo.py --turns

--issue13 prints the table of issue 13's variants (feature tracks, windowed BA and its
output, sub-pixel method, rematch, key-frame policy) against the VO before issue 13,
interleaved in one process, on KITTI 06 0-50 and on rendered `geovo simulate drive`
recordings: DRIVE is a rendered drive, TRUTH a `--no-render` run of the same config with
"keyframe_step": 1 (one true pose per frame). --turns sweeps turn onsets between
key-frames for the rematch modes (wide, rotation-first homography, 5-point).

Targets (libviso2, -O3 SSE, same machine): 22 ms/frame, RPE 0.9 % and
0.027 deg/m over all 10-frame windows, ATE after SE(3) 0.13 m.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
if "--cold" in sys.argv:  # a fresh numba cache: the first call really compiles
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="geovo-numba-")

import resource  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from geovo.io.datasets import open_sequence  # noqa: E402
from geovo.vo import timing  # noqa: E402
from geovo.vo.config import EstimatorConfig, VOConfig  # noqa: E402
from geovo.vo.estimate import make_estimator  # noqa: E402
from geovo.vo.frontend import make_frontend  # noqa: E402
from geovo.vo.pipeline import evaluate_against, run_vo  # noqa: E402

LIBVISO2_MS = 22.0
TARGET_RPE_PERCENT = 0.9
TARGET_RPE_DEG_PER_M = 0.027
TARGET_ATE_M = 0.13


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def first_call_ms(seq, cfg: VOConfig) -> float:
    """Time of the first frame pair through front end + estimator (numba load/compile)."""
    t0 = time.perf_counter()
    fe = make_frontend(seq.camera, cfg)
    fe.process(*seq.load_pair(0))
    out = fe.process(*seq.load_pair(1))
    make_estimator(cfg.estimator).estimate(out.matches, seq.camera, np.random.default_rng(0))
    return (time.perf_counter() - t0) * 1e3


def _runs(seq, cfg: VOConfig, repeats: int, cpu_clock: bool, rss: list[float]):
    """The run whose per-frame median is the median over `repeats` runs."""

    def progress(done: int, total: int) -> None:
        rss.append(_rss_mb())

    timing.use_cpu_clock(cpu_clock)
    try:
        medians, results = [], []
        for _ in range(repeats):
            rss.clear()
            res = run_vo(seq, cfg, progress)
            results.append(res)
            medians.append(np.median(res.frame_ms[1:]))
    finally:
        timing.use_cpu_clock(False)
    k = int(np.argsort(medians)[len(medians) // 2])
    return results[k], float(medians[k])


def bench(seq, cfg: VOConfig, repeats: int) -> dict:
    rss: list[float] = []
    cpu_res, cpu_ms = _runs(seq, cfg, repeats, True, rss)
    res, wall_ms = _runs(seq, cfg, repeats, False, rss)
    ev = evaluate_against(seq, res)
    q = len(rss) // 5
    return {
        "ms": wall_ms,
        "cpu_ms": cpu_ms,
        "cpu_stage": {n: float(np.median(getattr(cpu_res, n)[1:]))
                      for n in ("detection_ms", "matching_ms", "estimation_ms")},
        "stage": {n: float(np.median(getattr(res, n)[1:]))
                  for n in ("detection_ms", "matching_ms", "estimation_ms", "load_ms")},
        "p90_ms": float(np.percentile(res.frame_ms[1:], 90)),
        "failures": res.failures,
        "rematches": res.rematches,
        "inliers": float(np.median(res.n_inliers[1:])),
        "rss_growth_mb": float(np.median(rss[-q:]) - np.median(rss[q:2 * q])) if q else 0.0,
        "rpe_pct": ev["rpe_translation_percent"]["mean"],
        "rpe_pct_rmse": ev["rpe_translation_percent"]["rmse"],
        "rpe_deg_m": ev["rpe_rotation_deg_per_m"]["mean"],
        "ate_m": ev["ape_se3_rmse_m"],
        "drift_pct": ev["final_drift_percent"],
    }


# Variants of issue 13: each spells out every option that differs between them, so the
# rows stay the same configurations when defaults change. "today" is the VO before issue 13
# (frame-to-frame, parabola sub-pixel); "ba5" the first BA default (issue-13 round 1);
# "default" is VOConfig() as shipped: BA k=5 with chained output, lk in slow frames, far
# points with their signed inverse depth; "default-clamp" the same with the paper's clamp.


def _v(ba: bool = True, window: int = 5, output: str = "chained", sub: str = "parabola",
       rematch: str = "wide", old: bool = False, keyframes: str = "step", floor: str = "clamp",
       **kf) -> dict:
    return {"ba": {"enabled": ba, "window": window, "output": output},
            "estimator": {"floor_policy": floor},
            "matcher": {"prefer_old_tracks": old, "subpixel_method": sub, "rematch": rematch},
            "keyframes": {"policy": keyframes, **kf}}


VARIANTS = {
    "today": _v(ba=False),
    "old-tracks": _v(ba=False, old=True),
    "lk": _v(ba=False, sub="lk"),
    "ba5": _v(output="latest"),
    "ba8": _v(window=8, output="latest"),
    "ba5-chain": _v(),
    "ba5-lk-chain": _v(sub="lk"),
    "default": {},
    "default-5pt": {"matcher": {"rematch": "5-point"}},
    "default-ba3": {"ba": {"window": 3}},
    "default-ba4": {"ba": {"window": 4}},
    "default-old": {"matcher": {"prefer_old_tracks": True}},
    "default-clamp": {"estimator": {"floor_policy": "clamp"}},  # round 2's default
    "today-signed": _v(ba=False, floor="signed"),
    "ba5-chain-px4": _v(keyframes="parallax", parallax_px=4.0, min_motion_m=0.5),
    "ba5-scipy": {**_v(output="latest"), "ba": {"enabled": True, "window": 5,
                                                 "output": "latest", "solver": "scipy"}},
}


def _cfg(name: str, **extra) -> VOConfig:
    return VOConfig.model_validate({**VARIANTS[name], **extra})


def _drive(path: Path, truth: Path):
    """The rendered drive with the truth of every frame (poses_true.txt of a keyframe_step=1
    --no-render run of the same config: the rendered run keeps only every 3rd pose)."""
    from geovo.io.poses import read_kitti_poses

    seq = open_sequence(path)
    gt = read_kitti_poses(truth)
    if len(gt) != len(seq):
        sys.exit(f"{truth}: {len(gt)} poses for {len(seq)} frames of {path}")
    seq.ground_truth = gt.with_timestamps(seq.timestamps_s)
    return seq


def _row(name: str, r: dict, ev: dict) -> str:
    s = r["cpu_stage"]
    seg = ev.get("kitti_segments", {})
    seg_t = seg.get("translation_percent")
    seg_txt = f"{seg_t:5.2f}" if seg_t is not None else "  n/a"
    return (f"{name:13} | {r['cpu_ms']:5.1f} {s['detection_ms']:5.1f} "
            f"{s['matching_ms']:5.1f} {s['estimation_ms']:5.1f} {s['ba_ms']:5.1f} | "
            f"{r['failures']:4d} {r['rematches']:4d} {r['key_frames']:5d} | "
            f"{r['rpe_pct']:5.2f} {r['rpe_deg_m']:6.4f} {r['ate_m']:6.3f} {r['drift_pct']:6.2f} "
            f"{seg_txt} | {r['rss_growth_mb']:6.1f}")


HEADER = (f"{'variant':13} | {'cpu':>5} {'det':>5} {'match':>5} {'est':>5} "
          f"{'ba':>5} | {'fail':>4} {'rem':>4} {'keys':>5} | {'RPE%':>5} {'deg/m':>6} "
          f"{'ATE m':>6} {'drift%':>6} {'seg%':>5} | {'dRSS':>6}")


def bench_variants(seq, names: list[str], repeats: int, max_frames: int | None) -> dict:
    """Every variant, `repeats` rounds interleaved (variant order rotates per round)."""
    for name in names:  # warm numba and the caches outside the timing
        run_vo(seq, _cfg(name, max_frames=4))
    out: dict[str, list] = {n: [] for n in names}
    for rep in range(repeats):
        order = names[rep % len(names):] + names[:rep % len(names)]
        for name in order:
            out[name].append(bench_one(seq, _cfg(name, max_frames=max_frames)))
    best = {}
    for name, runs in out.items():
        k = int(np.argsort([r[0]["cpu_ms"] for r in runs])[len(runs) // 2])
        best[name] = runs[k]
    return best


def bench_one(seq, cfg: VOConfig):
    rss: list[float] = []
    cpu_res, cpu_ms = _runs(seq, cfg, 1, True, rss)
    ev = evaluate_against(seq, cpu_res)
    q = len(rss) // 5
    r = {
        "cpu_ms": cpu_ms,
        "cpu_stage": {n: float(np.median(getattr(cpu_res, n)[1:]))
                      for n in ("detection_ms", "matching_ms", "estimation_ms", "ba_ms")},
        "failures": cpu_res.failures,
        "rematches": cpu_res.rematches,
        "key_frames": int(cpu_res.key_frame.sum()),
        "rss_growth_mb": float(np.median(rss[-q:]) - np.median(rss[q:2 * q])) if q else 0.0,
        "rpe_pct": ev["rpe_translation_percent"]["mean"],
        "rpe_deg_m": ev["rpe_rotation_deg_per_m"]["mean"],
        "ate_m": ev["ape_se3_rmse_m"],
        "drift_pct": ev["final_drift_percent"],
        "per_length": _per_length(seq, cpu_res),
    }
    return r, ev


def _per_length(seq, res) -> dict:
    """KITTI segment error per length (100-800 m) where the drive is long enough, else {}."""
    from geovo import metrics
    from geovo.errors import DataError

    g = seq.ground_truth.poses[res.frame_index]
    g = np.linalg.inv(g[0]) @ g
    dist_m = float(np.linalg.norm(np.diff(g[:, :3, 3], axis=0), axis=1).sum())
    lengths = tuple(L for L in (100, 200, 300, 400, 500, 600, 700, 800) if L < dist_m)
    if not lengths:
        return {}
    try:
        return metrics.kitti_segment_errors(g, res.trajectory.poses, lengths, 10).per_length
    except DataError:
        return {}


def issue13(args) -> None:
    """Table of every variant on KITTI 06 0-50 and the rendered drive, ratios to today."""
    names = args.variants.split(",")
    sets = [("KITTI 06 frames 0-50", open_sequence(args.data / "kitti-odometry" / "06"), 51,
             args.repeats)]
    if len(args.drive) != len(args.drive_truth):
        sys.exit("give one --drive-truth per --drive")
    for drive, truth in zip(args.drive, args.drive_truth, strict=True):
        sets.append((f"rendered drive {drive}", _drive(drive, truth), args.drive_frames, 1))
    print("cpu = this thread's CPU ms per frame (median over frames; stages det/match/est/ba "
          "likewise); keys = key-frames; seg% = mean KITTI segment error over the lengths "
          "the drive allows; dRSS = RSS growth from the 2nd to the last 5th of the run [MB]")
    for title, seq, n, reps in sets:
        # the scipy solver is the slow reference: timed on KITTI only
        use = [v for v in names if not (v.endswith("scipy") and title.startswith("rendered"))]
        res = bench_variants(seq, use, reps, n)
        print(f"\n{title}: {seq!r}, {reps} interleaved round(s)")
        print(HEADER)
        print("-" * len(HEADER))
        for name, (r, ev) in res.items():
            print(_row(name, r, ev))
        if "today" in res:
            t = res["today"][0]
            for name, (r, _ev) in res.items():
                if name == "today":
                    continue
                print(f"  {name:13} / today: cpu ms x{r['cpu_ms'] / t['cpu_ms']:.2f}, RPE "
                      f"x{r['rpe_pct'] / t['rpe_pct']:.2f}, ATE x{r['ate_m'] / t['ate_m']:.2f}, "
                      f"drift x{r['drift_pct'] / t['drift_pct']:.2f}")
        for name, (r, _ev) in res.items():
            if r["per_length"]:
                vals = " ".join(f"{L:.0f}m:{e[0]:.2f}%" for L, e in r["per_length"].items())
                print(f"  segments {name:13} {vals}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of the process {peak_mb:.0f} MB")


def turns(args) -> None:
    """Turn onsets between key-frames (the constant-velocity prediction wrong by the yaw):
    each rematch mode's motion error and the matching time of the turning frame.

    Scene: KITTI 06's first left image on a fronto-parallel plane 11.9 m ahead, each view
    its exact plane-induced homography (as tests/test_vo_turn_onset.py): a straight step,
    then the same step while turning. No far points: the homography at infinity has only
    the plane's parallax to go on.
    """
    from scipy.spatial.transform import Rotation

    from geovo.io.datasets import StereoSequence
    from geovo.types import StereoCamera

    cam = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)
    K = np.array([[cam.f_px, 0, cam.cx_px], [0, cam.f_px, cam.cy_px], [0, 0, 1.0]])
    z0 = cam.f_px * cam.baseline_m / 32.0
    texture = open_sequence(args.data / "kitti-odometry" / "06").load_pair(0)[0]

    def step(yaw_deg, fwd_m):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec([0.0, np.radians(yaw_deg), 0.0]).as_matrix()
        T[:3, 3] = [0.0, 0.0, -fwd_m]
        return T

    class Plane(StereoSequence):
        def __init__(self, steps):
            self.T = [np.eye(4)]
            for s_ in steps:
                self.T.append(s_ @ self.T[-1])
            super().__init__("plane", cam, np.arange(len(self.T)) * 0.1)

        def _view(self, T, off):
            n = np.array([[0.0, 0.0, 1.0]])
            c = np.array([[off], [0.0], [0.0]])
            H = K @ (T[:3, :3] + (T[:3, 3].reshape(3, 1) - c) @ n / z0) @ np.linalg.inv(K)
            return cv2.warpPerspective(texture, H, (cam.width_px, cam.height_px),
                                       flags=cv2.INTER_CUBIC)

        def _load_pair(self, i):
            return self._view(self.T[i], 0.0), self._view(self.T[i], cam.baseline_m)

    print("turn onset between key-frames: motion error of the turning step and its matching "
          "CPU ms (median of 3), per rematch mode")
    print(f"{'yaw':>4} {'fwd m':>5} | " + " | ".join(
        f"{m:>8}: {'cm':>5} {'deg':>5} {'inl%':>4} {'ms':>5}" for m in ("wide", "rotation",
                                                                        "5-point")))
    for yaw in (3.0, 6.0, 10.0, 15.0):
        for fwd in (0.8, 1.6):
            seq = Plane([step(0.0, fwd), step(yaw, fwd)])
            true = np.linalg.inv(seq.T[2] @ np.linalg.inv(seq.T[1]))
            cells = []
            for mode in ("wide", "rotation", "5-point"):
                cfg = VOConfig.model_validate({"ba": {"enabled": False},
                                               "matcher": {"rematch": mode}})
                ms = []
                timing.use_cpu_clock(True)
                try:
                    for _ in range(3):
                        res = run_vo(seq, cfg)
                        ms.append(res.matching_ms[2])
                finally:
                    timing.use_cpu_clock(False)
                est = np.linalg.inv(res.trajectory.poses[1]) @ res.trajectory.poses[2]
                E = np.linalg.inv(true) @ est
                ang = np.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))
                inl = 100.0 * res.n_inliers[2] / max(res.n_matches[2], 1)
                cells.append(f"{mode:>8}: {100 * np.linalg.norm(E[:3, 3]):5.2f} {ang:5.3f} "
                             f"{inl:4.0f} {np.median(ms):5.1f}")
            print(f"{yaw:4.0f} {fwd:5.1f} | " + " | ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "GEOVO_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")))
    ap.add_argument("--grid", action="store_true", help="all front ends x estimators x floors")
    ap.add_argument("--repeats", type=int, default=3, help="runs per configuration (median)")
    ap.add_argument("--cold", action="store_true", help="fresh numba cache (compile time)")
    ap.add_argument("--issue13", action="store_true",
                    help="table of the issue-13 variants (tracks, BA, key-frames) vs today")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variants")
    ap.add_argument("--drive", type=Path, action="append", default=[],
                    help="a `geovo simulate drive` output folder (rendered); repeatable")
    ap.add_argument("--drive-truth", type=Path, action="append", default=[],
                    help="poses_true.txt with one pose per frame of --drive (same order)")
    ap.add_argument("--drive-frames", type=int, default=None, help="frames of the drive used")
    ap.add_argument("--turns", action="store_true",
                    help="turn-onset sweep: the rematch modes (wide, rotation, 5-point)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.turns:
        turns(args)
        return
    if args.issue13:
        issue13(args)
        return
    seq = open_sequence(args.data / "kitti-odometry" / "06")
    affinity = sorted(os.sched_getaffinity(0))
    print(f"{seq!r}; cores {affinity}; numba/BLAS threads 1; cv2 threads {cv2.getNumThreads()}")
    print(f"first call (numba {'compile' if args.cold else 'cache load'}, not counted): "
          f"{first_call_ms(seq, VOConfig()):.0f} ms")
    combos = [("viso", "gn", 0.01)]
    if args.grid:
        combos = [(f, e, fl) for f in ("viso", "klt") for e in ("gn", "pnp") for fl in (0.01, 1.0)]
    print("wall = elapsed time (includes waiting for the shared core); cpu = this thread's CPU "
          "time; stages det/match/est are CPU ms; all medians over frames 1-50; rem = frames "
          "matched again without the motion prediction")
    hdr = (f"{'frontend':8} {'est':4} {'floor':>5} | {'wall':>5} {'x22':>4} {'cpu':>5} {'x22':>4} "
           f"{'det':>5} {'match':>5} {'est':>5} {'load':>5} {'p90':>5} | "
           f"{'fail':>4} {'rem':>3} {'inl':>4} | "
           f"{'RPE%':>5} {'deg/m':>6} {'ATE m':>6} {'drift%':>6} | {'dRSS MB':>7}")
    print(hdr)
    print("-" * len(hdr))
    for fe, est, floor in combos:
        cfg = VOConfig(frontend=fe, estimator=EstimatorConfig(kind=est, disparity_floor_px=floor))
        first_call_ms(seq, cfg)  # warm this front end/estimator outside the timing
        r = bench(seq, cfg, args.repeats)
        s = r["cpu_stage"]
        print(f"{fe:8} {est:4} {floor:5.2f} | {r['ms']:5.1f} {r['ms'] / LIBVISO2_MS:4.2f} "
              f"{r['cpu_ms']:5.1f} {r['cpu_ms'] / LIBVISO2_MS:4.2f} "
              f"{s['detection_ms']:5.1f} {s['matching_ms']:5.1f} {s['estimation_ms']:5.1f} "
              f"{r['stage']['load_ms']:5.1f} {r['p90_ms']:5.1f} | {r['failures']:4d} "
              f"{r['rematches']:3d} {r['inliers']:4.0f} | "
              f"{r['rpe_pct']:5.2f} {r['rpe_deg_m']:6.4f} {r['ate_m']:6.3f} "
              f"{r['drift_pct']:6.2f} | {r['rss_growth_mb']:7.1f}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak_mb:.0f} MB; targets: {LIBVISO2_MS} ms/frame (ratio <= 1), RPE <= "
          f"{TARGET_RPE_PERCENT} % and {TARGET_RPE_DEG_PER_M} deg/m, ATE <= {TARGET_ATE_M} m")


if __name__ == "__main__":
    main()
