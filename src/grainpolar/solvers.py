"""Linear solver back ends for symmetric positive definite stiffness systems.

A registry maps names to back ends; ``"auto"`` picks one by size and
dimension and says why (logged at INFO level).

* ``cholmod`` -- sparse direct Cholesky (CHOLMOD through cholespy).
* ``amg`` -- conjugate gradients preconditioned by PyAMG smoothed aggregation,
  with the rigid-body modes as near-null space.
* ``superlu`` -- scipy's SuperLU (what most users write; a reference).
* ``pardiso`` -- MKL PARDISO in SPD mode through pypardiso (optional extra).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp

from .errors import ParameterError, SingularSystemError

__all__ = ["SolveInfo", "solve", "register_solver", "available_solvers", "choose_solver"]

log = logging.getLogger(__name__)


@dataclass
class SolveInfo:
    """What a solve did: back end, reason for the choice, time [s], iterations."""

    method: str
    reason: str = ""
    seconds: float = 0.0
    iterations: int | None = None
    extra: dict = field(default_factory=dict)


_SOLVERS: dict[str, Callable] = {}


def register_solver(name: str):
    """Decorator registering ``fn(K, f, near_null, rtol) -> (x, iterations)`` as a back end."""

    def deco(fn):
        _SOLVERS[name] = fn
        return fn

    return deco


def available_solvers() -> list[str]:
    """Back-end names that can run here (optional ones only when importable)."""
    names = []
    for name in _SOLVERS:
        if name == "pardiso":
            try:
                import pypardiso  # noqa: F401
            except ImportError:
                continue
        names.append(name)
    return names


@register_solver("cholmod")
def _cholmod(K, f, near_null, rtol):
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
    b = np.ascontiguousarray(f, dtype=np.float64)
    x = np.zeros_like(b)
    solver.solve(b, x)
    return x, None


@register_solver("superlu")
def _superlu(K, f, near_null, rtol):
    from scipy.sparse.linalg import splu

    try:
        lu = splu(sp.csc_matrix(K))
    except RuntimeError as exc:
        msg = f"SuperLU: the stiffness matrix is singular ({exc})"
        raise SingularSystemError(msg) from exc
    return lu.solve(f), None


@register_solver("amg")
def _amg(K, f, near_null, rtol):
    import pyamg

    ml = pyamg.smoothed_aggregation_solver(
        K,
        B=near_null,
        symmetry="hermitian",
        max_coarse=1000,
    )
    residuals: list[float] = []
    x = ml.solve(f, tol=rtol, accel="cg", maxiter=2000, residuals=residuals)
    return x, len(residuals) - 1


@register_solver("pardiso")
def _pardiso(K, f, near_null, rtol):
    try:
        import pypardiso
    except ImportError as exc:
        msg = "solver 'pardiso' needs the optional extra: pip install 'grainpolar[pardiso]'"
        raise ParameterError(msg) from exc
    solver = pypardiso.PyPardisoSolver(mtype=2)  # real symmetric positive definite
    U = sp.triu(K, format="csr")
    U.sort_indices()
    x = solver.solve(U, f)
    solver.free_memory(everything=True)
    return x, None


def choose_solver(n_dofs: int, dim: int) -> tuple[str, str]:
    """Pick a back end by size: returns ``(name, reason)``.

    Direct Cholesky wins for small and medium systems; its fill grows fast in
    3D, where multigrid takes over earlier.
    """
    limit = 400_000 if dim == 2 else 60_000
    if n_dofs <= limit:
        return "cholmod", f"{n_dofs} DOFs <= {limit}: sparse direct Cholesky"
    return "amg", f"{n_dofs} DOFs > {limit} ({dim}D): AMG-preconditioned CG scales better"


def solve(K, f, method: str = "auto", dim: int = 2, near_null=None, rtol: float = 1e-10):
    """Solve ``K x = f`` for a symmetric positive definite sparse K.

    Parameters
    ----------
    K : scipy sparse matrix, shape (n, n)
        CSR or BSR (BSR with the DOF block size helps AMG).
    f : ndarray, shape (n,)
    method : str
        A registered back end or ``"auto"``.
    dim : int
        Spatial dimension, used by ``"auto"``.
    near_null : ndarray, shape (n, m), optional
        Rigid-body modes for AMG.
    rtol : float
        Relative residual target of iterative back ends.

    Returns
    -------
    x : ndarray, shape (n,)
    info : SolveInfo
    """
    if method == "auto":
        method, reason = choose_solver(K.shape[0], dim)
    else:
        reason = "asked for"
    if method not in _SOLVERS:
        msg = f"unknown solver {method!r}; expected one of {['auto'] + list(_SOLVERS)}"
        raise ParameterError(msg)
    log.info("solver %s (%s)", method, reason)
    t0 = time.perf_counter()
    Kin = K if method == "amg" else K.tocsr()
    x, its = _SOLVERS[method](Kin, np.asarray(f, dtype=float), near_null, rtol)
    info = SolveInfo(method=method, reason=reason, seconds=time.perf_counter() - t0, iterations=its)
    return x, info
