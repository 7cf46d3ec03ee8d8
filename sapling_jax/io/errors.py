"""The one error type for bad input files.

Every reader raises :class:`InputError` naming the file (and the line where there is one); the
command-line entry points turn it into one line on stderr and a non-zero exit.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path


class InputError(ValueError):
    """Bad or unusable input: ``<path>:<line>: <problem>``."""

    def __init__(self, path: str | Path | None, problem: str, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.problem = " ".join(str(problem).splitlines())  # always one line
        where = self.path or "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {problem}")


def run_main(main: Callable[[], None], name: str) -> None:
    """Run a script's ``main`` turning bad input (an :class:`InputError`, a missing file or folder) into one line
    on stderr and exit status 2, as the ``sapling-jax`` stages do."""
    try:
        main()
    except (InputError, FileNotFoundError, NotADirectoryError) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        sys.exit(2)
