"""NMEA 0183 logs as receivers write them: GGA fixes (RMC/ZDA supply the date), or RMC alone.

The bytes are framed by `stream.scan`, so `#` comments, blank lines, binary frames
(UBX, SiRF) and cut-off sentences between the sentences are skipped, and every
sentence keeps its line number for the messages. Then, per sentence:
- a failing checksum drops the sentence; a sentence without a checksum is accepted
  (one warning counts them) unless it is cut off (no line end after it);
- GGA quality 1-5 is a fix; 0 is none, 6 (estimated/dead reckoning), 7 (manual) and
  8 (simulator) are not GNSS fixes and are dropped with a warning; RMC status A is
  a fix, V is none.
The GGA/RMC/ZDA sentences of one time of day (consecutive) are one epoch: several
talkers (GPGGA + GLGGA, GNRMC + GPRMC, ...) give one fix, the combined GN solution
when it is there, else the best: GGA quality (RTK fixed > float > DGPS > PPS > GPS),
then most satellites, then lowest HDOP. A GGA log takes its fixes from GGA (an epoch
with only an RMC fix has no height: dropped with a warning; a GGA fix whose epoch's
RMC says V is dropped with a warning); a log with fewer than two GGA fixes is read
from RMC. Fixes out of time order are handled by `common.drop_disorder`. A log is
refused only when fewer than two usable fixes remain, saying why for each class.

Why geovo decodes GGA/RMC/ZDA fields itself and not with pynmeagps (measured on this
machine, pynmeagps 1.1.8, the same GGA sentence parsed 2000 times, other helpers'
jobs running beside): NMEAReader.parse took 0.75 ms per sentence (pynmea2 0.10 ms),
so a 1-hour 1 Hz log (3600 GGA + 3600 RMC) would take about 5 s; geovo's decoder reads
it in well under a second (benchmarks/bench_gps_logs.py). pynmeagps also turns a
garbled field into an empty one without a word (time "12x926.00" -> ""), where
geovo names the line and the field. pynmea2 is the independent reference in the
tests (tests/test_gps_logs_real.py): geovo's fixes equal its fixes on the real logs.
"""

from __future__ import annotations

import functools
import operator
import os
import warnings
from collections import Counter
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np

from geovo.errors import DataError
from geovo.io.gps.common import GpsDataWarning, _finish, drop_disorder, too_few_fixes
from geovo.io.gps.stream import Frame, LineIndex, scan
from geovo.io.text import strip_bom, to_utf8_bytes
from geovo.types import GpsTrack

GGA_FIX = (1, 2, 3, 4, 5)  # GPS, DGPS, PPS, RTK fixed, RTK float
_GGA_RANK = {4: 5, 5: 4, 2: 3, 3: 2, 1: 1}
_GGA_NOT_GNSS = {6: "estimated (dead reckoning)", 7: "manual input", 8: "simulator"}


@dataclass(frozen=True)
class NmeaStats:
    """What the NMEA reader found and skipped, so the caller can report it."""

    n_sentences: int  # NMEA sentences framed in the file
    n_bad: int  # failed checksum, cut off or malformed GGA/RMC/ZDA: skipped
    n_no_fix: int  # epochs (or time-less sentences) of the fix class without a fix
    first_bad: str  # "line L: reason" of the first bad sentence, "" if none
    n_no_checksum: int = 0  # accepted without a checksum
    n_dropped: int = 0  # fixes dropped with a warning (see `warnings`)
    fix_lines: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    warnings: tuple[str, ...] = ()
    n_ubx_frames: int = 0  # binary UBX frames between the sentences (not read here)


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
    if not 0 <= minutes < 60 or not value[:deg_digits].isdigit():
        raise ValueError(f"minutes in {value!r}")
    v = deg + minutes / 60.0
    return -v if hemi == neg else v


def _tod_or_nan(s: str) -> float:
    try:
        return _tod_s(s)
    except ValueError:
        return np.nan


