"""MFEM with contact laws against a stepping DEM curve already computed: load ratios along the curve, cost.

python benchmarks/mfem_stepping_against_dem_curve.py N DEM_STEPS_CSV DEM_SECONDS [MESHES] [--marks S1,S2,...]

For packings where the DEM does not reach a peak (the 1e4-disk footing stops at a snap-through
under the footing before one), the MFEM curves are compared with the DEM's at chosen settlements
instead of peak against peak.  The packing, law (watched pairs, reach 0.1) and stages are those of
``stepping_footing_scale.py N 20 0.1 1e-8 80 CSV - 0.1 pardiso`` (at 1e4 the LU whose path gets
furthest: 0.61 of the stage), whose ``dem_steps.csv`` (in CSV) and total
seconds are the arguments.  MESHES: ``NXxNY:ORDER`` (default ``16x16:1,32x32:1,16x16:2,8x8:3``),
fitted to the deposit's top; each by the affine kinematics with and without rotation and by the
interpolated kinematics.  ``--marks``: settlements to compare at (default 0.48,0.96,1.44).  Prints
a JSON line per MFEM run (seconds, solves, settlement reached, MFEM load / DEM load at each mark,
DEM seconds / MFEM seconds, why it stopped), then the whole as JSON.
"""
import csv
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import packings  # noqa: E402

import grainpolar as gp  # noqa: E402
from grainpolar.generate import deposited_disks  # noqa: E402
from grainpolar.laws import ContactLaw  # noqa: E402
from grainpolar.mfem.fitted import surface_mesh  # noqa: E402
from grainpolar.mfem.stepping import solve_mfem_steps  # noqa: E402

flags = sys.argv[1:]
marks = (0.48, 0.96, 1.44)
if "--marks" in flags:
    k = flags.index("--marks")
    marks = tuple(float(v) for v in flags[k + 1].split(","))
    del flags[k:k + 2]
n, dem_csv, dem_seconds = int(flags[0]), flags[1], float(flags[2])
meshes = flags[3] if len(flags) > 3 else "16x16:1,32x32:1,16x16:2,8x8:3"

rows = [r for r in csv.DictReader(open(Path(dem_csv) / "dem_steps.csv" if Path(dem_csv).is_dir() else dem_csv))
        if r["stage"] == "1"]
ds = np.array([float(r["settlement"]) for r in rows])
dl = np.array([float(r["load"]) for r in rows])
marks = tuple(m for m in marks if m <= ds.max())
width = 1.2 * np.sqrt(n)
p = deposited_disks(n, width, seed=1)
c = gp.detect_contacts(p, 0.01)
stages = packings.footing_stages(width, 20)
law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1, reach=0.1)
warnings.simplefilter("ignore")
out = {"dem": {"loads_at": {m: float(np.interp(m, ds, dl)) for m in marks}, "seconds": dem_seconds,
               "settlement_reached": float(ds.max())}}
print(json.dumps(out["dem"]), flush=True)
for kinematics in ("affine", "interpolated"):
    for spec in meshes.split(","):
        shape, order = spec.split(":")
        nx, ny = (int(v) for v in shape.split("x"))
        mesh = surface_mesh(p, (nx, ny), int(order))
        for rotation in ((True, False) if kinematics == "affine" else (True,)):
            t0 = time.perf_counter()
            res = solve_mfem_steps(p, c, law, mesh, stages, rotation=rotation, rtol=1e-8, kinematics=kinematics)
            sec = time.perf_counter() - t0
            T = res.table
            on = T["stage"] == 1
            s, load = T["settlement"][on], T["load"][on]
            key = f"{kinematics} {spec} rotation {rotation}"
            out[key] = {"seconds": round(sec, 1), "solves": int(T["iterations"].sum()),
                        "settlement_reached": float(s.max()) if s.size else 0.0,
                        "over_dem_at": {m: round(float(np.interp(m, s, load)) / out["dem"]["loads_at"][m], 3)
                                        for m in marks if s.size and s.max() >= m},
                        "dem_seconds_over_mfem": round(dem_seconds / sec, 1), "stopped": res.stopped}
            print(json.dumps({key: out[key]}), flush=True)
print(json.dumps(out, indent=1))
