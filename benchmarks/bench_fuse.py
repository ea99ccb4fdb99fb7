"""Acceptance numbers of `geovo fuse` (issue 22) on simulated drives, plus speed and memory.

    PYTHONPATH=src python benchmarks/bench_fuse.py [--seeds N] [--minutes M] [--sim-dir D] \
        [--rig kitti|bumblebee] [--only SEEDS]
    PYTHONPATH=src python benchmarks/bench_fuse.py --noise-vo [--seeds N] [--minutes M] [--speed]
    PYTHONPATH=src python benchmarks/bench_fuse.py --one-run MINUTES   # speed/RSS of one solve
    PYTHONPATH=src python benchmarks/bench_fuse.py --kitti [--seeds N] [--gps-bias B --gps-tau T]

Default: the simulator's own VO model. `geovo simulate drive --no-render` (a
--minutes drive per seed, GPS 0.5 m white + 0.5 m Gauss-Markov bias with tau 60 s
per axis, vertical x1.5; written once into --sim-dir and reused: ~45 s CPU per
10 min drive) gives vo_sim.txt (the feature-track VO through geovo's estimator),
truth_frames.csv, truth_gps_error.csv and truth.json; each seed is fused two ways
(without and with the VO scale state, the default) and scored
against the truth like the noise-model path (see `sim_case`), plus the sim VO's own
error per step. The VO noise is estimated from the data (--vo-noise estimate), as a
user would run it.

--rig: the simulated stereo rig of that path (SIM_RIGS): bumblebee (DriveConfig's
default, f b = 59 px m) or kitti (KITTI raw's grey pair, f b = 388 px m); the issue 22
figures are the kitti rig's, where the VO model is the 1 %-class VO the fusion is for.

--noise-vo: the earlier path, a VO built here from the true key-frame motion with the
graph's own noise model (below).

--kitti: the real drive (KITTI raw 2011_09_26 drive 0001 in $GEOVO_DATA): a VO built
from the OXTS ground-truth camera poses with KITTI_VO's noise, the OXTS degraded with
`geovo gps degrade` to 1 Hz, `geovo fuse` through the CLI, scored against the OXTS
(see `kitti_case`).

--noise-vo's path is the simulator's (`sim.motion.make_motion`, kind turns, speed
varying +-40 %, the DriveConfig defaults); key-frames every 3rd frame at 25 Hz. The VO
is built here from the true key-frame motion with the graph's own noise model
(sigma_t = a_t |dp| + c_t, sigma_r = a_r |dtheta| + c_r, values below). GPS: 1 Hz, 0.5 m white +
0.5 m Gauss-Markov bias (tau 60 s) per axis (sim.gps_noise), vertical x1.5.
Scores per seed against the truth: horizontal RMSE of the fused key-frames, of the
GPS interpolated at them and of the SE(3)-aligned VO; the bias floor (RMS of the
bias drawn); RPE over 10 m; heading RMSE above 2 m/s; coverage of the 95 %
horizontal ellipses; a 60 s outage's error growth in % of its distance.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from geovo.config import FuseConfig
from geovo.fuse import fuse
from geovo.fuse.attitude import angle_diff_deg, heading_pitch_roll_deg
from geovo.fuse.graph import interpolate_poses
from geovo.geo import from_local_m, to_local_m
from geovo.georef import Timing
from geovo.sim.config import DriveConfig
from geovo.sim.gps_noise import gauss_markov
from geovo.sim.motion import make_motion
from geovo.types import GpsTrack, Trajectory

VO = {"a_t": 0.01, "c_t": 0.003, "a_r": 0.03, "c_r": 0.02}  # a 1 %-class VO (see docstring)
KEY_HZ = 25.0 / 3.0
ORIGIN = (45.8, 15.97, 120.0)


def make_drive(seed: int, minutes: float) -> dict:
    rng = np.random.default_rng([seed, 22])
    cfg = DriveConfig()
    motion = make_motion(cfg.motion.model_copy(update={"duration_s": 60.0 * minutes}),
                         cfg.rig, rng, after_s=2.0)
    t = np.arange(0.0, 60.0 * minutes, 1.0 / KEY_HZ)
    truth = motion.poses(t)
    rel = np.linalg.inv(truth[:-1]) @ truth[1:]
    dp = np.linalg.norm(rel[:, :3, 3], axis=1)
    dth = np.degrees(Rotation.from_matrix(rel[:, :3, :3]).magnitude())
    st = VO["a_t"] * dp + VO["c_t"]
    sr = np.radians(VO["a_r"] * dth + VO["c_r"])
    noise = np.tile(np.eye(4), (len(rel), 1, 1))
    noise[:, :3, :3] = Rotation.from_rotvec(sr[:, None] * rng.standard_normal((len(rel), 3))
                                            ).as_matrix()
    noise[:, :3, 3] = st[:, None] * rng.standard_normal((len(rel), 3))
    meas = rel @ noise
    vo = np.empty_like(truth)
    vo[0] = np.eye(4)
    for k in range(len(meas)):
        vo[k + 1] = vo[k] @ meas[k]
    offset = 3.3
    t_gps = np.arange(np.ceil(offset), offset + t[-1], 1.0)
    at_fix = interpolate_poses(t_gps - offset, t, truth)
    axis = np.array([1.0, 1.0, 1.5])
    bias = np.column_stack([gauss_markov(t_gps, 60.0, 0.5, rng) for _ in range(3)]) * axis
    white = 0.5 * rng.standard_normal((t_gps.size, 3)) * axis
    z = at_fix[:, :3, 3] + bias + white
    lat, lon, h = from_local_m(z, ORIGIN, "enu")
    gps = GpsTrack(t_gps - t_gps[0], lat, lon, h, np.ones(t_gps.size))
    tl, tn, th = from_local_m(truth[:, :3, 3], ORIGIN, "enu")
    p_true = to_local_m(tl, tn, th, "enu", origin=(lat[0], lon[0], h[0]))
    speed = np.gradient(np.asarray(motion.distance_m(t)), t)
    return {"traj": Trajectory(vo, t), "gps": gps, "timing": Timing(offset - t_gps[0]),
            "truth": truth, "p_true": p_true, "bias": bias, "z": z, "t_gps": t_gps,
            "speed": speed, "gps_local": to_local_m(lat, lon, h, "enu", origin=(lat[0], lon[0],
                                                                                 h[0]))}


def _kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R a + t - b|."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ d @ u.T
    return r, cb - r @ ca


def _rpe(p_est: np.ndarray, p_true: np.ndarray, r_est=None, r_true=None,
         seg_m: float = 10.0) -> float:
    """RMS error of the displacement over 10 m of path; with rotations in each start pose's
    own frame (so a VO's heading drift since the start does not count), else in ENU
    (the GPS has no orientation)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_true, axis=0), axis=1))])
    j = np.searchsorted(s, s + seg_m)
    ok = j < len(s)
    i = np.flatnonzero(ok)
    de, dt = p_est[j[ok]] - p_est[i], p_true[j[ok]] - p_true[i]
    if r_est is not None:
        de = np.einsum("nji,nj->ni", r_est[i], de)
        dt = np.einsum("nji,nj->ni", r_true[i], dt)
    e = de - dt
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _fuse(d: dict, gps: GpsTrack | None = None):
    r0 = d["truth"][0, :3, :3] @ Rotation.from_euler("z", 2.0, degrees=True).as_matrix()
    cfg = FuseConfig(vo_noise="config", vo_sigma_t_per_m=VO["a_t"], vo_sigma_t_m=VO["c_t"],
                     vo_sigma_r_per_deg=VO["a_r"], vo_sigma_r_deg=VO["c_r"], gps_sigma_m=0.5,
                     bias_sigma_m=0.5, bias_tau_s=60.0)
    return fuse(d["traj"], gps or d["gps"], d["timing"], r0, d["p_true"][0] + 2.0, cfg)


