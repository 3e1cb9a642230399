"""Format registry, shared parsing helpers and the checks every packing reader runs.

A format is a name, the file extensions that select it, a reader and a writer
(the meshio pattern)::

    register_format("csv", (".csv",), read_csv, write_csv)
    packing = read_packing("packing.csv")          # format from the extension
    write_packing("out.dump", packing)             # LAMMPS dump

Every built-in reader turns its file into a :class:`Table` (raw columns plus a
map from rows to file lines) and hands it to :func:`build_packing`, which runs
the checks shared by all formats (finite values, positive radii, integer and
unique ids, dimension, box, coincident centres, overlaps) so that every format
reports a problem the same way: an :class:`~grainpolar.errors.InputFileError`
naming the file, the 1-based line and what was expected versus found.
"""

from __future__ import annotations

import difflib
import os
import sys
import warnings
from dataclasses import dataclass
from itertools import chain
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import InputFileError, OutputError, ParameterError
from ..neighbours import SEARCH_BYTES_PER_PAIR, close_pairs, coincident_pair
from ..packing import Packing

__all__ = [
    "OverlapWarning",
    "FileFormat",
    "register_format",
    "known_formats",
    "format_for",
    "read_packing",
    "write_packing",
    "check_overlaps",
    "Table",
    "build_packing",
]


class OverlapWarning(UserWarning):
    """Two particles of a packing overlap by more than the allowed fraction of a diameter."""


# ============================================================== the registry
@dataclass(frozen=True)
class FileFormat:
    """One registered packing file format.

    Parameters
    ----------
    name : str
        Lower-case name given as ``format=`` (``"csv"``, ``"yade"``, ...).
    extensions : tuple of str
        Lower-case file suffixes with the dot (``".csv"``) that select it.
    reader : callable or None
        ``reader(path, dim=None, box=None, overlap_threshold=0.05) -> Packing``.
    writer : callable or None
        ``writer(path, packing) -> None``.
    """

    name: str
    extensions: tuple[str, ...]
    reader: Callable | None
    writer: Callable | None


_FORMATS: dict[str, FileFormat] = {}


def register_format(
    name: str, extensions: Sequence[str], reader: Callable | None, writer: Callable | None
) -> FileFormat:
    """Register (or replace) a packing file format.

    Parameters
    ----------
    name : str
        Format name, matched case-insensitively.
    extensions : sequence of str
        File suffixes that select this format, with or without the leading dot.
    reader : callable or None
        ``reader(path, dim=None, box=None, overlap_threshold=0.05) -> Packing``;
        None for a write-only format.
    writer : callable or None
        ``writer(path, packing)``; None for a read-only format.

    Returns
    -------
    FileFormat
        The registered entry.
    """
    if not name or not isinstance(name, str):
        raise ParameterError(f"format name: expected a non-empty string, got {name!r}")
    exts = tuple(("" if e.startswith(".") else ".") + e.lower() for e in extensions)
    fmt = FileFormat(name.lower(), exts, reader, writer)
    _FORMATS[fmt.name] = fmt
    return fmt


def known_formats() -> dict[str, tuple[str, ...]]:
    """The registered formats: ``{name: extensions}``."""
    return {name: f.extensions for name, f in _FORMATS.items()}


def _known_text() -> str:
    return ", ".join(f"{n} ({' '.join(f.extensions)})" for n, f in _FORMATS.items())


def format_for(path, format: str | None = None) -> FileFormat:
    """The format named by ``format``, or else chosen by the suffix of ``path``.

    Raises
    ------
    InputFileError
        Unknown format name or suffix, naming the known formats.
    """
    if format is not None:
        fmt = _FORMATS.get(str(format).lower())
        if fmt is None:
            hint = _suggest(str(format).lower(), list(_FORMATS))
            raise InputFileError(path, f"unknown format {format!r}{hint}; known formats: {_known_text()}")
        return fmt
    suffix = Path(path).suffix.lower()
    for fmt in _FORMATS.values():
        if suffix in fmt.extensions:
            return fmt
    found = f"suffix {suffix!r}" if suffix else "no suffix"
    raise InputFileError(
        path, f"cannot tell the file format from its name ({found}); pass format=... ; known formats: {_known_text()}"
    )


