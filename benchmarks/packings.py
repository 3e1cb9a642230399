"""Jittered-lattice test packings and a strip-load problem for the benchmarks.

2D: a hexagonal lattice of disks of diameter 1; radii shrunk by up to 0.4 %
and centres moved by up to 0.1 % of a diameter, so that every lattice
neighbour is in contact at a gap tolerance of 1 % (about 3 contacts per
particle).  3D: the same on a face-centred cubic lattice (about 6 contacts per
particle).  Both are built for a seed, so every run sees the same packing.
"""

from __future__ import annotations

import numpy as np

from grainpolar.boundary import PressureLoad, Support
from grainpolar.packing import Packing
from grainpolar.springs import Springs

D = 1.0  # diameter
R = 0.5 * D


def _jitter(rng, centres, n):
    radii = R * (1.0 - 0.004 * rng.random(n))
    centres = centres + 0.001 * D * (rng.random(centres.shape) - 0.5)
    return centres, radii


def hex_packing(n: int, seed: int = 0) -> Packing:
    """About ``n`` disks on a jittered hexagonal lattice in a square-ish box."""
    ny = max(int(round(np.sqrt(n * 2.0 / np.sqrt(3.0)))), 2)
    nx = max(int(round(n / ny)), 2)
    rng = np.random.default_rng(seed)
    iy, ix = np.divmod(np.arange(nx * ny), nx)
    x = R + D * ix + R * (iy % 2)
    y = R + 0.5 * np.sqrt(3.0) * D * iy
    c, r = _jitter(rng, np.column_stack([x, y]), nx * ny)
    box = [0.0, 0.0, D * nx + R, 0.5 * np.sqrt(3.0) * D * (ny - 1) + D]
    return Packing(c, r, box)


def fcc_packing(n: int, seed: int = 0) -> Packing:
    """About ``n`` spheres on a jittered FCC lattice (cubic cells of 4) in a cube."""
    m = max(int(round((n / 4.0) ** (1.0 / 3.0))), 1)
    a = np.sqrt(2.0) * D  # cubic cell edge: nearest neighbours at D
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    g = np.stack(np.meshgrid(np.arange(m), np.arange(m), np.arange(m), indexing="ij"), axis=-1).reshape(-1, 3) * a
    x = (g[:, None, :] + basis[None]).reshape(-1, 3) + R
    rng = np.random.default_rng(seed)
    c, r = _jitter(rng, x, x.shape[0])
    hi = x.max(axis=0) + R + 0.001 * D
    return Packing(c, r, np.concatenate([np.zeros(3), hi]))


def packing(dim: int, n: int, seed: int = 0) -> Packing:
    return hex_packing(n, seed) if dim == 2 else fcc_packing(n, seed)


def springs(dim: int) -> Springs:
    """kn = 1e3, ks = 400, rotation springs 0.1 kn R^2 (force*length/rad)."""
    return Springs(kn=1000.0, ks=400.0, gt=0.1 * 1000.0 * R * R)


def strip_problem(p: Packing):
    """Bottom fixed (all displacements), left/right u_x = 0, pressure on the middle fifth of the top.

    3D: also back/front u_z = 0 and the strip spans the whole depth.
    """
    e, d = p.extent, p.dim
    w = e[d] - e[0]
    sup = [
        Support({"ux": 0.0, "uy": 0.0} if d == 2 else {"ux": 0.0, "uy": 0.0, "uz": 0.0}, side="bottom"),
        Support({"ux": 0.0}, side="left"),
        Support({"ux": 0.0}, side="right"),
    ]
    if d == 3:
        sup += [Support({"uz": 0.0}, side="back"), Support({"uz": 0.0}, side="front")]
    loads = [PressureLoad("top", 10.0, start=e[0] + 0.4 * w, stop=e[0] + 0.6 * w)]
    return sup, loads


def footing_stages(width: float, steps: int, settlement: float = 0.02):
    """The deposited footing's stages: gravity (density 1, g = 10) as a linear prestress with the law switched on,
    then a rough rigid footing on the top's first eighth pushed down ``settlement`` x ``width`` in ``steps`` steps.

    Bottom fixed (rotations too), left u_x = rot = 0, right u_x = 0.
    """
    from grainpolar.stepping import GravityLoad, RigidFooting, Stage

    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom"), Support({"ux": 0.0, "rot": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    return [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear", release=1),
            Stage(steps, supports=sup, footing=RigidFooting(settlement * width, side="top", start=0, stop=width / 8))]
