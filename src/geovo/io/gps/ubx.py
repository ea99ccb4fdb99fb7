"""u-blox UBX logs (binary, often mixed with NMEA): NAV-PVT fixes, refined by NAV-HPPOSLLH.

NAV-PVT (class 0x01, id 0x07) is one navigation epoch: a fix when fixType is 2 (2-D),
3 (3-D) or 4 (GNSS + dead reckoning) and the gnssFixOK flag is set, and the
position is not flagged invalid (flags3 invalidLlh). lat/lon in 1e-7 deg, height
above the ellipsoid (the WGS84 height the `enu` frame expects; hMSL is not used),
numSV -> sats, hAcc (mm) -> `accuracy_m` (horizontal 1-sigma, m; vAcc has no place
in a GpsTrack). HDOP stays NaN: NAV-PVT gives pDOP only, a different quantity.
NAV-HPPOSLLH (0x01 0x14) of the same iTOW, when valid, replaces lat/lon/height
(+ the 1e-9 deg and 0.1 mm high-precision parts) and hAcc (0.1 mm).

Time: the fixes are ordered and spaced by iTOW (GPS time of week, ms; a week
rollover adds 604800 s), the navigation epoch every NAV message of one solution
shares. The absolute time t0_utc comes from the UTC fields (+ nano) of the first
fix with validDate and validTime, else from GPS week + iTOW - leap seconds when a
NAV-TIMEGPS with weekValid and leapSValid was seen, else it is unknown (None).

A stream with fewer than two usable NAV-PVT fixes but NMEA fixes in it (u-blox
receivers log both) is read from its NMEA sentences instead, with a warning; the
track's `format` then says "nmea".

Why geovo decodes the three NAV payloads with `struct` and not with pyubx2
(measured on this machine, pyubx2 1.4.0, other helpers' jobs running beside):
UBXReader.parse took 2.2 ms per NAV-PVT frame, so a 1-hour 1 Hz log would take
about 8 s (16 s with NAV-HPPOSLLH). The tests build their UBX fixtures with
pyubx2's UBXMessage and check the fields against pyubx2's own parse.
"""

from __future__ import annotations

import dataclasses
import os
import struct
from collections import Counter
from datetime import UTC, datetime, timedelta

import numpy as np

from geovo.io.gps.common import _finish, drop_disorder, too_few_fixes
from geovo.io.gps.stream import LineIndex, scan
from geovo.types import GpsTrack

NAV_PVT = (0x01, 0x07)
NAV_HPPOSLLH = (0x01, 0x14)
NAV_TIMEGPS = (0x01, 0x20)
FIX_TYPES = (2, 3, 4)
_FIX_NAMES = {0: "no fix", 1: "dead reckoning only", 5: "time only"}
_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
_WEEK_S = 604800.0
_PVT = struct.Struct("<IHBBBBBBIiBBBBiiiiII")  # iTOW .. vAcc (48 bytes)
_HPPOS = struct.Struct("<BHBIiiiibbbbII")  # 36 bytes
_TIMEGPS = struct.Struct("<IihbBI")  # 16 bytes


@dataclasses.dataclass
class _Fix:
    itow_ms: int
    offset: int
    lat: float
    lon: float
    h_m: float
    sats: float
    acc_m: float
    utc: datetime | None


