"""MFEM post-processing: nodal fields and continuum equilibrium residuals (eqns 48, 49)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .._grouping import segment_products
from .mesh import Mesh
from .stiffness import assemble_elements, element_pattern, particle_matrix

__all__ = ["nodal_projection", "equilibrium_residuals"]


def nodal_projection(mesh: Mesh, cell, shape, weights, values) -> np.ndarray:
    """Least-squares fit of particle values by the mesh's shape functions.

    Minimises ``sum_a V^a |sum_p Phi^p(x_a) v^p - v^a|^2`` (a small ridge
    keeps nodes that no particle sees at zero instead of singular).

    Parameters
    ----------
    mesh : Mesh
    cell : ndarray of int, shape (N,)
    shape : ndarray, shape (N, nen)
    weights : ndarray, shape (N,)
    values : ndarray, shape (N, k)

    Returns
    -------
    ndarray, shape (M, k)
    """
    N, nen = shape.shape
    # the Gram matrix by element sums, assembled on the mesh's (cached) block pattern
    Ge = segment_products(cell, (weights[:, None] * shape)[:, None, :], shape[:, None, :], mesh.num_cells)
    if "pattern" not in mesh._cache:
        mesh._cache["pattern"] = element_pattern(mesh.cells, mesh.num_nodes)
    G, _ = assemble_elements(mesh.cells, Ge, mesh.num_nodes, 1, mesh._cache["pattern"])
    G = G.tocsc()
    ridge = 1e-10 * G.diagonal().max()
    lu = splu((G + ridge * sp.identity(G.shape[0])).tocsc())
    T0 = particle_matrix(mesh, cell, shape)
    return lu.solve(np.asarray(T0.T @ (weights[:, None] * values)))


def equilibrium_residuals(mesh: Mesh, cell, shape, dshape, nodal_stresses, packing) -> dict:
    """Residuals of ``d_i s_ij = 0`` and ``d_i m_ij - Xi_jik s_ik = 0`` at the particles.

    The stresses are the nodal projection of the particle stresses
    (:func:`nodal_projection`), differentiated through the shape functions.

    Parameters
    ----------
    mesh : Mesh
    cell : ndarray of int, shape (N,)
    shape, dshape : ndarray, shapes (N, nen), (N, nen, d)
    nodal_stresses : ndarray, shape (M, 6) or (M, 18)
    packing : Packing

    Returns
    -------
    dict
        ``force``: RMS of ``d_i s_ij`` times the box size over the RMS Cauchy
        stress (eqn 48); ``moment``: RMS of ``d_i m_ij - Xi_jik s_ik`` over the
        RMS Cauchy stress (eqn 49).  Both dimensionless.
    """
    d = mesh.dim
    vals = np.asarray(particle_matrix(mesh, cell, shape) @ nodal_stresses)
    # d_i S_k at the particles, shape (N, d, k)
    grad = np.stack([np.asarray(particle_matrix(mesh, cell, dshape[:, :, i]) @ nodal_stresses) for i in range(d)], axis=1)
    ext = packing.extent
    L = float(np.max(ext[d:] - ext[:d]))
    if d == 2:
        r1 = np.stack([grad[:, 0, j] + grad[:, 1, 2 + j] for j in range(2)], axis=1)
        r2 = (grad[:, 0, 4] + grad[:, 1, 5] - (vals[:, 1] - vals[:, 2]))[:, None]
        nsig = 4
    else:
        eps = np.zeros((3, 3, 3))
        eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
        eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
        r1 = np.stack([sum(grad[:, i, 3 * i + j] for i in range(3)) for j in range(3)], axis=1)
        dmu = np.stack([sum(grad[:, i, 9 + 3 * i + j] for i in range(3)) for j in range(3)], axis=1)
        r2 = dmu - np.einsum("jik,pik->pj", eps, vals[:, :9].reshape(-1, 3, 3))
        nsig = 9
    s_scale = float(np.sqrt(np.mean(np.sum(vals[:, :nsig] ** 2, axis=1)))) or 1.0
    rms = lambda r: float(np.sqrt(np.mean(np.sum(r**2, axis=1))))  # noqa: E731
    return {"force": rms(r1) * L / s_scale, "moment": rms(r2) / s_scale}
