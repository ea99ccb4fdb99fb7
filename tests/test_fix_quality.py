"""Fix quality reaches the auto alignment: accuracy in metres (OXTS, NavSatFix, CSV) or HDOP.

A stretch of fixes with a multipath-like 6 m bias is a cluster the Huber loss cannot
reject on its own (the fixes agree with each other); when the receiver says those fixes
are 20x less accurate, the weighted fit must come out closer to the truth. The offset is
given (the true 40 s) to isolate the alignment: unweighted, the cluster's edges move the
Δs offset by ~0.3 s (the weighted Δs search undoing that is tested in
test_sync_second_opinion.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from geovo.align import rotation_errors_deg
from geovo.config import EvaluateConfig, SyncConfig
from geovo.evaluation import evaluate
from geovo.io.gps import read_gps
from test_hardening_eval import _gps, _track, _traj, _vo, _world

# camera axes (x right, y down, z forward) -> ENU of the _vo helper: e = x, n = z, u = -y
R_TRUE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _biased_drive():
    tf, world = _world(200.0)
    g = np.arange(0.0, 110.0)
    gp = _gps(tf, world, g, seed=11, noise_m=0.3)
    bad = (g >= 50) & (g < 70)  # 20 s of reflections: 6 m north, 3 m up
    gp[bad] += np.array([0.0, 6.0, 3.0])
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=60.0)
    return _traj(vo_t, vo_p), _track(g, gp), bad


def test_accuracy_weights_pull_the_auto_fit_towards_the_good_fixes():
    traj, track, bad = _biased_drive()
    cfg = EvaluateConfig(sync=SyncConfig(offset_s=40.0))
    uniform = evaluate(traj, replace(track, accuracy_m=np.full(len(track), 0.3)), cfg)
    acc = np.where(bad, 6.0, 0.3)
    weighted = evaluate(traj, replace(track, accuracy_m=acc), cfg)
    e_u = rotation_errors_deg(uniform.alignment.rotation, R_TRUE)[0]
    e_w = rotation_errors_deg(weighted.alignment.rotation, R_TRUE)[0]
    # measured 0.37 deg vs 3.1 deg; without the biased fixes at all it is 0.04 deg
    assert e_w < 0.25 * e_u, (e_w, e_u)
    # HDOP is the fallback when no accuracy is given: same weights, same answer
    hdop = evaluate(traj, replace(track, hdop=acc), cfg)
    np.testing.assert_allclose(hdop.alignment.rotation, weighted.alignment.rotation, atol=1e-9)


def test_csv_accuracy_column_is_read_and_checked(tmp_path):
    (tmp_path / "g.csv").write_text("t,lat,lon,h,accuracy_m\n0,45.8,15.97,120,0.5\n"
                                    "1,45.80001,15.97,120,\n2,45.80002,15.97,120,2.5\n")
    track = read_gps(tmp_path / "g.csv")
    np.testing.assert_array_equal(track.accuracy_m, [0.5, np.nan, 2.5])
    (tmp_path / "bad.csv").write_text("t,lat,lon,h,acc\n0,45.8,15.97,120,-1\n")
    import pytest

    from geovo.errors import DataError

    with pytest.raises(DataError, match=r"bad\.csv: line 2: accuracy -1\.0: expected a positive"):
        read_gps(tmp_path / "bad.csv")
