"""A DEM snapshot: particles, their contacts and the contact forces and moments read from a file.

Every contact-force reader (:mod:`grainpolar.snapshot.formats`) turns its file
into :class:`ContactRecords`: one row per contact line, naming the two
particles by their **ids** and giving the force (and where the file has one,
the moment) on the first of them, in the file's own frame and signs already
converted to grainpolar's (force and moment **on** the named particle,
tension positive).  :func:`build_snapshot` matches the ids to the rows of a
packing (the positions file), orders each contact ``i < j`` as
:class:`~grainpolar.contacts.Contacts` does (the force and moment on ``i``
change sign where the file named ``j`` first), merges the contacts a file
lists twice (MercuryDPM writes each from both sides) and builds the contact
geometry, so that every quantity of the package (particle stresses, the
out-of-balance forces) applies to a snapshot exactly as to a DEM solution.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from ..contacts import Contacts, contacts_from_pairs
from ..errors import InputFileError, ParameterError
from ..packing import Packing

__all__ = ["BoundaryForces", "ContactRecords", "Snapshot", "SnapshotWarning", "build_snapshot"]


class SnapshotWarning(UserWarning):
    """Contacts of a force file left out of a snapshot or taken as wall forces, out-of-plane components dropped."""


@dataclass
class ContactRecords:
    """The contact lines of a force file, before they are matched to a packing.

    Parameters
    ----------
    path : str
        The file, for messages.
    format : str
        The format name.
    id_a, id_b : ndarray of int64, shape (C,)
        Particle ids of each contact as the file names them.
    force : ndarray, shape (C, 3)
        Force on particle ``a`` [force] (z = 0 for a 2D file).
    line_of : callable
        ``line_of(row)``: 1-based file line of contact row ``row`` (0-based).
    moment : ndarray, shape (C, 3), optional
        Contact couple on ``a`` [force*length]: the rolling and twisting
        moment, **without** the moment of the force about ``a``'s centre.
    torque : ndarray, shape (C, 3), optional
        Total torque on ``a`` about its centre [force*length] (LIGGGHTS):
        :func:`build_snapshot` subtracts ``r_a x f`` (``r_a`` from ``a``'s
        centre to the contact point) to get the couple.
    twist : ndarray, shape (C,), optional
        Twisting moment on ``a`` about ``(x_a - x_b) / |x_a - x_b|`` (LAMMPS
        ``pair granular`` p9), added to ``moment``.
    point : ndarray, shape (C, 3), optional
        Contact point [length]; None: on the line of centres in the middle of
        the gap or overlap (:func:`~grainpolar.contacts.contacts_from_pairs`).
    separation : ndarray, shape (C, 3), optional
        ``x_a - x_b`` as the file gives it (LAMMPS p10-p12): contacts where it
        is not the positions file's are left out (periodic images), and none
        matching means positions of another timestep.
    timestep : float, optional
        Timestep or time of the snapshot read.
    skipped : int
        Lines the reader left out itself (wall or periodic contacts).
    skipped_what : str
        What those were, for the warning.
    image : ndarray of bool, shape (C,), optional
        Contacts the file marks as through a periodic side (LIGGGHTS's id
        flag 1): kept in a periodic cell, left out otherwise.
    """

    path: str
    format: str
    id_a: np.ndarray
    id_b: np.ndarray
    force: np.ndarray
    line_of: object
    moment: np.ndarray | None = None
    torque: np.ndarray | None = None
    twist: np.ndarray | None = None
    point: np.ndarray | None = None
    separation: np.ndarray | None = None
    timestep: float | None = None
    skipped: int = 0
    skipped_what: str = ""
    image: np.ndarray | None = None

    def without(self, drop: np.ndarray, what: str) -> "ContactRecords":
        """These records less the rows ``drop`` (bool), counted as skipped ``what``."""
        keep = np.flatnonzero(~drop)
        pick = {f: (None if getattr(self, f) is None else getattr(self, f)[keep])
                for f in ("id_a", "id_b", "force", "moment", "torque", "twist", "point", "separation", "image")}
        base = self.line_of
        return replace(self, **pick, line_of=lambda row: base(int(keep[row])), skipped=self.skipped + int(drop.sum()),
                       skipped_what=what)


@dataclass(frozen=True, eq=False)
class BoundaryForces:
    """Forces of walls (bodies not in the positions file) on particles.

    Attributes
    ----------
    rows : ndarray of int, shape (B,)
        The particle's row.
    force : ndarray, shape (B, d)
        Force on it [force].
    couple : ndarray, shape (B, 1) in 2D or (B, 3) in 3D
        Contact couple on it [force*length].
    point : ndarray, shape (B, d)
        Contact point [length].
    """

    rows: np.ndarray
    force: np.ndarray
    couple: np.ndarray
    point: np.ndarray

    @property
    def n(self) -> int:
        """Number of boundary contacts B."""
        return self.rows.shape[0]


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Particles, contacts and contact forces of one DEM state.

    Attributes
    ----------
    packing : Packing
        Positions and radii (N particles).
    contacts : Contacts
        C contacts ``i < j`` sorted by pair, with the file's contact points
        where it has them.
    forces : ndarray, shape (C, 3) in 2D or (C, 6) in 3D
        Force and contact couple on particle ``i`` (``(fx, fy, m)`` or
        ``(fx, fy, fz, mx, my, mz)``), the layout of
        :attr:`grainpolar.dem.DemResult.forces` [force, force*length].
    source : str
        The force file.
    format : str
        Its format name.
    has_moments : bool
        Whether the file gives contact moments (else they are zero).
    has_points : bool
        Whether the contact points come from the file.
    left_out : int
        Contact lines not in the snapshot (periodic images, ids not in the
        packing that cannot be taken as walls).
    merged : int
        Contact lines that repeated a contact already read (MercuryDPM's second side).
    timestep : float or None
        The file's timestep or time.
    boundary : BoundaryForces or None
        Contacts of a particle with a body that is not in the positions file
        (a wall), with a contact point: external forces on the particle.
    """

    packing: Packing
    contacts: Contacts
    forces: np.ndarray
    source: str
    format: str
    has_moments: bool
    has_points: bool
    left_out: int = 0
    merged: int = 0
    timestep: float | None = None
    boundary: BoundaryForces | None = None

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.packing.dim


