"""Renderer speed on 1 thread vs every core, and `make demo` wall time (prints numbers only).

Renders the first frames of the default `simulate drive` (640x480 pairs), after a
warm-up that pays numba's compile / cache load, alternating 1 thread and all
threads in rounds so both see the same machine load; prints frames per second,
the speed-up (issue 14's target: >= 1.6x on 2 cores) and the load average.
`--demo` also times `python -m geovo.demo` end to end in a fresh process
(target: <= 60 s after the install). Take the final figures on a quiet machine.

    .venv/bin/python benchmarks/bench_sim_render.py [N_FRAMES] [--demo]
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time

from geovo.sim.config import DriveConfig
from geovo.sim.drive import STREAM_PIXELS, _rng, render_frames, scene_of, simulate_drive
from geovo.sim.render import max_threads, render_stereo, render_threads

ROUNDS = 3


def _render(scene, data, frames: range, out: str | None) -> float:
    """Wall time of rendering `frames`; with `out`, as `simulate drive` does (PNG files)."""
    cfg = data.config
    t0 = time.perf_counter()
    if out is not None:
        render_frames(out, data, scene, frames)
    else:
        for i in frames:
            render_stereo(scene, data.poses_world[i], data.camera, cfg.render.image_noise,
                          _rng(cfg.seed, STREAM_PIXELS, i))
    return time.perf_counter() - t0


def render_speedup(n_frames: int) -> None:
    cfg = DriveConfig()
    t0 = time.perf_counter()
    data = simulate_drive(cfg)
    scene = scene_of(data)
    print(f"scene setup: {time.perf_counter() - t0:.2f} s")
    n = min(n_frames, data.poses_world.shape[0])
    top = max_threads()
    _render(scene, data, range(1), None)  # warm-up: compile or load the numba cache
    per = n // ROUNDS
    tmp = tempfile.mkdtemp(prefix="geovo-bench-render-")
    for encode in (None, tmp):
        wall = {1: 0.0, top: 0.0}
        for k in range(ROUNDS):  # interleaved: a change of machine load hits both equally
            frames = range(k * per, (k + 1) * per)
            for threads in (1, top):
                with render_threads(threads):
                    wall[threads] += _render(scene, data, frames, encode)
        what = "render + PNG files" if encode else "render only"
        for threads, w in wall.items():
            print(f"{what}, {threads} thread(s): {per * ROUNDS / w:6.1f} stereo frames/s")
        print(f"{what}: SPEED-UP {top} threads vs 1 = {wall[1] / wall[top]:.2f}x "
              f"(target >= 1.6x on 2 cores)")
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"cores: {os.cpu_count()}, numba threads: {top}, "
          f"load average: {os.getloadavg()[0]:.1f}")


def demo_time() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "geovo.demo"], cwd=tmp,
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(f"make demo FAILED (exit {r.returncode}): {r.stderr.strip()[-500:]}")
        return
    print(f"MAKE DEMO TIME: {wall:.1f} s wall after the install (target <= 60 s), "
          f"load average now {os.getloadavg()[0]:.1f}")


def main(argv: list[str]) -> int:
    args = [a for a in argv if not a.startswith("--")]
    render_speedup(int(args[0]) if args else 90)
    if "--demo" in argv:
        demo_time()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
