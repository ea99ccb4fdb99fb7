"""Write report.html and summary.csv comparing every run of an experiment folder."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer


def main(
    directory: Annotated[Path, typer.Argument(help="Experiment output folder.")],
    web_map: Annotated[
        bool, typer.Option("--map/--no-map", help="Also write map_<dataset>.html (folium).")
    ] = True,
) -> None:
    from geovo.report.experiment_report import ReportWarning, write_report

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ReportWarning)
        out = write_report(directory, with_map=web_map)
    for w in caught:
        if issubclass(w.category, ReportWarning):
            print(f"geovo: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    print(f"wrote {out} and {out.with_name('summary.csv')}", file=sys.stderr)
