"""Element stiffness of structured 2D meshes from moments of the particle tensors.

On an axis-aligned structured mesh every element is the same rectangle, so
the shape functions and their physical gradients are polynomials in the
reference coordinates ``(xi, eta)`` with the same coefficients in every
element.  The particle sum of eqn 58,

    C^pq = sum_a B_p(x_a)^T (V^a A^a) B_q(x_a),

is then linear in the *moments* of the particle tensors over the element,

    M_t,mn = sum_a S^a_t xi_a^m eta_a^n,

with ``S^a`` the 18 Kronecker factors of ``2 V^a A^a``
(:func:`grainpolar.micropolar.tensor_factors`) and ``m, n <= 2p``.  So
``C_e = M_e . G`` with one constant matrix ``G`` per mesh: the same numbers
as summing ``B^T A B`` particle by particle (up to rounding), for 18 + 25
numbers a particle (quad9) instead of two ``(6, 27)`` operators.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .._grouping import padded_groups
from ..micropolar import LL_PAIRS, Q_PAIRS
from .elements import LagrangeElement, element_for

__all__ = ["moment_stiffness", "moment_operator"]


def _powers(x: np.ndarray, degree: int) -> list[np.ndarray]:
    """``[1, x, x^2, ..., x^degree]`` by repeated products (each the shape of ``x``)."""
    out = [np.ones_like(x)]
    for _ in range(degree):
        out.append(out[-1] * x)
    return out


def _gradient_polynomials(el: LagrangeElement, spacing, rotation: bool) -> np.ndarray:
    """Coefficients of ``d G[a', j] / d U[p, a]`` as polynomials in (xi, eta).

    ``G[a', j]`` is the strain by column: ``e_ja'`` for ``a' < 2`` and
    ``g_j3`` for ``a' = 2``, with ``e_ji = d_j u_i - Xi_ji3 w3``.

    Returns
    -------
    ndarray, shape (3, 2, nen, ndof, p + 1, p + 1)
        ``[a', j, p, a, m, n]``: coefficient of ``xi^m eta^n``.
    """
    n1 = el.order + 1
    c = el._coef  # column i: monomial coefficients of the 1D Lagrange polynomial L_i
    dc = np.zeros_like(c)
    dc[:-1] = c[1:] * np.arange(1, n1)[:, None]
    ix, iy = el.node_ijk[:, 0], el.node_ijk[:, 1]
    value = c[:, ix].T[:, :, None] * c[:, iy].T[:, None, :]  # (nen, m, n)
    grads = [
        (2.0 / spacing[0]) * dc[:, ix].T[:, :, None] * c[:, iy].T[:, None, :],
        (2.0 / spacing[1]) * c[:, ix].T[:, :, None] * dc[:, iy].T[:, None, :],
    ]
    ndof = 3 if rotation else 2
    D = np.zeros((3, 2, el.n_nodes, ndof, n1, n1))
    for j in range(2):
        for a in range(ndof):
            D[a, j, :, a] = grads[j]
    if rotation:
        D[1, 0, :, 2] = -value  # e12 = d1 u2 - w3
        D[0, 1, :, 2] = value  # e21 = d2 u1 + w3
    return D


@lru_cache(maxsize=16)
def _operator(order: int, hx: float, hy: float, rotation: bool) -> np.ndarray:
    el = element_for(2, order)
    n1 = order + 1
    D = _gradient_polynomials(el, (hx, hy), rotation)
    F = D.reshape(3, 2, -1, n1, n1)  # (a', j, local dof, m, n)
    ne = F.shape[2]
    deg = 2 * order
    G = np.zeros((6, 3, deg + 1, deg + 1, ne, ne))
    for a in range(3):
        for b in range(3):
            q = Q_PAIRS.index((min(a, b), max(a, b)))
            for j in range(2):
                for k in range(2):
                    ll = LL_PAIRS.index((min(j, k), max(j, k)))
                    for m in range(n1):
                        for n in range(n1):
                            # polynomial product: outer over local DOFs, powers add
                            G[q, ll, m : m + n1, n : n + n1] += np.einsum(
                                "i,jrs->rsij", F[a, j, :, m, n], F[b, k]
                            )
    G *= 0.5  # V^a A^a = S^a / 2
    G = G.reshape(18 * (deg + 1) ** 2, ne, ne)
    G.setflags(write=False)
    return G


def moment_operator(element: LagrangeElement, spacing, rotation: bool = True) -> np.ndarray:
    """The constant matrix ``G`` with ``C_e = M_e . G`` for one element size.

    Parameters
    ----------
    element : LagrangeElement
        A quadrilateral (``dim == 2``).
    spacing : sequence of float, length 2
        Element size ``(h_x, h_y)`` (length).
    rotation : bool
        With ``False`` the rotational DOFs are dropped (w = 0).

    Returns
    -------
    ndarray, shape (18 (2p + 1)^2, ne, ne)
        Rows ordered ``(q, l, m, n)``: factor entry, then powers of xi and eta.
        Read-only (cached).
    """
    if element.dim != 2:
        raise ValueError("moment_operator: quadrilaterals only")
    return _operator(element.order, float(spacing[0]), float(spacing[1]), bool(rotation))


def moment_stiffness(
    cell: np.ndarray,
    xi: np.ndarray,
    factors: np.ndarray,
    element: LagrangeElement,
    spacing,
    n_elements: int,
    rotation: bool = True,
) -> np.ndarray:
    """Element stiffness matrices of a structured 2D mesh by moments (eqn 58).

    Parameters
    ----------
    cell : ndarray of int, shape (N,)
        Element of each particle.
    xi : ndarray, shape (N, 2)
        Reference coordinates of the particle centres in their element.
    factors : ndarray, shape (N, 6, 3)
        :func:`grainpolar.micropolar.tensor_factors` of each particle.
    element : LagrangeElement
    spacing : sequence of float, length 2
        Element size (length), the same for every element.
    n_elements : int
    rotation : bool

    Returns
    -------
    ndarray, shape (E, ne, ne)
        Local DOFs node-major, as :func:`grainpolar.mfem.stiffness.element_stiffness`.
    """
    deg = 2 * element.order
    nm = (deg + 1) ** 2
    G = moment_operator(element, spacing, rotation)
    ne = G.shape[1]
    # rows reordered (m, n, t) to match the moments computed below as (powers, factors)
    Gt = G.reshape(18, nm, ne * ne).transpose(1, 0, 2).reshape(nm * 18, ne * ne)
    N = cell.size
    T2 = factors.reshape(N, 18)
    xs_all, ys_all = np.ascontiguousarray(xi[:, 0]), np.ascontiguousarray(xi[:, 1])
    Ce = np.empty((n_elements, ne, ne))
    # per element range: gather the particles padded, powers as contiguous rows, moments by BLAS
    for e0, e1, src, pad in padded_groups(cell, n_elements, 8 * (18 + nm + 2)):
        ce, n_max = src.shape
        Tp = np.take(T2, src.ravel(), axis=0).reshape(ce, n_max, 18)
        Tp[pad] = 0.0
        X, Y = _powers(xs_all[src], deg), _powers(ys_all[src], deg)
        mono = np.empty((ce, nm, n_max))
        for m in range(deg + 1):
            for n in range(deg + 1):
                np.multiply(X[m], Y[n], out=mono[:, m * (deg + 1) + n])
        M = np.matmul(mono, Tp)  # (ce, nm, 18): sum_a xi^m eta^n S_t
        Ce[e0:e1] = (M.reshape(ce, -1) @ Gt).reshape(ce, ne, ne)
    return 0.5 * (Ce + np.swapaxes(Ce, 1, 2))