def _acceptance(d: dict, fuse_with) -> tuple[dict, object, np.ndarray]:
    """The issue's acceptance quantities of one drive, shared by both VO paths: the fusion
    with every fix and with a 60 s outage in the middle (`fuse_with(gps)`: None = all
    fixes). Returns (row, the full fusion, the key-frames inside the outage)."""
    r = fuse_with(None)
    p, pt = r.key_poses[:, :3, 3], d["p_true"]
    g_key = d["timing"].gps_time_s(r.key_t_cam_s)
    gl = d["gps_local"]
    t_rel = d["gps"].t_s
    gps_at = np.column_stack([np.interp(g_key, t_rel, gl[:, i]) for i in range(3)])
    vo_r, vo_t = _kabsch(d["traj"].positions_m, pt)
    vo_al = d["traj"].positions_m @ vo_r.T + vo_t
    hd, _, _ = heading_pitch_roll_deg(r.key_poses[:, :3, :3])
    ht, _, _ = heading_pitch_roll_deg(d["truth"][:, :3, :3])
    fast = d["speed"] > 2.0
    e2 = p[:, :2] - pt[:, :2]
    q = np.einsum("ni,nij,nj->n", e2, np.linalg.inv(r.key_cov_enu_m2[:, :2, :2]), e2)
    g = d["gps"]
    mid = 0.5 * g.t_s[-1]
    out = fuse_with(g.subset((g.t_s < mid) | (g.t_s > mid + 60.0)))
    inside = (g_key >= mid) & (g_key <= mid + 60.0)
    oe = np.linalg.norm((out.key_poses[:, :3, 3] - pt)[:, :2], axis=1)
    dist = float(np.sum(np.linalg.norm(np.diff(pt[inside], axis=0), axis=1)))
    ii = np.flatnonzero(inside)
    row = {
        "fused_rmse": float(np.sqrt(np.mean(np.sum(e2**2, axis=1)))),
        "gps_rmse": float(np.sqrt(np.mean(np.sum((gps_at - pt)[:, :2] ** 2, axis=1)))),
        "vo_ate": float(np.sqrt(np.mean(np.sum((vo_al - pt)[:, :2] ** 2, axis=1)))),
        "rpe_fused": _rpe(p, pt, r.key_poses[:, :3, :3], d["truth"][:, :3, :3]),
        "rpe_vo": _rpe(d["traj"].positions_m, pt, d["traj"].rotations, d["truth"][:, :3, :3]),
        "rpe_gps": _rpe(gps_at, pt),
        "heading_rmse": float(np.sqrt(np.mean(angle_diff_deg(hd, ht)[fast] ** 2))),
        "coverage95": float(np.mean(q < chi2.ppf(0.95, 2))),
        "outage_growth_pct": float(oe[ii].max() - oe[ii[0]]) / dist * 100.0,
        "solve_s": r.solve_s,
    }
    return row, r, inside


