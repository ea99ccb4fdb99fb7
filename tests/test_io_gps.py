"""GPS readers/writer on the real fer-bumble GPX and small hand-made GPX/NMEA/CSV files."""

from __future__ import annotations

import functools
import operator
import xml.etree.ElementTree as ET
from datetime import UTC, datetime

import numpy as np
import pytest

from geovo.errors import ConfigError, DataError
from geovo.io.gps import GpsDataWarning, parse_nmea, read_gps, write_gpx
from geovo.types import GpsTrack


def test_fer_bumble_gpx(fer_bumble):
    g = read_gps(fer_bumble / "gps_track.gpx")
    assert len(g) == 128  # data README: 128 fixes at 1 Hz
    np.testing.assert_array_equal(g.t_s, np.arange(128.0))
    assert np.isfinite(g.hdop).all() and np.isfinite(g.sats).all()
    # first <trkpt> of the file, read by eye
    assert g.t0_utc == datetime(2012, 10, 31, 15, 11, 13, tzinfo=UTC)
    assert (g.lat_deg[0], g.lon_deg[0], g.height_m[0]) == (45.801881667, 15.969425, 123.0)
    assert (g.hdop[0], g.sats[0]) == (0.9, 10.0)


# ----------------------------------------------------------------------------- GPX

GPX11 = """<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <wpt lat="1" lon="1"><time>2019-01-01T00:00:00Z</time></wpt>
  <trk><trkseg>
    <trkpt lat="45.5" lon="-15.25"><ele>100.5</ele><time>2020-05-01T23:59:59.5Z</time>
      <sat>7</sat><hdop>1.5</hdop>
      <extensions><ele>999</ele><hdop>99</hdop></extensions></trkpt>
    <trkpt lat="45.50001" lon="-15.25001"><time>2020-05-02T02:00:00.25+02:00</time></trkpt>
  </trkseg></trk>
  <trk><trkseg>
    <trkpt lat="45.50002" lon="-15.25002"><ele>101</ele><time>2020-05-02T00:00:01Z</time></trkpt>
  </trkseg></trk>
</gpx>
"""


def test_gpx11_segments_times_and_missing_fields(tmp_path):
    f = tmp_path / "a.gpx"
    f.write_text(GPX11)
    g = read_gps(f)
    assert len(g) == 3  # trkpt of both tracks; the wpt is ignored when trkpt exist
    # 23:59:59.5Z, 02:00:00.25+02:00 = 00:00:00.25Z, 00:00:01Z
    np.testing.assert_allclose(g.t_s, [0.0, 0.75, 1.5], rtol=0, atol=1e-12)
    assert g.t0_utc == datetime(2020, 5, 1, 23, 59, 59, 500000, tzinfo=UTC)
    np.testing.assert_array_equal(g.lat_deg, [45.5, 45.50001, 45.50002])
    np.testing.assert_array_equal(g.lon_deg, [-15.25, -15.25001, -15.25002])
    np.testing.assert_array_equal(g.height_m, [100.5, np.nan, 101.0])  # extensions ignored
    np.testing.assert_array_equal(g.hdop, [1.5, np.nan, np.nan])
    np.testing.assert_array_equal(g.sats, [7.0, np.nan, np.nan])


def test_gpx10_route_and_waypoint_fallback(tmp_path):
    rte = ('<gpx version="1.0" xmlns="http://www.topografix.com/GPX/1/0"><rte>'
           '<rtept lat="10" lon="20"><time>2001-02-03T04:05:06Z</time></rtept>'
           '<rtept lat="10.1" lon="20"><time>2001-02-03T04:05:08Z</time></rtept></rte></gpx>')
    (tmp_path / "r.gpx").write_text(rte)
    g = read_gps(tmp_path / "r.gpx")
    np.testing.assert_array_equal(g.t_s, [0.0, 2.0])
    wpt = ('<gpx><wpt lat="-33.9" lon="151.2"><time>2001-02-03T04:05:06Z</time></wpt>'
           '<wpt lat="-33.8" lon="151.2"><time>2001-02-03T04:05:07Z</time></wpt></gpx>')
    (tmp_path / "w.gpx").write_text(wpt)  # no namespace at all
    assert read_gps(tmp_path / "w.gpx").lat_deg.tolist() == [-33.9, -33.8]


