"""Diagnosis of singular systems before a factorisation fails.

Names the cause: particles with no contacts (rattlers), clusters of the
contact graph not connected to any support, rigid-body motions the supports
leave free.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .errors import SingularSystemError
from .kinematics import rigid_body_modes

__all__ = ["contact_clusters", "free_rigid_motions", "check_supported"]

_MODE_NAMES = {
    2: ("translation in x", "translation in y", "rotation about z"),
    3: (
        "translation in x",
        "translation in y",
        "translation in z",
        "rotation about x",
        "rotation about y",
        "rotation about z",
    ),
}


def contact_clusters(n: int, i: np.ndarray, j: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the contact graph.

    Returns
    -------
    n_clusters : int
    label : ndarray of int, shape (N,)
    """
    g = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    return connected_components(g, directed=False)


def free_rigid_motions(centres: np.ndarray, constrained: np.ndarray) -> list[str]:
    """Rigid-body motions of a cluster that its constrained DOFs do not stop.

    Parameters
    ----------
    centres : ndarray, shape (N, d)
        Centres of the cluster's particles.
    constrained : ndarray of bool, shape (N * ndof,)
        Which of the cluster's DOFs are prescribed.

    Returns
    -------
    list of str
        Empty when every rigid motion is stopped; otherwise a description of
        the free ones (by name where a single coordinate motion is free).
    """
    d = centres.shape[1]
    B = rigid_body_modes(centres)
    Bc = B[constrained]
    m = B.shape[1]
    if Bc.shape[0] == 0:
        return list(_MODE_NAMES[d])
    s = np.linalg.svd(Bc, compute_uv=False)
    scale = max(1.0, np.abs(centres).max())
    rank = int(np.sum(s > 1e-9 * scale * s.max())) if s.size else 0
    if rank == m:
        return []
    # name the coordinate motions that are free on their own, else say how many
    named = [
        _MODE_NAMES[d][k] for k in range(m) if np.linalg.norm(Bc[:, k]) <= 1e-12 * scale * np.sqrt(Bc.shape[0])
    ]
    return named or [f"{m - rank} combined rigid motion(s)"]


def check_supported(centres: np.ndarray, label: np.ndarray, constrained: np.ndarray, ndof: int, loaded=None):
    """Check every cluster is held by its supports.

    Parameters
    ----------
    centres : ndarray, shape (N, d)
    label : ndarray of int, shape (N,)
        Cluster of each particle (see :func:`contact_clusters`).
    constrained : ndarray of bool, shape (N * ndof,)
    ndof : int
    loaded : ndarray of bool, shape (N,), optional
        Particles that carry a load (for the message).

    Raises
    ------
    SingularSystemError
        Naming the cluster (its size and a particle in it) and the free motions.
    """
    n_clusters = int(label.max()) + 1 if label.size else 0
    cmask = constrained.reshape(-1, ndof)
    held = np.bincount(label, weights=cmask.any(axis=1), minlength=n_clusters) > 0
    sizes = np.bincount(label, minlength=n_clusters)
    for k in np.flatnonzero(~held):
        first = int(np.flatnonzero(label == k)[0])
        msg = (
            f"a cluster of {sizes[k]} particle(s) (particle {first} among them) is not connected to any "
            "support: its rigid motions are free"
        )
        raise SingularSystemError(msg)
    order = np.argsort(label, kind="stable")
    bounds = np.r_[0, np.cumsum(sizes)]
    for k in range(n_clusters):
        rows = order[bounds[k] : bounds[k + 1]]
        dofs = (rows[:, None] * ndof + np.arange(ndof)).ravel()
        free = free_rigid_motions(centres[rows], constrained[dofs])
        if free:
            where = "the packing" if n_clusters == 1 else f"the cluster of {rows.size} particles with particle {rows[0]}"
            msg = f"the supports leave {', '.join(free)} of {where} free (add a support that stops it)"
            raise SingularSystemError(msg)
