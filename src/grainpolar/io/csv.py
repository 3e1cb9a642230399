"""Packings as CSV: a header naming the columns, then one particle per row.

Reading
    Header ``x,y,r`` (2D) or ``x,y,z,r`` (3D), optional ``id`` column, any
    column order, names case-insensitive with surrounding whitespace (and
    double quotes) ignored, ``radius`` accepted for ``r``; other columns are
    ignored.  Blank lines and lines starting with ``#`` are skipped.  Rows keep
    their order: row k of the file is particle k of the packing.
Writing
    ``id,x,y,r`` or ``id,x,y,z,r`` with every float at full precision
    (``%.17g``, exact round trip).  The box is not stored.
"""

from __future__ import annotations

from itertools import chain

import numpy as np

from ..errors import InputFileError
from ..packing import Packing
from .registry import (
    Table,
    build_packing,
    column_error,
    format_rows,
    parse_table,
    read_text,
    register_format,
    skip_to_header,
    write_text,
)

__all__ = ["read_csv", "write_csv"]

#: accepted header names -> canonical column
ALIASES = {"id": "id", "x": "x", "y": "y", "z": "z", "r": "r", "radius": "r"}


def _header_names(header: str) -> list[str]:
    return [n.strip().strip('"').strip("'").strip().lower() for n in header.split(",")]


def _looks_numeric(names: list[str]) -> bool:
    try:
        [float(n) for n in names]
    except ValueError:
        return False
    return True


def _columns(path, header: str, line: int) -> dict[str, int]:
    """Map canonical column -> 0-based field index from the header line."""
    names = _header_names(header)
    if _looks_numeric(names):
        msg = f"expected a header line naming the columns (x,y,r or x,y,z,r), found numbers {header.strip()[:60]!r}"
        raise InputFileError(path, msg, line)
    where: dict[str, int] = {}
    spelled: dict[str, str] = {}
    for k, name in enumerate(names):
        canon = ALIASES.get(name)
        if canon is None:
            continue
        if canon in where:
            msg = (
                f"column {canon!r} given twice (as {spelled[canon]!r} and {name!r}, "
                f"fields {where[canon] + 1} and {k + 1})"
            )
            raise InputFileError(path, msg, line)
        where[canon] = k
        spelled[canon] = name
    for need, desc in (("x", "'x'"), ("y", "'y'"), ("r", "'r' (or 'radius')")):
        if need not in where:
            raise column_error(path, line, desc, names, list(ALIASES))
    return where


def read_csv(path, dim: int | None = None, box=None, overlap_threshold: float = 0.05) -> Packing:
    """Read a packing from a CSV file.

    Parameters
    ----------
    path : str or path-like
        The file.
    dim : {None, 2, 3}
        None: 3D when there is a ``z`` column, else 2D.  2 with a ``z``
        column requires all z equal (dropped); 3 requires a ``z`` column.
    box : array_like, shape (2 d,), optional
        Box [length]; every centre must lie inside it.
    overlap_threshold : float
        Warn when two particles overlap by more than this fraction of the
        smaller diameter.

    Returns
    -------
    Packing
        Centres (N, d), radii (N,) [length], ids from the ``id`` column or
        ``0..N-1``, in file row order.

    Raises
    ------
    InputFileError
        Missing/empty file, bad header (with the nearest valid column name),
        non-numeric, NaN or infinite values, radii <= 0, duplicate ids or
        centres, dimension mismatch, centres outside ``box``.
    """
    text = read_text(path)
    header, hline, body_at = skip_to_header(text)
    cols = _columns(path, header, hline)
    order = [c for c in ("id", "x", "y", "z", "r") if c in cols]
    body = text[body_at:]
    data, line_of = parse_table(path, body, hline + 1, [cols[c] for c in order], order, delimiter=",")
    got = {c: data[:, k] for k, c in enumerate(order)}
    xyz = [c for c in ("x", "y", "z") if c in got]
    table = Table(
        path=str(path),
        centres=np.column_stack([got[c] for c in xyz]),
        radii=np.ascontiguousarray(got["r"]),
        line_of=line_of,
        ids=got.get("id"),
        columns=tuple(xyz),
        radius_column=_header_names(header)[cols["r"]],
    )
    return build_packing(table, dim=dim, box=box, overlap_threshold=overlap_threshold)


def write_csv(path, packing: Packing) -> None:
    """Write a packing as CSV: ``id,x,y,r`` (2D) or ``id,x,y,z,r`` (3D).

    Parameters
    ----------
    path : str or path-like
        The file (overwritten).
    packing : Packing
        Centres and radii are written with ``%.17g`` (exact round trip).

    Raises
    ------
    OutputError
        The file cannot be written.
    """
    names = ["id", "x", "y", "z"][: 1 + packing.dim] + ["r"]
    cols = [packing.ids] + [packing.centres[:, k] for k in range(packing.dim)] + [packing.radii]
    row = "%d" + ",%.17g" * (packing.dim + 1) + "\n"
    write_text(path, chain([",".join(names) + "\n"], format_rows(row, cols)))


register_format("csv", (".csv",), read_csv, write_csv)
