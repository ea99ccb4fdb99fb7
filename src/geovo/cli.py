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


_COMMANDS = ("extract", "calibrate", "rectify", "run", "evaluate", "georef", "fuse", "compare",
             "experiment", "report")
_GROUPS = ("simulate", "gps", "bag")


def _register(argv: list[str] | None = None) -> None:
    """Register the commands: all of them, or only the one `argv` names.

    Why only one: each command module imports what it needs at the top (scipy, pydantic
    models, rosbags...), and `geovo run` paid ~1 s of start-up for the others'. A first
    argument that is not a command name (a typo, --help, none) registers all, so the
    listing and click's "No such command" suggestions stay complete.
    """
    import importlib

    # Imported here so `geovo --help` stays the single place listing commands, in the
    # order of the data flow: datasets -> VO -> evaluation -> experiments.
    first = argv[1] if argv is not None and len(argv) > 1 else None
    wanted = {first} if first in _COMMANDS + _GROUPS else set(_COMMANDS + _GROUPS)
    subs = [app]
    for name in _COMMANDS:
        if name in wanted:
            module = importlib.import_module(f"geovo.commands.{name}")
            app.command(name, help=module.__doc__)(module.main)
    for name in _GROUPS:
        if name in wanted:
            module = importlib.import_module(f"geovo.commands.{name}")
            app.add_typer(module.app, name=name, help=module.__doc__)
            subs.append(module.app)
    for sub in subs:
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


_register(sys.argv)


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
