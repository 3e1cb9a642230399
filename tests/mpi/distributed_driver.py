"""Run under ``mpiexec -n P``: the distributed DEM of :func:`problems.problem`, saved by rank 0.

Usage: python distributed_driver.py DIM OUT.npz
"""

import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from problems import TOL, problem

from grainpolar.parallel.dem import solve_dem_distributed
from grainpolar.parallel.mpi import comm_world

comm = comm_world()
dim, out = int(sys.argv[1]), sys.argv[2]
pk, springs, supports, loads = problem(dim, comm.size)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    res = solve_dem_distributed(pk, springs, supports, loads, tol=TOL, rtol=1e-12, comm=comm)
if comm.rank == 0:
    r, c = res
    np.savez(out, movements=r.movements, i=c.i, j=c.j, removed=r.removed, residual=r.residual,
             iterations=r.solve_info.iterations, ranks=comm.size, particles=r.solve_info.extra["particles"],
             ghosts=r.solve_info.extra["ghosts"])
