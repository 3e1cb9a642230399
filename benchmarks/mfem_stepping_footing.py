"""MFEM with contact laws against the stepping DEM on a deposited strip footing: peak, cost, solves.

python benchmarks/mfem_stepping_footing.py N [STEPS] [MESHES] [--kinematics affine|interpolated] [--no-dem]
    [--settlement FRACTION] [--reach R] [--dem-geometry small|updated]

The packing, law and stages of ``stepping_footing_scale.py`` (N deposited disks, friction 0.5,
rolling 0.1, no tension; gravity as a linear prestress stage, the law switched on; a rough footing
on the top's first eighth pushed down by 2 % of the width, or FRACTION of it, in STEPS steps, default 10), solved by
the DEM and by MFEM (affine kinematics, with rotation) on structured meshes given as
``NXxNY:ORDER`` (default ``4x4:1,8x8:1,16x16:1,8x8:2,6x6:3``), fitted to the deposit's top
(:func:`grainpolar.mfem.fitted.surface_mesh`: the footing acts on the nodes of the surface within
its interval).  Prints
JSON: per method the seconds, solves, the peak footing load and the settlement at it, the final
load, why it stopped; and the ratios MFEM / DEM of peak and cost (``--no-dem``: MFEM alone, for
sizes the stepping DEM cannot reach in the time at hand).  ``--reach R``: both methods watch the pairs
within ``(1 + R)(r_i + r_j)``, which become contacts when their gap closes (``ContactLaw(reach=R)``).
``--dem-geometry updated``: the DEM rebuilds its contacts at the moved packing after each step
(``solve_steps(geometry="updated")``, large movements); MFEM stays on the packing's geometry.
"""
import json
import sys
import time
import warnings

import numpy as np

import grainpolar as gp
from grainpolar.boundary import Support
from grainpolar.generate import deposited_disks
from grainpolar.laws import ContactLaw
from grainpolar.mfem.fitted import surface_mesh
from grainpolar.mfem.stepping import solve_mfem_steps
from grainpolar.stepping import GravityLoad, RigidFooting, Stage, solve_steps

args = [a for a in sys.argv[1:] if not a.startswith("--")]
flags = sys.argv[1:]
kinematics = flags[flags.index("--kinematics") + 1] if "--kinematics" in flags else "affine"
if "--kinematics" in flags:
    args.remove(kinematics)
run_dem = "--no-dem" not in flags
fraction = float(flags[flags.index("--settlement") + 1]) if "--settlement" in flags else 0.02
if "--settlement" in flags:
    args.remove(flags[flags.index("--settlement") + 1])
reach = float(flags[flags.index("--reach") + 1]) if "--reach" in flags else 0.0
if "--reach" in flags:
    args.remove(flags[flags.index("--reach") + 1])
dem_geometry = flags[flags.index("--dem-geometry") + 1] if "--dem-geometry" in flags else "small"
if "--dem-geometry" in flags:
    args.remove(dem_geometry)
n = int(args[0])
steps = int(args[1]) if len(args) > 1 else 10
meshes = args[2] if len(args) > 2 else "4x4:1,8x8:1,16x16:1,8x8:2,6x6:3"
width = 1.2 * np.sqrt(n)
p = deposited_disks(n, width, seed=1)
c = gp.detect_contacts(p, 0.01)
sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom"), Support({"ux": 0.0, "rot": 0.0}, side="left"),
       Support({"ux": 0.0}, side="right")]
stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear", release=1),
          Stage(steps, supports=sup, footing=RigidFooting(fraction * width, side="top", start=0, stop=width / 8))]
law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1, reach=reach)
warnings.simplefilter("ignore")


def summary(res, seconds):
    T = res.table
    on = T["stage"] == 1
    k = int(np.argmax(T["load"][on])) if on.any() else None
    return {"seconds": round(seconds, 2), "steps_done": int(on.sum()), "solves": int(T["iterations"].sum()),
            "peak_load": float(T["load"][on][k]) if k is not None else None,
            "settlement_at_peak": float(T["settlement"][on][k]) if k is not None else None,
            "final_load": float(T["load"][-1]) if len(T) else None, "stopped": res.stopped,
            "new_contacts": int(T["new_contacts"][-1]) if len(T) else 0}


out = {"particles": int(p.n), "contacts": int(c.n), "footing_steps": steps, "settlement": fraction * width,
       "kinematics": kinematics, "reach": reach, "dem_geometry": dem_geometry}
out["dem"] = {"peak_load": None, "seconds": None}
if run_dem:
    t0 = time.perf_counter()
    dem = solve_steps(p, c, law, stages, rtol=1e-8, geometry=dem_geometry)
    out["dem"] = summary(dem, time.perf_counter() - t0)
for spec in meshes.split(","):
    shape, order = spec.split(":")
    nx, ny = (int(v) for v in shape.split("x"))
    mesh = surface_mesh(p, (nx, ny), int(order))
    t0 = time.perf_counter()
    try:
        res = solve_mfem_steps(p, c, law, mesh, stages, kinematics=kinematics, rtol=1e-8)
        row = summary(res, time.perf_counter() - t0)
        t0 = time.perf_counter()
        free = solve_mfem_steps(p, c, law, mesh, stages, kinematics=kinematics, rotation=False, rtol=1e-8)
        row["no_rotation"] = summary(free, time.perf_counter() - t0)
        row["nodal_dofs"] = int(mesh.num_nodes * 3)
        if row["peak_load"] and out["dem"]["peak_load"]:
            row["peak_over_dem"] = round(row["peak_load"] / out["dem"]["peak_load"], 4)
        if out["dem"]["seconds"]:
            row["dem_seconds_over_mfem"] = round(out["dem"]["seconds"] / row["seconds"], 2)
    except Exception as exc:  # a mesh that cannot hold the packing: say so and go on
        row = {"error": f"{type(exc).__name__}: {exc}"}
    out[f"mfem {spec}"] = row
print(json.dumps(out, indent=1))
