"""GPS logs -> GpsTrack: GPX 1.0/1.1, NMEA 0183 (GGA + RMC) and a plain CSV `t,lat,lon,h`.

Every reader returns times as seconds after the first fix (`t_s`), the UTC time
of that fix when the format has absolute time (`t0_utc`), WGS84 lat/lon in
degrees, height in metres, and the quality fields HDOP and satellite count
(NaN where absent). Errors are one-line DataErrors naming the file and line.
Times must strictly increase (a repeated or backwards fix is an error naming
both fixes); gaps are fine, they are the evaluation's business.

Heights: GPX `ele` is taken as written (loggers usually write MSL). NMEA GGA
gives altitude above MSL plus the geoid separation; when every GGA fix carries
the separation the height is ellipsoidal (MSL + separation, what the WGS84
`enu` frame expects), otherwise MSL for all fixes, never a mix, so a log never
jumps by the geoid height. Only height differences matter for a drive.
"""

from __future__ import annotations

import functools
import operator
import os
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta
from pathlib import Path
from typing import Literal

import numpy as np

from geovo.errors import ConfigError, DataError
from geovo.io.atomic import atomic_write_text
from geovo.types import GpsTrack

GpsFormat = Literal["gpx", "nmea", "csv"]
GPS_FORMATS: tuple[str, ...] = ("gpx", "nmea", "csv")
_EXTENSIONS = {".gpx": "gpx", ".nmea": "nmea", ".nma": "nmea", ".csv": "csv"}
_BOM = b"\xef\xbb\xbf"
_DEFAULT_T0 = datetime(2000, 1, 1, tzinfo=UTC)


class GpsDataWarning(UserWarning):
    """Input problems that were handled (skipped NMEA sentences): worth telling the user."""


# ----------------------------------------------------------------------------- common


def _read(path: str | os.PathLike) -> tuple[Path, bytes]:
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: GPS file not found")
    data = p.read_bytes()
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    return p, data


def _finish(
    path: Path,
    kind: str,
    t_rel_s: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    hdop: np.ndarray,
    sats: np.ndarray,
    line_no: np.ndarray,
    t0_utc: datetime | None,
) -> GpsTrack:
    """Validate the fixes (ranges, strictly increasing time) and build the track."""
    if t_rel_s.size == 0:
        raise DataError(f"{path}: no GPS fixes found ({kind})")
    bad = ~(np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180))
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(
            f"{path}: line {int(line_no[i])}: fix {i} has lat={lat[i]!r}, lon={lon[i]!r}; "
            "expected finite latitude within [-90, 90] and longitude within [-180, 180] deg"
        )
    step = np.nonzero(np.diff(t_rel_s) <= 0)[0]
    if step.size:
        i = int(step[0])
        what = "duplicated" if t_rel_s[i + 1] == t_rel_s[i] else "decreasing"
        raise DataError(
            f"{path}: {what} GPS time: fix {i + 1} (line {int(line_no[i + 1])}) at "
            f"t={t_rel_s[i + 1]:.6g} s after fix {i} (line {int(line_no[i])}) at "
            f"t={t_rel_s[i]:.6g} s; fix times must strictly increase"
        )
    return GpsTrack(
        t_s=t_rel_s - t_rel_s[0], lat_deg=lat, lon_deg=lon, height_m=h, hdop=hdop, sats=sats,
        t0_utc=t0_utc, source=f"{path} ({kind})",
    )


def _number(text: str | None, path: Path, line: int, field: str, optional: bool) -> float:
    if text is None or text.strip() == "":
        if optional:
            return np.nan
        raise DataError(f"{path}: line {line}: missing {field}")
    try:
        return float(text)
    except ValueError:
        raise DataError(
            f"{path}: line {line}: {field}: expected a number, found {text!r}"
        ) from None


# ----------------------------------------------------------------------------- GPX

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
    t0 = first + timedelta(seconds=float(frac_s[0]))
    return (whole_s - whole_s[0]).astype(np.float64) + (frac_s - frac_s[0]), t0


