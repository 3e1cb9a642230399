"""MFEM against the DEM on large packings: time, memory and settlement, as JSON.

The 2D strip load of ``benchmarks/run.py`` (jittered hexagonal lattice,
bottom fixed, sides on rollers, pressure on the top near the left edge),
solved by the DEM and by MFEM on quad9 elements holding about
``--per-element`` particles each.  Both timings start after contact
detection.  Usage::

    python benchmarks/mfem_scale.py --n 100000 [--n 1000000]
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
from packings import packing, springs  # noqa: E402

from grainpolar.boundary import PressureLoad, Support  # noqa: E402
from grainpolar.contacts import detect_contacts  # noqa: E402
from grainpolar.dem import solve_dem  # noqa: E402
from grainpolar.mfem import structured_mesh  # noqa: E402
from grainpolar.mfem.method import solve_mfem  # noqa: E402


def case(n: int, per_element: int) -> dict:
    P = packing(2, n)
    t0 = time.perf_counter()
    C = detect_contacts(P, 0.01)
    t_contacts = time.perf_counter() - t0
    S = springs(2)
    ext = P.extent
    sup = [Support({"ux": 0.0, "rot": 0.0}, side="left"), Support({"ux": 0.0}, side="right"),
           Support({"ux": 0.0, "uy": 0.0}, side="bottom")]
    ld = [PressureLoad("top", 1.0, 0.0, 0.1 * (ext[2] - ext[0]))]
    ref = ld[0].reference_particle(P)
    ne = max(int(np.sqrt(P.n / per_element)), 1)
    mesh = structured_mesh(ext, (ne, ne), 2)
    t0 = time.perf_counter()
    m = solve_mfem(P, C, S, mesh, sup, ld)
    t_mfem = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = solve_dem(P, C, S, sup, ld, rtol=1e-8)
    t_dem = time.perf_counter() - t0
    return {
        "n_particles": P.n, "n_contacts": C.n, "contacts_s": t_contacts,
        "mesh": f"{ne}x{ne} quad9", "particles_per_element": float(np.mean(m.particles_per_element)),
        "mfem_dofs": m.dofs, "dem_dofs": d.dofs,
        "mfem_s": t_mfem, "mfem_stages_s": m.timings, "dem_s": t_dem, "dem_stages_s": d.timings,
        "dem_over_mfem": t_dem / t_mfem,
        "settlement_mfem": float(-m.movements[ref, 1]), "settlement_dem": float(-d.movements[ref, 1]),
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, action="append", help="particle counts (default 1e5)")
    ap.add_argument("--per-element", type=int, default=150)
    a = ap.parse_args()
    print(json.dumps([case(n, a.per_element) for n in (a.n or [100_000])], indent=1))
