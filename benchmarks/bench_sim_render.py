"""Renderer speed: stereo frames per second of the synthetic street (prints numbers only).

Renders the first frames of the default `simulate drive` (640x480 pairs), after
one warm-up frame that pays numba's compile / cache load, and reports render-only
and render+PNG-encode rates plus process CPU time (the machine may be shared).
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from geovo.sim.config import DriveConfig
from geovo.sim.drive import STREAM_PIXELS, STREAM_SCENE, simulate_drive
from geovo.sim.render import make_scene, render_stereo


def main(n_frames: int = 100) -> int:
    cfg = DriveConfig()
    t0 = time.perf_counter()
    data = simulate_drive(cfg)
    scene = make_scene(data.street, cfg.render, np.random.default_rng([cfg.seed, STREAM_SCENE]))
    print(f"scene setup: {time.perf_counter() - t0:.2f} s")
    cam = data.camera
    n = min(n_frames, data.poses_world.shape[0])
    rng = np.random.default_rng([cfg.seed, STREAM_PIXELS])
    render_stereo(scene, data.poses_world[0], cam, cfg.render.image_noise, rng)  # warm-up
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for i in range(n):
        render_stereo(scene, data.poses_world[i], cam, cfg.render.image_noise, rng)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    print(f"render only: {n / wall:.1f} stereo frames/s wall, {n / cpu:.1f} per CPU-second")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for i in range(n):
        left, right = render_stereo(scene, data.poses_world[i], cam, cfg.render.image_noise, rng)
        for img in (left, right):
            cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    print(f"render + PNG: {n / wall:.1f} stereo frames/s wall, {n / cpu:.1f} per CPU-second")
    print(f"300 frames would take ~{300 * wall / n:.0f} s wall here")
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 100))
