"""A case file run over MPI: ``mpiexec -n P grainpolar run CASE.toml``.

Every rank reads the case and the packing and detects its particles'
contacts; the DEM and MFEM run over all ranks; rank 0 gets the same
:class:`~grainpolar.cases.run.CaseResult` as a serial run and writes the
usual outputs.
"""

from __future__ import annotations

import time

from ..cases.case import Case
from ..cases.run import CaseResult, case_steps, settlement
from .dem import distributed_contacts, solve_dem_distributed
from .mfem import element_sums, local_element_sums
from .mpi import agree, comm_world, on_root

__all__ = ["check_distributed", "run_case_distributed"]

#: Solvers a distributed run accepts (``auto`` means ``petsc`` for the DEM under MPI).
DISTRIBUTED_SOLVERS = ("auto", "petsc")

#: Methods a distributed run does.
DISTRIBUTED_METHODS = ("dem", "mfem", "mfem-no-rotation")


def check_distributed(case: Case, methods: list[str]) -> None:
    """Refuse what a distributed run does not do yet, naming the parameter.

    Raises
    ------
    CaseError
    """
    if case.nonlinear:
        raise case.error("under MPI only linear cases run distributed: this case has contact laws "
                         "(its stages run serially: grainpolar run without mpiexec)")
    other = [m for m in methods if m not in DISTRIBUTED_METHODS]
    if other:
        raise case.error(f"solve.methods: {other[0]!r} does not run under MPI (distributed: "
                         f"{', '.join(DISTRIBUTED_METHODS)})")
    spec = case.spec.mfem
    if any(m.startswith("mfem") for m in methods) and spec is not None and spec.kinematics != "affine":
        raise case.error(f"mfem.kinematics = {spec.kinematics!r}: under MPI MFEM runs with the affine kinematics "
                         "(the interpolated ones assemble the whole DEM matrix: run without mpiexec)")
    if case.solver not in DISTRIBUTED_SOLVERS:
        raise case.error(f"solve.solver = {case.solver!r} is a serial solver: under MPI use 'auto' or 'petsc'")
    if case.contacts_file is not None:
        raise case.error("packing.contacts: an explicit contact list runs serially; under MPI the contacts are "
                         "detected rank by rank (leave it out, or run without mpiexec)")


def run_case_distributed(case: Case, methods=None, progress=None, comm=None) -> CaseResult | None:
    """:func:`grainpolar.cases.run.run_case` over the ranks of ``comm``; call it on every rank.

    The contacts are found once, rank by rank; the DEM is solved over all
    ranks (:func:`~grainpolar.parallel.dem.solve_dem_distributed`); MFEM sums
    each rank's particles into the elements and rank 0 solves the nodal
    system (:mod:`grainpolar.parallel.mfem`).

    Parameters
    ----------
    case : Case
    methods : sequence of str, optional
        From :data:`DISTRIBUTED_METHODS`; default ``[solve] methods``.
    progress : callable, optional
        As for ``run_case``; called on rank 0 only.
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.

    Returns
    -------
    CaseResult on rank 0, None on the others.
    """
    from ..cases.registry import METHODS
    from ..mfem.methods import case_mesh

    comm = comm_world() if comm is None else comm
    root = comm.rank == 0
    methods = case.methods if methods is None else list(methods)
    agree(comm, check_distributed, case, methods)
    steps = case_steps(case, methods)
    total = len(steps)
    report = progress if (progress is not None and root) else (lambda *a: None)
    seconds = {}
    report(steps[0], 0, total)
    t0 = time.perf_counter()
    packing = agree(comm, case.packing)
    agree(comm, case.validate, packing)
    seconds["read"] = time.perf_counter() - t0

    report(steps[1], 1, total)
    t0 = time.perf_counter()
    local = distributed_contacts(packing, case.spec.packing.contact_tolerance, comm)
    seconds["contacts"] = time.perf_counter() - t0
    if any(m.startswith("mfem") for m in methods):  # every rank builds the (small) mesh
        case._cache[("mfem-mesh",)] = agree(comm, case_mesh, case, packing)
    springs = agree(comm, case.springs, packing)
    supports, loads = agree(comm, lambda: (case.supports(packing), case.loads(packing)))
    result = CaseResult(case=case, packing=packing, contacts=local[1], seconds=seconds) if root else None

    for k, m in enumerate(methods):
        report(steps[2 + k], 2 + k, total)
        t0 = time.perf_counter()
        stages = (lambda label, k=k: report(f"{steps[2 + k]}: {label}", 2 + k, total))
        if m == "dem":
            out = solve_dem_distributed(
                packing, springs, supports, loads, tol=case.spec.packing.contact_tolerance,
                side_tolerance=case.side_tolerance, rattlers=case.rattlers, rtol=case.rtol, comm=comm,
                progress=stages, local=local,
            )
            res = out[0] if root else None
        else:
            spec = case.spec.mfem
            share = agree(comm, local_element_sums, packing, local[0], springs, case._cache[("mfem-mesh",)],
                          m == "mfem", spec.kinematics if spec else "affine")
            elements = element_sums(share, comm)
            res = on_root(comm, METHODS[m], case, packing, local[1], progress=stages, elements=elements)
        seconds[m] = time.perf_counter() - t0
        if root:
            result.results[m] = res
            result.settlements[m] = res.settlement = settlement(case, packing, res.movements, loads, res.removed)
    report("done", total, total)
    return result
