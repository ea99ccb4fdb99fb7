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
   drift: `--clock affine` drift and offset errors, how many seeds are within +-10 ppm and
   10 ms, the coverage of both 95 % intervals, which stage was used, and the Δs stage alone
   (clock_positions false) for comparison; the offset mode's trend warning. Three GPS error
   models: "white" = the issue's 0.5 m GPS noise read as 0.5 m white noise per axis
   (vertical x1.5); "harsh" = that plus a Gauss-Markov bias 0.5 m, tau 30 s; "wandering" =
   the simulator's default-style slowly wandering error sigma 0.5 m (tau 1800 s, 0.02 m
   jitter). Also the Cramér-Rao bound of the rate for the white case (linearised model,
   per-window rigid transforms): no unbiased estimator does better on average;
5. real VO (not true poses): fer-bumble's four VO tracks with `--clock affine`, and with
   --sim-dir a `geovo simulate drive` folder (its vo_sim.txt, the simulated VO with drift).

Takes a few minutes. Not a test: it prints numbers. Run:
    .venv/bin/python benchmarks/bench_alignment.py [--seeds 20] [--coverage-seeds 50]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from geovo.align import rotation_errors_deg
from geovo.config import AlignConfig, EvaluateConfig, SyncConfig
from geovo.evaluation import evaluate, load_inputs
from geovo.metrics import ape_key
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


def clock_drive(seed: int, ppm: float, gps_model: str = "wandering") -> DriveConfig:
    gps = {"wandering": GpsConfig(error_sigma_m=(0.5, 0.5), clock_drift_ppm=ppm),
           "white": GpsConfig(bias_sigma_m=0.0, jitter_sigma_m=0.5, vertical_factor=1.5,
                              clock_drift_ppm=ppm),
           "harsh": GpsConfig(bias_sigma_m=0.5, error_correlation_s=30.0, jitter_sigma_m=0.5,
                              vertical_factor=1.5, clock_drift_ppm=ppm)}[gps_model]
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


def paired(a, b) -> str:
    a, b = np.asarray(a), np.asarray(b)
    d = b - a
    return (f"median {np.median(a):.3f} -> {np.median(b):.3f}, mean {np.mean(a):.3f} -> "
            f"{np.mean(b):.3f}, better in {np.sum(b < a)}/{a.size}, paired difference median "
            f"{np.median(d):+.4f} mean {np.mean(d):+.4f} "
            f"(se {np.std(d, ddof=1) / np.sqrt(d.size):.4f})")


def rotation_section(n_seeds: int, more_seeds: int) -> None:
    print(f"1. rotation error [deg] over {n_seeds} seeds (300 m, straight start, 50 deg turn)")
    names = ("auto, lever arm not given", "auto, --lever-arm given",
             "auto GLS, lever arm not given", "auto GLS, --lever-arm given", "first-n")
    rows = {name: [] for name in names}
    heading, tilt = [], []
    gls = AlignConfig(gps_error_model="gauss-markov")
    for seed in range(max(n_seeds, more_seeds)):
        d = simulate_drive(turn_drive(seed))
        traj = true_traj(d)
        cfgs = [EvaluateConfig(frame_step=3), EvaluateConfig(frame_step=3, lever_arm_m=LEVER_M),
                EvaluateConfig(frame_step=3, align=gls),
                EvaluateConfig(frame_step=3, lever_arm_m=LEVER_M, align=gls)]
        if seed < n_seeds:
            cfgs.append(EvaluateConfig(frame_step=3, align=AlignConfig(method="first-n")))
        for name, cfg in zip(names, cfgs, strict=False):
            e = rotation_errors_deg(evaluate(traj, d.gps, cfg).alignment.rotation,
                                    d.rotation_vo_to_enu)
            rows[name].append(e[0])
            if name == names[0] and seed < n_seeds:
                heading.append(e[1])
                tilt.append(e[2])
    for name, v in rows.items():
        print(f"   {name:30s} {stats(v[:n_seeds])}")
    print(f"   auto heading error             {stats(heading)}")
    print(f"   auto tilt error                {stats(tilt)}")
    for k in sorted({n_seeds, more_seeds}):
        for label, a, b in (("white", names[0], names[1]), ("GLS", names[2], names[3])):
            print(f"   lever arm given vs not ({label}, {k} seeds): "
                  f"{paired(rows[a][:k], rows[b][:k])}")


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
        print(f"   {method:8s} full: APE {full[ape_key(method)]:6.2f} m drift "
              f"{full['final_drift_percent']:5.2f} %  MSE_trans {full['mse_trans_m2']:.4f} "
              f"MAE_trans {full['mae_trans_m']:.4f} MSE_rot {full['mse_rot_deg2']:.3f} "
              f"MAE_rot {full['mae_rot_deg']:.3f} offset {full['offset_s']:.3f} s | cut: APE "
              f"{cut[ape_key(method)]:6.2f} m drift {cut['final_drift_percent']:5.2f} % "
              f"window {cut['align_window']} rot CI {cut['align_rotation_ci_deg']}")


