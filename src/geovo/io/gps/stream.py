"""Framing of receiver byte streams: NMEA sentences and u-blox UBX frames, with their offsets.

Real logs are not tidy text: `#` comment lines (gpsd's captures), blank lines,
binary frames (UBX, SiRF, RTCM) between the sentences, sentences cut off by a
reset, two sentences on one line. The scanner walks the bytes once and returns
each NMEA sentence (from `$` to the end of its printable run) and each UBX frame
whose Fletcher checksum is right, with its byte offset, so readers can name the
line of every sentence. A UBX sync pair whose frame does not check out is not
a frame: the scan resumes one byte later (a random 0xB5 0x62 in binary junk
must not swallow the sentences after it). Everything else is skipped junk.

Why geovo frames the bytes itself and not through pyubx2's UBXReader (measured
on the 103 gpsd receiver logs, /work/shared/data/gps-logs/gpsd, pyubx2 1.4.0):
UBXReader(protfilter=NMEA|UBX|RTCM3) missed 14 of the 4873 GGA/RMC sentences
with a valid checksum (5 of 26 in gp-320fw-2019-04-07-coldboot.log, 9 of 260 in
quectel-l76k-dual.log: it reads an NMEA sentence to the next line feed, so a
cut-off sentence takes the good one after it on the same line), and raised a
bare UnicodeDecodeError on 2 logs (ac12_binary.log, quectel-l76k-dual.log)
where a line holds binary bytes. It also reports no offsets.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

UBX_SYNC = b"\xb5\x62"
# A sentence is the printable ASCII run after '$' ('$' itself starts the next one);
# a '#' at the start of a line (after blanks) is a comment to the end of the line.
_TOKEN = re.compile(rb"(?m)^[ \t]*#[^\n]*|\$[\x20-\x23\x25-\x7e]*|\xb5\x62")


@dataclass(frozen=True)
class Frame:
    """One NMEA sentence or UBX frame: kind ("nmea" | "ubx"), byte range, and for NMEA
    whether a line end (or the end of the file) follows it, i.e. it was not cut off."""

    kind: str
    start: int
    end: int
    line_end: bool = True


def ubx_checksum(data: bytes | memoryview) -> tuple[int, int]:
    """8-bit Fletcher checksum (u-blox interface description) over class, id, length, payload."""
    a = b = 0
    for byte in data:
        a = (a + byte) & 0xFF
        b = (b + a) & 0xFF
    return a, b


def _ubx_frame_end(data: bytes, start: int) -> int:
    """End offset of a valid UBX frame starting at `start`, or -1."""
    if start + 8 > len(data):
        return -1
    length = data[start + 4] | (data[start + 5] << 8)
    end = start + 8 + length
    if end > len(data):
        return -1
    if ubx_checksum(memoryview(data)[start + 2 : end - 2]) != (data[end - 2], data[end - 1]):
        return -1
    return end


def scan(data: bytes) -> tuple[list[Frame], int]:
    """All NMEA sentences and valid UBX frames in `data`, and the number of comment lines."""
    frames: list[Frame] = []
    n_comments = 0
    pos = 0
    n = len(data)
    search = _TOKEN.search
    while True:
        m = search(data, pos)
        if m is None:
            break
        start = m.start()
        token = m.group(0)
        if token == UBX_SYNC:
            end = _ubx_frame_end(data, start)
            if end < 0:
                pos = start + 1
                continue
            frames.append(Frame("ubx", start, end))
            pos = end
        elif token[:1] == b"$":
            end = m.end()
            nxt = data[end : end + 1]
            frames.append(Frame("nmea", start, end, nxt in (b"", b"\n", b"\r")))
            pos = max(end, start + 1)
        else:  # comment
            n_comments += 1
            pos = m.end() + 1
        if pos >= n:
            break
    return frames, n_comments


class LineIndex:
    """Byte offset -> 1-based line number (lines end at '\\n')."""

    def __init__(self, data: bytes) -> None:
        self._nl = np.flatnonzero(np.frombuffer(data, dtype=np.uint8) == 0x0A)

    def line(self, offset: int) -> int:
        return int(np.searchsorted(self._nl, offset, side="right")) + 1

    def lines(self, offsets) -> np.ndarray:
        return np.searchsorted(self._nl, np.asarray(offsets, dtype=np.int64),
                               side="right").astype(np.int64) + 1
