"""Coarse-grained fields against identities that hold exactly (issue 15, item 3).

* The stress field integrated over all space is the volume-weighted sum of the
  particle stresses, ``int s dx = sum_a V^a s^a`` (and the same for the couple
  stress): the line integral of a normalised kernel along each branch vector
  integrates to 1.  No periodic cell here: the grid is padded by the kernel's
  reach (cutoff + half a branch vector) around the packing, so all of every
  contact's kernel mass lies on it, and the integral is the grid sum times the
  cell volume.  What is left is that sum's error as a quadrature of a compactly
  supported kernel: Lucy's kernel is C2 at its cutoff and the sum converges
  fast (measured 1.5e-5, 5.6e-7, 8.4e-9 of the largest component at
  h = w/4, w/8, w/16); the Gaussian is cut at 3w, where it jumps by
  e^{-4.5} = 1.1 % of its peak, and converges slowly (2.8e-4, 1.7e-4, 4.4e-5
  at h = w/2, w/4, w/8).  The tolerances below are those errors with a margin.
* As the kernel widens, the stress at the centre divided by the kernel sum of
  the particle volumes tends to the assembly average, with an error O((L/w)^2).
* The fields of an affine movement are reproduced exactly by the linear-exact
  fits (to round-off), here at every node with a valid fit.
"""

import numpy as np
import pytest
from scipy import integrate

from grainpolar.coarse import (
    coarse_grain,
    density_fields,
    grid_over,
    kinematic_fields,
    make_kernel,
    stress_fields,
)
from grainpolar.contacts import contacts_from_pairs, detect_contacts
from grainpolar.generate import RadiusDistribution, random_disks, random_spheres
from grainpolar.micropolar import particle_stresses
from grainpolar.packing import Packing


@pytest.fixture(scope="module")
def disks():
    pk = random_disks(120, (0, 0, 10, 10), radii=RadiusDistribution.uniform(0.4, 0.6), seed=3)
    c = detect_contacts(pk, tol=0.05)
    rng = np.random.default_rng(4)
    return pk, c, rng.normal(size=(c.n, 3))  # any forces: the identity does not need equilibrium


@pytest.fixture(scope="module")
def spheres():
    pk = random_spheres(40, (0, 0, 0, 3.5, 3.5, 3.5), radii=RadiusDistribution.uniform(0.4, 0.6), seed=5)
    c = detect_contacts(pk, tol=0.05)
    rng = np.random.default_rng(6)
    return pk, c, rng.normal(size=(c.n, 6))


def _padded_grid(pk, c, kernel_name, width, h):
    k = make_kernel(kernel_name, width, pk.dim)
    pad = k.cutoff + 0.5 * np.abs(c.branch).max() + h
    e = pk.extent
    d = pk.dim
    box = np.r_[e[:d] - pad, e[d:] + pad]
    n = np.ceil((box[d:] - box[:d]) / h).astype(int)
    box[d:] = box[:d] + n * h
    return grid_over(box, n, d), k


@pytest.mark.parametrize("kernel_name, width, h, tol", [("lucy", 2.5, 2.5 / 12, 1e-6), ("gaussian", 0.8, 0.8 / 6, 5e-4)])
def test_stress_integral_is_the_particle_stress_sum_2d(disks, kernel_name, width, h, tol):
    pk, c, F = disks
    grid, k = _padded_grid(pk, c, kernel_name, width, h)
    S = stress_fields(grid, k, pk, c, F)
    total = S.sum(axis=0) * grid.cell_volume
    expected = pk.particle_volumes @ particle_stresses(pk, c, F)  # eqn 31, sum_a V^a S^a: Cauchy and couple
    scale = np.abs(expected).max()
    assert np.abs(total - expected).max() < tol * scale
    # the couple stress sums the contact moment about the contact midpoint, not about a centre: the arm r_i alone
    # (a plausible mistake) misses the identity by far more than the tolerance
    wrong = np.column_stack([c.branch[:, j] * (F[:, 2] + c.arm_i[:, 0] * F[:, 1] - c.arm_i[:, 1] * F[:, 0])
                             for j in range(2)]).sum(axis=0)
    assert np.abs(wrong - expected[4:]).max() > 100 * tol * scale


def test_stress_integral_is_the_particle_stress_sum_3d(spheres):
    pk, c, F = spheres
    grid, k = _padded_grid(pk, c, "lucy", 1.6, 1.6 / 8)
    S = stress_fields(grid, k, pk, c, F, nq=3)
    total = S.sum(axis=0) * grid.cell_volume
    expected = pk.particle_volumes @ particle_stresses(pk, c, F)
    assert np.abs(total - expected).max() < 2e-5 * np.abs(expected).max()


