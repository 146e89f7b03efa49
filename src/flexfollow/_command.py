"""The ``flexfollow`` command's entry point: the command line needs the full
install, while a robot may have only the core (``pip install --no-deps
flexfollow numpy``, README). Without the command line's own dependencies the
command says so in one line instead of a traceback."""

from __future__ import annotations

import sys

COMMAND_LINE_NEEDS = frozenset({"typer", "click", "rich", "pydantic", "pydantic_core"})
"""The full install's modules (pyproject.toml) that loading the command line
imports; the others (matplotlib, mcap, cma) are imported by the commands that
use them, after these, so a core-only install meets these first."""


def main() -> None:
    """Run :func:`flexfollow.cli.main`, or exit with status 2 and one line on stderr
    when a dependency of the command line is missing."""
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
    command()
