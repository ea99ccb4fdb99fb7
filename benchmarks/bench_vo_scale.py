"""The VO's scale on rendered drives (issue 23 point 4): path length VO / truth per variant.

For every `geovo simulate drive` folder given (rendered, with truth_frames.csv: the true
camera position of every frame) and every variant, runs the VO and prints
- `path`: the VO path length / the true path length over the same key-frames (sum of the
  steps between consecutive key-frames);
- `chord1s`: the same over 1 s chords (|p[k+25] - p[k]| summed): per-step noise adds to
  the plain path length (E|s + e| > |s|), not to the chords;
- RPE (10-key-frame windows) and ATE after SE(3), as bench_vo.py.
Then per variant the mean and the spread (sample standard deviation over the drives, and
the standard error of the mean) of `path - 1` in percent: a bias is measurable when the
mean is several standard errors from zero.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_vo_scale.py DRIVE [DRIVE ...] \
        [--variants signed,clamp,drop,signed-noba]
"""

from __future__ import annotations

import argparse
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import csv  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from geovo.io.datasets import open_sequence  # noqa: E402
from geovo.vo.config import VOConfig  # noqa: E402
from geovo.vo.pipeline import run_vo  # noqa: E402

# each variant spells out what differs from the default VOConfig
VARIANTS: dict[str, dict] = {
    "default": {},
    "signed": {"estimator": {"floor_policy": "signed"}},
    # the two-frame refinement with free disparities (the default since issue 23)
    "signed-refined": {"estimator": {"floor_policy": "signed", "refine_disparity": True}},
    "signed-refined-noba": {"estimator": {"floor_policy": "signed", "refine_disparity": True},
                            "ba": {"enabled": False}},
    "ba-it2": {"ba": {"max_iterations": 2}},
    "ba-it3": {"ba": {"max_iterations": 3}},
    "clamp": {"estimator": {"floor_policy": "clamp"}},
    "drop": {"estimator": {"floor_policy": "drop"}},
    "signed-noba": {"estimator": {"floor_policy": "signed"}, "ba": {"enabled": False}},
    "clamp-noba": {"estimator": {"floor_policy": "clamp"}, "ba": {"enabled": False}},
    # the triangulated points held exact in the final refinement (the default before)
    "signed-fixed": {"estimator": {"floor_policy": "signed", "refine_disparity": False}},
    "signed-fixed-noba": {"estimator": {"floor_policy": "signed", "refine_disparity": False},
                          "ba": {"enabled": False}},
}


def true_positions(folder: Path) -> np.ndarray:
    """(n_frames, 3) true camera positions [m] from truth_frames.csv (east, north, up)."""
    with open(folder / "truth_frames.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return np.array([[float(r["x_east_m"]), float(r["y_north_m"]), float(r["z_up_m"])]
                     for r in rows])


def path_ratios(p_vo: np.ndarray, p_true: np.ndarray, chord: int = 25) -> tuple[float, float]:
    """(path length ratio, chord ratio) of two (K, 3) position tracks."""
    def length(p: np.ndarray, lag: int) -> float:
        return float(np.linalg.norm(p[lag:] - p[:-lag], axis=1).sum())

    return length(p_vo, 1) / length(p_true, 1), length(p_vo, chord) / length(p_true, chord)


def one(folder: Path, cfg: VOConfig, seq=None) -> dict:
    from geovo import metrics
    from geovo.types import Trajectory

    seq = seq or open_sequence(folder)
    res = run_vo(seq, cfg)
    p_true = true_positions(folder)[res.frame_index]
    p_vo = res.trajectory.poses[:, :3, 3]
    path, chord = path_ratios(p_vo, p_true)
    out = {"path": path, "chord": chord, "fail": res.failures,
           "est_ms": float(np.median(res.estimation_ms[1:])),
           "ba_ms": float(np.median(res.ba_ms[1:]))}
    # RPE / ATE against the true positions (rotation from the truth is not needed for
    # the translation RPE's lengths, so build poses with identity rotation: compare
    # distances only)
    T = np.repeat(np.eye(4)[None], len(p_true), axis=0)
    T[:, :3, 3] = p_true
    gt = Trajectory(T, res.trajectory.timestamps_s)
    ape = metrics.ground_truth_ape_fields(gt, res.trajectory)
    out["ate_m"] = ape["ape_se3_rmse_m"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drives", type=Path, nargs="+")
    ap.add_argument("--variants", default="signed,clamp,drop")
    ap.add_argument("--max-frames", type=int, default=None)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    names = args.variants.split(",")
    rows: dict[str, list[dict]] = {n: [] for n in names}
    print(f"{'drive':20} {'variant':12} | {'path':>8} {'chord1s':>8} {'ATE m':>6} {'fail':>4} "
          f"{'est ms':>6} {'ba ms':>6}")
    for d in args.drives:
        seq = open_sequence(d)
        for n in names:
            cfg = VOConfig.model_validate({**VARIANTS[n], "max_frames": args.max_frames})
            r = one(d, cfg, seq)
            rows[n].append(r)
            print(f"{d.name:20} {n:12} | {r['path']:8.5f} {r['chord']:8.5f} {r['ate_m']:6.3f} "
                  f"{r['fail']:4d} {r['est_ms']:6.2f} {r['ba_ms']:6.2f}", flush=True)
    print("\npath - 1 [%] over the drives: mean, sample std, standard error of the mean")
    for n, rs in rows.items():
        for key in ("path", "chord"):
            e = 100 * (np.array([r[key] for r in rs]) - 1)
            sd = float(e.std(ddof=1)) if e.size > 1 else float("nan")
            print(f"  {n:12} {key:6}: mean {e.mean():+.3f} %, std {sd:.3f} %, "
                  f"sem {sd / np.sqrt(e.size):.3f} %  ({' '.join(f'{x:+.3f}' for x in e)})")


if __name__ == "__main__":
    main()
