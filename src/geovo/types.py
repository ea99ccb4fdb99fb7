"""Small immutable containers passed between geovo's layers.

Arrays are never modified in place; functions return new objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

import numpy as np


@dataclass(frozen=True)
class StereoCamera:
    """Rectified stereo intrinsics: both cameras share f, cx, cy; right = left + baseline."""

    f_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    width_px: int
    height_px: int

    def to_dict(self) -> dict:
        return {
            "f_px": self.f_px,
            "cx_px": self.cx_px,
            "cy_px": self.cy_px,
            "baseline_m": self.baseline_m,
            "width_px": self.width_px,
            "height_px": self.height_px,
        }


@dataclass(frozen=True)
class Trajectory:
    """A sequence of camera poses (4x4, camera-to-world) with optional timestamps in seconds."""

    poses: np.ndarray  # (N, 4, 4) float64
    timestamps_s: np.ndarray | None = None  # (N,) float64 or None

    def __post_init__(self) -> None:
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"poses must have shape (N, 4, 4), got {poses.shape}")
        object.__setattr__(self, "poses", poses)
        if self.timestamps_s is not None:
            t = np.asarray(self.timestamps_s, dtype=np.float64)
            if t.shape != (poses.shape[0],):
                raise ValueError(
                    f"timestamps_s must have shape ({poses.shape[0]},), got {t.shape}"
                )
            object.__setattr__(self, "timestamps_s", t)

    def __len__(self) -> int:
        return self.poses.shape[0]

    @property
    def positions_m(self) -> np.ndarray:
        """(N, 3) translation part of every pose."""
        return self.poses[:, :3, 3]

    @property
    def rotations(self) -> np.ndarray:
        """(N, 3, 3) rotation part of every pose."""
        return self.poses[:, :3, :3]

    def with_timestamps(self, timestamps_s: np.ndarray) -> Trajectory:
        return Trajectory(self.poses, np.asarray(timestamps_s, dtype=np.float64))


@dataclass(frozen=True)
class GpsTrack:
    """GPS fixes: time in seconds since the first fix, WGS84 lat/lon in degrees, height in m.

    Quality fields are NaN where the source does not give them. `accuracy_m` is
    the receiver's own 1-sigma horizontal position accuracy in metres (OXTS
    pos_accuracy, NavSatFix covariance, UBX hAcc), a unit HDOP does not have.
    `format` names the reader that produced the track ("nmea", "ubx", "gpx", "csv",
    "oxts", "bag"; "" when built in code), for metrics.json.
    """

    t_s: np.ndarray  # (M,) seconds after the first fix, strictly increasing
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray
    hdop: np.ndarray = field(default=None)  # type: ignore[assignment]
    sats: np.ndarray = field(default=None)  # type: ignore[assignment]
    t0_utc: datetime | None = None
    source: str = ""
    accuracy_m: np.ndarray = field(default=None)  # type: ignore[assignment]
    format: str = ""

    def __post_init__(self) -> None:
        n = np.asarray(self.t_s).shape[0]
        for name in ("t_s", "lat_deg", "lon_deg", "height_m", "hdop", "sats", "accuracy_m"):
            v = getattr(self, name)
            v = np.full(n, np.nan) if v is None else np.asarray(v, dtype=np.float64)
            if v.shape != (n,):
                raise ValueError(f"GpsTrack.{name} must have shape ({n},), got {v.shape}")
            object.__setattr__(self, name, v)

    def __len__(self) -> int:
        return self.t_s.shape[0]

    def subset(self, mask: np.ndarray) -> GpsTrack:
        """A new track with only the fixes where mask is true (times keep their origin)."""
        return GpsTrack(
            self.t_s[mask], self.lat_deg[mask], self.lon_deg[mask], self.height_m[mask],
            self.hdop[mask], self.sats[mask], self.t0_utc, self.source, self.accuracy_m[mask],
            self.format,
        )
