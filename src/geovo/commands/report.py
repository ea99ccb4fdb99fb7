"""Write report.html and summary.csv comparing every run of an experiment folder."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer


def main(
    directory: Annotated[Path, typer.Argument(help="Experiment output folder.")],
    web_map: Annotated[
        bool,
        typer.Option("--map/--no-map",
                     help="Also write map_<dataset>.html (Leaflet inlined, works offline)."),
    ] = True,
) -> None:
    from geovo.report.experiment_report import write_report

    out = write_report(directory, with_map=web_map)
    print(f"wrote {out} and {out.with_name('summary.csv')}", file=sys.stderr)