def read_gpx(path: str | os.PathLike) -> GpsTrack:
    """All <trkpt> of all <trk>/<trkseg> (else <rtept>, else <wpt>) of a GPX 1.0/1.1 file.

    Only direct children of a point count (`ele`, `time`, `sat`, `hdop`), so
    vendor <extensions> cannot override them. Times: ISO-8601 with Z or an
    offset, any fractional digits; a time without zone is UTC (as GPX defines).
    """
    p, data = _read(path)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as err:
        raise DataError(f"{p}: line {err.position[0]}: not valid XML ({err}); "
                        "expected a GPX file") from None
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
            raise fail(i, "no <time>; GPS times are needed")
        stamps.append(child.text.strip())
    try:
        t_rel, t0_utc = _times_s(stamps)
    except ValueError as err:
        i = int(err.args[0])
        raise fail(i, f"<time>: expected ISO-8601 (e.g. 2012-10-31T15:11:13Z), "
                      f"found {stamps[i]!r}") from None
    bad = ~(np.isfinite(cols["lat"]) & np.isfinite(cols["lon"])
            & (np.abs(cols["lat"]) <= 90) & (np.abs(cols["lon"]) <= 180))
    step = np.nonzero(np.diff(t_rel) <= 0)[0]
    # Line numbers only for the fixes an error message names.
    line_no = np.zeros(n, dtype=np.int64)
    for i in ([int(np.argmax(bad))] if bad.any() else []) + [int(j) for j in step[:1]] + (
            [int(step[0]) + 1] if step.size else []):
        line_no[i] = _point_line(data, kind, i)
    return _finish(p, f"GPX <{kind}>", t_rel, cols["lat"], cols["lon"], cols["ele"],
                   cols["hdop"], cols["sat"], line_no, t0_utc)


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


@dataclass(frozen=True)
class NmeaStats:
    """What the NMEA reader skipped, so the caller can report it."""

    n_sentences: int  # non-blank lines
    n_bad: int  # bad checksum or malformed: skipped
    n_no_fix: int  # GGA quality 0 or RMC status V: dropped
    first_bad: str  # "line L: reason" of the first bad sentence, "" if none


def nmea_checksum(body: str) -> int:
    """XOR of the characters between '$' and '*' (NMEA 0183)."""
    return functools.reduce(operator.xor, body.encode("ascii", "replace"), 0)


def _tod_s(s: str) -> float:
    """hhmmss[.ss] -> seconds of the day."""
    if len(s) < 6 or not s[:6].isdigit():
        raise ValueError(f"time {s!r}")
    hh, mm, ss = int(s[:2]), int(s[2:4]), float(s[4:])
    if hh > 23 or mm > 59 or not 0 <= ss < 61:
        raise ValueError(f"time {s!r}")
    return hh * 3600.0 + mm * 60.0 + ss


def _latlon(value: str, hemi: str, deg_digits: int, pos: str, neg: str) -> float:
    """NMEA (d)ddmm.mmmm + hemisphere -> signed degrees."""
    if len(value) < deg_digits + 2 or hemi not in (pos, neg):
        raise ValueError(f"coordinate {value!r},{hemi!r}")
    deg = float(value[:deg_digits])
    minutes = float(value[deg_digits:])
    if not 0 <= minutes < 60:
        raise ValueError(f"minutes in {value!r}")
    v = deg + minutes / 60.0
    return -v if hemi == neg else v


def _tod_or_nan(s: str) -> float:
    try:
        return _tod_s(s)
    except ValueError:
        return np.nan


def _opt(s: str) -> float:
    return float(s) if s.strip() else np.nan


@dataclass
class _Rec:
    kind: str  # "GGA" | "RMC"
    line: int
    tod_s: float
    valid: bool
    lat: float = np.nan
    lon: float = np.nan
    alt_m: float = np.nan
    sep_m: float = np.nan
    sats: float = np.nan
    hdop: float = np.nan
    day: int | None = None  # proleptic ordinal of the RMC date


