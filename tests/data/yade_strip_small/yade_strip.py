"""Make yade_result.csv: the strip-load problem of case.toml solved by YADE.

Run by hand, not in CI (it needs Debian's `yade` package, `apt-get install yade`):

    cd tests/data/yade_strip_small && yade -nx -j1 yade_strip.py [OUT.csv]

It writes OUT.csv (default yade_result.csv) with columns id,ux,uy,rot: the static
movements of the 159 disks of packing.csv under the loads and supports of case.toml.

The model is the one grainpolar solves exactly (see README.md):

* disks are spheres in the plane z = 0 with the out-of-plane DOFs blocked (z, rotation
  about x and y);
* contacts are the pairs with d <= (r_i + r_j)(1 + 0.01), found once
  (interactionDetectionFactor 1.01), cohesive and never breaking or sliding
  (Law2_ScGeom6D_CohFrictPhys_CohesionMoment with unlimited adhesion), with
  k_n = 1000, k_s = 400 and rolling stiffness k_r = g_t = 100 set on every interaction and
  the rest length at the initial gap (unp = initial penetration depth);
* avoidGranularRatcheting=False: the relative movement is taken at the contact point in
  the middle of the gap, as in grainpolar;
* the loads are scaled by 1e-4 (small movements: the geometric nonlinearity of the dynamics
  stays near 1e-8 of the answer), relaxed by Cundall's non-viscous damping until the
  movements stop changing, and the movements scaled back by 1e4.
"""

import sys

import numpy as np
from yade import O, utils
from yade.wrapper import (
    CohFrictMat,
    ForceResetter,
    Ig2_Sphere_Sphere_ScGeom6D,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_CohFrictMat_CohFrictMat_CohFrictPhys,
    Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
    Bo1_Sphere_Aabb,
    NewtonIntegrator,
)

KN, KS, GT = 1000.0, 400.0, 100.0
TOL = 0.01  # contact tolerance of case.toml
SCALE = 1e-4  # load scale
LEFT = [10, 21, 36, 71, 88, 92, 121, 145, 150, 158]  # ux = 0, rot = 0
RIGHT = [4, 33, 34, 42, 53, 79, 112, 128, 144]  # ux = 0
BASE = [4, 7, 23, 35, 49, 60, 62, 64, 89, 90, 97, 110]  # ux = uy = 0
LOADED = [158, 119, 157, 122, 155]
FY = [-24.547298524962407, -21.936022677894737, -25.27115500984961, -27.153211042293226, -1.0923127450000203]

out = sys.argv[1] if len(sys.argv) > 1 else "yade_result.csv"
data = np.loadtxt("packing.csv", delimiter=",", skiprows=1)
mat = O.materials.append(
    CohFrictMat(young=1e6, poisson=0.4, density=1.0, frictionAngle=1.5, isCohesive=True,
                normalCohesion=1e30, shearCohesion=1e30, momentRotationLaw=True, etaRoll=-1.0, etaTwist=-1.0)
)
for x, y, r in data:
    O.bodies.append(utils.sphere((x, y, 0.0), r, material=mat))
for b in O.bodies:
    b.state.blockedDOFs = "zXY"
for k in LEFT:
    O.bodies[k].state.blockedDOFs += "xZ"
for k in RIGHT:
    O.bodies[k].state.blockedDOFs += "x"
for k in BASE:
    O.bodies[k].state.blockedDOFs += "xy"
for b in O.bodies:
    b.state.blockedDOFs = "".join(sorted(set(b.state.blockedDOFs)))

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(aabbEnlargeFactor=1.0 + TOL)]),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=1.0 + TOL, avoidGranularRatcheting=False)],
        [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True, setCohesionOnNewContacts=False)],
        [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, always_use_moment_law=True)],
    ),
    NewtonIntegrator(damping=0.3, gravity=(0, 0, 0)),
]

# the dynamics' time step from the springs: the rotational mode is the stiffest
m = np.array([b.state.mass for b in O.bodies])
inertia = np.array([b.state.inertia[2] for b in O.bodies])
O.dt = 1e-12
O.step()  # make the interactions
inters = [i for i in O.interactions if i.isReal]
for i in inters:
    p = i.phys
    p.kn, p.ks, p.kr, p.ktw = KN, KS, GT, 0.0
    p.unp = i.geom.penetrationDepth  # rest length at the initial gap: no initial force
    p.normalAdhesion = p.shearAdhesion = 1e30
    p.tangensOfFrictionAngle = 1e30
    p.maxRollPl = p.maxTwistPl = -1.0
    p.cohesionBroken = False
    p.fragile = False
    p.normalForce = p.shearForce = p.moment_bending = p.moment_twist = (0, 0, 0)
print(f"{len(inters)} contacts")
assert len(inters) == 292, "expected the 292 contacts of case.toml"
radius = data[:, 2]
z = 4.0  # coordination bound of the stiffness estimate
O.dt = 0.2 * min(np.sqrt(m / (z * KN)).min(), np.sqrt(inertia / (z * (GT + KS * radius**2))).min())

for k, fy in zip(LOADED, FY):
    O.forces.setPermF(k, (0.0, SCALE * fy, 0.0))

x0 = np.array([b.state.pos for b in O.bodies])


def movements():
    u = np.array([b.state.pos for b in O.bodies]) - x0
    rot = np.array([b.state.rot()[2] for b in O.bodies])
    return np.column_stack([u[:, 0], u[:, 1], rot]) / SCALE


prev = movements()
for chunk in range(2000):
    O.run(2000, True)
    now = movements()
    change = np.abs(now - prev).max() / np.abs(now[:, :2]).max()
    prev = now
    if chunk % 10 == 0:
        print(f"step {O.iter}: relative change over 2000 steps {change:.2e}")
    if change < 1e-9:
        break
print(f"step {O.iter}: relative change over 2000 steps {change:.2e}")
with open(out, "w") as fh:
    fh.write("id,ux,uy,rot\n")
    for k, (ux, uy, rz) in enumerate(prev):
        fh.write(f"{k},{ux:.10e},{uy:.10e},{rz:.10e}\n")
print(f"wrote {out}")
