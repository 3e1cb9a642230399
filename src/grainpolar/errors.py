"""Typed errors raised at the public boundary.

Every error that a user can cause derives from :class:`GrainpolarError`; the
CLI turns these into one-line messages and exit code 2.  Anything else that
escapes is an internal failure (exit code 1).
"""

from __future__ import annotations

__all__ = [
    "GrainpolarError",
    "InputFileError",
    "CaseError",
    "ParameterError",
    "SingularSystemError",
    "MeshError",
    "OutputError",
]


class GrainpolarError(Exception):
    """Base class of every user-facing error of grainpolar."""


class InputFileError(GrainpolarError):
    """A packing, contact-list or mesh file that cannot be read as expected.

    Parameters
    ----------
    path : str or path-like
        The file.
    message : str
        What was expected and what was found.
    line : int, optional
        1-based line number in the file, when the problem has one.
    """

    def __init__(self, path, message: str, line: int | None = None):
        self.path = str(path)
        self.line = line
        self.detail = message
        where = self.path if line is None else f"{self.path}, line {line}"
        super().__init__(f"{where}: {message}")


class CaseError(GrainpolarError):
    """A case file (TOML) that is malformed or inconsistent.

    Parameters
    ----------
    path : str or path-like or None
        The case file.
    message : str
        What is wrong, naming the key.
    line, column : int, optional
        Position of a syntax error.
    """

    def __init__(self, path, message: str, line: int | None = None, column: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        self.detail = message
        where = self.path or "case"
        if line is not None:
            where += f", line {line}" + (f", column {column}" if column is not None else "")
        super().__init__(f"{where}: {message}")


class ParameterError(GrainpolarError, ValueError):
    """A function argument with the wrong shape, type or value."""


class SingularSystemError(GrainpolarError):
    """A stiffness system that has no unique solution, with its diagnosed cause."""


class MeshError(GrainpolarError):
    """A finite element mesh that does not fit the packing or is unusable."""


class OutputError(GrainpolarError):
    """An output location that cannot be written (exists, not writable, ...)."""
