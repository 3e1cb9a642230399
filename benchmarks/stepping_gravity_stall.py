"""Gravity then a rigid footing on a random_disks packing: where the stepping DEM stops on a loose packing.

python benchmarks/stepping_gravity_stall.py CASE N [TANGENT_FLOOR] [MAX_ITER] [PRESTRESS] [FOOTING_STEPS]
PRESTRESS: 1 solves the gravity stage with the linear law (Stage(law="linear")), then switches the law on;
0 (default) starts the law from the stress-free state.
CASE: a (tension=False), b (tension=False, friction 0.5), c (friction 0.5, rolling 0.1),
d (all three), l (linear law, the baseline that converges). Prints step, stage, iterations, cuts, residual, sliding, open, rolling, load.

Measured (17 Dec, merit iteration, N = 400, MAX_ITER 80, 4 footing steps): with PRESTRESS = 1, case d
detaches 4 particles (1 %) that have no equilibrium once contacts open (random_disks packings are not
deposited: some particles hang on tension contacts), and a fifth runaway is a limit point at the switch-on;
with PRESTRESS = 0, the first step from the stress-free state does not converge (every limit is
proportional to a normal force that starts at zero).  Deposited packings (generate.deposited_disks) and
lattices run through (benchmarks/stepping_iterations.py, benchmarks/stepping_footing_scale.py).
"""
import sys, time, warnings
import numpy as np
import grainpolar as gp
from grainpolar.boundary import Support
from grainpolar.generate import random_disks
from grainpolar.laws import ContactLaw
from grainpolar.stepping import GravityLoad, RigidFooting, Stage, solve_steps
warnings.simplefilter("ignore")
case = sys.argv[1]; n = int(sys.argv[2]) if len(sys.argv) > 2 else 400
L = np.sqrt(n * 0.25 * np.pi / 0.8)
p = random_disks(n, (0, 0, L, L), seed=3)
c = gp.detect_contacts(p, 0.01)
kw = dict(a=dict(tension=False), b=dict(tension=False, friction=0.5), c=dict(friction=0.5, rolling=0.1),
          d=dict(tension=False, friction=0.5, rolling=0.1), l={})[case]
law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), **kw)
sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"), Support({"ux": 0.0}, side="right")]
pre = len(sys.argv) > 5 and sys.argv[5] == "1"
nf = int(sys.argv[6]) if len(sys.argv) > 6 else 4
st = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear" if pre else None),
      Stage(nf, supports=sup, footing=RigidFooting(0.002 * L, side="top", start=0, stop=L / 4))]
t = time.time()
res = solve_steps(p, c, law, st, rtol=1e-8, max_iter=int(sys.argv[4]) if len(sys.argv) > 4 else 40, tangent_floor=float(sys.argv[3]) if len(sys.argv) > 3 else 1e-9, progress=lambda r: print(r["step"], r["stage"], r["iterations"], r["cuts"], f'{r["residual"]:.1e}', r["sliding"], r["open"], r["rolling"], f'{r["load"]:.4g}', flush=True))
T = res.table
if len(T):
    bal = np.abs(T["work"] - T["stored_energy"] - T["dissipated_energy"]) / np.abs(T["work"]).max()
    print("max |work - stored - dissipated| / max work:", f"{bal.max():.2e}", "max residual", f"{T['residual'].max():.1e}")
print("stopped:", res.stopped, "removed", res.removed.sum(), "time", time.time() - t)
