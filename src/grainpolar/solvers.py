"""Linear solver back ends for symmetric positive definite stiffness systems.

A registry maps names to back ends; ``"auto"`` picks one by size and
dimension and says why (logged at INFO level).

* ``cholmod`` -- sparse direct Cholesky (CHOLMOD through cholespy).
* ``amg`` -- conjugate gradients preconditioned by PyAMG smoothed aggregation,
  with the rigid-body modes as near-null space.
* ``superlu`` -- scipy's SuperLU (what most users write; a reference).
* ``pardiso`` -- MKL PARDISO in SPD mode through pypardiso (optional extra).
* ``petsc`` -- CG with PETSc's GAMG and the rigid-body modes (optional extra
  ``mpi``; the same solver the distributed DEM uses, here on one process).
"""

from __future__ import annotations

import logging
import os
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp

from .errors import ParameterError, SingularSystemError

# MKL's OpenMP threads (PARDISO, through pypardiso) spin for 200 ms after each call by default, taking the second
# core from numpy's own threaded work between the calls: the 1e4-disk footing on the updated geometry reached 0.125
# of its stage in 215.7 s, and in 165.2 s with the threads put to sleep at once (this default).  A default only:
# set before MKL loads (pypardiso is imported lazily), and a value the user exported wins.
os.environ.setdefault("KMP_BLOCKTIME", "0")

__all__ = ["SolveInfo", "PreparedSolver", "solve", "register_solver", "available_solvers", "choose_solver", "SAPreconditioner", "pcg", "tentative_prolongator", "cholmod_binding", "superlu_factor"]

log = logging.getLogger(__name__)


@dataclass
class SolveInfo:
    """What a solve did: back end, reason for the choice, time [s], iterations."""

    method: str
    reason: str = ""
    seconds: float = 0.0
    iterations: int | None = None
    extra: dict = field(default_factory=dict)


#: Relative residual target of the iterative back ends when a case or call gives none.  Measured
#: (benchmarks/rtol_accuracy.py, against CHOLMOD): 1e-8 leaves displacement, rotation and particle-stress
#: errors of at most 1e-8 of their largest value (2D 1e5 and deposited 2e4 disks, 3D 8788 spheres), a hundred
#: times below the DEM's agreement with YADE, in 18-21 % fewer CG iterations than 1e-10 (2D 1e5: 15 against 19).
DEFAULT_RTOL = 1e-8

_SOLVERS: dict[str, Callable] = {}


def register_solver(name: str):
    """Decorator registering a back end ``fn(K, near_null, rtol) -> apply``.

    ``fn`` does the setup (factorization, AMG hierarchy) once; ``apply(f)``
    returns ``(x, iterations)`` for one right-hand side and can be called again.
    """

    def deco(fn):
        _SOLVERS[name] = fn
        return fn

    return deco


def available_solvers() -> list[str]:
    """Back-end names that can run here (optional ones only when importable)."""
    names = []
    for name in _SOLVERS:
        module = {"pardiso": "pypardiso", "petsc": "petsc4py"}.get(name)
        if module is not None:
            try:
                __import__(module)
            except ImportError:
                continue
        names.append(name)
    return names


def cholmod_binding() -> str:
    """The CHOLMOD binding the ``cholmod`` back end uses here: ``"scikit-sparse"`` or ``"cholespy"``.

    cholespy (a required dependency, with wheels) builds CHOLMOD simplicial only
    (its source sets ``supernodal = CHOLMOD_SIMPLICIAL``; it bundles the reference
    BLAS, which a simplicial factorization does not call): 2D 1e5 disks (3e5 DOFs)
    16.2 CPU-s.  scikit-sparse's CHOLMOD chooses supernodal for such matrices and
    calls the system's BLAS: 7.1 CPU-s on the same matrix (scikit-sparse's own
    simplicial mode: 22 CPU-s).  scikit-sparse has no wheels (it builds against
    the system's SuiteSparse headers: 0.4.16 with Debian 12's libsuitesparse-dev
    5.12, 0.5 needs SuiteSparse 7), so it is used when importable.
    """
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        return "cholespy"
    return "scikit-sparse"