def _rows_of(packing: Packing, rec: ContactRecords, ids: np.ndarray) -> np.ndarray:
    """Packing row of each id, -1 where the packing has no such id."""
    order = np.argsort(packing.ids, kind="stable")
    sorted_ids = packing.ids[order]
    pos = np.searchsorted(sorted_ids, ids)
    pos = np.minimum(pos, max(packing.n - 1, 0))
    found = (packing.n > 0) & (sorted_ids[pos] == ids) if packing.n else np.zeros(ids.shape, bool)
    return np.where(found, order[pos], -1)


def build_snapshot(packing: Packing, rec: ContactRecords, *, packing_source=None) -> Snapshot:
    """Match a force file's contacts to a packing by particle id.

    Parameters
    ----------
    packing : Packing
        The particles (their ids are the ones the force file names).
    rec : ContactRecords
        What a reader found.
    packing_source : str, optional
        Where the packing came from, for messages.

    Returns
    -------
    Snapshot

    Raises
    ------
    InputFileError
        No contact names a particle of the packing; a contact pairs a
        particle with itself, or names coincident centres; a contact listed
        twice with different forces.

    Warns
    -----
    SnapshotWarning
        When contacts are left out: walls, periodic images, or ids the packing
        does not have (the count and the first such line).
    """
    if not isinstance(packing, Packing):
        raise ParameterError(f"packing: expected a Packing, got {type(packing).__name__}")
    if rec.image is not None and rec.image.any() and not packing.is_periodic:
        rec = rec.without(rec.image, "across a periodic boundary (id flag 1; the positions' box is not a periodic "
                                     "cell: give it with --periodic file or AXES, or read_packing(periodic=...))")
    path, d = rec.path, packing.dim
    where_pk = f" ({packing_source})" if packing_source else ""
    ra, rb = _rows_of(packing, rec, rec.id_a), _rows_of(packing, rec, rec.id_b)
    known = (ra >= 0) & (rb >= 0)
    n_lines = rec.id_a.size
    if n_lines and not ((ra >= 0) | (rb >= 0)).any():
        k = 0
        bad = rec.id_a[k] if ra[k] < 0 else rec.id_b[k]
        msg = (f"no contact names a particle of the positions file{where_pk}: the first names ids "
               f"{int(rec.id_a[k])} and {int(rec.id_b[k])}, and id {int(bad)} is not among its {packing.n} particle ids; "
               "expected the positions of the same simulation (ids matched to the positions file's ids)")
        raise InputFileError(path, msg, rec.line_of(k))
    left_out = int(rec.skipped)
    notes = [f"{rec.skipped} contact(s) {rec.skipped_what} left out"] if rec.skipped else []
    boundary = None
    one = (ra >= 0) ^ (rb >= 0)
    if one.any() and rec.point is not None:
        boundary = _boundary(packing, rec, ra, rb, one)
        k = int(np.flatnonzero(one)[0])
        bad = rec.id_a[k] if ra[k] < 0 else rec.id_b[k]
        notes.append(f"{boundary.n} contact(s) with a body not in the positions file taken as external forces on the "
                     f"particle (walls?; first: line {rec.line_of(k)}, id {int(bad)})")
    rest = ~known & ~(one if boundary is not None else np.zeros_like(one))
    if rest.any():
        k = int(np.flatnonzero(rest)[0])
        count = int(np.count_nonzero(rest))
        left_out += count
        bad = rec.id_a[k] if ra[k] < 0 else rec.id_b[k]
        notes.append(f"{count} contact(s) naming an id not in the positions file left out (walls or other bodies?; "
                     f"first: line {rec.line_of(k)}, id {int(bad)})")
    if rec.separation is not None:
        same_x = _same_separation(packing, rec, ra, rb, known, notes, where_pk)
        left_out += int(np.count_nonzero(known & ~same_x))
        known = known & same_x
    if notes:
        warnings.warn(f"{path}: {'; '.join(notes)}", SnapshotWarning, stacklevel=3)
    keep = np.flatnonzero(known)
    ra, rb = ra[keep], rb[keep]
    lines = keep  # file rows, turned into lines by rec.line_of only for messages
    same = ra == rb
    if same.any():
        k = int(np.flatnonzero(same)[0])
        raise InputFileError(path, f"contact of particle id {int(packing.ids[ra[k]])} with itself; expected two "
                                   "different particle ids", rec.line_of(int(lines[k])))
    f = np.asarray(rec.force, dtype=float)[keep]
    pt = None if rec.point is None else np.asarray(rec.point, dtype=float)[keep]
    x = packing.centres
    x3 = x if d == 3 else np.column_stack([x, np.zeros(packing.n)])
    mom = np.zeros_like(f) if rec.moment is None else np.array(rec.moment, dtype=float)[keep]
    if rec.twist is not None:
        ab = x3[ra] - x3[rb]
        dist = np.linalg.norm(ab, axis=1)
        if np.any(dist == 0):
            k = int(np.flatnonzero(dist == 0)[0])
            raise InputFileError(path, f"particles id {int(packing.ids[ra[k]])} and id {int(packing.ids[rb[k]])} "
                                       "have coincident centres", rec.line_of(int(lines[k])))
        mom = mom + np.asarray(rec.twist, dtype=float)[keep][:, None] * ab / dist[:, None]
    if rec.torque is not None:
        if pt is None:  # the line-of-centres point, as contacts_from_pairs puts it
            r = packing.radii
            ab = x3[rb] - x3[ra]
            dist = np.linalg.norm(ab, axis=1)
            gap = dist - r[ra] - r[rb]
            arm_a = ((r[ra] + 0.5 * gap) / np.where(dist > 0, dist, 1.0))[:, None] * ab
        else:
            arm_a = pt - x3[ra]
        mom = mom + np.asarray(rec.torque, dtype=float)[keep] - np.cross(arm_a, f)
    flip = ra > rb
    sign = np.where(flip, -1.0, 1.0)[:, None]
    f, mom = f * sign, mom * sign
    lo, hi = np.minimum(ra, rb), np.maximum(ra, rb)
    key = lo * packing.n + hi
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    first = np.r_[True, key_s[1:] != key_s[:-1]] if key_s.size else np.zeros(0, bool)
    merged = int(key_s.size - np.count_nonzero(first))
    if merged:
        _check_repeats(path, packing, order, first, f, mom, lines, lo, hi, rec.line_of)
    sel = order[first]
    f, mom, lines = f[sel], mom[sel], lines[sel]
    try:
        contacts = contacts_from_pairs(packing, lo[sel], hi[sel])
    except ParameterError as exc:
        raise InputFileError(path, str(exc)) from None
    if pt is not None:
        # in a periodic cell the file's point may lie by either particle's image: the arm from i to the
        # nearest image of the point, and r^c = r - l (l to the nearest image of j)
        arm_i = packing.minimum_image(pt[sel][:, :d] - x[contacts.i])
        contacts = replace(contacts, point=x[contacts.i] + arm_i, arm_i=arm_i, arm_j=arm_i - contacts.branch)
    if d == 2 and f.size:
        _warn_out_of_plane(path, packing, f, mom, lines, rec.line_of)
    forces = np.column_stack([f[:, :d], mom[:, 2:3]]) if d == 2 else np.column_stack([f, mom])
    has_moments = rec.moment is not None or rec.torque is not None or rec.twist is not None
    return Snapshot(packing, contacts, forces, str(path), rec.format, has_moments, pt is not None,
                    left_out, merged, rec.timestep, boundary)


