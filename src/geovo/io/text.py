"""One place that turns a user's text file into a Python string, whatever editor wrote it.

Readers of calib.txt, times, poses, GPS logs and YAML files all call `decode_text`
(or `read_text`), so they accept the same encodings: UTF-8 with or without a BOM,
and UTF-16 little- or big-endian with its BOM (what Windows Notepad and Excel's
"Unicode text" write). Line ends `\\r\\n` and `\\r` become `\\n`. UTF-16 without a
BOM is not guessed: its NUL bytes are reported instead of being misread. Text
that decodes in none of these is a DataError naming the file and the line.
"""

from __future__ import annotations

import codecs
import os
from pathlib import Path

from geovo.errors import DataError

_BOMS = (
    (codecs.BOM_UTF8, "utf-8"),
    (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)


def strip_bom(data: bytes) -> tuple[bytes, str]:
    """(bytes without the BOM, the encoding the BOM names; 'utf-8' when there is none)."""
    for bom, enc in _BOMS:
        if data.startswith(bom):
            return data[len(bom):], enc
    return data, "utf-8"


def to_utf8_bytes(data: bytes, path: str | os.PathLike, what: str) -> bytes:
    """The file's bytes as BOM-less UTF-8 with `\\n` line ends (for byte-level parsers)."""
    body, enc = strip_bom(data)
    if enc == "utf-8":
        if b"\r" in body:
            body = body.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        return body
    return decode_text(data, path, what).encode("utf-8")


def decode_text(data: bytes, path: str | os.PathLike, what: str) -> str:
    """Decode a text file's bytes (module doc); line ends normalised to `\\n`."""
    body, enc = strip_bom(data)
    try:
        text = body.decode(enc)
    except UnicodeDecodeError as err:
        line = body[: err.start].count(b"\n") + 1
        hint = ""
        if enc == "utf-8" and b"\x00" in body[:200]:
            hint = " (looks like UTF-16 without a byte-order mark; save it as UTF-8)"
        raise DataError(f"{path}: line {line}: not UTF-8 or UTF-16 text ({what}){hint}") from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        hint = " (looks like UTF-16 without a byte-order mark; save it as UTF-8)" if (
            enc == "utf-8" and body.count(b"\x00") * 3 > len(body)) else ""
        raise DataError(f"{path}: line {line}: NUL character in a text file ({what}){hint}")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def read_text(path: str | os.PathLike, what: str) -> str:
    """Read and decode a text file; a missing file is a DataError naming `what`."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: {what} file not found")
    try:
        data = p.read_bytes()
    except OSError as err:
        raise DataError(f"{p}: cannot read {what} file: {err.strerror or err}") from None
    return decode_text(data, p, what)