def score(seed: int, minutes: float) -> dict:
    d = make_drive(seed, minutes)
    row, _, _ = _acceptance(d, lambda gps: _fuse(d, gps))
    row["floor"] = float(np.sqrt(np.mean(np.sum(d["bias"][:, :2] ** 2, axis=1))))
    return row


# ------------------------------------------------------ the simulator's VO model (default)

SIM_GPS = ("--gps-bias-sigma", "0.5", "--gps-bias-tau", "60", "--gps-white-sigma", "0.5")
# --rig: the simulated stereo rig. bumblebee: DriveConfig's default (f 491 px, b 0.12 m,
# 640x480: f b = 59 px m). kitti: KITTI raw's grey pair (P_rect_00/01 of the
# 2011_09_26 calib in $GEOVO_DATA: f 721.5 px, b 0.537 m, 1242x375: f b = 388 px m) on the
# same drive. On the default rig the per-pair
# sim VO model (0.5 px noise, 1.7 m key-frame steps at 50 km/h) comes out 9-16 % short with
# ~14 % of its steps collapsed (at the true motion only ~30 % of its matches are inliers:
# the disparity noise, propagated through 1.7 m of forward motion, exceeds the 2 px gate
# away from the image centre), so it is not the 1-2 %-class VO the fusion is built for.
SIM_RIGS = {
    "bumblebee": {},
    "kitti": {"rig": {"f_px": 721.5377, "cx_px": 609.5593, "cy_px": 172.854, "width_px": 1242,
                      "height_px": 375, "baseline_m": 0.53715, "mount_height_m": 1.65}},
}


def sim_drive_dir(root, seed: int, minutes: float, rig: str = "bumblebee"):
    """The drive folder of a seed, written by `geovo simulate drive --no-render` if missing."""
    import json
    from pathlib import Path

    d = Path(root) / rig / f"m{minutes:g}" / f"s{seed}"
    extra: list[str] = []
    if SIM_RIGS[rig]:
        d.parent.mkdir(parents=True, exist_ok=True)
        cfg_file = d.parent / f"rig-{rig}.json"
        cfg_file.write_text(json.dumps(SIM_RIGS[rig]))
        extra = ["--config", str(cfg_file)]
    for _ in range(120):  # a folder without truth.json: another run is writing it (<= 20 min)
        if (d / "truth.json").is_file() or not d.exists():
            break
        time.sleep(10.0)
    if not (d / "truth.json").is_file():
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "geovo", "simulate", "drive", "--no-render",
                        "--seed", str(seed), "--duration-s", str(60.0 * minutes), *SIM_GPS,
                        *extra, "--workers", "1", "--out", str(d)], check=True,
                       stdout=subprocess.DEVNULL)
        print(f"  simulate drive seed {seed}: {time.perf_counter() - t0:.0f} s", flush=True)
    return d


def _read_truth_frames(path):
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    col = {k: np.array([float(r[k]) for r in rows]) for k in
           ("lat_deg", "lon_deg", "h_m", "qx", "qy", "qz", "qw", "t_camera_s")}
    return col


