"""Wall time of `geovo run --workers N` against --workers 1 (issue 23: a frame pipeline).

Runs the real command line in subprocesses (imports, PNG decoding from disk and
writing the results included, as a user waits for it), interleaved: 1, 2, 1, 2, ...
so that a machine shared with other jobs slows both alike. Prints every run's wall
time, CPU time (user+sys of the child), the machine's load during the run (mean of
the runnable-task count of /proc/loadavg sampled every 0.2 s, and the 1-minute load
average at the end), then best-of and median per worker count and their ratios to
--workers 1, and checks that every run wrote the same poses (byte for byte).

Default data: KITTI 06 (51 frames) played forth and back to --frames frames (a
temporary folder of symbolic links, nothing copied), or any dataset via --dataset.

    .venv/bin/python benchmarks/bench_vo_workers.py --workers 1,2 --repeats 4
    .venv/bin/python benchmarks/bench_vo_workers.py --dataset DRIVE --workers 1,2

--stages first runs the loop in this process (interleaved as well): each stage's CPU
ms per frame (thread CPU time, workers=1); for the calling thread, whose matching,
estimation and BA cannot overlap (Amdahl), its time on a CPU, in the CPU queue
(behind other jobs) and blocked (GIL, a frame not ready), read from
/proc/self/task/*/schedstat; wall minus the queue time estimates the run on cores of
its own, which a shared machine does not give; and OpenCV's own threads against
single-threaded OpenCV with --workers 1. --no-cli skips the command-line runs.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # the in-process stages use the same code as the runs


def ping_pong(src: Path, out: Path, n_frames: int) -> Path:
    """A KITTI odometry folder of n_frames: src's frames 0..m-1, m-2..0, 1.. (symlinks)."""
    m = len(list((src / "image_0").iterdir()))
    order, i, step = [], 0, 1
    while len(order) < n_frames:
        order.append(i)
        if not 0 <= i + step < m:
            step = -step
        i += step
    for cam in ("image_0", "image_1"):
        (out / cam).mkdir(parents=True)
        for k, i in enumerate(order):
            (out / cam / f"{k:06d}.png").symlink_to(src / cam / f"{i:06d}.png")
    (out / "calib.txt").symlink_to(src / "calib.txt")
    # frame times as KITTI's 10 Hz (the VO only needs them increasing)
    (out / "times.txt").write_text("".join(f"{0.1 * k:.6f}\n" for k in range(n_frames)))
    return out


class LoadSampler:
    """Mean runnable-task count (4th field of /proc/loadavg) while the block runs."""

    def __init__(self, every_s: float = 0.2) -> None:
        self.every_s, self.samples = every_s, []
        self._stop = threading.Event()

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            with contextlib.suppress(OSError, ValueError):
                fields = Path("/proc/loadavg").read_text().split()
                self.samples.append(int(fields[3].split("/")[0]))

    def __enter__(self):
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()

    @property
    def mean(self) -> float:
        return statistics.fmean(self.samples) if self.samples else float("nan")