def _boundary(packing, rec, ra, rb, one) -> BoundaryForces:
    """The contacts of one known particle with an unknown body: force and couple on the particle, contact point."""
    d = packing.dim
    k = np.flatnonzero(one)
    a_known = ra[k] >= 0
    rows = np.where(a_known, ra[k], rb[k])
    sign = np.where(a_known, 1.0, -1.0)[:, None]
    f = np.asarray(rec.force, dtype=float)[k] * sign
    m = np.zeros_like(f) if rec.moment is None else np.asarray(rec.moment, dtype=float)[k] * sign
    pt = np.asarray(rec.point, dtype=float)[k][:, :d]
    couple = m[:, 2:3] if d == 2 else m
    return BoundaryForces(rows.astype(np.int64), np.ascontiguousarray(f[:, :d]), np.ascontiguousarray(couple), pt)


def _warn_out_of_plane(path, packing, f, mom, lines, line_of) -> None:
    """A 2D packing keeps ``(fx, fy, mz)``: warn when the file's ``fz, mx, my`` are not negligible."""
    scale_f = np.abs(f[:, :2]).max()
    scale_m = max(np.abs(mom[:, 2]).max(), scale_f * float(packing.radii.max()))
    oop = np.maximum(np.abs(f[:, 2]) / (scale_f or 1.0), np.abs(mom[:, :2]).max(axis=1) / (scale_m or 1.0))
    if oop.max() > 1e-9:
        k = int(np.argmax(oop))
        msg = (f"{path}: the packing is 2D but {int(np.count_nonzero(oop > 1e-9))} contact(s) have out-of-plane "
               f"force or moment components (fz, mx, my; largest {oop[k]:.3g} of the in-plane scale, line "
               f"{line_of(int(lines[k]))}); they are left out of the 2D snapshot")
        warnings.warn(msg, SnapshotWarning, stacklevel=4)


