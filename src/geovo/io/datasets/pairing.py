"""Pair left and right frames by their own timestamps (unsynchronised extract drives, bags).

Each left stamp takes the nearest right stamp (searchsorted, O(N log M)) when
it is within the tolerance, by default half the median left frame period; a
right frame claimed by two left frames goes to the nearer one. Frames left
without a partner are reported so the reader can warn once, listing them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pairing:
    left: np.ndarray  # indices into the left stamps, increasing
    right: np.ndarray  # the matching right indices
    unpaired_left: np.ndarray
    unpaired_right: np.ndarray

    def describe(self, left_name: str = "left", right_name: str = "right",
                 limit: int = 20,
                 labels: tuple[Sequence[str], Sequence[str]] | None = None) -> str:
        """`left frame(s) 3, 7 and right frame(s) 5` (empty when all paired).

        `labels` names the frames (e.g. file numbers) instead of their indices.
        """
        parts = []
        for k, (name, idx) in enumerate(((left_name, self.unpaired_left),
                                         (right_name, self.unpaired_right))):
            if idx.size:
                shown = ", ".join(str(int(i)) if labels is None else labels[k][int(i)]
                                  for i in idx[:limit])
                more = f" (+{idx.size - limit} more)" if idx.size > limit else ""
                parts.append(f"{name} frame(s) {shown}{more}")
        return " and ".join(parts)


def pair_by_time(t_left_ns: np.ndarray, t_right_ns: np.ndarray,
                 tolerance_ns: int | None = None) -> Pairing:
    """Nearest-stamp pairing within tolerance (default: half the median left period)."""
    tl = np.asarray(t_left_ns, dtype=np.int64)
    tr = np.asarray(t_right_ns, dtype=np.int64)
    if tolerance_ns is None:
        tolerance_ns = int(np.median(np.diff(tl)) // 2) if tl.size > 1 else 0
    if tl.size == 0 or tr.size == 0:
        return Pairing(np.zeros(0, np.int64), np.zeros(0, np.int64),
                       np.arange(tl.size), np.arange(tr.size))
    j = np.clip(np.searchsorted(tr, tl), 1, tr.size - 1) if tr.size > 1 else np.zeros(
        tl.size, np.int64)
    if tr.size > 1:
        before = j - 1
        use_before = np.abs(tl - tr[before]) <= np.abs(tr[j] - tl)
        j = np.where(use_before, before, j)
    dist = np.abs(tr[j] - tl)
    ok = dist <= tolerance_ns
    # A right frame wanted by several left frames goes to the nearest of them.
    order = np.lexsort((dist, j))
    seen = np.zeros(tr.size, dtype=bool)
    keep = np.zeros(tl.size, dtype=bool)
    for i in order:
        if ok[i] and not seen[j[i]]:
            seen[j[i]] = True
            keep[i] = True
    left = np.nonzero(keep)[0]
    right = j[left]
    unpaired_right = np.setdiff1d(np.arange(tr.size), right)
    return Pairing(left, right, np.nonzero(~keep)[0], unpaired_right)
