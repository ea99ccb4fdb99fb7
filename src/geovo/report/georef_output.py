"""From an evaluation to georeferenced outputs: per-frame table, track files and the web map.

`georef_products` turns an `EvaluationResult` (offset, clock rate, aligned VO
in the local frame) plus the frame-time file into WGS84 (METHOD §8);
`write_georef` writes frames_georef.csv, tracks.geojson, tracks.kml and vo.gpx;
`evaluation_map` is the evaluate report's map: GPS coloured by HDOP, aligned
VO, the start and the GPS fixes of the alignment window.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from geovo.evaluation import EvaluationResult
from geovo.georef import (
    FrameGeoref,
    Timing,
    georeference_frames,
    local_origin,
    projector,
    timing_from_metrics,
    to_wgs84,
    utc_iso_ms,
)
from geovo.io.geoexport import Projector, write_georef_files
from geovo.metrics import ape_keys
from geovo.report.leaflet_map import MapLayers, hdop_colors, map_fragment

GPS_COLOR = "#000000"
VO_COLOR = "#d62728"
WINDOW_COLOR = "#1f77b4"
START_COLOR = "#9467bd"
FUSED_COLOR = "#1f77b4"  # as report.fuse_output


@dataclass(frozen=True)
class GeorefProducts:
    timing: Timing
    frames: FrameGeoref
    vo_wgs84: tuple[np.ndarray, np.ndarray, np.ndarray]  # lat, lon, h of every VO pose
    vo_times_utc: np.ndarray | None  # ISO 8601 UTC strings of every pose, or None
    crs: str | None
    project: Projector | None


def evaluation_timing(res: EvaluationResult) -> Timing:
    a = res.config.align
    return timing_from_metrics(res.metrics, a.method, a.n_intervals, a.start_interval)


def georef_products(res: EvaluationResult, frame_times_s: np.ndarray | None,
                    crs: str | None = None, timing: Timing | None = None) -> GeorefProducts:
    """Georeference every frame (or every pose when there is no frame-time file).

    `timing` defaults to the evaluation's own (its offset, clock rate and window).
    """
    project = projector(crs) if crs else None  # fail on a bad CRS before any work
    timing = timing or evaluation_timing(res)
    t_frames = res.vo_times_s if frame_times_s is None else np.asarray(frame_times_s, float)
    frames = georeference_frames(t_frames, timing, res.gps, res.gps_local_m, res.vo_times_s,
                                 res.vo_aligned_m, res.config.geo)
    vo_wgs84 = to_wgs84(res.vo_aligned_m, local_origin(res.gps), res.config.geo)
    vo_utc = utc_iso_ms(res.gps.t0_utc, timing.gps_time_s(res.vo_times_s))
    return GeorefProducts(timing, frames, vo_wgs84, vo_utc, crs, project)


def write_georef(out_dir: str | Path, res: EvaluationResult, prod: GeorefProducts,
                 fused=None) -> list[Path]:
    """The georeferenced files; `fused` (geoexport.FusedLayer) adds the fused columns/track."""
    return write_georef_files(out_dir, prod.frames, res.gps, prod.vo_wgs84, prod.vo_times_utc,
                              prod.project, fused)


def evaluation_map(res: EvaluationResult, prod: GeorefProducts, fused=None) -> str:
    """The map section of the evaluate report (HTML with Leaflet inlined); `fused`
    (geoexport.FusedLayer) adds the fused track."""
    g = res.gps
    layers = MapLayers()
    ll = np.column_stack([g.lat_deg, g.lon_deg])
    colors, lo, hi = hdop_colors(g.hdop)
    window = prod.timing.align_window
    if window is not None:
        idx = np.flatnonzero(res.overlap)
        a, b = window[0], min(window[1] + 1, len(idx) - 1)
        if 0 <= a < b:
            layers.add_line(f"alignment window (GPS intervals {window[0]}-{window[1]})",
                            ll[idx[a:b + 1]], WINDOW_COLOR, weight=16, opacity=0.6)
    for i in range(len(g) - 1):
        # Each segment takes the colour of the fix it starts from.
        layers.add_line(f"GPS fix {i}, HDOP {g.hdop[i]:.2g}", ll[i:i + 2], colors[i],
                        weight=5, legend=False)
    if np.isfinite(lo):
        layers.legend.insert(0, (colors[int(np.nanargmin(g.hdop))], f"GPS, HDOP {lo:.2g} (green)"
                                 f" to {hi:.2g} (red)"))
    else:
        layers.legend.insert(0, (GPS_COLOR, "GPS (no HDOP in the log)"))
    lat, lon, _ = prod.vo_wgs84
    layers.add_line("VO (aligned)", np.column_stack([lat, lon]), VO_COLOR, weight=3)
    if fused is not None:
        f_lat, f_lon, _ = fused.track_wgs84
        layers.add_line(fused.name, np.column_stack([f_lat, f_lon]), FUSED_COLOR, weight=3)
    layers.add_point("start (camera frame 0)", lat[0], lon[0], START_COLOR)
    return map_fragment(layers)


def write_map_page(path: str | Path, res: EvaluationResult, prod: GeorefProducts,
                   title: str, fused=None) -> Path:
    """The evaluation map as a page of its own (for `geovo georef` and `geovo fuse`)."""
    from geovo.io.atomic import atomic_write_text
    from geovo.report.html import page

    out = Path(path)
    atomic_write_text(out, page(title, evaluation_map(res, prod, fused)))
    return out


def resolve_inputs(command: str, from_dir: Path | None, poses: Path | None,
                   gps: Path | None, frame_times: Path | None):
    """(poses, gps, frame_times, evaluate config dict, metrics): the options given, else
    those of the `--from` evaluate folder; georef and fuse share it."""
    from geovo.errors import ConfigError

    inputs: dict = {}
    saved: dict = {}
    metrics: dict = {}
    if from_dir is not None:
        inputs, saved, metrics = read_evaluate_folder(from_dir)

    def path(s: str | None) -> Path | None:
        return Path(s) if s else None

    poses = poses or path(inputs.get("poses"))
    gps = gps or path(inputs.get("gps"))
    frame_times = frame_times or path(inputs.get("frame_times"))
    if poses is None or gps is None:
        raise ConfigError(f"{command} needs --poses and --gps (or --from an evaluate folder)")
    return poses, gps, frame_times, saved, metrics


def read_evaluate_folder(folder: str | Path) -> tuple[dict, dict, dict]:
    """(inputs, evaluate config dict, metrics) of a `geovo evaluate` output folder."""

    from geovo.errors import DataError

    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: not a folder (expected a `geovo evaluate` output folder)")
    from geovo.io.atomic import MANIFEST, folder_owner

    owner = folder_owner(folder)
    if owner is not None and owner != "geovo evaluate":  # its config.json means something else
        raise DataError(f"{folder}: holds the output of `{owner}` ({MANIFEST}); expected a "
                        "`geovo evaluate` output folder")
    loaded = {}
    for name in ("config.json", "metrics.json"):
        p = folder / name
        if not p.is_file():
            raise DataError(f"{p}: missing; expected a `geovo evaluate` output folder")
        try:
            loaded[name] = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise DataError(f"{p}: not valid JSON ({err})") from None
    cfg, metrics = loaded["config.json"], loaded["metrics.json"]
    cfg_path, metrics_path = folder / "config.json", folder / "metrics.json"
    if not isinstance(cfg, dict) or not isinstance(cfg.get("evaluate"), dict):
        raise DataError(f"{cfg_path}: expected an object with key 'evaluate'")
    inputs = cfg.get("inputs") or {}
    if not isinstance(inputs, dict) or not all(isinstance(v, str) for v in inputs.values()):
        raise DataError(f"{cfg_path}: 'inputs': expected an object of file paths, found "
                        f"{json.dumps(inputs)[:80]}")
    from pydantic import ValidationError

    from geovo.config import EvaluateConfig

    try:
        EvaluateConfig.model_validate(cfg["evaluate"])
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(x) for x in e["loc"])
        raise DataError(f"{cfg_path}: 'evaluate.{where}': {e['msg']}") from None
    if not isinstance(metrics, dict):
        raise DataError(f"{metrics_path}: expected a JSON object")
    # Read back like user input: a file edited by hand or by another tool gives one line.
    _number_field(metrics_path, metrics, "offset_s", required=True)
    _number_field(metrics_path, metrics, "clock_t0_s")
    _number_field(metrics_path, metrics, "camera_t0_s")
    rate = _number_field(metrics_path, metrics, "clock_rate")
    if rate is not None and abs(rate) >= 0.01:
        raise DataError(f"{metrics_path}: 'clock_rate' {rate!r}: expected a rate error below "
                        "0.01 (10,000 ppm)")
    w = metrics.get("align_window")
    if w is not None and not (isinstance(w, list) and len(w) == 2 and all(
            isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in w)
            and w[0] <= w[1]):
        raise DataError(f"{metrics_path}: 'align_window' {json.dumps(w)[:60]}: expected "
                        "[first, last] interval numbers, first <= last")
    return inputs, cfg["evaluate"], metrics


def _number_field(path: Path, obj: dict, key: str, required: bool = False) -> float | None:
    import math

    from geovo.errors import DataError

    v = obj.get(key)
    if v is None and not required:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DataError(f"{path}: {key!r}: expected a finite number, found "
                        f"{json.dumps(v)[:60]}")
    return float(v)


def georef_files(poses_path: str | Path, gps_path: str | Path,
                 frame_times_path: str | Path | None, cfg, timing: Timing, out_dir: str | Path,
                 crs: str | None = None) -> tuple[GeorefProducts, list[Path]]:
    """`geovo georef`: align at the given offset (no search) and write the georeferenced files.

    The spatial alignment is recomputed at `timing.offset_s` with `cfg.align`
    (cheap and deterministic); the time offset search is not run.
    """

    from geovo.evaluation import evaluate, load_inputs
    from geovo.io.atomic import atomic_write_text
    from geovo.io.timestamps import read_frame_times

    if crs:
        projector(crs)  # a bad --crs fails before the work
    traj, track, read_warnings = load_inputs(poses_path, gps_path, frame_times_path, cfg)
    # an offset given by hand is the GPS time of this pose file's frame 0; one from an older
    # metrics.json (g - t_cam) is converted to that meaning, which evaluate's offset has
    t_cam0 = float(traj.timestamps_s[0])
    timing = timing.for_camera_t0(t_cam0)
    offset_frame0_s = float(timing.gps_time_s(np.array([t_cam0]))[0])
    timing = replace(timing, offset_s=offset_frame0_s, camera_t0_s=t_cam0)
    cfg = cfg.model_copy(update={"sync": cfg.sync.model_copy(
        update={"offset_s": offset_frame0_s})})
    res = evaluate(traj, track, cfg)
    frame_times = None if frame_times_path is None else read_frame_times(frame_times_path)
    prod = georef_products(res, frame_times, crs, timing)
    out = Path(out_dir)
    files = write_georef(out, res, prod)
    files.append(write_map_page(out / "map.html", res, prod,
                                f"geovo georef: {Path(poses_path).name}"))
    summary = {
        "inputs": {"poses": os.path.abspath(poses_path), "gps": os.path.abspath(gps_path),
                   "frame_times": os.path.abspath(frame_times_path) if frame_times_path
                   else ""},
        "offset_s": timing.offset_s, "camera_t0_s": timing.camera_t0_s,
        "clock_rate": timing.clock_rate, "clock_t0_s": timing.clock_t0_s,
        "align_window": list(timing.align_window) if timing.align_window else None,
        "crs": crs, "n_frames_georeferenced": len(prod.frames),
        "align_method": res.alignment.method,
        "align_rotation_deg": float(res.alignment.rotation_deg),
        # named by its alignment, as in metrics.json (README "Names of the absolute errors")
        "ape_alignment": res.metrics["ape_alignment"],
        **{k: res.metrics[k] for k in ape_keys(res.metrics)},
        "evaluate": cfg.model_dump(mode="json"),
        "warnings": read_warnings + res.metrics["warnings"],
    }
    atomic_write_text(out / "georef.json", json.dumps(summary, indent=2) + "\n")
    files.append(out / "georef.json")
    return prod, files