def _same_separation(packing, rec, ra, rb, known, notes, where_pk) -> np.ndarray:
    """Contacts whose file separation ``x_a - x_b`` is the positions file's (the others are noted for the warning)."""
    x = packing.centres
    x3 = x if packing.dim == 3 else np.column_stack([x, np.zeros(packing.n)])
    k = np.flatnonzero(known)
    off = np.asarray(rec.separation, dtype=float)[k] - (x3[ra[k]] - x3[rb[k]])
    if packing.is_periodic:  # a contact through a side: the file's separation is to an image, a cell vector away
        off[:, :packing.dim] = packing.minimum_image(off[:, :packing.dim])
    diff = np.linalg.norm(off, axis=1)
    bad = diff > 1e-6 * (packing.radii[ra[k]] + packing.radii[rb[k]])
    ok = np.ones(known.shape, bool)
    if bad.any():
        first = int(k[np.flatnonzero(bad)[0]])
        if bad.all():
            msg = (f"no contact's x_1 - x_2 (p10-p12) is the difference of the positions{where_pk} of its particles "
                   f"(first: ids {int(rec.id_a[first])} and {int(rec.id_b[first])}, off by {float(diff[0]):.6g}); "
                   "expected the positions of the same timestep")
            raise InputFileError(rec.path, msg, rec.line_of(first))
        ok[k[bad]] = False
        notes.append(f"{int(bad.sum())} contact(s) whose x_1 - x_2 is not the positions file's left out (periodic "
                     f"images?; first: line {rec.line_of(first)})")
    return ok


def _check_repeats(path, packing, order, first, f, mom, lines, lo, hi, line_of) -> None:
    """A contact listed twice must carry the same force and moment on ``i`` both times."""
    group = np.cumsum(first) - 1
    head = order[first][group]  # the first line of each row's contact
    fo, mo = f[order], mom[order]
    fh, mh = f[head], mom[head]
    scale = np.abs(f).max() + np.abs(mom).max() if f.size else 1.0
    tol = 1e-6 * (scale if scale > 0 else 1.0)
    bad = (np.abs(fo - fh).max(axis=1) > tol) | (np.abs(mo - mh).max(axis=1) > tol)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        a, b = int(head[k]), int(order[k])
        msg = (f"the contact of particles id {int(packing.ids[lo[a]])} and id {int(packing.ids[hi[a]])} is listed twice "
               f"(lines {line_of(int(lines[a]))} and {line_of(int(lines[b]))}) with different forces; expected one force per contact "
               "(or the same one seen from both particles)")
        raise InputFileError(path, msg, line_of(int(lines[b])))