def load_sim(d) -> dict:
    """A `simulate drive` folder as the fusion's inputs and the truth at the key-frames."""
    import json

    from geovo.io.gps import read_gps
    from geovo.io.poses import read_kitti_poses
    from geovo.io.timestamps import read_frame_times

    truth = json.loads((d / "truth.json").read_text())
    step = int(truth["keyframe_step"])
    t_frames = read_frame_times(d / "frame_times.txt")
    vo = read_kitti_poses(d / "vo_sim.txt").poses
    n_key = len(vo)
    key = np.arange(n_key) * step
    t_key = t_frames[key]
    gps = read_gps(d / "gps.gpx")
    tf = _read_truth_frames(d / "truth_frames.csv")
    origin = (gps.lat_deg[0], gps.lon_deg[0], gps.height_m[0])  # the fusion's local ENU
    p_true = to_local_m(tf["lat_deg"][key], tf["lon_deg"][key], tf["h_m"][key], "enu",
                        origin=origin)
    r_true = Rotation.from_quat(np.column_stack([tf[k][key] for k in ("qx", "qy", "qz", "qw")])
                                ).as_matrix()  # camera -> ENU (axes parallel over 8 km: <0.1 deg)
    truth_poses = np.tile(np.eye(4), (n_key, 1, 1))
    truth_poses[:, :3, :3] = r_true
    truth_poses[:, :3, 3] = p_true
    err = np.loadtxt(d / "truth_gps_error.csv", delimiter=",", skiprows=1)
    p_all = to_local_m(tf["lat_deg"], tf["lon_deg"], tf["h_m"], "enu", origin=origin)
    speed_all = np.linalg.norm(np.gradient(p_all, t_frames, axis=0), axis=1)
    return {"traj": Trajectory(vo, t_key), "gps": gps, "timing": Timing(truth["offset_s"]),
            "truth": truth_poses, "p_true": p_true, "bias": err[:, 8:11],
            "floor": truth["gps_error_drawn"]["bias_rms_horizontal_m"],
            "speed": speed_all[key], "gps_local": to_local_m(gps.lat_deg, gps.lon_deg,
                                                             gps.height_m, "enu", origin=origin),
            "length_m": truth["drive"]["length_m"]}


def sim_vo_error(d: dict) -> dict:
    """The sim VO's error per key-frame step against the truth: scale, spread, tails."""
    rv = np.linalg.inv(d["traj"].poses[:-1]) @ d["traj"].poses[1:]
    rt = np.linalg.inv(d["truth"][:-1]) @ d["truth"][1:]
    dv = np.linalg.norm(rv[:, :3, 3], axis=1)
    dt = np.linalg.norm(rt[:, :3, 3], axis=1)
    rel = dv / dt - 1.0
    rot = Rotation.from_matrix(np.einsum("nji,njk->nik", rt[:, :3, :3], rv[:, :3, :3]))
    return {"vo_scale": float(dv.sum() / dt.sum()),
            "vo_step_err_median": float(np.median(rel)),
            "vo_step_err_mad": float(1.4826 * np.median(np.abs(rel - np.median(rel)))),
            "vo_step_below_-50pct": float(np.mean(rel < -0.5)),
            "vo_rot_err_deg_rms": float(np.degrees(np.sqrt(np.mean(rot.magnitude() ** 2))))}


def _fuse_sim(d: dict, cfg: FuseConfig, gps: GpsTrack | None = None):
    r0 = d["truth"][0, :3, :3] @ Rotation.from_euler("z", 2.0, degrees=True).as_matrix()
    return fuse(d["traj"], gps or d["gps"], d["timing"], r0, d["p_true"][0] + 2.0, cfg)


def _outage_bound(d: dict, inside: np.ndarray) -> float:
    """The VO's own drift inside the outage, % of its distance: the VO segment started on the
    true pose at the outage start and scaled by the true/VO distance ratio of the 60 s before
    it (what the GPS before the outage can tell about the scale at best); its largest error."""
    ii = np.flatnonzero(inside)
    k0 = ii[0]
    before = slice(max(k0 - (ii[-1] - k0), 0), k0 + 1)
    pv, pt = d["traj"].positions_m, d["p_true"]
    ratio = (np.sum(np.linalg.norm(np.diff(pt[before], axis=0), axis=1))
             / np.sum(np.linalg.norm(np.diff(pv[before], axis=0), axis=1)))
    seg = d["traj"].poses[ii]
    rel = np.linalg.inv(d["traj"].poses[k0]) @ seg
    rel[:, :3, 3] *= ratio
    p = (d["truth"][k0] @ rel)[:, :3, 3]
    e = np.linalg.norm((p - pt[ii])[:, :2], axis=1)
    dist = float(np.sum(np.linalg.norm(np.diff(pt[ii], axis=0), axis=1)))
    return float(e.max()) / dist * 100.0


