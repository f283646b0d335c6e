"""Errors that the command line turns into one-line messages and exit codes."""

from __future__ import annotations


class TocError(Exception):
    """Base class; ``exit_code`` is what the CLI returns."""

    exit_code = 1


class InputError(TocError):
    """Bad problem file or option (exit 2).  The message names the YAML key."""

    exit_code = 2

    def __init__(self, key: str, message: str, line: int | None = None):
        self.key = key
        self.message = message
        self.line = line
        super().__init__(str(self))

    def with_line(self, line: int | None) -> "InputError":
        if self.line is None and line is not None:
            self.line = line
            self.args = (str(self),)
        return self

    def __str__(self) -> str:
        where = f" (line {self.line})" if self.line else ""
        return f"{self.key}{where}: {self.message}" if self.key else self.message


class SolveError(TocError):
    """The solver found no solution (exit 1); the message says what to try.

    ``status`` is the result status it stands for: ``failed``, or ``timeout``
    when the time limit expired before anything feasible was found.
    """

    exit_code = 1

    def __init__(self, message: str, status: str = "failed"):
        super().__init__(message)
        self.status = status


class UnsolvableError(InputError):
    """A well-formed problem that has no solution, found from the file alone (exit 1).

    Named by its YAML key like an input error, e.g. dynamics in which no
    control appears.
    """

    exit_code = 1
