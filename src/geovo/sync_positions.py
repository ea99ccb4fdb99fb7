"""Old home of geovo.sync.positions (the affine clock refined on positions); re-exports it."""

from __future__ import annotations

from geovo.sync.positions import (
    MIN_WINDOWS,
    PositionClockFit,
    choose_clock,
    refine_clock_positions,
    window_ids,
)

__all__ = [
    "MIN_WINDOWS",
    "PositionClockFit",
    "choose_clock",
    "refine_clock_positions",
    "window_ids",
]
