"""YADE's side of the frictional footing comparison (issue 13, "External check"); run by hand.

    cd benchmarks/yade_footing && python problem.py          # packing.csv, problem.json (grainpolar)
    yade -nx -j1 footing_yade.py CASE [INCREMENTS] [DAMPING] [MOVE_STEPS] [RTOL] [RESET] [TAG] [STIFF] [COLLIDE] [FOLDER]

CASE is ``mu0.5`` (tension off, friction 0.5) or ``roll0.1`` (the same and rolling
resistance 0.1); the defaults are 50 increments, damping 0.5, 1000 steps a move,
an out-of-balance tolerance of 1e-4 and the rest lengths put back every step
(RESET); TAG is a suffix of the output files; STIFF (default 1) multiplies every
stiffness and divides the settlement, the CSV's settlements multiplied back (a
small-displacement model gives the same curve: what changes is YADE's geometry); COLLIDE = 1 keeps the
collider alive from the law's switch-on, so that YADE makes the contacts the moving packing
closes (grainpolar's growing network, ``compare.py --reach``), each with the law's springs set
within ``NEW_CONTACTS`` steps of its detection (its gap still open) and closing at gap 0; FOLDER
(default this one) holds the ``packing.csv`` and ``problem.json`` to solve and gets the output
files (``deposit.py`` writes the deposited footings of ``stepping_footing_scale.py`` so; their
``problem.json`` also gives the ``settlement`` and the rows whose rotation is held,
``rotation_held``).  INCREMENTS = 0 runs stage 1 only and
writes ``yade_gravity_CASE.json`` with the particles that have no equilibrium
under the law (see ``problem.UNSTABLE``).  It writes ``yade_curve_CASE.csv``
(settlement, load and per record the out-of-balance, the sliding, open, rolling
and detached contact counts, the time steps and seconds of the increment, and the
contacts within 1 % of the sliding and rolling cones) and ``yade_run_CASE.json`` (wall times, steps,
time step).  Needs Debian's ``yade`` (2023.02a here; ``apt-get install yade``),
not grainpolar: the problem comes from ``problem.py``'s constants and the files it writes.

How the model is made to be grainpolar's (see README.md):

* disks are spheres in the plane z = 0 with z and the rotations about x and y
  blocked; weights ``pi r^2 rho g`` as permanent forces; masses ``pi r^2 rho`` and
  inertias raised to ``m (g_t + k_s r^2) / k_n`` where that is larger than a disk's
  (masses only set the dynamics, not the static states); the particles
  ``solve_steps`` leaves out (fewer than 3 contacts) are fixed and get no contact;
* contacts: exactly the pairs of ``problem.json``, made once by
  ``utils.createInteraction``; the collider is dead, so YADE makes no new contact
  (with COLLIDE = 1 it is alive from the law's switch-on, the left-out particles
  masked out of it);
  the material and every interaction are non-fragile (Ip2 with ``setCohesionNow``
  would set ``fragile`` again at the first step, and a fragile contact in tension
  is erased), so none is ever erased (checked after every rest);
* ``Law2_ScGeom6D_CohFrictPhys_CohesionMoment`` (incremental form) with
  ``k_n, k_s, k_r = g_t`` and ``ktw = 0`` set on every interaction, the rest
  length at the initial gap (``unp`` = initial penetration depth, ``unpMax < 0``)
  and the contact point in the middle of the gap (``avoidGranularRatcheting = False``);
* no tension (``normalAdhesion = 0``): YADE's law then moves the rest length
  with an opening contact (``unp = un``, its "normal plasticity"), so that it would
  close early; a PyRunner puts every ``unp`` back to its initial value every RESET
  steps and at the end of every rest, which gives grainpolar's
  ``f_n = k_n max(0, u_n - unp0)`` at every recorded state;
* Coulomb: ``tangensOfFrictionAngle = mu``, ``shearAdhesion = 0``; an open
  contact's shear and moment are returned to zero (``maxRollPl >= 0``);
* rolling: ``maxRollPl = eta r*`` (harmonic mean radius, grainpolar's; YADE's
  Ip2 would set ``eta min(r_i, r_j)``); without rolling resistance
  ``maxRollPl = 1e6``: the moment never yields on a closed contact but is zero on an open one;
* stage 1: gravity with the linear springs (unlimited adhesion, no friction
  limit) relaxed to rest, the law switched on and relaxed again, as
  ``Stage(law="linear")`` then its release;
* stage 2: the footing particles are fixed (rough: no sideways movement, no
  rotation) and moved down by ``0.02 L`` in INCREMENTS equal moves of MOVE_STEPS
  time steps each, each followed by a rest (footing held) until the largest
  out-of-balance force of a free DOF is below RTOL times the mean normal contact
  force (particles with no closed contact, in free fall, left out and counted as
  ``detached``); then the load (the contact forces on the footing particles less
  their weight) is recorded.
"""