def read_packing(
    path, format: str | None = None, dim: int | None = None, box=None, overlap_threshold: float = 0.05,
    periodic=None,
) -> Packing:
    """Read a packing from a file.

    Parameters
    ----------
    path : str or path-like
        The file.
    format : str, optional
        Format name (see :func:`known_formats`); by default chosen from the
        file suffix: ``.csv`` -> csv, ``.txt``/``.yade`` -> yade,
        ``.dump``/``.lammpstrj``/``.lmp`` -> lammps.
    dim : {None, 2, 3}
        Spatial dimension wanted.  None: as the file says (formats that always
        carry z give 2D when all z are equal).  2 with a varying z, or 3 with
        no z, is an error.
    box : array_like, shape (2 d,), optional
        Box ``(x0, y0[, z0], x1, y1[, z1])`` [length] that replaces the file's
        box (if any); every centre must lie inside it.
    overlap_threshold : float
        Warn (:class:`OverlapWarning`) when two particles overlap by more than
        this fraction of the smaller diameter.
    periodic : None, "file", bool or sequence of d bool
        None (default): the box's sides are walls (a LAMMPS ``pp`` box with a
        :class:`~grainpolar.io.lammps.PeriodicBoxWarning`; False: walls, no
        warning).  ``"file"``: the
        periodic axes the file declares (LAMMPS ``BOX BOUNDS pp``; none for
        formats that declare none).  Flags: those axes are periodic (see
        :func:`grainpolar.periodic.make_periodic`).

    Returns
    -------
    Packing

    Raises
    ------
    InputFileError
        Unknown format, unreadable or malformed file, naming file, line and
        what was expected versus found.
    """
    fmt = format_for(path, format)
    if fmt.reader is None:
        raise InputFileError(path, f"format {fmt.name!r} cannot be read (write-only)")
    if periodic is None:
        return fmt.reader(path, dim=dim, box=box, overlap_threshold=overlap_threshold)
    if fmt.name == "lammps":  # the one format that declares its periodic axes (and may hold unwrapped atoms)
        return fmt.reader(path, dim=dim, box=box, overlap_threshold=overlap_threshold, periodic=periodic)
    axes = requested_axes(periodic)  # other formats declare none: "file" asks for nothing
    packing = fmt.reader(path, dim=dim, box=box, overlap_threshold=overlap_threshold)
    if axes is None or not any(axes[: packing.dim]):
        return packing
    from ..periodic import make_periodic

    return make_periodic(packing, axes[: packing.dim])


def requested_axes(periodic, declared=(False, False, False)) -> tuple | None:
    """The flags (x, y, z) a reader's ``periodic`` asks for, or None for walls.

    ``periodic``: None or False (walls), ``"file"`` (the ``declared`` axes), True (all) or flags per axis.

    Raises
    ------
    ParameterError
        Any other string.
    """
    if periodic is None or periodic is False:
        return None
    if isinstance(periodic, str):
        if periodic != "file":
            raise ParameterError(f"periodic: expected None, 'file', True/False or one flag per axis, got {periodic!r}")
        return tuple(bool(f) for f in declared)
    if periodic is True:
        return (True, True, True)
    flags = tuple(bool(f) for f in periodic)
    return flags + (False,) * (3 - len(flags))


def write_packing(path, packing: Packing, format: str | None = None) -> None:
    """Write a packing to a file, overwriting it.

    Parameters
    ----------
    path : str or path-like
        The file.
    packing : Packing
        What to write.
    format : str, optional
        Format name; by default chosen from the file suffix.

    Raises
    ------
    InputFileError
        Unknown format.
    OutputError
        The file cannot be written.
    """
    if not isinstance(packing, Packing):
        raise ParameterError(f"packing: expected a Packing, got {type(packing).__name__}")
    fmt = format_for(path, format)
    if fmt.writer is None:
        raise InputFileError(path, f"format {fmt.name!r} cannot be written (read-only)")
    fmt.writer(path, packing)


