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
   --sim-dir a `geovo simulate drive` folder (its vo_sim.txt, the simulated VO with drift);
6. issue 20: long drives (--minutes, default 30) with consumer GPS (`geovo gps degrade`'s
   error model), --seeds of them per pseudo-VO drift level (--drift): APE against the truth
   of --align auto, se3 and yaw (median, worst), the ratio auto/se3 (acceptance <= 1.25),
   and whether the offset is inside its 95 % interval (acceptance: on every seed);
7. issue 20, --real-logs: the real GPS logs of $GEOVO_DATA (gpsd's receivers, fer-bumble's
   GPX, KITTI's OXTS) that are long enough and move, each with a pseudo-VO of known truth:
   the same ratio and offset check, and the 2-D case (heights removed, VO = the GPS: APE
   must be < 1 cm).

Takes a few minutes. Not a test: it prints numbers. Run:
    .venv/bin/python benchmarks/bench_alignment.py [--seeds 20] [--coverage-seeds 50]
    .venv/bin/python benchmarks/bench_alignment.py --only long [--seeds 20] [--minutes 30]
    .venv/bin/python benchmarks/bench_alignment.py --real-logs [--seeds 5]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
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


# ----------------------------------------------------------------- long drives (issue 20)
#
# A pseudo-VO on a 30-minute road drive, not the simulator's: `simulate_drive` alone (street
# and motion, no VO) takes ~30 s for 30 min and its VO model (`simulated_vo`) several minutes
# more, too slow for 20 seeds x 3 alignments; this generator is vectorised (~0.1 s a drive).
# Truth: piecewise straights and turns on a hilly road (grade a Gauss-Markov process), stop-and-
# go speed, the camera along the path tangent with a mounting pitch; one of three starts (a
# chicane before 600 m of straight, 800 m straight, a turn). GPS: the truth at 10 Hz through
# `geovo gps degrade` (sim.gps_degrade: Gauss-Markov bias 1 m per axis, tau 30 s, white 0.3 m,
# vertical x1.5, 1 Hz on whole receiver seconds), i.e. the simulator's consumer error model.

LONG_RATE_HZ = 10.0  # VO rate
LONG_PRE_S = 12.0  # the GPS runs this long before camera frame 0
DRIFTS = {  # scale error sigma, heading random walk [deg / sqrt(m)], heading bias [deg / km]
    "low": (0.0005, 0.0, 0.002),  # alignment-dominated: APE ~ the GPS bias
    "realistic": (0.005, 0.003, 0.05),  # ~1 % of distance (libviso2-class stereo VO)
}


def _ar1(n: int, phi: float, rng: np.random.Generator) -> np.ndarray:
    """Stationary unit-variance AR(1) samples (Gauss-Markov on a regular grid)."""
    from scipy.signal import lfilter

    w = rng.standard_normal(n)
    w[0] /= math.sqrt(1.0 - phi * phi)  # start from the stationary distribution
    return lfilter([math.sqrt(1.0 - phi * phi)], [1.0, -phi], w)


def _long_path(seed: int, length_m: float, rng: np.random.Generator):
    """(s grid [m], xyz (S, 3), heading [rad from east], grade) of a road on a 0.5 m grid."""
    ds = 0.5
    s = np.arange(0.0, length_m + 1000.0, ds)
    start = seed % 3
    pieces = []  # (length m, curvature 1/m)
    if start == 0:  # chicane: +25 deg and back over 10 m each, then 600 m straight
        pieces += [(20.0, 0.0), (10.0, math.radians(25) / 10), (10.0, -math.radians(25) / 10),
                   (600.0, 0.0)]
    elif start == 1:
        pieces += [(800.0, 0.0)]
    else:
        r = rng.uniform(15, 40)
        pieces += [(math.radians(90) * r, 1.0 / r)]
    total = sum(p[0] for p in pieces)
    while total < s[-1]:
        straight = rng.uniform(60, 600)
        r = rng.uniform(12, 60)
        ang = math.radians(rng.uniform(20, 110)) * rng.choice([-1.0, 1.0])
        pieces += [(straight, 0.0), (abs(ang) * r, math.copysign(1.0 / r, ang))]
        total += straight + abs(ang) * r
    lengths = np.array([p[0] for p in pieces])
    kappa = np.array([p[1] for p in pieces])
    edges = np.concatenate([[0.0], np.cumsum(lengths)])
    head_edges = np.concatenate([[0.0], np.cumsum(lengths * kappa)]) + rng.uniform(0, 2 * math.pi)
    seg = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(pieces) - 1)
    head = head_edges[seg] + kappa[seg] * (s - edges[seg])
    grade = 0.03 * _ar1(s.size, math.exp(-ds / 200.0), rng)  # 3 % sigma, 200 m correlation
    step = (np.column_stack([np.cos(head), np.sin(head), grade])
            * (ds / np.sqrt(1 + grade ** 2))[:, None])
    xyz = np.vstack([np.zeros(3), np.cumsum(step[:-1], axis=0)])
    return s, xyz, head, grade


