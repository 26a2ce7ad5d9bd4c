"""Errors raised on bad user input: each names the file, the place in it and what was expected."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """A user-supplied file or value is malformed.

    The message reads ``FILE, line N, column 'C': what was wrong; expected ...`` with the parts
    that are known; the CLI prints it as one line and exits non-zero.
    """

    def __init__(
        self,
        problem: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        column: str | None = None,
        expected: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        self.problem = problem
        self.expected = expected
        where = []
        if self.path is not None:
            where.append(self.path)
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column '{column}'")
        text = (", ".join(where) + ": " if where else "") + problem
        if expected:
            text += f"; expected {expected}"
        super().__init__(text)
