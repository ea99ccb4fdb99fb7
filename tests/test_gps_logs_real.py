"""Issue 19 acceptance on gpsd's 103 real receiver logs (shared/data/gps-logs/gpsd).

For every log from which pynmea2 gets at least two epochs with a valid fix (the
definition is in tests/nmea_reference.py: GGA gps_qual 1-5 or RMC status A, with a
timestamp), geovo reads the same fixes: every geovo fix is a pynmea2 fix of the line
geovo names for it, position within 1 mm, time within 1 ms (relative to the first fix,
and t0_utc's time of day), and the reference epochs geovo lacks are no more than the
fixes and sentences it says (in a warning) it dropped or skipped. No log with two
such fixes is refused; the others are refused with one line saying why, never a
traceback. The mixed UBX + NMEA log is also read as UBX and checked against pyubx2.
"""

from __future__ import annotations

import io
import warnings
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from conftest import data_root, require_data
from geovo.errors import DataError
from geovo.io.gps import read_gps
from nmea_reference import compare

LOG_DIR = data_root() / "gps-logs" / "gpsd"
LOGS = sorted(p.name for p in LOG_DIR.glob("*.log")) or ["(missing)"]
UBX_LOG = "ublox-zed-f9t-ubx_nmea_l5.log"


def test_all_logs_are_there():
    folder = require_data("gps-logs", "gpsd")
    assert len(list(folder.glob("*.log"))) == 103  # the data README


@pytest.mark.parametrize("name", LOGS)
def test_real_log_fixes_equal_pynmea2(name):
    path = require_data("gps-logs", "gpsd") / name
    c = compare(path)
    if c.refused:
        assert c.n_ref < 2, f"refused although pynmea2 finds {c.n_ref} fixes: {c.refused}"
        assert "\n" not in c.refused and str(path) in c.refused
        assert "usable GPS fix" in c.refused and ("GGA" in c.refused or "RMC" in c.refused)
        return
    assert not c.mismatches, c.mismatches[:5]
    missing = c.n_ref - c.n_geovo
    assert 0 <= missing <= c.n_dropped_warned, (c.n_geovo, c.n_ref, c.warnings)
    assert all("\n" not in w for w in c.warnings)


def test_refused_logs_say_why():
    # gpsd's logs of receivers that never got a fix: every class is named with its reason.
    path = require_data("gps-logs", "gpsd") / "skytraq.log"
    with pytest.raises(DataError, match=r"skytraq\.log: no usable GPS fixes \(at least 2 are "
                                        r"needed\): 17 GGA: 17 quality 0 \(no fix\); 17 RMC: "
                                        r"17 status V \(no fix\)"):
        read_gps(path)


def test_mixed_ubx_log_read_as_ubx_equals_pyubx2():
    pyubx2 = pytest.importorskip("pyubx2")
    path = require_data("gps-logs", "gpsd") / UBX_LOG
    rdr = pyubx2.UBXReader(io.BytesIO(path.read_bytes()), protfilter=pyubx2.UBX_PROTOCOL,
                           quitonerror=pyubx2.ERR_IGNORE)
    ref = []
    while True:
        try:
            raw, msg = rdr.read()
        except Exception:  # noqa: BLE001 - the reference reader's own failures on junk
            continue
        if raw is None:
            break
        if msg is not None and msg.identity == "NAV-PVT" and msg.fixType in (2, 3, 4) \
                and msg.gnssFixOk:
            ref.append(msg)
    assert len(ref) >= 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = read_gps(path)
    assert g.format == "ubx" and len(g) == len(ref)
    np.testing.assert_allclose(g.lat_deg, [m.lat for m in ref], rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.lon_deg, [m.lon for m in ref], rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.height_m, [m.height / 1000 for m in ref], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(g.sats, [m.numSV for m in ref])
    itow = np.array([m.iTOW for m in ref], dtype=float)  # pyubx2 gives iTOW in ms
    np.testing.assert_allclose(g.t_s, (itow - itow[0]) / 1000, rtol=0, atol=1e-6)
    m0 = ref[0]
    if m0.validDate and m0.validTime:
        t0 = datetime(m0.year, m0.month, m0.day, m0.hour, m0.min, m0.second,
                      tzinfo=UTC) + timedelta(microseconds=m0.nano / 1000)
        assert abs((g.t0_utc - t0).total_seconds()) < 1e-3
    # and the NMEA of the same stream, read as NMEA, is what pynmea2 reads
    c = compare(path)
    assert not c.refused and not c.mismatches and c.n_geovo >= 2
