"""The linear static DEM over MPI: each rank detects, assembles and solves its own particles' rows.

Every rank holds the packing (N centres and radii) and the partition; its
contacts, its rows of the stiffness, GAMG's hierarchy and the CG vectors are
its own.  Rank 0 gathers the contact pairs (16 bytes a contact) for the
checks that name a singular system and, after the solve, the movements for
the usual results (forces, stresses, residual): the same post-processing as
the serial DEM, so both write the same files.
"""

from __future__ import annotations

import resource
import time

import numpy as np

from ..assembly import assemble_spring_stiffness, block_pattern, spring_stiffness
from ..contacts import Contacts, contacts_from_pairs, detect_contacts
from ..dem import _post_case, boundary_stage
from ..errors import ParameterError
from ..kinematics import dofs_per_particle, rigid_body_modes
from ..packing import Packing
from ..solvers import DEFAULT_RTOL, SolveInfo
from ..springs import Springs
from .mpi import agree, comm_world, on_root, petsc
from .partition import Partition, ghost_rows, partition
from .petsc import GamgSolver, block_matrix, near_null_space

__all__ = ["LocalContacts", "local_contacts", "distributed_contacts", "solve_dem_distributed"]


class LocalContacts:
    """One rank's particles, ghosts and contacts.

    Attributes
    ----------
    partition : Partition
    rows : ndarray of int, shape (n_local,)
        The rank's own particles and its ghosts, in the order of their block
        rows in the distributed matrix (curve order), so that the rank's own
        particles are ``rows[own_start : own_start + n_own]`` and the local
        block columns map to increasing global ones.
    own_start, n_own : int
    packing : Packing
        The packing's particles ``rows``, in that order.
    contacts : Contacts
        Every contact of an own particle, in local numbering (rows of ``rows``).
    """

    def __init__(self, part: Partition, rows: np.ndarray, own_start: int, n_own: int, packing: Packing,
                 contacts: Contacts):
        self.partition, self.rows, self.packing, self.contacts = part, rows, packing, contacts
        self.own_start, self.n_own = own_start, n_own

    @property
    def own(self) -> np.ndarray:
        """The rank's own particle rows, in curve order."""
        return self.rows[self.own_start:self.own_start + self.n_own]

    def pairs(self, rank: int) -> tuple[np.ndarray, np.ndarray]:
        """The contacts this rank counts, as global ``(i, j)``, ``i < j``: those whose ``i`` it owns.

        Each contact is counted by exactly one rank.
        """
        a, b = self.rows[self.contacts.i], self.rows[self.contacts.j]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        mine = self.partition.owner(lo) == rank
        return lo[mine], hi[mine]


def local_contacts(packing: Packing, tol: float, rank: int, size: int) -> LocalContacts:
    """Partition the packing and detect the contacts of ``rank``'s particles.

    The ghost layer (:func:`~grainpolar.parallel.partition.ghost_rows`) holds
    every particle that can touch an own one, so an own particle's contacts
    are all found; contacts between two ghosts are dropped.
    """
    part = partition(packing.centres, size)
    own = part.owned(rank)
    ghosts = ghost_rows(packing.centres, packing.radii, own, tol)
    rows = part.order[np.sort(part.position[np.concatenate([own, ghosts])])]  # curve order
    own_start = int(np.searchsorted(part.position[rows], part.starts[rank]))
    local = packing.subset(rows)
    found = detect_contacts(local, tol)
    mine = ((found.i >= own_start) & (found.i < own_start + own.size)) | (
        (found.j >= own_start) & (found.j < own_start + own.size))
    return LocalContacts(part, rows, own_start, own.size, local, found.subset(mine))


