"""Watched pairs: neighbours that are not in contact yet, but become contacts when their gap closes.

On a fixed contact network a particle passes through any neighbour it had
no contact with.  Measured on the deposited 1e4-disk footing of
``benchmarks/stepping_footing_scale.py`` (gravity, then 0.36 of the footing
stage): 56 pairs that were not contacts overlapped, by up to 17 % of a radius,
in the compacted base.  With ``ContactLaw(reach=...)`` the stepping DEM also
watches every pair whose centres are within ``(1 + reach)(r_i + r_j)``: it
carries nothing while its gap ``g`` is open and acts by the contact law once
its normal movement reaches ``-g`` (:attr:`grainpolar.laws.BoundLaw.gap`),
so the contact network grows where particles come together, within the
reach, as in a dynamic DEM.  On the small geometry the pairs and their
frames are those of the packing as read; on the updated one the network
grows as the packing moves (:mod:`grainpolar.stepping.network`).
"""

from __future__ import annotations

import warnings

import numpy as np

from ..contacts import Contacts, ContactWarning, contacts_from_pairs, detect_contacts
from ..packing import Packing

__all__ = ["with_watched_pairs", "overlapping_pairs", "moved_pairs"]


def with_watched_pairs(packing: Packing, contacts: Contacts, reach: float) -> tuple[Contacts, np.ndarray]:
    """The contacts and the pairs within ``reach`` that are not among them, sorted by pair.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
        The packing's contacts (detected or listed).
    reach : float
        Relative reach, > 0: pairs with ``|x_j - x_i| <= (1 + reach)(r_i + r_j)``.

    Returns
    -------
    contacts : Contacts
        Both, sorted by pair ``(i, j)`` as the assembly needs them.
    watched : ndarray of bool, shape (C,)
        True for the watched pairs (False for the given contacts).
    """
    with warnings.catch_warnings():  # pairs within a reach are not contacts: many per particle are expected
        warnings.simplefilter("ignore", ContactWarning)
        near = detect_contacts(packing, reach)
    merged = contacts_from_pairs(packing, np.concatenate([contacts.i, near.i]), np.concatenate([contacts.j, near.j]))
    return merged, _not_among(contacts, merged.i, merged.j, packing.n)


def _not_among(contacts: Contacts, i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """Which of the pairs ``(i, j)`` (``i < j``, shape (P,)) are not pairs of ``contacts``, bool (P,)."""
    own = np.sort(np.minimum(contacts.i, contacts.j) * n + np.maximum(contacts.i, contacts.j))
    key = np.asarray(i, dtype=np.int64) * n + np.asarray(j, dtype=np.int64)
    if not own.size:
        return np.ones(key.size, dtype=bool)
    return own[np.minimum(np.searchsorted(own, key), own.size - 1)] != key


def moved_pairs(packing: Packing, movements: np.ndarray, scale: float = 1.0, exclude=None):
    """Pairs ``i < j`` of the packing moved by ``movements`` with ``|x_j - x_i| <= scale (r_i + r_j)``.

    Parameters
    ----------
    packing : Packing
    movements : ndarray, shape (N, ndof)
        Particle movements [length, rad]; the centres move by the first ``d`` columns.
    scale : float
        Multiple of the radii sum (1: the pairs that touch or overlap).
    exclude : ndarray of bool, shape (N,), optional
        Particles left out of the search (removed, detached).

    Returns
    -------
    i, j : ndarray of int64, shape (M,)
        Rows, sorted by ``(i, j)``.
    distance : ndarray, shape (M,)
        ``|x_j - x_i|`` at the moved centres (minimum image in a periodic cell) [length].
    """
    from ..neighbours import close_pairs

    d = packing.dim
    x = packing.centres + np.asarray(movements, dtype=float).reshape(packing.n, -1)[:, :d]
    rows = np.arange(packing.n) if exclude is None else np.flatnonzero(~np.asarray(exclude, dtype=bool))
    period = packing.period if packing.is_periodic else None
    a, b, d2 = close_pairs(x[rows], packing.radii[rows], scale, what="search for pairs at the moved packing",
                           period=period)
    i, j = np.minimum(rows[a], rows[b]), np.maximum(rows[a], rows[b])
    order = np.argsort(i * packing.n + j, kind="stable")
    return i[order], j[order], np.sqrt(d2[order])


def overlapping_pairs(packing: Packing, contacts: Contacts, movements: np.ndarray, exclude=None) -> dict:
    """Pairs that are not contacts but whose particles the movements make overlap.

    The overlaps are those of the moved packing (centres plus movements), found among every pair,
    however far apart its particles started: on the updated geometry a particle can travel
    several diameters and meet one it was never near.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
        The contact network the movements were solved on (watched pairs included).
    movements : ndarray, shape (N, ndof)
        Particle movements [length, rad].
    exclude : ndarray of bool, shape (N,), optional
        Particles that were not solved (removed, detached): not looked at.

    Returns
    -------
    dict
        ``count`` (pairs), ``largest`` (deepest overlap over the smaller radius, 0 without one)
        and ``rows`` (the particle rows of the deepest pair, or None).
    """
    i, j, dist = moved_pairs(packing, movements, 1.0, exclude)
    other = _not_among(contacts, i, j, packing.n)
    r = packing.radii
    depth = np.where(other, r[i] + r[j] - dist, 0.0) / np.minimum(r[i], r[j])
    hit = depth > 0
    if not hit.any():
        return {"count": 0, "largest": 0.0, "rows": None}
    k = int(np.argmax(depth))
    return {"count": int(hit.sum()), "largest": float(depth[k]), "rows": [int(i[k]), int(j[k])]}
