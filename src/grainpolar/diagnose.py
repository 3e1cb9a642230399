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

__all__ = ["contact_clusters", "free_rigid_motions", "check_supported", "check_mechanisms"]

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
    # name the coordinate motions that are free on their own
    named = [
        _MODE_NAMES[d][k] for k in range(m) if np.linalg.norm(Bc[:, k]) <= 1e-12 * scale * np.sqrt(Bc.shape[0])
    ]
    if named:
        return named
    # else describe the free combinations: a rotation about some point, or a translation
    _, _, vt = np.linalg.svd(Bc)
    centre = centres.mean(axis=0)
    out = []
    for c in vt[rank:]:
        rot = c[d:] if d == 3 else c[2:3]
        if np.linalg.norm(rot) <= 1e-9 * np.linalg.norm(c):
            out.append("a translation along (" + ", ".join(f"{v:.3g}" for v in c[:d] / np.linalg.norm(c[:d])) + ")")
        elif d == 2:
            w = c[2]
            point = centre + np.array([-c[1] / w, c[0] / w])
            point = np.where(np.abs(point) < 1e-9 * scale, 0.0, point)  # no -0 or 1e-16 in messages
            out.append(f"the rotation about ({point[0]:.4g}, {point[1]:.4g})")
        else:
            axis = rot / np.linalg.norm(rot)
            out.append("a rotation about an axis along (" + ", ".join(f"{v:.3g}" for v in axis) + ")")
    return out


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


def check_mechanisms(n: int, dim: int, i: np.ndarray, j: np.ndarray, springs: dict, constrained: np.ndarray):
    """Particles held by fewer spring constraints than they have DOFs.

    Each contact constrains as many relative movements as it has positive
    springs (2D: ``k_n, k_s, g_t``; 3D: ``k_n, k_s, k_t, g_n, g_s, g_t``); a
    prescribed DOF constrains one more.  A particle with fewer constraints
    than DOFs (e.g. a disk with a single contact and no rotation spring) has a
    mechanism: it can move at no energy.

    Parameters
    ----------
    n, dim : int
    i, j : ndarray of int, shape (C,)
    springs : dict of str -> ndarray (C,)
        From :meth:`grainpolar.springs.Springs.values`.
    constrained : ndarray of bool, shape (N * ndof,)

    Raises
    ------
    SingularSystemError
        Naming how many particles and the first one, with its contact count.
    """
    names = ("kn", "ks", "gt") if dim == 2 else ("kn", "ks", "kt", "gn", "gs", "gt")
    ndof = len(names)
    per_contact = sum((springs[k] > 0).astype(np.int64) for k in names)
    held = np.bincount(i, weights=per_contact, minlength=n) + np.bincount(j, weights=per_contact, minlength=n)
    held += constrained.reshape(n, ndof).sum(axis=1)
    contacts = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    bad = np.flatnonzero((held < ndof) & (contacts > 0))
    if bad.size:
        p = int(bad[0])
        zero = [k for k in names if np.all(springs[k] == 0)]
        why = f" and no {', '.join(zero)} spring" if zero else ""
        msg = (
            f"{bad.size} particle(s) form a mechanism: particle {p} has {int(contacts[p])} contact(s){why}, "
            f"fewer constraints than its {ndof} DOFs"
        )
        raise SingularSystemError(msg)