def _peak_rss() -> int:
    """This process's peak resident memory so far [bytes] (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def distributed_contacts(packing: Packing, tol: float, comm) -> tuple[LocalContacts, Contacts | None]:
    """Each rank's contacts (:func:`local_contacts`) and, on rank 0, the whole packing's.

    Rank 0 gathers the pairs (16 bytes a contact) and sorts them by
    ``(i, j)`` as the serial detection does, then builds their geometry
    (:func:`~grainpolar.contacts.contacts_from_pairs`): the same contacts, in
    the same order, as ``detect_contacts(packing, tol)``.

    Returns
    -------
    (LocalContacts, Contacts on rank 0 and None on the others)
    """
    lc = agree(comm, local_contacts, packing, tol, comm.rank, comm.size)
    got = comm.gather(lc.pairs(comm.rank), root=0)
    if comm.rank:
        return lc, None
    i = np.concatenate([g[0] for g in got])
    j = np.concatenate([g[1] for g in got])
    del got
    order = np.lexsort((j, i))
    return lc, contacts_from_pairs(packing, i[order], j[order])


def _own_rows_matrix(lc: LocalContacts, springs: Springs, n: int, comm):
    """The rank's block rows of the DEM stiffness as a distributed PETSc matrix."""
    c = lc.contacts
    pattern = block_pattern(c.i, c.j, lc.rows.size)
    data = assemble_spring_stiffness(pattern, c, springs)  # the serial kernel, over the local contacts
    # own rows are complete (ghost rows, partial, are dropped); local order is curve order, so the
    # columns mapped to global block rows stay increasing within each row
    a, b = pattern.indptr[lc.own_start], pattern.indptr[lc.own_start + lc.n_own]
    cols = lc.partition.position[lc.rows[pattern.indices[a:b]]]
    indptr = pattern.indptr[lc.own_start:lc.own_start + lc.n_own + 1] - a
    return block_matrix(indptr, cols, data[a:b], lc.n_own, n, comm=comm)


