"""Valid small inputs for every text reader, shared by the encoding and fuzz tests.

Each sample is (file name, valid text, reader): the reader takes the path and
returns something comparable (a tuple of arrays/values), so a test can check that
the same text in another encoding reads to the same numbers.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable
from pathlib import Path

import numpy as np

from geovo.calib.calibfile import calibration_to_dict, read_calibration
from geovo.calib.rectify import stereo_rectify
from geovo.experiment.spec import load_experiment
from geovo.io.datasets.base import read_times
from geovo.io.datasets.euroc import _read_csv, read_sensor_yaml
from geovo.io.datasets.kitti_odometry import read_kitti_calib
from geovo.io.gps import read_gps
from geovo.io.poses import read_poses
from geovo.io.timestamps import read_frame_times


def _nmea(body: str) -> str:
    cs = functools.reduce(operator.xor, body.encode(), 0)
    return f"${body}*{cs:02X}"


def _calib_yaml() -> str:
    import yaml

    k = np.array([[60.0, 0, 31.0], [0, 60.0, 23.0], [0, 0, 1]])
    d = np.array([-0.2, 0.05, 0, 0, 0])
    c = stereo_rectify(k, d, k, d, np.eye(3), [-0.1, 0.0, 0.0], (64, 48))
    return yaml.safe_dump(calibration_to_dict(c), sort_keys=False, default_flow_style=None)


KITTI_POSES = "".join(
    " ".join(f"{v:.6e}" for v in [1, 0, 0, 0.1 * i, 0, 1, 0, 0, 0, 0, 1, 0.5 * i]) + "\n"
    for i in range(4)
)
TUM_POSES = "# t tx ty tz qx qy qz qw\n" + "".join(
    f"{0.1 * i:.3f} {i:.1f} 0 {0.5 * i:.2f} 0 0 0.0998 0.995\n" for i in range(4)
)
TIMES = "".join(f"{0.1 * i:.6e}\n" for i in range(5))
CALIB_TXT = "".join(
    f"P{k}: " + " ".join(f"{v:e}" for v in [500, 0, 15, -125.0 * (k % 2), 0, 500, 10, 0,
                                            0, 0, 1, 0]) + "\n"
    for k in range(4)
)
GPX = """<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <trk><trkseg>
    <trkpt lat="45.5" lon="15.25"><ele>100.5</ele><time>2020-05-01T12:00:00Z</time></trkpt>
    <trkpt lat="45.50001" lon="15.25001"><ele>101</ele><time>2020-05-01T12:00:01Z</time></trkpt>
    <trkpt lat="45.50002" lon="15.25002"><ele>102</ele><time>2020-05-01T12:00:02Z</time></trkpt>
  </trkseg></trk>
</gpx>
"""
NMEA = "".join(
    _nmea(f"GPRMC,12000{s}.00,A,4548.1129,N,01558.1655,E,10.0,90.0,010520,,,A") + "\n"
    + _nmea(f"GPGGA,12000{s}.00,4548.11{29 + s},N,01558.1655,E,1,08,0.9,123.4,M,42.1,M,,")
    + "\n"
    for s in range(3)
)
CSV = "t,lat,lon,h\n100.5,45.1,15.2,120\n101.5,45.2,15.3,121\n103.5,45.3,15.4,122\n"
SENSOR_YAML = """%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""
EUROC_CSV = "#timestamp [ns],filename\n1403715273262142976,1403715273262142976.png\n" \
            "1403715273312143104,1403715273312143104.png\n"
EXPERIMENT = """name: demo
task: toy
datasets:
  - {name: local, path: data/here, params: {radius_m: 10}}
axes:
  scale_error: [0.0, 0.01, 0.1]
  seed: [1, 2]
fixed: {noise_m: 0.5}
"""


def _arrays(*xs) -> tuple:
    return tuple(np.asarray(x) if x is not None else None for x in xs)


def _poses(p: Path) -> tuple:
    t = read_poses(p)
    return _arrays(t.poses, t.timestamps_s)


def _gps(p: Path) -> tuple:
    g = read_gps(p)
    return _arrays(g.t_s, g.lat_deg, g.lon_deg, g.height_m)


def _calib(p: Path) -> tuple:
    c = read_calibration(p)
    return _arrays(c.P1, c.P2, c.K1, c.D1, c.image_size)


def _sensor(p: Path) -> tuple:
    d = read_sensor_yaml(p)
    return _arrays(d["K"], d["D"], d["size"], d["T_BS"])


def _kitti_calib(p: Path) -> tuple:
    d = read_kitti_calib(p)
    return tuple(np.asarray(d[k]) for k in sorted(d))


def _experiment(p: Path) -> tuple:
    s = load_experiment(p)
    return (s.name, s.task, len(s.datasets), tuple(s.axes))


def _euroc_csv(p: Path) -> tuple:
    ns, names = _read_csv(p)
    return (np.asarray(ns), tuple(names))


# name -> (file name, valid text, reader returning a comparable tuple)
SAMPLES: dict[str, tuple[str, str, Callable[[Path], tuple]]] = {
    "kitti_poses": ("poses.txt", KITTI_POSES, _poses),
    "tum_poses": ("traj_tum.txt", TUM_POSES, _poses),
    "frame_times": ("frame_times.txt", TIMES, lambda p: _arrays(read_frame_times(p))),
    "dataset_times": ("times.txt", TIMES, lambda p: _arrays(read_times(p))),
    "calib_txt": ("calib.txt", CALIB_TXT, _kitti_calib),
    "gpx": ("track.gpx", GPX, _gps),
    "nmea": ("log.nmea", NMEA, _gps),
    "csv": ("gps.csv", CSV, _gps),
    "calib_yaml": ("calib.yaml", _calib_yaml(), _calib),
    "euroc_sensor_yaml": ("sensor.yaml", SENSOR_YAML, _sensor),
    "euroc_data_csv": ("data.csv", EUROC_CSV, _euroc_csv),
    "experiment_yaml": ("exp.yaml", EXPERIMENT, _experiment),
}


def same(a: tuple, b: tuple) -> bool:
    """Equal element by element (arrays exactly, NaN equal to NaN)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape:
                return False
            if x.dtype.kind in "fc":
                if not np.array_equal(x, y, equal_nan=True):
                    return False
            elif not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True
