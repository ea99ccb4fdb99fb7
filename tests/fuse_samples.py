"""A synthetic drive with a known truth for the fusion tests: VO with the graph's own noise
model, a GPS with white noise and a Gauss-Markov bias (sim.gps_noise), built directly (fast)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from geovo.fuse.graph import interpolate_poses
from geovo.geo import from_local_m, to_local_m
from geovo.georef import Timing
from geovo.sim.gps_noise import gauss_markov
from geovo.types import GpsTrack, Trajectory

# camera -> ENU of a level camera looking north: x -> east, y (down) -> -up, z -> north
LEVEL_NORTH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
ORIGIN = (45.8, 15.97, 120.0)


def drive(seed: int, duration_s: float = 20.0, speed_mps: float = 14.0,
          key_hz: float = 25.0 / 3.0, a_t: float = 0.01, c_t: float = 0.002,
          a_r: float = 0.02, c_r: float = 0.01, white_m: float = 0.5, bias_m: float = 0.5,
          tau_s: float = 60.0, vertical: float = 1.5, yaw_rate_dps: float = 0.0,
          offset_s: float = 3.3, vo_scale: float = 1.0, lever_arm_m=(0.0, 0.0, 0.0)) -> dict:
    """Truth, VO and GPS of a drive (straight at yaw_rate 0, else a steady right turn).

    vo_scale: every VO translation is this times the true one (a scale error);
    lever_arm_m: the GPS antenna in the camera frame (x right, y down, z forward)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / key_hz)
    n = t.size
    yaw = np.radians(yaw_rate_dps) * t
    rot = np.stack([Rotation.from_euler("z", -y).as_matrix() @ LEVEL_NORTH for y in yaw])
    fwd = rot[:, :, 2]
    p = np.zeros((n, 3))
    p[1:] = np.cumsum(0.5 * (fwd[1:] + fwd[:-1]) * speed_mps / key_hz, axis=0)
    truth = np.tile(np.eye(4), (n, 1, 1))
    truth[:, :3, :3] = rot
    truth[:, :3, 3] = p
    rel = np.linalg.inv(truth[:-1]) @ truth[1:]
    dp = np.linalg.norm(rel[:, :3, 3], axis=1)
    dth = np.degrees(Rotation.from_matrix(rel[:, :3, :3]).magnitude())
    st, sr = a_t * dp + c_t, np.radians(a_r * dth + c_r)
    vo = [np.eye(4)]
    for k in range(n - 1):  # the measured motion = true motion * Exp(noise), as the graph models
        e = np.eye(4)
        e[:3, :3] = Rotation.from_rotvec(sr[k] * rng.standard_normal(3)).as_matrix()
        e[:3, 3] = st[k] * rng.standard_normal(3)
        step = rel[k] @ e
        step[:3, 3] *= vo_scale
        vo.append(vo[-1] @ step)
    vo = np.stack(vo)
    t_gps = np.arange(np.ceil(offset_s), offset_s + t[-1], 1.0)
    at_fix = interpolate_poses(t_gps - offset_s, t, truth)
    axis = np.array([1.0, 1.0, vertical])
    err = (np.column_stack([gauss_markov(t_gps, tau_s, bias_m, rng) for _ in range(3)])
           + white_m * rng.standard_normal((t_gps.size, 3))) * axis
    z = at_fix[:, :3, 3] + at_fix[:, :3, :3] @ np.asarray(lever_arm_m, float) + err
    lat, lon, h = from_local_m(z, ORIGIN, "enu")
    gps = GpsTrack(t_gps - t_gps[0], lat, lon, h, np.ones(t_gps.size))
    # truth in the fusion's frame: ENU at the first (noisy) fix
    tl, tn, th = from_local_m(p, ORIGIN, "enu")
    p_fused_frame = to_local_m(tl, tn, th, "enu", origin=(lat[0], lon[0], h[0]))
    return {"traj": Trajectory(vo, t), "gps": gps, "timing": Timing(offset_s - t_gps[0]),
            "truth_p": p_fused_frame, "truth_rot": rot, "truth_poses": truth}