import json
import math
import os
import sys
import time

import numpy as np
from yade import O, utils
from yade.wrapper import (
    Bo1_Sphere_Aabb,
    CohFrictMat,
    ForceResetter,
    Ig2_Sphere_Sphere_ScGeom6D,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_CohFrictMat_CohFrictMat_CohFrictPhys,
    Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
    NewtonIntegrator,
    PyRunner,
)

HERE = os.path.dirname(os.path.abspath(sys.argv[0])) if sys.argv and sys.argv[0].endswith(".py") else os.getcwd()
sys.path.insert(0, HERE)
import problem as P  # constants only: YADE's Python has no grainpolar

args = sys.argv[1:]
CASE = args[0] if args else "mu0.5"
INCREMENTS = int(args[1]) if len(args) > 1 else 50
DAMPING = float(args[2]) if len(args) > 2 else 0.5
MOVE_STEPS = int(args[3]) if len(args) > 3 else 1000
RTOL = float(args[4]) if len(args) > 4 else 1e-4
RESET = int(args[5]) if len(args) > 5 else 1
TAG = args[6] if len(args) > 6 else ""  # suffix of the output files (sensitivity runs)
# STIFF: every stiffness times STIFF and the settlement over STIFF.  Under small displacements (grainpolar)
# the load at settlement s / STIFF is then the load at s: the change is YADE's geometric nonlinearity.
STIFF = float(args[7]) if len(args) > 7 else 1.0
COLLIDE = bool(int(args[8])) if len(args) > 8 else False
NEW_CONTACTS = 50  # steps between looks for the collider's new interactions (a 1 % gap takes ~1000 steps to close)
FOLDER = os.path.abspath(args[9]) if len(args) > 9 else None
KN, KS, GT = P.KN * STIFF, P.KS * STIFF, P.GT * STIFF
if CASE not in P.CASES:
    sys.exit(f"footing_yade.py: CASE must be one of {sorted(P.CASES)}, got {CASE!r}")
ROLL = P.CASES[CASE]["rolling"]
NO_YIELD = 1e6  # maxRollPl without rolling resistance: zero moment when open, never yields when closed
CHECK = 200  # steps between out-of-balance checks
MAX_REST = 100_000  # steps a rest may take

t_wall = time.time()
OUT = FOLDER or HERE
data = np.loadtxt(os.path.join(OUT, "packing.csv"), delimiter=",", skiprows=1)
with open(os.path.join(OUT, "problem.json")) as fh:
    prob = json.load(fh)
SETTLEMENT = float(prob.get("settlement", P.SETTLEMENT))
n = data.shape[0]
radius = data[:, 2]
pairs = np.array(prob["contacts"], dtype=int)
removed = np.zeros(n, dtype=bool)
removed[prob["removed"]] = True
footing = np.array(prob["footing"], dtype=int)

mat = O.materials.append(
    CohFrictMat(young=1e6, poisson=0.4, density=P.DENSITY, frictionAngle=math.atan(P.MU), isCohesive=False,
                fragile=False, momentRotationLaw=True, etaRoll=-1.0, etaTwist=-1.0)
)
for x, y, r in data:
    O.bodies.append(utils.sphere((x, y, 0.0), r, material=mat))

# blocked DOFs: x, y free unless a support holds them; rotation z free
bx = np.zeros(n, dtype=bool)
by = np.zeros(n, dtype=bool)
bx[prob["bottom"]] = by[prob["bottom"]] = True
bx[prob["left"]] = bx[prob["right"]] = True
rz = np.zeros(n, dtype=bool)
rz[prob.get("rotation_held", [])] = True


def block(k, extra=""):
    s = "zXY" + ("x" if bx[k] else "") + ("y" if by[k] else "") + ("Z" if rz[k] else "") + extra
    O.bodies[k].state.blockedDOFs = "".join(sorted(set(s)))


