"""Issue 19 points 2 and 3: GPS formats found from the content, u-blox UBX logs, and the
format used reaching metrics.json.

UBX fixtures are built with pyubx2's UBXMessage (it writes valid frames, checksums
included) and the expected values are the construction's and pyubx2's own parse of
the same bytes, an implementation independent of geovo's decoder.
"""

from __future__ import annotations

import functools
import json
import operator
import warnings
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from geovo.errors import DataError
from geovo.io.gps import GpsDataWarning, detect_gps_format, read_gps, sniff_gps_format

pyubx2 = pytest.importorskip("pyubx2")
from pyubx2 import GET, UBXMessage, UBXReader  # noqa: E402


def nmea(body: str) -> str:
    cs = functools.reduce(operator.xor, body.encode(), 0)
    return f"${body}*{cs:02X}"


def gga(tod: str, lat: str = "4548.1129") -> str:
    return nmea(f"GPGGA,{tod},{lat},N,01558.1655,E,1,08,0.9,123.4,M,42.1,M,,")


NMEA = "\n".join(["# Name: a receiver", "# Date: 2020-01-01", gga("120000"), gga("120001"),
                  gga("120002")]) + "\n"
GPX = ('<?xml version="1.0"?><gpx version="1.1"><trk><trkseg>'
       '<trkpt lat="1" lon="2"><time>2001-01-01T00:00:00Z</time></trkpt>'
       '<trkpt lat="1.0001" lon="2"><time>2001-01-01T00:00:01Z</time></trkpt>'
       "</trkseg></trk></gpx>\n")
CSV = "t,lat,lon,h\n0,45,15,1\n1,45.0001,15,1\n"


def pvt(itow_ms: int, lat: float, lon: float, fix_type: int = 3, fix_ok: int = 1,
        utc: datetime | None = None, num_sv: int = 12, height_mm: int = 150_000,
        h_acc_mm: int = 1500) -> bytes:
    kw = {}
    if utc is not None:
        kw = dict(year=utc.year, month=utc.month, day=utc.day, hour=utc.hour, min=utc.minute,
                  second=utc.second, nano=utc.microsecond * 1000, validDate=1, validTime=1,
                  fullyResolved=1)
    return UBXMessage("NAV", "NAV-PVT", GET, iTOW=itow_ms, fixType=fix_type, gnssFixOk=fix_ok,
                      numSV=num_sv, lat=lat, lon=lon, height=height_mm, hMSL=height_mm - 40_000,
                      hAcc=h_acc_mm, vAcc=2 * h_acc_mm, pDOP=1.5, **kw).serialize()


def hppos(itow_ms: int, lat: float, lon: float, lat_hp: float, lon_hp: float,
          height_mm: int, height_hp_mm: float, h_acc_mm: float) -> bytes:
    return UBXMessage("NAV", "NAV-HPPOSLLH", GET, iTOW=itow_ms, lat=lat, lon=lon,
                      _HPlat=lat_hp, _HPlon=lon_hp, height=height_mm, _HPheight=height_hp_mm,
                      hMSL=height_mm - 40_000, hAcc=h_acc_mm, vAcc=h_acc_mm).serialize()


def timegps(itow_ms: int, week: int, leap_s: int) -> bytes:
    return UBXMessage("NAV", "NAV-TIMEGPS", GET, iTOW=itow_ms, week=week, leapS=leap_s,
                      towValid=1, weekValid=1, leapSValid=1).serialize()


def read_quiet(path, fmt=None):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        track = read_gps(path, fmt)
    return track, [str(w.message) for w in rec if issubclass(w.category, GpsDataWarning)]


# ----------------------------------------------------------------------------- detection


@pytest.mark.parametrize("name", ["a.log", "a.txt", "a.gps", "a.nmea", "noext", "a.csv"])
def test_nmea_found_by_content_whatever_the_name(tmp_path, name):
    f = tmp_path / name
    f.write_bytes(b"\x00\x01\xff binary junk\n" + NMEA.encode())
    assert detect_gps_format(f) == "nmea"
    g = read_gps(f)
    assert len(g) == 3 and g.format == "nmea"


@pytest.mark.parametrize("text, fmt", [(GPX, "gpx"), (CSV, "csv")])
@pytest.mark.parametrize("name", ["a.log", "a.txt", "noext", "a.nmea"])
def test_gpx_and_csv_found_by_content(tmp_path, name, text, fmt):
    f = tmp_path / name
    f.write_text(text)
    assert detect_gps_format(f) == fmt
    assert read_gps(f).format == fmt


@pytest.mark.parametrize("magic", [b"#ROSBAG V2.0\nE", b"SQLite format 3\x00abc",
                                   b"\x89MCAP0\r\n\x01\x02"])