def read_ubx(path: str | os.PathLike) -> GpsTrack:
    """The NAV-PVT fixes of a UBX (or mixed UBX + NMEA) log as a GpsTrack (module docstring)."""
    from geovo.io.gps.nmea import _build, _Sentences, read_stream_bytes, warn_all

    p, data = read_stream_bytes(path)
    frames, _ = scan(data)
    lines = LineIndex(data)
    fixes: list[_Fix] = []
    hp: dict[int, tuple[float, float, float, float]] = {}
    week_leap: tuple[int, int, int] | None = None  # (iTOW ms, week, leap s) of a TIMEGPS
    skipped: Counter[str] = Counter()
    n_pvt = n_nmea = 0
    for fr in frames:
        if fr.kind != "ubx":
            n_nmea += 1
            continue
        cls, mid = data[fr.start + 2], data[fr.start + 3]
        payload = data[fr.start + 6 : fr.end - 2]
        if (cls, mid) == NAV_PVT:
            n_pvt += 1
            if len(payload) < 84:
                skipped[f"NAV-PVT of {len(payload)} bytes (expected 84 or 92)"] += 1
                continue
            (itow, year, month, day, hour, minute, sec, valid, _tacc, nano, fix_type, flags,
             _flags2, num_sv, lon, lat, height, _hmsl, hacc, _vacc) = _PVT.unpack_from(payload)
            invalid_llh = len(payload) >= 80 and payload[78] & 1
            if fix_type not in FIX_TYPES:
                skipped[f"fixType {fix_type} ({_FIX_NAMES.get(fix_type, 'unknown')})"] += 1
                continue
            if not flags & 1:
                skipped["fixType 2-4 without the gnssFixOK flag"] += 1
                continue
            if invalid_llh:
                skipped["flagged invalidLlh"] += 1
                continue
            utc = None
            if valid & 0b11 == 0b11:
                try:
                    utc = datetime(year, month, day, hour, minute, min(sec, 59),
                                   tzinfo=UTC) + timedelta(seconds=sec - min(sec, 59),
                                                           microseconds=nano / 1000.0)
                except ValueError:
                    utc = None
            fixes.append(_Fix(itow, fr.start, lat * 1e-7, lon * 1e-7, height * 1e-3,
                              float(num_sv), hacc * 1e-3, utc))
        elif (cls, mid) == NAV_HPPOSLLH and len(payload) >= 36:
            (_ver, _r, flags, itow, lon, lat, height, _hmsl, lon_hp, lat_hp, h_hp, _hmsl_hp,
             hacc, _vacc) = _HPPOS.unpack_from(payload)
            if not flags & 1:
                hp[itow] = (lat * 1e-7 + lat_hp * 1e-9, lon * 1e-7 + lon_hp * 1e-9,
                            height * 1e-3 + h_hp * 1e-4, hacc * 1e-4)
        elif (cls, mid) == NAV_TIMEGPS and len(payload) >= 16:
            itow, _ftow, week, leap, valid, _tacc = _TIMEGPS.unpack_from(payload)
            if valid & 0b110 == 0b110 and week_leap is None:
                week_leap = (itow, week, leap)
    notes: list[str] = []
    n_skipped = sum(skipped.values())
    if n_skipped:
        notes.append(f"{p}: dropped {n_skipped} of {n_pvt} NAV-PVT fixes that are not valid "
                     "GNSS fixes: " + ", ".join(f"{n} {k}" for k, n in skipped.most_common()))
    keep = np.zeros(0, dtype=bool)
    if len(fixes) >= 2 or n_nmea == 0:
        track = _track(p, fixes, hp, week_leap, lines, notes)
        if track is not None:
            warn_all(notes, stacklevel=3)
            return track
        keep = np.ones(len(fixes), dtype=bool)
    if n_nmea:
        s = _Sentences(data, frames, lines)
        if s.recs:
            track, stats = _build(p, s)
            warn_all([f"{p}: {len(fixes)} usable UBX NAV-PVT fixes of {n_pvt}; read the NMEA "
                      "sentences of the stream instead"] + notes + list(stats.warnings),
                     stacklevel=3)
            return dataclasses.replace(track, format="nmea")
    reasons = [f"{n_pvt} NAV-PVT" + (": " + ", ".join(f"{n} {k}" for k, n in
                                                       skipped.most_common()) if skipped else "")]
    reasons += [n.split(": ", 1)[1] for n in notes if ": dropped " in n and "NAV-PVT" not in n]
    raise too_few_fixes(p, int(keep.sum()) if keep.size else len(fixes), reasons)


def _track(p, fixes: list[_Fix], hp, week_leap, lines: LineIndex,
           notes: list[str]) -> GpsTrack | None:
    """The GpsTrack of the fixes (None when fewer than two survive the time order)."""
    if not fixes:
        return None
    itow = np.array([f.itow_ms for f in fixes], dtype=np.int64)
    # week rollovers: iTOW falls by more than half a week
    weeks = np.concatenate([[0], np.cumsum(np.diff(itow) < -_WEEK_S * 500)])
    t_ms = itow + weeks * int(_WEEK_S * 1000)
    offsets = np.array([f.offset for f in fixes], dtype=np.int64)
    line_no = lines.lines(offsets)
    keep, order_notes = drop_disorder(p, t_ms * 1e-3, lambda i: int(line_no[i]))
    notes += order_notes
    if keep.sum() < 2:
        return None
    fixes = [f for f, k in zip(fixes, keep, strict=True) if k]
    t_ms, line_no = t_ms[keep], line_no[keep]
    n_hp = 0
    for f in fixes:
        ref = hp.get(f.itow_ms)
        if ref is not None:
            f.lat, f.lon, f.h_m, f.acc_m = ref
            n_hp += 1
    t_rel = (t_ms - t_ms[0]) * 1e-3
    t0_utc = None
    dated = next((k for k, f in enumerate(fixes) if f.utc is not None), None)
    if dated is not None:
        t0_utc = fixes[dated].utc - timedelta(seconds=float(t_rel[dated]))
    elif week_leap is not None:
        itow0, week, leap = week_leap
        # the TIMEGPS epoch's week, carried to the first fix by their iTOW difference
        t0_utc = _GPS_EPOCH + timedelta(weeks=week, milliseconds=float(itow0),
                                        seconds=-leap) + timedelta(
            milliseconds=float(fixes[0].itow_ms - itow0))
    kind = "UBX NAV-PVT" + (" + NAV-HPPOSLLH" if n_hp else "") + ", ellipsoidal height"
    track = _finish(p, kind, t_rel, np.array([f.lat for f in fixes]),
                    np.array([f.lon for f in fixes]), np.array([f.h_m for f in fixes]),
                    np.full(len(fixes), np.nan), np.array([f.sats for f in fixes]), line_no,
                    t0_utc)
    acc = np.array([f.acc_m for f in fixes])
    acc[acc <= 0] = np.nan  # 0 mm is "not given", not a perfect fix
    return dataclasses.replace(track, accuracy_m=acc, format="ubx")
