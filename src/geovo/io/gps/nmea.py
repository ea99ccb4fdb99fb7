"""NMEA 0183 logs: GGA fixes (RMC supplies the date), or RMC alone when there is no GGA."""

from __future__ import annotations

import functools
import operator
import os
import warnings
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

import numpy as np

from geovo.errors import DataError
from geovo.io.gps.common import GpsDataWarning, _finish, _read
from geovo.types import GpsTrack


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


