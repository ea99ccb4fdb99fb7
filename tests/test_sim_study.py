"""Baseline study: metrics on known trajectories, and the two effects of METHOD §7 on a short run.
"""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from geovo.sim.config import MotionConfig, StudyConfig
from geovo.sim.study import (
    aggregate,
    chain,
    results_csv,
    results_json,
    run_study,
    trajectory_metrics,
)


def _straight(n: int, step_m: float) -> np.ndarray:
    p = np.tile(np.eye(4), (n, 1, 1))
    p[:, 2, 3] = step_m * np.arange(n)
    return p


def test_metrics_of_a_scaled_trajectory():
    true = _straight(11, 1.0)  # 10 m forward
    est = _straight(11, 0.9)  # the VO undershoots by 10 %
    m = trajectory_metrics(est, true)
    assert m["final_error_m"] == pytest.approx(1.0)
    assert m["final_error_pct"] == pytest.approx(10.0)
    assert m["scale_ratio"] == pytest.approx(0.9)
    assert m["mean_rpe_m"] == pytest.approx(0.1)  # every 1 m step is 0.1 m short


def test_chain_composes_relative_motions():
    step = np.eye(4)
    step[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 deg about z
    step[0, 3] = 1.0
    poses = chain([step] * 4)
    np.testing.assert_allclose(poses[4], np.eye(4), atol=1e-12)  # four quarter turns close
    np.testing.assert_allclose(poses[2][:3, 3], [1.0, 1.0, 0.0], atol=1e-12)


def test_short_study_shows_both_effects():
    """Small baseline -> larger error; floor 0.01 beats floor 1.0, by more at the small baseline.

    One seed, a 60 m drive: the effects are large (METHOD §7: at b = 0.06 m a disparity of
    1 px is at 29 m, so the floor 1.0 moves most far features close), so one seed suffices.
    """
    cfg = StudyConfig(baselines_m=(0.06, 0.5), floors_px=(1.0, 0.01), seeds=1,
                      motion=MotionConfig(length_m=60.0))
    res = run_study(cfg)
    e = {(r.baseline_m, r.floor_px): r.final_error_m for r in res.runs}
    for floor in (1.0, 0.01):
        assert e[(0.06, floor)] > e[(0.5, floor)]
    margin_small = e[(0.06, 1.0)] - e[(0.06, 0.01)]
    margin_large = e[(0.5, 1.0)] - e[(0.5, 0.01)]
    assert margin_small > 0 and margin_small > margin_large
    # outputs: one CSV row per run, JSON groups and paired margins
    rows = list(csv.DictReader(io.StringIO(results_csv(res))))
    assert len(rows) == 4 and {r["floor_px"] for r in rows} == {"1", "0.01"}
    doc = json.loads(results_json(res))
    assert len(doc["groups"]) == 4
    margins = {m["baseline_m"]: m["mean_margin_m"] for m in doc["floor_margin"]["per_baseline"]}
    assert margins[0.06] == pytest.approx(margin_small)
    assert aggregate(res)["groups"][0]["n_seeds"] == 1
