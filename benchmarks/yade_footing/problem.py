"""The frictional strip footing compared with YADE (issue 13, "External check"): one definition for both sides.

The constants below are read by both ``footing_yade.py`` (YADE's Python, which
has no grainpolar: it reads them and the files that :func:`write` makes) and
``compare.py`` (grainpolar's ``solve_steps``).  The grainpolar objects are
built by the functions, which import grainpolar lazily.

Problem
-------
* 300 disks, ``random_disks(300, (0, 0, L, L), seed=3)``, ``L = sqrt(300 pi 0.25 / 0.8)``
  (17.16); contacts ``detect_contacts(p, 0.01)`` (546), found once and never added to.
* Springs ``k_n = 1e5``, ``k_s = 4e4`` [force/length], rolling ``g_t = 1e3`` [force length/rad];
  rest length at the initial gap (no initial force).
* Law: ``tension = False``, ``friction = 0.5``; case ``mu0.5`` without rolling resistance
  (the rotation spring never yields, but an open contact carries no moment),
  case ``roll0.1`` with ``|m| <= 0.1 r* f_n`` (EPSD), ``r* = 2 r_i r_j / (r_i + r_j)``.
* Supports (particles within 0.05 diameters of the side): bottom ``ux = uy = 0``,
  left and right ``ux = 0``; rotations free.
* Stage 1: gravity, density 1 per unit area, ``g = 10`` (weight ``pi r^2 rho g``), to rest.
* Stage 2: a rough rigid footing on the top surface particles within ``x in [0, L/4]``
  (no sideways movement, no rotation), pushed down by ``0.02 L`` (0.343);
  the load is the footing's reaction less the weight of its particles (0 at the start).
* Particles with fewer than 3 contacts (counted again after each removal) and no
  support, and clusters no stage holds, are left out, as ``solve_steps`` does
  for a nonlinear law (:func:`removed` repeats its rule).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

N = 300
SEED = 3
SOLID_FRACTION = 0.8
L = math.sqrt(N * 0.25 * math.pi / SOLID_FRACTION)  # box side [length]
TOL = 0.01  # contact tolerance: d <= (r_i + r_j)(1 + TOL)
KN, KS, GT = 1e5, 4e4, 1e3
MU = 0.5
ETA = 0.1
DENSITY, G = 1.0, 10.0
SIDE_TOLERANCE = 0.05  # diameters, as solve_steps' default
FOOTING = (0.0, L / 4)  # interval of the footing along x on the top side
SETTLEMENT = 0.02 * L
MIN_CONTACTS = 3  # solve_steps' default for a nonlinear law in 2D when YADE ran (d + 1; now d): compare.py passes it
#: ids (rows of the generated packing) of particles taken out of the problem: after the linear gravity
#: stage they hang on contacts in tension, and once the law is on (no tension, fixed contacts) they have no
#: equilibrium and slide off or fall (found by ``footing_yade.py CASE 0``, repeated until none is left)
UNSTABLE: tuple[int, ...] = (14, 31, 48, 212, 229, 230, 231, 246, 247, 265, 281)

#: case name -> grainpolar.laws.ContactLaw options
CASES = {
    "mu0.5": {"tension": False, "friction": MU, "rolling": None},
    "roll0.1": {"tension": False, "friction": MU, "rolling": ETA},
}


def generate():
    """The 300 generated disks less ``UNSTABLE`` (ids kept: rows of the generated packing)."""
    from grainpolar.generate import random_disks

    p = random_disks(N, (0.0, 0.0, L, L), seed=SEED)
    return p.subset(~np.isin(p.ids, UNSTABLE))


def packing():
    """The packing both sides solve: ``packing.csv`` as :func:`write` left it (``generate()`` if absent).

    Reading the file keeps the comparison on YADE's packing even if the
    generator changes; compare.py says whether ``generate()`` still gives it.
    """
    from grainpolar.packing import Packing

    path = HERE / "packing.csv"
    if not path.exists():
        return generate()
    xyr = np.loadtxt(path, delimiter=",", skiprows=1)
    ids = json.loads((HERE / "problem.json").read_text())["ids"]
    return Packing(xyr[:, :2], xyr[:, 2], np.array([0.0, 0.0, L, L]), np.asarray(ids))


def contacts(p):
    """The contacts of ``p`` (tolerance ``TOL``)."""
    import grainpolar as gp

    return gp.detect_contacts(p, TOL)


def supports():
    """Bottom ``ux = uy = 0``, left and right ``ux = 0`` (grainpolar Supports)."""
    from grainpolar.boundary import Support

    return [
        Support({"ux": 0.0, "uy": 0.0}, side="bottom"),
        Support({"ux": 0.0}, side="left"),
        Support({"ux": 0.0}, side="right"),
    ]


def footing(settlement: float = SETTLEMENT):
    """The rough rigid footing of stage 2."""
    from grainpolar.stepping import RigidFooting

    return RigidFooting(settlement, side="top", start=FOOTING[0], stop=FOOTING[1], rough=True)


def law(case: str):
    """The contact law of a case (``"mu0.5"`` or ``"roll0.1"``)."""
    import grainpolar as gp
    from grainpolar.laws import ContactLaw

    if case not in CASES:
        msg = f"case: expected one of {sorted(CASES)}, got {case!r}"
        raise ValueError(msg)
    return ContactLaw(gp.Springs(KN, KS, GT), **CASES[case])


def stages(footing_steps: int, gravity_steps: int = 2, release: int = 4):
    """Stage 1: linear pre-stress under gravity, the law switched on and released; stage 2: the footing."""
    from grainpolar.stepping import GravityLoad, Stage

    sup = supports()
    return [
        Stage(gravity_steps, loads=[GravityLoad(DENSITY, G)], supports=sup, law="linear", release=release),
        Stage(footing_steps, supports=sup, footing=footing()),
    ]


def removed(p, c) -> np.ndarray:
    """Particles left out, bool (N,): the rule of ``solve_steps`` for ``MIN_CONTACTS`` (kept in step by compare.py)."""
    from grainpolar.diagnose import contact_clusters

    held = np.zeros(p.n, dtype=bool)
    for s in supports():
        held[s.rows(p, SIDE_TOLERANCE)] = True
    held[footing().rows(p)] = True
    drop = np.zeros(p.n, dtype=bool)
    while True:
        live = ~drop[c.i] & ~drop[c.j]
        count = np.bincount(c.i[live], minlength=p.n) + np.bincount(c.j[live], minlength=p.n)
        weak = ~drop & (count < MIN_CONTACTS) & (~held | (count == 0))
        if not weak.any():
            break
        drop |= weak
    live = ~drop[c.i] & ~drop[c.j]
    n_cl, label = contact_clusters(p.n, c.i[live], c.j[live])
    cl_held = np.bincount(label, weights=held & ~drop, minlength=n_cl) > 0
    return drop | ~cl_held[label]


def write(folder: Path = HERE) -> dict:
    """Write ``packing.csv`` (x, y, r) and ``problem.json`` (contacts and particle sets) for YADE.

    Returns
    -------
    dict
        What ``problem.json`` holds: ``contacts`` ([i, j] pairs of kept particles),
        ``bottom``, ``left``, ``right``, ``footing``, ``removed`` (0-based rows of ``packing.csv``),
        ``ids`` (each row's id in the generated packing).
    """
    p = generate()
    c = contacts(p)
    drop = removed(p, c)
    keep_c = ~drop[c.i] & ~drop[c.j]
    sup = supports()
    data = {
        "n": int(p.n),
        "ids": p.ids.tolist(),
        "contacts": np.column_stack([c.i[keep_c], c.j[keep_c]]).tolist(),
        "bottom": sup[0].rows(p, SIDE_TOLERANCE).tolist(),
        "left": sup[1].rows(p, SIDE_TOLERANCE).tolist(),
        "right": sup[2].rows(p, SIDE_TOLERANCE).tolist(),
        "footing": footing().rows(p).tolist(),
        "removed": np.flatnonzero(drop).tolist(),
    }
    folder = Path(folder)
    np.savetxt(folder / "packing.csv", np.column_stack([p.centres, p.radii]), fmt="%.17g", delimiter=",",
               header="x,y,r", comments="")
    (folder / "problem.json").write_text(json.dumps(data, indent=None) + "\n")
    return data


if __name__ == "__main__":
    d = write()
    print(f"{d['n']} disks ({len(UNSTABLE)} unstable ones out), {len(d['contacts'])} contacts kept, {len(d['removed'])} removed, "
          f"footing {len(d['footing'])} particles, bottom {len(d['bottom'])}, left {len(d['left'])}, "
          f"right {len(d['right'])}")
