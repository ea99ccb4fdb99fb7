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
    check_inputs_exist,
    check_out_dir,
    default_out_dir,
    evaluate_to_folder,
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
    "ape_alignment",
    "ape_*_rmse_m",  # the named APE rows of every input (ape_auto_rmse_m, ape_se3_rmse_m, ...)
    "final_drift_percent",
)


def compare_keys(metrics: list[dict]) -> list[str]:
    """COMPARE_KEYS with the APE pattern replaced by the named keys any input has."""
    from geovo.report.evaluation_output import expand_keys

    keys: list[str] = []
    for k in COMPARE_KEYS:
        for m in metrics:
            keys += [x for x in expand_keys([k], m) if x not in keys]
        if k not in keys and not k.startswith("ape_*"):
            keys.append(k)
    return keys


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else ("–" if v is None else str(v))


def compare_table_csv(names: list[str], metrics: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["metric", *names])
    for k in compare_keys(metrics):
        w.writerow([k, *(_fmt(m.get(k)) for m in metrics)])
    return buf.getvalue()


def compare_table_md(names: list[str], metrics: list[dict]) -> str:
    lines = ["| metric | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for k in compare_keys(metrics):
        lines.append(f"| {k} | " + " | ".join(_fmt(m.get(k)) for m in metrics) + " |")
    return "\n".join(lines) + "\n"


# Files compare writes beside the per-input folders: no input may take their names.
_RESERVED = {"compare.csv", "compare.md"}


def _clean(text: str) -> str:
    """A safe single path component: no separators, never '.' or '..' (dots are stripped)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._")


def _unique_names(paths: list[Path]) -> list[str]:
    """One distinct folder/column name per input, safe inside --out.

    The file stem, prefixed by its parent folder's name when two inputs share a stem;
    a counter settles what is still equal (compared case-insensitively, as macOS and
    Windows file systems do).
    """
    stems = [_clean(p.stem) or "poses" for p in paths]
    low = [s.lower() for s in stems]
    names, taken = [], set(_RESERVED)
    for p, stem in zip(paths, stems, strict=True):
        base = stem
        if low.count(stem.lower()) > 1:
            parent = _clean(p.parent.name or Path.cwd().name)
            base = f"{parent}_{stem}" if parent else stem
        name, i = base, 1
        while name.lower() in taken:
            i += 1
            name = f"{base}_{i}"
        taken.add(name.lower())
        names.append(name)
    return names


def main(
    poses: Annotated[list[Path], typer.Argument(help="Two or more VO pose files.")],
    gps: GpsOpt,
    frame_times: FramesOpt = None,
    poses_format: FormatOpt = None,
    frame_step: StepOpt = None,
    offset: OffsetOpt = None,
    offset_range: RangeOpt = None,
    geo: GeoOpt = Geo.enu,
    align_n: AlignNOpt = 4,
    align_start: AlignStartOpt = 0,
    align: AlignOpt = AlignMethod.auto,
    low_speed: LowSpeedOpt = 1.0,
    out: OutOpt = None,
) -> None:
    """Evaluate several VO pose files against one GPS log and tabulate them side by side.

    Every input gets its own result folder and column (named after the file, with its
    parent folder when two files share a name), always inside --out.
    """
    from geovo.io.atomic import atomic_write_text, replace_dir

    out_dir = out or default_out_dir("compare-")
    names = _unique_names(poses)
    inputs = {"--gps": gps, "--frame-times": frame_times,
              **{f"POSES {i + 1}": p for i, p in enumerate(poses)}}
    check_out_dir(out_dir, "geovo compare", ("compare.csv", "compare.md", *names), inputs)
    check_inputs_exist(gps=gps, frame_times=frame_times)
    for p in poses:
        check_inputs_exist(poses=p)
    cfg = build_config(poses_format, frame_step, offset, offset_range, geo, align_n,
                       align_start, align, low_speed)
    with replace_dir(out_dir, "geovo compare", inputs) as tmp:
        all_metrics = [
            evaluate_to_folder(p, gps, frame_times, cfg, tmp / name, f"evaluating {p}")
            for name, p in zip(names, poses, strict=True)
        ]
        atomic_write_text(tmp / "compare.csv", compare_table_csv(names, all_metrics))
        atomic_write_text(tmp / "compare.md", compare_table_md(names, all_metrics))
    table = Table(title="geovo compare", header_style="bold")
    table.add_column("metric")
    for n in names:
        table.add_column(n, justify="right")
    for k in compare_keys(all_metrics):
        table.add_row(k, *(_fmt(m.get(k)) for m in all_metrics))
    console = Console()
    console.print(table)
    for n, m in zip(names, all_metrics, strict=True):
        for w in m.get("warnings", []):
            console.print(f"[yellow]warning[/yellow] ({n}): {w}")
    console.print(f"results in {out_dir}/ (compare.csv, compare.md, one folder per file)")
