"""The comparison report over an experiment folder: report.html, summary.csv, map pages.

For every dataset one table with rows = metrics and columns = configurations
(the swept values), like the reference study's table, the best value of each
score row highlighted. Only scores get a direction (`direction_of`): a metric
whose name matches SCORE_PATTERNS (errors, drift in percent, RPE/ATE/APE,
MSE/MAE, costs, time per frame, failures) is lower-is-better; every other
metric (settings, angles, offsets, clock parameters, counts, distances) gets no
arrow and no best cell. A run's own `better` entry overrides the rule for its
metric: "higher", "lower", "none" or a target number (closest wins). Below it an
overlay of every configuration's trajectory against the reference (GPS or
ground truth), then per-run figures. report.html embeds every figure as a
base64 PNG and loads nothing from the network; the optional web map is a
separate page per dataset (`map_<dataset>.html`) that also works offline.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
import re
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from geovo.errors import DataError  # noqa: E402
from geovo.experiment.grid import format_value  # noqa: E402
from geovo.experiment.records import ERROR, RESULT, RUN, parse_track  # noqa: E402
from geovo.io.store import Store  # noqa: E402
from geovo.report import html as h  # noqa: E402
from geovo.report.map_view import COLORS, tracks_svg, write_map  # noqa: E402

MAX_RUN_FIGURES = 6
EXTRA_STYLE = """
td.best{background:#c8f0c8;font-weight:bold}td.failed{background:#fbe0e0;color:#900}
table.comparison th{vertical-align:bottom;text-align:center;font-weight:normal}
table.comparison th b{display:block}details{margin:0.5em 0}
.runfigs img{max-width:48%;margin:2px}div.scroll{overflow-x:auto;max-width:100%}
"""


@dataclass
class RunRecord:
    name: str
    dataset: str
    swept: dict[str, Any]
    params: dict[str, Any]
    status: str  # "ok" | "error" | "unfinished"
    run_dir: Store  # the run folder (local or an fsspec URL)
    metrics: dict[str, Any] = field(default_factory=dict)
    better: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    message: str = ""
    warnings: tuple[str, ...] = ()  # what the run's task warned about (result.json)

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={format_value(v)}" for k, v in self.swept.items()) or self.name


def _load_json(folder: Store, name: str) -> dict:
    try:
        return json.loads(folder.read_text(name))
    except ValueError as err:
        raise DataError(f"{folder.location(name)}: not valid JSON ({err})") from None


class ReportWarning(UserWarning):
    """A run folder was skipped (its files have the wrong shape): worth telling the user."""


def _field(where: str, doc: Any, key: str, kind: type | tuple[type, ...], default: Any = None):
    """doc[key] if it has the expected JSON type (default when absent and given), else DataError."""
    if not isinstance(doc, dict):
        raise DataError(f"{where}: expected a JSON object, found {type(doc).__name__}")
    if key not in doc and default is not None:
        return default
    value = doc.get(key)
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        raise DataError(f"{where}: field {key!r}: expected {names}, found {value!r:.60}")
    return value


def _result_record(d: Store) -> RunRecord:
    p = d.location(RESULT)
    r = _load_json(d, RESULT)
    return RunRecord(_field(p, r, "name", str), _field(p, r, "dataset", str),
                     _field(p, r, "swept", dict, {}), _field(p, r, "params", dict, {}), "ok", d,
                     _field(p, r, "metrics", dict, {}), _field(p, r, "better", dict, {}),
                     _field(p, r, "outputs", dict, {}),
                     warnings=tuple(str(w) for w in _field(p, r, "warnings", list, [])))


def _unfinished_record(d: Store) -> RunRecord:
    p = d.location(RUN)
    run = _load_json(d, RUN)
    dataset = _field(p, _field(p, run, "dataset", dict), "name", str)
    status, msg = "unfinished", "no result.json"
    if d.exists(ERROR):
        e = _load_json(d, ERROR)
        if not isinstance(e, dict):
            e = {}
        status, msg = "error", f"{e.get('error_type', 'error')}: {e.get('message', '')}"
    return RunRecord(_field(p, run, "name", str), dataset, _field(p, run, "swept", dict, {}),
                     _field(p, run, "params", dict, {}), status, d, message=msg)


def _warnings_block(recs: list[RunRecord]) -> str:
    """The runs' own warnings (GPS gaps, an uncertain offset, a floor without effect...),
    each text once with the runs that gave it; folded, so a big grid stays readable."""
    runs_of: dict[str, list[str]] = {}
    for r in recs:
        for w in r.warnings:
            runs_of.setdefault(w, []).append(r.name)
    if not runs_of:
        return ""
    items = "".join(
        f"<div class='warn'>{html.escape(w)} <small>({len(names)} of {len(recs)} runs: "
        f"{html.escape(', '.join(names))})</small></div>" for w, names in runs_of.items())
    n = sum(len(v) for v in runs_of.values())
    return f"<details><summary>Warnings of the runs ({n})</summary>{items}</details>"


def collect(exp_dir: str | Path | Store) -> list[RunRecord]:
    """Every run folder of the experiment, in grid order when experiment.json lists it.

    `exp_dir` may be an fsspec URL (s3://bucket/prefix): everything is read through it.
    A run whose result.json/run.json is valid JSON of the wrong shape is skipped with
    a ReportWarning naming the file, so one damaged run does not hide the others.
    """
    root = exp_dir if isinstance(exp_dir, Store) else Store(exp_dir)
    if not root.isdir():
        raise DataError(f"{root}: not a folder")
    present = set(root.subdirs())
    if root.exists("experiment.json"):
        doc = _load_json(root, "experiment.json")
        names = doc.get("runs", []) if isinstance(doc, dict) else None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DataError(f"{root.location('experiment.json')}: field 'runs': expected a list "
                            "of run folder names")
        dirs = [root.child(n) for n in names if n in present]
    else:
        dirs = [root.child(n) for n in sorted(present) if root.exists(f"{n}/{RUN}")]
    records = []
    skipped: list[str] = []
    for d in dirs:
        try:
            if d.exists(RESULT):
                records.append(_result_record(d))
            elif d.exists(RUN):
                records.append(_unfinished_record(d))
        except DataError as err:
            skipped.append(f"{d.name}: {err}")
            warnings.warn(f"skipped run {d.name}: {err}", ReportWarning, stacklevel=2)
    if not records:
        why = f" ({len(skipped)} skipped, first {skipped[0]})" if skipped else ""
        raise DataError(f"{root}: no run folders (with run.json/result.json) found{why}")
    return records


def _numeric(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def metric_names(records: list[RunRecord]) -> list[str]:
    """Scalar numeric metrics, in order of first appearance."""
    names: list[str] = []
    for r in records:
        for k, v in r.metrics.items():
            if _numeric(v) is not None and k not in names:
                names.append(k)
    return names


# Which metrics are scores (lower is better), by the last part of their name
# ("gt.ape_se3_rmse_m" -> "ape_se3_rmse_m"). A rule, not a list of exceptions: a metric that
# matches none of these (vo.key_frames, gps.align_heading_deg, gps.clock_t0_s, ...) is not
# ranked at all, so a new setting can never get a "best" cell by accident.
SCORE_PATTERNS: tuple[str, ...] = (
    r"(^|_)(ape|rpe|ate|rmse|mse|mae)(_|$)",  # pose errors, Table I's MSE/MAE of Δs, Δφ
    r"(^|_)err(or)?(_|$)",  # kitti_t_err_percent, scale_error_iqr, ...
    r"(^|_)drift_(percent|pct)$",  # final drift over the distance (not clock_drift_ppm)
    r"(^|_)cost(_|$)",  # sync_cost, ...
    r"(^|_)ms_per_frame$",  # time per frame
    r"(^|_)failures$",  # frames the VO lost
)
_SCORE_RE = re.compile("|".join(f"(?:{p})" for p in SCORE_PATTERNS))
# Diagnostics that contain a score's word but are none: the offset's runner-up (its cost
# ratio is higher when the minimum is clearer; its position RMS says nothing of the run).
NOT_SCORE_PATTERNS: tuple[str, ...] = (r"(^|_)runner_up(_|$)",)
_NOT_SCORE_RE = re.compile("|".join(f"(?:{p})" for p in NOT_SCORE_PATTERNS))


def is_score(metric: str) -> bool:
    """Whether a metric name is a score by SCORE_PATTERNS (lower is better)."""
    leaf = metric.rsplit(".", 1)[-1]
    return _SCORE_RE.search(leaf) is not None and _NOT_SCORE_RE.search(leaf) is None


def direction_of(metric: str, records: list[RunRecord]) -> Any:
    """"lower"/"higher"/"none"/a target: the runs' own `better` entry, else the score rule."""
    given = next((r.better[metric] for r in records if metric in r.better), None)
    if given is not None:
        return given
    return "lower" if is_score(metric) else "none"


def best_columns(values: list[float | None], better: Any) -> set[int]:
    """Indices of the best finite values of one row (ties all win); none if not comparable."""
    idx = [i for i, v in enumerate(values) if v is not None]
    if len(idx) < 2 or better == "none":
        return set()
    vals = np.array([values[i] for i in idx])
    if better == "higher":
        score = -vals
    elif isinstance(better, int | float) and not isinstance(better, bool):
        score = np.abs(vals - float(better))
    else:
        score = vals
    if np.ptp(score) == 0:
        return set()  # every configuration equal: nothing to highlight
    best = score.min()
    return {i for i, s in zip(idx, score, strict=True) if s <= best + 1e-12 * max(1, abs(best))}


def comparison_table(records: list[RunRecord]) -> str:
    """Rows = metrics, columns = configurations; best value per row highlighted."""
    names = metric_names(records)
    head = ["<table class='comparison'><tr><th>metric</th>"]
    for r in records:
        cells = "".join(f"<b>{html.escape(k)}={html.escape(format_value(v))}</b>"
                        for k, v in r.swept.items()) or f"<b>{html.escape(r.name)}</b>"
        head.append(f"<th title='{html.escape(r.name)}'>{cells}</th>")
    rows = ["".join(head) + "</tr>"]
    status = ["<tr><td>status</td>"]
    for r in records:
        cls = "" if r.status == "ok" else " class='failed'"
        status.append(f"<td{cls} title='{html.escape(r.message)}'>{html.escape(r.status)}</td>")
    rows.append("".join(status) + "</tr>")
    for m in names:
        better = direction_of(m, records)
        vals = [_numeric(r.metrics.get(m)) for r in records]
        best = best_columns(vals, better)
        hint = {"lower": "↓", "higher": "↑", "none": ""}.get(better, f"→{better}")
        cells = [f"<tr><td>{html.escape(m)} {html.escape(str(hint))}</td>"]
        for i, v in enumerate(vals):
            cls = " class='best'" if i in best else ""
            cells.append(f"<td{cls}>{'–' if v is None else f'{v:.4g}'}</td>")
        rows.append("".join(cells) + "</tr>")
    return "".join(rows) + "</table>"


def _track(r: RunRecord, key: str) -> dict[str, np.ndarray] | None:
    rel = r.outputs.get(key)
    if not rel or not r.run_dir.exists(rel):
        return None
    return parse_track(r.run_dir.read_text(rel), r.run_dir.location(rel))


# Track pairs a run may provide: (output-key suffix, default reference label).
TRACK_SETS = (("", "reference"), ("_gt", "ground truth"))


def _label(records: list[RunRecord], suffix: str, default: str) -> str:
    return next((str(r.outputs[k]) for r in records if (k := f"reference_label{suffix}")
                 in r.outputs), default)


def overlay_figure(records: list[RunRecord], dataset: str, suffix: str = "",
                   ref_label: str = "reference"):
    """Plan view of all configurations' estimates over the first available reference."""
    fig, ax = plt.subplots(figsize=(7.5, 6))
    ref_drawn = False
    for i, r in enumerate(records):
        est = _track(r, f"track_estimate{suffix}")
        if est is None:
            continue
        if not ref_drawn:
            ref = _track(r, f"track_reference{suffix}")
            if ref is not None:
                ax.plot(ref["x_m"], ref["y_m"], "k-", lw=2.5, label=ref_label)
                ref_drawn = True
        ax.plot(est["x_m"], est["y_m"], "-", color=COLORS[i % len(COLORS)], lw=1.2,
                label=r.label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{dataset}: all configurations vs {ref_label} (plan view)")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def run_figure(r: RunRecord, suffix: str = "", ref_label: str = "reference"):
    """Plan view and position error along the run, when its tracks exist."""
    est, ref = _track(r, f"track_estimate{suffix}"), _track(r, f"track_reference{suffix}")
    if est is None:
        return None
    same_length = ref is not None and len(ref["x_m"]) == len(est["x_m"])
    fig, axes = plt.subplots(1, 2 if same_length else 1, figsize=(10 if same_length else 5, 4),
                             squeeze=False)
    axes = axes[0]
    if ref is not None:
        axes[0].plot(ref["x_m"], ref["y_m"], "k-", lw=2, label=ref_label)
    axes[0].plot(est["x_m"], est["y_m"], "-", color=COLORS[0], label="estimate")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].set(xlabel="x [m]", ylabel="y [m]", title=f"plan view vs {ref_label}")
    axes[0].legend(fontsize=8)
    if same_length:
        e = np.hypot(est["x_m"] - ref["x_m"], est["y_m"] - ref["y_m"])
        axes[1].plot(e, color=COLORS[1])
        axes[1].set(xlabel="pose", ylabel="horizontal error [m]", title="position error")
    for a in axes:
        a.grid(alpha=0.3)
    fig.suptitle(r.name, fontsize=9)
    fig.tight_layout()
    return fig


def _png(fig) -> bytes:
    png = h.figure_to_png(fig, dpi=90)
    plt.close(fig)
    return png


def _run_pngs(r: RunRecord) -> list[str]:
    """Figure files of a run (keys relative to its folder)."""
    figs = r.outputs.get("figures")
    if isinstance(figs, list):
        keys = [str(f) for f in figs if r.run_dir.exists(str(f))]
    else:
        keys = [k for k in r.run_dir.files() if k.endswith(".png")]
    return keys[:MAX_RUN_FIGURES]


def summary_csv(records: list[RunRecord]) -> str:
    """One row per run: name, dataset, status, every parameter, every metric, the error."""
    params: list[str] = []
    for r in records:
        params += [k for k in r.params if k not in params]
    metrics = metric_names(records)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run", "dataset", "status", *params, *metrics, "message"])
    for r in records:
        w.writerow([r.name, r.dataset, r.status, *(r.params.get(k, "") for k in params),
                    *("" if (v := _numeric(r.metrics.get(m))) is None else repr(v)
                      for m in metrics), r.message])
    return buf.getvalue()


def _write_map(root: Store, name: str, ref_ll, est_ll, title: str) -> None:
    """The map page through the store: rendered to a local file, then written atomically."""
    with tempfile.TemporaryDirectory(prefix="geovo-map-") as tmp:
        local = Path(tmp) / name
        write_map(local, ref_ll, est_ll, title=title)
        root.write_bytes(name, local.read_bytes())


def write_report(exp_dir: str | Path | Store, with_map: bool = True) -> Path | str:
    """Write report.html, summary.csv (and map_<dataset>.html) into the experiment folder.

    Returns the location of report.html (a path, or a URL for remote folders).
    """
    root = exp_dir if isinstance(exp_dir, Store) else Store(exp_dir)
    records = collect(root)
    by_ds: dict[str, list[RunRecord]] = {}
    for r in records:
        by_ds.setdefault(r.dataset, []).append(r)
    n_ok = sum(r.status == "ok" for r in records)
    body = [f"<style>{EXTRA_STYLE}</style>",
            f"<p>{len(records)} runs, {n_ok} finished, {len(records) - n_ok} failed or "
            f"unfinished; folder <code>{html.escape(str(root))}</code>. "
            "Best value per score row in green (arrow: lower/higher is better, or target); "
            "settings, angles, offsets and clock parameters are not scores and get "
            "none.</p>"]
    for ds, recs in by_ds.items():
        body.append(f"<h2 id='ds-{html.escape(ds)}'>Dataset {html.escape(ds)}</h2>")
        body.append(f"<div class='scroll'>{comparison_table(recs)}</div>")
        for r in recs:
            if r.status != "ok":
                body.append(f"<div class='warn'>{html.escape(r.name)}: "
                            f"{html.escape(r.message)}</div>")
        body.append(_warnings_block(recs))
        for suffix, default in TRACK_SETS:
            if any(_track(r, f"track_estimate{suffix}") is not None for r in recs):
                label = _label(recs, suffix, default)
                body.append(f"<h3>Trajectories of all configurations vs {html.escape(label)}"
                            "</h3>")
                fig = overlay_figure(recs, ds, suffix, label)
                body.append(h.img_tag(_png(fig), f"overlay {ds} vs {label}"))
        geo = {r.label: t for r in recs
               if (t := _track(r, "track_estimate_wgs84")) is not None}
        if geo:
            ref = next((t for r in recs if (t := _track(r, "track_reference_wgs84"))
                        is not None), None)
            ref_ll = None if ref is None else np.column_stack([ref["lat_deg"], ref["lon_deg"]])
            est_ll = {k: np.column_stack([t["lat_deg"], t["lon_deg"]]) for k, t in geo.items()}
            body.append("<h3>Geo-referenced tracks (north up)</h3>")
            body.append(tracks_svg(ref_ll, est_ll))
            if with_map:
                map_name = f"map_{ds}.html"
                _write_map(root, map_name, ref_ll, est_ll, f"{ds}: GPS and aligned VO")
                body.append(f"<p>Web map (tiles from OpenStreetMap when online): "
                            f"<a href='{html.escape(map_name)}'>{html.escape(map_name)}</a></p>")
        body.append("<h3>Per-run figures</h3>")
        for r in recs:
            imgs = []
            for suffix, default in TRACK_SETS:
                if r.status == "ok" and (fig := run_figure(
                        r, suffix, _label([r], suffix, default))) is not None:
                    imgs.append(h.img_tag(_png(fig), r.name))
            imgs += [h.img_tag(r.run_dir.read_bytes(k), k.rsplit("/", 1)[-1])
                     for k in _run_pngs(r)]
            if imgs:
                is_open = " open" if len(recs) <= 8 else ""
                body.append(f"<details{is_open}><summary>{html.escape(r.name)}</summary>"
                            f"<div class='runfigs'>{''.join(imgs)}</div></details>")
    root.write_text("summary.csv", summary_csv(records))
    root.write_text("report.html", h.page(f"geovo experiment report: {root.name}",
                                          "".join(body)))
    return root.location("report.html") if root.remote else root.local_path("report.html")
