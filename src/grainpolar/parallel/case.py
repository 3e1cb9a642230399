"""A case file run over MPI: ``mpiexec -n P grainpolar run CASE.toml``.

Every rank reads the case and the packing; :func:`~grainpolar.parallel.dem.solve_dem_distributed`
detects, assembles and solves; rank 0 gets the same :class:`~grainpolar.cases.run.CaseResult`
as a serial run and writes the usual outputs.
"""

from __future__ import annotations

import time

from ..cases.case import Case
from ..cases.run import CaseResult, case_steps, settlement
from .dem import solve_dem_distributed
from .mpi import agree, comm_world

__all__ = ["check_distributed", "run_case_distributed"]

#: Solvers a distributed run accepts (``auto`` means ``petsc`` under MPI).
DISTRIBUTED_SOLVERS = ("auto", "petsc")


def check_distributed(case: Case, methods: list[str]) -> None:
    """Refuse what a distributed run does not do yet, naming the parameter.

    Raises
    ------
    CaseError
    """
    if case.nonlinear:
        raise case.error("under MPI only the linear DEM runs distributed: this case has contact laws "
                         "(its stages run serially: grainpolar run without mpiexec)")
    if list(methods) != ["dem"]:
        raise case.error(f"solve.methods = {list(methods)}: under MPI only 'dem' runs distributed "
                         "(run MFEM without mpiexec, or pass --methods dem)")
    if case.solver not in DISTRIBUTED_SOLVERS:
        raise case.error(f"solve.solver = {case.solver!r} is a serial solver: under MPI use 'auto' or 'petsc'")
    if case.contacts_file is not None:
        raise case.error("packing.contacts: an explicit contact list runs serially; under MPI the contacts are "
                         "detected rank by rank (leave it out, or run without mpiexec)")


def run_case_distributed(case: Case, methods=None, progress=None, comm=None) -> CaseResult | None:
    """:func:`grainpolar.cases.run.run_case` over the ranks of ``comm``; call it on every rank.

    Parameters
    ----------
    case : Case
    methods : sequence of str, optional
        Must be ``["dem"]`` (the default when the case asks for more is an error).
    progress : callable, optional
        As for ``run_case``; called on rank 0 only.
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.

    Returns
    -------
    CaseResult on rank 0, None on the others.
    """
    comm = comm_world() if comm is None else comm
    methods = case.methods if methods is None else list(methods)
    agree(comm, check_distributed, case, methods)
    steps = case_steps(case, methods)
    total = len(steps)
    report = progress if (progress is not None and comm.rank == 0) else (lambda *a: None)
    seconds = {}
    report(steps[0], 0, total)
    t0 = time.perf_counter()
    packing = agree(comm, case.packing)
    agree(comm, case.validate, packing)
    seconds["read"] = time.perf_counter() - t0

    report(steps[2], 2, total)
    t0 = time.perf_counter()
    springs = agree(comm, case.springs, packing)
    supports, loads = agree(comm, lambda: (case.supports(packing), case.loads(packing)))
    out = solve_dem_distributed(
        packing, springs, supports, loads, tol=case.spec.packing.contact_tolerance,
        side_tolerance=case.side_tolerance, rattlers=case.rattlers, rtol=case.rtol, comm=comm,
        progress=lambda label: report(f"{steps[2]}: {label}", 2, total),
    )
    if out is None:
        return None
    res, contacts = out
    seconds["contacts"] = res.timings["contacts"]
    seconds["dem"] = time.perf_counter() - t0 - seconds["contacts"]
    result = CaseResult(case=case, packing=packing, contacts=contacts, seconds=seconds)
    result.results["dem"] = res
    result.settlements["dem"] = res.settlement = settlement(case, packing, res.movements, loads, res.removed)
    report("done", total, total)
    return result
