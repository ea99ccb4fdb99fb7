"""A stereo sequence from a ROS bag (ROS 1 .bag, ROS 2 sqlite3 or mcap) via rosbags.

Topics: `--left-topic/--right-topic`, or found automatically when exactly two
image topics (sensor_msgs/Image or CompressedImage) have a `camera_info` beside
them; the right one is the camera whose projection carries the baseline
(P[0,3] = -f b < 0). Calibration comes from the first CameraInfo of each: P
gives the rectified stereo camera; where D is non-zero or R is not the
identity the images are rectified from K, D, R, P with OpenCV (maps computed
once). Left and right are paired by header stamps within half a frame period;
frame times are the left stamps.

Opening makes one streamed pass that keeps only header stamps. Frames are then
read by streaming the bag forward from where the last frame was found (the VO
asks for frames in order), holding at most a few messages, so memory stays flat
in the number of messages; asking for an earlier frame restarts the stream.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from geovo.errors import DataError
from geovo.io.bag import (
    CAMERA_INFO_TYPE,
    IMAGE_TYPES,
    bag_root,
    bag_source,
    camera_info_topic,
    connections,
    iter_messages,
    normalise_type,
    open_bag,
    stamp_ns,
)
from geovo.io.datasets.base import StereoSequence, to_gray_u8
from geovo.io.datasets.kitti_odometry import camera_from_projections
from geovo.io.datasets.pairing import pair_by_time
from geovo.io.gps.oxts import ns_to_datetime

_MAX_PENDING = 8  # messages kept while looking for a frame's partner


class UnpairedBagFramesWarning(UserWarning):
    """Left or right images without a partner within half a frame period were dropped."""


def _field(msg, name: str):
    """CameraInfo fields are lower case in ROS 2 (k, d, r, p) and upper case in ROS 1."""
    v = getattr(msg, name, None)
    return getattr(msg, name.upper()) if v is None else v


def decode_image(msg, msgtype: str, topic: str) -> np.ndarray:
    """sensor_msgs/Image (mono8, mono16, rgb8, bgr8, rgba8, bgra8) or CompressedImage -> grey u8."""
    data = np.asarray(msg.data, dtype=np.uint8)
    if msgtype == "sensor_msgs/msg/CompressedImage":
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DataError(f"topic {topic}: cannot decode a CompressedImage "
                            f"(format {msg.format!r})")
        return to_gray_u8(img, topic)
    h, w, step, enc = int(msg.height), int(msg.width), int(msg.step), str(msg.encoding)
    channels = {"mono8": 1, "8UC1": 1, "mono16": 2, "16UC1": 2, "rgb8": 3, "bgr8": 3,
                "rgba8": 4, "bgra8": 4}
    if enc not in channels:
        raise DataError(f"topic {topic}: image encoding {enc!r} not supported (expected mono8, "
                        "mono16, rgb8, bgr8, rgba8 or bgra8)")
    if data.size < h * step or step < w * channels[enc]:
        raise DataError(f"topic {topic}: image data holds {data.size} bytes, expected "
                        f"{h} rows of {step} bytes for a {w}x{h} {enc} image")
    rows = data[: h * step].reshape(h, step)
    if channels[enc] == 2:
        dt = ">u2" if msg.is_bigendian else "<u2"
        img16 = rows[:, : 2 * w].copy().view(dt).reshape(h, w)
        return (img16 >> 8).astype(np.uint8)
    img = rows[:, : w * channels[enc]].reshape(h, w, channels[enc]) if channels[enc] > 1 \
        else rows[:, :w]
    code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY,
            "rgba8": cv2.COLOR_RGBA2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}.get(enc)
    return np.ascontiguousarray(img if code is None else cv2.cvtColor(img, code))


class _Calib:
    """One camera's CameraInfo: K, D, R, P, size, and the rectification maps if needed."""

    def __init__(self, msg, topic: str) -> None:
        self.k = np.asarray(_field(msg, "k"), dtype=float).reshape(3, 3)
        self.d = np.asarray(_field(msg, "d"), dtype=float).ravel()
        self.r = np.asarray(_field(msg, "r"), dtype=float).reshape(3, 3)
        self.p = np.asarray(_field(msg, "p"), dtype=float).reshape(3, 4)
        self.size = (int(msg.width), int(msg.height))
        self.model = str(msg.distortion_model)
        if self.p[0, 0] <= 0:
            raise DataError(f"topic {topic}: CameraInfo P has fx = {self.p[0, 0]}, expected > 0 "
                            "(is the camera calibrated?)")
        self.needs_rectify = bool(np.any(self.d != 0) or not np.allclose(self.r, np.eye(3)))
        if self.needs_rectify and self.model not in ("plumb_bob", "rational_polynomial", ""):
            raise DataError(f"topic {topic}: distortion model {self.model!r} not supported "
                            "(expected plumb_bob or rational_polynomial)")


