"""The DEM over MPI (PETSc GAMG) at P = 1 and 2 against today's serial solver, on the same machine.

For each size: the serial path (detect_contacts + solve_dem with ``solver="auto"``,
in its own process), then ``mpiexec -n P`` of the distributed path
(:func:`grainpolar.parallel.dem.solve_dem_distributed`) for each P.  Prints one
JSON object: per run the wall time of the whole solve (contacts to results),
its stages, CG iterations, peak resident memory of every rank, particles,
ghosts and contacts per rank, and the largest difference from the serial
movements.

Usage::

    python benchmarks/mpi_dem.py                       # 2D 1e6 disks, 3D 1e5 spheres; P = 1, 2
    python benchmarks/mpi_dem.py --sizes 2:1e5 --ranks 1 2 --out results_mpi_dem_small.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

import packings

TOL = 0.01


def _problem(dim: int, n: int):
    p = packings.packing(dim, n)
    sup, loads = packings.strip_problem(p)
    return p, packings.springs(dim), sup, loads


def _rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def serial(dim: int, n: int, out: str) -> None:
    from grainpolar.contacts import detect_contacts
    from grainpolar.dem import solve_dem

    p, springs, sup, loads = _problem(dim, n)
    rss0 = _rss()
    t0 = time.perf_counter()
    c = detect_contacts(p, TOL)
    t_contacts = time.perf_counter() - t0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = solve_dem(p, c, springs, sup, loads, solver="auto", rtol=1e-10)
    wall = time.perf_counter() - t0
    np.save(out, r.movements)
    print(json.dumps({"particles": p.n, "contacts": c.n, "dofs": r.dofs, "seconds": wall,
                      "timings": {"contacts": t_contacts, **r.timings}, "solver": r.solve_info.method,
                      "iterations": r.solve_info.iterations, "peak_rss": [_rss()], "rss_before": rss0}))


def distributed(dim: int, n: int, ref: str) -> None:
    from grainpolar.parallel.dem import solve_dem_distributed
    from grainpolar.parallel.mpi import comm_world

    comm = comm_world()
    p, springs, sup, loads = _problem(dim, n)
    comm.Barrier()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = solve_dem_distributed(p, springs, sup, loads, tol=TOL, rtol=1e-10, comm=comm)
    wall = time.perf_counter() - t0
    if comm.rank:
        return
    r, c = out
    U = np.load(ref)
    x = r.solve_info.extra
    print(json.dumps({"ranks": comm.size, "particles": p.n, "contacts": c.n, "dofs": r.dofs, "seconds": wall,
                      "timings": r.timings, "iterations": r.solve_info.iterations, "peak_rss": x["peak_rss"], "peak_rss_stages": x["peak_rss_stages"], "peak_rss_end": _rss(),
                      "particles_per_rank": x["particles"], "ghosts_per_rank": x["ghosts"],
                      "contacts_per_rank": x["contacts"], "residual": r.residual,
                      "max_relative_difference": float(np.abs(r.movements - U).max() / np.abs(U).max())}))


def _run(command: list, env=None) -> dict:
    run = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if run.returncode:
        raise RuntimeError(run.stderr[-3000:])
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=["2:1e6", "3:1e5"], help="DIM:N pairs")
    ap.add_argument("--ranks", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--out", default=str(HERE / "results_mpi_dem.json"))
    ap.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        kind, dim, n, path = args.worker
        (serial if kind == "serial" else distributed)(int(dim), int(float(n)), path)
        return 0
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    results = {"machine": {"cpus": os.cpu_count()}, "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.sizes:
            dim, n = spec.split(":")
            ref = str(Path(tmp) / f"u{dim}_{n}.npy")
            row = {"dim": int(dim), "n": int(float(n)), "serial": _run([sys.executable, __file__, "--worker", "serial", dim, n, ref])}
            for p in args.ranks:
                row[f"P{p}"] = _run(["mpiexec", "-n", str(p), sys.executable, __file__, "--worker", "mpi", dim, n, ref],
                                    env=env)
            results["runs"].append(row)
            print(json.dumps(row), file=sys.stderr)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
