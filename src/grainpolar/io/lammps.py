"""LAMMPS / LIGGGHTS ``dump custom`` text files.

A dump holds one or more snapshots, each::

    ITEM: TIMESTEP
    1000
    ITEM: NUMBER OF ATOMS
    2
    ITEM: BOX BOUNDS pp pp ff
    xlo xhi
    ylo yhi
    zlo zhi
    ITEM: ATOMS id type x y z radius
    1 1 0.5 0.5 0 0.5
    2 1 1.5 0.5 0 0.5

The reader takes the LAST snapshot, finds columns by name (``x``/``xu`` or
scaled ``xs``/``xsu``, unscaled with the box bounds; ``radius``, or
``diameter`` halved; optional ``id``), sorts the particles by id, and makes
the orthogonal box the packing's box.  When all z are equal (LAMMPS 2D runs)
the packing is 2D and its box the (x, y) part.  Triclinic boxes
(``ITEM: BOX BOUNDS xy xz yz ...`` or ``abc origin``) are refused.
"""

from __future__ import annotations

import mmap
import os
import warnings
from itertools import chain

import numpy as np

from ..errors import InputFileError
from ..packing import Packing
from .registry import (
    Table,
    build_packing,
    column_error,
    decode,
    format_rows,
    next_line,
    os_error,
    parse_table,
    register_format,
    requested_axes,
    write_text,
)

__all__ = ["read_lammps", "write_lammps", "PeriodicBoxWarning"]


class PeriodicBoxWarning(UserWarning):
    """A dump's box is periodic along some axis; grainpolar reads its sides as walls (make_periodic makes it a cell)."""

_AXES = ("x", "y", "z")
#: accepted coordinate column names per axis, in order of preference
_COORDS = {a: (a, a + "u", a + "s", a + "su") for a in _AXES}
_KNOWN = ("id", "type", "mol", "mass", "radius", "diameter") + tuple(chain(*_COORDS.values())) + (
    "vx", "vy", "vz", "fx", "fy", "fz", "omegax", "omegay", "omegaz", "ix", "iy", "iz",
)
_MARK = b"ITEM: TIMESTEP"


# ------------------------------------------------------------- the snapshot
def _last_snapshot(path) -> tuple[bytes, int]:
    """Bytes of the last snapshot and their offset in the file (memory-mapped search)."""
    try:
        with open(os.fspath(path), "rb") as f:
            if os.fstat(f.fileno()).st_size == 0:
                raise InputFileError(path, "file is empty; expected a LAMMPS dump ('ITEM: TIMESTEP' ...)")
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                start = mm.rfind(_MARK)
                if start < 0:
                    first = mm[: min(len(mm), 60)].split(b"\n")[0].decode("utf-8", "replace")
                    msg = f"no 'ITEM: TIMESTEP' line: not a LAMMPS dump file (first line {first!r})"
                    raise InputFileError(path, msg, 1)
                return mm[start:], start
    except OSError as exc:
        raise os_error(path, exc) from None
    except ValueError as exc:  # mmap of something that is not a regular file
        raise InputFileError(path, f"cannot read the file ({exc})") from None


class _Lines:
    """1-based file line of line ``rel`` (1-based) of the snapshot; the prefix is counted on demand."""

    def __init__(self, path, offset: int):
        self.path, self.offset, self._base = path, offset, None

    def __call__(self, rel: int) -> int:
        if self._base is None:
            with open(os.fspath(self.path), "rb") as f:
                self._base = f.read(self.offset).count(b"\n")
        return self._base + rel


def _int_item(path, text: str, pos: int, rel: int, lines: _Lines, what: str) -> tuple[int, int, int]:
    line, pos = next_line(text, pos)
    try:
        return int(line.strip()), pos, rel + 1
    except ValueError:
        msg = f"expected {what} (an integer), found {line.strip()[:60]!r}"
        raise InputFileError(path, msg, lines(rel + 1)) from None


def _box_item(path, head: str, text: str, pos: int, rel: int, lines: _Lines):
    flags = head.split()[3:]
    if any(f in ("xy", "xz", "yz", "abc", "origin") for f in flags):
        msg = f"triclinic box ({head!r}) is not supported; expected an orthogonal box 'ITEM: BOX BOUNDS pp pp pp'"
        raise InputFileError(path, msg, lines(rel))
    bounds = []
    for axis in _AXES:
        line, pos = next_line(text, pos)
        rel += 1
        words = line.split()
        if len(words) == 3:
            msg = f"{axis} bounds have a tilt factor ({line.strip()!r}): triclinic boxes are not supported"
            raise InputFileError(path, msg, lines(rel))
        try:
            lo, hi = (float(w) for w in words)
        except ValueError:
            msg = f"expected the {axis} bounds '{axis}lo {axis}hi' (two numbers), found {line.strip()[:60]!r}"
            raise InputFileError(path, msg, lines(rel)) from None
        bounds.append((lo, hi))
    return np.array(bounds), pos, rel


