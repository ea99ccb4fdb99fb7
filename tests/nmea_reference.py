"""pynmea2 as the independent reference for geovo's NMEA reader on real logs (issue 19).

Framing, the reference's own: a log is split into lines at '\\n'; lines starting with
'#' are comments; every line is cut at each '$' (a cut-off sentence followed by
another on one line). Each piece goes to `pynmea2.parse(piece, check=False)`, which
verifies a checksum when there is one and accepts a sentence without.

A valid fix (the definition the acceptance uses): a GGA whose `gps_qual` is 1-5 (GPS,
DGPS, PPS, RTK fixed, RTK float: 0 is no fix, 6 estimated, 7 manual, 8 simulator are not
GNSS fixes) with a `timestamp`, or an RMC with status 'A' and a `timestamp`, whose
latitude and longitude pynmea2 can compute. Fixes of consecutive lines with the
same time of day are one epoch (several talkers).

`compare(path)` reads the log with geovo (NMEA reader) and matches each geovo fix
to the reference fixes on the line geovo names for it.
"""

from __future__ import annotations

import re
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pynmea2

from geovo.errors import DataError

# 1 mm on the Earth's surface in degrees of latitude (1 deg = 111.2 km), the acceptance's
# position tolerance; longitude degrees are shorter, so this is conservative for them.
MM_DEG = 1e-3 / 111_195.0
TIME_TOL_S = 1e-3


@dataclass(frozen=True)
class RefFix:
    line: int
    kind: str  # "GGA" | "RMC"
    tod_s: float
    lat: float
    lon: float


def reference_fixes(path: Path) -> list[RefFix]:
    out: list[RefFix] = []
    for ln, raw in enumerate(path.read_bytes().split(b"\n"), start=1):
        text = raw.decode("latin-1").strip()
        if not text or text.startswith("#"):
            continue
        for piece in text.split("$")[1:]:
            try:
                msg = pynmea2.parse("$" + piece.strip(), check=False)
            except (pynmea2.ParseError, ValueError, TypeError, AttributeError):
                continue
            kind = getattr(msg, "sentence_type", "")
            if kind == "GGA":
                try:
                    ok = int(msg.gps_qual or 0) in (1, 2, 3, 4, 5)
                except (TypeError, ValueError):
                    ok = False
            elif kind == "RMC":
                ok = msg.status == "A"
            else:
                continue
            ts = getattr(msg, "timestamp", None)
            if not ok or ts is None or not hasattr(ts, "hour"):
                continue
            try:
                lat, lon = float(msg.latitude), float(msg.longitude)
            except (TypeError, ValueError, AttributeError):
                continue
            if not lat and not lon and not msg.lat:
                continue
            tod = ts.hour * 3600 + ts.minute * 60 + ts.second + ts.microsecond * 1e-6
            out.append(RefFix(ln, kind, tod, lat, lon))
    return out


def epochs(fixes: list[RefFix], kind: str) -> int:
    """Number of epochs (consecutive equal times of day) of one class's valid fixes."""
    n, last = 0, None
    for f in fixes:
        if f.kind != kind:
            continue
        if f.tod_s != last:
            n += 1
            last = f.tod_s
    return n


@dataclass
class Comparison:
    name: str
    n_ref: int  # reference epochs of the class geovo used (or the larger class if refused)
    n_ref_gga: int
    n_ref_rmc: int
    n_geovo: int = 0
    kind: str = ""
    refused: str = ""
    warnings: list[str] = field(default_factory=list)
    n_dropped_warned: int = 0  # fixes/sentences geovo says it dropped or skipped
    mismatches: list[str] = field(default_factory=list)
    parse_s: float = 0.0


_DROPPED = re.compile(r"(?:dropped|skipped) (\d+) ")


def compare(path: Path) -> Comparison:
    from geovo.io.gps import parse_nmea

    ref = reference_fixes(path)
    n_gga, n_rmc = epochs(ref, "GGA"), epochs(ref, "RMC")
    c = Comparison(path.name, max(n_gga, n_rmc), n_gga, n_rmc)
    t = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            track, stats = parse_nmea(path)
    except DataError as err:
        c.parse_s = time.perf_counter() - t
        c.refused = str(err)
        return c
    c.parse_s = time.perf_counter() - t
    c.warnings = [w.replace(f"{path}: ", "") for w in stats.warnings]
    c.n_dropped_warned = sum(int(m.group(1)) for w in c.warnings for m in _DROPPED.finditer(w))
    c.kind = "GGA" if "NMEA GGA" in track.source else "RMC"
    c.n_ref = n_gga if c.kind == "GGA" else n_rmc
    c.n_geovo = len(track)
    by_line: dict[int, list[RefFix]] = {}
    for f in ref:
        if f.kind == c.kind:
            by_line.setdefault(f.line, []).append(f)
    tod0 = None
    for i, ln in enumerate(stats.fix_lines.tolist()):
        cands = [f for f in by_line.get(ln, [])
                 if abs(f.lat - track.lat_deg[i]) <= MM_DEG
                 and abs(f.lon - track.lon_deg[i]) <= MM_DEG]
        if not cands:
            c.mismatches.append(f"fix {i} (line {ln}): no pynmea2 {c.kind} fix at "
                                f"{track.lat_deg[i]:.9f}, {track.lon_deg[i]:.9f}")
            continue
        tod = cands[0].tod_s
        if tod0 is None:
            tod0 = tod
            if track.t0_utc is not None:
                t0 = track.t0_utc
                t0_tod = t0.hour * 3600 + t0.minute * 60 + t0.second + t0.microsecond * 1e-6
                if abs(t0_tod - tod) > TIME_TOL_S:
                    c.mismatches.append(f"t0_utc {t0} is not the first fix's time {tod} s")
        dt = (track.t_s[i] - (tod - tod0)) % 86400.0
        if min(dt, 86400.0 - dt) > TIME_TOL_S:
            c.mismatches.append(f"fix {i} (line {ln}): t_s {track.t_s[i]} vs pynmea2 "
                                f"{tod - tod0} s after the first")
    return c