def rate_cramer_rao_ppm(d, window_s: float, sigma_m=(0.5, 0.5, 0.75)) -> float:
    """SE of rho [ppm] for white GPS noise: (J'J)^-1 of the linearised model with the offset,
    the rate and a rigid transform per window as unknowns (true motion, true times)."""
    from geovo.sync.positions import window_ids

    s = d.gps.t_s - d.offset_s
    s = s[(s > 1.0) & (s < s.max() - 1.0)]
    p = d.motion.poses(s)[:, :3, 3]
    v = (d.motion.poses(s + 0.01)[:, :3, 3] - d.motion.poses(s - 0.01)[:, :3, 3]) / 0.02
    ids = window_ids(s, window_s)
    n_w = int(ids[-1]) + 1
    jac = np.zeros((s.size, 3, 2 + 6 * n_w))
    jac[:, :, 0] = -v
    jac[:, :, 1] = -v * (s - s.mean())[:, None] * 1e-6
    for w in range(n_w):
        m = ids == w
        q = p[m] - p[m].mean(axis=0)
        cr = np.zeros((m.sum(), 3, 3))
        cr[:, 0, 1], cr[:, 0, 2], cr[:, 1, 2] = -q[:, 2], q[:, 1], -q[:, 0]
        cr[:, 1, 0], cr[:, 2, 0], cr[:, 2, 1] = q[:, 2], -q[:, 1], q[:, 0]
        jac[m, :, 2 + 6 * w: 5 + 6 * w] = cr
        jac[m, :, 5 + 6 * w: 8 + 6 * w] = np.eye(3)
    jm = (jac / np.asarray(sigma_m)[None, :, None]).reshape(-1, jac.shape[-1])
    return float(np.sqrt(np.linalg.pinv(jm.T @ jm)[1, 1]))


def clock_section(n_seeds: int) -> None:
    print(f"4. 20-minute stop-and-go drive, {n_seeds} seeds per case (seeds 100..)")
    crb = rate_cramer_rao_ppm(simulate_drive(clock_drive(100, 60.0, "white")), 120.0)
    print(f"   white 0.5 m: Cramér-Rao SE of the rate with 120 s windows {crb:.1f} ppm, so "
          f"+-10 ppm is {10 / crb:.2f} SE: an efficient estimator is inside in "
          f"{100 * math.erf(10 / crb / math.sqrt(2)):.0f} % of seeds")
    for gps_model in ("white", "harsh", "wandering"):
        for ppm in (60.0, 0.0):
            d_err, t_err, ds_err, ds_t_err = [], [], [], []
            warned = rate_in = tau_in = 0
            stages = []
            for seed in range(100, 100 + n_seeds):
                d = simulate_drive(clock_drive(seed, ppm, gps_model))
                traj = true_traj(d)
                aff = evaluate(traj, d.gps, EvaluateConfig(
                    frame_step=3, sync=SyncConfig(clock="affine"))).metrics
                ds = evaluate(traj, d.gps, EvaluateConfig(
                    frame_step=3, sync=SyncConfig(clock="affine", clock_positions=False))).metrics
                off = evaluate(traj, d.gps, EvaluateConfig(frame_step=3))
                d_err.append(aff["clock_drift_ppm"] - ppm)
                t_err.append(1e3 * (aff["offset_s"] - d.offset_s))
                ds_err.append(ds["clock_drift_ppm"] - ppm)
                ds_t_err.append(1e3 * (ds["offset_s"] - d.offset_s))
                lo, hi = aff["clock_drift_ci_ppm"]
                rate_in += lo <= ppm <= hi
                lo, hi = aff["offset_ci_s"]
                tau_in += lo <= d.offset_s <= hi
                stages.append(aff["clock_stage"])
                warned += any("trend in time" in w for w in off.warnings)
            de, te = np.abs(d_err), np.abs(t_err)
            print(f"   {gps_model:9s} {ppm:3.0f} ppm: drift error [ppm] {stats(de)}, sd "
                  f"{np.std(d_err):.1f}, within 10 ppm {np.sum(de <= 10)}/{n_seeds}; offset "
                  f"error [ms] {stats(te)}, within 10 ms {np.sum(te <= 10)}/{n_seeds}; CI "
                  f"covers rate {rate_in}/{n_seeds}, offset {tau_in}/{n_seeds}; stage positions "
                  f"{stages.count('positions')}/{n_seeds}; Δs stage alone: drift "
                  f"{stats(np.abs(ds_err))}, "
                  f"offset [ms] {stats(np.abs(ds_t_err))}; offset mode warned of a trend in "
                  f"{warned}/{n_seeds}")


