"""Contact lists as CSV: header ``i,j``, one contact per row, 0-based particle rows.

Column names are case-insensitive with surrounding whitespace ignored; other
columns are ignored; blank lines and lines starting with ``#`` are skipped.
Repeated pairs (in either order) are merged and the result is normalised to
``i < j``, sorted.
"""

from __future__ import annotations

from itertools import chain
from typing import Sequence

import numpy as np

from ..errors import InputFileError, ParameterError
from .registry import column_error, format_rows, parse_table, read_text, skip_to_header, write_text

__all__ = ["read_contact_list", "write_contact_list"]


def _columns(path, header: str, line: int) -> tuple[int, int]:
    names = [n.strip().strip('"').strip().lower() for n in header.split(",")]
    for need in ("i", "j"):
        if need not in names:
            raise column_error(path, line, repr(need), names, ["i", "j"])
        if names.count(need) > 1:
            raise InputFileError(path, f"column {need!r} given twice", line)
    return names.index("i"), names.index("j")


def read_contact_list(path, n_particles: int) -> tuple[np.ndarray, np.ndarray]:
    """Read a contact list.

    Parameters
    ----------
    path : str or path-like
        CSV file with columns ``i`` and ``j`` (0-based particle rows).
    n_particles : int
        Number N of particles of the packing; rows must lie in ``0..N-1``.

    Returns
    -------
    i, j : ndarray of int64, shape (M,)
        The distinct contacts, ``i < j``, sorted by (i, j).

    Raises
    ------
    InputFileError
        Missing/empty file, missing column (with the nearest valid name),
        non-numeric or non-integer values, a row naming a particle that does
        not exist (< 0 or >= N) or a particle with itself, naming the line.
    """
    n = _count(n_particles)
    text = read_text(path)
    header, hline, body_at = skip_to_header(text)
    ci, cj = _columns(path, header, hline)
    data, line_of = parse_table(path, text[body_at:], hline + 1, (ci, cj), ("i", "j"), delimiter=",")
    a, b = data[:, 0], data[:, 1]
    _check_rows(path, a, b, n, line_of)
    i, j = np.minimum(a, b).astype(np.int64), np.maximum(a, b).astype(np.int64)
    pairs = np.unique(np.column_stack([i, j]), axis=0) if i.size else np.zeros((0, 2), dtype=np.int64)
    return np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])


def _count(n_particles) -> int:
    try:
        n = int(n_particles)
    except (TypeError, ValueError):
        raise ParameterError(f"n_particles: expected an integer >= 0, got {n_particles!r}") from None
    if n != n_particles or n < 0:
        raise ParameterError(f"n_particles: expected an integer >= 0, got {n_particles!r}")
    return n


def _check_rows(path, a: np.ndarray, b: np.ndarray, n: int, line_of) -> None:
    for v, name in ((a, "i"), (b, "j")):
        bad = ~np.isfinite(v) | (v != np.round(v))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            msg = f"column {name!r}: expected an integer particle row, found {float(v[k])!r}"
            raise InputFileError(path, msg, line_of(k))
    for v, name in ((a, "i"), (b, "j")):
        bad = (v < 0) | (v >= n)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            count = int(np.count_nonzero((a < 0) | (a >= n) | (b < 0) | (b >= n)))
            msg = (
                f"column {name!r}: particle {int(v[k])} does not exist; expected a 0-based row in 0..{n - 1} "
                f"(the packing has {n} particles; {count} row(s) out of range)"
            )
            raise InputFileError(path, msg, line_of(k))
    same = a == b
    if same.any():
        k = int(np.flatnonzero(same)[0])
        msg = f"contact of particle {int(a[k])} with itself (i = j = {int(a[k])}); expected two different particles"
        raise InputFileError(path, msg, line_of(k))


def write_contact_list(path, i: Sequence[int], j: Sequence[int]) -> None:
    """Write a contact list as CSV ``i,j``.

    Parameters
    ----------
    path : str or path-like
        The file (overwritten).
    i, j : array_like of int, shape (M,)
        0-based particle rows of each contact.

    Raises
    ------
    ParameterError
        ``i`` and ``j`` of different shapes or not integers.
    OutputError
        The file cannot be written.
    """
    i, j = np.asarray(i), np.asarray(j)
    if i.ndim != 1 or i.shape != j.shape:
        raise ParameterError(f"i, j: expected two arrays of shape (M,), got {i.shape} and {j.shape}")
    if i.size and (i.dtype.kind not in "iu" or j.dtype.kind not in "iu"):
        raise ParameterError(f"i, j: expected integer arrays, got {i.dtype} and {j.dtype}")
    write_text(path, chain(["i,j\n"], format_rows("%d,%d\n", [i.astype(np.int64), j.astype(np.int64)])))
