"""Contacts: detection with a gap tolerance, branch vectors, frames, contact points."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._validate import as_array
from .errors import ParameterError
from .neighbours import SEARCH_BYTES_PER_PAIR, close_pairs, coincident_pair
from .packing import Packing

__all__ = ["Contacts", "ContactWarning", "PLAUSIBLE_COORDINATION", "detect_contacts", "contacts_from_pairs", "contact_frames",
           "pair_geometry"]


@dataclass(frozen=True, eq=False)
class Contacts:
    """C contacts of a packing, each once with ``i < j``.

    Attributes
    ----------
    i, j : ndarray of int, shape (C,)
        Particle rows; the contact is seen from ``i`` (the reference particle).
    branch : ndarray, shape (C, d)
        Branch vector ``l = x_j - x_i`` [length].
    distance : ndarray, shape (C,)
        ``|l|`` [length].
    normal : ndarray, shape (C, d)
        Unit normal ``n = l / |l|``, from i to j.
    tangents : ndarray, shape (C, d-1, d)
        Unit tangents: ``s = (-n2, n1)`` in 2D; ``s, t`` with ``(n, s, t)`` right-handed in 3D.
    gap : ndarray, shape (C,)
        ``g = |l| - r_i - r_j`` [length]; negative for an overlap.
    point : ndarray, shape (C, d)
        Contact point ``x_c = x_i + (r_i + g/2) n``, in the middle of the gap or overlap
        (where YADE puts it) [length].
    arm_i, arm_j : ndarray, shape (C, d)
        Contact vectors ``r = x_c - x_i`` and ``r^c = x_c - x_j`` [length]; ``r^c = r - l``.
    """

    i: np.ndarray
    j: np.ndarray
    branch: np.ndarray
    distance: np.ndarray
    normal: np.ndarray
    tangents: np.ndarray
    gap: np.ndarray
    point: np.ndarray
    arm_i: np.ndarray
    arm_j: np.ndarray

    @property
    def n(self) -> int:
        """Number of contacts C."""
        return self.i.shape[0]

    def __len__(self) -> int:
        return self.n

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.branch.shape[1]

    def counts(self, n_particles: int) -> np.ndarray:
        """Contacts per particle (coordination), shape (N,)."""
        return np.bincount(self.i, minlength=n_particles) + np.bincount(self.j, minlength=n_particles)

    def subset(self, keep) -> "Contacts":
        """Contacts restricted to ``keep`` (bool mask or indices)."""
        keep = np.asarray(keep)
        return Contacts(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))

    def moved(self, centres: np.ndarray, radii: np.ndarray) -> Contacts:
        """The same pairs at moved centres: branch vectors, normals, gaps, points and arms recomputed.

        The tangents turn with their normal by the smallest rotation taking the
        old normal to the new one (in 2D that is ``s = (-n2, n1)`` again), so
        that a contact's tangential force components keep their meaning from
        one geometry to the next (a co-rotational update; rebuilding the
        frames from the coordinate axes would spin a 3D frame about its normal).

        Parameters
        ----------
        centres : ndarray, shape (N, d)
            Moved centres of the particles the rows ``i, j`` refer to [length].
        radii : ndarray, shape (N,)
            Their radii [length].

        Returns
        -------
        Contacts
        """
        branch, dist, normal, gap = _branch_geometry(centres[self.j] - centres[self.i], radii[self.i], radii[self.j])
        if self.dim == 2:
            tangents = contact_frames(normal)
        else:  # Rodrigues' rotation about n0 x n: v -> v - ((n0 + n) . v) / (1 + n0 . n) (n0 + n) + 2 (n0 . v) n
            n0 = self.normal
            both = n0 + normal
            cos = np.einsum("ca,ca->c", n0, normal)
            tangents = np.empty_like(self.tangents)
            for k in range(2):
                v = self.tangents[:, k]
                tangents[:, k] = (v - (np.einsum("ca,ca->c", both, v) / (1.0 + cos))[:, None] * both
                                  + 2.0 * np.einsum("ca,ca->c", n0, v)[:, None] * normal)
            s = tangents[:, 0] - np.einsum("ca,ca->c", tangents[:, 0], normal)[:, None] * normal  # round-off
            s /= np.linalg.norm(s, axis=1)[:, None]
            tangents = np.stack([s, np.cross(normal, s)], axis=1)
        point, arm_i, arm_j = _contact_points(centres[self.i], radii[self.i], branch, normal, gap)
        return Contacts(i=self.i, j=self.j, branch=branch, distance=dist, normal=normal, tangents=tangents, gap=gap,
                        point=point, arm_i=arm_i, arm_j=arm_j)

    def renumber(self, new_index: np.ndarray) -> "Contacts":
        """Contacts with particle rows mapped through ``new_index`` (old row -> new row)."""
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__}
        fields["i"] = new_index[self.i]
        fields["j"] = new_index[self.j]
        return Contacts(**fields)


def contact_frames(normal: np.ndarray) -> np.ndarray:
    """Unit tangents completing each normal to an orthonormal frame.

    Parameters
    ----------
    normal : ndarray, shape (C, d)
        Unit normals.

    Returns
    -------
    ndarray, shape (C, d-1, d)
        2D: ``s = (-n2, n1)``.  3D: ``s`` perpendicular to ``n`` built from the
        coordinate axis least aligned with ``n`` (stable), ``t = n x s``.
    """
    if normal.shape[1] == 2:
        s = np.empty((normal.shape[0], 1, 2))
        np.negative(normal[:, 1], out=s[:, 0, 0])
        s[:, 0, 1] = normal[:, 0]
        return s
    axis = np.zeros_like(normal)
    axis[np.arange(normal.shape[0]), np.argmin(np.abs(normal), axis=1)] = 1.0
    s = np.cross(normal, axis)
    s /= np.linalg.norm(s, axis=1)[:, None]
    t = np.cross(normal, s)
    return np.stack([s, t], axis=1)


def pair_geometry(packing: Packing, i: np.ndarray, j: np.ndarray):
    """Branch vectors, distances, unit normals from ``i`` to ``j`` and gaps of particle pairs.

    Returns
    -------
    branch : ndarray, shape (C, d)
        ``x_j - x_i`` (to the nearest image in a periodic cell) [length].
    distance : ndarray, shape (C,)
    normal : ndarray, shape (C, d)
    gap : ndarray, shape (C,)
        ``|l| - r_i - r_j`` [length], negative for an overlap.
    """
    x, r = packing.centres, packing.radii
    branch = x[j] - x[i]
    if packing.is_periodic:
        branch = packing.minimum_image(branch)
    return _branch_geometry(branch, r[i], r[j])


def _branch_geometry(branch, r_i, r_j):
    """``branch`` (C, d), its length, its direction and the gap ``|l| - r_i - r_j`` of each pair."""
    dist = np.sqrt(np.einsum("ij,ij->i", branch, branch))
    return branch, dist, branch / dist[:, None], dist - r_i - r_j


def _contact_points(x_i, r_i, branch, normal, gap):
    """Contact points in the middle of the gap and the arms from each centre to them, (C, d) each."""
    arm_i = (r_i + 0.5 * gap)[:, None] * normal
    return x_i + arm_i, arm_i, arm_i - branch


def contacts_from_pairs(packing: Packing, i, j) -> Contacts:
    """Build contact geometry for given particle pairs.

    Parameters
    ----------
    packing : Packing
    i, j : array_like of int, shape (C,)
        Particle rows; pairs are reordered so that ``i < j`` and sorted.

    Notes
    -----
    In a periodic packing the branch vector is the minimum image of
    ``x_j - x_i`` (so the contact point and arms are those of the image of j
    nearest to i).

    Raises
    ------
    ParameterError
        For rows out of range, a particle paired with itself, or coincident centres.
    """
    i = as_array(i, "i", (None,), dtype=np.int64)
    j = as_array(j, "j", (i.shape[0],), dtype=np.int64)
    if i.size:
        # four reductions first (2D 1e6 disks: 3e6 pairs), the masks only for the message
        if min(int(i.min()), int(j.min())) < 0 or max(int(i.max()), int(j.max())) >= packing.n:
            bad = (i < 0) | (j < 0) | (i >= packing.n) | (j >= packing.n)
            k = int(np.flatnonzero(bad)[0])
            msg = f"contact {k} names particle row ({i[k]}, {j[k]}) outside 0..{packing.n - 1}"
            raise ParameterError(msg)
        same = i == j
        if same.any():
            k = int(np.flatnonzero(same)[0])
            msg = f"contact {k} pairs particle {i[k]} with itself"
            raise ParameterError(msg)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    # sorted, duplicates merged; np.sort + mask, not np.unique: numpy 2's hash-based
    # unique takes 2.6 s for 3e6 distinct keys, the (radix) sort 0.05 s
    key = np.sort(lo * packing.n + hi)
    key = key[np.r_[True, key[1:] != key[:-1]]] if key.size else key
    lo = key // packing.n
    hi = key - lo * packing.n
    with np.errstate(invalid="ignore", divide="ignore"):  # coincident centres: named below
        branch, dist, normal, gap = pair_geometry(packing, lo, hi)
    if np.any(dist == 0):
        k = int(np.flatnonzero(dist == 0)[0])
        msg = f"particles {packing.ids[lo[k]]} and {packing.ids[hi[k]]} have coincident centres"
        raise ParameterError(msg)
    point, arm_i, arm_j = _contact_points(packing.centres[lo], packing.radii[lo], branch, normal, gap)
    return Contacts(
        i=lo,
        j=hi,
        branch=branch,
        distance=dist,
        normal=normal,
        tangents=contact_frames(normal),
        gap=gap,
        point=point,
        arm_i=arm_i,
        arm_j=arm_j,
    )


class ContactWarning(UserWarning):
    """Contacts that a packing of rigid disks or spheres cannot have (e.g. a too large tolerance)."""


#: Mean coordination above which a detection warns: more contacts per particle
#: than touching equal disks (6) or spheres (12) can have, with room for
#: polydispersity and small overlaps.
PLAUSIBLE_COORDINATION = {2: 12.0, 3: 20.0}

#: Peak bytes per candidate pair of a detection: the search's own
#: (:data:`~grainpolar.neighbours.SEARCH_BYTES_PER_PAIR`) plus the contact
#: geometry of :func:`contacts_from_pairs` with its temporaries (measured with
#: tracemalloc: 166 B a contact in 2D, 292 B in 3D), a candidate counted as a contact.
_BYTES_PER_PAIR = {2: SEARCH_BYTES_PER_PAIR + 176, 3: SEARCH_BYTES_PER_PAIR + 304}


def detect_contacts(packing: Packing, tol: float = 0.01) -> Contacts:
    """Find the contacts of a packing with a relative gap tolerance.

    Particles ``i < j`` are in contact when ``|x_j - x_i| <= (r_i + r_j)(1 + tol)``
    (in a periodic packing, ``x_j - x_i`` by minimum image).
    :func:`grainpolar.neighbours.close_pairs` finds them by k-d trees over size
    classes (O(N log N) and bounded by the pairs found, however large one
    particle); the contacts are sorted by pair ``(i, j)``.

    Parameters
    ----------
    packing : Packing
    tol : float
        Relative gap tolerance, >= 0 (e.g. 0.01 for 1 %).

    Returns
    -------
    Contacts

    Raises
    ------
    ParameterError
        A bad tolerance, or coincident centres, or a periodic cell shorter
        than twice the largest contact distance ``2 r_max (1 + tol)`` along a
        periodic axis (a pair could touch through two images).
    ResourceError
        When the pairs within reach would need more memory than the machine has
        (estimated before they are stored): say, a tolerance that makes every
        pair a contact.

    Warns
    -----
    ContactWarning
        When the mean coordination ``2 C / N`` exceeds
        :data:`PLAUSIBLE_COORDINATION` (12 in 2D, 20 in 3D).
    """
    if not np.isfinite(tol) or tol < 0:
        msg = f"contact tolerance must be a finite number >= 0, got {tol}"
        raise ParameterError(msg)
    if packing.n < 2:
        return contacts_from_pairs(packing, np.zeros(0, int), np.zeros(0, int))
    x, r, d = packing.centres, packing.radii, packing.dim
    period = None
    if packing.is_periodic:
        period = packing.period
        reach = 2.0 * float(r.max()) * (1.0 + tol)
        short = (period > 0) & (period <= 2.0 * reach)
        if short.any():
            a = int(np.flatnonzero(short)[0])
            msg = (f"periodic cell: its length {period[a]:g} along axis {'xyz'[a]} must exceed twice the largest "
                   f"contact distance 2 r_max (1 + tol) = {reach:g}, so that a pair touches through one image at most")
            raise ParameterError(msg)

    def crowded(pairs: float) -> None:
        # more candidates than plausible contacts: coincident centres, if any, by sorting
        # (O(N log N)) before the pairs are listed (O(k^2) for k coincident particles)
        if pairs > 0.5 * PLAUSIBLE_COORDINATION[d] * packing.n:
            same = coincident_pair(x)
            if same is not None:
                a, b = same
                msg = f"particles {packing.ids[a]} and {packing.ids[b]} have coincident centres"
                raise ParameterError(msg)

    i, j, _ = close_pairs(
        x,
        r,
        1.0 + tol,
        what=f"contact detection at tolerance {tol:g} on {packing.n} particles",
        bytes_per_pair=_BYTES_PER_PAIR[d],
        hint="lower the contact tolerance, or check the radii and overlaps of the packing",
        on_estimate=crowded,
        period=period,
    )
    contacts = contacts_from_pairs(packing, i, j)
    del i, j
    z = 2.0 * contacts.n / packing.n
    if z > PLAUSIBLE_COORDINATION[d]:
        kind = "disks" if d == 2 else "spheres"
        msg = (
            f"contact tolerance {tol:g} gives a mean coordination of {z:.3g} contacts per particle "
            f"({contacts.n} contacts, {packing.n} {kind}), more than {PLAUSIBLE_COORDINATION[d]:g} "
            "that rigid particles can plausibly have: lower the tolerance or check the packing for overlaps"
        )
        warnings.warn(msg, ContactWarning, stacklevel=2)
    return contacts
