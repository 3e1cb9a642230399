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
    "ResourceError",
    "Interrupted",
    "format_bytes",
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


class ResourceError(GrainpolarError, MemoryError):
    """A request too large for the machine: an estimate made before allocating.

    A :class:`GrainpolarError` (the CLI exits with 2) and a :class:`MemoryError`
    (code that catches memory failures catches it too).

    Parameters
    ----------
    what : str
        What is too large, as the user asked for it (e.g. ``"pack square --n 100000 100000"``).
    needed : float
        The estimated memory [bytes].
    available : float, optional
        The memory the machine has for it [bytes], when known.
    hint : str, optional
        What to change, appended after a semicolon.
    """

    def __init__(self, what: str, needed: float, available: float | None = None, hint: str | None = None):
        self.what = what
        self.needed = float(needed)
        self.available = None if available is None else float(available)
        text = f"{what}: needs about {format_bytes(self.needed)} of memory"
        if self.available is not None:
            ratio = self.needed / self.available if self.available > 0 else float("inf")
            text += f", {ratio:.3g} times the {format_bytes(self.available)} available"
        if hint:
            text += f"; {hint}"
        super().__init__(text)


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal (SIGTERM, SIGHUP) handled like Ctrl-C.

    A :class:`KeyboardInterrupt`, so every clean-up path that handles Ctrl-C
    (the atomic output folders of :mod:`grainpolar.output`) handles it too.

    Parameters
    ----------
    signum : int
        The signal number; the CLI exits with ``128 + signum``.
    """

    def __init__(self, signum: int):
        import signal

        self.signum = int(signum)
        try:
            self.signame = signal.Signals(self.signum).name
        except ValueError:
            self.signame = f"signal {self.signum}"
        super().__init__(f"interrupted by {self.signame}")


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"512 B"``, ``"3.2 MiB"``, ``"74.5 GiB"`` (binary prefixes)."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024.0 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"  # pragma: no cover
