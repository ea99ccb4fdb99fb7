"""Outlier removal (Delaunay neighbour consistency) and bucketing on hand-made matches."""

from __future__ import annotations

import numpy as np

from geovo.vo import matching
from geovo.vo.config import MatcherConfig


def _consistent(n=60, seed=0):
    """Matches of a fronto-parallel scene: same disparity (10 px) and flow (3 px) everywhere."""
    rng = np.random.default_rng(seed)
    pos = np.zeros((n, 8))
    pos[:, :2] = rng.choice(np.arange(10, 600), (n, 2), replace=False)
    pos[:, 2] = pos[:, 0] - 10.0
    pos[:, 3] = pos[:, 1]
    pos[:, 4:] = pos[:, :4] + [3.0, 0.0, 3.0, 0.0]
    return pos


def test_a_match_with_foreign_flow_is_removed_and_the_rest_kept():
    pos = _consistent()
    cfg = MatcherConfig()
    pos[7, 4] += 4 * cfg.outlier_flow_tolerance_px  # left flow disagrees with every neighbour
    pos[11, 2] -= 4 * cfg.outlier_disp_tolerance_px  # disparity at t-1 disagrees
    keep = matching.remove_outliers(pos, cfg)
    assert not keep[7] and not keep[11]
    assert keep.sum() == len(pos) - 2


def test_degenerate_layouts_keep_everything():
    cfg = MatcherConfig()
    line = _consistent(10)
    line[:, 1] = line[:, 3] = 50.0  # all on one row: no triangle, nothing to compare
    line[:, 5] = line[:, 7] = 50.0
    assert matching.remove_outliers(line, cfg).all()
    same = np.repeat(line[:1], 5, axis=0)  # all at one pixel
    assert matching.remove_outliers(same, cfg).all()
    assert matching.remove_outliers(line[:3], cfg).all()  # fewer than 4 matches


def test_bucketing_keeps_the_cheapest_per_cell():
    cfg = MatcherConfig()
    w, h = cfg.bucket_width_px, cfg.bucket_height_px
    pos = np.zeros((7, 8))
    pos[:, 0] = [1, 2, 3, 4, w + 1, w + 2, 5]
    pos[:, 1] = [1, 2, 3, 4, 1, 2, h + 1]
    cost = np.array([40, 10, 30, 20, 5, 6, 1])
    sel = matching.bucket(pos, cost, cfg)
    # cell (0,0) holds 0-3: the two cheapest are 1 (10) and 3 (20); cells (1,0), (0,1) keep all
    np.testing.assert_array_equal(sel, [1, 3, 4, 5, 6])