for k in range(n):
    block(k, "xyZ" if removed[k] else "")
    if removed[k]:
        O.bodies[k].mask = 0  # out of the model: no collider's contact either (grainpolar's removed particles)

law = Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, always_use_moment_law=True)
O.engines = [
    ForceResetter(),
    # dead: no contact is ever added (COLLIDE: alive from the switch-on, boxes as wide as the detection's reach)
    InsertionSortCollider([Bo1_Sphere_Aabb(aabbEnlargeFactor=1.0 + P.TOL)], dead=True),
    PyRunner(command="reset_unp()", iterPeriod=RESET, label="unp_reset", dead=True),
    PyRunner(command="take_new_contacts()", iterPeriod=NEW_CONTACTS, label="new_contacts", dead=True),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=1.0 + P.TOL, avoidGranularRatcheting=False)],
        # no cohesion from Ip2 (with setCohesionNow it would set fragile and the adhesions again at the
        # first step): every parameter is set below on each interaction
        [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=False, setCohesionOnNewContacts=False)],
        [law],
    ),
    NewtonIntegrator(damping=DAMPING, gravity=(0, 0, 0)),
]
O.dt = 1e-12
inters = [utils.createInteraction(int(a), int(b)) for a, b in pairs]
n_given = len(inters)  # the problem's contacts (COLLIDE adds to inters)
phys = [i.phys for i in inters]
geoms = [i.geom for i in inters]
unp0 = [g.penetrationDepth for g in geoms]  # rest length at the initial gap
rstar = 2 * radius[pairs[:, 0]] * radius[pairs[:, 1]] / (radius[pairs[:, 0]] + radius[pairs[:, 1]])
for p, u in zip(phys, unp0):
    p.kn, p.ks, p.kr, p.ktw = KN, KS, GT, 0.0
    p.unp, p.unpMax = u, -1e30
    p.fragile = False
    p.momentRotationLaw = True
    p.normalForce = p.shearForce = p.moment_bending = p.moment_twist = (0, 0, 0)
print(f"{len(inters)} contacts, {int(removed.sum())} particles left out")


def set_linear():
    """The linear springs: nothing opens, slides or rolls."""
    for p in phys:
        p.normalAdhesion = p.shearAdhesion = 1e30
        p.tangensOfFrictionAngle = 0.0
        p.cohesionBroken = False
        p.maxRollPl = p.maxTwistPl = -1.0


def set_law():
    """The contact law: no tension, Coulomb mu, rolling eta r* (or a moment that never yields)."""
    for p, rs in zip(phys, rstar):
        p.normalAdhesion = p.shearAdhesion = 0.0
        p.tangensOfFrictionAngle = P.MU
        p.cohesionBroken = True
        p.maxRollPl = ROLL * rs if ROLL is not None else NO_YIELD
        p.maxTwistPl = -1.0


def reset_unp():
    for p, u in zip(phys, unp0):
        p.unp = u


known = {(min(int(a), int(b)), max(int(a), int(b))) for a, b in pairs}


def take_new_contacts():
    """The collider's new interactions (COLLIDE): the law's springs and limits, rest length at gap 0, as
    grainpolar's grown watched pairs; added to the lists every other function reads."""
    global pairs, rstar
    new = []
    for i in O.interactions:
        if not i.isReal:
            continue
        key = (min(i.id1, i.id2), max(i.id1, i.id2))
        if key in known:
            continue
        known.add(key)
        p = i.phys
        p.kn, p.ks, p.kr, p.ktw = KN, KS, GT, 0.0
        p.unp, p.unpMax = 0.0, -1e30
        p.fragile = False
        p.momentRotationLaw = True
        rs = 2 * radius[key[0]] * radius[key[1]] / (radius[key[0]] + radius[key[1]])
        p.normalAdhesion = p.shearAdhesion = 0.0
        p.tangensOfFrictionAngle = P.MU
        p.cohesionBroken = True
        p.maxRollPl = ROLL * rs if ROLL is not None else NO_YIELD
        p.maxTwistPl = -1.0
        inters.append(i)
        phys.append(p)
        geoms.append(i.geom)
        unp0.append(0.0)
        new.append((key, rs))
    if new:
        pairs = np.vstack([pairs, np.array([k for k, _ in new], dtype=int)])
        rstar = np.concatenate([rstar, [r for _, r in new]])


