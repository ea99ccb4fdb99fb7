"""Does the renderer's image motion follow its geometry? A dense check, no tracker.

For a pose of a rendered straight drive and a known motion (forward steps, small and
large yaw and pitch), the second view is warped back onto the first through the exact
per-pixel geometry (depth from the renderer, Lanczos-4 resampling of Gaussian-blurred
images, sigma 1 px, which keeps aliasing out of the comparison). Over each surface
class (road, facades, the sky panorama at infinity) a scale s of the true motion and an
extra pitch are fitted by minimising the mean squared difference of the two images
(Nelder-Mead). A renderer whose images move as the geometry says gives s = 1 and pitch
0; issue 13's VO pitch drift (+0.007 deg per metre, ~6 mdeg per 0.88 m frame) would
need an extra pitch of that size per frame.

Measured (seed-13 straight drive, poses 100 and 300): forward 0.44 / 0.88 m, s within
0.2 % and the pitch within +-1 mdeg (+-0.008 px) of zero on road and facades, with no
common sign; yaw / pitch 0.5 deg (4 px) within 0.5 %; 0.05 deg (0.4 px) within 1.4 %,
i.e. 0.006 px, where the fit itself is at its limit. The drift came from the VO's
clamping of far points' negative disparities (estimator.floor_policy), not from the
images.

    .venv/bin/python benchmarks/bench_sim_motion.py [--poses 100,300]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial.transform import Rotation

from geovo.sim.config import DriveConfig, MotionConfig
from geovo.sim.drive import scene_of, simulate_drive
from geovo.sim.render import render_view_depth

BLUR_PX = 1.0


def _straight_drive():
    cfg = DriveConfig(seed=13, motion=MotionConfig(
        kind="turns", duration_s=64.0, speed_kmh=40.0, speed_variation=0.0, straight_m=2000.0,
        turn_radius_m=20.0, turn_angles_deg=(0.0,), jitter_pitch_deg=0.0,
        jitter_roll_deg=0.0))
    data = simulate_drive(cfg)
    return data, scene_of(data)


def fit(scene, cam, P0, P1) -> dict[str, tuple[float, float, int]]:
    """{class: (scale of the true motion, extra pitch [mdeg], pixels used)}."""
    f, cx, cy, W, H = cam.f_px, cam.cx_px, cam.cy_px, cam.width_px, cam.height_px
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    ray = np.stack([(uu - cx) / f, (vv - cy) / f, np.ones_like(uu)], -1)
    I0, Z0 = render_view_depth(scene, P0, cam)
    I1, _ = render_view_depth(scene, P1, cam)
    I0 = cv2.GaussianBlur(I0, (0, 0), BLUR_PX)
    I1 = cv2.GaussianBlur(I1, (0, 0), BLUR_PX)
    T = np.linalg.inv(P1) @ P0  # camera 0 -> camera 1
    rv = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    sky = Z0 > 1e29
    inv_z = np.where(sky, 0.0, 1.0 / np.where(sky, 1.0, Z0))
    Xw = ray * np.where(sky, 1.0, Z0)[..., None] @ P0[:3, :3].T + P0[:3, 3]
    road = ~sky & (np.abs(Xw[..., 2]) < 1e-3)
    classes = {"road": road, "facade": ~sky & ~road, "sky": sky}
    has_t = np.linalg.norm(T[:3, 3]) > 1e-9

    def warp(s: float, pitch_mdeg: float):
        R = Rotation.from_rotvec([np.radians(pitch_mdeg * 1e-3), 0.0, 0.0]).as_matrix() @ \
            Rotation.from_rotvec(rv * (1.0 if has_t else s)).as_matrix()
        Y = ray @ R.T + inv_z[..., None] * ((s if has_t else 1.0) * T[:3, 3])
        u1 = f * Y[..., 0] / Y[..., 2] + cx
        v1 = f * Y[..., 1] / Y[..., 2] + cy
        return cv2.remap(I1, u1.astype(np.float32), v1.astype(np.float32),
                         cv2.INTER_LANCZOS4), u1, v1

    _, u1, v1 = warp(1.0, 0.0)
    inside = (u1 > 8) & (u1 < W - 9) & (v1 > 8) & (v1 < H - 9)
    log_z = np.log(np.minimum(Z0, 1e4)).astype(np.float32)
    edge = cv2.dilate((np.abs(cv2.Laplacian(log_z, cv2.CV_32F)) > 0.05).astype(np.uint8),
                      np.ones((7, 7)))
    out = {}
    for name, m in classes.items():
        if has_t and name == "sky":
            continue  # a translation does not move the sky: nothing to fit
        m = cv2.erode((m & inside & (edge == 0)).astype(np.uint8), np.ones((9, 9))) > 0
        if m.sum() < 2000:
            continue

        def cost(p, m=m):
            return float(np.mean((warp(p[0], p[1] if has_t else 0.0)[0][m] - I0[m]) ** 2))

        if has_t:  # scale of the step and an extra pitch
            r = minimize(cost, [1.0, 0.0], method="Nelder-Mead", options={
                "xatol": 1e-4, "fatol": 1e-9,
                "initial_simplex": [[1.0, 0.0], [1.01, 0.0], [1.0, 5.0]]})
            out[name] = (float(r.x[0]), float(r.x[1]), int(m.sum()))
        else:  # a rotation: its scale only (an extra pitch would be the same unknown)
            r = minimize_scalar(lambda x, c=cost: c([x, 0.0]), bounds=(0.8, 1.2),
                                method="bounded", options={"xatol": 1e-5})
            out[name] = (float(r.x), float("nan"), int(m.sum()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", default="100,300", help="pose indices of the straight drive")
    args = ap.parse_args()
    data, scene = _straight_drive()
    cam = data.camera
    px_per_mdeg = np.radians(1e-3) * cam.f_px

    def moved(P, fwd=0.0, yaw=0.0, pitch=0.0):
        Q = P.copy()
        Q[:3, :3] = P[:3, :3] @ Rotation.from_rotvec(np.radians([pitch, yaw, 0.0])).as_matrix()
        Q[:3, 3] = P[:3, 3] + fwd * P[:3, 2]
        return Q

    cases = [("forward 0.44 m", {"fwd": 0.44}), ("forward 0.88 m", {"fwd": 0.88}),
             ("yaw 0.05 deg", {"yaw": 0.05}), ("yaw 0.5 deg", {"yaw": 0.5}),
             ("pitch 0.05 deg", {"pitch": 0.05}), ("pitch 0.5 deg", {"pitch": 0.5})]
    print(f"scale s of the true motion and extra pitch [mdeg] ({px_per_mdeg:.4f} px per mdeg) "
          "per surface class; s = 1, pitch 0 means the images move as the geometry says")
    for k in (int(x) for x in args.poses.split(",")):
        P0 = data.poses_world[k]
        for label, kw in cases:
            res = fit(scene, cam, P0, moved(P0, **kw))
            cols = " | ".join(f"{c} s {s:.4f}" + ("" if np.isnan(p) else f" pitch {p:+.2f}")
                             for c, (s, p, _n) in res.items())
            print(f"pose {k:4d} {label:15s} {cols}", flush=True)


if __name__ == "__main__":
    main()