def test_bag_magic_is_a_bag(tmp_path, magic):
    f = tmp_path / "recording.log"
    f.write_bytes(magic + bytes(64))
    assert detect_gps_format(f) == "bag"


def test_ubx_found_by_content_and_extension_breaks_the_tie(tmp_path):
    t0 = datetime(2024, 5, 6, 7, 8, 9, tzinfo=UTC)
    frames = b"".join(pvt(1000 * k, 45.0 + 1e-5 * k, 15.0, utc=t0 + timedelta(seconds=k))
                      for k in range(3))
    for name in ("a.log", "a.bin", "noext", "a.ubx"):
        (tmp_path / name).write_bytes(b"junk" + frames)
        assert detect_gps_format(tmp_path / name) == "ubx", name
    mixed = frames + NMEA.encode()
    assert sniff_gps_format(mixed, ".nmea") == "nmea"
    assert sniff_gps_format(mixed, ".ubx") == "ubx"
    assert sniff_gps_format(mixed, ".log") == "ubx"  # NAV-PVT among the frames
    assert sniff_gps_format(timegps(0, 2300, 18) + NMEA.encode(), ".log") == "nmea"


def test_unknown_content_is_refused_saying_what_was_looked_for(tmp_path):
    f = tmp_path / "x.bin"
    f.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(DataError, match=r"x\.bin: not a GPS log geovo can read: no NMEA "
                                        r"sentence, UBX frame, GPX/XML, CSV line"):
        read_gps(f)


# ----------------------------------------------------------------------------- UBX


def test_ubx_nav_pvt_fixes_equal_pyubx2(tmp_path):
    t0 = datetime(2024, 5, 6, 7, 8, 9, 250000, tzinfo=UTC)
    lats = [45.1234567, 45.1234667, 45.1234767, 45.1234867, 45.1234967]
    frames = [pvt(396_000_250 + 1000 * k, la, -15.7654321, utc=t0 + timedelta(seconds=k),
                  num_sv=10 + k, h_acc_mm=1200 + k) for k, la in enumerate(lats)]
    frames[2] = pvt(396_002_250, 45.0, -15.0, fix_type=0, fix_ok=0)  # no fix
    frames[3] = pvt(396_003_250, 45.0, -15.0, fix_type=3, fix_ok=0)  # 3-D without gnssFixOK
    f = tmp_path / "log.ubx"
    f.write_bytes(b"".join(frames))
    g, msgs = read_quiet(f)
    ref = [UBXReader.parse(fr) for fr in frames]
    keep = [0, 1, 4]
    assert g.format == "ubx" and len(g) == 3
    np.testing.assert_allclose(g.lat_deg, [ref[k].lat for k in keep], rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.lat_deg, [lats[k] for k in keep], rtol=0, atol=2e-7)
    np.testing.assert_allclose(g.lon_deg, [ref[k].lon for k in keep], rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.height_m, [ref[k].height / 1000 for k in keep], atol=1e-9)
    np.testing.assert_array_equal(g.sats, [10, 11, 14])
    np.testing.assert_allclose(g.accuracy_m, [1.2, 1.201, 1.204], rtol=0, atol=1e-12)
    assert np.isnan(g.hdop).all()  # NAV-PVT has pDOP only
    np.testing.assert_allclose(g.t_s, [0.0, 1.0, 4.0], rtol=0, atol=1e-9)
    assert g.t0_utc == t0
    assert any("dropped 2 of 5 NAV-PVT fixes that are not valid GNSS fixes: 1 fixType 0 "
               "(no fix), 1 fixType 2-4 without the gnssFixOK flag" in m for m in msgs), msgs


def test_ubx_hpposllh_refines_and_timegps_dates(tmp_path):
    week, leap = 2300, 18
    frames = []
    for k in range(3):
        itow = 100_000 + 1000 * k
        frames.append(pvt(itow, 45.1234567, 15.7654321, height_mm=150_000))
        if k != 1:  # one epoch without HPPOSLLH keeps its NAV-PVT position
            frames.append(hppos(itow, 45.1234567, 15.7654321, 3.4e-8, -2.1e-8, 150_000, 0.7,
                                123.4))
    frames.insert(0, timegps(99_000, week, leap))
    f = tmp_path / "hp.log"
    f.write_bytes(b"".join(frames))
    g, _ = read_quiet(f)
    hp = UBXReader.parse(frames[2])  # pyubx2 adds the high-precision parts itself
    np.testing.assert_allclose(g.lat_deg[[0, 2]], hp.lat, rtol=0, atol=1e-11)
    np.testing.assert_allclose(g.lon_deg[[0, 2]], hp.lon, rtol=0, atol=1e-11)
    np.testing.assert_allclose(g.height_m[[0, 2]], hp.height / 1000, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.accuracy_m[[0, 2]], 0.1234, rtol=0, atol=1e-9)  # 0.1 mm unit
    pvt1 = UBXReader.parse(frames[3])
    assert g.lat_deg[1] == pytest.approx(pvt1.lat, abs=1e-12) and g.accuracy_m[1] == 1.5
    # GPS week 2300 + 100 s - 18 leap seconds
    gps_epoch = datetime(1980, 1, 6, tzinfo=UTC)
    assert g.t0_utc == gps_epoch + timedelta(weeks=week, seconds=100 - leap)
    assert "NAV-HPPOSLLH" in g.source