# masses only set the dynamics (the static states do not depend on them): the disks' masses, and
# inertias raised so that no rotational mode is faster than the translational ones; the time step
# a quarter of sqrt(m_min / k_n) (about a tenth of the critical one on six contacts)
m = P.DENSITY * np.pi * radius**2
inertia = np.maximum(0.5 * m * radius**2, m * (GT + KS * radius**2) / KN)
for b, mk, ik in zip(O.bodies, m, inertia):
    b.state.mass = float(mk)
    b.state.inertia = (float(ik),) * 3
O.dt = 0.25 * float(np.sqrt(m.min() / KN))
weight = P.DENSITY * P.G * np.pi * radius**2
live = np.flatnonzero(~removed)
for k in live:
    O.forces.setPermF(int(k), (0.0, -float(weight[k]), 0.0))


def free_masks():
    fx = ~bx & ~removed
    fy = ~by & ~removed
    fr = ~removed & ~rz
    for mask in (fx, fy, fr):
        mask[footing_fixed] = False
    return fx, fy, fr


footing_fixed = np.zeros(n, dtype=bool)


def detached():
    """Particles none of whose contacts is closed (bool (n,)): in free fall, no static equilibrium."""
    un = np.array([g.penetrationDepth for g in geoms]) - np.array(unp0)
    closed = un >= 0
    count = np.bincount(pairs[closed, 0], minlength=n) + np.bincount(pairs[closed, 1], minlength=n)
    return (count == 0) & ~removed


def out_of_balance():
    """Largest force (torque / mean radius) on a free DOF over the mean normal contact force.

    Detached particles (:func:`detached`) are left out.
    """
    fx, fy, fr = free_masks()
    gone = detached()
    fx, fy, fr = fx & ~gone, fy & ~gone, fr & ~gone
    f = np.array([O.forces.f(int(k)) for k in range(n)])
    t = np.array([O.forces.t(int(k))[2] for k in range(n)])
    fn = np.array([p.normalForce.norm() for p in phys])
    scale = fn.mean() if fn.mean() > 0 else 1.0
    worst = max(np.abs(f[fx, 0]).max(initial=0), np.abs(f[fy, 1]).max(initial=0),
                np.abs(t[fr]).max(initial=0) / radius.mean())
    return worst / scale


def rest(tol, max_steps=MAX_REST):
    """Run (at least CHECK steps) until the out-of-balance is below tol; returns (steps, out-of-balance).

    At the end every rest length is put back (``reset_unp``) and the law evaluated
    once more, so that the recorded forces are those of grainpolar's no-tension law.
    """
    steps = 0
    while True:
        O.run(CHECK, True)
        steps += CHECK
        res = out_of_balance()
        if res <= tol or steps >= max_steps:
            reset_unp()
            O.run(1, True)
            steps += 1
            res = out_of_balance()
            if res <= tol or steps >= max_steps:
                check_contacts()
                return steps, res


def check_contacts():
    if COLLIDE:  # the collider's interactions made since its last look are contacts too
        take_new_contacts()
    real = O.interactions.countReal()
    if real != len(inters):
        sys.exit(f"footing_yade.py: {len(inters) - real} contact(s) were erased (expected {len(inters)})")


def counts(slack=1e-6):
    """Sliding, open and rolling contacts (sliding / rolling: within ``slack`` of their cone)."""
    fn = np.array([p.normalForce.norm() for p in phys])
    fs = np.array([p.shearForce.norm() for p in phys])
    mb = np.array([p.moment_bending.norm() for p in phys])
    un = np.array([g.penetrationDepth for g in geoms]) - np.array(unp0)
    opened = un < 0
    sliding = ~opened & (fs >= P.MU * fn * (1 - slack)) & (fn > 0)
    cap = (ROLL * rstar if ROLL is not None else NO_YIELD) * fn
    rolling = ~opened & (mb >= cap * (1 - slack)) & (fn > 0)
    return int(sliding.sum()), int(opened.sum()), int(rolling.sum())


def near_cone():
    """Sliding and rolling contacts within 1 % of their cone (the damped rests leave many just inside)."""
    sl, _, ro = counts(1e-2)
    return sl, ro


def positions():
    return np.array([O.bodies[int(k)].state.pos for k in range(n)])[:, :2]


# stage 1: gravity with the linear springs, then the law switched on
set_linear()
t0 = time.time()
s1, r1 = rest(1e-7)
print(f"stage 1, linear: {s1} steps, out-of-balance {r1:.1e}, {time.time() - t0:.1f} s")
x_linear = positions()
set_law()
O.engines[2].dead = False  # unp reset
if COLLIDE:  # from the switch-on, as grainpolar's network grows on the updated geometry
    O.engines[1].dead = False
    O.engines[3].dead = False
