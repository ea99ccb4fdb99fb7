"""Self-contained Leaflet web maps: the vendored Leaflet 1.9.4 inlined into the HTML.

Leaflet (BSD-2-Clause, licence in vendor/leaflet/LICENSE) is read from the
package and written into the page, so a report opened offline still draws its
tracks and logs no error: only the OpenStreetMap tiles are missing. The map
uses no marker icons or layer-control images (which Leaflet would fetch as
files next to the page); points are circle markers. A small hook records any
script error in the element `#map-errors`, so a headless browser can check it.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass, field
from functools import cache
from importlib import resources

import numpy as np

OSM_TILES = "https://tile.openstreetmap.org/{z}/{x}/{y}.png"
OSM_ATTRIBUTION = "&copy; OpenStreetMap contributors"


@cache
def leaflet_assets() -> tuple[str, str]:
    """(css, js) of the vendored Leaflet, the source-map comment removed (no file to fetch)."""
    base = resources.files("geovo.report") / "vendor" / "leaflet"
    css = (base / "leaflet.css").read_text(encoding="utf-8")
    js = (base / "leaflet.js").read_text(encoding="utf-8")
    js = "\n".join(ln for ln in js.splitlines() if not ln.startswith("//# sourceMappingURL"))
    return css, js


@dataclass
class MapLayers:
    """What to draw: lines [(name, color, weight, [[lat, lon], ...], dash)], points, legend."""

    lines: list[dict] = field(default_factory=list)
    points: list[dict] = field(default_factory=list)
    legend: list[tuple[str, str]] = field(default_factory=list)  # (color, label) rows
    legend_note: str = ""

    def add_line(self, name: str, lat_lon_deg: np.ndarray, color: str, weight: float = 3,
                 opacity: float = 0.9, dash: str | None = None, legend: bool = True) -> None:
        ll = np.asarray(lat_lon_deg, dtype=float).reshape(-1, 2)
        ll = ll[np.isfinite(ll).all(axis=1)]
        if len(ll) < 2:
            return
        self.lines.append({"name": name, "color": color, "weight": weight, "opacity": opacity,
                           "dash": dash, "ll": np.round(ll, 7).tolist()})
        if legend:
            self.legend.append((color, name))

    def add_point(self, name: str, lat: float, lon: float, color: str, radius: float = 7) -> None:
        if np.isfinite(lat) and np.isfinite(lon):
            self.points.append({"name": name, "color": color, "radius": radius,
                                "ll": [round(float(lat), 7), round(float(lon), 7)]})
            self.legend.append((color, name))

    def bounds(self) -> list[list[float]] | None:
        pts = [p for ln in self.lines for p in ln["ll"]] + [p["ll"] for p in self.points]
        if not pts:
            return None
        a = np.asarray(pts)
        return [a.min(axis=0).tolist(), a.max(axis=0).tolist()]


# Registered before Leaflet runs, so an error while loading Leaflet is recorded too.
_ERROR_HOOK_JS = """
window.addEventListener('error', function(e){
  document.getElementById('map-errors').textContent += 'error: ' + e.message + '\\n';
});
"""

_INIT_JS = """
(function(){
  var spec = JSON.parse(document.getElementById('%(id)s-data').textContent);
  var map = L.map('%(id)s', {preferCanvas: false});
  var tiles = L.tileLayer(%(tiles)s, {maxZoom: 19, attribution: %(attr)s});
  // Offline the tiles fail to load; keep the tracks and say so once, without an error.
  var noted = false;
  tiles.on('tileerror', function(){
    if (!noted) { noted = true; document.getElementById('%(id)s-note').textContent =
      'Map tiles unavailable (offline?): tracks are drawn without a basemap.'; }
  });
  tiles.addTo(map);
  spec.lines.forEach(function(l){
    L.polyline(l.ll, {color: l.color, weight: l.weight, opacity: l.opacity,
                      dashArray: l.dash}).bindTooltip(l.name, {sticky: true}).addTo(map);
  });
  spec.points.forEach(function(p){
    L.circleMarker(p.ll, {radius: p.radius, color: '#000', weight: 1, fillColor: p.color,
                          fillOpacity: 0.9}).bindTooltip(p.name).addTo(map);
  });
  var legend = L.control({position: 'topright'});
  legend.onAdd = function(){
    var d = L.DomUtil.create('div', 'geovo-legend');
    d.innerHTML = spec.legend_html;
    return d;
  };
  legend.addTo(map);
  L.control.scale({imperial: false}).addTo(map);
  if (spec.bounds) { map.fitBounds(spec.bounds, {padding: [20, 20]}); }
  else { map.setView([0, 0], 2); }
})();
"""

_MAP_CSS = """
.geovo-map{height:560px;width:100%;border:1px solid #ccc}
.geovo-legend{background:rgba(255,255,255,.9);padding:6px 8px;font:12px sans-serif;
border-radius:4px;line-height:1.5}
.geovo-legend i{display:inline-block;width:18px;height:4px;margin-right:6px;vertical-align:middle}
.geovo-map-note{font-size:.85em;color:#666;min-height:1em}
"""


def _legend_html(layers: MapLayers) -> str:
    rows = [f'<i style="background:{html.escape(c)}"></i>{html.escape(label)}'
            for c, label in layers.legend]
    if layers.legend_note:
        rows.append(layers.legend_note)
    return "<br>".join(rows)


def map_fragment(layers: MapLayers, map_id: str = "geovo-map") -> str:
    """A <div> map with Leaflet's CSS and JS inlined; put it at most once in a page."""
    css, js = leaflet_assets()
    spec = {"lines": layers.lines, "points": layers.points, "bounds": layers.bounds(),
            "legend_html": _legend_html(layers)}
    # JSON inside <script type=application/json>: only "</" could end the element early.
    data = json.dumps(spec).replace("</", "<\\/")
    init = _INIT_JS % {"id": map_id, "tiles": json.dumps(OSM_TILES),
                       "attr": json.dumps(OSM_ATTRIBUTION)}
    return (
        f"<style>{css}\n{_MAP_CSS}</style>"
        '<pre id="map-errors" style="color:#900"></pre>'
        f"<script>{_ERROR_HOOK_JS}</script>"
        f"<script>{js}</script>"
        f'<div id="{map_id}" class="geovo-map"></div>'
        f'<div id="{map_id}-note" class="geovo-map-note"></div>'
        f'<script type="application/json" id="{map_id}-data">{data}</script>'
        f"<script>{init}</script>"
    )


# Green (good) -> orange -> red (poor): no pale middle, readable on tiles and on grey.
HDOP_STOPS = ("#1a9850", "#f39c12", "#d73027")


def hdop_colors(hdop: np.ndarray) -> tuple[list[str], float, float]:
    """One hex colour per value over the range of the data (low HDOP = good = green)."""
    from matplotlib.colors import LinearSegmentedColormap, to_hex

    h = np.asarray(hdop, dtype=float)
    ok = np.isfinite(h)
    if not ok.any():
        return ["#000000"] * len(h), float("nan"), float("nan")
    lo, hi = float(np.min(h[ok])), float(np.max(h[ok]))
    span = hi - lo if hi > lo else 1.0
    cmap = LinearSegmentedColormap.from_list("hdop", HDOP_STOPS)
    return ([to_hex(cmap((v - lo) / span)) if np.isfinite(v) else "#888888" for v in h],
            lo, hi)
