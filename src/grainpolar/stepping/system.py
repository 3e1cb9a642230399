"""The tangent system of one Newton iteration: assembly into the fixed pattern and the solve.

The block pattern of the contact graph is built once; each iteration writes
new values into it with the closed-form kernel of :mod:`grainpolar.assembly`.
That kernel stores block ``(j, i)`` as ``K_ij^T``, right for a symmetric
``K^c`` only; for a non-symmetric tangent (sliding, rolling on its limit)
the lower blocks come from a second pass with ``K^c`` transposed, since
``B_j^T K^c B_i = (B_i^T K^cT B_j)^T``.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, gmres

from ..assembly import BlockPattern, apply_dirichlet, assemble_contact_stiffness, block_pattern
from ..contacts import Contacts
from ..errors import ParameterError, SingularSystemError
from ..kinematics import rigid_body_modes
from ..solvers import PreparedSolver, SAPreconditioner, pcg, superlu_factor

log = logging.getLogger(__name__)

__all__ = ["assemble_tangent", "TangentSolver", "OrderedLU", "PardisoLU", "direct_factor", "KRYLOV_LIMIT"]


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


def _placed_values(K, arrange):
    """Where each stored value of the BSR ``K`` goes in ``arrange(K)`` (a scipy conversion of it).

    Returns that matrix's sorted pattern and the gather ``g`` with
    ``arranged.data == K.data.ravel()[g]``, for any later ``K`` of this structure.
    """
    marks = K.copy()
    marks.data = np.arange(1, K.data.size + 1, dtype=np.float64).reshape(K.data.shape)  # the values' own positions
    placed = arrange(marks)
    placed.sort_indices()
    return placed.indptr, placed.indices, placed.data.astype(np.int64) - 1


def _check_structure(lu, K) -> None:
    """Raise ValueError unless ``K`` has the block structure ``lu`` was set up on."""
    first = lu.structure
    if K.indptr is not first[0] and not (np.array_equal(K.indptr, first[0]) and np.array_equal(K.indices, first[1])):
        raise ValueError(f"{type(lu).__name__}.refactor: the tangent's block structure is not the first one's")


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
        # where each stored value of a BSR tangent goes in P A P^T (CSC)
        self.indptr, self.indices, self.gather = _placed_values(K, lambda m: sp.csc_matrix(m)[inv][:, inv].tocsc())

    def refactor(self, K) -> OrderedLU:
        """Factor a tangent of the same structure in the kept ordering."""
        _check_structure(self, K)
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


class PardisoLU:
    """MKL PARDISO LU of tangents on one fixed pattern: analysed once, refactored numerically.

    The first tangent is analysed (nested-dissection ordering, symbolic
    factorization; PARDISO's real non-symmetric mode, ``mtype=11``) and
    factored; later ones of the same block structure are only refactored
    (phase 22), their values gathered straight from the BSR data into the kept
    CSR pattern.  On the contact graph's tangents PARDISO's ordering fills in
    half as much as SuperLU's minimum degree, and its supernodal factorization
    uses both cores: 3e4 DOFs (1e4 disks) 0.05-0.08 s a refactorization and
    solve against SuperLU's 0.13 s; 3e5 DOFs (1e5 disks) 0.7-0.9 s against
    20 s (L + U 3.8e7 against 7.9e7 nonzeros).

    PARDISO's static pivoting perturbs tiny pivots instead of exchanging
    rows, and the floor stiffness of open and sliding contacts makes some
    tangents ill-conditioned, so a solve is refined (``x += K^-1 (f - K x)``,
    at most :attr:`REFINE` times) until its relative residual is below
    :attr:`TOLERANCE`.  A tangent whose solve stays above :attr:`RESIDUAL`
    (a particle about to fall: its only stiffness is the floor's) is factored
    by SuperLU with partial pivoting instead (:class:`OrderedLU`, its ordering
    kept too), which solves it as the SuperLU-only runs did or finds it
    singular; :attr:`fallbacks` counts them.

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix
        The first tangent; later ones must have its block structure.
    """

    method = "pardiso"
    #: Relative residual ``|K x - f| / |f|`` a solve is refined to.
    TOLERANCE = 1e-11
    #: Refinement steps at most.
    REFINE = 3
    #: Relative residual above which a refined solve hands its tangent to SuperLU.
    RESIDUAL = 1e-8

    def __init__(self, K):
        import weakref

        from pypardiso import PyPardisoSolver

        self.structure = (K.indptr, K.indices)
        indptr, indices, self.gather = _placed_values(K, sp.csr_matrix)
        self.A = sp.csr_matrix((np.empty(self.gather.size), indices, indptr), shape=K.shape)
        self.A.has_sorted_indices = True
        self.solver = PyPardisoSolver(mtype=11)
        self.solver.msglvl = 0
        # PARDISO's defaults for real non-symmetric matrices, and its conditional numerical reproducibility
        # on MKL's threads: without it two runs of a 2000-disk footing took 2188 and 2154 solves
        ip = self.solver.iparm
        ip[:] = 0
        ip[0] = 1  # these values, not the defaults
        ip[1] = 2  # nested dissection (METIS)
        ip[7] = 2  # at most two steps of iterative refinement where pivots were perturbed
        ip[9] = 13  # perturb pivots below 1e-13 |A|
        ip[10] = 1  # scaling and
        ip[12] = 1  # weighted matching, for the pivots on the diagonal
        ip[17] = -1  # report the factor's nonzeros
        ip[33] = max(1, int(self.solver.libmkl.MKL_Get_Max_Threads()))  # CNR mode on this many threads
        weakref.finalize(self, self.solver.free_memory, True)  # MKL's memory goes with the factor
        self.fallbacks = 0  # tangents handed to SuperLU
        self._superlu = None
        self._factor(K, 12)

    def _call(self, phase, b):
        self.solver.set_phase(phase)
        return self.solver._call_pardiso(self.A, b)

    def _factor(self, K, phase):
        self.K, self.on_superlu = K, False
        self.A.data[:] = K.data.ravel()[self.gather]
        try:
            self._call(phase, np.zeros(self.A.shape[0]))
        except Exception as exc:  # pypardiso.PyPardisoError: a zero pivot, no memory, ...
            msg = f"PARDISO could not factor the tangent ({exc})"
            raise SingularSystemError(msg) from exc

    def refactor(self, K) -> PardisoLU:
        """Factor a tangent of the same structure on the kept analysis."""
        _check_structure(self, K)
        self._factor(K, 22)
        return self

    def _residual(self, x, f):
        scale = float(np.linalg.norm(f))
        return float(np.linalg.norm(self.A @ x - f)) / scale if scale > 0 else float(np.linalg.norm(x) > 0)

    def _refined(self, f):
        x = self._call(33, f)
        res = self._residual(x, f)
        for _ in range(self.REFINE):
            if res <= self.TOLERANCE:
                break
            x += self._call(33, f - self.A @ x)
            res = self._residual(x, f)
        return x, res

    def solve(self, f):
        """``(x, None)`` with ``K x = f`` for the last factored tangent.

        Raises
        ------
        SingularSystemError
            When PARDISO's solve stays inaccurate and SuperLU finds the tangent singular.
        """
        f = np.ascontiguousarray(f, dtype=np.float64)
        if not self.on_superlu:
            x, res = self._refined(f)
            if res <= self.RESIDUAL:
                return x, None
            self.fallbacks += 1
            log.info("PARDISO's solve left a relative residual %.2e: this tangent goes to SuperLU", res)
            self._superlu = OrderedLU(self.K) if self._superlu is None else self._superlu.refactor(self.K)
            self.on_superlu = True
        return self._superlu.solve(f)


def _pardiso_usable() -> bool:
    try:
        from pypardiso import PyPardisoSolver
    except ImportError:
        return False
    return hasattr(PyPardisoSolver, "_call_pardiso") and hasattr(PyPardisoSolver, "set_phase")


#: Unknowns from which ``auto`` factors the tangents by PARDISO rather than SuperLU, by dimension.
#: Refactorization and solve of the same tangents, SuperLU (``OrderedLU``) / PARDISO (``PardisoLU``), two cores:
#: the 1e4-disk footing on the updated geometry with its watched pairs (3e4 DOFs, L + U 4.55e6): 0.21-0.24 /
#: 0.08-0.10 s, where SuperLU's factorizations were 72 % of the run; the 2000-disk one (6000 DOFs) 0.016-0.022 /
#: 0.009-0.011 s; a 1000-disk deposit's made non-symmetric (3000 DOFs) 0.007 / 0.004 s, a 300-disk one's (900
#: DOFs) 0.002 / 0.002 s (``benchmarks/tangent_lu.py``).  Below the 2D value SuperLU is kept: on a whole run the gain
#: is small (the 2000-disk footing 1.2 times), PARDISO's first use in a process costs 0.5 s, its answer depends on the
#: machine's thread count (its reproducible mode repeats a run only on as many threads), and its rounding took the
#: full strip footing (``grainpolar example strip-footing``, 13 986 DOFs) to a stall at its law's switch-on
#: (2.0e-4 after 320 solves) that SuperLU's path runs through.  3D fills in faster: random sphere packings,
#: 1200 DOFs 0.007 / 0.003 s, 3000 DOFs 0.039 / 0.010 s, 9000 DOFs 0.40 / 0.14 s, 48000 DOFs 38 / 1.9 s.
PARDISO_FROM = {2: 20_000, 3: 2_000}


def direct_factor(method: str, n_dofs: int, dim: int = 2) -> str:
    """The LU the tangents are factored by: ``"pardiso"`` or ``"superlu"``.

    ``auto``: PARDISO from :data:`PARDISO_FROM` unknowns (of a ``dim``-D
    packing) where pypardiso works, else SuperLU; ``pardiso`` or ``superlu``:
    that one.

    Raises
    ------
    ParameterError
        ``method="pardiso"`` without pypardiso.
    """
    if method == "superlu":
        return "superlu"
    usable = _pardiso_usable()
    if method == "pardiso":
        if not usable:
            raise ParameterError("solver 'pardiso' needs pypardiso: pip install pypardiso")
        return "pardiso"
    return "pardiso" if usable and n_dofs >= PARDISO_FROM[3 if dim == 3 else 2] else "superlu"


#: DOFs above which the non-symmetric solves go to GMRES by default.  Measured on lattice footings: at
#: 3e4 DOFs (1e4 disks) SuperLU (minimum degree on A^T + A) factors in 0.5 s and the switch-on step took
#: 10 s against GMRES's 61 s (20-60 iterations a solve even with the exact Hessian as preconditioner);
#: the crossover lies beyond where SuperLU's fill-in runs out of memory, so these are guesses.
KRYLOV_LIMIT = {2: 600_000, 3: 150_000}


class TangentSolver:
    """Solves ``K_t dU = r`` with prescribed increments on a fixed contact graph.

    Small systems are factored: non-symmetric tangents (sliding, rolling on
    its limit) by an LU (:func:`direct_factor`: from 20 000 unknowns in 2D and
    2000 in 3D PARDISO where pypardiso works, else SuperLU), symmetric ones by
    the chosen back end.  Large ones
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
        Back end for symmetric tangents (``cholmod``, ``amg``, ...);
        ``auto``: the LU, or with ``krylov`` the size's choice of
        :func:`grainpolar.solvers.choose_solver`; ``pardiso`` or
        ``superlu``: that LU for every tangent.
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
        self.lu = None  # the LU of the tangents, its ordering kept (PardisoLU or OrderedLU)
        self.direct = direct_factor(method, n_dofs, self.dim)
        self.last_iterations = 0
        self.fallbacks_before = 0  # of the LUs of the networks before a new_graph

    def new_graph(self, contacts: Contacts) -> None:
        """Solve on other pairs from now on (a grown network): the pattern, the LU's ordering and the V-cycle go."""
        self.fallbacks_before += getattr(self.lu, "fallbacks", 0)
        self.contacts = contacts
        self.pattern = block_pattern(contacts.i, contacts.j, self.pattern.n)
        self.prepared = self.cycle = self.cycle_K = self.K = self.lu = None

    @property
    def fallbacks(self) -> int:
        """SuperLU fallbacks of the LUs of this run (PARDISO's factorizations redone by SuperLU)."""
        return self.fallbacks_before + getattr(self.lu, "fallbacks", 0)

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
        # "auto" below the Krylov size: an LU for every tangent (PARDISO, else SuperLU).  The floor stiffness of
        # the open and sliding contacts makes even the symmetric ones too ill-conditioned for AMG + CG to reach
        # 1e-12 (measured at 1.5e4 DOFs: 7e-10 to 1e-8, then redone by CHOLMOD, every solve)
        if not symmetric or self.method in ("pardiso", "superlu") or (self.method == "auto" and not self.krylov):
            # the pattern never changes: the ordering is found on the first tangent and kept
            if self.lu is None:
                self.lu = PardisoLU(K) if self.direct == "pardiso" else OrderedLU(K)
            else:
                self.lu.refactor(K)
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