@register_solver("cholmod")
def _cholmod(K, near_null, rtol):
    if cholmod_binding() == "scikit-sparse":
        return _cholmod_sksparse(K)
    import cholespy

    L = sp.tril(K, format="coo")  # CHOLMOD reads the lower triangle
    try:
        solver = cholespy.CholeskySolverD(
            K.shape[0],
            L.row.astype(np.int32),
            L.col.astype(np.int32),
            np.ascontiguousarray(L.data, dtype=np.float64),
            cholespy.MatrixType.COO,
        )
    except ValueError as exc:
        msg = "CHOLMOD found the stiffness matrix not positive definite (a free rigid motion or a mechanism)"
        raise SingularSystemError(msg) from exc

    def apply(f):
        b = np.ascontiguousarray(f, dtype=np.float64)
        x = np.zeros_like(b)
        solver.solve(b, x)
        return x, None

    return apply


def _cholmod_sksparse(K):
    """Supernodal CHOLMOD through scikit-sparse (see :func:`cholmod_binding`)."""
    import warnings

    from sksparse.cholmod import CholmodNotPositiveDefiniteError, cholesky

    A = sp.csc_matrix(K, dtype=np.float64)
    A.sort_indices()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=UserWarning)  # CHOLMOD's warnings (e.g. not PD) as errors
            factor = cholesky(A)
    except (CholmodNotPositiveDefiniteError, UserWarning) as exc:
        msg = "CHOLMOD found the stiffness matrix not positive definite (a free rigid motion or a mechanism)"
        raise SingularSystemError(msg) from exc

    def apply(f):
        return factor(np.asarray(f, dtype=np.float64)), None

    return apply


def superlu_factor(A, permc_spec: str = "MMD_AT_PLUS_A"):
    """SuperLU of a CSC matrix of the contact graph (``scipy.sparse.linalg.splu``), its options chosen here.

    The contact graph's matrices are structurally symmetric (and the stepping's tangents nearly
    symmetric in value): minimum degree on A^T + A fills in a third less than the default COLAMD and
    factors twice as fast (3e4 DOFs: 0.49 s against 0.91 s), and SuperLU's symmetric mode (diagonal
    pivots unless one is below 1 % of its column) halves it again (a 390-disk footing's tangents:
    19 -> 10 ms).  ``permc_spec="NATURAL"`` for a matrix already in such an order
    (:class:`grainpolar.stepping.system.OrderedLU`).

    Raises
    ------
    SingularSystemError
        When SuperLU finds the matrix singular.
    """
    from scipy.sparse.linalg import splu

    try:
        return splu(A, permc_spec=permc_spec, diag_pivot_thresh=0.01, options={"SymmetricMode": True})
    except RuntimeError as exc:
        msg = f"SuperLU: the stiffness matrix is singular ({exc})"
        raise SingularSystemError(msg) from exc


@register_solver("superlu")
def _superlu(K, near_null, rtol):
    lu = superlu_factor(sp.csc_matrix(K))
    return lambda f: (lu.solve(f), None)


