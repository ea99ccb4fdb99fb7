"""geovo's own libviso2-class stereo visual odometry: features, matching, motion, frame loop."""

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
