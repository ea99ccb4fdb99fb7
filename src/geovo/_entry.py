"""The `geovo` console entry point: imports nothing until it can catch a Ctrl-C.

Loading geovo's command modules (typer, pydantic, numpy, OpenCV) takes about a
second; a Ctrl-C in that second used to print a traceback from the middle of an
import. Here the import runs inside the same handler the commands have: it
prints `geovo: interrupted` and exits 130.
"""

import os


def _caused_by_interrupt(err: BaseException) -> bool:
    seen: set[int] = set()
    e: BaseException | None = err
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def main() -> None:
    try:
        from geovo.cli import main as cli_main
    except BaseException as err:
        if isinstance(err, SystemExit) or not _caused_by_interrupt(err):
            raise
        try:
            os.write(2, b"geovo: interrupted\n")
        finally:
            os._exit(130)  # no interpreter teardown: half-imported modules may not unwind
    cli_main()
