"""Write report.html and summary.csv comparing every run of an experiment folder or URL."""

from __future__ import annotations

import sys
from typing import Annotated

import typer


def main(
    directory: Annotated[
        str,
        typer.Argument(help="Experiment output folder, or an fsspec URL such as "
                       "s3://bucket/prefix (credentials and endpoint from the AWS_* environment)."),
    ],
    web_map: Annotated[
        bool,
        typer.Option("--map/--no-map",
                     help="Also write map_<dataset>.html (Leaflet inlined, works offline)."),
    ] = True,
) -> None:
    from geovo.report.experiment_report import write_report

    out = write_report(directory, with_map=web_map)
    print(f"wrote {out} and summary.csv beside it", file=sys.stderr)