def sim_case(d: dict, cfg: FuseConfig) -> dict:
    """One seed, one fusion setting: the issue's acceptance quantities."""
    row, r, inside = _acceptance(d, lambda gps: _fuse_sim(d, cfg, gps))
    row.update({
        "floor": d["floor"],
        "outage_vo_bound_pct": _outage_bound(d, inside),
        "nees": r.metrics["fused_nees"],
        "sigma_h_median": r.metrics["fused_sigma_h_median_m"],
        "vo_a_t": r.vo_noise.to_dict()["a_t_forward_m_per_m"],
    })
    if "fused_vo_scale" in r.metrics:
        row["scale"] = r.metrics["fused_vo_scale"]
        row["scale_sigma"] = r.metrics["fused_vo_scale_sigma"]
    return row


SIM_KEYS = ("fused_rmse", "gps_rmse", "floor", "vo_ate", "rpe_fused", "rpe_vo", "rpe_gps",
            "heading_rmse", "coverage95", "outage_growth_pct", "outage_vo_bound_pct")


def sim(seeds: int, minutes: float, root, only: list[int] | None = None,
        rig: str = "bumblebee") -> None:
    """The table over seeds 0..seeds-1; each seed's rows are kept in its folder
    (bench_rows.json, reused), so `--only` runs can fill them in parallel first."""
    import json

    base = FuseConfig(gps_sigma_m=0.5, bias_sigma_m=0.5, bias_tau_s=60.0)
    settings = {"no scale state": base.model_copy(update={"estimate_scale": False}),
                "scale state": base.model_copy(update={"estimate_scale": True})}
    rows = {k: [] for k in settings}
    vo_err = []
    for s in (only if only is not None else range(seeds)):
        folder = sim_drive_dir(root, s, minutes, rig)
        cache = folder / "bench_rows.json"
        got = json.loads(cache.read_text()) if cache.is_file() else {"rows": {}}
        d = None
        for name, cfg in settings.items():  # a row per setting, kept with its config
            key = json.dumps(cfg.model_dump(mode="json"), sort_keys=True)
            if got["rows"].get(name, {}).get("config") != key:
                d = d or load_sim(folder)
                got["rows"][name] = {"seed": s, **sim_case(d, cfg), "config": key}
        if d is not None:
            got.update(vo_err=sim_vo_error(d), length_m=d["length_m"])
            cache.write_text(json.dumps(got))
        d = {"length_m": got["length_m"]}
        vo_err.append(got["vo_err"])
        for name in settings:
            rows[name].append(got["rows"][name])
        r = rows["scale state"][-1]
        print(f"  seed {s}: VO scale {vo_err[-1]['vo_scale']:.3f} (fused scale "
              f"{r['scale']:.3f} +- {r['scale_sigma']:.3f}), fused {r['fused_rmse']:.3f} m, "
              f"GPS {r['gps_rmse']:.3f} m, floor {r['floor']:.3f} m", flush=True)
    print(f"\nsimulate drive VO model, rig {rig}, {seeds} seeds x {minutes:g} min "
          f"({d['length_m']:.0f} m for the last); VO error per key-frame step against the "
          "truth: median (min..max) over seeds")
    for k in vo_err[0]:
        v = np.array([e[k] for e in vo_err])
        print(f"  {k:24s} {np.median(v):8.4f} ({v.min():.4f}..{v.max():.4f})")
    for name, rs in rows.items():
        print(f"\n== {name} ==")
        hdr = "seed " + " ".join(f"{k[:11]:>11s}" for k in SIM_KEYS)
        print(hdr)
        for r in rs:
            print(f"{r['seed']:4d} " + " ".join(f"{r[k]:11.3f}" for k in SIM_KEYS))
        arr = {k: np.array([r[k] for r in rs]) for k in rs[0] if k not in ("seed", "config")}
        worst = {k: (arr[k].min() if k in ("coverage95",) else arr[k].max()) for k in arr}
        print("med  " + " ".join(f"{np.median(arr[k]):11.3f}" for k in SIM_KEYS))
        print("wrst " + " ".join(f"{worst[k]:11.3f}" for k in SIM_KEYS))
        ratios = {
            "fused/GPS (<= 0.85)": arr["fused_rmse"] / arr["gps_rmse"],
            "fused/floor (<= 1.15)": arr["fused_rmse"] / arr["floor"],
            "fused/VO-ATE (<= 0.5)": arr["fused_rmse"] / arr["vo_ate"],
            "RPE10 fused/VO (<= 1.2)": arr["rpe_fused"] / arr["rpe_vo"],
            "RPE10 GPS/fused": arr["rpe_gps"] / arr["rpe_fused"],
            "heading deg (<= 0.5)": arr["heading_rmse"],
            "coverage95 (0.90..0.99)": arr["coverage95"],
            "outage growth % (<= 1)": arr["outage_growth_pct"],
            "outage VO bound %": arr["outage_vo_bound_pct"],
            "chi2/dof": arr["nees"],
            "fused sigma_h median (CRB)": arr["sigma_h_median"],
            "VO a_t estimated": arr["vo_a_t"],
        }
        if "scale" in arr:
            ratios["fused VO scale"] = arr["scale"]
            ratios["(scale-truth)/sigma"] = (arr["scale"] - 1.0 / np.array(
                [e["vo_scale"] for e in vo_err])) / arr["scale_sigma"]
        for k, v in ratios.items():
            print(f"  {k:26s} median {np.median(v):8.3f}  min {v.min():8.3f}  max {v.max():8.3f}")


