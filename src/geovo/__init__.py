"""geovo: a testbed for stereo visual odometry scored against unsynchronised 1 Hz GPS."""

__version__ = "0.1.0"