@pytest.mark.parametrize("body, msg", [
    ('<trkpt lat="1" lon="2"><ele>3</ele></trkpt>',
     r"none of the 1 <trkpt> has a <time> \(first at line 3\)"),
    ('<trkpt lat="x" lon="2"><time>2001-01-01T00:00:00Z</time></trkpt>', "line 3: .*lat.*'x'"),
    ('<trkpt lat="1" lon="2"><time>yesterday</time></trkpt>',
     "line 3: <trkpt> 0: <time>: expected ISO"),
    ('<trkpt lat="95" lon="2"><time>2001-01-01T00:00:00Z</time></trkpt>', "line 3: fix 0"),
    ('<trkpt lat="1" lon="2"><time>2001-01-01T00:00:05Z</time></trkpt>\n'
     '<trkpt lat="1" lon="2"><time>2001-01-01T00:00:04Z</time></trkpt>',
     r"only 1 usable GPS fix .*dropped 1 fixes whose time is not after the fix before "
     r"\(0 repeated, 1 stepping back; first at line 4\)"),
    ('<trkpt lat="1" lon="2"><time>2001-01-01T00:00:05Z</time></trkpt>\n'
     '<trkpt lat="1" lon="2"><time>2001-01-01T00:00:05Z</time></trkpt>',
     r"only 1 usable GPS fix .*\(1 repeated, 0 stepping back; first at line 4\)"),
    ('<trkpt lat="1" lon="2"><time>2001-01-01T00:00:05Z</time>', "line 4: not valid XML"),
    ("", "no GPS fixes found"),
])
def test_gpx_errors(tmp_path, body, msg):
    f = tmp_path / "bad.gpx"
    f.write_text(f'<?xml version="1.0"?>\n<gpx version="1.1"><trk><trkseg>\n{body}\n'
                 "</trkseg></trk></gpx>\n")
    with pytest.raises(DataError, match=msg):
        read_gps(f)


def test_not_a_gpx(tmp_path):
    (tmp_path / "x.gpx").write_text("<kml></kml>")
    with pytest.raises(DataError, match="root element is <kml>"):
        read_gps(tmp_path / "x.gpx")


def test_write_gpx_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    n = 50
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    t -= t[0]
    h = rng.uniform(100, 200, n)
    h[3] = np.nan
    track = GpsTrack(t, 45 + rng.uniform(0, 0.01, n), 15 + rng.uniform(0, 0.01, n), h,
                     rng.uniform(0.5, 3, n), rng.integers(4, 12, n).astype(float),
                     datetime(2012, 10, 31, 15, 11, 13, tzinfo=UTC))
    f = tmp_path / "out.gpx"
    write_gpx(f, track)
    back = read_gps(f)
    for name in ("lat_deg", "lon_deg", "height_m", "hdop", "sats"):
        np.testing.assert_array_equal(getattr(back, name), getattr(track, name))
    np.testing.assert_allclose(back.t_s, t, rtol=0, atol=1e-6)  # times written to 1 us
    assert back.t0_utc == track.t0_utc
    root = ET.parse(f).getroot()
    ns = "{http://www.topografix.com/GPX/1/1}"
    assert root.tag == f"{ns}gpx" and root.get("version") == "1.1"
    first = root.find(f"{ns}trk/{ns}trkseg/{ns}trkpt")
    # GPX 1.1 schema order of wptType children
    assert [c.tag[len(ns):] for c in first] == ["ele", "time", "sat", "hdop"]


def test_write_gpx_default_t0(tmp_path):
    track = GpsTrack(np.array([0.0, 1.0]), np.array([1.0, 1.0001]), np.array([2.0, 2.0]),
                     np.array([0.0, 0.0]))
    write_gpx(tmp_path / "a.gpx", track)
    assert "<time>2000-01-01T00:00:01Z</time>" in (tmp_path / "a.gpx").read_text()
    assert read_gps(tmp_path / "a.gpx").t0_utc == datetime(2000, 1, 1, tzinfo=UTC)


# ----------------------------------------------------------------------------- NMEA


def nmea(body: str) -> str:
    """A sentence with its checksum: XOR of the characters between '$' and '*'."""
    cs = functools.reduce(operator.xor, body.encode(), 0)
    return f"${body}*{cs:02X}"