_KNOWN_ITEMS = ("ITEM: TIMESTEP", "ITEM: NUMBER OF ATOMS", "ITEM: BOX BOUNDS", "ITEM: ATOMS")


def _parse_header(path, text: str, lines: _Lines) -> dict:
    """Sections of the snapshot up to ``ITEM: ATOMS``.

    Returns
    -------
    dict
        ``timestep``, ``n`` (atoms, or None), ``n_line``, ``bounds`` (3, 2)
        or None, ``columns`` (names), ``atoms_line`` (1-based line in the
        snapshot of ``ITEM: ATOMS``), ``body`` (the text after it).
    """
    out: dict = {"n": None, "n_line": None, "bounds": None, "timestep": None}
    pos, rel, other = 0, 0, False
    while pos < len(text):
        line, pos = next_line(text, pos)
        rel += 1
        head = line.strip()
        if head.startswith("ITEM: TIMESTEP"):
            out["timestep"], pos, rel = _int_item(path, text, pos, rel, lines, "the timestep")
        elif head.startswith("ITEM: NUMBER OF ATOMS"):
            out["n"], pos, rel = _int_item(path, text, pos, rel, lines, "the number of atoms")
            out["n_line"] = rel
        elif head.startswith("ITEM: BOX BOUNDS"):
            out["bounds"], pos, rel = _box_item(path, head, text, pos, rel, lines)
            out["periodic"] = [a for a, flag in zip(_AXES, head.split()[3:]) if flag == "pp"]
            out["box_line"] = rel - 3
        elif head.startswith("ITEM: ATOMS"):
            out.update(columns=head.split()[2:], atoms_line=rel, body=text[pos:])
            return out
        elif head.startswith("ITEM:"):  # UNITS, TIME, ...: skip its values
            other = True
            continue
        elif head and not other:
            raise InputFileError(path, f"expected an 'ITEM: ...' line, found {head[:60]!r}", lines(rel))
        if head.startswith(_KNOWN_ITEMS):
            other = False
    msg = f"the last snapshot (timestep {out['timestep']}) has no 'ITEM: ATOMS ...' section"
    raise InputFileError(path, msg, lines(1))


def _pick(path, columns: list[str], where) -> dict[str, str]:
    """Column to use per axis (x, y, optional z), for the radius (``r``) and ``id``."""
    have = set(columns)
    if len(have) != len(columns):
        dup = next(c for c in columns if columns.count(c) > 1)
        raise InputFileError(path, f"column {dup!r} given twice in 'ITEM: ATOMS'", where())
    pick = {}
    for axis in _AXES:
        name = next((c for c in _COORDS[axis] if c in have), None)
        if name is None and axis != "z":
            desc = " or ".join(repr(c) for c in _COORDS[axis])
            raise column_error(path, where(), desc, columns, _KNOWN)
        if name is not None:
            pick[axis] = name
    rad = next((c for c in ("radius", "diameter") if c in have), None)
    if rad is None:
        raise column_error(path, where(), "'radius' (or 'diameter')", columns, _KNOWN)
    pick["r"] = rad
    if "id" in have:
        pick["id"] = "id"
    return pick