def tentative_prolongator(A, B, tol: float = 1e-10):
    """Standard aggregation on the block (particle) graph of A and the tentative prolongator fitting B.

    PyAMG's kernels (``amg_core.standard_aggregation`` on A's block pattern,
    ``amg_core.fit_candidates``), with the BSR prolongator built directly: each
    particle lies in one aggregate at most, so T has A's block rows with one block
    each (PyAMG's :func:`~pyamg.aggregation.fit_candidates` builds its transpose
    and transposes it, and aggregates on a CSR copy of the block graph: 0.5 s at
    1e6 disks).  Equal to ``fit_candidates(standard_aggregation(C)[0], B)`` with
    C the block graph.

    Parameters
    ----------
    A : scipy.sparse.bsr_matrix, shape (N b, N b)
        Square blocks (b, b); only its block pattern is used.
    B : ndarray, shape (N b, m)
        Near-null-space vectors.
    tol : float
        Columns of an aggregate's candidates below ``tol`` are dropped (PyAMG's default).

    Returns
    -------
    T : scipy.sparse.bsr_matrix, shape (N b, n_agg m), blocks (b, m)
        Orthonormal columns on each aggregate; zero rows at unaggregated particles.
    B_coarse : ndarray, shape (n_agg m, m)
        The candidates on the coarse level (the R of the aggregates' QR factors).
    """
    from pyamg import amg_core

    b = A.blocksize[0]
    n = A.shape[0] // b
    m = B.shape[1]
    itype = A.indptr.dtype
    agg = np.empty(n, dtype=itype)
    cpts = np.empty(n, dtype=itype)
    nagg = int(amg_core.standard_aggregation(n, A.indptr, A.indices, agg, cpts))
    rows = np.flatnonzero(agg >= 0)
    agg_rows = agg[rows]
    order = np.argsort(agg_rows, kind="stable")  # rows by aggregate: the aggregation's CSC
    colptr = np.zeros(nagg + 1, dtype=itype)
    np.cumsum(np.bincount(agg_rows, minlength=nagg), out=colptr[1:])
    B = np.ascontiguousarray(B, dtype=np.float64)
    Qx = np.empty((rows.size, b, m))
    R = np.empty((max(nagg, 1), m, m))
    amg_core.fit_candidates(n, nagg, b, m, colptr, rows[order].astype(itype), Qx.ravel(), B.ravel(), R.ravel(), tol)
    data = np.empty_like(Qx)
    data[order] = Qx  # back to row order
    indptr = np.zeros(n + 1, dtype=itype)
    np.cumsum(agg >= 0, out=indptr[1:])
    T = sp.bsr_matrix((data, agg_rows, indptr), shape=(n * b, max(nagg, 1) * m))
    return T, R[:nagg].reshape(-1, m)