def _opt(s: str) -> float:
    v = float(s) if s.strip() else np.nan
    if np.isinf(v):
        raise ValueError(f"number {s!r}")
    return v


@dataclass
class _Rec:
    kind: str  # "GGA" | "RMC" | "ZDA"
    talker: str
    line: int
    tod_s: float
    valid: bool
    quality: int = 0  # GGA fix quality
    lat: float = np.nan
    lon: float = np.nan
    alt_m: float = np.nan
    sep_m: float = np.nan
    sats: float = np.nan
    hdop: float = np.nan
    day: int | None = None  # proleptic ordinal of the RMC/ZDA date


def _date_ordinal(dd: int, mm: int, yyyy: int) -> int:
    return date(yyyy, mm, dd).toordinal()


def _parse_sentence(f: list[str], line: int) -> _Rec:
    """Fields of a GGA/RMC/ZDA sentence -> record; ValueError/IndexError when malformed."""
    talker, kind = f[0][:2], f[0][2:]
    if kind == "GGA":
        if len(f) < 10:
            raise ValueError(f"GGA has {len(f)} fields, expected at least 10")
        quality = int(f[6]) if f[6].strip() else 0
        if quality not in GGA_FIX:  # receivers send these before the first fix, often timeless
            if not 0 <= quality <= 8:
                raise ValueError(f"GGA quality {f[6]!r}, expected 0-8")
            return _Rec("GGA", talker, line, _tod_or_nan(f[1]), False, quality)
        tod = _tod_s(f[1])
        return _Rec(
            "GGA", talker, line, tod, True, quality,
            lat=_latlon(f[2], f[3], 2, "N", "S"), lon=_latlon(f[4], f[5], 3, "E", "W"),
            alt_m=_opt(f[9]), sep_m=_opt(f[11]) if len(f) > 11 else np.nan,
            sats=_opt(f[7]), hdop=_opt(f[8]),
        )
    if kind == "ZDA":
        if len(f) < 5:
            raise ValueError(f"ZDA has {len(f)} fields, expected at least 5")
        if not f[1].strip():
            return _Rec("ZDA", talker, line, np.nan, False)
        day = _date_ordinal(int(f[2]), int(f[3]), int(f[4]))
        return _Rec("ZDA", talker, line, _tod_s(f[1]), True, day=day)
    if len(f) < 10:
        raise ValueError(f"RMC has {len(f)} fields, expected at least 10")
    if f[2] != "A":
        if f[2] not in ("V", ""):
            raise ValueError(f"RMC status {f[2]!r}, expected A or V")
        return _Rec("RMC", talker, line, _tod_or_nan(f[1]), False)
    tod = _tod_s(f[1])
    d = f[9]
    day = None
    if d.strip():
        if len(d) != 6 or not d.isdigit():
            raise ValueError(f"RMC date {d!r}, expected ddmmyy")
        yy = int(d[4:])
        day = _date_ordinal(int(d[:2]), int(d[2:4]), 1900 + yy if yy >= 80 else 2000 + yy)
    return _Rec("RMC", talker, line, tod, True, lat=_latlon(f[3], f[4], 2, "N", "S"),
                lon=_latlon(f[5], f[6], 3, "E", "W"), day=day)


