"""The `geovo` console entry point: imports nothing until it can catch a Ctrl-C.

Loading geovo's command modules (typer, pydantic, numpy, OpenCV) takes about a
second; a Ctrl-C in that second used to print a traceback from the middle of an
import. Here the import runs inside the same handler the commands have: it
prints `geovo: interrupted` and exits 130.

At exit the interpreter's last garbage collection walks every object still alive,
numba's compiled-kernel bookkeeping included: 0.4-0.5 s after a `geovo run`, once
the results are written. Freezing them first (gc.freeze) leaves that walk nothing
to do; the memory goes back to the system with the process as before.
"""

import gc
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
    try:
        cli_main()
    finally:  # outputs written, streams flushed by then: only the teardown is left
        gc.freeze()