# ========================================================== file text input
def read_text(path) -> str:
    """The text of ``path`` (UTF-8, optional BOM), newlines normalised to ``\\n``.

    Raises
    ------
    InputFileError
        Missing, unreadable, not UTF-8, or empty (only whitespace) file.
    """
    data = read_bytes(path)
    text = decode(path, data)
    if not text.strip():
        raise InputFileError(path, "file is empty; expected a header line and data rows")
    return text


def read_bytes(path) -> bytes:
    """The bytes of ``path``, with OS errors turned into :class:`InputFileError`."""
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise os_error(path, exc) from None


def os_error(path, exc: OSError) -> InputFileError:
    """The :class:`InputFileError` for an OS error met reading ``path``."""
    if isinstance(exc, FileNotFoundError):
        return InputFileError(path, "file not found")
    if isinstance(exc, IsADirectoryError):
        return InputFileError(path, "is a directory, expected a file")
    if isinstance(exc, PermissionError):
        return InputFileError(path, "permission denied")
    return InputFileError(path, f"cannot read the file ({exc.strerror or exc})")


def decode(path, data: bytes, first_line=1) -> str:
    """Decode UTF-8 bytes (optional BOM), newlines normalised to ``\\n``.

    Parameters
    ----------
    first_line : int or callable
        1-based file line of the first byte (or a function giving it), used
        to name the line of a bad byte.
    """
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        first = first_line() if callable(first_line) else first_line
        line = first + data.count(b"\n", 0, exc.start)
        bad = data[exc.start : exc.start + 1]
        raise InputFileError(path, f"not UTF-8 text (byte 0x{bad.hex()})", line) from None
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def next_line(text: str, pos: int) -> tuple[str, int]:
    """The line starting at ``pos`` (without newline) and the start of the next one."""
    end = text.find("\n", pos)
    if end < 0:
        return text[pos:], len(text)
    return text[pos:end], end + 1


def skip_to_header(text: str, comment: str = "#") -> tuple[str, int, int]:
    """The first non-blank line not starting with ``comment``.

    Returns
    -------
    line : str
        Its text.
    number : int
        Its 1-based line number.
    body : int
        Offset in ``text`` of the line after it.
    """
    pos, number = 0, 0
    while pos < len(text):
        line, nxt = next_line(text, pos)
        number += 1
        stripped = line.strip()
        if stripped and not stripped.startswith(comment):
            return line, number, nxt
        pos = nxt
    return "", number, len(text)