def test_ubx_without_valid_pvt_falls_back_to_the_nmea_in_the_stream(tmp_path):
    frames = b"".join(pvt(1000 * k, 45.0, 15.0, fix_type=0, fix_ok=0) for k in range(3))
    f = tmp_path / "mixed.ubx"
    f.write_bytes(frames + NMEA.encode() + frames)
    g, msgs = read_quiet(f)
    assert g.format == "nmea" and len(g) == 3
    assert any("0 usable UBX NAV-PVT fixes of 6; read the NMEA sentences" in m for m in msgs)


def test_ubx_without_fixes_is_refused_saying_why(tmp_path):
    f = tmp_path / "nofix.ubx"
    f.write_bytes(b"".join(pvt(1000 * k, 45.0, 15.0, fix_type=0, fix_ok=0) for k in range(4)))
    with pytest.raises(DataError, match=r"nofix\.ubx: no usable GPS fixes \(at least 2 are "
                                        r"needed\): 4 NAV-PVT: 4 fixType 0 \(no fix\)"):
        read_gps(f)


def test_nmea_reader_on_a_mixed_stream_reads_the_sentences(tmp_path):
    t0 = datetime(2024, 5, 6, 7, 8, 9, tzinfo=UTC)
    frames = [pvt(1000 * k, 45.0, 15.0, utc=t0 + timedelta(seconds=k)) for k in range(3)]
    lines = NMEA.encode().split(b"\n")
    f = tmp_path / "mixed.log"
    f.write_bytes(b"\n".join(fr + ln for fr, ln in zip(frames * 2, lines, strict=False)))
    g, _ = read_quiet(f, "nmea")
    assert g.format == "nmea" and len(g) == 3


# ----------------------------------------------------------------------------- metrics.json


def test_metrics_json_names_the_detected_format(tmp_path):
    from geovo.config import AlignConfig, EvaluateConfig, SyncConfig
    from geovo.evaluation import evaluate, load_inputs
    from geovo.io.atomic import json_text
    from test_hardening_eval import _write_drive_files

    poses, times, gpx = _write_drive_files(tmp_path)
    track = read_gps(gpx)
    lines = ["# logged by a receiver"]
    t0 = datetime(2024, 5, 1, 12, 0, 0, tzinfo=UTC)
    for t, la, lo, h in zip(track.t_s, track.lat_deg, track.lon_deg, track.height_m,
                            strict=True):
        ts = t0 + timedelta(seconds=float(t))
        lat = f"{int(la):02d}{(la % 1) * 60:010.7f}"
        lon = f"{int(lo):03d}{(lo % 1) * 60:010.7f}"
        lines.append(nmea(f"GNGGA,{ts:%H%M%S}.00,{lat},N,{lon},E,1,09,0.8,{h:.3f},M,,M,,"))
        lines.append(nmea(f"GNRMC,{ts:%H%M%S}.00,A,{lat},N,{lon},E,1.0,90.0,{ts:%d%m%y},,,A"))
    log = tmp_path / "receiver.log"
    log.write_text("\n".join(lines) + "\n")
    # the drive's true offset (its frame 0 is at GPS t = 40 s) and the paper's alignment keep
    # this fast; the numbers are not the point here
    cfg = EvaluateConfig(sync=SyncConfig(offset_s=40.0), align=AlignConfig(method="first-n"))
    traj, gps, _ = load_inputs(poses, log, times, cfg)
    # write_evaluation writes metrics.json as json_text(res.metrics) (the figures it also
    # writes take ~40 s here, so they are left out)
    on_disk = json.loads(json_text(evaluate(traj, gps, cfg).metrics))
    assert on_disk["gps_format"] == "nmea"
    assert on_disk["gps_source"] == f"{log} (NMEA GGA)"
    assert on_disk["n_gps_fixes"] == len(track)