def _assign_days(tod: np.ndarray, known: list[int | None]) -> tuple[np.ndarray, bool]:
    """Day number of every fix from the RMC/ZDA dates, rolling over at midnight in between.

    A time of day more than 12 h earlier than the previous fix's is taken as the
    next day (a smaller step back is left for `drop_disorder`).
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


def _elapsed_s(day: np.ndarray, tod: np.ndarray) -> np.ndarray:
    """Seconds since day[0]'s midnight, counting leap seconds: a fix at 23:59:60 (time of
    day 86400) is one second before the next 00:00:00, so every later day moves on by one
    second per leap second before it."""
    leap_days = np.unique(day[tod >= 86400.0])
    leaps = np.searchsorted(leap_days, day, side="left")
    return (day - day[0]).astype(np.float64) * 86400.0 + tod + leaps


def read_stream_bytes(path: str | os.PathLike) -> tuple[Path, bytes]:
    """A receiver log's bytes for framing: UTF-16 (with its BOM) as UTF-8, a UTF-8 BOM
    removed, CR-only line ends as '\\n'; otherwise the bytes as they are (the scanner
    takes CR LF as a line end, and CR bytes may belong to binary frames)."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: GPS file not found")
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise DataError(f"{p}: cannot read GPS file: {err.strerror or err}") from None
    body, enc = strip_bom(raw)
    if enc != "utf-8":
        return p, to_utf8_bytes(raw, p, "GPS log")
    # A lone CR is a line end only in a file without LF (old Mac text); in a log with binary
    # frames it is a byte of a frame, and counting it would shift the line numbers.
    if b"\n" not in body:
        return p, body.replace(b"\r", b"\n")
    return p, body


class _Sentences:
    """The GGA/RMC/ZDA records of a framed stream and the counts of what was skipped."""

    def __init__(self, data: bytes, frames: list[Frame], lines: LineIndex) -> None:
        self.recs: list[_Rec] = []
        self.n_sentences = 0
        self.n_no_checksum = 0
        self.first_no_checksum = 0
        self.bad: Counter[str] = Counter()  # "checksum" | "cut off" | "malformed GGA" ...
        self.first_bad = ""
        self.n_ubx = 0
        starts = [fr.start for fr in frames if fr.kind == "nmea"]
        line_no = lines.lines(starts).tolist() if starts else []
        # running XOR of all bytes: a sentence's checksum is two look-ups, not a loop
        self._xor = np.bitwise_xor.accumulate(np.frombuffer(data, dtype=np.uint8)).tobytes()
        k = 0
        for fr in frames:
            if fr.kind != "nmea":
                self.n_ubx += 1
                continue
            ln = line_no[k]
            k += 1
            self._sentence(data[fr.start : fr.end].decode("ascii").rstrip(), fr.line_end, ln,
                           fr.start)

    def _skip(self, what: str, ln: int, reason: str) -> None:
        self.bad[what] += 1
        self.first_bad = self.first_bad or f"line {ln}: {reason}"

    def _sentence(self, s: str, line_end: bool, ln: int, start: int) -> None:
        if len(s) < 2:
            return  # a lone '$' (junk)
        self.n_sentences += 1
        star = s.rfind("*")
        if star >= 0 and len(s) - star == 3:
            body = s[1:star]
            try:
                expected = int(s[star + 1 :], 16)
            except ValueError:
                expected = -1
            got = self._xor[start + star - 1] ^ self._xor[start]  # == nmea_checksum(body)
            if got != expected:
                self._skip("checksum", ln, f"checksum {s[star + 1:]!r}, computed {got:02X}")
                return
        elif star >= 0 or not line_end:
            self._skip("cut off", ln, "sentence cut off (no '*hh' checksum at its end)")
            return
        else:
            body = s[1:]
            self.n_no_checksum += 1
            self.first_no_checksum = self.first_no_checksum or ln
        fields = body.split(",")
        head = fields[0]
        if len(head) == 5 and head[2:] in ("GGA", "RMC", "ZDA") and head[0] != "P":
            try:
                self.recs.append(_parse_sentence(fields, ln))
            except (ValueError, IndexError, OverflowError) as err:
                self._skip(f"malformed {head[2:]}", ln, f"malformed {head}: {err}")


def _best_gga(ggas: list[_Rec]) -> _Rec:
    gn = [g for g in ggas if g.talker == "GN"]
    if gn:
        ggas = gn
    return max(ggas, key=lambda g: (_GGA_RANK[g.quality], -1 if g.sats != g.sats else g.sats,
                                    -(np.inf if g.hdop != g.hdop else g.hdop)))


