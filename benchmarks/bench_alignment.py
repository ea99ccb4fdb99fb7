"""Issue 10's acceptance numbers: auto alignment, lever arm, affine clock, interval coverage.

Prints, on the simulator with the true key-frame VO poses (no rendering, no VO run):
1. rotation error of `--align auto` (lever arm not given / given) and of `first-n` over
   20 seeds of a 300 m drive with a straight start and one 50 deg turn in the middle,
   GPS: Gauss-Markov bias 1 m per axis, tau 30 s, white 0.3 m, vertical x1.5; the
   antenna 1.3 m from the camera (0.5 m above, 1.2 m behind);
2. coverage of offset_ci_s and align_rotation_ci_deg over 50 seeds of the same drive;
3. fer-bumble cut to start on its longest straight (first 470 poses, 1410 frame times
   dropped): APE and drift of the default; the full drive with first-n (Table I);
4. a 20-minute stop-and-go drive (speed 30 km/h +- 90 %) with 60 ppm and 0 ppm camera-clock
   drift and 0.5 m GPS error (the simulator's wandering error at sigma 0.5 m, fix-to-fix
   jitter 0.02 m): `--clock affine` drift and offset errors; the offset mode's trend warning;
   the same with a harsher GPS (bias tau 30 s, white 0.5 m) to show where it stops working.

Takes a few minutes. Not a test: it prints numbers. Run:
    .venv/bin/python benchmarks/bench_alignment.py [--seeds 20] [--coverage-seeds 50]
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from geovo.align import rotation_errors_deg
from geovo.config import AlignConfig, EvaluateConfig, SyncConfig
from geovo.evaluation import evaluate, load_inputs
from geovo.sim.config import DriveConfig, GpsConfig, MotionConfig, RenderConfig
from geovo.sim.drive import simulate_drive
from geovo.types import Trajectory

LEVER_M = (0.0, -0.5, -1.2)  # |l| = 1.30 m


def turn_drive(seed: int) -> DriveConfig:
    arc = math.radians(50.0) * 25.0
    return DriveConfig(
        seed=seed,
        motion=MotionConfig(kind="turns", length_m=300.0, start_straight_m=150.0 - arc / 2,
                            turn_angles_deg=(50.0,), straight_m=10_000, speed_kmh=40,
                            speed_variation=0.4, jitter_pitch_deg=0.1, jitter_roll_deg=0.1),
        gps=GpsConfig(bias_sigma_m=1.0, error_correlation_s=30.0, jitter_sigma_m=0.3,
                      vertical_factor=1.5, lever_arm_m=LEVER_M),
        render=RenderConfig(enabled=False),
    )


def clock_drive(seed: int, ppm: float, harsh: bool = False) -> DriveConfig:
    gps = (GpsConfig(bias_sigma_m=0.5, error_correlation_s=30.0, jitter_sigma_m=0.5,
                     clock_drift_ppm=ppm) if harsh
           else GpsConfig(error_sigma_m=(0.5, 0.5), clock_drift_ppm=ppm))
    return DriveConfig(
        seed=seed,
        motion=MotionConfig(kind="turns", length_m=None, duration_s=1200.0, speed_kmh=30,
                            speed_variation=0.9, speed_periods_s=(23.0, 41.0, 67.0),
                            straight_m=150, jitter_pitch_deg=0.1, jitter_roll_deg=0.1),
        gps=gps, render=RenderConfig(enabled=False),
    )


def true_traj(d) -> Trajectory:
    return Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices])


def stats(x) -> str:
    x = np.asarray(x)
    return f"median {np.median(x):6.3f}  mean {np.mean(x):6.3f}  worst {np.max(x):7.3f}"


def rotation_section(n_seeds: int) -> None:
    print(f"1. rotation error [deg] over {n_seeds} seeds (300 m, straight start, 50 deg turn)")
    rows = {"auto, lever arm not given": [], "auto, --lever-arm given": [], "first-n": []}
    heading, tilt = [], []
    for seed in range(n_seeds):
        d = simulate_drive(turn_drive(seed))
        traj = true_traj(d)
        for name, cfg in (
            ("auto, lever arm not given", EvaluateConfig(frame_step=3)),
            ("auto, --lever-arm given", EvaluateConfig(frame_step=3, lever_arm_m=LEVER_M)),
            ("first-n", EvaluateConfig(frame_step=3, align=AlignConfig(method="first-n"))),
        ):
            e = rotation_errors_deg(evaluate(traj, d.gps, cfg).alignment.rotation,
                                    d.rotation_vo_to_enu)
            rows[name].append(e[0])
            if name.startswith("auto, lever arm not"):
                heading.append(e[1])
                tilt.append(e[2])
    for name, v in rows.items():
        print(f"   {name:28s} {stats(v)}")
    print(f"   auto heading error           {stats(heading)}")
    print(f"   auto tilt error              {stats(tilt)}")
    a, b = np.array(rows["auto, lever arm not given"]), np.array(rows["auto, --lever-arm given"])
    print(f"   lever arm given better in {np.sum(b < a)}/{n_seeds} seeds")


def coverage_section(n_seeds: int) -> None:
    print(f"2. 95 % interval coverage over {n_seeds} seeds (same drive)")
    for label, lever in (("lever arm not given", (0.0, 0.0, 0.0)), ("--lever-arm given", LEVER_M)):
        tau_in, rot_in, widths, cis, tau_err = 0, 0, [], [], []
        for seed in range(n_seeds):
            d = simulate_drive(turn_drive(seed))
            res = evaluate(true_traj(d), d.gps, EvaluateConfig(frame_step=3, lever_arm_m=lever))
            lo, hi = res.metrics["offset_ci_s"]
            tau_in += lo <= d.offset_s <= hi
            widths.append(hi - lo)
            tau_err.append(abs(res.sync.offset_s - d.offset_s))
            err = rotation_errors_deg(res.alignment.rotation, d.rotation_vo_to_enu)[0]
            rot_in += err <= res.metrics["align_rotation_ci_deg"]
            cis.append(res.metrics["align_rotation_ci_deg"])
        print(f"   {label}: offset_ci_s covers {tau_in}/{n_seeds} "
              f"({100 * tau_in / n_seeds:.0f} %), median width {1e3 * np.median(widths):.0f} ms, "
              f"median |tau error| {1e3 * np.median(tau_err):.0f} ms; align_rotation_ci_deg "
              f"covers {rot_in}/{n_seeds} ({100 * rot_in / n_seeds:.0f} %), median "
              f"{np.median(cis):.2f} deg")


def fer_section(root: Path) -> None:
    print("3. fer-bumble (libviso2_lcd_corrected, frame step 3)")
    vo = root / "vo" / "libviso2_lcd_corrected.txt"
    for method in ("auto", "first-n", "se3"):
        cfg = EvaluateConfig(frame_step=3, align=AlignConfig(method=method))
        traj, gps, _ = load_inputs(vo, root / "gps_track.gpx", root / "frame_times.txt", cfg)
        full = evaluate(traj, gps, cfg).metrics
        ft = np.loadtxt(root / "frame_times.txt")[1410:]
        poses = traj.poses[470:]
        cut_traj = Trajectory(np.linalg.inv(poses[0])[None] @ poses,
                              (ft - ft[0])[: 3 * len(poses) - 2: 3])
        cut = evaluate(cut_traj, gps, cfg).metrics
        print(f"   {method:8s} full: APE {full['ape_rmse_m']:6.2f} m drift "
              f"{full['final_drift_percent']:5.2f} %  MSE_trans {full['mse_trans_m2']:.4f} "
              f"MAE_trans {full['mae_trans_m']:.4f} MSE_rot {full['mse_rot_deg2']:.3f} "
              f"MAE_rot {full['mae_rot_deg']:.3f} offset {full['offset_s']:.3f} s | cut: APE "
              f"{cut['ape_rmse_m']:6.2f} m drift {cut['final_drift_percent']:5.2f} % "
              f"window {cut['align_window']} rot CI {cut['align_rotation_ci_deg']}")


def clock_section(n_seeds: int) -> None:
    print(f"4. 20-minute stop-and-go drive, {n_seeds} seeds per case")
    for harsh in (False, True):
        gps = ("bias tau 30 s + white 0.5 m (harsh)" if harsh
               else "0.5 m wandering error, 0.02 m jitter")
        for ppm in (60.0, 0.0):
            d_err, t_err, warned, rate_in = [], [], 0, 0
            for seed in range(n_seeds):
                d = simulate_drive(clock_drive(seed, ppm, harsh))
                traj = true_traj(d)
                aff = evaluate(traj, d.gps, EvaluateConfig(
                    frame_step=3, sync=SyncConfig(clock="affine"))).metrics
                off = evaluate(traj, d.gps, EvaluateConfig(frame_step=3))
                d_err.append(aff["clock_drift_ppm"] - ppm)
                t_err.append(1e3 * (aff["offset_s"] - d.offset_s))
                lo, hi = aff["clock_drift_ci_ppm"]
                rate_in += lo <= ppm <= hi
                warned += any("trend in time" in w for w in off.warnings)
            print(f"   {gps}, {ppm:4.0f} ppm: drift error [ppm] {stats(np.abs(d_err))} "
                  f"(signed {np.round(d_err, 1).tolist()}); offset error [ms] "
                  f"{stats(np.abs(t_err))}; rate CI covers {rate_in}/{n_seeds}; offset mode "
                  f"warned of a trend in {warned}/{n_seeds}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--coverage-seeds", type=int, default=50)
    ap.add_argument("--clock-seeds", type=int, default=5)
    ap.add_argument("--only", choices=("rotation", "coverage", "fer", "clock"))
    args = ap.parse_args()
    root = Path(os.environ.get("GEOVO_DATA", "../shared/data")) / "fer-bumble"
    sections = {
        "rotation": lambda: rotation_section(args.seeds),
        "coverage": lambda: coverage_section(args.coverage_seeds),
        "fer": lambda: fer_section(root),
        "clock": lambda: clock_section(args.clock_seeds),
    }
    for name, run in sections.items():
        if args.only and name != args.only:
            continue
        t0 = time.perf_counter()
        run()
        print(f"   ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