def test_line_integral_of_one_contact_is_the_kernel_integrated_along_the_branch():
    # a branch of 0.98 against cutoffs of 1.5: the kernel's support boundary crosses the segment at many nodes
    pk = Packing([[1.0, 1.0], [1.9, 1.4]], [0.5, 0.5])
    c = contacts_from_pairs(pk, np.array([0]), np.array([1]))
    F = np.array([[0.3, -0.7, 0.1]])
    grid = grid_over((0, 0, 3, 3), (5, 4), 2)
    for name, w in (("lucy", 1.5), ("gaussian", 0.5)):
        k = make_kernel(name, w, 2)
        S = stress_fields(grid, k, pk, c, F, nq=12, clip=True)  # Gauss points where the kernel is smooth
        x = grid.nodes()
        l = c.branch[0]
        line = np.array([integrate.quad(lambda s, p=p, k=k, l=l: float(k(np.sum((p - pk.centres[0] - s * l) ** 2))),
                                        0, 1, limit=200)[0] for p in x])
        expected = line * l[0] * F[0, 1]  # s12 = l_1 f_2 int phi ds
        assert np.abs(S[:, 1] - expected).max() < 1e-5 * np.abs(expected).max()  # measured 1.5e-6 and 3e-8
        whole = stress_fields(grid, k, pk, c, F, nq=4)  # the default: exact integral, values within 3e-3
        assert np.abs(whole[:, 1] - expected).max() < 3e-3 * np.abs(expected).max()


@pytest.mark.parametrize("kernel_name", ["gaussian", "lucy"])
def test_wide_kernel_tends_to_the_assembly_average(disks, kernel_name):
    pk, c, F = disks
    average = pk.particle_volumes @ particle_stresses(pk, c, F) / pk.volume
    L = float(np.max(pk.extent[2:] - pk.extent[:2]))
    widths = np.array([2.0, 4.0, 8.0, 16.0]) * L / (3.0 if kernel_name == "gaussian" else 1.0) * 1.5
    errors = []
    for w in widths:
        grid = grid_over(pk.extent, (1, 1), 2)  # one node, at the box centre
        k = make_kernel(kernel_name, w, 2)
        s = stress_fields(grid, k, pk, c, F)[0]
        nu = density_fields(grid, k, pk)["solid_fraction"][0]
        ratio = s * pk.solid_fraction / nu  # sum_c Q phi / sum_a V^a phi, V^a = v^a / n
        errors.append(np.abs(ratio - average).max() / np.abs(average).max())
    rate = np.polyfit(np.log(widths), np.log(errors), 1)[0]
    assert -2.3 < rate < -1.7  # O((L/w)^2)
    assert errors[-1] < 2e-3


def _affine_movements(X, dim, rng):
    d = dim
    u0, G = rng.normal(size=d), rng.normal(size=(d, d))  # G[i, j] = u_j,i
    nr = 1 if d == 2 else 3
    w0, K = rng.normal(size=nr), rng.normal(size=(d, nr))  # K[i, j] = w_j,i
    u = u0 + X @ G
    w = w0 + X @ K
    return np.column_stack([u, w]), (u0, G, w0, K)


@pytest.mark.parametrize("kernel_name, width", [("lucy", 2.5), ("gaussian", 0.9)])
def test_affine_movement_gives_its_gradient_2d(disks, kernel_name, width):
    pk = disks[0]
    rng = np.random.default_rng(7)
    U, (u0, G, w0, K) = _affine_movements(pk.centres, 2, rng)
    grid = grid_over(pk.extent, (12, 12), 2)
    f = kinematic_fields(grid, make_kernel(kernel_name, width, 2), pk, U)
    ok = f["fit_valid"]
    x = grid.nodes()
    interior = np.all((x > pk.extent[:2] + width) & (x < pk.extent[2:] - width), axis=1)
    assert ok[interior].all()
    w = w0 + x @ K
    e = np.column_stack([G[0, 0] + 0 * w[:, 0], G[0, 1] - w[:, 0], G[1, 0] + w[:, 0], G[1, 1] + 0 * w[:, 0]])
    assert np.abs(f["displacement"][ok] - (u0 + x @ G)[ok]).max() < 1e-10
    assert np.abs(f["rotation"][ok] - w[ok]).max() < 1e-10
    assert np.abs(f["strain"][ok, :4] - e[ok]).max() < 1e-10
    assert np.abs(f["strain"][ok, 4:] - K[:, 0]).max() < 1e-10


