"""Particle stresses of a solved random packing against an independent sum.

The DEM is solved on a random 2D and 3D packing (polydisperse, overlapping and
gapped contacts, rattlers, anisotropic springs in 3D).  From the DEM's own particle
movements the test recomputes, by the hand-written eqns 1, 2 and 7 of
``handcalc``, the relative movements and contact forces, then the particle
Cauchy and couple stresses by eqn 31 with ``V^a = v^a / n``, and compares them
with the package's.  The hand forces must also balance the applied loads at every
free particle (the DEM is in equilibrium), which checks the solve itself.
"""

import warnings

import numpy as np
import pytest

import handcalc as hc
from grainpolar import Packing, Springs, detect_contacts, solve_dem
from grainpolar.boundary import PointLoad, Support
from grainpolar.dem import RattlerWarning
from grainpolar.diagnose import contact_clusters

SPRINGS = {
    2: {"kn": 1000.0, "ks": 400.0, "gt": 60.0},
    3: {"kn": 1000.0, "ks": 400.0, "kt": 300.0, "gn": 80.0, "gs": 90.0, "gt": 100.0},
}


def _random_problem(dim):
    """A random overlapping packing, its base held, random forces and moments on its upper part."""
    rng = np.random.default_rng(3 + dim)
    if dim == 2:
        hi, n, radii, tol = np.array([12.0, 9.0]), 260, (0.3, 0.6), 0.1
    else:
        hi, n, radii, tol = np.array([6.0, 6.0, 6.0]), 300, (0.35, 0.6), 0.2
    P = Packing(rng.uniform(0, hi, (n, dim)), rng.uniform(*radii, n), np.r_[np.zeros(dim), hi])
    C = detect_contacts(P, tol)
    _, label = contact_clusters(P.n, C.i, C.j)
    main = label == np.bincount(label).argmax()
    loaded = np.flatnonzero(main & (P.centres[:, -1] > 0.6 * hi[-1]))
    k = loaded.size
    if dim == 2:
        values = {"fx": rng.normal(size=k), "fy": -rng.uniform(0, 1, k), "m": 0.1 * rng.normal(size=k)}
        held = {"ux": 0.0, "uy": 0.0, "rot": 0.0}
    else:
        values = {"fx": rng.normal(size=k), "fz": -rng.uniform(0, 1, k), "mx": 0.1 * rng.normal(size=k),
                  "my": 0.1 * rng.normal(size=k)}
        held = {n: 0.0 for n in ("ux", "uy", "uz", "rx", "ry", "rz")}
    f_ext = np.zeros((P.n, 3 if dim == 2 else 6))
    names = ("fx", "fy", "m") if dim == 2 else ("fx", "fy", "fz", "mx", "my", "mz")
    for c, name in enumerate(names):
        if name in values:
            f_ext[loaded, c] = values[name]
    return P, C, [Support(held, side="bottom")], [PointLoad(loaded, values)], f_ext


@pytest.mark.parametrize("dim", [2, 3])
def test_particle_stresses_equal_the_independent_sum_on_a_solved_packing(dim):
    P, C, supports, loads, f_ext = _random_problem(dim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RattlerWarning)  # the random packings have a few
        # solved to 1e-10 (the default is 1e-8): the balance below is checked to 1e-9 of the loads
        R = solve_dem(P, C, Springs(**SPRINGS[dim]), supports, loads, rtol=1e-10)
    assert R.removed.sum() >= 1  # rattlers and floating clusters are part of the case

    g = hc.geometry(P, C)
    D = hc.relative_movements(g, R.movements)
    F = hc.contact_forces(g, SPRINGS[dim], D)
    S = hc.particle_stresses(P, g, F)

    assert np.abs(R.relative - D).max() <= 1e-12 * np.abs(D).max()
    assert np.abs(R.forces - F).max() <= 1e-12 * np.abs(F).max()
    # eqn 31, Cauchy and couple parts each against its own scale
    nsig = dim * dim
    for part in (slice(0, nsig), slice(nsig, None)):
        assert np.abs(R.stresses[:, part] - S[:, part]).max() <= 1e-12 * np.abs(S[:, part]).max()
    assert R.energy == pytest.approx(hc.energy(D, F), rel=1e-12)

    # the hand-summed contact forces balance the loads at every free particle
    held = np.zeros(P.n, bool)
    held[supports[0].rows(P, 0.05)] = True
    free = ~R.removed & ~held  # kept particles that no support holds (reactions are not loads)
    bal = hc.balancing_loads(P.n, g, F)
    assert np.abs(bal[free] - f_ext[free]).max() <= 1e-9 * np.abs(f_ext).max()
