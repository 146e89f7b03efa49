"""The ``flexfollow`` command's entry point: the command line needs the full
install, while a robot may have only the core (``pip install --no-deps
flexfollow numpy``, README). Without the command line's own dependencies the
command says so in one line instead of a traceback."""

from __future__ import annotations

import atexit
import os
import sys
import threading

COMMAND_LINE_NEEDS = frozenset({"typer", "click", "rich", "pydantic", "pydantic_core"})
"""The full install's modules (pyproject.toml) that loading the command line
imports; the others (matplotlib, mcap, cma) are imported by the commands that
use them, after these, so a core-only install meets these first."""


def main() -> None:
    """Run :func:`flexfollow.cli.main`, or exit with status 2 and one line on stderr
    when a dependency of the command line is missing. A command that ends
    normally leaves by :func:`leave`."""
    try:
        from flexfollow.cli import main as command
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if missing not in COMMAND_LINE_NEEDS:
            raise
        sys.stderr.write(
            f"error: the flexfollow command needs the full install ({missing} is missing): "
            "pip install flexfollow, or in a clone of the repository "
            "pip install -c constraints.txt . (the library alone needs only numpy)\n"
        )
        raise SystemExit(2) from None
    try:
        command()
    except SystemExit as exc:
        leave(exc.code)
    leave(0)


def leave(code: object) -> None:
    """Exit with status ``code`` (None is 0) without the interpreter's teardown.

    Freeing every module and object at exit costs a command ~0.05-0.1 s (measured
    on ``flexfollow run`` of the Otter pair); the process's memory goes back at
    once anyway. What a normal exit does that matters still happens, in its
    order: the ``atexit`` functions run (temporary folders, logging), then stdout
    and stderr are flushed. Python's own exit runs instead wherever it would do
    more than that: a code that is not an int in C's range (it prints a message
    or truncates the number), another thread or a child process alive (it waits
    for them), or a flush that fails (it reports it and exits with status 120).
    What this skips is the closing of file objects nobody closed: the commands
    close their own files (every output is written in a ``with`` block)."""
    if code is None:
        code = 0
    if (
        not isinstance(code, int)
        or not -(2**31) <= code < 2**31
        or threading.active_count() > 1
        or _children()
    ):
        raise SystemExit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        if stream is None:  # started with the descriptor closed
            continue
        try:
            stream.flush()
        except Exception:  # Python's exit reports it (status 120); the atexit
            raise SystemExit(code) from None  # functions ran once (and are cleared)
    os._exit(code)


def _children() -> bool:
    """Whether a process started by :mod:`multiprocessing` is still alive."""
    mp = sys.modules.get("multiprocessing")
    return bool(mp is not None and mp.active_children())