def test_affine_movement_gives_its_gradient_3d(spheres):
    pk = spheres[0]
    rng = np.random.default_rng(8)
    U, (_, G, w0, K) = _affine_movements(pk.centres, 3, rng)
    grid = grid_over(pk.extent, (4, 4, 4), 3)
    f = kinematic_fields(grid, make_kernel("lucy", 1.8, 3), pk, U)
    ok = f["fit_valid"]
    assert ok.sum() > 0.5 * grid.size
    x = grid.nodes()
    w = w0 + x @ K
    eps = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        eps[i, j, k], eps[i, k, j] = 1.0, -1.0
    e = G[None] - np.einsum("ijk,gk->gij", eps, w)  # e_ij = u_j,i - Xi_ijk w_k
    assert np.abs(f["strain"][ok, :9] - e.reshape(-1, 9)[ok]).max() < 1e-10
    assert np.abs(f["strain"][ok, 9:] - K.reshape(9)).max() < 1e-10


def test_profile_averaged_along_x_integrates_to_the_particle_stress_sum(disks):
    pk, c, F = disks
    k = make_kernel("lucy", 2.0, 1)
    pad = k.cutoff + np.abs(c.branch).max()
    e = pk.extent
    h = 2.0 / 64  # Lucy in 1D: grid-sum error 3.4e-6 at h = w/16, below 1e-7 at w/64
    n = int(np.ceil((e[3] - e[1] + 2 * pad) / h))
    box = (e[0], e[1] - pad, e[2], e[1] - pad + n * h)  # padded along y only: x is averaged over its box length
    grid, prof = coarse_grain(pk, 2.0, (n,), contacts=c, forces=F, average=(0,), box=box)
    assert grid.D == 1 and prof["stress"].shape == (n, 6)
    total = prof["stress"].sum(axis=0) * h * (e[2] - e[0])  # int dy, times the averaged length L_x
    expected = pk.particle_volumes @ particle_stresses(pk, c, F)
    assert np.abs(total - expected).max() < 1e-6 * np.abs(expected).max()
    nu = prof["solid_fraction"].sum() * h * (e[2] - e[0])
    assert nu == pytest.approx(pk.solid_volumes.sum(), rel=1e-6)


