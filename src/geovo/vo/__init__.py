"""geovo's stereo visual odometry: features, tracks, matching, motion, windowed BA, frame loop."""

from geovo.vo.config import EstimatorConfig, VOConfig
from geovo.vo.estimate import MotionEstimate, MotionEstimator, make_estimator, triangulate

__all__ = [
    "EstimatorConfig",
    "MotionEstimate",
    "MotionEstimator",
    "VOConfig",
    "make_estimator",
    "triangulate",
]
