"""Issue 9, property-based: every reader either parses or raises a one-line GeovoError.

Inputs are random bytes and random mutations of a valid file (tests/reader_samples.py):
truncation, deleted or duplicated lines, a number replaced by NaN/inf/huge/text, and
changed encodings. Any other exception (ValueError, IndexError, cv2.error, ...) or a
multi-line message is a bug in the reader. Example counts are bounded so the whole
module stays within a few seconds.
"""

from __future__ import annotations

import codecs
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geovo.errors import GeovoError
from geovo.io.datasets.bumblebee import read_bumblebee_raw
from reader_samples import SAMPLES

FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
REPLACEMENTS = ["nan", "NaN", "inf", "-inf", "1e309", "1e308", "-1e308", "abc", "", "0",
                "99999999999999999999", "1,5", "0x10", ".nan", "null", "[]", "é"]
ENCODE = {
    "utf8": lambda s: s.encode("utf-8"),
    "bom": lambda s: codecs.BOM_UTF8 + s.encode("utf-8"),
    "utf16": lambda s: s.encode("utf-16"),
    "utf16-nobom": lambda s: s.encode("utf-16-le"),
    "latin1": lambda s: s.encode("latin-1", "replace"),
    "crlf": lambda s: s.replace("\n", "\r\n").encode("utf-8"),
}


@st.composite
def mutated(draw, text: str) -> bytes:
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["number", "number", "delete", "duplicate", "truncate",
                                   "swap", "insert"]))
        if op == "number":
            spots = [(i, m) for i, ln in enumerate(lines) for m in NUMBER.finditer(ln)]
            if spots:
                i, m = draw(st.sampled_from(spots))
                new = draw(st.sampled_from(REPLACEMENTS))
                lines[i] = lines[i][: m.start()] + new + lines[i][m.end():]
        elif op == "delete" and len(lines) > 1:
            del lines[draw(st.integers(0, len(lines) - 1))]
        elif op == "duplicate":
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])
        elif op == "swap" and len(lines) > 1:
            i = draw(st.integers(0, len(lines) - 2))
            lines[i], lines[i + 1] = lines[i + 1], lines[i]
        elif op == "insert":
            lines.insert(draw(st.integers(0, len(lines))), draw(st.text(max_size=20)))
        elif op == "truncate":
            joined = "\n".join(lines)
            lines = joined[: draw(st.integers(0, len(joined)))].split("\n")
    return ENCODE[draw(st.sampled_from(sorted(ENCODE)))]("\n".join(lines))


def _check(read, path: Path, data: bytes) -> None:
    path.write_bytes(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # warnings are allowed outcomes
            read(path)
    except GeovoError as err:
        msg = str(err)
        assert msg and "\n" not in msg, f"not one line: {msg!r}"


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_reader_on_mutations(tmp_path_factory, kind: str):
    name, text, read = SAMPLES[kind]
    path = tmp_path_factory.mktemp(kind) / name

    @FUZZ
    @given(data=mutated(text))
    def run(data: bytes) -> None:
        _check(read, path, data)

    run()


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_reader_on_random_bytes(tmp_path_factory, kind: str):
    name, _, read = SAMPLES[kind]
    path = tmp_path_factory.mktemp(kind) / name

    @settings(FUZZ, max_examples=15)
    @given(data=st.binary(max_size=300))
    def run(data: bytes) -> None:
        _check(read, path, data)

    run()


def _valid_pgm(w: int = 8, h: int = 4) -> bytes:
    pix = np.random.default_rng(0).integers(0, 256, 2 * w * h, dtype=np.uint8)
    return f"P5\n{w} {h}\n65535\n".encode() + pix.tobytes()


@FUZZ
@given(cut=st.integers(0, 80), header=st.sampled_from(
    ["P5\n8 4\n65535\n", "P5\n8 4\n255\n", "P5\n0 4\n65535\n", "P5\n8 1\n65535\n",
     "P5\n99999999 99999999\n65535\n", "P6\n8 4\n65535\n", "P5 # c\n8 4\n65535\n",
     "P5\n-8 4\n65535\n", "P5\n8 4\n0\n", "P5\n8\n"]),
       noise=st.binary(max_size=16))
def test_bumblebee_pgm_mutations(tmp_path_factory, cut: int, header: str, noise: bytes):
    body = _valid_pgm()[len("P5\n8 4\n65535\n"):]
    data = header.encode() + body[: len(body) - cut] + noise
    _check(read_bumblebee_raw, tmp_path_factory.mktemp("pgm") / "f.pgm", data)


@settings(FUZZ, max_examples=20)
@given(data=st.binary(max_size=200))
def test_bumblebee_pgm_random_bytes(tmp_path_factory, data: bytes):
    _check(read_bumblebee_raw, tmp_path_factory.mktemp("pgm") / "f.pgm", data)


# ----------------------------------------------------------------------------- UBX, mixed
# Issue 19: UBX streams and UBX + NMEA + garbage. Frames come from pyubx2's UBXMessage
# (valid checksums), so the fuzzing reaches the decoder, not only the framer.


def _ubx_frames() -> list[bytes]:
    from datetime import UTC, datetime

    from pyubx2 import GET, UBXMessage

    t0 = datetime(2024, 5, 6, 7, 8, 9, tzinfo=UTC)
    out = []
    for k in range(4):
        out.append(UBXMessage("NAV", "NAV-PVT", GET, iTOW=1000 * k, year=t0.year,
                              month=t0.month, day=t0.day, hour=t0.hour, min=t0.minute,
                              second=t0.second + k, validDate=1, validTime=1, fixType=3,
                              gnssFixOk=1, numSV=9, lat=45 + 1e-5 * k, lon=15.0,
                              height=100_000, hMSL=60_000, hAcc=1500, vAcc=2500).serialize())
        out.append(UBXMessage("NAV", "NAV-HPPOSLLH", GET, iTOW=1000 * k, lat=45 + 1e-5 * k,
                              lon=15.0, height=100_000, hMSL=60_000, hAcc=140,
                              vAcc=200).serialize())
    out.append(UBXMessage("NAV", "NAV-TIMEGPS", GET, iTOW=0, week=2300, leapS=18,
                          towValid=1, weekValid=1, leapSValid=1).serialize())
    return out


@st.composite
def ubx_stream(draw) -> bytes:
    frames = _ubx_frames()
    nmea = [ln.encode() + b"\r\n" for ln in SAMPLES["nmea"][1].splitlines()]
    parts = draw(st.lists(st.sampled_from(frames + nmea) | st.binary(max_size=24),
                          min_size=0, max_size=14))
    data = bytearray(b"".join(parts))
    for _ in range(draw(st.integers(0, 3))):  # flip, cut or insert bytes
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["flip", "cut", "insert"]))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut":
            del data[i:]
        else:
            data[i:i] = draw(st.sampled_from([b"\xb5b", b"$", b"#", b"\n", b"\xb5b\x01\x07"]))
    return bytes(data)


@pytest.mark.parametrize("name", ["log.ubx", "log.log", "log.nmea"])
def test_ubx_and_mixed_streams(tmp_path_factory, name: str):
    pytest.importorskip("pyubx2")
    from geovo.io.gps import read_gps

    path = tmp_path_factory.mktemp("ubx") / name

    @settings(FUZZ, max_examples=30)
    @given(data=ubx_stream())
    def run(data: bytes) -> None:
        _check(lambda p: read_gps(p), path, data)
        _check(lambda p: read_gps(p, "ubx"), path, data)

    run()