def test_divergence_of_the_line_integral_stress_is_the_coarse_grained_contact_force():
    """``d_j s_jk = sum_a phi(x - x_a) F^a_k`` (F^a: net contact force on a) for the line integral, not for a
    stress spread from the particle centres: a DEM solution under point loads (net contact force = -load)."""
    import warnings

    from grainpolar.boundary import PointLoad, Support
    from grainpolar.coarse.deposit import deposit
    from grainpolar.dem import solve_dem
    from grainpolar.springs import Springs

    pk = random_disks(60, (0, 0, 8, 8), radii=RadiusDistribution.uniform(0.45, 0.55), seed=1)
    c = detect_contacts(pk, tol=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_dem(pk, c, Springs(kn=1000.0, ks=400.0, gt=100.0),
                        [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom")],
                        [PointLoad(np.arange(0, 60, 7), {"fy": -1.0, "fx": 0.4})])
    F = res.forces
    net = np.zeros((pk.n, 2))
    np.add.at(net, c.i, F[:, :2])
    np.add.at(net, c.j, -F[:, :2])
    n = 80
    grid = grid_over(pk.extent, (n, n), 2)
    k = make_kernel("lucy", 2.0, 2)
    h = grid.spacing

    def div(S):
        S = S.reshape(n, n, 6)
        return np.stack([np.gradient(S[..., kk], h[0], axis=0) + np.gradient(S[..., 2 + kk], h[1], axis=1)
                         for kk in range(2)], axis=-1)[2:-2, 2:-2]

    expected = deposit(grid, k, pk.centres, net).reshape(n, n, 2)[2:-2, 2:-2]
    scale = np.abs(expected).max()
    line = div(stress_fields(grid, k, pk, c, F))
    centred = div(deposit(grid, k, pk.centres, pk.particle_volumes[:, None] * particle_stresses(pk, c, F)))
    assert np.abs(line - expected).max() < 0.015 * scale  # measured 0.0068: finite differences and quadrature
    assert np.abs(centred - expected).max() > 0.1 * scale  # measured 0.21


# ------------------------------------------------------------------ periodic cells (issue 15, item 4)
def _periodic_snapshot(n, dim, solid_fraction, seed):
    """A jammed periodic packing, its contacts and random forces (the identities do not need equilibrium)."""
    from grainpolar.periodic import periodic_random_packing

    pk = periodic_random_packing(n, dim, solid_fraction=solid_fraction, seed=seed)
    c = detect_contacts(pk, tol=0.02)
    return pk, c, np.random.default_rng(seed + 1).normal(size=(c.n, 3 if dim == 2 else 6))


@pytest.fixture(scope="module")
def periodic_disks():
    return _periodic_snapshot(150, 2, 0.86, 7)


@pytest.fixture(scope="module")
def periodic_spheres():
    return _periodic_snapshot(60, 3, 0.66, 9)


def _across(pk, c) -> int:
    """Contacts whose branch vector crosses a side of the cell (x_i + l outside it)."""
    d = pk.dim
    end = pk.centres[c.i] + c.branch
    return int(np.sum(np.any((end < pk.box[:d]) | (end > pk.box[d:]), axis=1)))


@pytest.mark.parametrize("kernel_name, width, cells, tol", [("lucy", 2.5, 96, 1e-6), ("gaussian", 0.8, 96, 5e-4)])
def test_periodic_stress_integral_over_the_cell_is_the_particle_stress_sum(periodic_disks, kernel_name, width, cells, tol):
    """Over the cell alone (no padding), the kernel mass beyond a side counts on the opposite side."""
    pk, c, F = periodic_disks
    assert _across(pk, c) > 10  # contacts through the sides are part of the sum
    k = make_kernel(kernel_name, width, 2)
    grid = grid_over(pk.box, (cells, cells), 2)
    S = stress_fields(grid, k, pk, c, F)
    total = S.sum(axis=0) * grid.cell_volume
    expected = pk.particle_volumes @ particle_stresses(pk, c, F)
    assert np.abs(total - expected).max() < tol * np.abs(expected).max()
    # the same grid over a non-periodic copy loses the mass beyond the sides
    flat = Packing(pk.centres, pk.radii, pk.box, pk.ids)
    lost = stress_fields(grid, k, flat, c, F).sum(axis=0) * grid.cell_volume
    assert np.abs(lost - expected).max() > 100 * tol * np.abs(expected).max()
    # and the field is periodic: the solid fraction integrates to the cell's
    nu = density_fields(grid, k, pk)["solid_fraction"]
    assert abs(nu.sum() * grid.cell_volume - pk.solid_volumes.sum()) < tol * pk.solid_volumes.sum()


def test_periodic_stress_integral_3d(periodic_spheres):
    pk, c, F = periodic_spheres
    assert _across(pk, c) > 10
    k = make_kernel("lucy", 1.6, 3)
    grid = grid_over(pk.box, (14, 14, 14), 3)
    S = stress_fields(grid, k, pk, c, F, nq=3)
    total = S.sum(axis=0) * grid.cell_volume
    expected = pk.particle_volumes @ particle_stresses(pk, c, F)
    assert np.abs(total - expected).max() < 2e-4 * np.abs(expected).max()


@pytest.mark.parametrize("kernel_name", ["gaussian", "lucy"])
def test_periodic_field_tends_to_the_assembly_average_everywhere(periodic_disks, kernel_name):
    """A kernel wider than the cell sums many images: the field is the assembly average at every node."""
    pk, c, F = periodic_disks
    average = pk.particle_volumes @ particle_stresses(pk, c, F) / pk.volume
    L = float(pk.period.max())
    errors = []
    for factor in (1.0, 2.0, 4.0):
        w = factor * L * (1.0 if kernel_name == "gaussian" else 3.0)
        grid = grid_over(pk.box, (24, 24), 2)
        S = stress_fields(grid, make_kernel(kernel_name, w, 2), pk, c, F)
        errors.append(np.abs(S - average).max() / np.abs(average).max())
    assert errors[-1] < 1e-3 and errors[-1] < errors[0]


def test_periodic_fields_need_the_grid_over_the_cell(periodic_disks):
    from grainpolar.errors import ParameterError

    pk, c, F = periodic_disks
    d = pk.dim
    half = np.r_[pk.box[:d], 0.5 * (pk.box[:d] + pk.box[d:])]
    with pytest.raises(ParameterError, match="periodic cell: along axis x the grid spans"):
        stress_fields(grid_over(half, (8, 8), 2), make_kernel("lucy", 2.0, 2), pk, c, F)


def test_a_grid_over_part_of_the_packing_gives_the_whole_grids_values_there():
    """Particles outside a sub-region's grid but within reach of it count (they overran the padded grid's
    memory before: 'free(): invalid next size', the process aborted)."""
    pk = random_disks(1500, (0, 0, 40, 40), seed=1)
    c = detect_contacts(pk, tol=0.05)
    F = np.random.default_rng(2).normal(size=(c.n, 3))
    k = make_kernel("lucy", 3.0, 2)
    whole = grid_over((0, 0, 40, 40), (40, 40), 2)
    part = grid_over((12, 16, 28, 30), (16, 14), 2)  # the same nodes: cells of 1 x 1
    rows = np.ravel_multi_index(np.meshgrid(np.arange(12, 28), np.arange(16, 30), indexing="ij"), (40, 40)).ravel()
    np.testing.assert_allclose(density_fields(part, k, pk)["solid_fraction"],
                               density_fields(whole, k, pk)["solid_fraction"][rows], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(stress_fields(part, k, pk, c, F), stress_fields(whole, k, pk, c, F)[rows],
                               rtol=1e-10, atol=1e-12)
