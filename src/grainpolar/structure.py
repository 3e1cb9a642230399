"""The structure of a packing: coordination, bond-orientational order, contact gaps.

Statistics that say how a packing is built, independently of any springs:

* :func:`mean_coordination`: contacts per particle ``2 C / N`` (optionally
  without the rattlers, the particles without contacts);
* :func:`psi6` and :func:`crystallinity`: the hexatic bond-orientational
  order of a disk packing, per particle and its mean modulus;
* :func:`relative_gaps` and :func:`gap_quantiles`: the gaps
  ``g / (r_i + r_j)`` of the pairs that a contact tolerance turns into
  springs (``g = |x_j - x_i| - r_i - r_j``; negative for an overlap);
* :func:`packing_structure`: all of them for one tolerance, as a dict.

The bonds of :func:`psi6` are the contacts found at a gap tolerance
(:func:`grainpolar.contacts.detect_contacts`), or each particle's ``k``
nearest neighbours.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .contacts import Contacts, detect_contacts
from .errors import ParameterError
from .packing import Packing

__all__ = [
    "mean_coordination",
    "psi6",
    "crystallinity",
    "relative_gaps",
    "gap_quantiles",
    "packing_structure",
    "GAP_QUANTILES",
]

#: Quantile levels reported by :func:`packing_structure` (min, 5 %, quartiles, 95 %, max).
GAP_QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)


def mean_coordination(packing: Packing, contacts: Contacts, *, without_rattlers: bool = False) -> float:
    """Mean number of contacts per particle, ``2 C / N``.

    Parameters
    ----------
    packing : Packing
        N particles.
    contacts : Contacts
        C contacts, each once.
    without_rattlers : bool
        Divide by the number of particles that have at least one contact
        instead of N.

    Returns
    -------
    float
        Mean coordination [contacts per particle]; 0 for an empty packing.
    """
    if without_rattlers:
        n = int(np.count_nonzero(contacts.counts(packing.n)))
    else:
        n = packing.n
    return 2.0 * contacts.n / n if n else 0.0


def _knn_bonds(packing: Packing, k) -> tuple:
    """Bonds from every particle to its own k nearest neighbours: (owner (B,), vector (B, 2))."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        msg = f"k: expected an integer >= 1 (neighbours per particle), got {k!r}"
        raise ParameterError(msg)
    if packing.n <= k:
        msg = f"k: {k} nearest neighbours need more than {k} particles, the packing has {packing.n}"
        raise ParameterError(msg)
    x = packing.centres
    _, idx = cKDTree(x).query(x, k=int(k) + 1)
    owner = np.repeat(np.arange(packing.n), int(k))
    other = idx[:, 1:].ravel()  # column 0 is the particle itself
    return owner, x[other] - x[owner]


def psi6(packing: Packing, contacts: Contacts | None = None, *, k: int | None = None) -> np.ndarray:
    """Hexatic bond-orientational order of every disk.

    ``psi6_a = (1 / n_a) sum_b exp(6 i theta_ab)`` over the ``n_a``
    neighbours b of disk a, with ``theta_ab`` the angle of the branch vector
    ``x_b - x_a`` from the x axis.  ``|psi6_a| = 1`` when all bonds are at
    multiples of 60 degrees from one another (a hexagonal neighbourhood,
    complete or not), 0 for four bonds at right angles (square lattice);
    the phase ``arg psi6_a / 6`` is the orientation of the local lattice.

    Parameters
    ----------
    packing : Packing
        N disks (2D).
    contacts : Contacts, optional
        The bonds: contacts found at a tolerance, each counted for both
        particles.  Give this or ``k``.
    k : int, optional
        Use each disk's own k nearest neighbours (by centre distance) as
        its bonds instead (k = 6 is the common choice).

    Returns
    -------
    ndarray of complex, shape (N,)
        ``psi6`` of every disk [dimensionless]; NaN for a disk without
        neighbours.

    Raises
    ------
    ParameterError
        A 3D packing, or not exactly one of ``contacts`` and ``k``.
    """
    if packing.dim != 2:
        msg = f"psi6: the hexatic order is defined for disks (2D), this packing is {packing.dim}D"
        raise ParameterError(msg)
    if (contacts is None) == (k is None):
        msg = "psi6: give the bonds as contacts or as k (nearest neighbours), not both or neither"
        raise ParameterError(msg)
    n = packing.n
    if k is not None:
        owner, vec = _knn_bonds(packing, k)
        z = np.exp(6j * np.arctan2(vec[:, 1], vec[:, 0]))
        counts = np.bincount(owner, minlength=n)
        total = np.bincount(owner, z.real, n) + 1j * np.bincount(owner, z.imag, n)
    else:
        l = contacts.branch
        # exp(6 i theta) is the same seen from j (theta + pi): one phase per contact.
        z = np.exp(6j * np.arctan2(l[:, 1], l[:, 0]))
        ends = np.concatenate([contacts.i, contacts.j])
        zz = np.concatenate([z, z])
        counts = np.bincount(ends, minlength=n)
        total = np.bincount(ends, zz.real, n) + 1j * np.bincount(ends, zz.imag, n)
    out = np.full(n, np.nan + 0j)
    has = counts > 0
    out[has] = total[has] / counts[has]
    return out


