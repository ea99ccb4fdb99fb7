"""Fusion of the VO and the GPS into one georeferenced trajectory (METHOD §9).

A factor graph in GTSAM, solved in batch: a Pose3 per key-frame in a local ENU
frame at the first fix, VO between-factors whose noise grows with the step, GPS
factors at each fix's camera time through the lever arm, weighted by the fix's
own error under a Huber kernel, and a Gauss-Markov GPS bias chain. Marginal
covariances per key-frame; frames between key-frames are interpolated.

- `noise`: the VO, GPS and bias noise models (numpy only);
- `graph`: the factors and initial values (GTSAM);
- `solve`: Levenberg-Marquardt, marginals, the per-frame result (`fuse`,
  `fuse_evaluation`, `FusionResult`);
- `attitude`: heading, pitch, roll in the output conventions.

Takes in-memory arrays like `geovo.evaluation`; writing is `geovo.report.fuse_output`.
"""

from geovo.fuse.solve import FusionResult, fuse, fuse_evaluation

__all__ = ["FusionResult", "fuse", "fuse_evaluation"]