def _epochs(recs: list[_Rec]) -> list[list[_Rec]]:
    """Consecutive timed records of one time of day (time-less ones carry no fix)."""
    out: list[list[_Rec]] = []
    for r in recs:
        if r.tod_s != r.tod_s:
            continue
        if out and out[-1][0].tod_s == r.tod_s:
            out[-1].append(r)
        else:
            out.append([r])
    return out


def parse_nmea(path: str | os.PathLike) -> tuple[GpsTrack, NmeaStats]:
    """Fixes of an NMEA 0183 log and what was skipped (module docstring); no warnings issued."""
    p, data = read_stream_bytes(path)
    frames, _ = scan(data)
    lines = LineIndex(data)
    s = _Sentences(data, frames, lines)
    return _build(p, s)


def _build(p: Path, s: _Sentences) -> tuple[GpsTrack, NmeaStats]:
    notes: list[str] = []
    if s.n_no_checksum:
        notes.append(f"{p}: {s.n_no_checksum} NMEA sentences have no checksum (first at line "
                     f"{s.first_no_checksum}); read unchecked")
    n_bad = sum(s.bad.values())
    if n_bad:
        what = ", ".join(f"{n} {k.replace('checksum', 'failed checksum')}"
                         for k, n in sorted(s.bad.items()))
        notes.append(f"{p}: skipped {n_bad} of {s.n_sentences} NMEA sentences ({what}; first "
                     f"at {s.first_bad})")
    epochs = _epochs(s.recs)
    n_gga_epochs = sum(any(r.kind == "GGA" and r.valid for r in e) for e in epochs)
    use_gga = n_gga_epochs >= 2
    key = "GGA" if use_gga else "RMC"
    fixes: list[_Rec] = []
    fix_epoch: list[int] = []
    epoch_day: list[int | None] = []  # the date every epoch's RMC/ZDA gives
    not_gnss: Counter[int] = Counter()
    no_fix = vetoed = rmc_only = 0
    for e in epochs:
        day = next((r.day for r in e if r.valid and r.day is not None and r.kind == "RMC"),
                   None)
        if day is None:
            day = next((r.day for r in e if r.valid and r.kind == "ZDA"), None)
        epoch_day.append(day)
        mains = [r for r in e if r.kind == key]
        rmcs = [r for r in e if r.kind == "RMC"]
        valid = [r for r in mains if r.valid]
        if not valid:
            if not mains:
                if use_gga and any(r.valid for r in rmcs):
                    rmc_only += 1
                continue
            q = [r.quality for r in mains if r.quality in _GGA_NOT_GNSS]
            if q:
                not_gnss[max(q)] += 1
            else:
                no_fix += 1
            continue
        if use_gga and rmcs and not any(r.valid for r in rmcs):
            vetoed += 1
            continue
        main = _best_gga(valid) if use_gga else next(
            (r for r in valid if r.talker == "GN"), valid[0])
        fixes.append(main)
        fix_epoch.append(len(epoch_day) - 1)
    no_fix += sum(1 for r in s.recs if r.kind == key and r.tod_s != r.tod_s and not r.valid)
    dropped = [f"{n} with GGA quality {q} ({_GGA_NOT_GNSS[q]})" for q, n in sorted(
        not_gnss.items())]
    if vetoed:
        dropped.append(f"{vetoed} GGA fixes whose epoch's RMC says status V (no valid fix)")
    if rmc_only:
        dropped.append(f"{rmc_only} with an RMC fix but no GGA fix (no height)")
    n_dropped = sum(not_gnss.values()) + vetoed + rmc_only
    if n_dropped:
        notes.append(f"{p}: dropped {n_dropped} fixes of epochs that are not GNSS fixes: "
                     + ", ".join(dropped))
    track = None
    line_no = np.array([f.line for f in fixes], dtype=np.int64)
    if fixes:
        tod = np.array([f.tod_s for f in fixes])
        # days over all epochs, so a date in an epoch without a fix dates its neighbours
        all_day, dated = _assign_days(np.array([e[0].tod_s for e in epochs]), epoch_day)
        day = all_day[np.array(fix_epoch, dtype=np.int64)]
        t_abs = _elapsed_s(day, tod)
        keep, order_notes = drop_disorder(p, t_abs, lambda i: int(line_no[i]))
        notes += order_notes
        n_dropped += int((~keep).sum())
        if keep.sum() >= 2:
            fixes = [f for f, k in zip(fixes, keep, strict=True) if k]
            tod, day, line_no = tod[keep], day[keep], line_no[keep]
            t_rel = _elapsed_s(day, tod) - _elapsed_s(day, tod)[0]
            t0_utc = None
            if dated:
                t0_utc = datetime.fromordinal(int(day[0])).replace(tzinfo=UTC) + timedelta(
                    seconds=float(tod[0]))
            alt = np.array([f.alt_m for f in fixes])
            sep = np.array([f.sep_m for f in fixes])
            ellipsoidal = use_gga and bool(np.isfinite(sep).all())
            kind = f"NMEA {key}" + (", ellipsoidal height" if ellipsoidal else "")
            track = _finish(
                p, kind, t_rel, np.array([f.lat for f in fixes]),
                np.array([f.lon for f in fixes]), alt + sep if ellipsoidal else alt,
                np.array([f.hdop for f in fixes]), np.array([f.sats for f in fixes]),
                line_no, t0_utc,
            )
    if track is None:
        if s.n_sentences == 0:
            raise DataError(f"{p}: no NMEA sentences found (no '$..GGA'/'$..RMC' lines); "
                            "expected an NMEA 0183 log")
        raise too_few_fixes(p, len(fixes) if not fixes else int(keep.sum()),
                            _reasons(s, notes))
    stats = NmeaStats(s.n_sentences, n_bad, no_fix + vetoed, s.first_bad, s.n_no_checksum,
                      n_dropped, line_no, tuple(notes), s.n_ubx)
    return track, stats


