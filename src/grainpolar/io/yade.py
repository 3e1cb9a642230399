"""YADE sphere text files: what ``yade.export.text`` / ``export.textExt`` write.

``export.textExt(filename, format=F, comment=C)`` writes a first line
``#format F``, then (when given) a comment line ``# C``, then one sphere per
line, values separated by tabs::

    #format x_y_z_r
    0.5	0.5	0	0.5
    ...

The column layout is the format name split at ``_``: ``x_y_z_r`` (the
default, and what ``export.text`` writes), ``x_y_z_r_matId``,
``id_x_y_z_r_matId``, ``x_y_z_r_attrs`` (extra columns after r) and
``x_y_z_r_clumpId``.  Lines starting with ``#`` are comments (as in
``ymport.textExt``); a file without a ``#format`` line is read as
``x_y_z_r``.  A file whose z are all equal is a 2D packing of disks at
centres (x, y) unless ``dim=3`` is asked.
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
    write_text,
)

__all__ = ["read_yade", "write_yade", "YADE_FORMATS"]

#: the sphere formats of ``yade.export.textExt`` that carry x, y, z, r
YADE_FORMATS = ("x_y_z_r", "x_y_z_r_matId", "id_x_y_z_r_matId", "x_y_z_r_attrs", "x_y_z_r_clumpId")
_TOKENS = ("id", "x", "y", "z", "r", "matId", "clumpId", "attrs")


def _format_line(path, text: str) -> tuple[str, int]:
    """The ``#format`` name and its line (default ``x_y_z_r``, line 0) from the leading comments."""
    pos, number = 0, 0
    while pos < len(text):
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        line = text[pos:end].strip()
        number += 1
        pos = end + 1
        if not line:
            continue
        if not line.startswith("#"):
            if line.split()[0] in ("LIGGGHTS", "LAMMPS"):
                msg = "this is a LAMMPS/LIGGGHTS data file (textExt format 'liggghts_in'), not a YADE sphere list"
                raise InputFileError(path, msg, number)
            break
        words = line.lstrip("#").split()
        if line.startswith("#format"):
            if len(words) < 2:
                msg = f"'#format' line names no format; expected one of {list(YADE_FORMATS)}"
                raise InputFileError(path, msg, number)
            return words[1], number
    return "x_y_z_r", 0


def _layout(path, name: str, line: int) -> dict[str, int]:
    tokens = name.split("_")
    cols = {t: k for k, t in enumerate(tokens)}
    if "attrs" in cols:
        tokens = tokens[: cols["attrs"]]
        cols = {t: k for k, t in enumerate(tokens)}
    for need in ("x", "y", "r"):
        if need not in cols:
            err = column_error(path, line or None, f"{need!r} in '#format {name}'", tokens, list(_TOKENS))
            msg = f"{err.detail}; YADE sphere formats: {list(YADE_FORMATS)}"
            raise InputFileError(path, msg, line or None)
    return cols


def read_yade(path, dim: int | None = None, box=None, overlap_threshold: float = 0.05) -> Packing:
    """Read a YADE ``export.text`` / ``export.textExt`` sphere file.

    Parameters
    ----------
    path : str or path-like
        The file.
    dim : {None, 2, 3}
        None: 2D (centres (x, y)) when all z are equal, else 3D.  2 requires
        all z equal; 3 keeps z.
    box : array_like, shape (2 d,), optional
        Box [length] (YADE text files carry none); centres must lie inside.
    overlap_threshold : float
        Warn when two particles overlap by more than this fraction of the
        smaller diameter.

    Returns
    -------
    Packing
        Centres (N, d) and radii (N,) [length] in file order; ids from the
        ``id`` column (format ``id_x_y_z_r_matId``) or ``0..N-1``.

    Raises
    ------
    InputFileError
        Missing/empty file, unsupported ``#format``, too few or non-numeric
        fields, NaN/inf, radii <= 0, coincident centres, dimension mismatch.
    """
    text = read_text(path)
    name, fline = _format_line(path, text)
    cols = _layout(path, name, fline)
    order = [c for c in ("id", "x", "y", "z", "r") if c in cols]
    data, line_of = parse_table(path, text, 1, [cols[c] for c in order], order, delimiter=None)
    got = {c: data[:, k] for k, c in enumerate(order)}
    xyz = [c for c in ("x", "y", "z") if c in got]
    table = Table(
        path=str(path),
        centres=np.column_stack([got[c] for c in xyz]),
        radii=np.ascontiguousarray(got["r"]),
        line_of=line_of,
        ids=got.get("id"),
        columns=tuple(xyz),
        radius_column="r",
        z_optional=True,
    )
    return build_packing(table, dim=dim, box=box, overlap_threshold=overlap_threshold)


def write_yade(path, packing: Packing) -> None:
    """Write a packing as YADE text (readable by ``yade.ymport.textExt``).

    ``#format x_y_z_r`` when the ids are ``0..N-1``, else
    ``#format id_x_y_z_r_matId`` (matId 0).  2D packings get z = 0.  Values
    are tab-separated, floats at full precision (``%.17g``).

    Parameters
    ----------
    path : str or path-like
        The file (overwritten).
    packing : Packing
        What to write; its box is not stored.

    Raises
    ------
    OutputError
        The file cannot be written.
    """
    z = packing.centres[:, 2] if packing.dim == 3 else np.zeros(packing.n)
    xyzr = [packing.centres[:, 0], packing.centres[:, 1], z, packing.radii]
    if np.array_equal(packing.ids, np.arange(packing.n)):
        head, row, cols = "#format x_y_z_r\n", "%.17g\t%.17g\t%.17g\t%.17g\n", xyzr
    else:
        cols = [packing.ids, *xyzr, np.zeros(packing.n, dtype=np.int64)]
        head, row = "#format id_x_y_z_r_matId\n", "%d\t%.17g\t%.17g\t%.17g\t%.17g\t%d\n"
    write_text(path, chain([head], format_rows(row, cols)))


register_format("yade", (".txt", ".yade"), read_yade, write_yade)
