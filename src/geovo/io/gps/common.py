"""What every GPS reader shares: reading the bytes, the one-line number parser, dropping
fixes out of time order (receiver logs), and the final validation of fixes (ranges,
strictly increasing time) that builds the GpsTrack.
"""

from __future__ import annotations

import codecs
import os
import re
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from geovo.errors import DataError
from geovo.io.text import strip_bom, to_utf8_bytes
from geovo.types import GpsTrack

_XML_ENCODING = re.compile(rb"(<\?xml[^>]*?encoding\s*=\s*)(?:\"[^\"]*\"|'[^']*')")
_DEFAULT_T0 = datetime(2000, 1, 1, tzinfo=UTC)


class GpsDataWarning(UserWarning):
    """Input problems that were handled (skipped NMEA sentences): worth telling the user."""


def _read(path: str | os.PathLike) -> tuple[Path, bytes]:
    """The file as BOM-less UTF-8 bytes with newline line ends (UTF-16 with a BOM converted)."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: GPS file not found")
    raw = p.read_bytes()
    data = to_utf8_bytes(raw, p, "GPS log")
    if strip_bom(raw)[1] != "utf-8":
        # The bytes are UTF-8 now, so an XML declaration must no longer claim UTF-16.
        data = _XML_ENCODING.sub(rb'\1"UTF-8"', data, count=1)
    m = _XML_ENCODING.match(data.lstrip()[:200])
    if m is not None:
        name = m.group(0)[len(m.group(1)):].strip(b"\"'").decode("ascii", "replace")
        try:
            codecs.lookup(name)
        except LookupError:
            raise DataError(f"{p}: line 1: unknown XML encoding {name!r}; expected e.g. "
                            "UTF-8") from None
    return p, data


def drop_disorder(path: Path | str, t_s: np.ndarray,
                  line_of: Callable[[int], int]) -> tuple[np.ndarray, list[str]]:
    """Which fixes to keep so that time strictly increases, and the warnings saying why.

    Receiver logs hold fixes that repeat a second or step back (a re-sent epoch, a
    clock glitch): such an isolated fix, one not after the latest kept fix, is
    dropped. A step back is "for good" when more than a tenth of the log's fixes
    (and at least three) come after it and are not after the latest kept fix: the
    receiver's clock was
    reset, so the fixes on both sides belong to different clocks. Such a log is cut
    there and the longest part (most fixes) is kept; the warning names the line of
    each cut. `line_of(i)` gives the line of fix i (only called for the warnings).
    """
    n = t_s.size
    keep = np.zeros(n, dtype=bool)
    part = np.zeros(n, dtype=np.int64)
    repeated: list[int] = []
    backward: list[int] = []
    cuts: list[int] = []
    latest = -np.inf
    k = 0
    for i in range(n):
        ti = t_s[i]
        if ti > latest:
            keep[i] = True
            part[i] = k
            latest = ti
            continue
        behind = np.count_nonzero(t_s[i:] <= latest)
        if behind * 10 > n and behind >= 3:
            k += 1
            cuts.append(i)
            keep[i] = True
            part[i] = k
            latest = ti
        elif ti == latest:
            repeated.append(i)
        else:
            backward.append(i)
    warnings: list[str] = []
    if repeated or backward:
        first = sorted(repeated[:3] + backward[:3])[:3]
        warnings.append(
            f"{path}: dropped {len(repeated) + len(backward)} fixes whose time is not after "
            f"the fix before ({len(repeated)} repeated, {len(backward)} stepping back; first "
            f"at line {', '.join(str(line_of(i)) for i in first)})"
        )
    if cuts:
        sizes = np.bincount(part[keep], minlength=k + 1)
        best = int(np.argmax(sizes))
        chosen = keep & (part == best)
        idx = np.flatnonzero(chosen)
        n_lost = int(keep.sum() - chosen.sum())
        where = ", ".join(f"line {line_of(i)}" for i in cuts[:3])
        warnings.append(
            f"{path}: dropped {n_lost} fixes: the clock jumps back for good at {where} "
            f"({len(cuts) + 1} parts); kept the longest part, lines {line_of(int(idx[0]))}-"
            f"{line_of(int(idx[-1]))} ({idx.size} fixes)"
        )
        keep = chosen
    return keep, warnings


def too_few_fixes(path: Path | str, n_fixes: int, reasons: list[str]) -> DataError:
    """The refusal of a log with fewer than two usable fixes, saying why the rest were not."""
    why = "; ".join(r for r in reasons if r) or "nothing else in the file"
    head = "no usable GPS fixes" if n_fixes == 0 else f"only {n_fixes} usable GPS fix"
    return DataError(f"{path}: {head} (at least 2 are needed): {why}")


def _finish(
    path: Path,
    kind: str,
    t_rel_s: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    hdop: np.ndarray,
    sats: np.ndarray,
    line_no: np.ndarray,
    t0_utc: datetime | None,
) -> GpsTrack:
    """Validate the fixes (ranges, strictly increasing time) and build the track."""
    if t_rel_s.size == 0:
        raise DataError(f"{path}: no GPS fixes found ({kind})")
    bad = ~(np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180))
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(
            f"{path}: line {int(line_no[i])}: fix {i} has lat={float(lat[i])!r}, "
            f"lon={float(lon[i])!r}; "
            "expected finite latitude within [-90, 90] and longitude within [-180, 180] deg"
        )
    bad_h = np.isinf(h)  # NaN is a missing height (2-D evaluation), inf is a broken one
    if bad_h.any():
        i = int(np.argmax(bad_h))
        raise DataError(
            f"{path}: line {int(line_no[i])}: fix {i} has height {float(h[i])!r}; expected a "
            "finite height in metres, or none"
        )
    step = np.nonzero(np.diff(t_rel_s) <= 0)[0]
    if step.size:
        i = int(step[0])
        what = "duplicated" if t_rel_s[i + 1] == t_rel_s[i] else "decreasing"
        raise DataError(
            f"{path}: {what} GPS time: fix {i + 1} (line {int(line_no[i + 1])}) at "
            f"t={t_rel_s[i + 1]:.6g} s after fix {i} (line {int(line_no[i])}) at "
            f"t={t_rel_s[i]:.6g} s; fix times must strictly increase"
        )
    return GpsTrack(
        t_s=t_rel_s - t_rel_s[0], lat_deg=lat, lon_deg=lon, height_m=h, hdop=hdop, sats=sats,
        t0_utc=t0_utc, source=f"{path} ({kind})",
    )


def _number(text: str | None, path: Path, line: int, field: str, optional: bool) -> float:
    if text is None or text.strip() == "":
        if optional:
            return np.nan
        raise DataError(f"{path}: line {line}: missing {field}")
    try:
        return float(text)
    except ValueError:
        raise DataError(
            f"{path}: line {line}: {field}: expected a number, found {text!r}"
        ) from None


# ----------------------------------------------------------------------------- GPX
