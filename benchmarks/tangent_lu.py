"""The stepping's two LUs of a tangent on one contact pattern: SuperLU (OrderedLU) against PARDISO (PardisoLU).

python benchmarks/tangent_lu.py N [DIM]

DIM 2 (default): N disks deposited under gravity (``deposited_disks``, width 1.2 sqrt(N), seed 1,
the stepping footing's packing); DIM 3: N random spheres.  The linear DEM stiffness on their
contacts, its stored values scaled by random factors in [0.8, 1.2] (non-symmetric, as a tangent
with sliding contacts is) and its diagonal blocks raised by 1e3: three such tangents.  Each LU
factors the first (ordering or analysis included), then refactors and solves the other two.
Prints JSON: DOFs, nonzeros of the tangent, and per LU the first factorization's seconds, the
refactorization-and-solve seconds, the relative residual, the factor's nonzeros (SuperLU's L + U;
PARDISO's ``iparm[17]``).  The 3e5-DOF (1e5-disk) case needs about 2 GB and a minute for SuperLU.
"""
import json
import sys
import time

import numpy as np

import grainpolar as gp
from grainpolar.dem import assemble_stiffness
from grainpolar.generate import deposited_disks, random_spheres
from grainpolar.stepping.system import OrderedLU, PardisoLU, _pardiso_usable

n = int(sys.argv[1])
dim = int(sys.argv[2]) if len(sys.argv) > 2 else 2
if dim == 2:
    p = deposited_disks(n, 1.2 * np.sqrt(n), seed=1)
    c = gp.detect_contacts(p, 0.01)
else:
    side = (n / 0.5) ** (1 / 3) * 0.9
    p = random_spheres(n, (0, 0, 0, side, side, side), seed=1)
    c = gp.detect_contacts(p, 0.05)
K, pattern = assemble_stiffness(p, c, gp.Springs(1e5, 4e4, 1e3))
rng = np.random.default_rng(0)


def tangent():
    A = K.copy()
    A.data = A.data * (1 + 0.2 * rng.uniform(-1, 1, A.data.shape))
    A.data[pattern.diagonal] += 1e3 * np.eye(A.blocksize[0])
    return A


tangents = [tangent() for _ in range(3)]
f = rng.normal(size=K.shape[0])
out = {"particles": int(p.n), "contacts": int(c.n), "dofs": int(K.shape[0]), "tangent_nonzeros": int(K.nnz)}
for cls in (OrderedLU, PardisoLU):
    if cls is PardisoLU and not _pardiso_usable():
        out["pardiso"] = "pypardiso is not installed"
        continue
    t0 = time.perf_counter()
    lu = cls(tangents[0])
    first = time.perf_counter() - t0
    again = []
    for A in tangents[1:]:
        t0 = time.perf_counter()
        lu.refactor(A)
        x, _ = lu.solve(f)
        again.append(round(time.perf_counter() - t0, 3))
    fill = int(lu.lu.L.nnz + lu.lu.U.nnz) if cls is OrderedLU else int(lu.solver.iparm[17])
    out[cls.method] = {"first_seconds": round(first, 3), "refactor_and_solve_seconds": again,
                       "residual": float(np.linalg.norm(tangents[-1] @ x - f) / np.linalg.norm(f)),
                       "factor_nonzeros": fill}
print(json.dumps(out, indent=1))
