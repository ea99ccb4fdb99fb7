"""GPX 1.0/1.1 tracks: read every <trkpt> (else <rtept>, else <wpt>), write GPX 1.1.

Why ElementTree and not gpxpy (measured on this machine, gpxpy 1.6.2, a GPX of 8713
points with ele/time/hdop/sat, other helpers' jobs running beside): gpxpy.parse took
1.5-1.8 s, this reader 0.40-0.50 s for the whole read; gpxpy also turns an unreadable
<time> ("yesterday") into no time without a word, and parses a <kml> file as an empty
GPX. gpxpy is the independent reference in the tests instead.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
import xml.etree.ElementTree as ET
from datetime import UTC, datetime, timedelta

import numpy as np

from geovo.errors import DataError
from geovo.io.atomic import atomic_write_text
from geovo.io.gps.common import (
    _DEFAULT_T0,
    GpsDataWarning,
    _finish,
    _read,
    drop_disorder,
    too_few_fixes,
)
from geovo.types import GpsTrack

_ISO_RE = re.compile(
    r"^\s*(\d{4})-(\d{2})-(\d{2})[T ](\d{2}):(\d{2}):(\d{2})(\.\d+)?"
    r"\s*(Z|z|[+-]\d{2}(?::?\d{2})?)?\s*$"
)


def _parse_iso(text: str) -> tuple[datetime, float]:
    """ISO-8601 time -> (UTC datetime to the whole second, fraction of a second)."""
    m = _ISO_RE.match(text)
    if m is None:
        raise ValueError(text)
    y, mo, d, hh, mi, ss = (int(m.group(i)) for i in range(1, 7))
    frac = float(m.group(7)) if m.group(7) else 0.0
    leap = ss == 60  # a leap second: keep it ordered after :59
    whole = datetime(y, mo, d, hh, mi, 59 if leap else ss, tzinfo=UTC)
    if leap:
        frac += 1.0
    tz = m.group(8)
    if tz and tz not in ("Z", "z"):
        sign = 1 if tz[0] == "+" else -1
        digits = tz[1:].replace(":", "")
        offset = timedelta(hours=int(digits[:2]), minutes=int(digits[2:4] or 0))
        whole -= sign * offset
    return whole, frac


_POINTS = ("trkpt", "rtept", "wpt")


def _point_line(data: bytes, kind: str, index: int) -> int:
    """1-based line of the index-th <kind> start tag (only computed for error messages)."""
    for k, m in enumerate(re.finditer(rb"<(?:[\w.-]+:)?" + kind.encode() + rb"[\s>/]", data)):
        if k == index:
            return data.count(b"\n", 0, m.start()) + 1
    return 0


def _times_s(stamps: list[str]) -> tuple[np.ndarray, datetime]:
    """ISO-8601 strings -> (seconds after the first, UTC datetime of the first).

    Vectorised through datetime64 when no string has a UTC offset or leap second;
    otherwise each string is parsed by `_parse_iso`. Raises ValueError(index).
    """
    plain = [s[:-1] if s.endswith(("Z", "z")) else s for s in stamps]
    if not any("+" in s[10:] or "-" in s[10:] or ":60" in s[13:] for s in plain):
        try:
            t = np.array(plain, dtype="datetime64[ns]")
        except ValueError:
            t = None
        if t is not None and not np.isnat(t).any():
            t0 = t[0].astype("datetime64[us]").item().replace(tzinfo=UTC)
            return (t - t[0]).astype(np.int64) / 1e9, t0
    whole_s = np.empty(len(stamps), dtype=np.int64)
    frac_s = np.empty(len(stamps))
    first: datetime | None = None
    for i, s in enumerate(stamps):
        try:
            whole, frac = _parse_iso(s)
        except ValueError:
            raise ValueError(i) from None
        first = first or whole
        whole_s[i] = int((whole - first).total_seconds())
        frac_s[i] = frac
    assert first is not None
    # A leap second (23:59:60, parsed as :59 + 1 s) is one second before the next
    # 00:00:00: every point after one moves on by a second (datetime has no :60).
    leap_bases = np.sort(whole_s[frac_s >= 1.0])
    whole_s = whole_s + np.searchsorted(leap_bases, whole_s, side="left")
    t0 = first + timedelta(seconds=float(frac_s[0]))
    return (whole_s - whole_s[0]).astype(np.float64) + (frac_s - frac_s[0]), t0


def read_gpx(path: str | os.PathLike) -> GpsTrack:
    """All <trkpt> of all <trk>/<trkseg> (else <rtept>, else <wpt>) of a GPX 1.0/1.1 file.

    Only direct children of a point count (`ele`, `time`, `sat`, `hdop`), so
    vendor <extensions> cannot override them. Times: ISO-8601 with Z or an
    offset, any fractional digits; a time without zone is UTC (as GPX defines).
    Points without a <time> are skipped, and points whose time is not after the
    point before are dropped (common.drop_disorder), each with one GpsDataWarning;
    fewer than two timed points left is a DataError saying why.
    """
    p, data = _read(path)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as err:
        raise DataError(f"{p}: line {err.position[0]}: not valid XML ({err}); "
                        "expected a GPX file") from None
    except LookupError as err:  # an XML declaration naming an encoding Python lacks
        raise DataError(f"{p}: line 1: not readable XML ({err}); expected a GPX file") from None
    ns = root.tag[: root.tag.index("}") + 1] if root.tag.startswith("{") else ""
    if root.tag[len(ns):] != "gpx":
        raise DataError(f"{p}: line 1: root element is <{root.tag[len(ns):]}>, expected <gpx> "
                        "(not a GPX file)")
    kind, pts = next(((k, root.findall(f".//{ns}{k}")) for k in _POINTS
                      if root.find(f".//{ns}{k}") is not None), ("", []))
    if not pts:
        raise DataError(f"{p}: no GPS fixes found (no <trkpt>, <rtept> or <wpt>)")
    n = len(pts)

    def fail(i: int, what: str) -> DataError:
        return DataError(f"{p}: line {_point_line(data, kind, i)}: <{kind}> {i}: {what}")

    cols = {name: np.full(n, np.nan) for name in ("lat", "lon", "ele", "sat", "hdop")}
    stamps: list[str] = []
    timed = np.ones(n, dtype=bool)
    tags = {name: ns + name for name in ("ele", "sat", "hdop", "time")}
    for i, pt in enumerate(pts):
        for name in ("lat", "lon"):
            s = pt.get(name)
            if s is None:
                raise fail(i, f"attribute {name} missing")
            try:
                cols[name][i] = float(s)
            except ValueError:
                raise fail(i, f"attribute {name}: expected a number, found {s!r}") from None
        for name in ("ele", "sat", "hdop"):
            child = pt.find(tags[name])
            if child is not None and child.text and child.text.strip():
                try:
                    cols[name][i] = float(child.text)
                except ValueError:
                    raise fail(i, f"<{name}>: expected a number, found {child.text!r}") from None
        child = pt.find(tags["time"])
        if child is None or not (child.text or "").strip():
            timed[i] = False
            continue
        stamps.append(child.text.strip())
    notes: list[str] = []
    n_untimed = int((~timed).sum())
    if n_untimed == n:
        raise DataError(f"{p}: none of the {n} <{kind}> has a <time> (first at line "
                        f"{_point_line(data, kind, 0)}); GPS times are needed")
    index = np.flatnonzero(timed)  # point number of each timed point
    if n_untimed:
        first = int(np.argmin(timed))
        notes.append(f"{p}: skipped {n_untimed} of {n} <{kind}> without a <time> (first at "
                     f"line {_point_line(data, kind, first)})")
        cols = {k: v[timed] for k, v in cols.items()}
    try:
        t_rel, t0_utc = _times_s(stamps)
    except ValueError as err:
        i = int(index[int(err.args[0])])
        raise fail(i, f"<time>: expected ISO-8601 (e.g. 2012-10-31T15:11:13Z), "
                      f"found {stamps[int(err.args[0])]!r}") from None
    lines: dict[int, int] = {}

    def line_of(j: int) -> int:  # only computed for the fixes a message names
        if j not in lines:
            lines[j] = _point_line(data, kind, int(index[j]))
        return lines[j]

    bad = ~(np.isfinite(cols["lat"]) & np.isfinite(cols["lon"])
            & (np.abs(cols["lat"]) <= 90) & (np.abs(cols["lon"]) <= 180))
    if bad.any():
        j = int(np.argmax(bad))
        raise DataError(f"{p}: line {line_of(j)}: fix {j} has lat={float(cols['lat'][j])!r}, "
                        f"lon={float(cols['lon'][j])!r}; expected finite latitude within "
                        "[-90, 90] and longitude within [-180, 180] deg")
    keep, order_notes = drop_disorder(p, t_rel, line_of)
    notes += order_notes
    if keep.sum() < 2:
        raise too_few_fixes(p, int(keep.sum()), [
            f"{n} <{kind}>"] + [m.split(": ", 1)[1] for m in notes])
    for msg in notes:
        warnings.warn(msg, GpsDataWarning, stacklevel=2)
    line_no = np.zeros(n - n_untimed, dtype=np.int64)
    t0_utc = t0_utc + timedelta(seconds=float(t_rel[keep][0] - t_rel[0]))
    track = _finish(p, f"GPX <{kind}>", t_rel[keep], *(cols[k][keep] for k in (
        "lat", "lon", "ele", "hdop", "sat")), line_no[keep], t0_utc)
    return dataclasses.replace(track, format="gpx")


def _fmt(x: float) -> str:
    """Shortest round-trip decimal without exponent (xsd:decimal allows none)."""
    s = repr(float(x))
    return s if "e" not in s else np.format_float_positional(float(x), unique=True, trim="-")


def write_gpx(path: str | os.PathLike, track: GpsTrack, name: str = "geovo") -> None:
    """GPX 1.1 track with ele, time (t0_utc + t_s, to the microsecond), sat, hdop; atomic."""
    t0 = track.t0_utc or _DEFAULT_T0
    t0 = t0.replace(tzinfo=UTC) if t0.tzinfo is None else t0.astimezone(UTC)
    n = len(track)
    for arr, what in ((track.t_s, "a finite time"), (track.lat_deg, "a finite latitude"),
                      (track.lon_deg, "a finite longitude")):
        if n and not np.isfinite(arr).all():
            raise DataError(f"{path}: refusing to write GPS fix "
                            f"{int(np.argmin(np.isfinite(arr)))} without {what}")
    t64 = np.datetime64(t0.replace(tzinfo=None), "us") + np.round(
        track.t_s * 1e6).astype(np.int64).astype("timedelta64[us]")
    times = [s[:-7] if s.endswith(".000000") else s
             for s in np.datetime_as_string(t64, unit="us").tolist()]
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>\n',
        '<gpx version="1.1" creator="geovo" xmlns="http://www.topografix.com/GPX/1/1" '
        'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:schemaLocation="http://www.topografix.com/GPX/1/1 '
        'http://www.topografix.com/GPX/1/1/gpx.xsd">\n',
        f"<metadata><time>{_iso(t0)}</time></metadata>\n",
        f"<trk><name>{_xml_escape(name)}</name><trkseg>\n",
    ]
    h, sats, hdop = track.height_m.tolist(), track.sats.tolist(), track.hdop.tolist()
    for i, (lat, lon) in enumerate(zip(track.lat_deg.tolist(), track.lon_deg.tolist(),
                                       strict=True)):
        parts = [f'<trkpt lat="{_fmt(lat)}" lon="{_fmt(lon)}">']
        if h[i] == h[i]:  # not NaN
            parts.append(f"<ele>{_fmt(h[i])}</ele>")
        parts.append(f"<time>{times[i]}Z</time>")
        if sats[i] == sats[i]:
            parts.append(f"<sat>{int(round(sats[i]))}</sat>")
        if hdop[i] == hdop[i]:
            parts.append(f"<hdop>{_fmt(hdop[i])}</hdop>")
        parts.append("</trkpt>\n")
        out.append("".join(parts))
    out.append("</trkseg></trk>\n</gpx>\n")
    atomic_write_text(path, "".join(out))


def _iso(t: datetime) -> str:
    spec = "microseconds" if t.microsecond else "seconds"
    return t.replace(tzinfo=None).isoformat(timespec=spec) + "Z"


def _xml_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# ----------------------------------------------------------------------------- NMEA