def _parse_sentence(f: list[str], line: int) -> _Rec | None:
    """Fields of a GGA/RMC sentence -> record; ValueError/IndexError when malformed."""
    kind = f[0][2:]
    if kind == "GGA":
        if len(f) < 10:
            raise ValueError(f"GGA has {len(f)} fields, expected at least 10")
        quality = int(f[6]) if f[6].strip() else 0
        if quality == 0:  # receivers send these before the first fix, often without a time
            return _Rec("GGA", line, _tod_or_nan(f[1]), False)
        tod = _tod_s(f[1])
        return _Rec(
            "GGA", line, tod, True,
            lat=_latlon(f[2], f[3], 2, "N", "S"), lon=_latlon(f[4], f[5], 3, "E", "W"),
            alt_m=_opt(f[9]), sep_m=_opt(f[11]) if len(f) > 11 else np.nan,
            sats=_opt(f[7]), hdop=_opt(f[8]),
        )
    if len(f) < 10:
        raise ValueError(f"RMC has {len(f)} fields, expected at least 10")
    if f[2] != "A":
        if f[2] != "V":
            raise ValueError(f"RMC status {f[2]!r}, expected A or V")
        return _Rec("RMC", line, _tod_or_nan(f[1]), False)
    tod = _tod_s(f[1])
    d = f[9]
    day = None
    if d.strip():
        if len(d) != 6 or not d.isdigit():
            raise ValueError(f"RMC date {d!r}, expected ddmmyy")
        yy = int(d[4:])
        day = date(1900 + yy if yy >= 80 else 2000 + yy, int(d[2:4]), int(d[:2])).toordinal()
    return _Rec("RMC", line, tod, True, lat=_latlon(f[3], f[4], 2, "N", "S"),
                lon=_latlon(f[5], f[6], 3, "E", "W"), day=day)


def _same_time(a: float, b: float) -> bool:
    return a == b or (a != a and b != b)  # two sentences without a time (no fix) pair up


def _assign_days(tod: np.ndarray, known: list[int | None]) -> tuple[np.ndarray, bool]:
    """Day number of every fix from the RMC dates, rolling over at midnight in between.

    A time of day more than 12 h earlier than the previous fix's is taken as the
    next day (a smaller step back is left for the monotonicity check to report).
    """
    n = tod.size
    day = np.zeros(n, dtype=np.int64)
    first = next((i for i, d in enumerate(known) if d is not None), None)
    start = 0 if first is None else first
    day[start] = 0 if first is None else known[first]
    for i in range(start + 1, n):
        if known[i] is not None:
            day[i] = known[i]
        else:
            day[i] = day[i - 1] + (1 if tod[i] < tod[i - 1] - 43200.0 else 0)
    for i in range(start - 1, -1, -1):
        day[i] = day[i + 1] - (1 if tod[i] > tod[i + 1] + 43200.0 else 0)
    return day, first is not None