def solve_dem_distributed(
    packing: Packing,
    springs: Springs,
    supports=(),
    loads=(),
    tol: float = 0.01,
    side_tolerance: float = 0.05,
    rattlers: str = "remove",
    rtol: float = DEFAULT_RTOL,
    comm=None,
    progress=None,
    local=None,
):
    """The linear static DEM of :func:`grainpolar.dem.solve_dem`, distributed over the ranks of ``comm``.

    Call it on every rank with the same arguments.

    Parameters
    ----------
    packing : Packing
        The whole packing, on every rank.
    springs : Springs
        Scalar spring constants (one value for all contacts).
    supports, loads, side_tolerance, rattlers, rtol
        As for :func:`grainpolar.dem.solve_dem`.
    tol : float
        Contact tolerance (contacts are detected here, rank by rank).
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    progress : callable, optional
        ``progress(stage)`` as each stage starts (rank 0 only): ``"contacts"``,
        ``"boundary"``, ``"assembly"``, ``"constraints"``, ``"solve"``, ``"post"``.
    local : (LocalContacts, Contacts or None), optional
        :func:`distributed_contacts` of the packing at ``tol``, when already found.

    Returns
    -------
    (DemResult, Contacts) on rank 0, None on the others
        The result's ``solve_info`` is ``petsc`` with the CG iterations; its
        ``extra`` lists, per rank, the particles, ghosts, contacts and peak
        resident memory [bytes] (``peak_rss``; ``peak_rss_stages``: after
        each stage, rank 0's before its post-processing).  ``timings`` has ``contacts`` besides the
        serial stages.

    Raises
    ------
    GrainpolarError
        On every rank, when any rank meets a user-facing error
        (:func:`~grainpolar.parallel.mpi.agree`).
    """
    comm = comm_world() if comm is None else comm
    rank, size = comm.rank, comm.size
    stage = progress if (progress is not None and rank == 0) else (lambda name: None)
    PETSc = petsc()
    t_start = time.perf_counter()
    timings = {}
    peaks = {"start": _peak_rss()}  # this rank's peak resident memory after each stage [bytes]
    d, n = packing.dim, packing.n
    ndof = dofs_per_particle(d)

    def scalar_springs():
        if packing.is_periodic:
            raise ParameterError("solver 'petsc' over MPI: periodic cells are not supported yet; run serially")
        if any(np.ndim(v) for v in springs.values(0, d, broadcast=False).values()):
            raise ParameterError("solver 'petsc' over MPI: the spring constants must be scalars (one value for all contacts)")

    agree(comm, scalar_springs)

    stage("contacts")
    t0 = time.perf_counter()
    lc, contacts = distributed_contacts(packing, tol, comm) if local is None else local
    timings["contacts"] = time.perf_counter() - t0
    peaks["contacts"] = _peak_rss()

    stage("boundary")
    t0 = time.perf_counter()
    bnd = on_root(comm, lambda: boundary_stage(packing, contacts.i, contacts.j, springs, supports, [loads],
                                               side_tolerance, rattlers))
    bnd = comm.bcast(bnd, root=0)
    timings["boundary"] = time.perf_counter() - t0
    peaks["boundary"] = _peak_rss()

    stage("assembly")
    t0 = time.perf_counter()
    A = _own_rows_matrix(lc, springs, n, comm)
    timings["assembly"] = time.perf_counter() - t0
    peaks["assembly"] = _peak_rss()

    stage("constraints")
    t0 = time.perf_counter()
    own = lc.own
    own_dofs = (own[:, None] * ndof + np.arange(ndof)).ravel()  # in the packing's DOF numbering
    start = int(lc.partition.starts[rank]) * ndof  # the first row of this rank in the matrix
    u_c = np.zeros(n * ndof)
    u_c[bnd.cdofs] = bnd.cvals
    # removed particles (rattlers, unsupported clusters) are held at zero, as the serial DEM leaves them
    held = bnd.constrained.copy()
    held.reshape(n, ndof)[bnd.drop] = True
    held_own = held[own_dofs]
    f = bnd.fs[0]
    rhs, x0 = A.createVecs()
    rhs.setArray(f[own_dofs])
    x0.setArray(u_c[own_dofs])
    diag = A.getDiagonal()
    scale = comm.allreduce(float(np.abs(diag.getArray()).sum())) / (n * ndof)  # mean diagonal: keeps the spectrum
    A.zeroRowsColumns(np.flatnonzero(held_own).astype(PETSc.IntType) + start, diag=scale, x=x0, b=rhs)
    modes = rigid_body_modes(packing.centres[own], origin=packing.centres.mean(axis=0))
    modes[held_own] = 0.0
    near_null_space(A, modes)
    free = rhs.getArray()[~held_own]
    scale_rhs = np.sqrt(comm.allreduce(float(free @ free))) or 1.0
    timings["constraints"] = time.perf_counter() - t0
    peaks["constraints"] = _peak_rss()

    stage("solve")
    t0 = time.perf_counter()
    x, its = agree(comm, lambda: GamgSolver(A, rtol).solve(rhs))  # the setup's errors too: it is collective
    seconds = time.perf_counter() - t0
    U_own = x.getArray().copy()
    for obj in (A, x, rhs, x0):  # the matrix and GAMG's hierarchy go before rank 0's post-processing
        obj.destroy()
    peaks["solve"] = _peak_rss()
    counts = (lc.n_own, lc.rows.size - lc.n_own, lc.contacts.n, peaks)
    got = comm.gather((own_dofs, U_own, counts), root=0)
    if rank:
        return None

    stage("post")
    U = np.zeros(n * ndof)
    for dofs, values, _ in got:
        U[dofs] = values
    per_rank = [g[2] for g in got]
    del got
    Kc = spring_stiffness(contacts, springs)
    kept_dofs = (bnd.keep_rows[:, None] * ndof + np.arange(ndof)).ravel()
    info = SolveInfo(
        method="petsc",
        reason=f"MPI, {size} ranks: CG with GAMG and the rigid-body modes",
        seconds=seconds,
        iterations=its,
        extra={"ranks": size, "particles": [c[0] for c in per_rank], "ghosts": [c[1] for c in per_rank],
               "contacts": [c[2] for c in per_rank], "peak_rss": [c[3]["solve"] for c in per_rank],
               "peak_rss_stages": [c[3] for c in per_rank]},
    )
    res = _post_case(U[kept_dofs], info, scale_rhs, f, timings, packing, contacts, springs, Kc, bnd.drop,
                     bnd.constrained, u_c, kept_dofs, rtol, t_start)
    return res, contacts
