"""How accurate is the AMG + CG solution at each relative residual target: the error a user gets from ``rtol``.

python benchmarks/rtol_accuracy.py [--out FILE]

For each problem (the strip load of ``packings.py`` on jittered lattices, and on a deposited random
packing of disks, whose contact network is disordered) the DEM is solved once by a direct solver
(the reference: CHOLMOD, residual ~1e-15) and by ``solver="amg"`` at ``rtol`` 1e-6 ... 1e-12.  Prints
JSON: per rtol the CG iterations, solve seconds, the achieved residual, and the errors against the
reference, relative to the reference's largest value: the largest displacement error, the settlement
(largest inward displacement under the load), the largest rotation error and the largest particle
stress error.  The case default (``[solve] rtol``, ``solve_dem(rtol=)``) is chosen from these rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import packings  # noqa: E402

import grainpolar as gp  # noqa: E402
from grainpolar.boundary import PressureLoad  # noqa: E402
from grainpolar.dem import solve_dem  # noqa: E402
from grainpolar.generate import deposited_disks  # noqa: E402

RTOLS = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-12)


def problems():
    """(name, packing, contacts, springs, supports, loads)."""
    for dim, n in ((2, 100_000), (3, 8_000)):
        p = packings.packing(dim, n)
        sup, loads = packings.strip_problem(p)
        yield f"{dim}D lattice {p.n}", p, gp.detect_contacts(p, 0.01), packings.springs(dim), sup, loads
    p = deposited_disks(20_000, 1.2 * np.sqrt(20_000), seed=1)
    sup, _ = packings.strip_problem(p)
    e = p.extent
    w = e[2] - e[0]
    loads = [PressureLoad("top", 10.0, start=e[0] + 0.4 * w, stop=e[0] + 0.6 * w)]
    yield f"2D deposited {p.n}", p, gp.detect_contacts(p, 0.01), packings.springs(2), sup, loads


def errors(res, ref, dim) -> dict:
    d = dim
    u, u0 = res.movements[:, :d], ref.movements[:, :d]
    w, w0 = res.movements[:, d:], ref.movements[:, d:]
    scale_u = float(np.abs(u0).max())
    settle = float(np.abs(u0[:, d - 1]).max())
    k = int(np.argmax(np.abs(u0[:, d - 1])))
    s, s0 = res.stresses, ref.stresses
    return {
        "displacement": float(np.abs(u - u0).max()) / scale_u,
        "settlement": abs(float(u[k, d - 1] - u0[k, d - 1])) / settle,
        "rotation": float(np.abs(w - w0).max()) / float(np.abs(w0).max()),
        "stress": float(np.abs(s - s0).max()) / float(np.abs(s0).max()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)
    rows = []
    for name, p, c, springs, sup, loads in problems():
        t0 = time.perf_counter()
        ref = solve_dem(p, c, springs, sup, loads, solver="cholmod")
        row = {"problem": name, "particles": int(p.n), "contacts": int(c.n), "dofs": int(ref.dofs),
               "reference": {"solver": "cholmod", "residual": ref.residual,
                             "seconds": round(time.perf_counter() - t0, 2)}, "amg": []}
        for rtol in RTOLS:
            res = solve_dem(p, c, springs, sup, loads, solver="amg", rtol=rtol)
            info = res.solve_info
            row["amg"].append({"rtol": rtol, "iterations": int(getattr(info, "iterations", 0) or 0),
                               "solve_seconds": round(float(res.timings.get("solve", np.nan)), 3),
                               "residual": res.residual, "error": errors(res, ref, p.dim)})
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
