"""ROS bags through `rosbags` (pure Python): ROS 1 `.bag`, ROS 2 sqlite3 and mcap.

A ROS 2 bag is a folder with `metadata.yaml`, or a bare `.mcap` / `.db3` file
(what `ros2 bag record` leaves when the folder is lost, and what many datasets
publish): rosbags reads the bare storage file from its own summary (mcap
channels/schemas, the sqlite `topics` table). A file is also recognised by its
magic bytes (`#ROSBAG V2.0`, `\x89MCAP0\r\n`, an SQLite database with
`topics` and `messages` tables), so a bag with an odd extension is still a bag;
rosbags picks the reader by the extension, so such a file is opened through a
symlink with the right extension in a temporary folder (nothing is written
beside the user's file).

One place knows how to open a bag (with a type store that also knows
nmea_msgs/Sentence), how to stream its messages, and which topics geovo can
use. Messages are always streamed (`iter_messages`), never loaded all at once,
so memory stays flat in the number of messages. Header stamps are kept as
integer nanoseconds. A truncated or corrupt bag is one DataError naming the
file, whether rosbags notices it when opening or while streaming.
"""

from __future__ import annotations

import os
import tempfile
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


# Storage kind -> (extension rosbags dispatches on, magic bytes at the start of the file).
_KINDS = {"ros1": (".bag", b"#ROSBAG V2.0"), "mcap": (".mcap", b"\x89MCAP0\r\n"),
          "sqlite3": (".db3", b"SQLite format 3\x00")}
_SUFFIX_KIND = {ext: kind for kind, (ext, _) in _KINDS.items()}


def _has_bag_tables(path: Path) -> bool:
    """An SQLite file is a ROS 2 bag when it has rosbag2's topics and messages tables."""
    import sqlite3
    from urllib.parse import quote

    try:  # immutable: read-only, no journal or lock file beside the user's file
        con = sqlite3.connect(f"file:{quote(str(path.resolve()))}?immutable=1", uri=True)
        try:
            names = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
        finally:
            con.close()
    except sqlite3.Error:
        return False
    return {"topics", "messages"} <= names


def bag_kind(path: str | os.PathLike) -> str | None:
    """Storage of a bag file from its magic bytes: "ros1", "mcap", "sqlite3", or None."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return None
    for kind, (_ext, magic) in _KINDS.items():
        if head.startswith(magic):
            return kind
    return None


def bag_root(path: str | os.PathLike) -> Path | None:
    """The bag at `path`: a bag file (.bag, bare .mcap/.db3, or bag magic bytes), or a ROS 2
    folder (metadata.yaml; a storage file inside such a folder means the folder)."""
    p = Path(path)
    if p.is_dir():
        return p if (p / "metadata.yaml").is_file() else None
    if not p.is_file():
        return None
    if p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return p.parent
    if p.suffix in _SUFFIX_KIND:
        return p  # a damaged file of a bag's extension is a bag that cannot be read
    kind = bag_kind(p)
    if kind == "sqlite3" and not _has_bag_tables(p):
        return None  # some other SQLite database (GeoPackage, ...)
    return p if kind is not None else None


def is_bag(path: str | os.PathLike) -> bool:
    return bag_root(path) is not None


def typestore():
    """ROS 2 Humble types plus nmea_msgs/Sentence (deserialises ROS 1 and ROS 2 bags)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(SENTENCE_MSG, SENTENCE_TYPE))
    return store


def _readable_path(root: Path, tmp: str) -> Path:
    """`root`, or a symlink in `tmp` with the extension rosbags needs for this storage."""
    if root.is_dir():
        return root
    kind = bag_kind(root) or _SUFFIX_KIND.get(root.suffix)
    if kind is None:
        return root
    ext = _KINDS[kind][0]
    # rosbags opens sqlite files by URI, where '?', '#' and '%' in a name would be misread
    if root.suffix == ext and not any(c in str(root) for c in "?#%"):
        return root
    link = Path(tmp) / f"bag{ext}"
    try:
        link.symlink_to(root.resolve())
    except OSError as err:
        raise DataError(f"{root}: a {kind} bag with extension {root.suffix or '(none)'!r}; "
                        f"cannot link it as {ext} to read it ({err}); rename it to *{ext}") \
            from None
    return link


@contextmanager
def open_bag(path: str | os.PathLike):
    """An open rosbags AnyReader; unreadable bags become one-line DataErrors."""
    from rosbags.highlevel import AnyReader

    root = bag_root(path)
    if root is None and not Path(path).exists():
        raise DataError(f"{path}: bag not found")
    if root is None:
        raise DataError(f"{path}: not a ROS bag (expected a .bag, .mcap or .db3 file, or a "
                        "ROS 2 bag folder with metadata.yaml)")
    with tempfile.TemporaryDirectory(prefix="geovo-bag-") as tmp:
        try:
            reader = AnyReader([_readable_path(root, tmp)], default_typestore=typestore())
            reader.open()
        except DataError:
            raise
        except Exception as err:  # a damaged file makes rosbags raise
            # anything (ReaderError, TypeError, UnicodeDecodeError, MemoryError, ...)
            raise DataError(f"{root}: cannot read ROS bag (truncated or corrupt?): "
                            f"{_describe(err)}") from None
        reader.geovo_source = root  # named in errors raised while streaming
        try:
            yield reader
        finally:
            reader.close()


def _describe(err: BaseException) -> str:
    """One line for an exception from rosbags: its text, else its type."""
    text = " ".join(str(err).split())
    return text or type(err).__name__


def bag_source(reader) -> Path | str:
    """The bag a reader opened (set by open_bag), for the start of an error line."""
    return getattr(reader, "geovo_source", "ROS bag")


def raw_messages(reader, conns: Sequence | None = None) -> Iterator[tuple[object, int, bytes]]:
    """rosbags' (connection, log time ns, raw bytes), with stream errors as DataErrors."""
    stream = reader.messages(connections=list(conns)) if conns is not None \
        else reader.messages()
    while True:
        try:
            item = next(stream)
        except StopIteration:
            return
        except Exception as err:  # a corrupt chunk or page, see open_bag
            raise DataError(f"{bag_source(reader)}: cannot read ROS bag messages (truncated or "
                            f"corrupt?): {_describe(err)}") from None
        yield item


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
            raise DataError(f"{bag_source(reader)}: topic {t!r} not in the bag (topics: "
                            f"{have})")
        out.extend(found)
    return out


def iter_messages(reader, conns: Sequence) -> Iterator[tuple[str, str, int, object]]:
    """(topic, msgtype, log time ns, deserialised message), in log-time order, streamed."""
    for conn, t_ns, raw in raw_messages(reader, conns):
        msgtype = normalise_type(conn.msgtype)
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception as err:  # rosbags raises several types for corrupt data
            raise DataError(f"{bag_source(reader)}: topic {conn.topic}: cannot decode a "
                            f"{msgtype} message at {t_ns} ns: {_describe(err)}") from None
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
        for conn, t_ns, _raw in raw_messages(reader):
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
