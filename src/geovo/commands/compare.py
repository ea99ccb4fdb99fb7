"""Evaluate several VO pose files against one GPS log and tabulate them side by side."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from geovo.commands.evaluate import (
    AlignMethod,
    AlignNOpt,
    AlignOpt,
    AlignStartOpt,
    FormatOpt,
    FramesOpt,
    Geo,
    GeoOpt,
    GpsOpt,
    LowSpeedOpt,
    OffsetOpt,
    OutOpt,
    RangeOpt,
    StepOpt,
    build_config,
    default_out_dir,
)

COMPARE_KEYS = (
    "offset_s",
    "sync_cost",
    "n_intervals",
    "mse_trans_m2",
    "mae_trans_m",
    "mse_rot_deg2",
    "mae_rot_deg",
    "mse_trans_m2_highspeed",
    "mae_trans_m_highspeed",
    "mse_rot_deg2_highspeed",
    "mae_rot_deg_highspeed",
    "scale_error_median",
    "align_rotation_deg",
    "ape_rmse_m",
    "final_drift_percent",
)


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else ("–" if v is None else str(v))


def compare_table_csv(names: list[str], metrics: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["metric", *names])
    for k in COMPARE_KEYS:
        w.writerow([k, *(_fmt(m.get(k)) for m in metrics)])
    return buf.getvalue()


def compare_table_md(names: list[str], metrics: list[dict]) -> str:
    lines = ["| metric | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for k in COMPARE_KEYS:
        lines.append(f"| {k} | " + " | ".join(_fmt(m.get(k)) for m in metrics) + " |")
    return "\n".join(lines) + "\n"


def _unique_names(paths: list[Path]) -> list[str]:
    names, seen = [], {}
    for p in paths:
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", p.stem)
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return names


def main(
    poses: Annotated[list[Path], typer.Argument(help="Two or more VO pose files.")],
    gps: GpsOpt,
    frame_times: FramesOpt = None,
    poses_format: FormatOpt = None,
    frame_step: StepOpt = 1,
    offset: OffsetOpt = None,
    offset_range: RangeOpt = None,
    geo: GeoOpt = Geo.enu,
    align_n: AlignNOpt = 4,
    align_start: AlignStartOpt = 0,
    align: AlignOpt = AlignMethod.auto,
    low_speed: LowSpeedOpt = 1.0,
    out: OutOpt = None,
) -> None:
    """Evaluate several VO pose files against one GPS log and tabulate them side by side."""
    from geovo.io.atomic import atomic_write_text
    from geovo.report.evaluation_output import evaluate_files

    out_dir = out or default_out_dir("compare-")
    names = _unique_names(poses)
    err = Console(stderr=True)
    all_metrics = []
    for name, p in zip(names, poses, strict=True):
        cfg = build_config(poses_format, frame_step, offset, offset_range, geo, align_n,
                           align_start, align, low_speed, p)
        with err.status(f"evaluating {p}"):
            all_metrics.append(evaluate_files(p, gps, frame_times, cfg, out_dir / name))
    atomic_write_text(out_dir / "compare.csv", compare_table_csv(names, all_metrics))
    atomic_write_text(out_dir / "compare.md", compare_table_md(names, all_metrics))
    table = Table(title="geovo compare", header_style="bold")
    table.add_column("metric")
    for n in names:
        table.add_column(n, justify="right")
    for k in COMPARE_KEYS:
        table.add_row(k, *(_fmt(m.get(k)) for m in all_metrics))
    console = Console()
    console.print(table)
    for n, m in zip(names, all_metrics, strict=True):
        for w in m.get("warnings", []):
            console.print(f"[yellow]warning[/yellow] ({n}): {w}")
    console.print(f"results in {out_dir}/ (compare.csv, compare.md, one folder per file)")
