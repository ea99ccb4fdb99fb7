"""Issue 19's acceptance table: geovo's NMEA reader against pynmea2 on gpsd's real logs.

Prints a markdown table, one row per log of $GEOVO_DATA/gps-logs/gpsd: the fixes geovo
reads / the epochs with a valid fix pynmea2 finds (tests/nmea_reference.py defines
both), what geovo dropped or skipped and why (its warnings, or its refusal), and the
parse time. Then the time to read a synthetic 1-hour 1 Hz log (3600 GGA + 3600 RMC
with GSA/GSV between them, ~14 400 sentences) and the same as UBX NAV-PVT frames.

Not a test: it prints numbers (tests/test_gps_logs_real.py checks them). Run:
    PYTHONPATH=src .venv/bin/python benchmarks/bench_gps_logs.py
"""

from __future__ import annotations

import functools
import operator
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from conftest import data_root  # noqa: E402
from geovo.io.gps import read_gps  # noqa: E402
from nmea_reference import compare  # noqa: E402


def _nmea(body: str) -> str:
    return f"${body}*{functools.reduce(operator.xor, body.encode(), 0):02X}"


def _hour_log(path: Path) -> int:
    lines = ["# 1 h at 1 Hz"]
    for k in range(3600):
        hh, mm, ss = 10 + k // 3600, (k // 60) % 60, k % 60
        tod = f"{hh:02d}{mm:02d}{ss:02d}.00"
        lat = f"4548.{1129 + k % 5000:04d}"
        lines += [_nmea(f"GPRMC,{tod},A,{lat},N,01558.1655,E,10.0,90.0,010520,,,A"),
                  _nmea(f"GPGGA,{tod},{lat},N,01558.1655,E,1,08,0.9,123.4,M,42.1,M,,"),
                  _nmea("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1"),
                  _nmea("GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00")]
    path.write_text("\n".join(lines) + "\n")
    return len(lines) - 1


def _hour_ubx(path: Path) -> int:
    from pyubx2 import GET, UBXMessage

    frames = [UBXMessage("NAV", "NAV-PVT", GET, iTOW=1000 * k, fixType=3, gnssFixOk=1,
                         numSV=9, lat=45 + 1e-6 * k, lon=15.0, height=100_000, hMSL=60_000,
                         hAcc=1500, vAcc=2500).serialize() for k in range(3600)]
    path.write_bytes(b"".join(frames))
    return len(frames)


def _timed(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    folder = data_root() / "gps-logs" / "gpsd"
    logs = sorted(folder.glob("*.log"))
    if not logs:
        sys.exit(f"no logs in {folder} (set GEOVO_DATA)")
    print("| log | fixes geovo / pynmea2 | dropped and why | parse ms |")
    print("|---|---|---|---|")
    n_read = n_refused = 0
    for p in logs:
        c = compare(p)
        if c.refused:
            n_refused += 1
            why = "refused: " + c.refused.split(": ", 1)[1]
        else:
            n_read += 1
            why = "; ".join(c.warnings) or "-"
            if c.mismatches:
                why = "MISMATCH " + c.mismatches[0] + "; " + why
        got = "-" if c.refused else str(c.n_geovo)
        print(f"| {c.name} | {got} / {c.n_ref} | {why.replace('|', '/')} | "
              f"{c.parse_s * 1000:.0f} |")
    print(f"\n{n_read} logs read, {n_refused} refused (of {len(logs)})")
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "hour.log"
        n = _hour_log(f)
        s = _timed(lambda: read_gps(f))
        print(f"1-hour 1 Hz NMEA log ({n} sentences, {f.stat().st_size // 1024} KB): "
              f"read in {s:.3f} s (best of 3)")
        u = Path(tmp) / "hour.ubx"
        n = _hour_ubx(u)
        s = _timed(lambda: read_gps(u))
        print(f"1-hour 1 Hz UBX log ({n} NAV-PVT frames): read in {s:.3f} s (best of 3)")


if __name__ == "__main__":
    main()
