"""The `geovo` command line: parses arguments, calls the library, maps errors to exit codes.

Every known error (GeovoError, a pydantic ValidationError from a config, an
OSError on a user's file) becomes one line on stderr and exit code 1.
"""

from __future__ import annotations

import sys

import typer
from pydantic import ValidationError

from geovo.errors import GeovoError

app = typer.Typer(
    name="geovo",
    help="Stereo visual odometry testbed: run, synchronise with GPS, align, score, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Stereo visual odometry testbed: run, synchronise with GPS, align, score, report."""


def _register() -> None:
    # Imported here so `geovo --help` stays the single place listing commands, in the
    # order of the data flow: datasets -> VO -> evaluation -> experiments.
    from geovo.commands import (
        bag,
        calibrate,
        compare,
        evaluate,
        experiment,
        extract,
        georef,
        gps,
        rectify,
        report,
        run,
        simulate,
    )

    for name, module in (
        ("extract", extract),
        ("calibrate", calibrate),
        ("rectify", rectify),
        ("run", run),
        ("evaluate", evaluate),
        ("georef", georef),
        ("compare", compare),
        ("experiment", experiment),
        ("report", report),
    ):
        app.command(name, help=module.__doc__)(module.main)
    app.add_typer(simulate.app, name="simulate", help=simulate.__doc__)
    app.add_typer(gps.app, name="gps", help=gps.__doc__)
    app.add_typer(bag.app, name="bag", help=bag.__doc__)


_register()


def _one_line(err: BaseException) -> str:
    if isinstance(err, ValidationError):
        parts = []
        for e in err.errors():
            loc = ".".join(str(x) for x in e["loc"]) or "config"
            parts.append(f"{loc}: {e['msg']}")
        return "invalid configuration: " + "; ".join(parts)
    if isinstance(err, OSError) and err.filename:
        return f"{err.filename}: {err.strerror or err}"
    return str(err)


def _warning_line(message, category, filename, lineno, line=None) -> str:
    # Handled input problems (unpaired frames, skipped sentences): one line, no source.
    return f"geovo: warning: {message}\n"


def main() -> None:
    """Console entry point."""
    import warnings

    warnings.formatwarning = _warning_line
    try:
        app()
    except (GeovoError, ValidationError, OSError) as err:
        print(f"geovo: error: {_one_line(err)}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        print("geovo: interrupted", file=sys.stderr)
        sys.exit(130)
