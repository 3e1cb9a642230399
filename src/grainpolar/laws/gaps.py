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
reach, as in a dynamic DEM.  Small movements still: the pairs and their
frames are those of the packing as read.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..contacts import Contacts, ContactWarning, contacts_from_pairs, detect_contacts
from ..packing import Packing

__all__ = ["with_watched_pairs", "overlapping_pairs", "OVERLAP_SEARCH"]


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
    return merged, _not_among(contacts, merged, packing.n)


def _not_among(contacts: Contacts, pairs: Contacts, n: int) -> np.ndarray:
    """Which of ``pairs`` (``i < j``) are not pairs of ``contacts``, bool (P,)."""
    own = np.sort(np.minimum(contacts.i, contacts.j) * n + np.maximum(contacts.i, contacts.j))
    key = pairs.i * n + pairs.j
    if not own.size:
        return np.ones(key.size, dtype=bool)
    return own[np.minimum(np.searchsorted(own, key), own.size - 1)] != key


#: relative reach of the search for pairs that came to overlap (:func:`overlapping_pairs`)
OVERLAP_SEARCH = 0.3


def overlapping_pairs(packing: Packing, contacts: Contacts, movements: np.ndarray,
                      search: float = OVERLAP_SEARCH) -> dict:
    """Pairs that are not contacts but whose particles the movements make overlap (small movements).

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
        The contact network the movements were solved on (watched pairs included).
    movements : ndarray, shape (N, ndof)
        Particle movements [length, rad].
    search : float
        Pairs within ``(1 + search)(r_i + r_j)`` of each other in the packing are looked at.

    Returns
    -------
    dict
        ``count`` (pairs), ``largest`` (deepest overlap over the smaller radius, 0 without one)
        and ``rows`` (the particle rows of the deepest pair, or None).  Pairs that started farther
        apart than the search are not looked at.
    """
    d = packing.dim
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactWarning)
        near = detect_contacts(packing, search)
    other = _not_among(contacts, near, packing.n)
    u = np.asarray(movements, dtype=float)[:, :d]
    gap = near.gap + np.einsum("cd,cd->c", u[near.j] - u[near.i], near.normal)
    depth = np.where(other, -gap, 0.0) / np.minimum(packing.radii[near.i], packing.radii[near.j])
    hit = depth > 0
    if not hit.any():
        return {"count": 0, "largest": 0.0, "rows": None}
    k = int(np.argmax(depth))
    return {"count": int(hit.sum()), "largest": float(depth[k]), "rows": [int(near.i[k]), int(near.j[k])]}
