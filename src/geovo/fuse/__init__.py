"""Fusion of the VO and the GPS into one georeferenced trajectory (METHOD §9).

A factor graph in GTSAM, solved in batch: a Pose3 per key-frame in a local ENU
frame at the first fix, VO between-factors whose noise grows with the step, GPS
factors at each fix's camera time through the lever arm, weighted by the fix's
own error under a Huber kernel, and a Gauss-Markov GPS bias chain. Marginal
covariances per key-frame; frames between key-frames are interpolated.

- `noise`: the VO, GPS and bias noise models (numpy only);
- `graph`: the factors as arrays (`problem_arrays`) and as the GTSAM graph (the reference
  the numpy solver is tested against);
- `sparse`: the graph's least squares in numpy/scipy (vectorised linearisation, banded
  solve, block-tridiagonal marginals);
- `solve`: Levenberg-Marquardt, marginals, the per-frame result (`fuse`,
  `fuse_evaluation`, `FusionResult`); `solve.optimize` is the same loop over GTSAM;
- `attitude`: heading, pitch, roll in the output conventions.

Takes in-memory arrays like `geovo.evaluation`; writing is `geovo.report.fuse_output`.
"""

from geovo.fuse.solve import FusionResult, fuse, fuse_evaluation

__all__ = ["FusionResult", "fuse", "fuse_evaluation"]