def long_drive(seed: int, minutes: float, drift: str):
    """(VO trajectory, degraded GPS, true offset [s], truth at the poses in evaluate's frame)."""
    from datetime import UTC, datetime

    from geovo.geo import from_local_m, to_local_m
    from geovo.sim.gps_degrade import DegradeOptions, degrade
    from geovo.types import GpsTrack

    rng = np.random.default_rng([seed, 20])
    dt = 1.0 / LONG_RATE_HZ
    t = np.arange(-LONG_PRE_S, minutes * 60.0 + 5.0 + dt / 2, dt)  # truth time, frame 0 at 0
    v = np.maximum(0.0, 11.0 + 6.0 * _ar1(t.size, math.exp(-dt / 40.0), rng))  # stop-and-go
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    s, xyz, head, grade = _long_path(seed, float(dist[-1]), rng)
    p = np.column_stack([np.interp(dist, s, xyz[:, k]) for k in range(3)])
    th = np.interp(dist, s, head)
    gam = np.arctan(np.interp(dist, s, grade))
    fwd = np.column_stack([np.cos(th) * np.cos(gam), np.sin(th) * np.cos(gam), np.sin(gam)])
    right = np.column_stack([np.sin(th), -np.cos(th), np.zeros_like(th)])
    down = np.cross(fwd, right)
    r_cw = np.stack([right, down, fwd], axis=2)  # columns: camera x, y, z in ENU
    mount = math.radians(rng.uniform(-2.0, 2.0))  # mounting pitch about the camera x axis
    rx = np.array([[1, 0, 0], [0, math.cos(mount), -math.sin(mount)],
                   [0, math.sin(mount), math.cos(mount)]])
    r_cw = r_cw @ rx
    cam = t >= -1e-9
    cam &= t <= minutes * 60.0 + 1e-9
    # pseudo-VO: true increments, scaled, turned by a heading error that wanders with distance
    scale_sigma, walk, bias = DRIFTS[drift]
    d_inc = np.diff(p[cam], axis=0)
    d_len = np.linalg.norm(d_inc, axis=1)
    d_s = np.concatenate([[0.0], np.cumsum(d_len)])
    walk_steps = np.sqrt(d_len) * rng.standard_normal(d_len.size)
    psi = (np.radians(bias) / 1000.0 * d_s
           + np.radians(walk) * np.concatenate([[0.0], np.cumsum(walk_steps)]))
    c, sn = np.cos(psi[1:]), np.sin(psi[1:])
    inc = (1.0 + scale_sigma * rng.standard_normal()) * np.column_stack(
        [c * d_inc[:, 0] - sn * d_inc[:, 1], sn * d_inc[:, 0] + c * d_inc[:, 1], d_inc[:, 2]])
    p_vo_world = np.vstack([np.zeros(3), np.cumsum(inc, axis=0)])
    cz, sz = np.cos(psi), np.sin(psi)
    rz = np.zeros((psi.size, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cz, -sz, sz, cz, 1.0
    r_vo_world = rz @ r_cw[cam]
    r0 = r_cw[cam][0]
    poses = np.tile(np.eye(4), (psi.size, 1, 1))
    poses[:, :3, :3] = r0.T[None] @ r_vo_world
    poses[:, :3, 3] = p_vo_world @ r0  # rows: R0^T p
    traj = Trajectory(poses, t[cam] - t[cam][0])
    origin = (45.8 + 0.1 * rng.random(), 15.97 + 0.1 * rng.random(), 150.0)
    lat, lon, h = from_local_m(p, origin, "enu")
    truth_track = GpsTrack(t - t[0], lat, lon, h, t0_utc=datetime(2026, 6, 1, 10, tzinfo=UTC),
                           source=f"truth seed {seed}")
    gps, info = degrade(truth_track, DegradeOptions(offset_s=float(rng.uniform(0, 1)),
                                                    seed=seed))
    offset = info.gps_time_of_input_start_s + LONG_PRE_S  # input starts LONG_PRE_S before frame 0
    origin_gps = (gps.lat_deg[0], gps.lon_deg[0], gps.height_m[0])
    return traj, gps, offset, to_local_m(lat[cam], lon[cam], h[cam], "enu", origin_gps)


def ape_rmse_m(metrics: dict) -> float:
    """evaluate's APE against the GPS (one place to follow a rename of the metrics key)."""
    from geovo.metrics import ape_key

    return float(metrics[ape_key(metrics["ape_alignment"])])


def ape_truth_m(res, truth_m: np.ndarray) -> float:
    """RMS |aligned VO - truth| over every pose; truth_m (N, 3) in evaluate's local frame
    (ENU at the GPS's first fix)."""
    e = res.vo_aligned_m - truth_m
    if res.gps_dims == 2:
        e = e[:, :2]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def _counts(names) -> str:
    u, c = np.unique([str(x) for x in names], return_counts=True)
    return ", ".join(f"{a} {b}" for a, b in zip(u, c, strict=True))


def long_section(n_seeds: int, minutes: float, drifts=("low", "realistic")) -> None:
    print(f"6. long drives: {minutes:g} min, consumer GPS (bias 1 m, tau 30 s, white 0.3 m, "
          f"vertical x1.5, 1 Hz), {n_seeds} seeds, pseudo-VO at {LONG_RATE_HZ:g} Hz")
    methods = ("auto", "se3", "yaw")
    for drift in drifts:
        ape = {m: [] for m in methods}
        ape_gps = {m: [] for m in methods}
        off_in, off_err, ci_w, paths, km, warned = 0, [], [], [], [], 0
        misses = []
        for seed in range(n_seeds):
            traj, gps, offset, truth = long_drive(seed, minutes, drift)
            for m in methods:
                res = evaluate(traj, gps, EvaluateConfig(align=AlignConfig(method=m)))
                ape[m].append(ape_truth_m(res, truth))
                ape_gps[m].append(ape_rmse_m(res.metrics))
                if m == "auto":
                    lo, hi = res.metrics["offset_ci_s"]
                    off_in += lo <= offset <= hi
                    if not lo <= offset <= hi:
                        err_ms = 1e3 * (res.metrics["offset_s"] - offset)
                        misses.append(f"seed {seed}: {err_ms:+.1f} ms, 95 % +-"
                                      f"{5e2 * (hi - lo):.1f} ms")
                    off_err.append(1e3 * (res.metrics["offset_s"] - offset))
                    ci_w.append(1e3 * (hi - lo))
                    paths.append(res.alignment.auto_path)
                    km.append(res.metrics["gps_distance_m"] / 1e3)
                    warned += any("plain se3 fit" in w for w in res.warnings)
        ratio = np.asarray(ape["auto"]) / np.asarray(ape["se3"])
        ratio_g = np.asarray(ape_gps["auto"]) / np.asarray(ape_gps["se3"])
        print(f"   VO drift '{drift}' (scale sd, heading walk deg/sqrt(m), bias deg/km = "
              f"{DRIFTS[drift]}), drives {np.min(km):.1f}..{np.max(km):.1f} km")
        print(f"   {'align':5s} {'APE vs truth [m]: median':>26s} {'worst':>9s}   "
              f"{'APE vs GPS: median':>18s} {'worst':>9s}")
        for m in methods:
            print(f"   {m:5s} {np.median(ape[m]):26.3f} {np.max(ape[m]):9.3f}   "
                  f"{np.median(ape_gps[m]):18.3f} {np.max(ape_gps[m]):9.3f}")
        print(f"   auto/se3 vs truth: median {np.median(ratio):.3f} worst {np.max(ratio):.3f} "
              f"(<= 1.25 on {np.sum(ratio <= 1.25)}/{n_seeds}); vs GPS: median "
              f"{np.median(ratio_g):.3f} worst {np.max(ratio_g):.3f}; check warning in "
              f"{warned}/{n_seeds}; auto paths {_counts(paths)}")
        ae = np.abs(off_err)
        print(f"   offset (auto run): in its 95 % interval {off_in}/{n_seeds}; |error| median "
              f"{np.median(ae):.1f} ms worst {np.max(ae):.1f} ms; interval width median "
              f"{np.median(ci_w):.0f} ms{'; outside: ' if misses else ''}{'; '.join(misses)}")
        worse = [f"seed {i}: {r:.3f}" for i, r in enumerate(ratio) if r > 1.25]
        if worse:
            print(f"   auto/se3 vs truth above 1.25: {'; '.join(worse)}")


# ----------------------------------------------------------------- real logs (issue 20)
#
# Real receiver tracks as the GPS, with a pseudo-VO whose truth is known: the truth is the
# log's fixes smoothed in time (a smoothing spline, cut-off period REAL_CUTOFF_S, so the GPS
# keeps its real fix-to-fix error), sampled at 10 Hz from GPS time tau on; the pseudo-VO is that
# truth seen from a random camera frame (any heading, +-3 deg pitch, +-2 deg roll) with the
# 'realistic' drift. 2-D: the same log without heights (as GPX without <ele> or RMC-only NMEA
# reads), against a VO that equals the GPS (the fixes' own horizontal positions, timed at the
# fixes): its APE must be below 1 cm.

# The smoothing also removes real motion faster than the cut-off, which the GPS keeps: on
# fer-bumble the offset error and its interval both grow with the cut-off (2 s: -5 ms of
# +-6; 4 s: -26 of +-24; 8 s: -91 of +-99, zero drift), so the "truth" here is good to about
# one interval half-width; with the fixes as the truth (cut-off 0.5 s) -0.3 ms of +-0.3.
REAL_CUTOFF_S = 4.0
REAL_MIN_FIXES = 60  # usable: this many fixes over this many seconds, moving, plausible speeds
REAL_MIN_SPAN_S = 60.0
REAL_RTK_M = 0.1  # a receiver accuracy below this (OXTS RTK): its fixes are the truth
REAL_MIN_PATH_M = 100.0
REAL_MAX_SPEED_MPS = 70.0


def _random_camera(rng: np.random.Generator) -> np.ndarray:
    """A camera -> ENU rotation: random heading, small pitch and roll (columns x, y, z)."""
    from scipy.spatial.transform import Rotation

    from geovo.align import CAMERA_TO_LEVEL

    level = CAMERA_TO_LEVEL  # camera looking north, level
    turn = Rotation.from_euler("zyx", [rng.uniform(0, 360), rng.uniform(-2, 2),
                                       rng.uniform(-3, 3)], degrees=True).as_matrix()
    return turn @ level


def real_tracks(root: Path):
    """(name, GpsTrack, why-not-usable or None) of the gpsd logs, fer-bumble's GPX, KITTI OXTS."""
    import warnings as py_warnings

    from geovo.geo import track_to_local_m
    from geovo.io.gps import read_gps

    paths = sorted((root / "gps-logs" / "gpsd").glob("*.log"))
    paths += [root / "fer-bumble" / "gps_track.gpx"]
    paths += sorted((root / "kitti-raw").glob("*/*/oxts"))
    for path in paths:
        name = path.name if path.suffix else "/".join(path.parts[-3:])
        try:
            with py_warnings.catch_warnings():
                py_warnings.simplefilter("ignore")
                gps = read_gps(path)
        except Exception as err:  # noqa: BLE001 - a log geovo refuses is not usable here
            yield name, None, f"refused: {str(err)[:60]}"
            continue
        if len(gps) < REAL_MIN_FIXES:
            yield name, gps, f"{len(gps)} fixes"
            continue
        if gps.t_s[-1] - gps.t_s[0] < REAL_MIN_SPAN_S:
            yield name, gps, f"short ({gps.t_s[-1] - gps.t_s[0]:.0f} s)"
            continue
        p = track_to_local_m(gps)
        step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
        speed = step / np.diff(gps.t_s)
        if np.sum(step) < REAL_MIN_PATH_M:
            yield name, gps, f"path {np.sum(step):.0f} m"
        elif np.quantile(speed, 0.95) > REAL_MAX_SPEED_MPS:
            yield name, gps, f"jumps ({np.quantile(speed, 0.95):.0f} m/s)"
        else:
            yield name, gps, None


def real_case(gps, seed: int, drift: str = "realistic"):
    """(VO trajectory, true offset [s], truth at the poses in evaluate's local frame, the VO's
    scale error)."""
    from scipy.interpolate import make_smoothing_spline

    from geovo.geo import track_to_local_m

    rng = np.random.default_rng([seed, 21])
    p = track_to_local_m(gps)  # evaluate's frame: ENU at the first fix
    if not np.isfinite(p[:, 2]).all():
        p[:, 2] = 0.0
    dt_fix = float(np.median(np.diff(gps.t_s)))
    # A cubic smoothing spline, lam = dt / omega_c^4: gain 1 / (1 + (omega / omega_c)^4), half
    # power at the period REAL_CUTOFF_S, positive at every frequency, and a steady motion stays
    # steady up to the ends. (A Gaussian with padded ends brakes there; a Savitzky-Golay
    # filter inverts the fix-to-fix alternation of a real log's speed (gain -13/35 at
    # Nyquist for 5 points), which made the true offset a local maximum of J on a boat log.)
    lam = dt_fix / (2 * math.pi / REAL_CUTOFF_S) ** 4
    acc = gps.accuracy_m[np.isfinite(gps.accuracy_m)]
    if acc.size and np.median(acc) < REAL_RTK_M:
        lam = 1e-9 * dt_fix  # RTK-class fixes: (nearly) interpolated, the fixes are the truth
    spline = make_smoothing_spline(gps.t_s, p, lam=lam, axis=0)
    tau = float(gps.t_s[0] + rng.uniform(2.0, 6.0))
    t_cam = np.arange(0.0, gps.t_s[-1] - 2.0 - tau, 1.0 / LONG_RATE_HZ)
    truth = spline(tau + t_cam)
    r0 = _random_camera(rng)
    scale_sigma, walk, bias = DRIFTS[drift]
    d_inc = np.diff(truth, axis=0)
    d_len = np.linalg.norm(d_inc, axis=1)
    psi = (np.radians(bias) / 1000.0 * np.cumsum(d_len) + np.radians(walk)
           * np.cumsum(np.sqrt(d_len) * rng.standard_normal(d_len.size)))
    c, s = np.cos(psi), np.sin(psi)
    scale = 1.0 + scale_sigma * rng.standard_normal()
    inc = scale * np.column_stack(
        [c * d_inc[:, 0] - s * d_inc[:, 1], s * d_inc[:, 0] + c * d_inc[:, 1], d_inc[:, 2]])
    p_vo = np.vstack([np.zeros(3), np.cumsum(inc, axis=0)]) @ r0  # rows: R0^T p
    poses = np.tile(np.eye(4), (t_cam.size, 1, 1))  # orientation unused (no lever arm)
    poses[:, :3, 3] = p_vo
    return Trajectory(poses, t_cam), tau, truth, scale - 1.0


def vo_equal_to_gps_2d(gps, seed: int):
    """(2-D GPS: heights removed, VO = its fixes' own horizontal positions in a camera frame,
    timed at the fixes from frame 0 at GPS time tau; tau)."""
    from dataclasses import replace

    from geovo.align import CAMERA_TO_LEVEL
    from geovo.geo import to_local_m

    rng = np.random.default_rng([seed, 22])
    gps2 = replace(gps, height_m=np.full(len(gps), np.nan), source=f"{gps.source} (2-D)")
    p = to_local_m(gps2.lat_deg, gps2.lon_deg, np.zeros(len(gps2)))
    p[:, 2] = 0.0  # the horizontal plane of the tangent frame
    first = 2
    tau = float(gps2.t_s[first])
    # a level VO frame (the 2-D GPS has no heights to tilt it against): heading only
    head = math.radians(rng.uniform(0, 360))
    rz = np.array([[math.cos(head), -math.sin(head), 0], [math.sin(head), math.cos(head), 0],
                   [0, 0, 1.0]])
    q = (p[first:] - p[first]) @ (rz @ CAMERA_TO_LEVEL)
    poses = np.tile(np.eye(4), (q.shape[0], 1, 1))
    poses[:, :3, 3] = q
    return gps2, Trajectory(poses, gps2.t_s[first:] - tau), tau


def real_logs_section(root: Path, n_seeds: int) -> None:
    print(f"7. real GPS logs as the GPS, pseudo-VO with known truth ({n_seeds} seeds per log: "
          "camera frame, offset, drift)")
    skipped = []
    rows = []
    for name, gps, why in real_tracks(root):
        if why is not None:
            skipped.append((name, why))
            continue
        for seed in range(n_seeds):
            traj, tau, truth, scale_err = real_case(gps, seed)
            res = {}
            for m in ("auto", "se3", "yaw"):
                res[m] = evaluate(traj, gps, EvaluateConfig(align=AlignConfig(method=m)))
            a = res["auto"]
            lo, hi = a.metrics["offset_ci_s"]
            gps2, vo2, tau2 = vo_equal_to_gps_2d(gps, seed)
            e2 = {m: evaluate(vo2, gps2, EvaluateConfig(align=AlignConfig(method=m)))
                  for m in ("auto", "se3")}
            rows.append(dict(
                log=name, seed=seed, fixes=len(gps), scale_pct=100 * scale_err,
                km=a.metrics["gps_distance_m"] / 1e3,
                auto=ape_truth_m(a, truth), se3=ape_truth_m(res["se3"], truth),
                yaw=ape_truth_m(res["yaw"], truth), auto_g=ape_rmse_m(a.metrics),
                se3_g=ape_rmse_m(res["se3"].metrics), path=a.alignment.auto_path,
                off_err_ms=1e3 * (a.metrics["offset_s"] - tau), ci_ms=1e3 * (hi - lo),
                off_in=lo <= tau <= hi,
                ape2d_auto_cm=100 * ape_rmse_m(e2["auto"].metrics),
                ape2d_se3_cm=100 * ape_rmse_m(e2["se3"].metrics),
                off2d_ms=1e3 * (e2["auto"].metrics["offset_s"] - tau2)))
    print(f"   usable: {len({r['log'] for r in rows})} logs; not usable: {len(skipped)} "
          f"(fewer than {REAL_MIN_FIXES} fixes, under {REAL_MIN_SPAN_S:g} s, a path under "
          f"{REAL_MIN_PATH_M:g} m, or jumps)")
    print(f"   {'log':24s} seed fixes    km scale % | APE vs truth [m] auto   se3   yaw  "
          f"auto/se3 | vs GPS auto/se3 | path      | offset err  CI width in | 2-D VO=GPS APE [cm] "
          f"auto se3 offset err")
    for r in rows:
        print(f"   {r['log'][:24]:24s} {r['seed']:4d} {r['fixes']:5d} {r['km']:5.2f} "
              f"{r['scale_pct']:+7.2f} | "
              f"{r['auto']:20.3f} {r['se3']:5.3f} {r['yaw']:5.2f} {r['auto'] / r['se3']:9.3f} | "
              f"{r['auto_g'] / r['se3_g']:15.3f} | {str(r['path']):9s} | "
              f"{r['off_err_ms']:+8.1f} ms {r['ci_ms']:6.0f} ms "
              f"{'yes' if r['off_in'] else 'NO ':3s} | "
              f"{r['ape2d_auto_cm']:24.4f} {r['ape2d_se3_cm']:7.4f} {r['off2d_ms']:+8.3f} ms")
    ratio = np.array([r["auto"] / r["se3"] for r in rows])
    print(f"   acceptance: auto/se3 <= 1.25 on {np.sum(ratio <= 1.25)}/{ratio.size} (worst "
          f"{ratio.max():.3f}); offset in its 95 % interval on "
          f"{sum(r['off_in'] for r in rows)}/{len(rows)}; 2-D APE < 1 cm on "
          f"{sum(max(r['ape2d_auto_cm'], r['ape2d_se3_cm']) < 1.0 for r in rows)}/{len(rows)}")
    reasons = {}
    for _, why in skipped:
        key = why.split(" ")[-1] if why.endswith("fixes") else why.split(" ")[0]
        reasons[key] = reasons.get(key, 0) + 1
    print(f"   not usable, by reason: {reasons}")
    scale_bias_lines(root)


def scale_bias_lines(root: Path) -> None:
    """The Δs offset's blind spot: a VO scale error s moves tau by ~ -s v / a where the speed
    trends (J matches (1 + s) v(t - tau) to v(t)); the interval does not see it (a bias, not
    noise). KITTI's OXTS (11 s of a steadily accelerating car, RTK fixes = the truth, zero
    drift but the scale): not an acceptance case (too short), a reproducer. Since the
    scale-free refinement (J_s, README "Choosing the offset") the error stays inside +-2 ms."""
    from geovo.io.gps import read_gps

    oxts = sorted((root / "kitti-raw").glob("*/*/oxts"))
    if not oxts:
        return
    gps = read_gps(oxts[0])
    DRIFTS.setdefault("none", (0.0, 0.0, 0.0))
    traj, tau, _, _ = real_case(gps, 0, "none")
    parts = []
    for s in (0.0, 0.005, -0.005, 0.01):
        poses = traj.poses.copy()
        poses[:, :3, 3] *= 1.0 + s
        m = evaluate(Trajectory(poses, traj.timestamps_s), gps, EvaluateConfig()).metrics
        lo, hi = m["offset_ci_s"]
        parts.append(f"scale {100 * s:+.1f} %: offset error {1e3 * (m['offset_s'] - tau):+6.1f} ms "
                     f"(95 % +-{5e2 * (hi - lo):.1f}, {'in' if lo <= tau <= hi else 'OUT'}; "
                     f"{m['sync_cost_kind']}, fitted scale {m['sync_vo_scale']:.4f})")
    print(f"   VO scale error vs the offset, {oxts[0].parts[-2]} (5 s of VO): " + "; ".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--more-seeds", type=int, default=100,
                    help="seeds of the lever-arm paired comparison beyond --seeds")
    ap.add_argument("--coverage-seeds", type=int, default=50)
    ap.add_argument("--clock-seeds", type=int, default=20)
    ap.add_argument("--sim-dir", type=Path, default=None,
                    help="a `geovo simulate drive` folder for section 5 (uses its vo_sim.txt)")
    ap.add_argument("--minutes", type=float, default=30.0,
                    help="length of the long drives of section 6 (issue 20: >= 30)")
    ap.add_argument("--drift", default="low,realistic",
                    help=f"section 6: pseudo-VO drifts, comma-separated ({', '.join(DRIFTS)})")
    ap.add_argument("--real-logs", action="store_true",
                    help="only section 7: real GPS logs (gpsd, fer-bumble GPX, KITTI OXTS) with "
                    "a pseudo-VO of known truth; --seeds cases per log (default here 5)")
    ap.add_argument("--only", choices=("rotation", "coverage", "fer", "clock", "realvo", "long",
                                       "real"))
    args = ap.parse_args()
    args.seeds_given = any(a.startswith("--seeds") for a in sys.argv[1:])
    root = Path(os.environ.get("GEOVO_DATA", "../shared/data")) / "fer-bumble"
    sections = {
        "rotation": lambda: rotation_section(args.seeds, args.more_seeds),
        "coverage": lambda: coverage_section(args.coverage_seeds),
        "fer": lambda: fer_section(root),
        "clock": lambda: clock_section(args.clock_seeds),
        "realvo": lambda: real_vo_section(root, args.sim_dir),
        "long": lambda: long_section(args.seeds, args.minutes, tuple(args.drift.split(","))),
        "real": lambda: real_logs_section(root.parent, args.seeds if args.seeds_given else 5),
    }
    if args.real_logs:
        args.only = "real"
    for name, run in sections.items():
        if args.only and name != args.only:
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        print(f"   ({time.perf_counter() - t0:.0f} s wall, {time.process_time() - c0:.0f} s CPU; "
              f"load average {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
