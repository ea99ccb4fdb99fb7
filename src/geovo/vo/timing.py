"""The clock behind the VO's per-stage timings: wall time by default.

On a machine shared with other jobs wall time includes the time the process
waited for a core; benchmarks can switch to this thread's CPU time to see the
work itself (`use_cpu_clock(True)`), and report both.
"""

from __future__ import annotations

import time

_clock = time.perf_counter


def now() -> float:
    """Seconds on the selected clock (only differences are meaningful)."""
    return _clock()


def ms_since(t0: float) -> float:
    return (_clock() - t0) * 1e3


def use_cpu_clock(enabled: bool) -> None:
    """Time stages by this thread's CPU time (True) or by wall time (False, default)."""
    global _clock
    _clock = time.thread_time if enabled else time.perf_counter