def crystallinity(packing: Packing, contacts: Contacts | None = None, *, k: int | None = None) -> float:
    """Mean modulus of :func:`psi6` over the disks that have neighbours.

    1 for a hexagonal lattice, 0 for the interior of a square lattice.
    276 jammed disks with radii uniform within +-10 % (disordered): 0.71
    with the contacts at tolerance 0.05 as bonds, 0.59 with k = 6; the
    near-crystalline ``init="hex"`` packings of the same count: 0.93-1.0
    and 0.73-0.77 (k = 6 counts second neighbours as bonds at the walls).

    Parameters
    ----------
    packing, contacts, k
        As for :func:`psi6`.

    Returns
    -------
    float
        ``mean |psi6_a|`` over the disks with at least one neighbour
        [dimensionless, in 0..1]; NaN if no disk has one.
    """
    m = np.abs(psi6(packing, contacts, k=k))
    m = m[np.isfinite(m)]
    return float(m.mean()) if m.size else float("nan")


def relative_gaps(packing: Packing, contacts: Contacts) -> np.ndarray:
    """Gap of every contact relative to its radius sum, ``g / (r_i + r_j)``.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
        C contacts.

    Returns
    -------
    ndarray, shape (C,)
        ``(|x_j - x_i| - r_i - r_j) / (r_i + r_j)`` [dimensionless]; negative
        for an overlap.  A contact found at tolerance ``tol`` has a value
        ``<= tol``.
    """
    r = packing.radii
    return contacts.gap / (r[contacts.i] + r[contacts.j])


def gap_quantiles(packing: Packing, contacts: Contacts, q=GAP_QUANTILES) -> np.ndarray:
    """Quantiles of the relative gaps of the contacts (:func:`relative_gaps`).

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    q : array_like, shape (Q,)
        Quantile levels in [0, 1] (default :data:`GAP_QUANTILES`).

    Returns
    -------
    ndarray, shape (Q,)
        The quantiles [dimensionless] (linear interpolation, as
        :func:`numpy.quantile`); NaN where there are no contacts.
    """
    levels = np.asarray(q, dtype=float)
    if levels.ndim != 1 or not np.all((levels >= 0.0) & (levels <= 1.0)):
        msg = f"q: expected quantile levels in [0, 1] as a 1-D sequence, got {q!r}"
        raise ParameterError(msg)
    g = relative_gaps(packing, contacts)
    if g.size == 0:
        return np.full(levels.shape, np.nan)
    return np.quantile(g, levels)


def packing_structure(packing: Packing, tol: float = 0.05, *, q=GAP_QUANTILES) -> dict:
    """The structure statistics of a packing for one contact tolerance.

    Parameters
    ----------
    packing : Packing
        N particles.
    tol : float
        Relative gap tolerance of the contacts (as
        :func:`grainpolar.contacts.detect_contacts`; default 0.05).
    q : array_like
        Quantile levels of the gap distribution.

    Returns
    -------
    dict
        ``n_particles``, ``n_contacts``, ``contact_tolerance``,
        ``coordination`` (2C/N), ``coordination_without_rattlers``,
        ``rattlers``, ``mean_radius`` [length], ``crystallinity`` (mean
        ``|psi6|`` with the contacts as bonds; None in 3D) and ``gap_quantiles``
        (``{level: relative gap}``).
    """
    contacts = detect_contacts(packing, tol)
    counts = contacts.counts(packing.n)
    levels = np.asarray(q, dtype=float)
    values = gap_quantiles(packing, contacts, levels)
    return {
        "n_particles": int(packing.n),
        "n_contacts": int(contacts.n),
        "contact_tolerance": float(tol),
        "coordination": mean_coordination(packing, contacts),
        "coordination_without_rattlers": mean_coordination(packing, contacts, without_rattlers=True),
        "rattlers": int(np.count_nonzero(counts == 0)),
        "mean_radius": float(packing.radii.mean()) if packing.n else float("nan"),
        "crystallinity": crystallinity(packing, contacts) if packing.dim == 2 else None,
        "gap_quantiles": {float(a): float(b) for a, b in zip(levels, values)},
    }
