"""The `geovo` command line: parses arguments, calls the library, maps errors to exit codes.

Every known error (GeovoError, a pydantic ValidationError from a config, an
OSError on a user's file) becomes one line on stderr and exit code 1; a usage
error is click's message and exit code 2. Ctrl-C anywhere (also inside a
numba-compiled loop, where it surfaces as a SystemError caused by the
KeyboardInterrupt) prints `geovo: interrupted` and exits 130 without a traceback;
output folders are swapped in only at the end, so nothing half-written remains.
"""

from __future__ import annotations

import contextlib
import os
import sys

import typer
from pydantic import ValidationError

from geovo.errors import GeovoError

app = typer.Typer(
    rich_markup_mode=None,  # help texts write units as [s], [m], [px]: not markup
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
        fuse,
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
        ("fuse", fuse),
        ("compare", compare),
        ("experiment", experiment),
        ("report", report),
    ):
        app.command(name, help=module.__doc__)(module.main)
    app.add_typer(simulate.app, name="simulate", help=simulate.__doc__)
    app.add_typer(gps.app, name="gps", help=gps.__doc__)
    app.add_typer(bag.app, name="bag", help=bag.__doc__)
    for sub in (app, simulate.app, gps.app, bag.app):
        for cmd in sub.registered_commands:
            cmd.callback = finite_numbers(cmd.callback)


def _option_name(name: str, annotation) -> str:
    """The spelling a user typed: the typer.Option's first --long name, else --name."""
    for meta in getattr(annotation, "__metadata__", ()):
        for decl in getattr(meta, "param_decls", None) or ():
            if decl.startswith("--"):
                return decl.split("/")[0]
    return "--" + name.replace("_", "-")


def finite_numbers(fn):
    """Refuse NaN and inf in every float option at the edge, in one line naming the option.

    click parses "nan" and "inf" as floats, and min/max bounds let NaN through; a NaN
    option then surfaced deep inside as "VO positions contain NaN" or an overflow.
    """
    import functools
    import inspect
    import math
    import typing

    from geovo.errors import ConfigError

    sig = inspect.signature(fn)
    try:
        hints = typing.get_type_hints(fn, include_extras=True)
    except (NameError, TypeError):  # an annotation that does not resolve: default names
        hints = {}

    @functools.wraps(fn)
    def checked(*args, **kwargs):
        bound = sig.bind_partial(*args, **kwargs)
        for name, value in bound.arguments.items():
            values = value if isinstance(value, tuple | list) else (value,)
            for v in values:
                if isinstance(v, float) and not math.isfinite(v):
                    raise ConfigError(f"{_option_name(name, hints.get(name))} {v}: expected a "
                                      "finite number")
        return fn(*args, **kwargs)

    return checked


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


def is_interrupt(err: BaseException) -> bool:
    """KeyboardInterrupt itself, or an error raised because of one (numba, click.Abort)."""
    seen = set()
    e: BaseException | None = err
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt | typer.Abort):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _interrupted() -> None:
    # Straight to fd 2: a second Ctrl-C or a half-flushed text buffer cannot swallow it.
    with contextlib.suppress(OSError):
        sys.stderr.flush()
    with contextlib.suppress(OSError):
        os.write(2, b"geovo: interrupted\n")
    sys.exit(130)


def _nonfinite_message(param, argv: list[str]) -> str | None:
    """'expected a finite number' when the refused value of a float option is NaN or inf.

    A min/max bound refuses NaN before `finite_numbers` sees it, with click's words
    "should be greater than or equal to 0", which sends a user looking at the sign.
    """
    import math

    names = [o for o in getattr(param, "opts", ()) if o.startswith("--")]
    for i, token in enumerate(argv):
        for name in names:
            if token == name and i + 1 < len(argv):
                raw = argv[i + 1]
            elif token.startswith(name + "="):
                raw = token[len(name) + 1:]
            else:
                continue
            try:
                value = float(raw)
            except ValueError:
                continue
            if not math.isfinite(value):
                return f"Invalid value for '{name}': expected a finite number, found {raw}"
    return None


def main() -> None:
    """Console entry point."""
    import warnings

    warnings.formatwarning = _warning_line
    try:
        # standalone_mode=False: click re-raises instead of printing "Aborted!" on Ctrl-C.
        code = app(standalone_mode=False)
    except typer.TyperException as err:  # click's usage errors (typer vendors click)
        if not hasattr(err, "format_message"):
            raise
        if type(err).__name__ == "NoArgsIsHelpError":
            err.show()  # `geovo run` alone: the help is the answer
        else:
            ctx = getattr(err, "ctx", None)
            where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            message = _nonfinite_message(getattr(err, "param", None), sys.argv[1:])
            print(f"geovo: usage error: {message or err.format_message()}{where}",
                  file=sys.stderr)
        sys.exit(getattr(err, "exit_code", 2))
    except (GeovoError, ValidationError, OSError) as err:
        print(f"geovo: error: {_one_line(err)}", file=sys.stderr)
        sys.exit(1)
    except BaseException as err:
        if isinstance(err, SystemExit) or not is_interrupt(err):
            raise
        _interrupted()
    if code == 130:  # typer turns a KeyboardInterrupt into Exit(130) and returns the code
        _interrupted()
    if isinstance(code, int) and code:
        sys.exit(code)