def read_lammps(path, dim: int | None = None, box=None, overlap_threshold: float = 0.05, periodic=None) -> Packing:
    """Read the last snapshot of a LAMMPS/LIGGGHTS ``dump custom`` file.

    Parameters
    ----------
    path : str or path-like
        The dump file.
    dim : {None, 2, 3}
        None: 2D when all z are equal (or there is no z column), else 3D.
        2 requires all z equal; 3 requires a z column.
    box : array_like, shape (2 d,), optional
        Box replacing the dump's BOX BOUNDS [length].
    overlap_threshold : float
        Warn when two particles overlap by more than this fraction of the
        smaller diameter.
    periodic : None, "file", bool or sequence of d bool
        None: the box's sides are walls, with a :class:`PeriodicBoxWarning`
        where BOX BOUNDS says ``pp`` (False: walls, no warning).  ``"file"``: the ``pp`` axes are a
        periodic cell (atoms a little outside it, as LAMMPS leaves them between
        re-neighbourings, wrapped in).  Flags: those axes.

    Returns
    -------
    Packing
        Sorted by id; centres (N, d) [length] (scaled columns unscaled with
        the box), radii (N,) [length] (``diameter`` halved), box (2 d,) from
        BOX BOUNDS.

    Raises
    ------
    InputFileError
        Not a dump, triclinic box, missing columns (with the nearest valid
        name), truncated snapshot, non-numeric/NaN values, radii <= 0,
        duplicate ids or centres, centres outside the box, dimension mismatch.
    """
    raw, offset = _last_snapshot(path)
    lines = _Lines(path, offset)
    text = decode(path, raw, first_line=lambda: lines(1))
    head = _parse_header(path, text, lines)
    at_atoms = lambda: lines(head["atoms_line"])  # noqa: E731
    pick = _pick(path, head["columns"], at_atoms)
    order = list(pick)
    usecols = [head["columns"].index(pick[k]) for k in order]
    names = [pick[k] for k in order]
    data, line_of = parse_table(path, head["body"], lambda: lines(head["atoms_line"] + 1), usecols, names, None)
    if head["n"] is not None and len(data) != head["n"]:
        msg = (
            f"expected {head['n']} atoms (ITEM: NUMBER OF ATOMS, line {lines(head['n_line'])}) in the last snapshot "
            f"(timestep {head['timestep']}), found {len(data)} rows; is the file truncated?"
        )
        raise InputFileError(path, msg, at_atoms())
    got = {k: data[:, c] for c, k in enumerate(order)}
    centres, file_box = _unscale(path, got, pick, head["bounds"], at_atoms)
    radii = got["r"] / 2.0 if pick["r"] == "diameter" else got["r"]
    ids = got.get("id")
    rows_line = line_of
    if ids is not None:
        perm = np.argsort(ids, kind="stable")
        centres, radii, ids = centres[perm], radii[perm], ids[perm]
        rows_line = lambda k: line_of(int(perm[k]))  # noqa: E731
    table = Table(
        path=str(path),
        centres=np.ascontiguousarray(centres),
        radii=np.ascontiguousarray(radii),
        line_of=rows_line,
        ids=ids,
        box=file_box,
        columns=tuple(pick[a] for a in _AXES if a in pick),
        radius_column=pick["r"],
        z_optional=True,
    )
    declared = [a in head.get("periodic", []) for a in _AXES]
    packing = build_packing(table, dim=dim, box=box, overlap_threshold=overlap_threshold,
                            periodic=requested_axes(periodic, declared))
    walls = [a for a, on in zip(_AXES, declared) if on and _AXES.index(a) < packing.dim]
    if walls and periodic is None:  # periodic=False: walls asked for, nothing to say
        msg = (
            f"{path}, line {lines(head['box_line'])}: the box is periodic along {', '.join(walls)} (BOX BOUNDS 'pp'); "
            "grainpolar reads its sides as walls: no contacts across the periodic boundary, and side supports and "
            "loads act on particles next to those sides; for the periodic cell read it with periodic='file' "
            "(Python) or give --periodic file to 'grainpolar tensor', 'stress' or 'cg'"
        )
        warnings.warn(msg, PeriodicBoxWarning, stacklevel=2)
    return packing


def _unscale(path, got: dict, pick: dict, bounds, where):
    """Centres (N, k) [length] from the picked columns, and the box (2 k,) or None."""
    axes = [a for a in _AXES if a in pick]
    scaled = [a for a in axes if "s" in pick[a][1:]]
    if scaled and bounds is None:
        raise InputFileError(path, f"scaled coordinates {[pick[a] for a in scaled]} need 'ITEM: BOX BOUNDS'", where())
    cols = []
    for k, a in enumerate(axes):
        v = got[a]
        if a in scaled:
            lo, hi = bounds[k]
            v = lo + v * (hi - lo)
        cols.append(v)
    centres = np.column_stack(cols)
    file_box = None
    if bounds is not None:
        b = bounds[: len(axes)]
        file_box = np.concatenate([b[:, 0], b[:, 1]])
    return centres, file_box


def write_lammps(path, packing: Packing, timestep: int = 0) -> None:
    """Write a packing as one ``dump custom`` snapshot: ``id type x y z radius``.

    The box is the packing's box (or its extent), ``pp`` along the axes
    where it is a periodic cell, ``ff`` along the others; 2D packings get z = 0 in a
    box with z bounds -0.5, 0.5 (as LAMMPS writes 2D runs).  Floats at full
    precision (``%.17g``); ids are written as they are, type 1.

    Parameters
    ----------
    path : str or path-like
        The file (overwritten).
    packing : Packing
        What to write.
    timestep : int
        Value of ``ITEM: TIMESTEP``.

    Raises
    ------
    OutputError
        The file cannot be written.
    """
    d, n = packing.dim, packing.n
    e = packing.extent
    lo, hi = list(e[:d]), list(e[d:])
    if d == 2:
        lo, hi = lo + [-0.5], hi + [0.5]
    z = packing.centres[:, 2] if d == 3 else np.zeros(n)
    flags = " ".join("pp" if on else "ff" for on in tuple(packing.periodic) + (False,) * (3 - d))  # a cell stays one
    head = (
        f"ITEM: TIMESTEP\n{int(timestep)}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS {flags}\n"
        + "".join(f"{a:.17g} {b:.17g}\n" for a, b in zip(lo, hi))
        + "ITEM: ATOMS id type x y z radius\n"
    )
    cols = [packing.ids, np.ones(n, dtype=np.int64), packing.centres[:, 0], packing.centres[:, 1], z, packing.radii]
    write_text(path, chain([head], format_rows("%d %d %.17g %.17g %.17g %.17g\n", cols)))


register_format("lammps", (".dump", ".lammpstrj", ".lmp"), read_lammps, write_lammps)