def one_run(minutes: float) -> None:
    d = make_drive(0, minutes)
    t0, c0 = time.perf_counter(), time.process_time()
    r = _fuse(d)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    # CPU time beside wall: on the shared machine the wall time includes waiting for the core
    print(f"{minutes:g} min: {len(r.key_t_cam_s)} key-frames, {len(r.fix_index)} fixes, "
          f"fuse {dt:.1f} s wall, {cpu:.1f} s CPU, {r.iterations} iterations, scale state "
          f"{r.config.estimate_scale}, peak RSS {rss:.0f} MB (load {os.getloadavg()[0]:.1f})")


# ------------------------------------------------------------------ the real drive (--kitti)

KITTI_DRIVE = ("kitti-raw", "2011_09_26", "2011_09_26_drive_0001_sync")
# The VO error model of the KITTI case: FuseConfig's defaults (1 %/m + 2 mm per axis, 0.02
# deg/deg + 0.01 deg per 10 Hz step), drawn once per seed; the fusion is told the same model
# (--vo-noise config). 1 %/m is 2x geovo's measured KITTI 06 RPE (~0.5 %): a pessimistic VO.
KITTI_VO = {"a_t": 0.01, "c_t": 0.002, "a_r": 0.02, "c_r": 0.01}


def _cli(*argv: str) -> None:
    """Run `geovo ARGV` in this process (the CLI edge, as a user types it); raise on exit != 0."""
    from geovo import cli

    old = sys.argv
    sys.argv = ["geovo", *argv]
    try:
        cli.main()
    except SystemExit as e:
        if e.code:
            raise RuntimeError(f"geovo {' '.join(argv)}: exit {e.code}") from None
    finally:
        sys.argv = old