def real_vo_section(root: Path, sim_dir: Path | None) -> None:
    print("5. --clock affine on real / simulated VO (not true poses)")
    runs = [(f"fer-bumble {p.stem}", p, root / "gps_track.gpx", root / "frame_times.txt",
             3, None) for p in sorted((root / "vo").glob("*.txt"))]
    if sim_dir is not None:
        truth = json.loads((sim_dir / "truth.json").read_text())
        gpx = next(sim_dir.glob("*.gpx"))
        runs.append((f"simulated VO {sim_dir.name}", sim_dir / "vo_sim.txt", gpx,
                     sim_dir / "frame_times.txt", int(truth.get("keyframe_step", 3)), truth))
    for label, poses, gpx, times, step, truth in runs:
        for win, positions in ((120.0, True), (60.0, True), (25.0, True), (120.0, False)):
            cfg = EvaluateConfig(frame_step=step, sync=SyncConfig(
                clock="affine", clock_window_s=win, clock_positions=positions))
            traj, gps, _ = load_inputs(poses, gpx, times, cfg)
            m = evaluate(traj, gps, cfg).metrics
            why = [w for w in m["warnings"] if "position refinement" in w]
            lo, hi = m["clock_drift_ci_ppm"]
            tl, th = m["offset_ci_s"]
            extra = ""
            if truth is not None:
                dd = m["clock_drift_ppm"] - truth["clock_drift_ppm"]
                dt = 1e3 * (m["offset_s"] - truth["offset_s"])
                extra = (f" truth {truth['clock_drift_ppm']:g} ppm, {truth['offset_s']:.3f} s "
                         f"(drift err {dd:+.1f} ppm, offset err {dt:+.1f} ms)")
            print(f"   {label:36s} window {win:4.0f} s {'pos+Δs' if positions else 'Δs   '}: "
                  f"stage {m['clock_stage']:9s} drift {m['clock_drift_ppm']:+8.1f} ppm "
                  f"[{lo:+.0f}, {hi:+.0f}] offset {m['offset_s']:.4f} s [{tl:.4f}, {th:.4f}]"
                  f"{extra}")
            if why:
                print(f"      {why[0][why[0].index('position refinement'):][:150]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--more-seeds", type=int, default=100,
                    help="seeds of the lever-arm paired comparison beyond --seeds")
    ap.add_argument("--coverage-seeds", type=int, default=50)
    ap.add_argument("--clock-seeds", type=int, default=20)
    ap.add_argument("--sim-dir", type=Path, default=None,
                    help="a `geovo simulate drive` folder for section 5 (uses its vo_sim.txt)")
    ap.add_argument("--only", choices=("rotation", "coverage", "fer", "clock", "realvo"))
    args = ap.parse_args()
    root = Path(os.environ.get("GEOVO_DATA", "../shared/data")) / "fer-bumble"
    sections = {
        "rotation": lambda: rotation_section(args.seeds, args.more_seeds),
        "coverage": lambda: coverage_section(args.coverage_seeds),
        "fer": lambda: fer_section(root),
        "clock": lambda: clock_section(args.clock_seeds),
        "realvo": lambda: real_vo_section(root, args.sim_dir),
    }
    for name, run in sections.items():
        if args.only and name != args.only:
            continue
        t0 = time.perf_counter()
        run()
        print(f"   ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
