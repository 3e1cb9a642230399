"""Gravity-deposited disks (generate.deposited_disks): solid fraction, coordination and time.

python benchmarks/deposition.py [--spheres] [--gravity N]

Prints one row per (N, width, trials): CPU seconds, the solid fraction with the box up to the
highest disk, the bulk solid fraction (centres 5 above the floor to 10 below the top), the
coordination 2C/N at contact tolerance 0.01 and at 1e-9, and the share of disks resting wedged
(a support above the centre).  ``--gravity N`` then loads N deposited disks and N random_disks
by their weight with the static stepping DEM (friction 0.5, with and without tension; walls and
floor held) and prints how each run ends and the mechanism warnings it gave.  ``--spheres``
adds deposited_spheres: 2000 in an 8 x 8 box (k = 1, 4) and 8000 equal spheres in a 20 x 20 box,
whose interior (2 from the walls, 3 above the floor, 5 below the top) should fill about 0.582
(Visscher & Bolsterli 1972); about a minute.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

import grainpolar as gp
from grainpolar.generate import (
    RadiusDistribution,
    deposited_disks,
    deposited_spheres,
    random_disks,
)

ROWS = [(2000, 40.0, 1), (2000, 40.0, 4), (2000, 40.0, 16), (20000, 40.0, 1), (20000, 100.0, 1), (20000, 400.0, 1)]


def bulk_fraction(p) -> float:
    y = p.centres[:, 1]
    lo, hi = 5.0, p.box[3] - 10.0
    m = (y > lo) & (y < hi)
    return float(np.pi * np.sum(p.radii[m] ** 2) / (p.box[2] * (hi - lo)))


def wedged_share(p) -> float:
    """Disks touching an earlier disk whose centre is above theirs (rows are in deposition order)."""
    c = gp.detect_contacts(p, 1e-9)
    upper = np.maximum(c.i, c.j)
    lower = np.minimum(c.i, c.j)
    above = p.centres[lower, 1] > p.centres[upper, 1]
    return float(np.unique(upper[above]).size / p.n)


def table() -> None:
    print("N      width trials cpu_s  phi_box phi_bulk Z(0.01) Z(1e-9) wedged")
    for n, w, k in ROWS:
        t = time.process_time()
        p = deposited_disks(n, w, seed=1, trials=k)
        cpu = time.process_time() - t
        z1 = 2 * gp.detect_contacts(p, 0.01).n / n
        z0 = 2 * gp.detect_contacts(p, 1e-9).n / n
        print(f"{n:<6d} {w:5.0f} {k:6d} {cpu:6.2f} {p.solid_fraction:7.4f} {bulk_fraction(p):8.4f} "
              f"{z1:7.3f} {z0:7.3f} {wedged_share(p):6.3f}", flush=True)


def gravity(n: int) -> None:
    from grainpolar.boundary import Support
    from grainpolar.laws import ContactLaw
    from grainpolar.stepping import GravityLoad, Stage, solve_steps

    width = float(np.sqrt(n * 0.25 * np.pi / 0.8))
    packings = {"deposited": deposited_disks(n, width, seed=1), "random": random_disks(n, (0, 0, width, width), seed=1)}
    sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    for name, p in packings.items():
        c = gp.detect_contacts(p, 0.01)
        for kw in ({"friction": 0.5}, {"friction": 0.5, "tension": False}):
            law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), **kw)
            t = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                res = solve_steps(p, c, law, [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup)], min_contacts=2)
            mech = [str(w.message)[:100] for w in caught if "mechanism" in str(w.message)]
            print(f"{name} N={n} {kw}: {time.perf_counter() - t:.1f} s, stopped: {res.stopped}; "
                  f"mechanism warnings: {len(mech)} {mech[:1]}", flush=True)


def spheres() -> None:
    print("spheres: N  box    trials cpu_s  phi_box phi_interior Z(0.01)")
    for n, side, k, radii in ((2000, 8.0, 1, RadiusDistribution.uniform(0.4, 0.6)),
                              (2000, 8.0, 4, RadiusDistribution.uniform(0.4, 0.6)),
                              (8000, 20.0, 1, RadiusDistribution.mono(0.5))):
        t = time.process_time()
        p = deposited_spheres(n, side, radii, seed=3, trials=k)
        cpu = time.process_time() - t
        x, r, top = p.centres, p.radii, p.box[4]
        inner = (x[:, 1] > 3) & (x[:, 1] < top - 5) & np.all((x[:, [0, 2]] > 2) & (x[:, [0, 2]] < side - 2), axis=1)
        phi = 4.0 / 3.0 * np.pi * np.sum(r[inner] ** 3) / ((side - 4) ** 2 * (top - 8))
        z = 2 * gp.detect_contacts(p, 0.01).n / n
        print(f"{n:<6d} {side:3.0f}x{side:<3.0f} {k:6d} {cpu:6.2f} {p.solid_fraction:7.4f} {phi:12.4f} {z:7.3f}", flush=True)


if __name__ == "__main__":
    table()
    if "--spheres" in sys.argv:
        spheres()
    if "--gravity" in sys.argv:
        gravity(int(sys.argv[sys.argv.index("--gravity") + 1]))