def parse_nmea(path: str | os.PathLike) -> tuple[GpsTrack, NmeaStats]:
    """GGA/RMC fixes of an NMEA 0183 log and what was skipped (see `read_nmea`)."""
    p, data = _read(path)
    text = data.decode("ascii", "replace")
    recs: list[_Rec] = []
    n_sent = n_bad = 0
    first_bad = ""
    for ln, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        n_sent += 1
        reason = ""
        start = line.find("$")
        star = line.rfind("*")
        if start < 0:
            reason = "no '$' sentence start"
        elif star < start or len(line) - star != 3:
            reason = "no '*hh' checksum at the end"
        else:
            body = line[start + 1 : star]
            try:
                expected = int(line[star + 1 :], 16)
            except ValueError:
                expected = -1
            got = nmea_checksum(body)
            if got != expected:
                reason = f"checksum {line[star + 1:]!r}, computed {got:02X}"
            else:
                fields = body.split(",")
                if len(fields[0]) == 5 and fields[0][2:] in ("GGA", "RMC"):
                    try:
                        rec = _parse_sentence(fields, ln)
                        recs.append(rec)
                    except (ValueError, IndexError) as err:
                        reason = f"malformed {fields[0]}: {err}"
        if reason:
            n_bad += 1
            first_bad = first_bad or f"line {ln}: {reason}"
    if n_sent == 0:
        raise DataError(f"{p}: empty NMEA file; no GPS fixes found")
    if 2 * n_bad > n_sent:
        raise DataError(
            f"{p}: {n_bad} of {n_sent} NMEA sentences are malformed or fail their checksum "
            f"(first at {first_bad}); expected an NMEA 0183 log"
        )
    # Group the sentences of one epoch (same time of day, consecutive, one of each kind).
    epochs: list[dict[str, _Rec]] = []
    for r in recs:
        e = epochs[-1] if epochs else None
        if e is not None and r.kind not in e and _same_time(next(iter(e.values())).tod_s, r.tod_s):
            e[r.kind] = r
        else:
            epochs.append({r.kind: r})
    use_gga = any("GGA" in e and e["GGA"].valid for e in epochs)
    key = "GGA" if use_gga else "RMC"
    fixes: list[_Rec] = []
    known_day: list[int | None] = []
    n_no_fix = 0
    for e in epochs:
        main = e.get(key)
        rmc = e.get("RMC")
        if main is None:
            continue
        if not main.valid or (rmc is not None and not rmc.valid):
            n_no_fix += 1
            continue
        fixes.append(main)
        known_day.append(rmc.day if rmc is not None else None)
    stats = NmeaStats(n_sent, n_bad, n_no_fix, first_bad)
    if not fixes:
        raise DataError(f"{p}: no GPS fixes found: no valid GGA or RMC sentence "
                        f"({n_sent} sentences, {n_no_fix} without a fix, {n_bad} bad)")
    tod = np.array([f.tod_s for f in fixes])
    day, dated = _assign_days(tod, known_day)
    t_rel = (day - day[0]).astype(np.float64) * 86400.0 + (tod - tod[0])
    t0_utc = None
    if dated:
        t0_utc = datetime.fromordinal(int(day[0])).replace(tzinfo=UTC) + timedelta(
            seconds=float(tod[0]))
    alt = np.array([f.alt_m for f in fixes])
    sep = np.array([f.sep_m for f in fixes])
    h = alt + sep if use_gga and np.isfinite(sep).all() else alt
    kind = "NMEA GGA" if use_gga else "NMEA RMC"
    if use_gga and np.isfinite(sep).all():
        kind += ", ellipsoidal height"
    track = _finish(
        p, kind, t_rel, np.array([f.lat for f in fixes]), np.array([f.lon for f in fixes]), h,
        np.array([f.hdop for f in fixes]), np.array([f.sats for f in fixes]),
        np.array([f.line for f in fixes], dtype=np.int64), t0_utc,
    )
    return track, stats


def read_nmea(path: str | os.PathLike) -> GpsTrack:
    """NMEA 0183 log: GGA fixes (RMC supplies the date), or RMC alone when there is no GGA.

    Any talker (GP, GN, GL, GA, ...). Sentences with a bad checksum or malformed
    fields are skipped and reported as a GpsDataWarning; more than half bad is a
    DataError. Fixes with GGA quality 0 or RMC status V are dropped. Without any
    dated RMC the times are relative only (t0_utc None).
    """
    track, stats = parse_nmea(path)
    if stats.n_bad:
        warnings.warn(
            f"{path}: skipped {stats.n_bad} of {stats.n_sentences} NMEA sentences "
            f"(bad checksum or malformed; first at {stats.first_bad})",
            GpsDataWarning, stacklevel=2,
        )
    return track


# ----------------------------------------------------------------------------- CSV

_CSV_NAMES = {
    "t": ("t", "t_s", "time", "time_s", "timestamp", "stamp"),
    "lat": ("lat", "lat_deg", "latitude"),
    "lon": ("lon", "lon_deg", "lng", "long", "longitude"),
    "h": ("h", "h_m", "height", "height_m", "alt", "alt_m", "altitude", "ele", "elevation"),
    "hdop": ("hdop",),
    "sats": ("sats", "sat", "satellites", "num_sats", "nsat"),
}
_CSV_ALIAS = {alias: key for key, names in _CSV_NAMES.items() for alias in names}


