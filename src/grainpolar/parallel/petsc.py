"""CG with PETSc's GAMG on a block stiffness matrix, the rigid-body modes as near-null space.

One code for the serial back end ``solver = "petsc"`` (``COMM_SELF``) and the
distributed DEM (:mod:`.dem`).  With the rigid-body modes and point-block
Jacobi smoothing GAMG needs 44 CG iterations on 3000 random disks (62 with
the translations only, 154 with its default smoother).  PETSc's own
options (``-ksp_monitor``, ``-pc_gamg_threshold 0.02``, ...) come from the
``PETSC_OPTIONS`` environment variable and override these defaults.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import SingularSystemError
from .mpi import petsc

__all__ = ["GamgSolver", "block_matrix", "near_null_space"]

#: CG iterations before a solve is called failed.
MAX_ITERATIONS = 2000

#: Options set unless ``PETSC_OPTIONS`` gives them.  GAMG's default smoother,
#: Chebyshev with point Jacobi, stalls on the coupling of a particle's
#: movement and rotation; point-block Jacobi (the particle's 3x3 or 6x6 block
#: inverted) does not.  Measured on random packings, rtol 1e-10: 3000 disks
#: 154 -> 44 CG iterations, 2000 spheres 734 -> 63 (SOR: 24 and 97, but SOR
#: is rank-local, so it changes with the partition).
DEFAULT_OPTIONS = {"mg_levels_pc_type": "pbjacobi"}


def block_matrix(indptr, indices, data, n_rows: int, n_total: int, comm=None):
    """A PETSc AIJ matrix with the DOF block size from this rank's block rows.

    AIJ with a block size, not BAIJ: GAMG builds its graph only from AIJ (PETSc
    3.18: "No method creategraph for Mat of type seqbaij"); the block size
    tells GAMG which DOFs belong to one particle.

    Parameters
    ----------
    indptr : ndarray of int, shape (n_rows + 1,)
        Block-row pointers of the rank's rows.
    indices : ndarray of int, shape (nnzb,)
        Global block columns (sorted within each row is fastest).
    data : ndarray, shape (nnzb, b, b)
        The blocks, row-major.
    n_rows, n_total : int
        Block rows of this rank and of the whole matrix.
    comm : mpi4py or PETSc communicator, optional
        Default ``PETSc.COMM_SELF`` (a serial matrix).

    Returns
    -------
    petsc4py.PETSc.Mat
    """
    PETSc = petsc()
    comm = PETSc.COMM_SELF if comm is None else comm
    b = data.shape[1]
    rows = sp.bsr_matrix((data, indices, indptr), shape=(n_rows * b, n_total * b)).tocsr()
    rows.sort_indices()  # a check only when the block columns increase (PETSc wants them sorted)
    A = PETSc.Mat().createAIJ(
        size=((n_rows * b, n_total * b), (n_rows * b, n_total * b)),
        bsize=b,
        csr=(rows.indptr.astype(PETSc.IntType, copy=False), rows.indices.astype(PETSc.IntType, copy=False),
             rows.data.astype(PETSc.ScalarType, copy=False)),
        comm=comm,
    )
    A.assemble()
    return A


def near_null_space(A, modes: np.ndarray):
    """Orthonormalized rigid-body modes as ``A``'s near-null space.

    Parameters
    ----------
    A : petsc4py.PETSc.Mat
    modes : ndarray, shape (n_local, m)
        This rank's rows of the modes (zero at prescribed DOFs).
    """
    PETSc = petsc()
    vecs = []
    for k in range(modes.shape[1]):
        v = A.createVecRight()
        v.setArray(np.ascontiguousarray(modes[:, k]))
        for w in vecs:  # modified Gram-Schmidt: PETSc asks for orthonormal vectors
            v.axpy(-v.dot(w), w)
        norm = v.norm()
        if norm > 0:
            v.scale(1.0 / norm)
            vecs.append(v)
    A.setNearNullSpace(PETSc.NullSpace().create(vectors=vecs, comm=A.getComm()))


class GamgSolver:
    """CG preconditioned by GAMG for an SPD block matrix, set up once.

    Parameters
    ----------
    A : petsc4py.PETSc.Mat
        With its near-null space set (:func:`near_null_space`).
    rtol : float
        Target of ``|b - A x| / |b|`` (the true residual, not the preconditioned one).
    """

    def __init__(self, A, rtol: float):
        PETSc = petsc()
        self.A = A
        ksp = PETSc.KSP().create(comm=A.getComm())
        ksp.setOperators(A)
        ksp.setType("cg")
        ksp.getPC().setType("gamg")
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        ksp.setTolerances(rtol=rtol, atol=0.0, max_it=MAX_ITERATIONS)
        opts = PETSc.Options()
        for name, value in DEFAULT_OPTIONS.items():
            if not opts.hasName(name):
                opts[name] = value
        ksp.setFromOptions()
        try:
            ksp.setUp()
        except PETSc.Error as exc:  # a zero or singular diagonal block: a particle no spring holds
            msg = (f"PETSc could not set up GAMG ({' '.join(str(exc).split())}): a particle's diagonal block is "
                   "singular (a mechanism); a serial run names it")
            raise SingularSystemError(msg) from exc
        self.ksp = ksp

    def solve(self, b):
        """``x`` with ``A x = b`` (PETSc vectors); returns ``(x, iterations)``.

        Raises
        ------
        SingularSystemError
            CG diverged or ran out of iterations: a mechanism, or a cluster or
            rigid motion the supports do not hold.
        """
        x = self.A.createVecLeft()
        self.ksp.solve(b, x)
        reason = self.ksp.getConvergedReason()
        its = int(self.ksp.getIterationNumber())
        if reason <= 0:
            msg = (f"PETSc CG with GAMG did not converge (reason {reason}, {its} iterations, residual "
                   f"{self.ksp.getResidualNorm():.2e}): the stiffness is singular or nearly so (a mechanism, or a "
                   "cluster or rigid motion the supports do not hold); a serial run names the cause")
            raise SingularSystemError(msg)
        return x, its
