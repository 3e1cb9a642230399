"""MFEM against the DEM on large packings: time, memory and settlement, as JSON.

The 2D strip load of ``benchmarks/run.py`` (jittered hexagonal lattice,
bottom fixed, sides on rollers, pressure on the middle fifth of the top;
``packings.strip_problem``), solved by the DEM and by MFEM on the finest
square structured meshes whose every element holds at least ``per-element``
particles.  Every timing starts after contact
detection; both solvers work to the same relative residual (1e-8).

Two figures per method:

* ``solution``: to the particle movements (and so the settlement): for the
  DEM everything but its post stage, for MFEM ``solve_mfem(..., post=False)``
  (element sums, nodal solve, interpolation at the particles);
* ``with post``: plus the contact forces, particle stresses and
  out-of-balance forces of every particle (the DEM's ``solve_dem`` as a whole;
  ``solve_mfem(..., post=True)``, which also projects stresses on the nodes).

Usage::

    python benchmarks/mfem_scale.py --n 100000 [--n 1000000] [--mesh quad9:150 --mesh quad4:100]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from packings import packing, springs, strip_problem  # noqa: E402

from grainpolar.contacts import detect_contacts  # noqa: E402
from grainpolar.dem import solve_dem  # noqa: E402
from grainpolar.mfem import structured_mesh  # noqa: E402
from grainpolar.mfem.locate import locate  # noqa: E402
from grainpolar.mfem.method import solve_mfem  # noqa: E402

ORDERS = {"quad4": 1, "quad9": 2, "quad16": 3}
RTOL = 1e-8


def _problem(P):
    sup, ld = strip_problem(P)
    return sup, ld, ld[0].settlement_particle(P)


def _mesh(P, spec: str):
    """The finest square structured mesh whose every element holds at least ``per`` particles."""
    name, per = spec.split(":")
    per = int(per)
    ne = max(int(np.sqrt(P.n / per)), 1)
    while ne > 1:
        mesh = structured_mesh(P.extent, (ne, ne), ORDERS[name])
        if np.bincount(locate(mesh, P.centres)[0], minlength=mesh.num_cells).min() >= per:
            break
        ne -= 1
    return structured_mesh(P.extent, (ne, ne), ORDERS[name]), f"{ne}x{ne} {name}"


def warm_kernels() -> float:
    """Load numba and the compiled AMG kernels once (seconds): a process pays it at its first AMG solve.

    Timed apart, so that neither method's figure carries it (MFEM runs first here and used to).
    """
    t0 = time.perf_counter()
    Pw = packing(2, 30_000)  # above the direct-solver limit: the AMG path with a coarse level
    sup, ld = strip_problem(Pw)
    solve_dem(Pw, detect_contacts(Pw, 0.01), springs(2), sup, ld, rtol=RTOL, solver="amg")
    return time.perf_counter() - t0


def case(n: int, meshes: list[str], post_for_all: bool = False) -> dict:
    kernels_s = warm_kernels()
    P = packing(2, n)
    t0 = time.perf_counter()
    C = detect_contacts(P, 0.01)
    t_contacts = time.perf_counter() - t0
    S = springs(2)
    sup, ld, ref = _problem(P)
    out = {"n_particles": P.n, "n_contacts": C.n, "contacts_s": t_contacts, "warm_up_s": kernels_s, "mfem": []}
    for k, spec in enumerate(meshes):
        mesh, label = _mesh(P, spec)
        t0 = time.perf_counter()
        m = solve_mfem(P, C, S, mesh, sup, ld, rtol=RTOL, post=False)
        t_sol = time.perf_counter() - t0
        row = {
            "mesh": label, "particles_per_element": float(np.mean(m.particles_per_element)),
            "min_particles_per_element": int(m.particles_per_element.min()),
            "dofs": m.dofs, "solver": m.solve_info.method, "iterations": m.solve_info.iterations, "solution_s": t_sol, "stages_s": m.timings,
            "settlement": float(-m.movements[ref, 1]),
        }
        if post_for_all or k == 0:
            t0 = time.perf_counter()
            mp = solve_mfem(P, C, S, mesh, sup, ld, rtol=RTOL, post=True)
            row["with_post_s"] = time.perf_counter() - t0
            row["post_s"] = mp.timings["post"]
        out["mfem"].append(row)
    t0 = time.perf_counter()
    d = solve_dem(P, C, S, sup, ld, rtol=RTOL)
    t_dem = time.perf_counter() - t0
    out["dem"] = {"dofs": d.dofs, "with_post_s": t_dem, "solution_s": t_dem - d.timings["post"],
                  "stages_s": d.timings, "settlement": float(-d.movements[ref, 1])}
    for row in out["mfem"]:
        row["dem_over_mfem_solution"] = out["dem"]["solution_s"] / row["solution_s"]
        if "with_post_s" in row:
            row["dem_over_mfem_with_post"] = t_dem / row["with_post_s"]
        row["settlement_error"] = row["settlement"] / out["dem"]["settlement"] - 1.0
    out["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, action="append", help="particle counts (default 1e5)")
    ap.add_argument("--mesh", action="append", help="element:particles-per-element (default quad9:150)")
    ap.add_argument("--post-for-all", action="store_true", help="time the post-processing for every mesh")
    a = ap.parse_args()
    meshes = a.mesh or ["quad9:150"]
    print(json.dumps([case(n, meshes, a.post_for_all) for n in (a.n or [100_000])], indent=1))
