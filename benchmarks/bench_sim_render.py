"""Renderer speed-up on every core vs one, render-only and end to end, and `make demo` time.

Prints numbers only (issue 14's targets: >= 1.6x on 2 cores in every round, `make demo`
<= 60 s after the install):
1. render only: `render_stereo` (ray casting, sensor noise, quantisation) of frames of
   the default drive, in-process, after a warm-up that pays numba's compile / cache load;
   each frame on all threads (numba prange: one frame's latency), and one frame per
   thread (as `simulate drive` renders); 1 thread and all threads alternate in rounds so
   both see the same load;
2. end to end: `geovo simulate drive --duration-s 12` (300 frames, PNG files, start-up
   included) in fresh processes, pinned to one core (sched_setaffinity, like
   `taskset -c 0`, and NUMBA_NUM_THREADS=1) vs free on every core, alternating;
3. `--demo`: `python -m geovo.demo` end to end in a fresh process.
Other processes change the numbers: each line shows the load average, and the ratios of
one round come from runs side by side. Take the final figures on a quiet machine.

    .venv/bin/python benchmarks/bench_sim_render.py [ROUNDS] [--no-e2e] [--demo]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba

from geovo.sim.config import DriveConfig
from geovo.sim.drive import STREAM_PIXELS, scene_of, simulate_drive
from geovo.sim.render import (
    active_threads,
    max_threads,
    noise_key,
    render_stereo,
    render_threads,
)

FRAMES_PER_ROUND = 40
E2E_DURATION_S = 12.0


def _load() -> str:
    return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def _summary(what: str, ratios: list[float]) -> None:
    print(f"{what}: SPEED-UP per round " + ", ".join(f"{r:.2f}x" for r in ratios)
          + f"; min {min(ratios):.2f}x, median {statistics.median(ratios):.2f}x "
          f"(target >= 1.6x on 2 cores)")


def render_only(rounds: int) -> None:
    cfg = DriveConfig()
    t0 = time.perf_counter()
    data = simulate_drive(cfg)
    scene = scene_of(data)
    print(f"scene setup: {time.perf_counter() - t0:.2f} s")
    top = max_threads()

    def run(frames: range) -> float:
        t = time.perf_counter()
        for i in frames:
            render_stereo(scene, data.poses_world[i], data.camera, cfg.render.image_noise,
                          noise_key(cfg.seed, STREAM_PIXELS, i))
        return time.perf_counter() - t

    def run_frame_threads(frames: range) -> float:
        """As `simulate drive` renders (one frame per thread, numba on one), no files."""
        def one(i: int) -> None:
            numba.set_num_threads(1)
            render_stereo(scene, data.poses_world[i], data.camera, cfg.render.image_noise,
                          noise_key(cfg.seed, STREAM_PIXELS, i))

        t = time.perf_counter()
        with ThreadPoolExecutor(max_workers=active_threads()) as pool:
            list(pool.map(one, frames))
        return time.perf_counter() - t

    run(range(1))  # warm-up: compile or load the numba cache
    n = data.poses_world.shape[0]
    for what, fn in (("render only, each frame on all threads (prange)", run),
                     ("render only, one frame per thread", run_frame_threads)):
        ratios = []
        for k in range(rounds):
            start = (k * FRAMES_PER_ROUND) % max(1, n - FRAMES_PER_ROUND)
            frames = range(start, min(start + FRAMES_PER_ROUND, n))
            wall = {}
            for threads in (1, top):  # the same frames on both, back to back
                with render_threads(threads):
                    wall[threads] = fn(frames)
            ratios.append(wall[1] / wall[top])
            print(f"{what}, round {k + 1}: 1 thread {len(frames) / wall[1]:5.1f}, "
                  f"{top} threads {len(frames) / wall[top]:5.1f} stereo frames/s, "
                  f"{ratios[-1]:.2f}x ({_load()})")
        _summary(what, ratios)


def _pin_to_one_core() -> None:
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def _simulate(out: Path, one_core: bool) -> float:
    env = dict(os.environ)
    if one_core:
        env["NUMBA_NUM_THREADS"] = "1"
    else:
        env.pop("NUMBA_NUM_THREADS", None)
    cmd = [sys.executable, "-c", "from geovo.cli import main; main()", "simulate", "drive",
           "--out", str(out), "--duration-s", str(E2E_DURATION_S)]
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True,
                       preexec_fn=_pin_to_one_core if one_core else None)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"simulate drive FAILED (exit {r.returncode}): {r.stderr.strip()}")
    return wall


def end_to_end(rounds: int) -> None:
    ratios = []
    with tempfile.TemporaryDirectory(prefix="geovo-bench-render-") as tmp:
        _simulate(Path(tmp) / "warm", one_core=False)  # numba cache, file cache
        for k in range(rounds):
            one = _simulate(Path(tmp) / f"one{k}", one_core=True)
            free = _simulate(Path(tmp) / f"free{k}", one_core=False)
            ratios.append(one / free)
            print(f"end to end `simulate drive --duration-s {E2E_DURATION_S:g}`, round "
                  f"{k + 1}: one core {one:.1f} s, {os.cpu_count()} cores {free:.1f} s, "
                  f"{ratios[-1]:.2f}x ({_load()})")
    _summary("end to end", ratios)


def demo_time() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "geovo.demo"], cwd=tmp,
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(f"make demo FAILED (exit {r.returncode}): {r.stderr.strip()[-500:]}")
        return
    print(f"MAKE DEMO TIME: {wall:.1f} s wall after the install (target <= 60 s), {_load()}")


def main(argv: list[str]) -> int:
    args = [a for a in argv if not a.startswith("--")]
    rounds = int(args[0]) if args else 5
    print(f"cores: {os.cpu_count()}, numba threads: {max_threads()}, {_load()}")
    render_only(rounds)
    if "--no-e2e" not in argv:
        end_to_end(rounds)
    if "--demo" in argv:
        demo_time()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
