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
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, gmres

from ..assembly import BlockPattern, apply_dirichlet, assemble_contact_stiffness, block_pattern
from ..contacts import Contacts
from ..errors import SingularSystemError
from ..kinematics import rigid_body_modes
from ..solvers import PreparedSolver, SAPreconditioner, pcg, superlu_factor

__all__ = ["assemble_tangent", "TangentSolver", "OrderedLU", "KRYLOV_LIMIT"]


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


class OrderedLU:
    """SuperLU of tangents on one fixed pattern, its fill-reducing ordering found once.

    The first factorization orders the columns by minimum degree on ``A^T + A``
    (:func:`grainpolar.solvers.superlu_factor`); its column permutation is
    kept, with the gather that writes a BSR tangent's values straight into the
    symmetrically permuted CSC matrix, and every later tangent is factored in
    that order (``permc_spec="NATURAL"``).  The fill is the same; the ordering
    and the BSR -> CSC conversion are not redone (the tangents of a 1e4-disk
    footing step, 3e4 DOFs: 0.19-0.25 -> 0.16-0.17 s a factorization; the
    2000-disk footing 12-16 % faster in all).

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix
        The first tangent; later ones must have its block structure.
    """

    method = "superlu"

    def __init__(self, K):
        self.structure = (K.indptr, K.indices)
        self.lu = superlu_factor(sp.csc_matrix(K))
        self.permuted = False
        n = K.shape[0]
        inv = np.empty(n, dtype=np.int64)
        inv[self.lu.perm_c] = np.arange(n)  # column k of A is column perm_c[k] of A Pc: A Pc = A[:, inv]
        self.inv = inv
        # where each stored value of a BSR tangent goes in P A P^T (CSC): convert the values' own positions
        marks = K.copy()
        marks.data = np.arange(1, K.data.size + 1, dtype=np.float64).reshape(K.data.shape)
        placed = sp.csc_matrix(marks)[inv][:, inv].tocsc()
        placed.sort_indices()
        self.indptr, self.indices = placed.indptr, placed.indices
        self.gather = placed.data.astype(np.int64) - 1

    def refactor(self, K) -> OrderedLU:
        """Factor a tangent of the same structure in the kept ordering."""
        if K.indptr is not self.structure[0] and not (np.array_equal(K.indptr, self.structure[0])
                                                       and np.array_equal(K.indices, self.structure[1])):
            raise ValueError("OrderedLU.refactor: the tangent's block structure is not the first one's")
        n = K.shape[0]
        A = sp.csc_matrix((K.data.ravel()[self.gather], self.indices, self.indptr), shape=(n, n))
        self.lu = superlu_factor(A, "NATURAL")
        self.permuted = True
        return self

    def solve(self, f):
        """``(x, None)`` with ``K x = f`` for the last factored tangent."""
        f = np.asarray(f, dtype=np.float64)
        if not self.permuted:  # the first factor is of K itself
            return self.lu.solve(f), None
        x = np.empty_like(f)
        x[self.inv] = self.lu.solve(f[self.inv])
        return x, None


#: DOFs above which the non-symmetric solves go to GMRES by default.  Measured on lattice footings: at
#: 3e4 DOFs (1e4 disks) SuperLU (minimum degree on A^T + A) factors in 0.5 s and the switch-on step took
#: 10 s against GMRES's 61 s (20-60 iterations a solve even with the exact Hessian as preconditioner);
#: the crossover lies beyond where SuperLU's fill-in runs out of memory, so these are guesses.
KRYLOV_LIMIT = {2: 600_000, 3: 150_000}


