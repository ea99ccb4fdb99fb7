"""Write stereo frames and GPS fixes into a ROS 1 or ROS 2 bag with rosbags' writers.

For tests, benchmarks and for users who want a folder dataset as a bag. Frames
are passed as an iterator so a long bag is written without holding it in memory.
Forms: "ros1" (.bag), "sqlite3" and "mcap" (ROS 2 folders). Image encodings:
mono8, mono16, rgb8, bgr8, or "png"/"jpeg" for CompressedImage.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from geovo.errors import ConfigError
from geovo.io.bag import SENTENCE_TYPE, typestore

FORMS = ("ros1", "sqlite3", "mcap")


class BagWriter:
    """Context manager: `add_camera_info`, `add_image`, `add_navsatfix`, `add_sentence`."""

    def __init__(self, path: str | os.PathLike, form: str) -> None:
        if form not in FORMS:
            raise ConfigError(f"bag form must be one of {', '.join(FORMS)}, got {form!r}")
        self.path, self.form = Path(path), form
        self.store = typestore()
        if form == "ros1":
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if form == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._conns: dict[str, object] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def _conn(self, topic: str, msgtype: str):
        if topic not in self._conns:  # the type store (with nmea_msgs) gives the msgdef
            self._conns[topic] = self._writer.add_connection(topic, msgtype,
                                                             typestore=self.store)
        return self._conns[topic]

    def _write(self, topic: str, msgtype: str, msg, t_ns: int) -> None:
        data = (self.store.serialize_ros1(msg, msgtype) if self.form == "ros1"
                else self.store.serialize_cdr(msg, msgtype))
        self._writer.write(self._conn(topic, msgtype), int(t_ns), data)

    def _header(self, t_ns: int, frame_id: str = ""):
        T = self.store.types
        stamp = T["builtin_interfaces/msg/Time"](sec=int(t_ns // 1_000_000_000),
                                                 nanosec=int(t_ns % 1_000_000_000))
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def add_camera_info(self, topic: str, t_ns: int, width: int, height: int, k: np.ndarray,
                        d: np.ndarray, r: np.ndarray, p: np.ndarray) -> None:
        T = self.store.types
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                    do_rectify=False)
        msg = T["sensor_msgs/msg/CameraInfo"](
            header=self._header(t_ns), height=height, width=width,
            distortion_model="plumb_bob", d=np.asarray(d, float).ravel(),
            k=np.asarray(k, float).ravel(), r=np.asarray(r, float).ravel(),
            p=np.asarray(p, float).ravel(), binning_x=0, binning_y=0, roi=roi)
        self._write(topic, "sensor_msgs/msg/CameraInfo", msg, t_ns)

    def add_image(self, topic: str, t_ns: int, grey: np.ndarray, encoding: str = "mono8",
                  log_t_ns: int | None = None) -> None:
        T = self.store.types
        h, w = grey.shape
        log_t = t_ns if log_t_ns is None else log_t_ns
        if encoding in ("png", "jpeg"):
            ok, buf = cv2.imencode("." + ("png" if encoding == "png" else "jpg"), grey)
            assert ok
            msg = T["sensor_msgs/msg/CompressedImage"](header=self._header(t_ns),
                                                      format=encoding,
                                                      data=np.asarray(buf, np.uint8).ravel())
            self._write(topic, "sensor_msgs/msg/CompressedImage", msg, log_t)
            return
        if encoding == "mono8":
            data, step = grey, w
        elif encoding == "mono16":
            data, step = (grey.astype("<u2") << 8).view(np.uint8), 2 * w
        elif encoding in ("rgb8", "bgr8"):
            data, step = np.repeat(grey[:, :, None], 3, axis=2), 3 * w
        else:
            raise ConfigError(f"image encoding {encoding!r} not supported by the writer")
        msg = T["sensor_msgs/msg/Image"](header=self._header(t_ns), height=h, width=w,
                                         encoding=encoding, is_bigendian=0, step=step,
                                         data=np.ascontiguousarray(data).reshape(-1))
        self._write(topic, "sensor_msgs/msg/Image", msg, log_t)

    def add_navsatfix(self, topic: str, t_ns: int, lat: float, lon: float, alt: float,
                      status: int = 0, sigma_m: float | None = None) -> None:
        T = self.store.types
        cov = np.zeros(9)
        if sigma_m is not None:
            cov[[0, 4, 8]] = sigma_m ** 2
        msg = T["sensor_msgs/msg/NavSatFix"](
            header=self._header(t_ns),
            status=T["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
            latitude=lat, longitude=lon, altitude=alt, position_covariance=cov,
            position_covariance_type=2 if sigma_m is not None else 0)
        self._write(topic, "sensor_msgs/msg/NavSatFix", msg, t_ns)

    def add_sentence(self, topic: str, t_ns: int, sentence: str) -> None:
        msg = self.store.types[SENTENCE_TYPE](header=self._header(t_ns), sentence=sentence)
        self._write(topic, SENTENCE_TYPE, msg, t_ns)


def write_stereo_bag(path: str | os.PathLike, form: str,
                     frames: Iterable[tuple[int, np.ndarray, np.ndarray]],
                     p_left: np.ndarray, p_right: np.ndarray,
                     encodings: tuple[str, str] = ("mono8", "mono8"),
                     prefix: str = "/stereo") -> None:
    """(t_ns, left, right) frames -> /stereo/{left,right}/image_raw + camera_info, streamed."""
    with BagWriter(path, form) as w:
        for k, (t_ns, left, right) in enumerate(frames):
            h, wd = left.shape
            for side, img, p, enc in (("left", left, p_left, encodings[0]),
                                      ("right", right, p_right, encodings[1])):
                if k == 0:
                    w.add_camera_info(f"{prefix}/{side}/camera_info", t_ns, wd, h,
                                      p[:3, :3], np.zeros(5), np.eye(3), p)
                w.add_image(f"{prefix}/{side}/image_raw", t_ns, img, enc)
