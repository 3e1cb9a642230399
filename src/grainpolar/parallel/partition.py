"""Particles split among MPI ranks along a space-filling curve, with each rank's ghost layer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["Partition", "ghost_rows", "morton_keys", "partition"]

_BITS = {2: 31, 3: 21}  # bits per axis: 62 and 63 bits of a uint64 key


def _spread(v: np.ndarray, d: int) -> np.ndarray:
    """Bits of ``v`` (uint64) spread ``d`` apart: bit k goes to bit d*k."""
    v = v.astype(np.uint64)
    if d == 2:
        masks = (0x00000000FFFFFFFF, 0x0000FFFF0000FFFF, 0x00FF00FF00FF00FF, 0x0F0F0F0F0F0F0F0F,
                 0x3333333333333333, 0x5555555555555555)
        shifts = (32, 16, 8, 4, 2, 1)
    else:
        masks = (0x1F00000000FFFF, 0x1F0000FF0000FF, 0x100F00F00F00F00F, 0x10C30C30C30C30C3,
                 0x1249249249249249)
        shifts = (32, 16, 8, 4, 2)
        v &= np.uint64(0x1FFFFF)
    for s, m in zip(shifts, masks):
        v = (v | (v << np.uint64(s))) & np.uint64(m)
    return v


def morton_keys(centres: np.ndarray) -> np.ndarray:
    """Morton (Z-order) keys of points: near points get near keys.

    Parameters
    ----------
    centres : ndarray, shape (N, d)

    Returns
    -------
    ndarray of uint64, shape (N,)
    """
    d = centres.shape[1]
    bits = _BITS[d]
    lo = centres.min(axis=0) if centres.size else np.zeros(d)
    span = float((centres.max(axis=0) - lo).max()) if centres.size else 1.0
    q = np.floor((centres - lo) / (span or 1.0) * (2**bits - 1)).astype(np.uint64)
    key = np.zeros(centres.shape[0], dtype=np.uint64)
    for a in range(d):
        key |= _spread(q[:, a], d) << np.uint64(a)
    return key


@dataclass(frozen=True)
class Partition:
    """Which rank owns which particle.

    Attributes
    ----------
    order : ndarray of int, shape (N,)
        Particle rows in curve order; rank r owns ``order[starts[r]:starts[r+1]]``.
    starts : ndarray of int, shape (P + 1,)
    position : ndarray of int, shape (N,)
        Place of each particle row in ``order``: its block row in the
        distributed matrix.
    """

    order: np.ndarray
    starts: np.ndarray
    position: np.ndarray

    def owned(self, rank: int) -> np.ndarray:
        """Rows owned by ``rank``, in curve order."""
        return self.order[self.starts[rank]:self.starts[rank + 1]]

    def owner(self, rows: np.ndarray) -> np.ndarray:
        """Rank owning each of ``rows``."""
        return np.searchsorted(self.starts, self.position[rows], side="right") - 1


def partition(centres: np.ndarray, parts: int) -> Partition:
    """Split particles into ``parts`` runs of equal size along the Morton curve.

    Parameters
    ----------
    centres : ndarray, shape (N, d)
    parts : int
        Number of ranks, >= 1.

    Returns
    -------
    Partition
    """
    n = centres.shape[0]
    order = np.argsort(morton_keys(centres), kind="stable")
    starts = np.round(np.linspace(0, n, parts + 1)).astype(np.int64)
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n)
    return Partition(order, starts, position)


def ghost_rows(centres: np.ndarray, radii: np.ndarray, owned: np.ndarray, tol: float) -> np.ndarray:
    """Particles not in ``owned`` that can touch one of them: the rank's ghost layer.

    ``j`` can touch an owned ``i`` when ``|x_j - x_i| <= (r_i + r_j)(1 + tol)``;
    it is kept when its nearest owned centre is within
    ``(max owned r + r_j)(1 + tol)``, so every contact of an owned particle is
    found among owned and ghost particles.

    Parameters
    ----------
    centres : ndarray, shape (N, d)
    radii : ndarray, shape (N,)
    owned : ndarray of int
        This rank's rows.
    tol : float
        The contact tolerance.

    Returns
    -------
    ndarray of int
        Ghost rows, increasing.
    """
    if owned.size == 0:
        return np.zeros(0, dtype=np.int64)
    x_own = centres[owned]
    r_own = float(radii[owned].max())
    reach = (r_own + radii) * (1.0 + tol)
    far = float(reach.max())
    inside = np.all((centres >= x_own.min(axis=0) - far) & (centres <= x_own.max(axis=0) + far), axis=1)
    inside[owned] = False
    cand = np.flatnonzero(inside)
    dist, _ = cKDTree(x_own).query(centres[cand], k=1, distance_upper_bound=far)
    return cand[dist <= reach[cand]]