def run_once(dataset: Path, out: Path, workers: int, extra: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    cmd = [sys.executable, "-m", "geovo", "run", str(dataset), "--workers", str(workers),
           "--out", str(out), *extra]
    with LoadSampler() as load, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        child = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(child.pid, 0)  # this child's own CPU time and peak RSS
        wall_s = time.perf_counter() - t0
        child.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        if child.returncode != 0:
            sys.exit(f"geovo run --workers {workers} failed:\n{err.read().decode()}")
    return {"workers": workers, "wall_s": wall_s, "cpu_s": usage.ru_utime + usage.ru_stime,
            "rss_mb": usage.ru_maxrss / 1024, "running": load.mean,
            "load1": os.getloadavg()[0], "poses": (out / "poses_kitti.txt").read_bytes()}


def _thread_times() -> dict[int, tuple[float, float]]:
    """Per thread of this process: (seconds on a CPU, seconds runnable but waiting for one)."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError, ValueError):
            run_ns, wait_ns, _ = map(int, Path(f"/proc/self/task/{tid}/schedstat").read_text()
                                     .split())
            out[int(tid)] = (run_ns / 1e9, wait_ns / 1e9)
    return out


def _timed_run(seq, cfg, workers: int) -> dict:
    """run_vo with the calling thread's on-CPU, CPU-queue and blocked seconds (schedstat).

    Blocked = neither running nor waiting for a CPU: waiting for the GIL or for a frame
    the read-ahead has not finished. Time in the CPU queue is the other jobs' doing; wall
    minus it is what the run would take on cores of its own (an upper bound: the GIL
    holder and the read-ahead were themselves slowed by the queue).
    """
    from geovo.vo import pipeline

    me = threading.get_native_id()
    closing = {}
    real_close = pipeline.ReadAhead.close

    def close(self):  # the threads' counters before the pool shuts down
        closing.update(times=_thread_times(), t=time.perf_counter())
        real_close(self)

    pipeline.ReadAhead.close = close
    try:
        before, c0, t0 = _thread_times(), time.process_time(), time.perf_counter()
        res = pipeline.run_vo(seq, cfg, workers=workers)
        cpu_s = time.process_time() - c0
    finally:
        pipeline.ReadAhead.close = real_close
    wall_s = closing["t"] - t0
    run_s, queue_s = (a - b for a, b in zip(closing["times"][me], before[me], strict=True))
    return {"res": res, "wall_s": wall_s, "cpu_s": cpu_s, "main_cpu_s": run_s,
            "queue_s": queue_s, "blocked_s": max(0.0, wall_s - run_s - queue_s)}


def stages(dataset: Path, workers: int, repeats: int) -> None:
    """Stage CPU times, the calling thread's critical path, OpenCV's own threads (module doc)."""
    import cv2
    import numpy as np

    from geovo.io.datasets import open_sequence
    from geovo.vo import VOConfig, pipeline, timing

    seq = open_sequence(dataset)
    cfg = VOConfig()
    pipeline.run_vo(seq, VOConfig(max_frames=3), workers=workers)  # numba cache, page cache
    timing.use_cpu_clock(True)
    try:
        runs: dict[int, list[dict]] = {1: [], workers: []}
        for rep in range(repeats):
            for w in ((1, workers) if rep % 2 == 0 else (workers, 1)):
                runs[w].append(_timed_run(seq, cfg, w))
    finally:
        timing.use_cpu_clock(False)
    res = runs[1][0]["res"]
    n = len(res.frame_index)
    med = {k: float(np.mean(getattr(res, k)[1:])) for k in
           ("load_ms", "detection_ms", "matching_ms", "estimation_ms", "ba_ms")}
    print("in process, CPU ms per frame (mean over frames 1..N, thread CPU time, workers 1): "
          + ", ".join(f"{k[:-3]} {v:.1f}" for k, v in med.items()))
    par = med["load_ms"] + med["detection_ms"]
    print(f"  load+detect (run ahead) {par:.1f} ms; matching+estimation+BA (in order) "
          f"{med['matching_ms'] + med['estimation_ms'] + med['ba_ms']:.1f} ms")
    print("  calling thread: cpu = on a CPU, queue = waiting for a CPU (other jobs), blocked = "
          "waiting for the GIL or a frame; 'own cores' = wall - queue")
    own = {}
    for w, rs in runs.items():
        for r in rs:
            own_s = r["wall_s"] - r["queue_s"]
            own.setdefault(w, []).append(max(own_s, r["cpu_s"] / w))
            print(f"  workers {w}: wall {r['wall_s']:6.2f} s, process cpu {r['cpu_s']:6.2f} s "
                  f"({1e3 * r['cpu_s'] / n:.1f} ms/frame), calling thread cpu "
                  f"{r['main_cpu_s']:6.2f} s queue {r['queue_s']:6.2f} s blocked "
                  f"{r['blocked_s']:5.2f} s -> own cores {own_s:6.2f} s")
        for r in rs:
            np.testing.assert_array_equal(r["res"].trajectory.poses, res.trajectory.poses)
    best = {w: min(v) for w, v in own.items()}
    print(f"  loop on cores of its own (max of wall - queue and cpu / workers), best: "
          f"workers 1 {best[1]:.2f} s, workers {workers} {best[workers]:.2f} s: "
          f"x{best[1] / best[workers]:.2f} (poses identical in all {2 * repeats} runs)")
    # OpenCV's own threads on the sequential path (what `geovo run` did before --workers)

    @contextlib.contextmanager
    def keep(_n):
        yield

    real = pipeline.opencv_threads
    cores = cv2.getNumThreads()
    for name, ctx in (("opencv 1 thread", real), (f"opencv {cores} threads", keep)):
        pipeline.opencv_threads = ctx
        try:
            c0, t0 = time.process_time(), time.perf_counter()
            pipeline.run_vo(seq, cfg, workers=1)
            print(f"  workers 1, {name}: wall {time.perf_counter() - t0:.2f} s, cpu "
                  f"{time.process_time() - c0:.2f} s")
        finally:
            pipeline.opencv_threads = real


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path(os.environ.get(
        "GEOVO_DATA", ROOT.parent / "shared" / "data")))
    ap.add_argument("--dataset", type=Path, help="dataset folder (default: KITTI 06 forth "
                    "and back to --frames frames)")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    ap.add_argument("--stages", action="store_true", help="stage CPU times and Amdahl bound")
    ap.add_argument("--no-cli", action="store_true", help="skip the `geovo run` subprocesses")
    ap.add_argument("run_args", nargs="*", help="more `geovo run` options (after --)")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench-vo-workers-") as tmp:
        tmp = Path(tmp)
        dataset = args.dataset or ping_pong(args.data / "kitti-odometry" / "06",
                                            tmp / "kitti06-pingpong", args.frames)
        print(f"dataset {dataset}; cores {sorted(os.sched_getaffinity(0))}; "
              f"{args.repeats} interleaved round(s) of --workers {counts}")
        if args.stages:
            stages(dataset, max(counts), args.repeats)
        if args.no_cli:
            return
        warm = run_once(dataset, tmp / "warm", counts[0], args.run_args + ["--max-frames", "3"])
        print(f"start-up and 3 frames (serial part of every run: imports, numba cache): wall "
              f"{warm['wall_s']:.2f} s, cpu {warm['cpu_s']:.2f} s")
        runs = []
        print(f"{'round':>5} {'workers':>7} {'wall s':>7} {'cpu s':>7} {'RSS MB':>6} "
              f"{'running':>7} {'load1':>5}")
        for rep in range(args.repeats):
            order = counts if rep % 2 == 0 else counts[::-1]
            for w in order:
                r = run_once(dataset, tmp / f"w{w}-{rep}", w, args.run_args)
                runs.append(r)
                print(f"{rep:5d} {w:7d} {r['wall_s']:7.2f} {r['cpu_s']:7.2f} {r['rss_mb']:6.0f} "
                      f"{r['running']:7.1f} {r['load1']:5.2f}", flush=True)
        same = all(r["poses"] == runs[0]["poses"] for r in runs)
        base = [r for r in runs if r["workers"] == counts[0]]
        print("running = mean runnable tasks on the machine during the run (incl. this one); "
              "load1 = 1-min load average at its end")
        for w in counts:
            mine = [r for r in runs if r["workers"] == w]
            best, med = min(r["wall_s"] for r in mine), statistics.median(
                r["wall_s"] for r in mine)
            b0, m0 = min(r["wall_s"] for r in base), statistics.median(
                r["wall_s"] for r in base)
            cpu = statistics.median(r["cpu_s"] for r in mine)
            print(f"--workers {w}: wall best {best:.2f} s median {med:.2f} s, cpu median "
                  f"{cpu:.2f} s; speed-up vs --workers {counts[0]}: best x{b0 / best:.2f}, "
                  f"median x{m0 / med:.2f}")
        if len(counts) == 2:
            pairs = [a["wall_s"] / b["wall_s"] for a, b in zip(
                [r for r in runs if r["workers"] == counts[0]],
                [r for r in runs if r["workers"] == counts[1]], strict=True)]
            print("per-round ratio " + " ".join(f"x{p:.2f}" for p in pairs))
        print(f"poses identical in all {len(runs)} runs: {same}")
        if not same:
            sys.exit(1)


if __name__ == "__main__":
    main()