# 45 deg 48.1129 min N, 15 deg 58.1655 min E
LAT, LON = 45 + 48.1129 / 60, 15 + 58.1655 / 60


def gga(tod: str, q: int = 1, talker: str = "GP", sep: str = "42.1", alt: str = "123.4") -> str:
    return nmea(f"{talker}GGA,{tod},4548.1129,N,01558.1655,E,{q},08,0.9,{alt},M,{sep},M,,")


def rmc(tod: str, ddmmyy: str, status: str = "A", talker: str = "GP") -> str:
    return nmea(f"{talker}RMC,{tod},{status},4548.1129,N,01558.1655,E,10.0,90.0,{ddmmyy},,,A")


def write_lines(tmp_path, lines, name="log.nmea"):
    f = tmp_path / name
    f.write_text("\r\n".join(lines) + "\r\n")
    return f


def test_nmea_gga_rmc_midnight_and_bad_checksum(tmp_path):
    good_gsa = nmea("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1")
    bad = gga("235959.00")[:-2] + "00"  # corrupt the checksum
    lines = [
        good_gsa, gga("235958.00"), rmc("235958.00", "311012"),
        gga("235959.00"), bad,  # no RMC for this epoch: date from the previous one
        gga("000000.00", talker="GN"), rmc("000000.00", "011112", talker="GN"),
        gga("000001.00", q=0), rmc("000001.00", "011112"),  # no fix: dropped
        gga("000002.50"), rmc("000002.50", "011112", status="V"),  # void: dropped
        gga("000003.00", talker="GL"),
    ]
    with pytest.warns(GpsDataWarning, match="skipped 1 of 12 .*line 5"):
        g = read_gps(write_lines(tmp_path, lines))
    np.testing.assert_allclose(g.t_s, [0.0, 1.0, 2.0, 5.0], rtol=0, atol=1e-9)
    assert g.t0_utc == datetime(2012, 10, 31, 23, 59, 58, tzinfo=UTC)
    np.testing.assert_allclose(g.lat_deg, LAT, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.lon_deg, LON, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.height_m, 123.4 + 42.1)  # MSL + geoid separation
    np.testing.assert_array_equal(g.sats, 8.0)
    np.testing.assert_array_equal(g.hdop, 0.9)
    _, stats = parse_nmea(tmp_path / "log.nmea")
    assert (stats.n_sentences, stats.n_bad, stats.n_no_fix) == (12, 1, 2)


def test_nmea_gga_only_is_relative_and_rolls_over(tmp_path):
    g = read_gps(write_lines(tmp_path, [gga("235959.00"), gga("000000.00"), gga("000001.00")]))
    np.testing.assert_allclose(g.t_s, [0.0, 1.0, 2.0], rtol=0, atol=1e-9)
    assert g.t0_utc is None


def test_nmea_date_known_only_after_midnight(tmp_path):
    # The first fix has no RMC; its date is the next RMC's date minus the midnight roll-over.
    lines = [gga("235959.00"), gga("000000.00"), rmc("000000.00", "011112")]
    g = read_gps(write_lines(tmp_path, lines))
    np.testing.assert_allclose(g.t_s, [0.0, 1.0], rtol=0, atol=1e-9)
    assert g.t0_utc == datetime(2012, 10, 31, 23, 59, 59, tzinfo=UTC)


def test_nmea_msl_when_separation_missing(tmp_path):
    g = read_gps(write_lines(tmp_path, [gga("120000", sep=""), gga("120001")]))
    np.testing.assert_array_equal(g.height_m, [123.4, 123.4])  # never mixed with ellipsoidal


def test_nmea_rmc_only_southwest(tmp_path):
    lines = [nmea("GPRMC,120000,A,3351.0000,S,15112.0000,W,0,0,010203,,"),
             nmea("GPRMC,120001,A,3351.0000,S,15112.0000,W,0,0,010203,,")]
    g = read_gps(write_lines(tmp_path, lines))
    np.testing.assert_allclose(g.lat_deg, -(33 + 51 / 60))
    np.testing.assert_allclose(g.lon_deg, -(151 + 12 / 60))
    assert np.isnan(g.height_m).all() and g.t0_utc == datetime(2003, 2, 1, 12, tzinfo=UTC)


