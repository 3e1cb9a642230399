"""The tangent system of one Newton iteration: assembly into the fixed pattern and the solve.

The block pattern of the contact graph is built once; each iteration writes
new values into it with the closed-form kernel of :mod:`grainpolar.assembly`.
That kernel stores block ``(j, i)`` as ``K_ij^T``, right for a symmetric
``K^c`` only; for a non-symmetric tangent (sliding, rolling on its limit)
the lower blocks come from a second pass with ``K^c`` transposed, since
``B_j^T K^c B_i = (B_i^T K^cT B_j)^T``.
"""

from __future__ import annotations

import numpy as np

from ..assembly import BlockPattern, apply_dirichlet, assemble_contact_stiffness, block_pattern
from ..contacts import Contacts
from ..errors import SingularSystemError
from ..kinematics import rigid_body_modes
from ..solvers import PreparedSolver

__all__ = ["assemble_tangent", "TangentSolver"]


def assemble_tangent(pattern: BlockPattern, contacts: Contacts, tangent: np.ndarray, symmetric: bool):
    """Global tangent ``sum_c B_c^T K_t^c B_c`` as a BSR matrix with the pattern's structure.

    Parameters
    ----------
    pattern : BlockPattern
        From :func:`grainpolar.assembly.block_pattern` for ``contacts``.
    contacts : Contacts
    tangent : ndarray, shape (C, m, m)
        Per-contact tangents ``dF/dD`` in global components.
    symmetric : bool
        Whether every ``K_t^c`` is symmetric (one pass instead of two).

    Returns
    -------
    scipy.sparse.bsr_matrix
    """
    i, j, ai, aj = contacts.i, contacts.j, contacts.arm_i, contacts.arm_j
    data = assemble_contact_stiffness(pattern, i, j, tangent, ai, aj, coupled=True, symmetric=bool(symmetric))
    if not symmetric and contacts.n:
        lower = assemble_contact_stiffness(pattern, i, j, np.ascontiguousarray(np.swapaxes(tangent, 1, 2)), ai, aj,
                                           coupled=True, symmetric=False)
        data[pattern.lower] = lower[pattern.lower]
    return pattern.matrix(data)


class TangentSolver:
    """Solves ``K_t dU = r`` with prescribed increments on a fixed contact graph.

    Parameters
    ----------
    contacts : Contacts
        Of the solved particles (``n_particles`` of them).
    n_particles : int
    centres : ndarray, shape (N, d)
        For the rigid-body modes of AMG.
    method : str
        Back end for symmetric tangents (``auto``, ``cholmod``, ``amg``,
        ``superlu``, ...); non-symmetric ones always go to SuperLU (LU).
    """

    def __init__(self, contacts: Contacts, n_particles: int, centres: np.ndarray, method: str = "auto"):
        self.contacts = contacts
        self.pattern = block_pattern(contacts.i, contacts.j, n_particles)
        self.centres = centres
        self.dim = centres.shape[1]
        self.method = method
        self.prepared = None
        self.factorizations = 0

    def factor(self, tangent: np.ndarray, symmetric: bool, constrained: np.ndarray, r: np.ndarray,
               du_c: np.ndarray | None = None) -> np.ndarray:
        """Assemble and set up the solver for this tangent (kept until the next call).

        Parameters
        ----------
        tangent : ndarray, shape (C, m, m)
        symmetric : bool
        constrained : ndarray of bool, shape (N * ndof,)
        r : ndarray, shape (N * ndof,)
            Out-of-balance force of the first solve (read at the free DOFs).
        du_c : ndarray, shape (N * ndof,), optional
            Prescribed increments of the first solve (read where ``constrained``).

        Returns
        -------
        ndarray, shape (N * ndof,)
            The right-hand side of the first solve, ``r - K_fc du_c`` on the
            free DOFs (:meth:`solve` takes it).
        """
        K = assemble_tangent(self.pattern, self.contacts, tangent, symmetric)
        # a prescribed DOF whose contacts carry nothing (open, sliding) still needs a pivot
        b = K.blocksize[0]
        dd = K.data[self.pattern.diagonal]
        diag = dd.diagonal(axis1=1, axis2=2)
        weak = constrained.reshape(-1, b) & ~(diag > 0)
        if weak.any():
            ref = float(np.abs(diag).max()) or 1.0
            p, k = np.nonzero(weak)
            dd[p, k, k] = ref
            K.data[self.pattern.diagonal] = dd
        self.constrained = constrained
        values = np.zeros(constrained.size) if du_c is None else du_c
        rhs = apply_dirichlet(K, self.pattern, np.where(constrained, 0.0, r), constrained, values)
        near_null = rigid_body_modes(self.centres)
        near_null[constrained] = 0.0
        method = self.method if symmetric else "superlu"
        self.prepared = PreparedSolver(K, method, self.dim, near_null, 1e-12)
        self.factorizations += 1
        return rhs

    def rhs(self, r: np.ndarray) -> np.ndarray:
        """Right-hand side of a later solve with the kept factor (no prescribed increment)."""
        return np.where(self.constrained, 0.0, r)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``dU`` for a right-hand side from :meth:`factor` or :meth:`rhs`.

        Raises
        ------
        SingularSystemError
            When the solve gives NaN or infinite movements.
        """
        x, _ = self.prepared.solve(rhs)
        if not np.all(np.isfinite(x)):
            msg = f"the {self.prepared.method} solve of the tangent system gave NaN or infinite movements"
            raise SingularSystemError(msg)
        return x
