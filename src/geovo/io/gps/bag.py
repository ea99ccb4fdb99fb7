"""GPS from a ROS bag: sensor_msgs/NavSatFix or nmea_msgs/Sentence, streamed.

NavSatFix: fixes with `status.status < 0` (no fix) are skipped; time is the
header stamp; the covariance, where known (`position_covariance_type` > 0),
is kept as `accuracy_m` = sqrt of the mean of the east and north variances.
nmea_msgs/Sentence: the sentences are written in order to a temporary NMEA
log and read by geovo's NMEA reader, so GGA/RMC rules (days, checksums,
heights) are the same as for a file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from geovo.errors import DataError
from geovo.io.bag import GPS_TYPES, NAVSATFIX_TYPE, connections, iter_messages, open_bag, stamp_ns
from geovo.io.gps.common import _finish
from geovo.io.gps.oxts import ns_to_datetime
from geovo.types import GpsTrack


def gps_topic(reader, topic: str | None) -> tuple[str, str]:
    """(topic, type) of the GPS topic to read: the named one, or the only one in the bag."""
    from geovo.io.bag import bag_source, normalise_type

    gps = {c.topic: normalise_type(c.msgtype) for c in reader.connections
           if normalise_type(c.msgtype) in GPS_TYPES}
    if topic is not None:
        if topic not in gps:
            raise DataError(f"{bag_source(reader)}: topic {topic!r} is not a NavSatFix or "
                            "nmea_msgs/Sentence topic of the bag (GPS topics: "
                            f"{', '.join(sorted(gps)) or 'none'})")
        return topic, gps[topic]
    if len(gps) != 1:
        raise DataError(f"{bag_source(reader)}: " + (
            f"found {len(gps)} GPS topics ({', '.join(sorted(gps))}); give --gps-topic" if gps
            else "no NavSatFix or nmea_msgs/Sentence topic in the bag"))
    return next(iter(gps.items()))


def read_bag_gps(path: str | os.PathLike, topic: str | None = None) -> GpsTrack:
    """The fixes of one GPS topic of a bag as a GpsTrack (see the module docstring)."""
    with open_bag(path) as reader:
        name, msgtype = gps_topic(reader, topic)
        conns = connections(reader, [name])
        if msgtype == NAVSATFIX_TYPE:
            return _navsatfix(Path(path), name, iter_messages(reader, conns))
        return _sentences(Path(path), name, iter_messages(reader, conns))


def _navsatfix(path: Path, topic: str, messages) -> GpsTrack:
    t_ns, lat, lon, h, acc = [], [], [], [], []
    skipped = 0
    for _topic, _type, _t, msg in messages:
        if int(msg.status.status) < 0:
            skipped += 1
            continue
        t_ns.append(stamp_ns(msg))
        lat.append(float(msg.latitude))
        lon.append(float(msg.longitude))
        h.append(float(msg.altitude))
        cov = np.asarray(msg.position_covariance, dtype=float)
        known = int(msg.position_covariance_type) > 0 and cov.size == 9
        acc.append(float(np.sqrt((cov[0] + cov[4]) / 2)) if known else np.nan)
    if not t_ns:
        raise DataError(f"{path}: topic {topic}: no NavSatFix with a fix (status >= 0); "
                        f"{skipped} without")
    ns = np.asarray(t_ns, dtype=np.int64)
    order = np.argsort(ns, kind="stable")  # header stamps, not log order, give the time
    ns = ns[order]
    n = ns.size
    track = _finish(path, f"NavSatFix {topic}", (ns - ns[0]).astype(np.float64) * 1e-9,
                    np.asarray(lat)[order], np.asarray(lon)[order], np.asarray(h)[order],
                    np.full(n, np.nan), np.full(n, np.nan), order + 1, ns_to_datetime(ns[0]))
    return GpsTrack(track.t_s, track.lat_deg, track.lon_deg, track.height_m, None, None,
                    track.t0_utc, track.source, accuracy_m=np.asarray(acc)[order])


def _sentences(path: Path, topic: str, messages) -> GpsTrack:
    from geovo.io.gps.nmea import read_nmea

    with tempfile.TemporaryDirectory(prefix="geovo-nmea-") as tmp:
        log = Path(tmp) / "sentences.nmea"
        n = 0
        with open(log, "w", encoding="ascii", errors="replace") as fh:
            for _topic, _type, _t, msg in messages:
                fh.write(str(msg.sentence).strip() + "\n")
                n += 1
        if n == 0:
            raise DataError(f"{path}: topic {topic}: no messages")
        try:
            track = read_nmea(log)
        except DataError as err:  # name the bag and topic, not the temporary file
            raise DataError(str(err).replace(str(log), f"{path} topic {topic}")) from None
    return GpsTrack(track.t_s, track.lat_deg, track.lon_deg, track.height_m, track.hdop,
                    track.sats, track.t0_utc, f"{path} ({topic}, NMEA sentences)")