def kitti_case(drive, work, seed: int, noise_m: float = 0.5, bias_m: float = 1.0,
               tau_s: float = 30.0) -> dict:
    """One seed on the real drive: VO from the OXTS truth, `gps degrade`, `fuse`, scored.

    Frames are the 108 OXTS samples (10 Hz; the drive's images are only 6). Truth: the
    OXTS itself; the camera pose from it through the calibration (T_cam0_imu), the GPS
    antenna is the OXTS (IMU) origin, so the lever arm is that origin in camera-0 axes.
    """
    import csv
    import json
    from pathlib import Path

    from geovo.io.datasets.kitti_raw import cam0_from_imu
    from geovo.io.gps import read_gps
    from geovo.io.gps.oxts import cam0_ground_truth, inv_rigid, read_oxts_log
    from geovo.io.poses import read_kitti_poses, write_kitti_poses
    from geovo.io.timestamps import write_frame_times

    drive, work = Path(drive), Path(work)
    work.mkdir(parents=True, exist_ok=True)
    log = read_oxts_log(drive)
    t_cam0_imu = cam0_from_imu(drive)
    t = (log.t_ns - log.t_ns[0]).astype(float) * 1e-9
    gt = cam0_ground_truth(log, t_cam0_imu, log.t_ns)  # camera 0, relative to frame 0
    rng = np.random.default_rng([seed, 2211])
    rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    dp = np.linalg.norm(rel[:, :3, 3], axis=1)
    dth = np.degrees(Rotation.from_matrix(rel[:, :3, :3]).magnitude())
    st = KITTI_VO["a_t"] * dp + KITTI_VO["c_t"]
    sr = np.radians(KITTI_VO["a_r"] * dth + KITTI_VO["c_r"])
    noise = np.tile(np.eye(4), (len(rel), 1, 1))
    noise[:, :3, :3] = Rotation.from_rotvec(sr[:, None] * rng.standard_normal((len(rel), 3))
                                            ).as_matrix()
    noise[:, :3, 3] = st[:, None] * rng.standard_normal((len(rel), 3))
    vo = np.empty_like(gt)
    vo[0] = np.eye(4)
    for k, m in enumerate(rel @ noise):
        vo[k + 1] = vo[k] @ m
    write_kitti_poses(work / "vo.txt", Trajectory(vo))
    write_frame_times(work / "times.txt", t)

    gpx = work / "gps.gpx"
    _cli("gps", "degrade", str(drive), "--out", str(gpx), "--noise-m", str(noise_m),
         "--bias-m", str(bias_m), "--bias-tau-s", str(tau_s), "--seed", str(seed), "--force")
    offset = json.loads((work / "gps.truth.json").read_text())["gps_time_of_input_start_s"]
    lever = t_cam0_imu[:3, 3]  # the OXTS origin in camera-0 axes
    out = work / "fused"
    _cli("fuse", "--poses", str(work / "vo.txt"), "--frame-times", str(work / "times.txt"),
         "--gps", str(gpx), "--offset", repr(float(offset)), "--lever-arm",
         *(repr(float(x)) for x in lever), "--vo-noise", "config", "--gps-sigma", str(noise_m),
         "--bias-sigma", str(bias_m), "--bias-tau", str(tau_s), "--out", str(out))

    # truth in ENU at the first OXTS sample: the IMU (antenna) and camera 0
    f = log.fields
    origin = (f[0, 0], f[0, 1], f[0, 2])
    p_imu = to_local_m(f[:, 0], f[:, 1], f[:, 2], "enu", origin=origin)
    r_imu = Rotation.from_euler("ZYX", f[:, [5, 4, 3]]).as_matrix()  # OXTS: x fwd, y left, z up
    imu_cam = inv_rigid(t_cam0_imu)  # camera 0 in IMU axes
    p_cam = p_imu + r_imu @ imu_cam[:3, 3]
    r_cam = r_imu @ imu_cam[:3, :3]
    head_true, _, _ = heading_pitch_roll_deg(r_cam)

    with open(out / "frames_georef.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))  # the frames inside the GPS span
    fr = np.array([int(r["frame"]) for r in rows])
    col = {k: np.array([float(r[k]) for r in rows]) for k in
           ("fused_lat_deg", "fused_lon_deg", "fused_h_m", "fused_heading_deg")}
    p_fused = to_local_m(col["fused_lat_deg"], col["fused_lon_deg"], col["fused_h_m"], "enu",
                         origin=origin)
    gps = read_gps(gpx)
    # every fused frame (fused_kitti.txt: local ENU at the first fix), for RPE and all frames
    kitti = read_kitti_poses(out / "fused_kitti.txt")
    assert len(kitti) == len(t), (len(kitti), len(t))
    lat, lon, h = from_local_m(kitti.positions_m, (gps.lat_deg[0], gps.lon_deg[0],
                                                   gps.height_m[0]), "enu")
    p_all = to_local_m(lat, lon, h, "enu", origin=origin)
    g_local = to_local_m(gps.lat_deg, gps.lon_deg, gps.height_m, "enu", origin=origin)
    g_frame = t[fr] + offset  # GPS time of each row's frame (degrade: an offset, no rate)
    gps_at = np.column_stack([np.interp(g_frame, gps.t_s, g_local[:, i]) for i in range(2)])
    truth = json.loads((work / "gps.truth.json").read_text())
    m = json.loads((out / "metrics.json").read_text())

    def rms_h(e):
        return float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))))

    dh = angle_diff_deg(col["fused_heading_deg"], head_true[fr])
    dh_all = angle_diff_deg(heading_pitch_roll_deg(kitti.rotations)[0], head_true)
    return {
        "seed": seed, "n_frames": len(t), "n_rows": len(fr), "n_fixes": truth["n_output"],
        "distance_m": float(np.sum(np.linalg.norm(np.diff(p_cam, axis=0), axis=1))),
        "fused_rmse": rms_h(p_fused - p_cam[fr]),
        "gps_rmse": rms_h(gps_at - p_imu[fr, :2]),
        "fused_rmse_all": rms_h(p_all - p_cam),
        "rpe_fused": _rpe(kitti.positions_m, p_cam, kitti.rotations, r_cam),
        "rpe_vo": _rpe(vo[:, :3, 3], p_cam, vo[:, :3, :3], r_cam),
        "rpe_gps": _rpe(gps_at, p_imu[fr, :2]),
        "heading_rmse": float(np.sqrt(np.mean(dh**2))),
        "heading_rmse_all": float(np.sqrt(np.mean(dh_all**2))),
        "heading_vo_true_start": float(np.sqrt(np.mean(angle_diff_deg(
            heading_pitch_roll_deg(r_cam[0] @ vo[:, :3, :3])[0], head_true) ** 2))),
        "cam_vs_yaw_deg": float(np.mean(angle_diff_deg(head_true, 90.0 - np.degrees(f[:, 5])))),
        "nees": m["fused_nees"],
    }


