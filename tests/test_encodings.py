"""Issue 9, class 6: every text reader reads UTF-8 with BOM, CRLF and UTF-16 (BOM) alike.

The reference is the same reader on the plain UTF-8/LF file: the numbers must
be identical, because only the byte encoding changed.
"""

from __future__ import annotations

import codecs
from pathlib import Path

import pytest

from geovo.errors import DataError
from geovo.io.text import decode_text
from reader_samples import SAMPLES, same

ENCODINGS = {
    "utf8-bom": lambda s: codecs.BOM_UTF8 + s.encode("utf-8"),
    "crlf": lambda s: s.replace("\n", "\r\n").encode("utf-8"),
    "bom-crlf": lambda s: codecs.BOM_UTF8 + s.replace("\n", "\r\n").encode("utf-8"),
    "utf16-le": lambda s: s.encode("utf-16"),  # Python writes the BOM, native (LE) order
    "utf16-be-crlf": lambda s: codecs.BOM_UTF16_BE + s.replace("\n", "\r\n").encode("utf-16-be"),
    "cr-only": lambda s: s.replace("\n", "\r").encode("utf-8"),
}


@pytest.mark.parametrize("enc", sorted(ENCODINGS))
@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_reader_accepts_encoding(tmp_path: Path, kind: str, enc: str):
    name, text, read = SAMPLES[kind]
    plain = tmp_path / "plain" / name
    plain.parent.mkdir()
    plain.write_bytes(text.encode("utf-8"))
    other = tmp_path / enc / name
    other.parent.mkdir()
    other.write_bytes(ENCODINGS[enc](text))
    assert same(read(plain), read(other))


def test_bom_in_calib_txt_is_not_part_of_p0(tmp_path: Path):
    from geovo.io.datasets.kitti_odometry import read_kitti_calib

    _, text, _ = SAMPLES["calib_txt"]
    p = tmp_path / "calib.txt"
    p.write_bytes(codecs.BOM_UTF8 + text.encode())
    assert "P0" in read_kitti_calib(p)


def test_utf16_without_bom_is_named_not_misread():
    data = "0.1\n0.2\n".encode("utf-16-le")
    with pytest.raises(DataError, match="UTF-16 without a byte-order mark"):
        decode_text(data, "times.txt", "frame times")