def read_gps_csv(path: str | os.PathLike) -> GpsTrack:
    """CSV `t,lat,lon,h` (seconds, any origin; degrees; metres); optional header.

    A header (first data line that is not all numbers) names the columns, which
    may then be in any order and may add `hdop` and `sats`; unknown columns are
    ignored. Lines starting with `#` and blank lines are skipped.
    """
    p, data = _read(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise DataError(f"{p}: line {line}: not UTF-8 text") from None
    rows: list[tuple[int, list[str]]] = [
        (i, [c.strip() for c in s.split(",")])
        for i, s in enumerate(text.splitlines(), start=1)
        if s.strip() and not s.lstrip().startswith("#")
    ]
    if not rows:
        raise DataError(f"{p}: no GPS fixes found (empty CSV)")
    cols = {"t": 0, "lat": 1, "lon": 2, "h": 3}
    names = ["t", "lat", "lon", "h"]
    ncols = 4
    first_ln, first = rows[0]
    if not _all_numbers(first):
        cols, names = {}, []
        for j, name in enumerate(first):
            key = _CSV_ALIAS.get(name.lower())
            names.append(key or name)
            if key is not None and key not in cols:
                cols[key] = j
        missing = [k for k in ("t", "lat", "lon", "h") if k not in cols]
        if missing:
            raise DataError(f"{p}: line {first_ln}: header {','.join(first)!r} lacks column(s) "
                            f"{', '.join(missing)}; expected t,lat,lon,h[,hdop,sats]")
        ncols = len(first)
        rows = rows[1:]
    n = len(rows)
    out = {k: np.full(n, np.nan) for k in _CSV_NAMES}
    line_no = np.empty(n, dtype=np.int64)
    for i, (ln, fields) in enumerate(rows):
        line_no[i] = ln
        if len(fields) != ncols:
            raise DataError(f"{p}: line {ln}: expected {ncols} comma-separated fields "
                            f"({','.join(names)}), found {len(fields)}")
        for key, j in cols.items():
            s = fields[j]
            if s == "" and key in ("hdop", "sats"):
                continue
            try:
                out[key][i] = float(s)
            except ValueError:
                raise DataError(f"{p}: line {ln}, field {j + 1} ({key}): expected a number, "
                                f"found {s!r}") from None
    bad_t = ~np.isfinite(out["t"])
    if bad_t.any():
        raise DataError(f"{p}: line {int(line_no[int(np.argmax(bad_t))])}: time is not finite")
    return _finish(p, "CSV", out["t"], out["lat"], out["lon"], out["h"], out["hdop"],
                   out["sats"], line_no, None)


def _all_numbers(fields: list[str]) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------- any


def detect_gps_format(path: str | os.PathLike) -> GpsFormat:
    """Format from the file extension, else from the first non-blank character."""
    p = Path(path)
    ext = _EXTENSIONS.get(p.suffix.lower())
    if ext is not None:
        return ext  # type: ignore[return-value]
    if not p.is_file():
        raise DataError(f"{p}: GPS file not found")
    with open(p, "rb") as fh:
        head = fh.read(4096)
    if head.startswith(_BOM):
        head = head[len(_BOM):]
    head = head.lstrip()
    if head.startswith(b"<"):
        return "gpx"
    if head.startswith(b"$"):
        return "nmea"
    return "csv"


def read_gps(path: str | os.PathLike, fmt: GpsFormat | None = None) -> GpsTrack:
    """Read a GPS log as GpsTrack; `fmt=None` detects gpx/nmea/csv (extension, then content)."""
    if fmt is not None and fmt not in GPS_FORMATS:
        raise ConfigError(f"GPS format must be one of {', '.join(GPS_FORMATS)} or None "
                          f"(detect), got {fmt!r}")
    fmt = fmt or detect_gps_format(path)
    if fmt == "gpx":
        return read_gpx(path)
    if fmt == "nmea":
        return read_nmea(path)
    return read_gps_csv(path)
