"""Coarse-grained continuum fields of a snapshot: density, stress, couple stress, movements, strain and curvature.

With a kernel ``phi`` (:mod:`grainpolar.coarse.kernels`) of width ``w`` and
the notation of ``docs/theory.md`` (contact ``c`` between ``i`` and ``j``,
branch vector ``l = x_j - x_i``, force ``f`` and couple ``m`` **on** ``i``,
contact vectors ``r_i = x_c - x_i``, ``r_j = x_c - x_j``), the fields at
``x`` are (Goldhirsch 2010; Weinhart et al. 2012, "From discrete particles to
continuum fields near a boundary")

* solid fraction ``nu(x) = sum_a v^a phi(x - x_a)`` and number density
  ``sum_a phi(x - x_a)``;
* Cauchy stress, the branch-vector line integral (tension positive, branch
  index first as eqn 31):
  ``s_jk(x) = sum_c l_j f_k int_0^1 phi(x - x_i - s l) ds``;
* couple stress, the same line integral of
  ``l_j M_k`` with ``M = m + ((r_i + r_j) / 2) x f``.

In a periodic cell (a packing with ``periodic`` axes, the grid over its
cell) every image of a particle or branch vector within reach counts: the
kernel mass beyond a side is added on the opposite side, and the fields are
periodic.

Integrated over all space (or the periodic cell), ``int phi ds dx = 1`` for every contact and any
kernel, so ``int s dx = sum_c l f = sum_a V^a s^a`` and
``int m dx = sum_a V^a m^a`` exactly: the two particle-stress terms of a
contact (eqn 31 from ``i`` and from ``j``) add up to ``l (2 m + (r_i + r_j) x f) / 2``.
With the line integral the stress field is also in balance with the
particles' net forces, ``d_j s_jk = sum_a phi(x - x_a) F^a_k`` (zero for a
packing in equilibrium), up to the quadrature along the segment.

From the movements ``u^a``, ``w^a`` of the particles (two snapshots, or a
solution) the displacement and rotation fields and their gradients come from
a **local linear fit** at each node, weighted by ``v^a phi(x - x_a)``
(a moving least-squares fit, linear-exact: the fields of an affine movement
are reproduced to round-off, also near the edges), and

* micropolar strain ``e_ij = u_j,i - Xi_ijk w_k``;
* curvature ``k_ij = w_j,i``

(first index = direction of the derivative, ``docs/theory.md``; in 2D
``(e11, e12, e21, e22)`` and ``(k13, k23)``).  Nodes with fewer particles
than the fit needs, or a degenerate neighbourhood, are NaN.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..micropolar import component_names
from .deposit import deposit
from .grid import Grid
from .kernels import Kernel

__all__ = [
    "density_fields",
    "kinematic_fields",
    "strain_names",
    "stress_fields",
]


def _check(grid, kernel, packing) -> None:
    if not isinstance(grid, Grid):
        raise ParameterError(f"grid: expected a Grid, got {type(grid).__name__}")
    if not isinstance(kernel, Kernel):
        raise ParameterError(f"kernel: expected a Kernel, got {type(kernel).__name__}")
    if grid.dim != packing.dim:
        msg = f"grid of a {grid.dim}D box for a {packing.dim}D packing"
        raise ParameterError(msg)
    if kernel.dim != grid.D:
        msg = f"kernel normalised in {kernel.dim} dimension(s) for a grid resolving {grid.D} axes"
        raise ParameterError(msg)


def _period(grid: Grid, packing):
    """The periodic cell's lengths along the grid's resolved axes (0: not periodic), or None."""
    if not packing.is_periodic:
        return None
    return packing.period[list(grid.axes)]


def density_fields(grid: Grid, kernel: Kernel, packing) -> dict:
    """Solid fraction and number density at the nodes.

    Returns
    -------
    dict
        ``"solid_fraction"``: shape (G,) [-]; ``"number_density"``: shape (G,) [1/length^d].
    """
    _check(grid, kernel, packing)
    X = packing.centres[:, list(grid.axes)]
    W = np.column_stack([packing.solid_volumes, np.ones(packing.n)])
    F = deposit(grid, kernel, X, W, period=_period(grid, packing)) / grid.averaged_length
    return {"solid_fraction": F[:, 0], "number_density": F[:, 1]}


def contact_moments(contacts, forces: np.ndarray, dim: int) -> np.ndarray:
    """Per contact ``l_j f_k`` and ``l_j M_k`` in the order of :func:`component_names`, shape (C, 6) or (C, 18)."""
    l = contacts.branch
    f = forces[:, :dim]
    a = 0.5 * (contacts.arm_i + contacts.arm_j)
    cols = [l[:, j] * f[:, k] for j in range(dim) for k in range(dim)]
    if dim == 2:
        M = forces[:, 2] + a[:, 0] * f[:, 1] - a[:, 1] * f[:, 0]
        cols += [l[:, j] * M for j in range(2)]
    else:
        M = forces[:, 3:6] + np.cross(a, f)
        cols += [l[:, j] * M[:, k] for j in range(3) for k in range(3)]
    return np.column_stack(cols) if cols else np.zeros((0, 6 if dim == 2 else 18))


def stress_fields(grid: Grid, kernel: Kernel, packing, contacts, forces, nq: int = 4, clip: bool = False) -> np.ndarray:
    """Cauchy and couple stress at the nodes by the branch-vector line integral (module notes).

    Parameters
    ----------
    grid, kernel
    packing : Packing
    contacts : Contacts
    forces : ndarray, shape (C, 3) in 2D or (C, 6) in 3D
        Force and couple on ``i``, the layout of :attr:`Snapshot.forces` and
        :attr:`DemResult.forces` [force, force*length].
    nq : int
        Gauss points along each branch vector (default 4).
    clip : bool
        False (default): Gauss points on the whole branch vector, the field's
        integral is exactly ``sum_a V^a S^a`` for any ``nq``; True: on the part
        inside the kernel's support, node values accurate to ~1e-5 at ``nq = 4``
        (:func:`~grainpolar.coarse.deposit.deposit`).

    Returns
    -------
    ndarray, shape (G, 6) in 2D or (G, 18) in 3D
        ``s11 s12 s21 s22 m13 m23`` (2D) or ``s11 .. s33 m11 .. m33`` (3D)
        [force/length^(d-1), force/length^(d-2)].
    """
    _check(grid, kernel, packing)
    d = packing.dim
    F = np.asarray(forces, dtype=float)
    if F.shape != (contacts.n, 3 if d == 2 else 6):
        msg = f"forces: expected shape ({contacts.n}, {3 if d == 2 else 6}), got {F.shape}"
        raise ParameterError(msg)
    Q = contact_moments(contacts, F, d)
    ax = list(grid.axes)
    X = packing.centres[contacts.i][:, ax]
    S = deposit(grid, kernel, X, Q, segments=contacts.branch[:, ax], nq=nq, clip=clip, period=_period(grid, packing))
    return S / grid.averaged_length


def strain_names(dim: int) -> list[str]:
    """Names of the strain and curvature components: ``e11 e12 e21 e22 k13 k23`` (2D), ``e11 .. e33 k11 .. k33`` (3D)."""
    names = component_names(dim, "strain")
    return [n if n.startswith("e") else "k" + n[1:] for n in names]


def _levi_civita() -> np.ndarray:
    e = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        e[i, j, k], e[i, k, j] = 1.0, -1.0
    return e


def kinematic_fields(grid: Grid, kernel: Kernel, packing, movements, min_rcond: float = 1e-8) -> dict:
    """Displacement, rotation, strain and curvature fields by local linear fits (module notes).

    Parameters
    ----------
    grid, kernel
    packing : Packing
        The reference positions (where the fits are made).
    movements : ndarray, shape (N, 3) in 2D or (N, 6) in 3D
        ``(u1, u2, w3)`` or ``(u1, u2, u3, w1, w2, w3)`` of each particle
        [length, rad], the layout of :attr:`DemResult.movements`.
    min_rcond : float
        Nodes whose fit matrix (scaled by the cutoff) has a reciprocal
        condition number below this are NaN (too few particles in reach).

    Returns
    -------
    dict
        ``"displacement"`` (G, d) [length], ``"rotation"`` (G, 1) or (G, 3)
        [rad], ``"strain"`` (G, 6) or (G, 18): ``e`` then ``k`` in the order
        of :func:`strain_names` [-, rad/length], ``"fit_valid"`` (G,) bool.
        Along averaged axes the derivatives are zero.
    """
    _check(grid, kernel, packing)
    d, D, G = packing.dim, grid.D, grid.size
    U = np.asarray(movements, dtype=float)
    nr = 1 if d == 2 else 3
    if U.shape != (packing.n, d + nr):
        msg = f"movements: expected shape ({packing.n}, {d + nr}), got {U.shape}"
        raise ParameterError(msg)
    v = packing.solid_volumes
    X = packing.centres[:, list(grid.axes)]
    W0 = np.column_stack([v, v[:, None] * U])
    c = kernel.cutoff
    S0, S1, S2 = _moments(grid, kernel, X, W0, v, c, _period(grid, packing))
    # normal equations of the fit u ~ a + dX/c . b, per node: A (G, D+1, D+1), B (G, D+1, ncomp)
    A = np.zeros((G, D + 1, D + 1))
    A[:, 0, 0] = S0[:, 0]
    A[:, 0, 1:] = S1[:, :, 0]
    A[:, 1:, 0] = S1[:, :, 0]
    A[:, 1:, 1:] = S2[:, :, :, 0]
    B = np.concatenate([S0[:, None, 1:], S1[:, :, 1:]], axis=1)
    scale = np.where(A[:, 0, 0] > 0, A[:, 0, 0], 1.0)
    A /= scale[:, None, None]
    B /= scale[:, None, None]
    sv = np.linalg.svd(A, compute_uv=False)
    ok = (S0[:, 0] > 0) & (sv[:, -1] > min_rcond * sv[:, 0])
    sol = np.full((G, D + 1, U.shape[1]), np.nan)
    if ok.any():
        sol[ok] = np.linalg.solve(A[ok], B[ok])
    value = sol[:, 0, :]
    grad = np.zeros((G, d, U.shape[1]))
    grad[:, list(grid.axes), :] = sol[:, 1:, :] / c
    grad[~ok] = np.nan
    u, w = value[:, :d], value[:, d:]
    gu, gw = grad[:, :, :d], grad[:, :, d:]
    if d == 2:
        e = gu.reshape(G, 4).copy()  # e_ij = u_j,i - Xi_ij3 w3: e12 -= w3, e21 += w3
        e[:, 1] -= w[:, 0]
        e[:, 2] += w[:, 0]
        k = gw[:, :, 0]
    else:
        e = (gu - np.einsum("ijk,gk->gij", _levi_civita(), w)).reshape(G, 9)
        k = gw.reshape(G, 9)
    return {"displacement": u, "rotation": w, "strain": np.column_stack([e, k]), "fit_valid": ok}


def _moments(grid, kernel, X, W0, v, c, period=None):
    """Kernel sums of ``W0``, ``W0 dX/c`` and ``v dX dX / c^2`` (dX = X_a - x, to the nearest image in a periodic cell)."""
    S0, S1, S2 = deposit(grid, kernel, X, W0, w1=W0, w2=v[:, None], period=period)
    return S0, S1 / c, S2 / (c * c)