def kitti(seeds: int, noise_m: float, bias_m: float, tau_s: float) -> None:
    import tempfile
    from pathlib import Path

    root = Path(os.environ.get("GEOVO_DATA", Path(__file__).resolve().parents[2] / "shared"
                               / "data"))
    drive = root.joinpath(*KITTI_DRIVE)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [kitti_case(drive, Path(tmp) / f"s{s}", s, noise_m, bias_m, tau_s)
                for s in range(seeds)]
    r0 = rows[0]
    for r in rows:
        print(f"  seed {r['seed']}: fused {r['fused_rmse']:.3f} m, GPS {r['gps_rmse']:.3f} m, "
              f"RPE10 {r['rpe_fused']:.3f}/{r['rpe_vo']:.3f} m, heading "
              f"{r['heading_rmse']:.2f} deg")
    print(f"KITTI {KITTI_DRIVE[2]}: {r0['n_frames']} frames, {r0['distance_m']:.1f} m, "
          f"{r0['n_rows']} of them in the GPS span, {r0['n_fixes']} fixes; GPS {noise_m:g} m "
          f"white + {bias_m:g} m bias (tau "
          f"{tau_s:g} s); VO {KITTI_VO}; {seeds} seeds: mean (min..max)")
    for k in rows[0]:
        if k in ("seed", "n_frames", "n_rows", "distance_m"):
            continue
        v = np.array([r[k] for r in rows], float)
        print(f"  {k:18s} {v.mean():8.3f} ({v.min():.3f}..{v.max():.3f})")
    ok = [(r["fused_rmse"] <= r["gps_rmse"], r["rpe_fused"] <= 1.2 * r["rpe_vo"],
           r["heading_rmse"] <= 1.0) for r in rows]
    print("  seeds meeting fused<=GPS / RPE10<=1.2xVO / heading<=1 deg: "
          + " / ".join(str(sum(o[i] for o in ok)) for i in range(3)) + f" of {seeds}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--speed", action="store_true", help="time 10 min and 60 min solves")
    ap.add_argument("--one-run", type=float, default=None)
    ap.add_argument("--kitti", action="store_true", help="the real drive (KITTI raw 0001)")
    ap.add_argument("--noise-vo", action="store_true",
                    help="a VO built from the truth with the graph's noise model (not the sim's)")
    ap.add_argument("--sim-dir", default=os.path.join("results", "bench-fuse-sim"),
                    help="simulate-drive folders, written once per seed and minutes")
    ap.add_argument("--rig", choices=sorted(SIM_RIGS), default="bumblebee",
                    help="the simulated stereo rig (see SIM_RIGS)")
    ap.add_argument("--only", default=None,
                    help="comma-separated seeds: fill their cached rows only (parallel runs)")
    ap.add_argument("--gps-noise", type=float, default=0.5, help="--kitti: white sigma [m]")
    ap.add_argument("--gps-bias", type=float, default=1.0, help="--kitti: bias sigma [m]")
    ap.add_argument("--gps-tau", type=float, default=30.0, help="--kitti: bias tau [s]")
    a = ap.parse_args()
    if a.kitti:
        kitti(a.seeds, a.gps_noise, a.gps_bias, a.gps_tau)
        return
    if a.one_run is not None:
        one_run(a.one_run)
        return
    if not a.noise_vo:
        only = [int(x) for x in a.only.split(",")] if a.only else None
        sim(a.seeds, a.minutes, a.sim_dir, only, a.rig)
        return
    rows = [score(s, a.minutes) for s in range(a.seeds)]
    keys = rows[0].keys()
    print(f"{a.seeds} seeds, {a.minutes:g} min drives: mean (min..max)")
    for k in keys:
        v = np.array([r[k] for r in rows])
        print(f"  {k:18s} {v.mean():8.3f} ({v.min():.3f}..{v.max():.3f})")
    m = {k: np.mean([r[k] for r in rows]) for k in keys}
    print(f"  fused/GPS {m['fused_rmse'] / m['gps_rmse']:.2f}, fused/floor "
          f"{m['fused_rmse'] / m['floor']:.2f}, fused/VO-ATE {m['fused_rmse'] / m['vo_ate']:.3f}, "
          f"RPE10 fused/VO {m['rpe_fused'] / m['rpe_vo']:.2f}, GPS/VO "
          f"{m['rpe_gps'] / m['rpe_vo']:.1f}")
    if a.speed:
        for minutes in (10.0, 60.0):
            subprocess.run([sys.executable, __file__, "--one-run", str(minutes)], check=True)


if __name__ == "__main__":
    main()
