"""Cost of the stepping DEM on a deposited strip footing: time, memory, solves per step.

python benchmarks/stepping_footing_scale.py N [STEPS] [ROLLING] [RTOL] [MAX_ITER] [CSV] [MAX_DETACHED] [REACH] [SOLVER] [GEOMETRY] [STABILIZE]

A packing of N disks deposited under gravity (``deposited_disks``, width sqrt(N) * 1.2, seed 1),
springs k_n = 1e5, k_s = 4e4, g_t = 1e3, no tension, friction 0.5, rolling ROLLING (default 0.1);
MAX_DETACHED: the fraction of particles that may be detached (default the solver's; 0: none, a step
that would detach one is cut instead); REACH: ``ContactLaw(reach=...)``, the pairs within
``(1 + REACH)(r_i + r_j)`` become contacts when their gap closes (default 0: the network is fixed);
SOLVER: ``auto`` (default: PARDISO's LU where pypardiso works), ``pardiso`` or ``superlu``; GEOMETRY:
``small`` (default) or ``updated`` (``solve_steps(geometry=...)``: the contacts rebuilt at the moved packing after
each step); STABILIZE: ``solve_steps(stabilize=...)``, the viscous stabilization (default 0: none).  Gravity (density 1, g = 10) as a linear prestress stage with the law switched on, then a rough
rigid footing on the top's first eighth pushed down by 2 % of the width in STEPS steps (default
20); equilibrium to RTOL (default 1e-8) in at most MAX_ITER solves a step (default: the
solver's).  Prints JSON: particles, contacts, DOFs, steps done, solves (total, per step: mean and
largest), cuts, detached particles, why it stopped (null: it did not), the seconds of the
gravity stage and of the footing, seconds per footing step, peak RSS [MB], the final footing load,
the largest footing load and its settlement (stderr: a JSON line per converged step); CSV: a folder, where ``dem_steps.csv`` (one row per step) goes.
The issue's target: 1e5 disks, 100 steps, under 10 minutes on two cores.
"""
import json
import resource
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
from grainpolar.stepping import solve_steps  # noqa: E402

n = int(sys.argv[1])
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 20
rolling = float(sys.argv[3]) if len(sys.argv) > 3 else 0.1
rtol = float(sys.argv[4]) if len(sys.argv) > 4 else 1e-8
options = {"max_iter": int(sys.argv[5])} if len(sys.argv) > 5 and sys.argv[5] != "-" else {}
csv = sys.argv[6] if len(sys.argv) > 6 and sys.argv[6] != "-" else None
if len(sys.argv) > 7 and sys.argv[7] != "-":
    options["max_detached"] = float(sys.argv[7])
reach = float(sys.argv[8]) if len(sys.argv) > 8 and sys.argv[8] != "-" else 0.0
solver = sys.argv[9] if len(sys.argv) > 9 and sys.argv[9] != "-" else "auto"
geometry = sys.argv[10] if len(sys.argv) > 10 and sys.argv[10] != "-" else "small"
stabilize = float(sys.argv[11]) if len(sys.argv) > 11 else 0.0
width = 1.2 * np.sqrt(n)
t0 = time.perf_counter()
p = deposited_disks(n, width, seed=1)
c = gp.detect_contacts(p, 0.01)
t_pack = time.perf_counter() - t0
stages = packings.footing_stages(width, steps)
warnings.simplefilter("ignore")
t0 = time.perf_counter()


def step_line(row):  # one line per converged step on stderr, so that a long run shows where it is
    print(json.dumps({k: (round(float(row[k]), 6) if isinstance(row[k], (float, np.floating)) else row[k])
                      for k in ("stage", "load_factor", "settlement", "load", "iterations", "cuts", "new_contacts", "detached",
                               "viscous_force") if k in row}
                     | {"elapsed": round(time.perf_counter() - t0, 1)}), file=sys.stderr, flush=True)


law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=rolling, reach=reach)
res = solve_steps(p, c, law, stages, rtol=rtol, progress=step_line, solver=solver, geometry=geometry,
                  stabilize=stabilize, **options)
total = time.perf_counter() - t0
T = res.table
on = T["stage"] == 1
sec = T["seconds"]
print(json.dumps({
    "particles": int(p.n), "contacts": int(c.n), "dofs": int(3 * p.n), "footing_steps_asked": steps,
    "steps_done": int(on.sum()), "solves": int(T["iterations"].sum()),
    "solves_per_footing_step_mean": float(T["iterations"][on].mean()) if on.any() else None,
    "solves_per_footing_step_max": int(T["iterations"][on].max()) if on.any() else None,
    "cuts": int(T["cuts"].sum()), "detached": int(res.detached.size), "stopped": res.stopped,
    "seconds_packing_and_contacts": round(t_pack, 2), "seconds_gravity": round(float(sec[~on].sum()), 2),
    "seconds_footing": round(float(sec[on].sum()), 2), "seconds_total": round(total, 2),
    "seconds_per_footing_step": round(float(sec[on].mean()), 3) if on.any() else None,
    "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    "final_load": float(T["load"][-1]) if len(T) else None,
    "rtol": rtol, **options, "reach": reach, "solver": solver, "geometry": geometry, "stabilize": stabilize,
    "lu": res.extra["lu"],
    "factorizations": res.extra["factorizations"], "superlu_fallbacks": res.extra["superlu_fallbacks"],
    "watched": int(res.extra["watched"].sum()) if "watched" in res.extra else 0,
    "grown_pairs": int(res.extra["grown"].shape[1]) if "grown" in res.extra else 0,
    "new_contacts": int(T["new_contacts"][-1]) if len(T) else 0,
    "peak_load": float(T["load"][on].max()) if on.any() else None,
    "settlement_at_peak": float(T["settlement"][on][np.argmax(T["load"][on])]) if on.any() else None,
    "load_factor_reached": float(T["load_factor"][on][-1]) if on.any() else None,
    "viscous_force_max": float(T["viscous_force"][on].max()) if on.any() else None,
    "viscous_dissipation_over_work": float(T["viscous_dissipation"][-1] / T["work"][-1]) if len(T) and T["work"][-1] else None,
}, indent=1))
if csv:
    from grainpolar.stepping.table import write_steps_csv

    Path(csv).mkdir(parents=True, exist_ok=True)
    write_steps_csv(csv, T)
