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

__all__ = ["with_watched_pairs"]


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
    n = packing.n
    own = np.sort(np.minimum(contacts.i, contacts.j) * n + np.maximum(contacts.i, contacts.j))
    merged = contacts_from_pairs(packing, np.concatenate([contacts.i, near.i]), np.concatenate([contacts.j, near.j]))
    key = merged.i * n + merged.j
    pos = np.minimum(np.searchsorted(own, key), max(own.size - 1, 0))
    watched = ~(own[pos] == key) if own.size else np.ones(key.size, dtype=bool)
    return merged, watched
