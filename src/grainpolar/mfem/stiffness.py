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

from .._grouping import group_order, segment_products
from ..assembly import block_pattern
from ..kinematics import dofs_per_particle, rigid_body_modes
from ..micropolar import n_components

__all__ = [
    "particle_matrix",
    "interpolate",
    "interpolation_matrix",
    "strain_operator",
    "element_stiffness",
    "assemble_elements",
    "element_pattern",
    "element_zero_modes",
    "deficient_elements",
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


def particle_matrix(mesh, cell: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
    """Sparse (N, M) matrix with ``weights[a, p]`` at (particle a, node cells[cell[a], p]).

    With the shape functions as weights it maps nodal values to the particles
    (eqn 53); with their gradients, nodal values to gradients at the particles.
    Rows need no sorting, so it is built without a sort.

    Parameters
    ----------
    mesh : Mesh
    cell : ndarray of int, shape (N,)
    weights : ndarray, shape (N, nen)
    """
    N, nen = weights.shape
    indptr = np.arange(0, N * nen + 1, nen)
    return sp.csr_matrix((weights.ravel(), mesh.cells[cell].ravel(), indptr), shape=(N, mesh.num_nodes))


def interpolate(mesh, cell: np.ndarray, shape: np.ndarray, nodal: np.ndarray) -> np.ndarray:
    """Nodal values interpolated at the particles, ``sum_p Phi^p(x_a) v^p`` (eqn 53).

    Parameters
    ----------
    mesh : Mesh
    cell : ndarray of int, shape (N,)
    shape : ndarray, shape (N, nen)
        Shape functions at the particle centres.
    nodal : ndarray, shape (M, k)

    Returns
    -------
    ndarray, shape (N, k)
    """
    # one sparse product instead of an (N, nen, k) gather
    return np.asarray(particle_matrix(mesh, cell, shape) @ nodal)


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
    order, counts = group_order(cell, n_elements)
    ends = np.cumsum(counts)
    # element ranges whose particles' operators (B and (V A) B) fit the chunk budget
    per_chunk = max(1, _CHUNK_BYTES // (2 * 8 * m * ne))
    e0 = 0
    while e0 < n_elements:
        lo = ends[e0] - counts[e0]
        e1 = max(e0 + 1, int(np.searchsorted(ends, lo + per_chunk, side="right")))
        sel = order[lo : ends[e1 - 1]]
        B = strain_operator(shape[sel], dshape[sel], rotation)  # (P, m, ne)
        Ce[e0:e1] = segment_products(cell[sel] - e0, B, np.matmul(weighted_tensors[sel], B), e1 - e0)
        e0 = e1
    return 0.5 * (Ce + np.swapaxes(Ce, 1, 2))


def element_pattern(cells: np.ndarray, n_nodes: int):
    """BSR block pattern of a mesh's stiffness and where each element block goes.

    Parameters
    ----------
    cells : ndarray of int, shape (E, nen)
    n_nodes : int

    Returns
    -------
    pattern : grainpolar.assembly.BlockPattern
        Node pairs sharing an element, plus the diagonal.
    slots : ndarray of int, shape (E, nen, nen)
        Storage slot of the block (node a, node b) of each element.
    """
    E, nen = cells.shape
    p = np.broadcast_to(cells[:, :, None], (E, nen, nen)).ravel()
    q = np.broadcast_to(cells[:, None, :], (E, nen, nen)).ravel()
    lo, hi = np.minimum(p, q), np.maximum(p, q)
    off = lo != hi
    pairs, inverse = np.unique(lo[off] * n_nodes + hi[off], return_inverse=True)
    pattern = block_pattern(pairs // n_nodes, pairs % n_nodes, n_nodes)
    slots = pattern.diagonal[p]
    slots[off] = np.where(p[off] < q[off], pattern.upper[inverse], pattern.lower[inverse])
    return pattern, slots.reshape(E, nen, nen)


def assemble_elements(cells: np.ndarray, Ce: np.ndarray, n_nodes: int, ndof: int, pattern=None):
    """Global stiffness from element matrices, as BSR with the nodal DOF block size.

    Parameters
    ----------
    cells : ndarray of int, shape (E, nen)
    Ce : ndarray, shape (E, nen * ndof, nen * ndof)
        Local DOFs node-major.
    n_nodes, ndof : int
    pattern : tuple, optional
        :func:`element_pattern` of ``cells`` (it depends on the mesh only: pass
        it to reuse it).

    Returns
    -------
    K : scipy.sparse.bsr_matrix, shape (M * ndof, M * ndof)
        Sorted indices, every diagonal block stored.
    pattern : grainpolar.assembly.BlockPattern
    """
    E, nen = cells.shape
    bp, slots = pattern if pattern is not None else element_pattern(cells, n_nodes)
    blocks = Ce.reshape(E, nen, ndof, nen, ndof).transpose(0, 1, 3, 2, 4).reshape(-1, ndof * ndof)
    flat = slots.ravel()
    data = np.empty((bp.n_blocks, ndof * ndof))
    for k in range(ndof * ndof):
        data[:, k] = np.bincount(flat, weights=blocks[:, k], minlength=bp.n_blocks)
    return bp.matrix(data.reshape(-1, ndof, ndof)), bp


def element_zero_modes(Ce: np.ndarray, rel_tol: float = 1e-9) -> np.ndarray:
    """Number of (numerically) zero eigenvalues of each element stiffness, shape (E,)."""
    w = np.linalg.eigvalsh(Ce)
    scale = np.maximum(np.abs(w).max(axis=1), np.finfo(float).tiny)
    return np.sum(w <= rel_tol * scale[:, None], axis=1)


def deficient_elements(Ce: np.ndarray, node_coords: np.ndarray, rotation: bool, rel_tol: float = 1e-9):
    """Elements whose stiffness has zero modes beyond the rigid-body motions.

    The rigid modes ``R`` of each element's nodes are added with a penalty,
    ``Ce + s R R^T``: that matrix is positive definite exactly when the rigid
    modes are the only zero modes.  A batched Cholesky (10x cheaper than the
    eigenvalues) screens all elements; the eigenvalues of the few that fail it
    or show a pivot below ``rel_tol`` decide.

    Parameters
    ----------
    Ce : ndarray, shape (E, ne, ne)
        Element matrices, local DOFs node-major.
    node_coords : ndarray, shape (E, nen, d) or (nen, d)
        Node coordinates of each element (one set for congruent elements).
    rotation : bool
        Whether the nodal DOFs include rotations.
    rel_tol : float

    Returns
    -------
    bad : ndarray of int
        Deficient elements.
    zero : ndarray of int, shape (bad.size,)
        Their numbers of zero modes (rigid ones included).
    """
    E, ne, _ = Ce.shape
    x = np.broadcast_to(node_coords, (E,) + node_coords.shape[-2:])
    nen, d = x.shape[1:]
    R = rigid_body_modes(x.reshape(-1, d) - np.repeat(x.mean(axis=1), nen, axis=0))
    nd = dofs_per_particle(d)
    R = R.reshape(E, nen, nd, -1)
    if not rotation:
        R = R[:, :, :d, :d]
    R = np.linalg.qr(R.reshape(E, ne, -1))[0]
    scale = np.abs(np.diagonal(Ce, axis1=1, axis2=2)).max(axis=1)
    P = Ce + scale[:, None, None] * np.matmul(R, np.swapaxes(R, 1, 2))
    try:
        L = np.linalg.cholesky(P)
        piv = np.diagonal(L, axis1=1, axis2=2) ** 2
        suspect = np.flatnonzero(piv.min(axis=1) <= 10 * rel_tol * scale)
    except np.linalg.LinAlgError:
        suspect = np.arange(E)
    if suspect.size == 0:
        return suspect, suspect
    zero = element_zero_modes(Ce[suspect], rel_tol)
    keep = zero > R.shape[2]
    return suspect[keep], zero[keep]