class TangentSolver:
    """Solves ``K_t dU = r`` with prescribed increments on a fixed contact graph.

    Small systems are factored: symmetric tangents by the chosen back end,
    non-symmetric ones (sliding, rolling on its limit) by SuperLU.  Large ones
    (``krylov``) are solved iteratively: symmetric tangents by the back end
    (AMG + CG above the direct crossover), non-symmetric ones by GMRES
    preconditioned with an AMG V-cycle of a symmetric positive definite
    tangent set by :meth:`precondition` (the merit iteration passes the frozen
    potential's Hessian), kept while GMRES converges in few iterations.

    Parameters
    ----------
    contacts : Contacts
        Of the solved particles (``n_particles`` of them).
    n_particles : int
    centres : ndarray, shape (N, d)
        For the rigid-body modes of AMG.
    method : str
        Back end for symmetric tangents (``cholmod``, ``amg``, ``superlu``,
        ...); ``auto``: SuperLU, or with ``krylov`` the size's choice of
        :func:`grainpolar.solvers.choose_solver`.
    krylov : bool, optional
        Default: above :data:`KRYLOV_LIMIT` DOFs.
    """

    #: GMRES iterations above which the caller should refresh the preconditioner
    REFRESH = 30

    def __init__(self, contacts: Contacts, n_particles: int, centres: np.ndarray, method: str = "auto",
                 krylov: bool | None = None):
        self.contacts = contacts
        self.pattern = block_pattern(contacts.i, contacts.j, n_particles)
        self.centres = centres
        self.dim = centres.shape[1]
        self.method = method
        self.prepared = None
        self.factorizations = 0
        n_dofs = n_particles * (3 if self.dim == 2 else 6)
        self.krylov = n_dofs > KRYLOV_LIMIT[self.dim] if krylov is None else bool(krylov)
        self.cycle = None  # AMG V-cycle of the preconditioning tangent
        self.cycle_K = None
        self.K = None
        self.lu = None  # the kept-ordering SuperLU of the tangents (OrderedLU)
        self.last_iterations = 0

    def _assemble(self, tangent, symmetric, constrained, r, du_c):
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
        values = np.zeros(constrained.size) if du_c is None else du_c
        rhs = apply_dirichlet(K, self.pattern, np.where(constrained, 0.0, r), constrained, values)
        return K, rhs

    def _near_null(self, constrained):
        near_null = rigid_body_modes(self.centres)
        near_null[constrained] = 0.0
        return near_null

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
        K, rhs = self._assemble(tangent, symmetric, constrained, r, du_c)
        self.constrained = constrained
        self.K = K
        if self.krylov and not symmetric and self.cycle is not None:
            self.prepared = None  # GMRES with the kept V-cycle
            return rhs
        # "auto" below the Krylov size: SuperLU for every tangent.  The floor stiffness of the open and sliding
        # contacts makes even the symmetric ones too ill-conditioned for AMG + CG to reach 1e-12 (measured at
        # 1.5e4 DOFs: 7e-10 to 1e-8, then redone by CHOLMOD, every solve)
        if not symmetric or (self.method == "auto" and not self.krylov):
            # the pattern never changes: SuperLU's ordering is found on the first tangent and kept (OrderedLU)
            self.lu = OrderedLU(K) if self.lu is None else self.lu.refactor(K)
            self.prepared = self.lu
        else:
            self.prepared = PreparedSolver(K, self.method, self.dim, self._near_null(constrained), 1e-12)
        self.factorizations += 1
        return rhs

    def precondition(self, tangent: np.ndarray, constrained: np.ndarray) -> None:
        """Set up the AMG V-cycle of a symmetric positive definite tangent, for the GMRES solves."""
        K, _ = self._assemble(tangent, True, constrained, np.zeros(constrained.size), None)
        self.cycle = SAPreconditioner(K, self._near_null(constrained))
        self.cycle_K = K
        self.factorizations += 1

    def rhs(self, r: np.ndarray) -> np.ndarray:
        """Right-hand side of a later solve with the kept factor (no prescribed increment)."""
        return np.where(self.constrained, 0.0, r)

    def _checked(self, x, what):
        if not np.all(np.isfinite(x)):
            msg = f"the {what} solve of the tangent system gave NaN or infinite movements"
            raise SingularSystemError(msg)
        return x

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``dU`` for a right-hand side from :meth:`factor` or :meth:`rhs`.

        Raises
        ------
        SingularSystemError
            When the solve gives NaN or infinite movements.
        """
        if self.prepared is None:
            n = rhs.size
            M = LinearOperator((n, n), matvec=lambda v: self.cycle.apply(np.asarray(v, float).ravel(), np.empty(n)))
            count = [0]

            def tick(_):
                count[0] += 1

            x, info = gmres(self.K, rhs, M=M, rtol=1e-8, atol=0.0, restart=60, maxiter=3, callback=tick,
                            callback_type="pr_norm")
            self.last_iterations = count[0]
            if info != 0:  # GMRES did not reach its tolerance: factor this one
                self.prepared = PreparedSolver(self.K, "superlu", self.dim, None, 1e-12)
                self.factorizations += 1
                self.last_iterations = 10**6
                return self._checked(self.prepared.solve(rhs)[0], "SuperLU")
            return self._checked(x, "GMRES")
        self.last_iterations = 0
        x, _ = self.prepared.solve(rhs)
        return self._checked(x, self.prepared.method)

    def solve_preconditioner(self, rhs: np.ndarray) -> np.ndarray:
        """``dU`` of the preconditioning tangent itself (CG with its V-cycle), prescribed DOFs held."""
        x, its, _ = pcg(self.cycle_K, rhs, self.cycle.apply, 1e-10, maxiter=500)
        self.last_iterations = its
        return self._checked(x, "CG")
