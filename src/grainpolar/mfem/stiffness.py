"""MFEM operators: interpolation, strain operator, element stiffness by particle sums.

Nodal unknowns are the generalized displacements ``U^p = (u, w)`` of the
mesh nodes (3 a node in 2D, 6 in 3D), global DOF ``node * ndof + k``.  The
particle movement is interpolated, ``U(x_a) = sum_p Phi^p(x_a) U^p``
(eqn 53), and the element stiffness is the particle sum of eqn 58,

    C^pq = sum_a V^a B_p(x_a)^T A^a B_q(x_a),

with ``B_p`` the gradient operator of eqn 20 applied to ``Phi^p``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..micropolar import n_components

__all__ = [
    "interpolation_matrix",
    "strain_operator",
    "element_stiffness",
    "assemble_elements",
    "element_zero_modes",
]

_CHUNK_BYTES = 64 * 2**20  # bound on the per-chunk (P, ne, ne) work array


def interpolation_matrix(cells: np.ndarray, shape: np.ndarray, n_nodes: int, ndof: int) -> sp.csr_matrix:
    """Sparse T with ``U_particles = T U_nodes`` (eqn 53), each DOF interpolated alike.

    Parameters
    ----------
    cells : ndarray of int, shape (N, nen)
        Global nodes of the element holding each particle.
    shape : ndarray, shape (N, nen)
        Shape function values at each particle centre.
    n_nodes : int
        Mesh nodes M.
    ndof : int
        DOFs per node/particle.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (N * ndof, M * ndof)
    """
    N, nen = cells.shape
    rows = (np.arange(N)[:, None, None] * ndof + np.arange(ndof)[None, None, :]).repeat(nen, axis=1)
    cols = cells[:, :, None] * ndof + np.arange(ndof)[None, None, :]
    vals = np.broadcast_to(shape[:, :, None], (N, nen, ndof))
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(N * ndof, n_nodes * ndof))


def strain_operator(shape: np.ndarray, dshape: np.ndarray, rotation: bool = True) -> np.ndarray:
    """The operator B with ``E(x_a) = B_a U_e`` (eqns 19-20 applied to eqn 53).

    Parameters
    ----------
    shape : ndarray, shape (P, nen)
        Shape functions at the points.
    dshape : ndarray, shape (P, nen, d)
        Their gradients with respect to physical coordinates [1/length].
    rotation : bool
        With ``False`` the rotational DOFs are dropped (w = 0).

    Returns
    -------
    ndarray, shape (P, ncomp, nen * ndof)
        Local element DOFs node-major: node ``q`` DOF ``k`` at ``q * ndof + k``.
        ``ndof`` is 3 (2D) or 6 (3D), or d without rotation.
    """
    P, nen, d = dshape.shape
    m = n_components(d)
    nd_full = 3 if d == 2 else 6
    B = np.zeros((P, m, nen, nd_full))
    if d == 2:
        # e_ji = d_j u_i - Xi_ji3 w3 at 2 j + i; g_j3 = d_j w3 at 4 + j
        for j in range(2):
            for i in range(2):
                B[:, 2 * j + i, :, i] = dshape[:, :, j]
            B[:, 4 + j, :, 2] = dshape[:, :, j]
        B[:, 1, :, 2] = -shape  # e12 = d1 u2 - w3
        B[:, 2, :, 2] = shape  # e21 = d2 u1 + w3
    else:
        eps = np.zeros((3, 3, 3))
        eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
        eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
        for j in range(3):
            for i in range(3):
                B[:, 3 * j + i, :, i] = dshape[:, :, j]
                B[:, 9 + 3 * j + i, :, 3 + i] = dshape[:, :, j]
                for k in range(3):
                    if eps[j, i, k]:
                        B[:, 3 * j + i, :, 3 + k] = -eps[j, i, k] * shape
    if not rotation:
        B = B[:, :, :, :d]
    return B.reshape(P, m, -1)


def element_stiffness(
    cell: np.ndarray,
    shape: np.ndarray,
    dshape: np.ndarray,
    weighted_tensors: np.ndarray,
    n_elements: int,
    rotation: bool = True,
) -> np.ndarray:
    """Element stiffness matrices by particle sums (eqn 58).

    Parameters
    ----------
    cell : ndarray of int, shape (N,)
        Element of each particle.
    shape, dshape : ndarray, shapes (N, nen), (N, nen, d)
        Shape functions and physical gradients at the particle centres.
    weighted_tensors : ndarray, shape (N, ncomp, ncomp)
        ``V^a A^a = (1/2) sum_c L^T K^c L`` of each particle.
    n_elements : int
    rotation : bool

    Returns
    -------
    ndarray, shape (E, ne, ne)
        ``ne = nen * ndof``, local DOFs node-major.
    """
    N, nen, d = dshape.shape
    ndof = (3 if d == 2 else 6) if rotation else d
    ne = nen * ndof
    m = weighted_tensors.shape[1]
    Ce = np.zeros((n_elements, ne, ne))
    # Particles sorted by element and padded to the fullest element's count, so that each
    # element's sum is one matrix product B_e^T (M B)_e with a long inner dimension (BLAS)
    # instead of a stack of tiny per-particle products.
    order = np.argsort(cell, kind="stable")
    counts = np.bincount(cell, minlength=n_elements)
    first = np.cumsum(counts) - counts
    slot = np.arange(N) - first[cell[order]]
    n_max = max(int(counts.max()), 1)
    per_element = 2 * 8 * n_max * m * ne
    chunk = max(1, _CHUNK_BYTES // per_element)
    for e0 in range(0, n_elements, chunk):
        e1 = min(e0 + chunk, n_elements)
        a, b = first[e0], first[e1 - 1] + counts[e1 - 1]
        sel = order[a:b]
        B = strain_operator(shape[sel], dshape[sel], rotation)  # (P, m, ne)
        MB = np.matmul(weighted_tensors[sel], B)
        Bp = np.zeros((e1 - e0, n_max, m, ne))
        MBp = np.zeros_like(Bp)
        Bp[cell[sel] - e0, slot[a:b]] = B
        MBp[cell[sel] - e0, slot[a:b]] = MB
        Bp = Bp.reshape(e1 - e0, n_max * m, ne)
        Ce[e0:e1] = np.matmul(np.swapaxes(Bp, 1, 2), MBp.reshape(e1 - e0, n_max * m, ne))
    return 0.5 * (Ce + np.swapaxes(Ce, 1, 2))


def assemble_elements(cells: np.ndarray, Ce: np.ndarray, n_nodes: int, ndof: int) -> sp.csr_matrix:
    """Global stiffness from element matrices (one COO -> CSR pass sums duplicates).

    Parameters
    ----------
    cells : ndarray of int, shape (E, nen)
    Ce : ndarray, shape (E, nen * ndof, nen * ndof)
    n_nodes, ndof : int

    Returns
    -------
    scipy.sparse.csr_matrix, shape (M * ndof, M * ndof)
    """
    E, nen = cells.shape
    dofs = (cells[:, :, None] * ndof + np.arange(ndof)).reshape(E, -1)
    rows = np.broadcast_to(dofs[:, :, None], Ce.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], Ce.shape).ravel()
    n = n_nodes * ndof
    return sp.coo_matrix((Ce.ravel(), (rows, cols)), shape=(n, n)).tocsr()


def element_zero_modes(Ce: np.ndarray, rel_tol: float = 1e-9) -> np.ndarray:
    """Number of (numerically) zero eigenvalues of each element stiffness, shape (E,)."""
    w = np.linalg.eigvalsh(Ce)
    scale = np.maximum(np.abs(w).max(axis=1), np.finfo(float).tiny)
    return np.sum(w <= rel_tol * scale[:, None], axis=1)
