"""Write report.html and summary.csv comparing every run of an experiment folder or URL."""

from __future__ import annotations

import sys
import warnings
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
    from geovo.report.experiment_report import ReportWarning, write_report

    # Skipped runs are told as one line each, whatever the warnings filters say.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ReportWarning)
        out = write_report(directory, with_map=web_map)
    for w in caught:
        if issubclass(w.category, ReportWarning):
            print(f"geovo: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    print(f"wrote {out} and summary.csv beside it", file=sys.stderr)
