"""Read-ahead for the VO frame loop: decode and detect the next key-frames on worker threads.

Loading a frame (PNG decoding, rectification) and detecting its features depend
on that frame's images only; matching, motion estimation and the windowed BA
of frame k need the motion of frame k-1 (the prediction) and so run one frame
after the other on the calling thread. `ReadAhead` therefore runs
load + detect of the next frames on a small thread pool while the caller
matches the current one, and hands the frames back strictly in order. The
work on the threads is pure (same images in, same features out, on any thread)
and everything that depends on the order stays on the caller's thread in the
same order, so the poses are bit for bit those of the sequential loop. The
windowed BA stays in that order too: its refined poses of frames k-1 and k give
the motion that predicts frame k+1's matches, so adjusting frame k beside frame
k+1's matching would match k+1 with another prediction (other poses). Its time,
with matching and estimation, is the part that cannot overlap (Amdahl): about
half of a KITTI frame's CPU, so two cores are the most this layout can fill.
Threads pay because the heavy parts release the GIL: OpenCV's decoders and
filters, and the numba kernels (compiled `nogil=True`).

At most `ahead` frames are in flight or waiting, so memory stays flat in the
number of frames. A reader that streams its input (a ROS bag) is not safe to
call from several threads at once or out of order: unless a sequence says
`concurrent_loads = True`, its loads run one at a time in frame order (the
detection still overlaps). An error of a worker (a corrupt image) is raised
by the caller when it reaches that frame, as in the sequential loop; leaving
the `with` block early (an error, Ctrl-C) cancels the frames not yet started
and waits only for the ones running (milliseconds each).

With workers == 1 nothing runs on another thread: each frame is loaded and
detected when the loop asks for it, exactly today's sequential order.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from geovo.errors import ConfigError
from geovo.io.datasets import StereoSequence
from geovo.vo import timing


@dataclass(frozen=True)
class PreparedFrame:
    """A loaded stereo pair and what the front end detected in it."""

    index: int  # dataset frame number
    left: np.ndarray
    right: np.ndarray
    detected: object  # geovo.vo.frontend.Detected
    load_ms: float


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS tells, else all)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ConfigError(f"workers: expected an integer >= 1 (1 = sequential), found {workers!r}")
    return int(workers)


@contextlib.contextmanager
def opencv_threads(n: int) -> Iterator[None]:
    """OpenCV's own thread pool set to n threads for the block, restored afterwards.

    The read-ahead already spreads whole frames over the cores; OpenCV splitting each
    filter over the same cores again only adds hand-over costs (see the README's
    measurements), so the frame loop runs OpenCV single-threaded.
    """
    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


class _Closed(Exception):
    """A load cancelled because the read-ahead was closed while it waited for its turn."""


class ReadAhead:
    """Iterate PreparedFrames of `frames` in order, loading and detecting ahead on threads.

    detect(left, right) must be free of state (VisoFrontEnd.detect is). Use as a
    context manager so that leaving early stops the threads.
    """

    def __init__(self, sequence: StereoSequence, frames: Sequence[int],
                 detect: Callable[[np.ndarray, np.ndarray], object], workers: int = 1,
                 ahead: int | None = None) -> None:
        self.sequence = sequence
        self.frames = [int(f) for f in frames]
        self.detect = detect
        self.workers = check_workers(workers)
        # two frames per thread: one being worked on, one ready when the caller asks
        self.ahead = max(1, ahead if ahead is not None else 2 * self.workers)
        self._ordered = not getattr(sequence, "concurrent_loads", False)
        self._turn = 0  # position of the next load allowed when loads are ordered
        self._cond = threading.Condition()
        self._closed = False
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[Future] = deque()
        self.waited_s = 0.0  # wall time the caller waited for a frame not yet ready

    def __enter__(self) -> ReadAhead:
        if self.workers > 1:
            self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="geovo-readahead")
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        for fut in self._pending:
            fut.cancel()
        self._pending.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _prepare(self, pos: int) -> PreparedFrame:
        fi = self.frames[pos]
        if self._ordered and self._pool is not None:
            with self._cond:
                self._cond.wait_for(lambda: self._turn == pos or self._closed)
                if self._closed:
                    raise _Closed
            t0 = timing.now()  # the wait for the turn is not loading time
            try:
                left, right = self.sequence.load_pair(fi)
            finally:
                with self._cond:
                    self._turn += 1
                    self._cond.notify_all()
        else:
            t0 = timing.now()
            left, right = self.sequence.load_pair(fi)
        load_ms = timing.ms_since(t0)
        return PreparedFrame(fi, left, right, self.detect(left, right), load_ms)

    def __iter__(self) -> Iterator[PreparedFrame]:
        if self._pool is None:
            for pos in range(len(self.frames)):
                yield self._prepare(pos)
            return
        nxt = 0
        while nxt < min(self.ahead, len(self.frames)):
            self._pending.append(self._pool.submit(self._prepare, nxt))
            nxt += 1
        while self._pending:
            t0 = time.perf_counter()
            frame = self._pending[0].result()  # a worker's error is raised here, in order
            self.waited_s += time.perf_counter() - t0
            self._pending.popleft()
            if nxt < len(self.frames):
                self._pending.append(self._pool.submit(self._prepare, nxt))
                nxt += 1
            yield frame
