"""MPI and PETSc on demand: the launch's size, the imports, errors every rank agrees on."""

from __future__ import annotations

import os

from ..errors import GrainpolarError, ParameterError

__all__ = ["INSTALL_HINT", "RankError", "agree", "comm_world", "launched_rank", "launched_size", "on_root", "petsc"]

#: What to do when mpi4py or petsc4py is missing.
INSTALL_HINT = (
    "install the optional extra: pip install 'grainpolar[mpi]' (petsc4py builds PETSc from source, "
    "about 35 minutes), or build petsc4py against Debian's PETSc with scripts/install_mpi.sh "
    "(about 8 minutes); see docs/cluster.md"
)

#: Environment variables by which MPI launchers tell a process the size of its job
#: (Open MPI; MPICH's Hydra, Intel MPI and Slurm's PMI-2; MVAPICH2).
_SIZE_VARIABLES = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MV2_COMM_WORLD_SIZE")
_RANK_VARIABLES = ("OMPI_COMM_WORLD_RANK", "PMI_RANK", "MV2_COMM_WORLD_RANK")


def _from_environment(names, default: int) -> int:
    for name in names:
        value = os.environ.get(name, "")
        if value.isdigit():
            return int(value)
    return default


def launched_size() -> int:
    """Ranks of the MPI job this process was launched in (1 when not under ``mpiexec``).

    Read from the launcher's environment, so a serial run never imports MPI.
    """
    return _from_environment(_SIZE_VARIABLES, 1)


def launched_rank() -> int:
    """This process's rank in its MPI job, from the launcher's environment (0 when not under ``mpiexec``)."""
    return _from_environment(_RANK_VARIABLES, 0)


def comm_world():
    """``mpi4py.MPI.COMM_WORLD``.

    Raises
    ------
    ParameterError
        mpi4py is not installed (with :data:`INSTALL_HINT`).
    """
    try:
        from mpi4py import MPI
    except ImportError as exc:
        msg = f"running under MPI needs mpi4py: {INSTALL_HINT}"
        raise ParameterError(msg) from exc
    return MPI.COMM_WORLD


def petsc():
    """The ``petsc4py.PETSc`` module, initialized (options from ``PETSC_OPTIONS``).

    Raises
    ------
    ParameterError
        petsc4py is not installed (with :data:`INSTALL_HINT`).
    """
    try:
        import petsc4py

        petsc4py.init([])  # not sys.argv: grainpolar's own arguments are not PETSc options
        from petsc4py import PETSc
    except ImportError as exc:
        msg = f"solver 'petsc' needs petsc4py: {INSTALL_HINT}"
        raise ParameterError(msg) from exc
    return PETSc


class RankError(GrainpolarError):
    """Another rank of the MPI job failed with a user-facing error (its message is this one's)."""


def agree(comm, fn, *args, **kwargs):
    """Call ``fn`` on every rank; when it raises a user-facing error on any rank, raise it on all.

    Without this a rank that fails leaves the others waiting in their next
    collective call forever.

    Returns
    -------
    What ``fn`` returned on this rank.

    Raises
    ------
    GrainpolarError
        This rank's own error, or :class:`RankError` with the first failing
        rank's message.
    """
    out, err = None, None
    try:
        out = fn(*args, **kwargs)
    except GrainpolarError as exc:
        err = exc
    failed = comm.allgather(None if err is None else str(err))
    if err is not None:
        raise err
    first = next((k for k, m in enumerate(failed) if m is not None), None)
    if first is not None:
        raise RankError(f"rank {first}: {failed[first]}")
    return out


def _nothing(*args, **kwargs) -> None:
    return None


def on_root(comm, fn, *args, **kwargs):
    """``fn`` on rank 0 only (its result there, None elsewhere); a user-facing error it raises is raised on all."""
    return agree(comm, fn if comm.rank == 0 else _nothing, *args, **kwargs)
