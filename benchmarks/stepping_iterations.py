"""The step iterations compared: 'merit' (default) against 'newton', on lattice footings under gravity.

python benchmarks/stepping_iterations.py [NX] [STEPS]

A hexagonal lattice of NX x NX touching disks (radii 1e-4 apart) under gravity (a linear prestress
stage, the law switched on), then a rough rigid footing on the top's first quarter pushed down by
0.004 NX in STEPS steps.  For each contact law and scheme: whether the path completed, the steps,
linear solves, cuts, the largest residual and energy-balance error, the time.  Prints JSON.
"""
import json
import sys
import time
import warnings

import numpy as np

import grainpolar as gp
from grainpolar.boundary import Support
from grainpolar.laws import ContactLaw
from grainpolar.packing import Packing
from grainpolar.stepping import GravityLoad, RigidFooting, Stage, solve_steps

nx = int(sys.argv[1]) if len(sys.argv) > 1 else 12
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 6
rows = [np.c_[0.5 * (1 + j % 2) + np.arange(nx - j % 2), np.full(nx - j % 2, 0.5 + j * np.sqrt(3) / 2)] for j in range(nx)]
x = np.vstack(rows)
p = Packing(x, 0.5 * (1 - 1e-4 * np.random.default_rng(0).random(len(x))))
c = gp.detect_contacts(p, 0.01)
sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"), Support({"ux": 0.0}, side="right")]
stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear", release=1),
          Stage(steps, supports=sup, footing=RigidFooting(0.004 * nx, side="top", start=0, stop=nx / 4))]
laws = {"friction 0.5, rolling 0.1": dict(friction=0.5, rolling=0.1),
        "no tension, friction 0.5, rolling 0.1": dict(tension=False, friction=0.5, rolling=0.1),
        "no tension, friction 0.5, free rolling": dict(tension=False, friction=0.5, rolling=0.0),
        "no tension, friction 0.3": dict(tension=False, friction=0.3)}
out = {"particles": int(p.n), "contacts": int(c.n), "footing_steps": steps, "runs": []}
warnings.simplefilter("ignore")
for name, kw in laws.items():
    for scheme in ("merit", "newton"):
        t0 = time.perf_counter()
        res = solve_steps(p, c, ContactLaw(gp.Springs(1e5, 4e4, 1e3), **kw), stages, rtol=1e-8, iteration=scheme)
        T = res.table
        bal = np.abs(T["work"] - T["stored_energy"] - T["dissipated_energy"]).max() / np.abs(T["work"]).max()
        out["runs"].append({
            "law": name, "iteration": scheme, "completed": res.stopped is None, "stopped": res.stopped,
            "steps": len(T), "solves": int(T["iterations"].sum()), "cuts": int(T["cuts"].sum()),
            "max_residual": float(T["residual"].max()), "energy_balance": float(bal),
            "final_load": float(T["load"][-1]), "seconds": round(time.perf_counter() - t0, 2)})
        print(json.dumps(out["runs"][-1]), file=sys.stderr, flush=True)
print(json.dumps(out, indent=1))