def _reasons(s: _Sentences, notes: list[str]) -> list[str]:
    """Per sentence class, why its sentences gave no fix (for the refusal)."""
    out = []
    for kind in ("GGA", "RMC"):
        recs = [r for r in s.recs if r.kind == kind]
        parts: Counter[str] = Counter()
        for r in recs:
            if r.valid:
                parts["with a fix"] += 1
            elif kind == "GGA":
                parts[f"quality {r.quality}" + (" (no fix)" if r.quality == 0 else
                                                f" ({_GGA_NOT_GNSS[r.quality]})")] += 1
            else:
                parts["status V (no fix)"] += 1
        if s.bad[f"malformed {kind}"]:
            parts["malformed"] += s.bad[f"malformed {kind}"]
        if parts:
            out.append(f"{sum(parts.values())} {kind}: " + ", ".join(
                f"{n} {k}" for k, n in parts.most_common()))
        else:
            out.append(f"no {kind}")
    if s.bad["checksum"]:
        n = s.bad["checksum"]
        out.append(f"{n} sentence{'s' if n > 1 else ''} failed the checksum")
    if s.bad["cut off"]:
        n = s.bad["cut off"]
        out.append(f"{n} sentence{'s' if n > 1 else ''} cut off")
    out += [n.split(": ", 1)[1] for n in notes if ": dropped " in n]
    return out


def warn_all(messages, stacklevel: int = 3) -> None:
    for msg in messages:
        warnings.warn(msg, GpsDataWarning, stacklevel=stacklevel)


def read_nmea(path: str | os.PathLike) -> GpsTrack:
    """NMEA 0183 log: GGA fixes (RMC/ZDA supply the date), or RMC when there is no GGA.

    Any talker (GP, GN, GL, GA, GB, BD, ...). What was skipped or dropped is reported
    as GpsDataWarnings (module docstring). Without any dated RMC/ZDA the times are
    relative only (t0_utc None).
    """
    track, stats = parse_nmea(path)
    warn_all(stats.warnings)
    return track
