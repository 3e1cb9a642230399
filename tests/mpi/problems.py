"""The distributed tests' problems: packings whose partition cuts through supported and loaded particles.

Shared by the MPI driver (run under mpiexec) and the tests (the serial
reference), so both solve the same problem.
"""

from __future__ import annotations

import numpy as np

from grainpolar.boundary import PointLoad, PressureLoad, Support
from grainpolar.generate import random_disks, random_spheres
from grainpolar.springs import Springs

TOL = 0.02


def problem(dim: int, ranks: int):
    """A long box (the curve splits it across its length) with supports and loads on the cuts.

    Returns ``(packing, springs, supports, loads)``: the base fixed, the
    left side on rollers, a pressure on the top across the middle, and
    point forces and moments, and one more support, on particles that touch
    a particle of another rank.
    """
    from grainpolar.contacts import detect_contacts
    from grainpolar.parallel.partition import partition

    if dim == 2:
        pk = random_disks(2400, (0.0, 0.0, 120.0, 30.0), seed=3)
        springs = Springs(kn=1.0e5, ks=4.0e4, gt=50.0)
        fixed, roller = {"ux": 0.0, "uy": 0.0}, {"ux": 0.0}
        point = {"fx": 40.0, "fy": -25.0, "m": 5.0}
    else:
        pk = random_spheres(1500, (0.0, 0.0, 0.0, 24.0, 8.0, 8.0), seed=3)
        springs = Springs(kn=1.0e5, ks=4.0e4, gt=50.0)
        fixed, roller = {"ux": 0.0, "uy": 0.0, "uz": 0.0}, {"ux": 0.0}
        point = {"fx": 40.0, "fz": -25.0, "my": 5.0}
    owner = partition(pk.centres, ranks).owner(np.arange(pk.n))
    c = detect_contacts(pk, TOL)
    cut = owner[c.i] != owner[c.j]
    interface = np.unique(np.r_[c.i[cut], c.j[cut]])
    top, held = [], []
    for r in range(ranks):  # on every rank: loaded particles on a cut high up, held ones low down
        mine = interface[owner[interface] == r]
        by_height = mine[np.argsort(pk.centres[mine, 1])]
        top += list(by_height[-2:])
        held += list(by_height[2:3])
    top, held = np.array(top), np.array(held)
    x = pk.centres[:, 0]
    supports = [Support(fixed, side="bottom"), Support(roller, side="left"), Support({"uy": 0.0}, particles=held)]
    loads = [PressureLoad("top", 80.0, float(x.min() + 0.2 * np.ptp(x)), float(x.max() - 0.2 * np.ptp(x))),
             PointLoad(top, point)]
    return pk, springs, supports, loads
