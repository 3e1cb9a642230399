"""LAMMPS and LIGGGHTS ``dump local`` files of contact forces.

A dump local holds one or more snapshots, each::

    ITEM: TIMESTEP
    4000
    ITEM: NUMBER OF ENTRIES
    21
    ITEM: BOX BOUNDS ff ff ff
    xlo xhi
    ylo yhi
    zlo zhi
    ITEM: ENTRIES index c_pl[1] c_pl[2] c_pf[1] c_pf[2] ...
    1 13 16 -0.81 -2.29 ...

The reader takes the **last** snapshot.  What each column holds depends on
the computes it was written from:

* **LAMMPS** (``lammps-local``): ``compute property/local patom1 patom2`` and
  ``compute pair/local fx fy fz p1 p2 p3 ...`` (both with ``cutoff radius``
  for granular pair styles, so that their rows match).  ``fx fy fz`` is the
  force on atom 1 (for the granular styles its normal part); with ``pair_style
  granular``, ``p1-p3`` are the tangential force on atom 1, ``p5-p7`` the
  rolling torque on atom 1, ``p9`` the twisting torque about
  ``x_1 - x_2``, ``p10-p12`` the vector ``x_1 - x_2``.  The column labels
  ``c_ID[k]`` do not say which is which: name each dumped column's role with
  ``columns=`` (``--columns`` on the command line), one role per column, or
  give the columns these names in the file (``dump_modify colname``).  Roles:
  ``id1 id2`` (or ``patom1 patom2``), ``fx fy fz``, ``p1 p2 p3``,
  ``p5 p6 p7``, ``p9``, ``p10 p11 p12``; ``-`` (or any other name) for a
  column to ignore.
* **LIGGGHTS** (``liggghts-local``): ``compute pair/gran/local`` writes its
  values in a fixed order (``pos`` 6, ``vel`` 6, ``id`` 3, ``force`` 3,
  ``force_normal`` 3, ``force_tangential`` 3, ``torque`` 3, ``torque_normal``
  3, ``torque_tangential`` 3, ``history`` N, ``contactArea`` 1, ``delta`` 1,
  ``contactPoint`` 3, ``ms_id`` 2; ``heatFlux`` last), whichever order the
  keywords are typed in; a label ``c_ID[k]`` is the k-th value.  Give the
  compute's keywords with ``keywords=`` (``--keywords``; default: what the
  compute writes without keywords, ``pos vel id force torque history
  contactArea``); ``history=N`` when a value after the history is needed.
  ``force`` is the force on the first particle, ``torque`` its whole torque
  from the contact about its centre (LIGGGHTS' ``delta_torque``, so the
  moment of the tangential force is in it and is subtracted), ``id`` its
  third value 1 for a contact across a periodic boundary (kept when the
  positions' box is a periodic cell, left out otherwise).
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import InputFileError, ParameterError
from ..io.lammps import _last_snapshot, _Lines
from ..io.registry import decode, next_line, parse_table
from .snapshot import ContactRecords

__all__ = ["LAMMPS_ROLES", "LIGGGHTS_DEFAULT", "LIGGGHTS_KEYWORDS", "read_lammps_local", "read_liggghts_local"]

#: Column roles of a LAMMPS dump local (aliases map to the first name).
LAMMPS_ROLES = ("id1", "id2", "fx", "fy", "fz", "p1", "p2", "p3", "p5", "p6", "p7", "p9", "p10", "p11", "p12")
_ALIASES = {"patom1": "id1", "patom2": "id2", "batom1": "id1", "batom2": "id2"}

#: compute pair/gran/local values in the order it writes them: (keyword, count); None: the history's length.
LIGGGHTS_KEYWORDS = (
    ("pos", 6), ("vel", 6), ("id", 3), ("force", 3), ("force_normal", 3), ("force_tangential", 3), ("torque", 3),
    ("torque_normal", 3), ("torque_tangential", 3), ("history", None), ("contactArea", 1), ("delta", 1),
    ("contactPoint", 3), ("ms_id", 2), ("heatFlux", 1),
)
#: The keywords of ``compute ID all pair/gran/local`` without keywords.
LIGGGHTS_DEFAULT = ("pos", "vel", "id", "force", "torque", "history", "contactArea")

_LABEL = re.compile(r"^c_([A-Za-z0-9_]+)\[(\d+)\]$")


def _dump_local(path):
    """The last snapshot: timestep, entry count, column labels, body text, line of the ENTRIES item, lines map."""
    raw, offset = _last_snapshot(path)
    lines = _Lines(path, offset)
    text = decode(path, raw, first_line=lambda: lines(1))
    pos, rel = 0, 0
    out = {"timestep": None, "n": None, "n_rel": None}
    while pos < len(text):
        line, pos = next_line(text, pos)
        rel += 1
        head = line.strip()
        if head.startswith(("ITEM: TIMESTEP", "ITEM: NUMBER OF ENTRIES")):
            key = "timestep" if "TIMESTEP" in head else "n"
            value, pos = next_line(text, pos)
            rel += 1
            try:
                out[key] = int(value.strip())
            except ValueError:
                what = "the timestep" if key == "timestep" else "the number of entries"
                raise InputFileError(path, f"expected {what} (an integer), found {value.strip()[:60]!r}", lines(rel)) from None
            if key == "n":
                out["n_rel"] = rel
        elif head.startswith("ITEM: ENTRIES"):
            out.update(labels=head.split()[2:], entries_rel=rel, body=text[pos:], lines=lines)
            return out
        elif head.startswith("ITEM: ATOMS"):
            msg = "this is a per-atom dump ('ITEM: ATOMS'): expected a dump local of contacts ('ITEM: ENTRIES ...')"
            raise InputFileError(path, msg, lines(rel))
    msg = "the last snapshot has no 'ITEM: ENTRIES ...' section: expected a LAMMPS/LIGGGHTS dump local"
    raise InputFileError(path, msg, lines(1))


def _read_columns(path, head, usecols: list[int], names: list[str]):
    """The numeric columns ``usecols`` of the last snapshot, checked against NUMBER OF ENTRIES."""
    lines = head["lines"]
    first = lambda: lines(head["entries_rel"] + 1)
    n = head["n"]
    if n == 0 or not head["body"].strip():
        data, line_of = np.zeros((0, len(usecols))), (lambda row: first())
    else:
        data, line_of = parse_table(path, head["body"], first, usecols, names, None)
    if n is not None and len(data) != n:
        msg = (f"expected {n} entries (ITEM: NUMBER OF ENTRIES, line {lines(head['n_rel'])}) in the last snapshot "
               f"(timestep {head['timestep']}), found {len(data)} rows; is the file truncated?")
        raise InputFileError(path, msg, lines(head["entries_rel"]))
    return data, line_of


def _ids(path, values: np.ndarray, name: str, line_of) -> np.ndarray:
    bad = ~np.isfinite(values) | (values != np.round(values))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputFileError(path, f"column {name!r}: expected an integer particle id, found {float(values[k])!r}", line_of(k))
    return values.astype(np.int64)


def _finite(path, data: np.ndarray, names, line_of) -> None:
    bad = ~np.isfinite(data)
    if bad.any():
        k, c = (int(v) for v in np.argwhere(bad)[0])
        raise InputFileError(path, f"column {names[c]!r}: expected a finite number, found {float(data[k, c])!r}", line_of(k))


def read_lammps_local(path, columns=None) -> ContactRecords:
    """Read the last snapshot of a LAMMPS ``dump local`` of contact forces.

    Parameters
    ----------
    path : str or path-like
        The dump.
    columns : sequence of str or str, optional
        Role of each column of ``ITEM: ENTRIES`` in order (comma- or
        space-separated string or a sequence), see :data:`LAMMPS_ROLES`;
        default: the column labels of the file (``dump_modify colname``).

    Returns
    -------
    ContactRecords
        Ids, force on atom 1 (``fx fy fz`` plus ``p1 p2 p3`` when present),
        rolling moment ``p5 p6 p7`` and twisting moment ``p9``.

    Raises
    ------
    InputFileError
        Not a dump local, a truncated snapshot, a role given twice or
        missing (``id1 id2 fx fy``), a count of roles that is not the count of
        columns, non-numeric values, ids that are not integers.
    """
    head = _dump_local(path)
    labels = head["labels"]
    where = head["lines"](head["entries_rel"])
    if columns is None:
        roles = [_ALIASES.get(c, c) for c in labels]
    else:
        roles = [c for c in re.split(r"[,\s]+", columns.strip())] if isinstance(columns, str) else [str(c) for c in columns]
        roles = [_ALIASES.get(c, c) for c in roles if c]
        if len(roles) != len(labels):
            msg = (f"columns: {len(roles)} roles given ({' '.join(roles)}) for the {len(labels)} columns of "
                   f"'ITEM: ENTRIES' ({' '.join(labels)}); expected one role per column ('-' to ignore one)")
            raise InputFileError(path, msg, where)
    picked = {}
    for k, role in enumerate(roles):
        if role in LAMMPS_ROLES:
            if role in picked:
                raise InputFileError(path, f"column role {role!r} given twice (columns {picked[role] + 1} and {k + 1})", where)
            picked[role] = k
    missing = [r for r in ("id1", "id2", "fx", "fy") if r not in picked]
    if missing:
        generic = all(_LABEL.match(c) or c == "index" for c in labels)
        hint = ("; the labels c_ID[k] do not say what the columns hold: pass columns=... (--columns), e.g. "
                "'- id1 id2 fx fy fz p1 p2 p3 p5 p6 p7 p9 p10 p11 p12' for 'index c_pl[1] c_pl[2] c_pf[1] ... c_pf[13]'"
                if generic and columns is None else f"; roles known: {' '.join(LAMMPS_ROLES)}")
        msg = f"missing column role(s) {' '.join(missing)}; columns {' '.join(labels)} read as roles {' '.join(roles)}{hint}"
        raise InputFileError(path, msg, where)
    order = list(picked)
    data, line_of = _read_columns(path, head, [picked[r] for r in order], [labels[picked[r]] for r in order])
    col = {r: data[:, k] for k, r in enumerate(order)}
    _finite(path, data, [labels[picked[r]] for r in order], line_of)
    n = data.shape[0]
    zero = np.zeros(n)

    def vec(names):
        return np.column_stack([col.get(r, zero) for r in names])

    force = vec(("fx", "fy", "fz"))
    if any(r in col for r in ("p1", "p2", "p3")):
        force = force + vec(("p1", "p2", "p3"))
    moment = vec(("p5", "p6", "p7")) if any(r in col for r in ("p5", "p6", "p7")) else None
    twist = col.get("p9")
    ab = vec(("p10", "p11", "p12")) if all(r in col for r in ("p10", "p11", "p12")) else None
    if twist is not None and ab is not None:
        dist = np.linalg.norm(ab, axis=1)
        tw = twist[:, None] * ab / np.where(dist > 0, dist, 1.0)[:, None]
        moment = tw if moment is None else moment + tw
        twist = None
    return ContactRecords(str(path), "lammps-local", _ids(path, col["id1"], labels[picked["id1"]], line_of),
                          _ids(path, col["id2"], labels[picked["id2"]], line_of), force, line_of, moment=moment,
                          twist=twist, separation=ab, timestep=head["timestep"])


def _liggghts_layout(keywords, history: int | None):
    """1-based first value of each keyword of a compute pair/gran/local; None past an unsized history."""
    names = [k for k, _ in LIGGGHTS_KEYWORDS]
    kws = [str(k) for k in keywords]
    unknown = [k for k in kws if k not in names]
    if unknown:
        raise ParameterError(f"keywords: unknown compute pair/gran/local keyword {unknown[0]!r}; known: {' '.join(names)}")
    start, at = {}, 1
    for name, count in LIGGGHTS_KEYWORDS:
        if name not in kws or name == "heatFlux":
            continue
        if at is not None:
            start[name] = at
        if count is None:
            count = history
        at = None if (at is None or count is None) else at + count
    return start


def read_liggghts_local(path, keywords=None, history: int | None = None) -> ContactRecords:
    """Read the last snapshot of a LIGGGHTS ``dump local`` of ``compute pair/gran/local``.

    Parameters
    ----------
    path : str or path-like
        The dump.
    keywords : sequence of str or str, optional
        The compute's keywords (default :data:`LIGGGHTS_DEFAULT`); ``id`` and
        ``force`` (or ``force_normal`` and ``force_tangential``) are needed.
    history : int, optional
        Number of history values, needed only to locate ``contactArea``,
        ``delta`` or ``contactPoint`` when ``history`` is among the keywords.

    Returns
    -------
    ContactRecords
        Ids, force on the first particle, its torque (``torque``) and the
        contact point (``contactPoint``) where dumped.

    Raises
    ------
    InputFileError
        Not a dump local, a truncated snapshot, labels that are not
        ``c_ID[k]`` of one compute, the id or force columns not dumped.
    """
    head = _dump_local(path)
    labels = head["labels"]
    where = head["lines"](head["entries_rel"])
    if keywords is None:
        kws = list(LIGGGHTS_DEFAULT)
    else:
        kws = [k for k in re.split(r"[,\s]+", keywords.strip()) if k] if isinstance(keywords, str) else list(keywords)
    try:
        start = _liggghts_layout(kws, history)
    except ParameterError as exc:
        raise InputFileError(path, str(exc), where) from None
    value_col = {}
    computes = set()
    for c, lab in enumerate(labels):
        m = _LABEL.match(lab)
        if m:
            computes.add(m.group(1))
            value_col[int(m.group(2))] = c
    if len(computes) > 1:
        raise InputFileError(path, f"columns of several computes ({', '.join(sorted(computes))}); expected the values "
                                   "of one compute pair/gran/local (c_ID[k])", where)

    def cols(name, count):
        if name not in start:
            return None
        ks = range(start[name], start[name] + count)
        if not all(k in value_col for k in ks):
            return None
        return [value_col[k] for k in ks]

    want = {"id": cols("id", 3), "force": cols("force", 3), "fn": cols("force_normal", 3),
            "ft": cols("force_tangential", 3), "torque": cols("torque", 3), "cp": cols("contactPoint", 3)}
    need_hist = any(k in kws for k in ("contactArea", "delta", "contactPoint")) and "history" in kws and history is None
    if want["id"] is None:
        msg = (f"the particle ids (keyword 'id', values c_ID[{start.get('id', '?')}..]) are not among the columns "
               f"{' '.join(labels)} (compute keywords read as {' '.join(kws)}); expected the dump to hold them")
        raise InputFileError(path, msg, where)
    if want["force"] is None and (want["fn"] is None or want["ft"] is None):
        msg = (f"the force (keyword 'force', or 'force_normal' and 'force_tangential') is not among the columns "
               f"{' '.join(labels)} (compute keywords read as {' '.join(kws)}); pass keywords=... (--keywords) as "
               "given to compute pair/gran/local")
        raise InputFileError(path, msg, where)
    if "contactPoint" in kws and want["cp"] is None and need_hist:
        raise InputFileError(path, "contactPoint comes after the history values: pass history=N (--history N), the "
                                   "number of history values of the pair style", where)
    order = [k for k in ("id", "force", "fn", "ft", "torque", "cp") if want[k] is not None]
    usecols = [c for k in order for c in want[k]]
    data, line_of = _read_columns(path, head, usecols, [labels[c] for c in usecols])
    _finite(path, data, [labels[c] for c in usecols], line_of)
    got, at = {}, 0
    for k in order:
        got[k] = data[:, at:at + 3]
        at += 3
    ids = got["id"]
    id_a = _ids(path, ids[:, 0], labels[want["id"][0]], line_of)
    id_b = _ids(path, ids[:, 1], labels[want["id"][1]], line_of)
    force = got["force"] if "force" in got else got["fn"] + got["ft"]
    # id flag 1: a contact through a periodic side, kept or left out by build_snapshot as the packing is a cell or not
    return ContactRecords(str(path), "liggghts-local", id_a, id_b, force, line_of, torque=got.get("torque"),
                          point=got.get("cp"), timestep=head["timestep"], image=ids[:, 2] != 0)
