"""The map view: GPS track and aligned VO trajectories on a Leaflet web map (folium).

Map tiles and Leaflet itself are loaded by the viewer's browser. So that the
page stays readable offline, it also carries an inline SVG drawing of the same
tracks (equirectangular metres around the track centre, north up); with tiles
missing the Leaflet lines still show, with Leaflet missing the SVG does.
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
    """A folium map page (OpenStreetMap tiles) plus the offline SVG of the same tracks."""
    import folium

    tracks = ([(reference_label, reference_ll, REFERENCE_COLOR)] if reference_ll is not None
              else [])
    tracks += [(n, ll, COLORS[i % len(COLORS)]) for i, (n, ll) in enumerate(estimates_ll.items())]
    allpts = np.vstack([np.asarray(ll, float) for _, ll, _ in tracks])
    fmap = folium.Map(location=[float(np.nanmean(allpts[:, 0])), float(np.nanmean(allpts[:, 1]))],
                      zoom_start=16, tiles="OpenStreetMap", control_scale=True)
    for name, ll, color in tracks:
        ll = np.asarray(ll, float)
        ll = ll[np.all(np.isfinite(ll), axis=1)]
        folium.PolyLine(ll.tolist(), color=color, weight=4 if color == REFERENCE_COLOR else 3,
                        opacity=0.9, tooltip=name).add_to(fmap)
    fmap.fit_bounds([np.nanmin(allpts, axis=0).tolist(), np.nanmax(allpts, axis=0).tolist()])
    root = fmap.get_root()
    root.header.add_child(folium.Element(f"<title>{html.escape(title)}</title>"))
    fallback = (
        '<div id="offline-tracks" style="font-family:sans-serif;margin:8px">'
        f"<h3>{html.escape(title)} (offline drawing, no map tiles needed)</h3>"
        f"{tracks_svg(reference_ll, estimates_ll, reference_label=reference_label)}</div>"
    )
    root.html.add_child(folium.Element(fallback))
    # The map keeps a fixed height so the offline drawing below stays reachable.
    root.header.add_child(folium.Element(
        "<style>.folium-map{height:70vh!important;position:relative!important}</style>"))
    out = Path(path)
    atomic_write_text(out, root.render())
    return out