def test_nmea_mostly_bad_is_refused_saying_why(tmp_path):
    # Issue 19 changed this: a log is refused only when fewer than two fixes remain, and the
    # message says why each class was unusable (it was "3 of 4 sentences are malformed").
    lines = [gga("120000"), "garbage", gga("120001")[:-1] + "0", "$GPGGA,no,checksum"]
    with pytest.raises(DataError, match=r"no usable GPS fixes .*2 GGA: 1 with a fix, "
                                        r"1 malformed; no RMC; 1 sentence failed the checksum"):
        read_gps(write_lines(tmp_path, lines))


def test_nmea_two_talkers_one_epoch_is_one_fix(tmp_path):
    # Issue 19: GPGGA + GLGGA of one second were "duplicated GPS time"; now one fix per
    # epoch, the GN solution when present, else the best quality (then sats, then HDOP).
    lines = [gga("120000", q=1), gga("120000", q=2, talker="GL"),
             gga("120001", q=1, talker="GP"), gga("120001", q=1, talker="GN", alt="200.0"),
             gga("120002", q=1)]
    g = read_gps(write_lines(tmp_path, lines))
    np.testing.assert_array_equal(g.t_s, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(g.height_m, [123.4 + 42.1, 200.0 + 42.1, 123.4 + 42.1])
    _, stats = parse_nmea(tmp_path / "log.nmea")
    assert stats.fix_lines.tolist() == [2, 4, 5]  # GL (quality 2), GN, the only one


def test_nmea_isolated_backward_and_repeated_fixes_dropped(tmp_path):
    # a step back to 2 s, then 3 s again (a repeat of the latest kept fix)
    tods = [f"1200{s:02d}" for s in (0, 1, 2, 3, 2, 3, 4, 5)]
    lines = []
    for t in tods:
        lines += [gga(t), nmea("GPGSA,A,3,,,,,,,")]
    with pytest.warns(GpsDataWarning, match=r"dropped 2 fixes whose time is not after the fix "
                                            r"before \(1 repeated, 1 stepping back; first at "
                                            r"line 9, 11\)"):
        g = read_gps(write_lines(tmp_path, lines))
    np.testing.assert_array_equal(g.t_s, [0.0, 1, 2, 3, 4, 5])


def test_nmea_clock_jump_for_good_keeps_the_longest_part(tmp_path):
    first = [gga(f"1200{s:02d}") for s in range(8)]
    second = [gga(f"1100{s:02d}") for s in range(12)]  # clock reset: 1 h back, 12 fixes
    with pytest.warns(GpsDataWarning, match=r"dropped 8 fixes: the clock jumps back for good "
                                            r"at line 9 \(2 parts\); kept the longest part, "
                                            r"lines 9-20 \(12 fixes\)"):
        g = read_gps(write_lines(tmp_path, first + second))
    np.testing.assert_array_equal(g.t_s, np.arange(12.0))


def test_nmea_comments_no_checksum_and_binary_junk(tmp_path):
    body = gga("120001")
    lines = ["# Name: a receiver", "", "#  $GPGGA in a comment is no sentence", gga("120000"),
             body[: body.index("*")],  # no checksum: accepted with one warning
             "\x01\x02junk" + gga("120002"), gga("120003")[:30] + gga("120004")]
    f = tmp_path / "x.log"
    f.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))
    with pytest.warns(GpsDataWarning) as rec:
        g = read_gps(f)
    msgs = [str(w.message) for w in rec]
    assert any("1 NMEA sentences have no checksum (first at line 5); read unchecked" in m
               for m in msgs), msgs
    assert any("1 cut off; first at line 7" in m for m in msgs), msgs
    np.testing.assert_array_equal(g.t_s, [0.0, 1, 2, 4])
    assert g.format == "nmea"


def test_nmea_rmc_void_and_only_rmc_epochs_are_dropped_with_a_warning(tmp_path):
    lines = [gga("120000"), rmc("120000", "010120"), gga("120001"),
             rmc("120001", "010120", "V"), rmc("120002", "010120"), gga("120003")]
    with pytest.warns(GpsDataWarning, match=r"dropped 2 fixes of epochs that are not GNSS "
                                            r"fixes: 1 GGA fixes whose epoch's RMC says status "
                                            r"V .*, 1 with an RMC fix but no GGA fix"):
        g = read_gps(write_lines(tmp_path, lines))
    np.testing.assert_array_equal(g.t_s, [0.0, 3.0])