class SAPreconditioner:
    """Smoothed-aggregation AMG V-cycle for block-structured SPD matrices.

    The hierarchy is built with PyAMG's aggregation kernels (standard
    aggregation on the block graph, ``fit_candidates`` with the rigid-body
    modes as near-null space) but the Galerkin products in BSR on every core
    (:func:`grainpolar.block_sparse.bsr_matmul`; scipy's ``bsr_matmat`` is one
    core's: 2D 1e6 setup 3.7 -> 3.0 s, 3D 1e5 2.5 -> 1.6 s):
    :func:`pyamg.smoothed_aggregation_solver` spends 60 % of its setup
    in pure-Python parts here (scipy's BSR ``sum_duplicates`` loop, a block
    pseudo-inverse by SVD, a dense pseudo-inverse of the coarsest level).
    The cycle runs in float32 (half the memory traffic; the Krylov method
    outside stays float64) on the levels' blocks as they are, with the
    compiled kernels of :mod:`grainpolar.block_sparse` on every core: a
    forward block Gauss-Seidel sweep, the coarse-grid correction, a backward
    sweep, so the V-cycle is symmetric.  (pyamg's Gauss-Seidel on scalar CSR
    copies took 4x longer a sweep at 2D 1e6 and held the GIL on one core.)

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix
        SPD, square blocks (b, b) with b the DOFs per node.
    near_null : ndarray, shape (n, m)
        Near-null-space vectors (rigid-body modes, zero at prescribed DOFs).
    coarse_dofs : int, optional
        Stop coarsening at this many unknowns; the coarsest level is solved
        directly (dense Cholesky up to 3000 unknowns, else sparse LU).  Default
        25000 for 3 DOFs a node (2D: a coarse 2D graph factors cheaply, 22440
        unknowns in 0.7 s, and one level fewer saves iterations: 17 instead of
        27 at 3e6 unknowns), 1500 for 6 (3D: coarse operators are dense, sparse
        LU of 17496 unknowns took 3.5 s).
    omega : float
        Jacobi prolongation-smoothing weight, with the local (Gershgorin) row
        weights ``1 / sum_j |a_ij|`` (no spectral-radius estimate needed).
        Measured CG iterations to 1e-8 (2D 3e5 / 3D 5.9e5 unknowns): 4/3: 19 / -,
        1.6: 17 / 17, 1.8: 16 / 15, 2.0: 15 / 14, 2.2: 15 / 13; on random
        jammed packings with k_n over 3 decades unchanged from 1.6 to 2.2.
    dtype : numpy dtype
        Precision of the cycle.
    """

    def __init__(self, K, near_null, coarse_dofs: int | None = None, omega: float = 2.0, dtype=np.float32):
        b = K.blocksize[0]
        if coarse_dofs is None:
            coarse_dofs = 25000 if b <= 3 else 1500
        A = K
        B = np.asarray(near_null, dtype=np.float64)
        from .block_sparse import abs_row_sums, bsr_matmul, get_num_threads, smooth_prolongator

        self.dtype = np.dtype(dtype)
        self._threads = get_num_threads()  # here, on the calling thread: it starts numba's (see BlockMatrix)
        self.sizes = [A.shape[0]]
        self.nnz = [A.nnz]
        pending = []  # per level: the cycle's float32 copies of (A, P) and A's diagonal-block inverses, being made
        # on a second thread beside the next level's products and the coarse factor (scipy's sparse kernels
        # and numpy's copies release the GIL)
        with ThreadPoolExecutor(max_workers=1) as pool:
            while A.shape[0] > coarse_dofs and len(pending) < 12:
                T, B_next = tentative_prolongator(A, B)
                if T.shape[1] >= A.shape[0]:  # no coarsening
                    break
                # P = (I - omega D^-1 A) T with D the Gershgorin row weights
                rowsum = abs_row_sums(A)  # no |A| copy of the blocks (0.5 GB at 2D 1e6)
                w = np.divide(omega, rowsum, out=np.zeros_like(rowsum), where=rowsum > 0)
                P = bsr_matmul(A, T, self._threads)  # sorted rows: the products below run 1.5x faster (measured)
                if not smooth_prolongator(P, w, T):  # in place; a node without its diagonal block: the general way
                    AT = bsr_matmul(A, T, self._threads)
                    AT.data *= np.repeat(w.reshape(-1, A.blocksize[0]), np.diff(AT.indptr), axis=0)[:, :, None]
                    P = T - AT
                    del AT
                    P.sort_indices()
                del T
                AP = bsr_matmul(A, P, self._threads)
                Ac = bsr_matmul(P, AP, self._threads, transpose_a=True)  # P^T A P, no P^T formed
                del AP
                P_cycle = pool.submit(self._blocks, P)
                pending.append((pool.submit(self._smoothed, A), P_cycle))
                A, B = Ac, B_next
                self.sizes.append(A.shape[0])
                self.nnz.append(A.nnz)
            pending.append((None, None))
            self._coarse = self._factor(A)
            # per level (A, A's diagonal-block inverses, P) for the kernels; the coarsest is factored
            self.levels = [(None, None, None) if a is None else (*a.result(), q.result()) for a, q in pending]
        # per level: right-hand side, solution, residual, a sweep's start values
        self.work = [tuple(np.empty(n, self.dtype) for _ in range(4)) for n in self.sizes]
        # per level with a prolongation: the chunks' partial sums of the restriction P^T r
        self._parts = [None if P is None else np.empty((P.chunks, P.shape[1]), self.dtype) for _, _, P in self.levels]

    @property
    def operator_complexity(self) -> float:
        return float(sum(self.nnz)) / self.nnz[0]

    def _blocks(self, M):
        from .block_sparse import BlockMatrix

        return BlockMatrix(M, self.dtype, threads=self._threads)  # made on the setup's second thread

    def _smoothed(self, A):
        """A level's matrix for the cycle and the inverses of its diagonal blocks (the block smoother's)."""
        from .block_sparse import block_diagonal_inverse

        M = self._blocks(A)
        return M, block_diagonal_inverse(M, self.dtype)

    def _factor(self, A):
        """Direct solver of the coarsest level: dense Cholesky when small, else sparse LU.

        Aggregates whose near-null vectors are rank deficient (e.g. at fully
        prescribed particles) leave zero rows on the coarse level: those
        unknowns are decoupled (unit diagonal); a coarse matrix that is still
        singular gets a pseudo-inverse (dense) or a tiny diagonal shift (sparse).
        """
        import scipy.linalg as sl
        from scipy.sparse.linalg import splu

        n = A.shape[0]
        if n == 0:
            return lambda r: r
        A = sp.csr_matrix(A, dtype=np.float64)
        d = A.diagonal()
        empty = ~(d > 0)
        if empty.any():
            A = A + sp.diags(empty.astype(np.float64) * (np.abs(d).max() if d.size and np.abs(d).max() > 0 else 1.0))
        if n <= 3000:
            M = A.toarray()
            try:
                c = sl.cho_factor(M)
                return lambda r: sl.cho_solve(c, r)
            except np.linalg.LinAlgError:
                Minv = sl.pinvh(M)
                return lambda r: Minv @ r
        # a symmetric ordering: 3x fewer nonzeros in L + U than COLAMD here (22440 unknowns: 0.8 s vs 2.5 s)
        opts = {"permc_spec": "MMD_AT_PLUS_A", "options": {"SymmetricMode": True}}
        try:
            lu = splu(A.tocsc(), **opts)
        except RuntimeError:
            shift = 1e-12 * float(np.abs(A.diagonal()).max())
            lu = splu((A + sp.identity(n) * shift).tocsc(), **opts)
        return lambda r: lu.solve(r)

    def _cycle(self, k: int, b: np.ndarray, x: np.ndarray) -> None:
        """x = V-cycle(b) on level k (x overwritten)."""
        A, dinv, P = self.levels[k]
        if P is None:
            x[:] = self._coarse(b.astype(np.float64))
            return
        r, scratch = self.work[k][2], self.work[k][3]
        bc, xc = self.work[k + 1][:2]
        x[:] = 0.0
        A.gauss_seidel(dinv, x, b, True, scratch)
        A.residual(x, b, r)
        P.restrict(r, bc, self._parts[k])
        self._cycle(k + 1, bc, xc)
        P.prolong_add(xc, x)
        A.gauss_seidel(dinv, x, b, False, scratch)

    def apply(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out = M^-1 r`` (one V-cycle), float64 in and out."""
        b, x = self.work[0][:2]
        b[:] = r
        self._cycle(0, b, x)
        out[:] = x
        return out


def pcg(K, f, M, rtol: float, maxiter: int = 1000):
    """Preconditioned conjugate gradients (flexible: Polak-Ribiere beta, for a float32 M).

    Stops when ``|f - K x| <= rtol |f|`` (the recursive residual).

    Returns
    -------
    x : ndarray
    iterations : int
    relres : float
    """
    from .block_sparse import cg_direction, cg_dots, cg_step  # fused passes: 12 -> 6 vector sweeps an iteration

    n = f.shape[0]
    x = np.zeros(n)
    nf = float(np.linalg.norm(f))
    if nf == 0.0:
        return x, 0, 0.0
    r = np.array(f, dtype=np.float64)
    z = np.empty(n)
    M(r, z)
    p = z.copy()
    z_old = np.empty(n)
    rz = float(r @ z)
    its = 0
    relres = 1.0
    while its < maxiter:
        q = K @ p
        alpha = rz / float(p @ q)
        relres = float(np.sqrt(cg_step(x, r, p, q, alpha))) / nf
        its += 1
        if relres <= rtol or not np.isfinite(relres):
            break
        z, z_old = z_old, z  # the last z kept, its buffer reused
        M(r, z)
        rz_new, r_z_old = cg_dots(r, z, z_old)
        beta = (rz_new - r_z_old) / rz
        rz = rz_new
        cg_direction(p, z, beta)
    return x, its, relres


def _translations(K) -> np.ndarray:
    """The translation of each DOF component of a block (the near-null space when none is given)."""
    b = K.blocksize[0] if K.format == "bsr" else 1
    return np.kron(np.ones((K.shape[0] // b, 1)), np.eye(b))


@register_solver("amg")
def _amg(K, near_null, rtol):
    if near_null is None:
        near_null = _translations(K)
    if K.format != "bsr":
        K = K.tobsr()
    M = SAPreconditioner(K, near_null)  # the hierarchy, kept for every right-hand side
    from .block_sparse import BlockMatrix

    K_blocks = BlockMatrix(K)  # CG's float64 product on every core (2D 1e6: 0.021 s against scipy's 0.050 s)

    def apply(f):
        x, its, relres = pcg(K_blocks, f, M.apply, rtol, maxiter=_AMG_MAXITER)
        if not relres <= rtol:
            log.warning("amg: CG stopped at relative residual %.2e after %d iterations (asked %.1e)", relres, its, rtol)
        return x, its

    return apply


_AMG_MAXITER = 1000


@register_solver("pardiso")
def _pardiso(K, near_null, rtol):
    try:
        import pypardiso
    except ImportError as exc:
        msg = "solver 'pardiso' needs the optional extra: pip install 'grainpolar[pardiso]'"
        raise ParameterError(msg) from exc
    solver = pypardiso.PyPardisoSolver(mtype=2)  # real symmetric positive definite
    U = sp.triu(K, format="csr")
    U.sort_indices()
    solver.factorize(U)

    def apply(f):
        return solver.solve(U, np.asarray(f, dtype=np.float64)), None  # the factor is reused for U

    weakref.finalize(apply, solver.free_memory, True)  # MKL's memory goes with the last reference
    return apply


@register_solver("petsc")
def _petsc(K, near_null, rtol):
    from .parallel.petsc import GamgSolver, block_matrix, near_null_space

    if K.format != "bsr":  # no block structure known (e.g. a reduced MFEM system): scalar rows
        K = K.tobsr(blocksize=(1, 1))
    b = K.blocksize[0]
    if near_null is None:
        near_null = _translations(K)
    if not K.has_sorted_indices:
        K.sort_indices()
    A = block_matrix(K.indptr, K.indices, K.data, K.shape[0] // b, K.shape[0] // b)
    near_null_space(A, near_null)
    solver = GamgSolver(A, rtol)

    def one(f):
        rhs = A.createVecLeft()
        rhs.setArray(np.ascontiguousarray(f, dtype=np.float64))
        x, its = solver.solve(rhs)
        return x.getArray().copy(), its

    def apply(f):
        if f.ndim == 1:
            return one(f)
        cols = [one(f[:, k]) for k in range(f.shape[1])]  # several right-hand sides, one after another
        return np.column_stack([c[0] for c in cols]), max(c[1] for c in cols)

    return apply


#: Largest system (unknowns) that "auto" sends to the direct solver, by dimension.
#: Measured on the benchmark packings (2 cores, loaded; times of the solve
#: alone, rtol 1e-10 for AMG):
#:
#: =====  =======  =======  ========  ========  ======
#: dim    DOFs     cholmod  pardiso   superlu   amg
#: =====  =======  =======  ========  ========  ======
#: 2D       912     4 ms    350 ms      4 ms    18 ms
#: 2D      2958    20 ms    400 ms     18 ms   300 ms
#: 2D      9027    60 ms    450 ms     99 ms    60 ms
#: 2D     29853   399 ms    605 ms    716 ms   116 ms
#: 2D    299880   17 s      1.7 s      17 s     1.3 s
#: 3D      1536    28 ms    378 ms     36 ms    13 ms
#: 3D      5184   327 ms    491 ms    455 ms    50 ms
#: 3D     17496   3.4 s     731 ms    5.0 s    269 ms
#: 3D     65856    53 s     2.7 s      --      736 ms
#: =====  =======  =======  ========  ========  ======
#:
#: PARDISO pays ~0.3 s a call (MKL start-up) and never won; it is the fallback
#: when AMG does not converge (when importable).
#:
#: Re-measured with supernodal CHOLMOD (scikit-sparse, :func:`cholmod_binding`) beside
#: cholespy's simplicial one (issue 16, item 4; median of 3 in one process, load
#: average 4-5.6 on 2 cores, so PARDISO's MKL threads wait: 1.0-2.1 s a call):
#:
#: =====  =======  ========  =============  ======
#: dim    DOFs     cholespy  scikit-sparse  amg
#: =====  =======  ========  =============  ======
#: 2D       912     8 ms       6 ms         48 ms
#: 2D      9027    84 ms      96 ms        177 ms
#: 2D     29853   896 ms     448 ms        279 ms
#: 2D     89838   4.2 s      1.0 s         648 ms
#: 3D      1536    37 ms      31 ms         31 ms
#: 3D      5184   789 ms     176 ms         50 ms
#: 3D     17496   9.3 s      1.0 s         246 ms
#: =====  =======  ========  =============  ======
#:
#: The supernodal factor is 2-9x faster above 1e4 DOFs, but AMG still wins there:
#: the crossovers stay where they were for both bindings.
#:
#: Those are solves in a process whose compiled AMG kernels are loaded.  A fresh
#: process (``grainpolar run``, what users time) pays about 0.45 s to import numba
#: and load the kernels on its first AMG solve, so there the direct solver wins up
#: to about 5e4 DOFs in 2D and 8e3 in 3D (whole ``grainpolar run``, fresh processes,
#: two runs each, AMG against CHOLMOD: 2D 29853 DOFs 1.60-1.75 / 1.31-1.38 s,
#: 2D 50820 DOFs 1.62-1.69 / 1.62-1.63 s, 3D 8232 DOFs 1.44-1.59 / 1.46-1.49 s;
#: the direct runs used 80 MB less).  These limits sit below those crossovers.
DIRECT_LIMIT = {2: 40_000, 3: 6_000}
#: The limits once numba's load is paid (:func:`grainpolar._numba_preload.loaded`: a large packing's
#: preload, or a compiled kernel already used, e.g. MFEM after the DEM): the in-process crossovers of the
#: table above (2D about 9000 DOFs, 3D below 1536).  With the fresh-process limits there, MFEM's 28812
#: nodal DOFs at 2D 1e6 went to CHOLMOD (0.72 s) instead of AMG (0.07-0.09 s): DEM / MFEM 12.7 -> 10.3.
DIRECT_LIMIT_WARM = {2: 12_000, 3: 1_200}


def choose_solver(n_dofs: int, dim: int, warm: bool | None = None) -> tuple[str, str]:
    """Pick a back end by size: returns ``(name, reason)``.

    Direct sparse Cholesky for small systems (exact, no setup to amortize);
    smoothed-aggregation AMG with the rigid-body modes and CG above the
    measured crossover (see :data:`DIRECT_LIMIT`), earlier in 3D where the
    factor fills in faster.

    Parameters
    ----------
    n_dofs, dim : int
    warm : bool, optional
        Whether the AMG kernels' one-time load is paid in this process
        (:data:`DIRECT_LIMIT_WARM`); default: :func:`grainpolar._numba_preload.loaded`.
    """
    if warm is None:
        from ._numba_preload import loaded

        warm = loaded()
    limits = DIRECT_LIMIT_WARM if warm else DIRECT_LIMIT
    limit = limits.get(dim, limits[3])
    if n_dofs <= limit:
        return "cholmod", f"{n_dofs} DOFs <= {limit} ({dim}D): sparse direct Cholesky is fastest (measured)"
    return "amg", (
        f"{n_dofs} DOFs > {limit} ({dim}D): smoothed-aggregation AMG + CG is fastest (measured: "
        + ("3e5 DOFs 1.3 s vs PARDISO 1.7 s, CHOLMOD 17 s" if dim == 2 else "6.6e4 DOFs 0.7 s vs PARDISO 2.7 s, CHOLMOD 53 s")
        + ")"
    )


def _fallback() -> str:
    return "pardiso" if "pardiso" in available_solvers() else "cholmod"


class PreparedSolver:
    """A back end set up for one matrix (factor or AMG hierarchy), for many right-hand sides.

    Parameters
    ----------
    K : scipy sparse matrix, shape (n, n)
        CSR or BSR (BSR with the DOF block size helps AMG), SPD.
    method : str
        A registered back end or ``"auto"`` (chosen by :func:`choose_solver`).
        With ``"auto"``, an AMG solve that misses ``rtol`` is redone by a direct
        solver (PARDISO when importable, else CHOLMOD), which is then kept.
    dim : int
        Spatial dimension, used by ``"auto"``.
    near_null : ndarray, shape (n, m), optional
        Rigid-body modes for AMG.
    rtol : float
        Relative residual target of iterative back ends.

    Attributes
    ----------
    method, reason : str
    setup_seconds : float
    """

    def __init__(self, K, method: str = "auto", dim: int = 2, near_null=None, rtol: float = DEFAULT_RTOL):
        self.auto = method == "auto"
        if self.auto:
            method, reason = choose_solver(K.shape[0], dim)
        else:
            reason = "asked for"
        if method not in _SOLVERS:
            msg = f"unknown solver {method!r}; expected one of {['auto'] + list(_SOLVERS)}"
            raise ParameterError(msg)
        log.info("solver %s (%s)", method, reason)
        t0 = time.perf_counter()
        if method in ("amg", "petsc"):
            b = 3 if dim == 2 else 6
            self.K = K if K.format == "bsr" or K.shape[0] % b else K.tobsr(blocksize=(b, b))
        else:
            self.K = K.tocsr()
        self._K_original, self.near_null, self.rtol = K, near_null, rtol
        self.method, self.reason = method, reason
        self._apply = _SOLVERS[method](self.K, near_null, rtol)
        self.setup_seconds = time.perf_counter() - t0
        self._first = True

    def solve(self, f) -> tuple[np.ndarray, SolveInfo]:
        """``x`` with ``K x = f``; the info's seconds include the setup on the first call."""
        t0 = time.perf_counter()
        f = np.asarray(f, dtype=float)
        x, its = self._apply(f)
        extra = {}  # relative_residual (auto AMG), setup_seconds (first solve: included in seconds)
        if self.auto and self.method == "amg":
            nf = float(np.linalg.norm(f)) or 1.0
            relres = float(np.linalg.norm(f - self.K @ x)) / nf
            extra["relative_residual"] = relres
            if not relres <= max(10.0 * self.rtol, 1e-14):
                alt = _fallback()
                self.reason += f"; AMG reached only {relres:.1e} > rtol {self.rtol:.0e}, redone with {alt}"
                log.warning("solver %s", self.reason)
                self.method = alt
                self.K = self._K_original.tocsr()
                self._apply = _SOLVERS[alt](self.K, self.near_null, self.rtol)
                x, its = self._apply(f)
        seconds = time.perf_counter() - t0 + (self.setup_seconds if self._first else 0.0)
        if self._first:
            extra["setup_seconds"] = self.setup_seconds
        self._first = False
        return x, SolveInfo(method=self.method, reason=self.reason, seconds=seconds, iterations=its, extra=extra)


def solve(K, f, method: str = "auto", dim: int = 2, near_null=None, rtol: float = DEFAULT_RTOL):
    """Solve ``K x = f`` for a symmetric positive definite sparse K.

    One :class:`PreparedSolver` used once; see it for the parameters.

    Returns
    -------
    x : ndarray, shape (n,)
    info : SolveInfo
    """
    return PreparedSolver(K, method, dim, near_null, rtol).solve(f)
