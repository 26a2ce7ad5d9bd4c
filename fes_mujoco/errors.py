"""Errors the commands report as one line, and the exit status each maps to.

Exit status (the README's table): 0 success; 1 a target failed or a run stopped (its stop
record says when and why); 2 bad input or options (``InputError``); 3 the environment failed
us: a disk, a permission, a lock, a lost Dask worker (``OutputError``, ``EngineError``, and
any ``OSError``); 4 an unexpected exception, logged with its traceback to a file that the one
line names. Ctrl-C gives 130 and SIGTERM 143, each with one line and the outputs closed.
"""

from __future__ import annotations

import sys
from pathlib import Path

EXIT_OK = 0
EXIT_FAILED = 1  # a target failed or a run stopped
EXIT_INPUT = 2  # bad input or options
EXIT_ENVIRONMENT = 3  # disk, permissions, a lock
EXIT_INTERNAL = 4  # an unexpected exception (a bug): traceback in a log file


def _where(path, line, column, row=None, part=None) -> str:
    where = []
    if path is not None:
        where.append(str(path))
    if part is not None:
        where.append(part)
    if row is not None:
        where.append(f"row {row}")
    if line is not None:
        where.append(f"line {line}")
    if isinstance(column, int):
        where.append(f"column {column}")
    elif column is not None:
        where.append(f"column '{column}'")
    return ", ".join(where)


class InputError(ValueError):
    """A user-supplied file or value is malformed.

    The message reads ``FILE, PART, row R, line N, column 'C': what was wrong; expected ...``
    with the parts that are known (``part``: a part of a file that has no lines, such as a
    Parquet file's ``schema``; ``row``: a patient table's row, counted from 1; an int column is
    a character position, a str one a column's name); the CLI prints it as one line and exits 2.
    """

    exit_code = EXIT_INPUT

    def __init__(
        self,
        problem: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        column: str | int | None = None,
        expected: str | None = None,
        row: int | None = None,
        part: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.part = part
        self.line = line
        self.column = column
        self.row = row
        self.problem = problem
        self.expected = expected
        where = _where(self.path, line, column, row, part)
        text = (where + ": " if where else "") + problem
        if expected:
            text += f"; expected {expected}"
        super().__init__(text)


class OutputError(Exception):
    """What a command had to write could not be written (disk full, permissions, a path that is
    not a regular file, a folder locked by another run); exit 3. ``fallback`` is where the
    content went instead, when it could be saved there."""

    exit_code = EXIT_ENVIRONMENT

    def __init__(self, message: str, *, path: str | Path | None = None,
                 fallback: str | Path | None = None) -> None:
        self.path = None if path is None else str(path)
        self.fallback = None if fallback is None else str(fallback)
        super().__init__(message)


class EngineError(Exception):
    """The runs' engine failed: a Dask worker died or left, a scheduler has no workers; exit 3
    (the environment, as a full disk is)."""

    exit_code = EXIT_ENVIRONMENT


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, so that its outputs are closed as on Ctrl-C."""


def note(text: str) -> None:
    """Tell the user something that is not an error (one line on stderr)."""
    print(f"fes-mujoco: note: {text}", file=sys.stderr, flush=True)