def test_nmea_no_fix_sentences_before_first_fix_are_not_bad(tmp_path):
    # Before a fix receivers send empty GGA/RMC (no time either): dropped, not malformed.
    lines = [nmea("GPGGA,,,,,,0,00,99.99,,,,,,"), nmea("GPRMC,,V,,,,,,,,,,N")] * 3
    lines += [gga("120000"), gga("120001")]
    _, stats = parse_nmea(write_lines(tmp_path, lines))
    assert (stats.n_bad, stats.n_no_fix) == (0, 3)  # 3 epochs of a GGA + RMC pair


def test_nmea_no_fix(tmp_path):
    lines = [gga("120000", q=0), rmc("120000", "010120", "V")] * 3 + [gga("120001", q=8)]
    with pytest.raises(DataError, match=r"no usable GPS fixes \(at least 2 are needed\): 4 GGA: "
                                        r"3 quality 0 \(no fix\), 1 quality 8 \(simulator\); "
                                        r"3 RMC: 3 status V"):
        read_gps(write_lines(tmp_path, lines))


# ----------------------------------------------------------------------------- CSV


def test_csv_without_header(tmp_path):
    f = tmp_path / "g.csv"
    f.write_text("# t,lat,lon,h\n100.5,45.1,15.2,120\n101.5,45.2,15.3,121\n\n103.5,45.3,15.4,122\n")
    g = read_gps(f)
    np.testing.assert_array_equal(g.t_s, [0.0, 1.0, 3.0])  # shifted to the first fix
    np.testing.assert_array_equal(g.height_m, [120.0, 121.0, 122.0])
    assert g.t0_utc is None and np.isnan(g.hdop).all()


def test_csv_header_any_order_with_quality(tmp_path):
    f = tmp_path / "g.csv"
    f.write_text("lat,lon,h,t,sats,hdop,comment\n45.1,15.2,120,7,9,1.1,x\n45.2,15.3,121,8,,,y\n")
    g = read_gps(f)
    np.testing.assert_array_equal(g.t_s, [0.0, 1.0])
    np.testing.assert_array_equal(g.lat_deg, [45.1, 45.2])
    np.testing.assert_array_equal(g.sats, [9.0, np.nan])
    np.testing.assert_array_equal(g.hdop, [1.1, np.nan])


@pytest.mark.parametrize("text, msg", [
    ("0,45,15,1\n1,45,15\n", "line 2: expected 4 comma-separated fields.*found 3"),
    ("0,45,15,1\n1,45,abc,1\n", r"line 2, field 3 \(lon\).*'abc'"),
    ("t,lat,lon,h\n0,45,15,1\n2,45,15,1\n1,45,15,1\n",
     r"decreasing GPS time: fix 2 \(line 4\) at t=1 s after fix 1 \(line 3\) at t=2 s"),
    ("time,lat,h\n0,45,15\n", "line 1: header .* lacks column.*lon"),
    ("# nothing\n", "no GPS fixes found"),
])
def test_csv_errors(tmp_path, text, msg):
    f = tmp_path / "g.csv"
    f.write_text(text)
    with pytest.raises(DataError, match=msg):
        read_gps(f)


# ----------------------------------------------------------------------------- detection


def test_format_detection_by_content(tmp_path):
    (tmp_path / "a.txt").write_text(GPX11)
    assert len(read_gps(tmp_path / "a.txt")) == 3
    (tmp_path / "b.log").write_text(gga("120000") + "\n" + gga("120001") + "\n")
    assert len(read_gps(tmp_path / "b.log")) == 2
    (tmp_path / "c.dat").write_text("0,45,15,1\n1,45,15,1\n")
    assert len(read_gps(tmp_path / "c.dat")) == 2
    assert len(read_gps(tmp_path / "c.dat", "csv")) == 2


def test_bad_format_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="gpx, nmea, csv"):
        read_gps(tmp_path / "a.gpx", "kml")  # type: ignore[arg-type]
    for name in ("none.gpx", "none.nmea", "none.csv", "none"):
        with pytest.raises(DataError, match="not found"):
            read_gps(tmp_path / name)
