"""ROS bags through `rosbags` (pure Python): ROS 1 `.bag`, ROS 2 sqlite3 and mcap folders.

One place knows how to open a bag (with a type store that also knows
nmea_msgs/Sentence), how to stream its messages, and which topics geovo can
use. Messages are always streamed (`iter_messages`), never loaded all at once,
so memory stays flat in the number of messages. Header stamps are kept as
integer nanoseconds.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from geovo.errors import DataError

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
NAVSATFIX_TYPE = "sensor_msgs/msg/NavSatFix"
SENTENCE_TYPE = "nmea_msgs/msg/Sentence"
GPS_TYPES = (NAVSATFIX_TYPE, SENTENCE_TYPE)
# nmea_msgs is not in the ROS distributions' core type stores.
SENTENCE_MSG = "std_msgs/Header header\nstring sentence\n"


def normalise_type(msgtype: str) -> str:
    """ROS 1 names have no `/msg/` (sensor_msgs/Image): compare on the ROS 2 spelling."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else msgtype


def bag_root(path: str | os.PathLike) -> Path | None:
    """The path rosbags opens: a ROS 1 .bag file, or a ROS 2 folder (metadata.yaml)."""
    p = Path(path)
    if p.is_file() and p.suffix == ".bag":
        return p
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return p.parent
    if p.is_dir() and (p / "metadata.yaml").is_file():
        return p
    return None


def is_bag(path: str | os.PathLike) -> bool:
    return bag_root(path) is not None


def typestore():
    """ROS 2 Humble types plus nmea_msgs/Sentence (deserialises ROS 1 and ROS 2 bags)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(SENTENCE_MSG, SENTENCE_TYPE))
    return store


@contextmanager
def open_bag(path: str | os.PathLike):
    """An open rosbags AnyReader; unreadable bags become one-line DataErrors."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    root = bag_root(path)
    if root is None and not Path(path).exists():
        raise DataError(f"{path}: bag not found")
    if root is None:
        raise DataError(f"{path}: not a ROS bag (expected a .bag file or a ROS 2 bag folder "
                        "with metadata.yaml)")
    try:
        reader = AnyReader([root], default_typestore=typestore())
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as err:
        raise DataError(f"{root}: cannot read ROS bag: {err}") from None
    try:
        yield reader
    finally:
        reader.close()


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: type (ROS 2 spelling), message count, mean rate, geovo use."""

    topic: str
    msgtype: str
    count: int
    rate_hz: float
    use: str


def connections(reader, topics: Sequence[str]) -> list:
    """The connections of the named topics; an unknown topic is a DataError listing them."""
    out = []
    for t in topics:
        found = [c for c in reader.connections if c.topic == t]
        if not found:
            have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
            raise DataError(f"topic {t!r} not in the bag (topics: {have})")
        out.extend(found)
    return out


def iter_messages(reader, conns: Sequence) -> Iterator[tuple[str, str, int, object]]:
    """(topic, msgtype, log time ns, deserialised message), in log-time order, streamed."""
    for conn, t_ns, raw in reader.messages(connections=list(conns)):
        msgtype = normalise_type(conn.msgtype)
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception as err:  # rosbags raises several types for corrupt data
            raise DataError(f"topic {conn.topic}: cannot decode a {msgtype} message at "
                            f"{t_ns} ns: {err}") from None
        yield conn.topic, msgtype, int(t_ns), msg


def stamp_ns(msg) -> int:
    """Header stamp of a message in ns (ROS 1 nsec / ROS 2 nanosec both map here)."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(getattr(s, "nanosec", getattr(s, "nsec", 0)))


def _use(topic: str, msgtype: str, all_topics: set[str]) -> str:
    if msgtype in IMAGE_TYPES:
        info = camera_info_topic(topic)
        return "stereo image (with camera_info)" if info in all_topics else \
            "image (no camera_info beside it)"
    if msgtype == CAMERA_INFO_TYPE:
        return "calibration"
    if msgtype == NAVSATFIX_TYPE:
        return "GPS (NavSatFix)"
    if msgtype == SENTENCE_TYPE:
        return "GPS (NMEA sentences)"
    return ""


def camera_info_topic(image_topic: str) -> str:
    """The camera_info beside an image topic (/cam/left/image_raw -> /cam/left/camera_info)."""
    return image_topic.rsplit("/", 1)[0] + "/camera_info"


def topic_infos(path: str | os.PathLike) -> list[TopicInfo]:
    """Every topic with count and mean rate from the log times (one streamed pass)."""
    with open_bag(path) as reader:
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        counts: dict[str, int] = {}
        for conn, t_ns, _raw in reader.messages():
            first.setdefault(conn.topic, t_ns)
            last[conn.topic] = t_ns
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        types = {c.topic: normalise_type(c.msgtype) for c in reader.connections}
    names = set(types)
    out = []
    for topic in sorted(types):
        n = counts.get(topic, 0)
        span = (last.get(topic, 0) - first.get(topic, 0)) * 1e-9
        rate = (n - 1) / span if n > 1 and span > 0 else float("nan")
        out.append(TopicInfo(topic, types[topic], n, rate, _use(topic, types[topic], names)))
    return out