t1 = time.time()
s2, r2 = rest(RTOL)
moved = np.linalg.norm(positions() - x_linear, axis=1)
# particles with no equilibrium under the law (fixed contacts, no tension): they slide off or fall
unstable = np.flatnonzero(detached() | (moved > 0.1 * radius))
print(f"stage 1, law on: {s2} steps, out-of-balance {r2:.1e}, {time.time() - t1:.1f} s, "
      f"sliding/open/rolling {counts()}, unstable (ids) {[prob['ids'][k] for k in unstable]}")
t_gravity = time.time() - t0
if INCREMENTS == 0:
    info = {"case": CASE, "unstable_ids": [prob["ids"][k] for k in unstable], "steps": int(O.iter),
            "seconds_gravity": round(t_gravity, 2), "out_of_balance": r2}
    with open(os.path.join(OUT, f"yade_gravity_{CASE}.json"), "w") as fh:
        json.dump(info, fh, indent=1)
    print(json.dumps(info))
    sys.exit(0)

# stage 2: the rough rigid footing
footing_fixed[footing] = True
for k in footing:
    O.bodies[int(k)].state.blockedDOFs = "xyzXYZ"
    O.bodies[int(k)].state.vel = (0, 0, 0)
    O.bodies[int(k)].state.angVel = (0, 0, 0)
    O.forces.setPermF(int(k), (0.0, 0.0, 0.0))
w_footing = float(weight[footing].sum())
y0 = np.array([O.bodies[int(k)].state.pos[1] for k in footing])


def footing_load():
    return float(sum(O.forces.f(int(k))[1] for k in footing)) - w_footing


def footing_settlement():
    return float(np.mean(y0 - np.array([O.bodies[int(k)].state.pos[1] for k in footing])))


rows = [(0.0, footing_load(), r2, *counts(), int(detached().sum()), 0, 0.0, *near_cone())]
ds = SETTLEMENT / STIFF / INCREMENTS
v = ds / (MOVE_STEPS * O.dt)
t2 = time.time()
for inc in range(INCREMENTS):
    ts = time.time()
    for k in footing:
        O.bodies[int(k)].state.vel = (0, -v, 0)
    O.run(MOVE_STEPS, True)
    for k in footing:
        O.bodies[int(k)].state.vel = (0, 0, 0)
    steps, res = rest(RTOL)
    row = (footing_settlement() * STIFF, footing_load(), res, *counts(), int(detached().sum()), MOVE_STEPS + steps,
           time.time() - ts, *near_cone())
    rows.append(row)
    print(f"increment {inc + 1}: settlement {row[0]:.5f}, load {row[1]:.4f}, out-of-balance {res:.1e}, "
          f"sliding/open/rolling/detached {row[3:7]}, {row[7]} steps, {row[8]:.1f} s", flush=True)
t_footing = time.time() - t2

out = os.path.join(OUT, f"yade_curve_{CASE}{TAG}.csv")
with open(out, "w") as fh:
    fh.write("settlement,load,out_of_balance,sliding,open,rolling,detached,time_steps,seconds,sliding_1pc,rolling_1pc\n")
    for r in rows:
        fh.write(f"{r[0]:.10e},{r[1]:.10e},{r[2]:.3e},{r[3]},{r[4]},{r[5]},{r[6]},{r[7]},{r[8]:.3f},{r[9]},{r[10]}\n")
info = {
    "case": CASE, "yade": "2023.02a", "increments": INCREMENTS, "damping": DAMPING, "move_steps": MOVE_STEPS,
    "rtol": RTOL, "unp_reset_period": RESET, "stiffness_scale": STIFF, "dt": O.dt, "time_steps": int(O.iter), "contacts": n_given,
    "seconds_gravity": round(t_gravity, 2), "seconds_footing": round(t_footing, 2),
    "seconds_total": round(time.time() - t_wall, 2), "peak_load": max(r[1] for r in rows),
    "collide": COLLIDE, "contacts_at_end": len(inters),
    "unstable_after_gravity_ids": [prob["ids"][k] for k in unstable],
}
with open(os.path.join(OUT, f"yade_run_{CASE}{TAG}.json"), "w") as fh:
    json.dump(info, fh, indent=1)
print(json.dumps(info))
