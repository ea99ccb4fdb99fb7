"""The map view: GPS track and aligned VO trajectories on a Leaflet web map.

Leaflet is vendored and inlined into the page (report/leaflet_map.py); only the
map tiles come from the network, so offline the tracks still draw, without a
basemap. The page also carries an inline SVG drawing of the same tracks
(equirectangular metres around the track centre, north up) that the
experiment report embeds too.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from geovo.io.atomic import atomic_write_text

COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
          "#17becf", "#bcbd22", "#7f7f7f"]
REFERENCE_COLOR = "#000000"
EARTH_R_M = 6378137.0


def _to_xy_m(lat_lon_deg: np.ndarray, lat0_deg: float, lon0_deg: float) -> np.ndarray:
    lat0 = math.radians(lat0_deg)
    x = np.radians(lat_lon_deg[:, 1] - lon0_deg) * EARTH_R_M * math.cos(lat0)
    y = np.radians(lat_lon_deg[:, 0] - lat0_deg) * EARTH_R_M
    return np.column_stack([x, y])


def tracks_svg(
    reference_ll: np.ndarray | None,
    estimates_ll: dict[str, np.ndarray],
    width_px: int = 520,
    reference_label: str = "GPS",
) -> str:
    """An inline SVG of the tracks with a scale bar and legend; needs no network."""
    tracks = ([(reference_label, reference_ll, REFERENCE_COLOR)] if reference_ll is not None
              else [])
    tracks += [(n, ll, COLORS[i % len(COLORS)]) for i, (n, ll) in enumerate(estimates_ll.items())]
    tracks = [(n, np.asarray(ll, float), c) for n, ll, c in tracks if len(ll)]
    if not tracks:
        return "<p>No geo-referenced track.</p>"
    allpts = np.vstack([ll for _, ll, _ in tracks])
    lat0, lon0 = float(np.nanmean(allpts[:, 0])), float(np.nanmean(allpts[:, 1]))
    xy = [(n, _to_xy_m(ll, lat0, lon0), c) for n, ll, c in tracks]
    pts = np.vstack([p for _, p, _ in xy])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    span_m = max(float(np.max(hi - lo)), 1.0)
    margin = 20
    scale = (width_px - 2 * margin) / span_m
    height_px = int((hi[1] - lo[1]) * scale) + 2 * margin + 20 * (len(xy) + 1)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width_px}" height="{height_px}" '
           f'viewBox="0 0 {width_px} {height_px}" role="img" class="track-svg" '
           'style="background:#fafafa;border:1px solid #ccc">']
    for name, p, color in xy:
        sx = margin + (p[:, 0] - lo[0]) * scale
        sy = margin + (hi[1] - p[:, 1]) * scale  # north up
        ok = np.isfinite(sx) & np.isfinite(sy)
        coords = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(sx[ok], sy[ok], strict=True))
        w = 2.5 if color == REFERENCE_COLOR else 1.5
        out.append(f'<polyline fill="none" stroke="{color}" stroke-width="{w}" '
                   f'points="{coords}"><title>{html.escape(name)}</title></polyline>')
    # Scale bar of a round length near a fifth of the span.
    bar_m = 10 ** math.floor(math.log10(span_m / 5))
    bar_m *= 5 if span_m / 5 / bar_m >= 5 else (2 if span_m / 5 / bar_m >= 2 else 1)
    y0 = int((hi[1] - lo[1]) * scale) + margin + 10
    out.append(f'<line x1="{margin}" y1="{y0}" x2="{margin + bar_m * scale:.1f}" y2="{y0}" '
               'stroke="#333" stroke-width="3"/>')
    out.append(f'<text x="{margin + bar_m * scale + 6:.1f}" y="{y0 + 4}" font-size="12">'
               f"{bar_m:g} m (north up)</text>")
    for i, (name, _, color) in enumerate(xy):
        y = y0 + 20 * (i + 1)
        out.append(f'<rect x="{margin}" y="{y - 8}" width="14" height="4" fill="{color}"/>')
        out.append(f'<text x="{margin + 20}" y="{y - 3}" font-size="12">'
                   f"{html.escape(name)}</text>")
    out.append("</svg>")
    return "\n".join(out)


def write_map(
    path: str | Path,
    reference_ll: np.ndarray | None,
    estimates_ll: dict[str, np.ndarray],
    title: str = "Trajectories",
    reference_label: str = "GPS",
) -> Path:
    """A Leaflet map page (OpenStreetMap tiles when online) plus the SVG of the same tracks.

    Leaflet itself is inlined (report/leaflet_map.py), so offline the lines still draw.
    """
    from geovo.report.html import page
    from geovo.report.leaflet_map import MapLayers, map_fragment

    layers = MapLayers()
    if reference_ll is not None:
        layers.add_line(reference_label, reference_ll, REFERENCE_COLOR, weight=4)
    for i, (name, ll) in enumerate(estimates_ll.items()):
        layers.add_line(name, ll, COLORS[i % len(COLORS)], weight=3)
    fallback = (
        '<div id="offline-tracks" style="font-family:sans-serif;margin:8px">'
        "<h3>The same tracks as a drawing (north up)</h3>"
        f"{tracks_svg(reference_ll, estimates_ll, reference_label=reference_label)}</div>"
    )
    out = Path(path)
    atomic_write_text(out, page(title, map_fragment(layers) + fallback))
    return out