class RosbagSequence(StereoSequence):
    """Stereo pairs streamed from a ROS bag (see the module docstring)."""

    def __init__(self, path: str | os.PathLike, left_topic: str | None = None,
                 right_topic: str | None = None) -> None:
        root = bag_root(path)
        if root is None:
            raise DataError(f"{path}: not a ROS bag")
        self.root = root
        with open_bag(root) as reader:
            lt, rt = self._topics(reader, left_topic, right_topic)
            self.topics = (lt, rt)
            conns = connections(reader, [lt, rt])
            info_topics = [camera_info_topic(lt), camera_info_topic(rt)]
            have = {c.topic for c in reader.connections}
            missing = [t for t in info_topics if t not in have]
            if missing:
                raise DataError(f"{root}: no {missing[0]} in the bag; geovo needs the "
                                "camera_info beside each image topic for the calibration")
            info_conns = connections(reader, info_topics)
            stamps: dict[str, list[int]] = {lt: [], rt: []}
            infos: dict[str, object] = {}
            types: dict[str, str] = {}
            for topic, msgtype, _t, msg in iter_messages(reader, conns + info_conns):
                if msgtype == CAMERA_INFO_TYPE:
                    infos.setdefault(topic, msg)
                    continue
                types[topic] = msgtype
                stamps[topic].append(stamp_ns(msg))
        for t in (lt, rt):
            if not stamps[t]:
                raise DataError(f"{root}: topic {t} has no messages")
            if camera_info_topic(t) not in infos:
                raise DataError(f"{root}: topic {camera_info_topic(t)} has no messages")
        self.msgtypes = types
        cal = [_Calib(infos[camera_info_topic(t)], camera_info_topic(t)) for t in (lt, rt)]
        if cal[0].size != cal[1].size:
            raise DataError(f"{root}: left camera_info is {cal[0].size[0]}x{cal[0].size[1]}, "
                            f"right {cal[1].size[0]}x{cal[1].size[1]}; they must agree")
        self._cal = cal
        self._maps = None
        if cal[0].needs_rectify or cal[1].needs_rectify:
            self._maps = [cv2.initUndistortRectifyMap(c.k, c.d, c.r, c.p[:3, :3], c.size,
                                                      cv2.CV_16SC2) for c in cal]
        camera = camera_from_projections(cal[0].p, cal[1].p, cal[0].size[0], cal[0].size[1],
                                         Path(f"{root}:{camera_info_topic(rt)}"))

        sl, sr = np.asarray(stamps[lt], np.int64), np.asarray(stamps[rt], np.int64)
        ol, orr = np.argsort(sl, kind="stable"), np.argsort(sr, kind="stable")
        pairing = pair_by_time(sl[ol], sr[orr])
        if pairing.left.size == 0:
            raise DataError(f"{root}: no {lt} / {rt} images within half a frame period of "
                            "each other (header stamps)")
        if pairing.unpaired_left.size or pairing.unpaired_right.size:
            warnings.warn(f"{root}: dropped unpaired {pairing.describe(lt, rt)} "
                          "(indices in header-stamp order)", UnpairedBagFramesWarning,
                          stacklevel=2)
        # ordinals: the n-th message of the topic in bag order
        self._left_ord = ol[pairing.left]
        self._right_ord = orr[pairing.right]
        frame_ns = sl[self._left_ord]
        self.frame_t_ns = frame_ns
        self.t0_utc = ns_to_datetime(frame_ns[0])
        self._stream: Iterator | None = None
        self._reader_cm = None
        self._pos = {lt: -1, rt: -1}
        self._pending: dict[tuple[str, int], object] = {}
        super().__init__(f"bag/{root.name}", camera,
                         (frame_ns - frame_ns[0]).astype(np.float64) * 1e-9)

    @staticmethod
    def _topics(reader, left: str | None, right: str | None) -> tuple[str, str]:
        images = {c.topic: c for c in reader.connections
                  if normalise_type(c.msgtype) in IMAGE_TYPES}
        if left is not None or right is not None:
            if left is None or right is None:
                raise DataError(f"{bag_source(reader)}: give both --left-topic and --right-topic "
                                "(or neither)")
            for t in (left, right):
                if t not in images:
                    raise DataError(f"{bag_source(reader)}: topic {t!r} is not an image topic of "
                                    "the bag (image "
                                    f"topics: {', '.join(sorted(images)) or 'none'})")
            return left, right
        have = {c.topic for c in reader.connections}
        cands = sorted(t for t in images if camera_info_topic(t) in have)
        if len(cands) != 2:
            raise DataError(
                f"{bag_source(reader)}: found {len(cands)} image topics with a camera_info "
                "beside them "
                f"({', '.join(cands) or 'none'}); geovo picks the pair only when there are "
                "exactly two: give --left-topic and --right-topic")
        # The right camera's P carries the baseline: P[0,3] = -fx * b < 0.
        tx = {}
        info_conns = connections(reader, [camera_info_topic(t) for t in cands])
        for topic, _m, _t, msg in iter_messages(reader, info_conns):
            tx.setdefault(topic, float(np.asarray(_field(msg, "p"), float)[3]))
            if len(tx) == 2:
                break
        a, b = (tx.get(camera_info_topic(t), 0.0) for t in cands)
        if a == b:
            named = [t for t in cands if "left" in t.lower()]
            if len(named) == 1:
                return named[0], next(t for t in cands if t != named[0])
            raise DataError(f"{bag_source(reader)}: cannot tell left from right among "
                            f"{cands[0]} and {cands[1]} (equal camera_info P[0,3]); give "
                            "--left-topic and --right-topic")
        return (cands[0], cands[1]) if a > b else (cands[1], cands[0])

    # ------------------------------------------------------------------ streaming frames

    def _restart(self) -> None:
        self.close()
        self._reader_cm = open_bag(self.root)
        reader = self._reader_cm.__enter__()
        self._stream = iter_messages(reader, connections(reader, list(self.topics)))
        self._pos = {t: -1 for t in self.topics}
        self._pending = {}

    def close(self) -> None:
        """Close the open bag reader (reopened on the next frame request)."""
        if self._reader_cm is not None:
            self._reader_cm.__exit__(None, None, None)
        self._reader_cm = None
        self._stream = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing left to release
            pass

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        lt, rt = self.topics
        want = {(lt, int(self._left_ord[i])), (rt, int(self._right_ord[i]))}
        if self._stream is None or any(self._pos[t] >= o and (t, o) not in self._pending
                                       for t, o in want):
            self._restart()  # first frame, or one already streamed past (going back)
        # frames still ahead whose messages are worth keeping when passed
        ahead = {(lt, int(o)) for o in self._left_ord[i + 1: i + 3]} | {
            (rt, int(o)) for o in self._right_ord[i + 1: i + 3]}
        while not want <= self._pending.keys():
            try:
                topic, msgtype, _t, msg = next(self._stream)  # type: ignore[arg-type]
            except StopIteration:
                raise DataError(f"{self.root}: frame {i} ended before its images were found "
                                "(bag changed while reading?)") from None
            self._pos[topic] += 1
            key = (topic, self._pos[topic])
            if key in want or key in ahead:
                self._pending[key] = (msgtype, msg)
                if len(self._pending) > _MAX_PENDING:
                    self._pending.pop(next(k for k in self._pending if k not in want))
        out = []
        for k, key in enumerate(((lt, int(self._left_ord[i])), (rt, int(self._right_ord[i])))):
            msgtype, msg = self._pending.pop(key)  # type: ignore[misc]
            img = decode_image(msg, msgtype, key[0])
            size = self._cal[k].size
            if (img.shape[1], img.shape[0]) != size:
                raise DataError(f"topic {key[0]}: image {key[1]} is {img.shape[1]}x"
                                f"{img.shape[0]}, but its camera_info says {size[0]}x{size[1]}")
            if self._maps is not None:
                img = cv2.remap(img, self._maps[k][0], self._maps[k][1], cv2.INTER_CUBIC)
            out.append(img)
        return out[0], out[1]