def _suggest(name: str, valid: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def column_error(path, line: int | None, missing: str, found: Sequence[str], valid: Sequence[str]) -> InputFileError:
    """The error for a missing column, suggesting the nearest valid name for unknown ones.

    Parameters
    ----------
    missing : str
        Description of the missing column(s), e.g. ``"'r' (or 'radius')"``.
    found : sequence of str
        The column names in the file.
    valid : sequence of str
        The names this format knows.
    """
    parts = [f"missing column {missing}; found columns {list(found)}"]
    for name in found:
        if name and name not in valid:
            close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
            if close:
                parts.append(f"column {name!r} unknown; did you mean {close[0]!r}?")
    return InputFileError(path, "; ".join(parts), line)


# ==================================================== numeric table parsing
class LineMap:
    """Map 0-based data rows of a text block to 1-based file lines, computed on demand.

    Parameters
    ----------
    body : str or callable
        The block of data lines (after the header), or a function giving it
        (a fast reader decodes its bytes only when a line is asked for).
    first_line : int or callable
        1-based file line of the block's first line (or a function giving it,
        when it is costly to find).
    comment : str or None
        Comment character; lines empty after stripping comments are skipped.
    """

    def __init__(self, body: str, first_line, comment: str | None = "#"):
        self._body = body
        self._first = first_line
        self._comment = comment
        self._lines: np.ndarray | None = None

    def _compute(self) -> np.ndarray:
        first = self._first() if callable(self._first) else self._first
        body = self._body() if callable(self._body) else self._body
        keep = [k for k, ln in enumerate(body.split("\n")) if _content(ln, self._comment)]
        return first + np.asarray(keep, dtype=np.int64)

    def __call__(self, row: int) -> int:
        if self._lines is None:
            self._lines = self._compute()
        if 0 <= row < len(self._lines):
            return int(self._lines[row])
        first = self._first() if callable(self._first) else self._first
        return int(self._lines[-1]) + 1 if len(self._lines) else int(first)


def _content(line: str, comment: str | None) -> str:
    if comment is not None:
        line = line.split(comment, 1)[0]
    return line.strip()


def parse_table(
    path,
    body: str,
    first_line,
    usecols: Sequence[int],
    names: Sequence[str],
    delimiter: str | None,
    comment: str | None = "#",
) -> tuple[np.ndarray, LineMap]:
    """Parse the numeric columns ``usecols`` of a delimited text block.

    The fast path is numpy's C parser (:func:`numpy.loadtxt`); when it fails,
    a line-by-line pass finds the first bad line and field (or parses the
    block when numpy was only stricter than needed, e.g. about blank lines).

    Parameters
    ----------
    path : path-like
        The file, for messages.
    body : str
        The data lines.
    first_line : int or callable
        1-based file line of ``body``'s first line.
    usecols : sequence of int
        0-based fields wanted, shape (k,).
    names : sequence of str
        Their column names, for messages, shape (k,).
    delimiter : str or None
        Field separator; None for runs of whitespace.
    comment : str or None
        Comment character.

    Returns
    -------
    data : ndarray, shape (n, k)
        The values, float64.
    line_of : LineMap
        Row -> 1-based file line.
    """
    usecols = tuple(int(c) for c in usecols)
    line_of = LineMap(body, first_line, comment)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = np.loadtxt(
                body.split("\n"), delimiter=delimiter, comments=comment, usecols=usecols, ndmin=2, dtype=np.float64
            )
    except (ValueError, TypeError, OverflowError, IndexError) as exc:
        data = _parse_slow(path, body, first_line, usecols, names, delimiter, comment, exc)
    if data.shape[1] != len(usecols):  # empty block
        data = np.zeros((0, len(usecols)))
    return data, line_of


def _parse_slow(path, body, first_line, usecols, names, delimiter, comment, exc) -> np.ndarray:
    """Line-by-line parse used only when numpy's parser refuses the block."""
    first = first_line() if callable(first_line) else first_line
    need = max(usecols) + 1
    sep = "whitespace" if delimiter is None else repr(delimiter)
    rows = []
    for k, raw in enumerate(body.split("\n")):
        text = _content(raw, comment)
        if not text:
            continue
        fields = text.split(delimiter)
        if len(fields) < need:
            shown = ", ".join(f"{n!r} (field {c + 1})" for c, n in zip(usecols, names))
            msg = (
                f"expected at least {need} fields separated by {sep} for columns {shown}, "
                f"found {len(fields)}: {text[:80]!r}"
            )
            if delimiter is None and "," in text:
                msg += " (comma-separated? then read it with format='csv')"
            raise InputFileError(path, msg, first + k)
        rows.append([_number(path, fields[c], n, c, first + k) for c, n in zip(usecols, names)])
    if not rows:
        return np.zeros((0, len(usecols)))
    try:
        return np.asarray(rows, dtype=np.float64)
    except (ValueError, OverflowError):  # pragma: no cover - defensive
        raise InputFileError(path, f"cannot parse the numbers ({exc})") from None


def _number(path, field: str, name: str, col: int, line: int) -> float:
    s = field.strip()
    try:
        if "_" in s:
            raise ValueError(s)
        return float(s)
    except ValueError:
        shown = s if len(s) <= 40 else s[:37] + "..."
        msg = f"column {name!r} (field {col + 1}): expected a number, found {shown!r}"
        raise InputFileError(path, msg, line) from None


# ================================================ shared packing validation
@dataclass
class Table:
    """What a reader found in a file, before the shared checks.

    Parameters
    ----------
    path : str
        The file.
    centres : ndarray, shape (N, k)
        Centre coordinates, k = 2 (x, y) or 3 (x, y, z) [length].
    radii : ndarray, shape (N,)
        Radii [length].
    line_of : callable
        0-based row -> 1-based file line.
    ids : ndarray, shape (N,), optional
        Identifiers as read (float; checked to be integers), None: ``0..N-1``.
    box : ndarray, shape (2 k,), optional
        The file's own box.
    columns : tuple of str
        File names of the centre columns, shape (k,), for messages.
    radius_column : str
        File name of the radius column.
    z_optional : bool
        True when the format always writes z (YADE, LAMMPS): all-equal z then
        means a 2D packing.
    id_column : str
        File name of the id column.
    """

    path: str
    centres: np.ndarray
    radii: np.ndarray
    line_of: Callable[[int], int | None]
    ids: np.ndarray | None = None
    box: np.ndarray | None = None
    columns: tuple = ("x", "y", "z")
    radius_column: str = "r"
    z_optional: bool = False
    id_column: str = "id"

    def where(self, row: int) -> str:
        """'particle id I' for row ``row``."""
        pid = int(self.ids[row]) if self.ids is not None else int(row)
        return f"particle id {pid}"


def build_packing(table: Table, dim: int | None = None, box=None, overlap_threshold: float = 0.05,
                  periodic=None) -> Packing:
    """Run the shared checks on a reader's :class:`Table` and build the :class:`Packing`.

    Parameters
    ----------
    table : Table
        What the reader found.
    dim : {None, 2, 3}
        Wanted dimension (see :func:`read_packing`).
    box : array_like, shape (2 d,), optional
        Box replacing the file's box.
    overlap_threshold : float
        Overlap warning threshold, fraction of the smaller diameter.
    periodic : sequence of bool, optional
        Axes along which the box is a periodic cell (one flag per axis of the
        file, extra ones ignored).  Centres a little outside the cell along
        those axes (LAMMPS wraps atoms only when it re-neighbours) are wrapped
        into it.

    Returns
    -------
    Packing

    Raises
    ------
    InputFileError
        Non-finite values, radii <= 0, bad or repeated ids, dimension mismatch,
        centres outside the box (along its non-periodic axes), coincident
        centres, a periodic cell without a box.
    ResourceError
        So many overlapping pairs that listing them would exceed the memory available.
    """
    if dim not in (None, 2, 3):
        raise ParameterError(f"dim: expected None, 2 or 3, got {dim!r}")
    if not (np.isfinite(overlap_threshold) and overlap_threshold >= 0):
        raise ParameterError(f"overlap_threshold: expected a number >= 0, got {overlap_threshold!r}")
    path = table.path
    if table.radii.size == 0:
        raise InputFileError(path, "no particle rows found; expected one row per particle after the header")
    with np.errstate(over="ignore", invalid="ignore"):
        _check_finite(table)
        ids = _check_ids(table)
        _check_radii(table)
        centres, file_box = _resolve_dim(table, dim)
        box = _resolve_box(table, box, file_box, centres.shape[1])
        flags = _periodic_flags(table, periodic, box, centres.shape[1])
        if flags is not None:
            centres = _wrap(centres, box, flags)
        if box is not None:
            _check_inside(table, centres, box)
        _check_coincident(table, centres)
        pairs = _near_pairs(centres, table.radii, what=f"{path}: overlap check")
        try:
            packing = Packing(centres, table.radii, box, ids, flags)
        except ParameterError as exc:  # pragma: no cover - all checked above
            raise InputFileError(path, str(exc)) from None
        _overlap_report(packing, pairs, overlap_threshold, source=path, line_of=table.line_of)
    return packing


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _check_finite(t: Table) -> None:
    cols = [(t.centres[:, k], t.columns[k]) for k in range(t.centres.shape[1])]
    cols.append((t.radii, t.radius_column))
    if t.ids is not None:
        cols.append((t.ids, t.id_column))
    bad_rows = None
    for values, _ in cols:
        bad = ~np.isfinite(values)
        bad_rows = bad if bad_rows is None else bad_rows | bad
    if not bad_rows.any():
        return
    row = _first(bad_rows)
    count = int(np.count_nonzero(bad_rows))
    name, value = next((n, v[row]) for v, n in cols if not np.isfinite(v[row]))
    msg = f"column {name!r}: expected a finite number, found {float(value)!r}"
    msg += f" ({count} row(s) with NaN or infinite values)" if count > 1 else ""
    raise InputFileError(t.path, msg, t.line_of(row))


def _check_ids(t: Table) -> np.ndarray | None:
    if t.ids is None:
        return None
    ids = t.ids
    bad = (ids != np.round(ids)) | (np.abs(ids) > 2.0**53)
    if bad.any():
        row = _first(bad)
        msg = f"column {t.id_column!r}: expected an integer id, found {float(ids[row])!r}"
        raise InputFileError(t.path, msg, t.line_of(row))
    ids = ids.astype(np.int64)
    order = np.argsort(ids, kind="stable")
    same = ids[order[1:]] == ids[order[:-1]]
    if same.any():
        k = _first(same)
        a, b = int(order[k]), int(order[k + 1])
        la, lb = t.line_of(a), t.line_of(b)
        msg = f"id {ids[a]} is used twice (lines {la} and {lb}); expected unique ids"
        raise InputFileError(t.path, msg, lb)
    return ids


def _check_radii(t: Table) -> None:
    bad = ~(t.radii > 0)
    if bad.any():
        row = _first(bad)
        count = int(np.count_nonzero(bad))
        msg = f"expected a radius > 0, {t.where(row)} has radius {float(t.radii[row])!r} (column {t.radius_column!r})"
        msg += f" ({count} particles with zero or negative radius)" if count > 1 else ""
        raise InputFileError(t.path, msg, t.line_of(row))


def _resolve_dim(t: Table, dim: int | None) -> tuple[np.ndarray, np.ndarray | None]:
    c, fbox = t.centres, t.box
    has_z = c.shape[1] == 3
    if dim == 3 and not has_z:
        raise InputFileError(t.path, "asked for dim=3 but the file has no z column (a 2D packing)")
    if not has_z or dim == 3 or (dim is None and not t.z_optional):
        return c, fbox
    z = c[:, 2]
    varies = z != z[0]
    if varies.any():
        if dim is None:
            return c, fbox
        row = _first(varies)
        msg = (
            f"asked for dim=2 but z varies (z = {float(z[0])!r} on line {t.line_of(0)}, {float(z[row])!r} here): "
            "the file holds a 3D packing"
        )
        raise InputFileError(t.path, msg, t.line_of(row))
    box2 = None if fbox is None else fbox[[0, 1, 3, 4]]
    return np.ascontiguousarray(c[:, :2]), box2


def _resolve_box(t: Table, box, file_box, d: int) -> np.ndarray | None:
    if box is None:
        b = file_box
        if b is not None and not np.all(b[d:] > b[:d]):
            msg = f"box: upper corner {b[d:].tolist()} must exceed lower corner {b[:d].tolist()}"
            raise InputFileError(t.path, msg)
        return b
    b = np.asarray(box, dtype=float).ravel()
    if b.shape != (2 * d,):
        kind = "2D (x0, y0, x1, y1)" if d == 2 else "3D (x0, y0, z0, x1, y1, z1)"
        msg = f"the file holds a {d}D packing, so the box needs {2 * d} values {kind}; got {b.size}"
        raise InputFileError(t.path, msg)
    if not np.all(np.isfinite(b)) or not np.all(b[d:] > b[:d]):
        raise ParameterError(f"box: upper corner {b[d:].tolist()} must exceed lower corner {b[:d].tolist()}")
    return b


def _periodic_flags(t: Table, periodic, box, d: int):
    """One flag per axis of the packing, or None when no axis is periodic."""
    if periodic is None:
        return None
    flags = tuple(bool(f) for f in list(periodic)[:d])
    if not any(flags):
        return None
    if box is None:
        raise InputFileError(t.path, "a periodic cell needs the box (its sides are the cell's); give it with --box")
    return flags + (False,) * (d - len(flags))


def _wrap(centres: np.ndarray, box: np.ndarray, flags) -> np.ndarray:
    """Centres brought into the cell along the periodic axes (x0 <= x < x1)."""
    d = centres.shape[1]
    lo, L = box[:d], box[d:] - box[:d]
    on = np.asarray(flags)
    wrapped = lo + np.mod(centres - lo, L)
    wrapped = np.where(wrapped >= lo + L, lo, wrapped)  # mod can round up to L itself
    return np.where(on, wrapped, centres)


def _check_inside(t: Table, centres: np.ndarray, box: np.ndarray) -> None:
    d = centres.shape[1]
    lo, hi = box[:d], box[d:]
    tol = 1e-9 * float(np.max(hi - lo))
    out = np.any((centres < lo - tol) | (centres > hi + tol), axis=1)
    if out.any():
        row = _first(out)
        count = int(np.count_nonzero(out))
        msg = (
            f"{count} particle centre(s) outside the box {box.tolist()}; first: {t.where(row)} "
            f"at {centres[row].tolist()}"
        )
        raise InputFileError(t.path, msg, t.line_of(row))


# ============================================================ overlaps
#: Peak bytes per overlapping pair found: the search's own and the report's arrays.
_OVERLAP_BYTES_PER_PAIR = SEARCH_BYTES_PER_PAIR + 64


def _near_pairs(centres: np.ndarray, radii: np.ndarray, what: str = "overlap check"):
    """Pairs that touch or overlap, ``|x_i - x_j| <= r_i + r_j``.

    :func:`grainpolar.neighbours.close_pairs`: the cost is bounded by the pairs
    found, however large one particle.

    Returns
    -------
    i, j : ndarray of int, shape (M,)
        Rows, i < j.
    dist : ndarray, shape (M,)
        Centre distances [length].

    Raises
    ------
    ResourceError
        When so many pairs overlap that listing them would need more memory than
        the machine has.
    """
    i, j, d2 = close_pairs(
        centres,
        radii,
        1.0,
        what=f"{what} of {radii.shape[0]} particles",
        bytes_per_pair=_OVERLAP_BYTES_PER_PAIR,
        hint="most particles overlap each other: check the radii column and its units",
    )
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    return lo, hi, np.sqrt(d2)


def _check_coincident(t: Table, centres: np.ndarray) -> None:
    """Coincident centres, found by sorting (any number of them in O(N log N))."""
    same = coincident_pair(centres)
    if same is not None:
        a, b = same
        ids = (a, b) if t.ids is None else (int(t.ids[a]), int(t.ids[b]))
        msg = (
            f"duplicated particle: ids {ids[0]} and {ids[1]} (lines {t.line_of(a)} and {t.line_of(b)}) "
            f"have the same centre {t.centres[a].tolist()}"
        )
        raise InputFileError(t.path, msg, t.line_of(b))


def check_overlaps(packing: Packing, threshold: float = 0.05, *, source=None) -> tuple[float, int, int]:
    """The worst overlap of a packing, warning when it exceeds ``threshold``.

    Searches k-d trees over size classes
    (:func:`grainpolar.neighbours.close_pairs`): only the touching or
    overlapping pairs are kept, and the pairs examined are bounded by them
    however large one particle; not all N^2.

    Parameters
    ----------
    packing : Packing
        The particles.
    threshold : float
        Fraction of the smaller diameter: an overlap ``r_i + r_j - |x_i - x_j|``
        larger than ``threshold * 2 min(r_i, r_j)`` emits an
        :class:`OverlapWarning` naming the pair (by id).
    source : str, optional
        Where the packing came from (a file), for the warning text.

    Returns
    -------
    worst : float
        Largest ``(r_i + r_j - |x_i - x_j|) / (2 min(r_i, r_j))`` [-], 0 when no
        two particles overlap.
    i, j : int
        0-based rows of that pair, ``i < j``; -1, -1 when none overlap.
    """
    if not isinstance(packing, Packing):
        raise ParameterError(f"packing: expected a Packing, got {type(packing).__name__}")
    if not (np.isfinite(threshold) and threshold >= 0):
        raise ParameterError(f"threshold: expected a number >= 0, got {threshold!r}")
    pairs = _near_pairs(packing.centres, packing.radii)
    return _overlap_report(packing, pairs, threshold, source=source)


def _overlap_report(packing: Packing, pairs, threshold: float, source=None, line_of=None) -> tuple[float, int, int]:
    i, j, dist = pairs
    if i.size == 0:
        return 0.0, -1, -1
    r = packing.radii
    smaller = np.minimum(r[i], r[j])
    rel = (r[i] + r[j] - dist) / (2.0 * smaller)
    worst = float(rel.max())
    if not worst > 0:
        return 0.0, -1, -1
    tied = np.flatnonzero(rel == worst)  # the pair (i, j) first in row order among equal overlaps
    k = int(tied[np.argmin(i[tied] * packing.n + j[tied])])
    a, b = sorted((int(i[k]), int(j[k])))
    if worst > threshold:
        where = f"{source}: " if source is not None else ""
        lines = f" (lines {line_of(a)} and {line_of(b)})" if line_of is not None else ""
        count = int(np.count_nonzero(rel > threshold))
        msg = (
            f"{where}particles id {int(packing.ids[a])} and id {int(packing.ids[b])}{lines} overlap by "
            f"{worst * 2 * smaller[k]:.6g} = {worst:.1%} of the smaller diameter {2 * smaller[k]:.6g} "
            f"(threshold {threshold:.1%}; {count} pair(s) above it)"
        )
        warnings.warn(msg, OverlapWarning, stacklevel=_caller_level())
    return worst, a, b


def _caller_level() -> int:
    """``stacklevel`` that points a warning at the first caller outside this package."""
    here = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == here:
        frame, level = frame.f_back, level + 1
    return level


# ================================================================ output
def write_text(path, pieces) -> None:
    """Write the strings of ``pieces`` to ``path`` (UTF-8, ``\\n`` newlines).

    Raises
    ------
    OutputError
        The file cannot be opened or written.
    """
    try:
        with open(os.fspath(path), "w", encoding="utf-8", newline="\n") as f:
            for piece in pieces:
                f.write(piece)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def format_rows(fmt_row: str, columns: Sequence[np.ndarray], chunk: int = 200_000):
    """Yield the text of rows ``fmt_row % (col0[k], col1[k], ...)`` in chunks.

    One ``%`` formatting per chunk (C speed), no Python loop per row.

    Parameters
    ----------
    fmt_row : str
        printf-style format of one row, ending in a newline.
    columns : sequence of ndarray, each shape (N,)
        The columns (ints formatted with ``%d``, floats with ``%.17g``).
    chunk : int
        Rows per yielded string.
    """
    n = len(columns[0]) if columns else 0
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        cols = [np.asarray(c[start:stop]).tolist() for c in columns]
        yield (fmt_row * (stop - start)) % tuple(chain.from_iterable(zip(*cols)))
