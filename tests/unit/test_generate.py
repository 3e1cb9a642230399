"""Lattice and random packing generators, checked with independent geometry.

Neighbours are found here with :class:`scipy.spatial.cKDTree`, independently
of :mod:`grainpolar.contacts`; a pair counts as touching when
``|x_j - x_i| <= (r_i + r_j)(1 + tol)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from grainpolar import generate
from grainpolar.errors import ParameterError
from grainpolar.generate import (
    RadiusDistribution,
    fcc_lattice,
    hexagonal_lattice,
    random_disks,
    random_packing,
    random_spheres,
    simple_cubic_lattice,
    square_lattice,
)
from grainpolar.packing import Packing


# ------------------------------------------------------------------ helpers
def _pairs(packing: Packing, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (P, 2) with |x_j - x_i| <= (r_i + r_j)(1 + tol), and their relative gaps."""
    x, r = packing.centres, packing.radii
    cand = cKDTree(x).query_pairs(2.0 * r.max() * (1.0 + tol), output_type="ndarray")
    dist = np.linalg.norm(x[cand[:, 1]] - x[cand[:, 0]], axis=1)
    gap = dist / (r[cand[:, 0]] + r[cand[:, 1]]) - 1.0
    keep = gap <= tol
    return cand[keep], gap[keep]


def _neighbour_counts(packing: Packing, tol: float) -> np.ndarray:
    pairs, _ = _pairs(packing, tol)
    return np.bincount(pairs.ravel(), minlength=packing.n)


def _interior(packing: Packing, margin: float) -> np.ndarray:
    """Particles whose centre is at least ``margin`` inside the box on every side."""
    d = packing.dim
    lo, hi = packing.box[:d], packing.box[d:]
    return np.all((packing.centres > lo + margin) & (packing.centres < hi - margin), axis=1)


def _bulk_solid_fraction(packing: Packing, margin: float, n_points: int = 40_000) -> float:
    """Solid fraction of the box shrunk by ``margin``, from covered random points."""
    d = packing.dim
    lo, hi = packing.box[:d] + margin, packing.box[d:] - margin
    pts = np.random.default_rng(123).uniform(lo, hi, (n_points, d))
    dist, idx = cKDTree(packing.centres).query(pts, k=8)
    covered = np.any(dist <= packing.radii[idx], axis=1)
    return float(covered.mean())


# ================================================================= lattices
LATTICE_TOL = 1e-12  # contacts at exactly 2 R, up to round-off


def _check_exact_contacts(packing: Packing):
    """No pair closer than 2 R; pairs within the tolerance are at 2 R to round-off."""
    r = packing.radii[0]
    d = packing.dim
    dist, _ = cKDTree(packing.centres).query(packing.centres, k=2)
    assert np.all(dist[:, 1] >= 2 * r * (1 - LATTICE_TOL))
    pairs, gap = _pairs(packing, 1e-9)
    assert pairs.shape[0] > 0
    assert np.max(np.abs(gap)) <= 1e-13
    assert packing.centres.shape == (packing.n, d)


def test_square_lattice_geometry():
    p = square_lattice(5, 4, radius=0.7)
    assert p.n == 20 and p.dim == 2
    np.testing.assert_allclose(p.centres[0], [0.7, 0.7])
    np.testing.assert_array_equal(p.box, [0.0, 0.0, 5 * 1.4, 4 * 1.4])
    _check_exact_contacts(p)
    counts = _neighbour_counts(p, LATTICE_TOL)
    inner = _interior(p, 1.4)
    assert inner.sum() == 3 * 2
    assert np.all(counts[inner] == 4)
    assert p.volume / p.n == pytest.approx(1.4**2, rel=1e-14)
    assert p.solid_fraction == pytest.approx(math.pi / 4, rel=1e-14)


def test_hexagonal_lattice_geometry():
    r = 0.5
    p = hexagonal_lattice(8, 6, radius=r)
    assert p.n == 48
    _check_exact_contacts(p)
    counts = _neighbour_counts(p, LATTICE_TOL)
    inner = _interior(p, 2.5 * r)
    assert inner.sum() > 10
    assert np.all(counts[inner] == 6)
    cell_area = math.sqrt(3.0) / 2.0 * (2 * r) ** 2
    assert p.volume / p.n == pytest.approx(cell_area, rel=1e-14)
    assert p.solid_fraction == pytest.approx(math.pi / (2 * math.sqrt(3.0)), rel=1e-14)


def test_hexagonal_lattice_box_is_periodic_cell():
    """With periodic boundaries on the box (even ny), every disk touches 6 others."""
    p = hexagonal_lattice(6, 4, radius=0.3)
    lo, hi = p.box[:2], p.box[2:]
    periodic = cKDTree(p.centres - lo, boxsize=hi - lo)
    pairs = periodic.query_pairs(2 * 0.3 * (1 + 1e-9), output_type="ndarray")
    np.testing.assert_array_equal(np.bincount(pairs.ravel(), minlength=p.n), np.full(p.n, 6))
    dist, _ = periodic.query(p.centres - lo, k=2)
    np.testing.assert_allclose(dist[:, 1], 0.6, rtol=1e-13)


def test_simple_cubic_lattice_geometry():
    r = 0.25
    p = simple_cubic_lattice(4, 4, 3, radius=r)
    assert p.n == 48 and p.dim == 3
    np.testing.assert_allclose(p.centres[0], [r, r, r])
    _check_exact_contacts(p)
    counts = _neighbour_counts(p, LATTICE_TOL)
    inner = _interior(p, 2 * r * 1.01)
    assert inner.sum() == 2 * 2 * 1
    assert np.all(counts[inner] == 6)
    assert p.volume / p.n == pytest.approx((2 * r) ** 3, rel=1e-14)


def test_fcc_lattice_geometry():
    r = 0.5
    p = fcc_lattice(4, 4, 4, radius=r)
    assert p.n == 4 * 64
    _check_exact_contacts(p)
    counts = _neighbour_counts(p, LATTICE_TOL)
    inner = _interior(p, 2.2 * r)
    assert inner.sum() == 32
    assert np.all(counts[inner] == 12)
    a = 2 * math.sqrt(2.0) * r
    assert p.volume / p.n == pytest.approx(a**3 / 4, rel=1e-14)
    # The box is a periodic cell: with periodic boundaries every sphere has 12.
    periodic = cKDTree(p.centres, boxsize=p.box[3:])
    pairs = periodic.query_pairs(2 * r * (1 + 1e-9), output_type="ndarray")
    np.testing.assert_array_equal(np.bincount(pairs.ravel(), minlength=p.n), np.full(p.n, 12))
    assert p.solid_fraction == pytest.approx(math.pi / (3 * math.sqrt(2.0)), rel=1e-14)


@pytest.mark.parametrize(
    "call",
    [
        lambda: square_lattice(0, 3),
        lambda: square_lattice(2.5, 3),
        lambda: hexagonal_lattice(3, 3, radius=0.0),
        lambda: simple_cubic_lattice(2, 2, -1),
        lambda: fcc_lattice(1, 1, 1, radius=float("nan")),
    ],
)
def test_lattice_bad_arguments(call):
    with pytest.raises(ParameterError):
        call()


# ====================================================== radius distributions
def test_radius_distributions_sample():
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(RadiusDistribution.mono(0.3).sample(5, rng), np.full(5, 0.3))
    u = RadiusDistribution.uniform(0.4, 0.6).sample(20_000, rng)
    assert u.min() >= 0.4 and u.max() <= 0.6
    assert u.mean() == pytest.approx(0.5, abs=0.005)
    b = RadiusDistribution.bidisperse(0.5, 0.7, fraction=0.3).sample(1001, rng)
    assert set(np.unique(b)) == {0.5, 0.7}
    assert np.count_nonzero(b == 0.5) == round(0.3 * 1001)
    # Random order, not sorted.
    assert not np.all(np.diff(b) >= 0)


@pytest.mark.parametrize(
    "make",
    [
        lambda: RadiusDistribution("gamma", 1.0),
        lambda: RadiusDistribution.uniform(0.6, 0.4),
        lambda: RadiusDistribution.mono(-1.0),
        lambda: RadiusDistribution.bidisperse(0.5, 0.7, fraction=1.5),
    ],
)
def test_radius_distribution_bad_arguments(make):
    with pytest.raises(ParameterError):
        make()


# ========================================================== random packings
UNIFORM = RadiusDistribution.uniform(0.4, 0.6)


def _box_for(n, dim, phi, dist=UNIFORM):
    """A cube holding n particles of the mean size of ``dist`` at solid fraction phi."""
    r = dist.sample(20_000, np.random.default_rng(0))
    vol = n * (math.pi * np.mean(r**2) if dim == 2 else 4.0 / 3.0 * math.pi * np.mean(r**3))
    side = (vol / phi) ** (1.0 / dim)
    return [0.0] * dim + [side] * dim


@pytest.fixture(scope="module")
def disks():
    return random_disks(1500, _box_for(1500, 2, 0.84), UNIFORM, seed=11)


@pytest.fixture(scope="module")
def spheres():
    return random_spheres(2000, _box_for(2000, 3, 0.64), UNIFORM, seed=5)


def _max_relative_overlap(packing: Packing) -> float:
    pairs, gap = _pairs(packing, 0.0)
    return float(max(0.0, -gap.min())) if gap.size else 0.0


def _wall_excess(packing: Packing) -> float:
    """Largest (centre +- r) beyond the box, relative to r (<= 0 when inside)."""
    d = packing.dim
    x, r = packing.centres, packing.radii[:, None]
    below = (packing.box[:d] - (x - r)) / r
    above = ((x + r) - packing.box[d:]) / r
    return float(max(below.max(), above.max()))


@pytest.mark.parametrize("name", ["disks", "spheres"])
def test_random_packing_is_dense_and_valid(name, request):
    p = request.getfixturevalue(name)
    d = 2 if name == "disks" else 3
    assert p.dim == d and p.centres.shape == (p.n, d) and p.radii.shape == (p.n,)
    np.testing.assert_array_equal(p.ids, np.arange(p.n))
    assert np.all(np.isfinite(p.centres))
    # Inside the box, up to 1e-3 r.
    assert _wall_excess(p) <= 1e-3
    # Tiny overlaps only.
    assert _max_relative_overlap(p) <= 1e-3
    # Mean number of neighbours with a gap of at most 1 % of r_i + r_j.
    z = 2.0 * _pairs(p, 0.01)[0].shape[0] / p.n
    assert z >= (3.5 if d == 2 else 5.0)
    # Most of these contacts are much closer than 1 %.
    _, gap = _pairs(p, 0.01)
    assert np.mean(gap <= 1e-3) > 0.8


def test_random_disks_solid_fraction(disks):
    assert 0.80 <= disks.solid_fraction <= 0.86
    assert 0.80 <= _bulk_solid_fraction(disks, margin=2.0) <= 0.86


def test_random_spheres_solid_fraction(spheres):
    # Walls lower the fraction of a small box; away from them it is the
    # random close packing range.
    assert 0.57 <= spheres.solid_fraction <= 0.66
    assert 0.60 <= _bulk_solid_fraction(spheres, margin=2.0) <= 0.66


def test_random_packing_keeps_box_and_radius_ratios(disks):
    np.testing.assert_array_equal(disks.box, _box_for(1500, 2, 0.84))
    # One common scale factor: the spread of the uniform distribution is kept.
    ratio = disks.radii.max() / disks.radii.min()
    assert 1.45 <= ratio <= 1.5


def test_random_packing_is_reproducible():
    box = [0.0, 0.0, 15.0, 15.0]
    a = random_packing(300, box, seed=7)
    b = random_packing(300, box, seed=7)
    np.testing.assert_array_equal(a.centres, b.centres)
    np.testing.assert_array_equal(a.radii, b.radii)
    c = random_packing(300, box, seed=8)
    assert not np.array_equal(a.centres, c.centres)


def test_random_packing_does_not_depend_on_threads(monkeypatch):
    # Small chunks so that a small packing is split over several threads.
    monkeypatch.setattr(generate._SoftSystem, "_PAIRS_PER_CHUNK", 200)
    box = [0.0, 0.0, 15.0, 15.0]
    a = random_packing(300, box, seed=3, workers=1)
    b = random_packing(300, box, seed=3, workers=3)
    np.testing.assert_array_equal(a.centres, b.centres)
    np.testing.assert_array_equal(a.radii, b.radii)


def test_fixed_radii_keeps_sampled_radii():
    box = [1.0, -2.0, 21.0, 8.0]  # 20 x 10, off the origin
    p = random_packing(400, box, UNIFORM, seed=2, fixed="radii")
    assert p.radii.min() >= 0.4 and p.radii.max() <= 0.6
    np.testing.assert_array_equal(p.box[:2], [1.0, -2.0])
    width, height = p.box[2] - p.box[0], p.box[3] - p.box[1]
    assert width / height == pytest.approx(2.0, rel=1e-12)
    assert 0.78 <= p.solid_fraction <= 0.86
    assert _wall_excess(p) <= 1e-3


def test_bidisperse_and_explicit_radii():
    n = 500
    dist = RadiusDistribution.bidisperse(0.5, 0.7, fraction=0.5)
    p = random_packing(n, _box_for(n, 2, 0.84, dist), dist, seed=4, fixed="radii")
    values, counts = np.unique(p.radii, return_counts=True)
    np.testing.assert_array_equal(values, [0.5, 0.7])
    np.testing.assert_array_equal(counts, [250, 250])
    assert _max_relative_overlap(p) <= 1e-3

    radii = np.linspace(0.3, 0.5, 200)
    q = random_packing(200, [0.0, 0.0, 10.0, 10.0], radii, seed=1, fixed="radii")
    np.testing.assert_array_equal(np.sort(q.radii), radii)


def test_target_solid_fraction():
    box = [0.0, 0.0, 20.0, 20.0]
    for phi in (0.5, 0.78):
        p = random_packing(400, box, seed=1, solid_fraction=phi)
        assert p.solid_fraction == pytest.approx(phi, rel=1e-12)
        assert _max_relative_overlap(p) <= 1e-3
        assert _wall_excess(p) <= 1e-3
    q = random_spheres(300, [0.0, 0.0, 0.0, 8.0, 8.0, 8.0], seed=1, solid_fraction=0.45, fixed="radii")
    assert q.solid_fraction == pytest.approx(0.45, rel=1e-12)
    assert q.radii.min() >= 0.4 and q.radii.max() <= 0.6


def test_target_solid_fraction_above_jamming_raises():
    with pytest.raises(ParameterError, match="solid_fraction"):
        random_packing(300, [0.0, 0.0, 15.0, 15.0], seed=1, solid_fraction=0.9, max_iter=1500)


def test_tiny_packings():
    one = random_packing(1, [0.0, 0.0, 1.0, 1.0], 0.3)
    assert one.n == 1 and _wall_excess(one) <= 1e-3
    # A single particle in a unit square jams against the walls: r = 1/2.
    assert one.radii[0] == pytest.approx(0.5, rel=2e-3)
    few = random_spheres(5, [0.0, 0.0, 0.0, 2.0, 2.0, 2.0], seed=0)
    assert few.n == 5 and _wall_excess(few) <= 1e-3 and _max_relative_overlap(few) <= 1e-3


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(n=0, box=[0, 0, 1, 1]),
        dict(n=10, box=[0, 0, 1]),
        dict(n=10, box=[0, 0, 0, 1]),
        dict(n=10, box=[0, 0, 1, 1], fixed="volume"),
        dict(n=10, box=[0, 0, 1, 1], overlap=-1e-3),
        dict(n=10, box=[0, 0, 1, 1], solid_fraction=1.2),
        dict(n=10, box=[0, 0, 1, 1], solid_fraction="dense"),
        dict(n=10, box=[0, 0, 1, 1], radii=np.ones(3)),
        dict(n=10, box=[0, 0, 1, 1], max_iter=0),
        dict(n=10, box=[0, 0, 1, 1], seed="abc"),
    ],
)
def test_random_packing_bad_arguments(kwargs):
    with pytest.raises(ParameterError):
        random_packing(**kwargs)


def test_dimension_wrappers_check_the_box():
    with pytest.raises(ParameterError):
        random_disks(10, [0, 0, 0, 1, 1, 1])
    with pytest.raises(ParameterError):
        random_spheres(10, [0, 0, 1, 1])


# ============================================================ energy model
@pytest.mark.parametrize("dim", [2, 3])
def test_energy_gradient_matches_finite_differences(dim):
    """dE/dX and dE/dln s of the overlap energy (pairs and walls) by central differences."""
    rng = np.random.default_rng(dim)
    n = 40
    a = rng.uniform(0.4, 0.6, n)
    lengths = np.full(dim, 3.0 if dim == 2 else 2.2)
    X = rng.uniform(0.2, lengths[:, None] - 0.2, (dim, n))
    system = generate._SoftSystem(lengths, a, 0.3, None)
    s = 1.0
    energy, grad, virial, _ = system.evaluate(X, s)
    assert energy > 0 and np.any(grad != 0)
    h = 1e-6
    for q, k in [(q, k) for q in range(dim) for k in rng.choice(n, 6, replace=False)]:
        Xp, Xm = X.copy(), X.copy()
        Xp[q, k] += h
        Xm[q, k] -= h
        fd = (system.evaluate(Xp, s)[0] - system.evaluate(Xm, s)[0]) / (2 * h)
        assert grad[q, k] == pytest.approx(fd, rel=1e-5, abs=1e-8)
    fd_lns = (system.evaluate(X, math.exp(h))[0] - system.evaluate(X, math.exp(-h))[0]) / (2 * h)
    assert virial == pytest.approx(fd_lns, rel=1e-5)
    # The energy is the plain sum of the overlap squares.
    x, r = X.T, s * a
    i, j = np.triu_indices(n, 1)
    delta = np.maximum(r[i] + r[j] - np.linalg.norm(x[j] - x[i], axis=1), 0.0)
    walls = np.maximum(r[:, None] - x, 0.0) ** 2 + np.maximum(x + r[:, None] - lengths, 0.0) ** 2
    assert energy == pytest.approx(0.5 * (np.sum(delta**2) + np.sum(walls)), rel=1e-12)


# ================================================== near-crystalline start
PAPER_BOX = (0.0, 0.0, 7.0, 8.1)  # Chang & Ma's example, inches
NEAR_EQUAL = RadiusDistribution.uniform(0.995, 1.005)


@pytest.fixture(scope="module")
def hex_disks():
    return random_disks(276, PAPER_BOX, NEAR_EQUAL, init="hex", vacancies=0.03, seed=1990)


def test_hexagonal_sites_fit_the_box_with_the_vacancies():
    sites = generate.hexagonal_sites(276, PAPER_BOX, vacancies=0.03)
    assert sites.shape[0] >= 276 / 0.97
    assert 0.03 <= 1.0 - 276 / sites.shape[0] <= 0.06
    # A near-regular lattice: nearest-neighbour distances within 1 % of one another.
    nn = cKDTree(sites).query(sites, k=2)[0][:, 1]
    assert nn.max() / nn.min() <= 1.01
    # Fitted as a container: outer sites half a spacing (+-1 %) from the walls.
    lo, hi = sites.min(axis=0), np.array(PAPER_BOX[2:]) - sites.max(axis=0)
    np.testing.assert_allclose(np.concatenate([lo, hi]), 0.5 * nn.min(), rtol=0.015)
    # Bigger packings come closer to the requested fraction.
    big = generate.hexagonal_sites(20_000, (0.0, 0.0, 130.0, 130.0), vacancies=0.03)
    assert 0.03 <= 1.0 - 20_000 / big.shape[0] <= 0.045


def test_hexagonal_sites_without_vacancies_in_a_fitting_box_is_the_lattice():
    # 10 disks a row in 8 rows, spacing 1: the container is 10.5 x (1 + 7 sqrt(3)/2).
    sites = generate.hexagonal_sites(80, (0.0, 0.0, 10.5, 1.0 + 7.0 * math.sqrt(3.0) / 2.0), vacancies=0.0)
    assert sites.shape == (80, 2)
    dist = cKDTree(sites).query(sites, k=7)[0][:, 1:]
    np.testing.assert_allclose(dist[dist < 1.5], 1.0, rtol=1e-12)
    assert np.count_nonzero(dist < 1.5) == 2 * (8 * 9 + 7 * 19)  # bonds in rows + between rows, twice


def test_hex_start_jams_into_a_crystal_whose_contacts_touch(hex_disks):
    p = hex_disks
    assert p.n == 276 and p.dim == 2
    np.testing.assert_array_equal(p.box, PAPER_BOX)
    # No overlap beyond the jamming tolerance (overlap=1e-3), inside the walls.
    assert _max_relative_overlap(p) <= 1e-3
    assert _wall_excess(p) <= 1e-3
    # Radius spread kept (one common scale factor), mean fixed by the jamming.
    assert p.radii.max() / p.radii.min() <= 1.0101
    assert 0.225 <= p.radii.mean() <= 0.24
    # The paper's 695 contacts (coordination 5.04) at gaps within 5 %; the
    # disordered default start (radii +-10 %) gives about 550.
    pairs, gap = _pairs(p, 0.05)
    assert 670 <= pairs.shape[0] <= 740
    assert np.mean(gap <= 0.01) > 0.85


def test_hex_start_leaves_the_vacancies_empty(hex_disks):
    # The jammed disks stay near their sites: the sites without a disk
    # within half a spacing are the vacancies.
    sites = generate.hexagonal_sites(276, PAPER_BOX, vacancies=0.03)
    spacing = cKDTree(sites).query(sites, k=2)[0][:, 1].min()
    dist = cKDTree(hex_disks.centres).query(sites)[0]
    holes = np.count_nonzero(dist > 0.5 * spacing)
    assert holes == sites.shape[0] - 276
    assert holes / sites.shape[0] >= 0.03


def test_hex_start_is_reproducible():
    box = (0.0, 0.0, 3.5, 4.05)
    a = random_disks(70, box, NEAR_EQUAL, init="hex", seed=4, max_iter=300)
    b = random_disks(70, box, NEAR_EQUAL, init="hex", seed=4, max_iter=300)
    np.testing.assert_array_equal(a.centres, b.centres)
    np.testing.assert_array_equal(a.radii, b.radii)
    c = random_disks(70, box, NEAR_EQUAL, init="hex", seed=5, max_iter=300)
    assert not np.array_equal(a.centres, c.centres)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(init="lattice"), "init: expected 'random' or 'hex'"),
        (dict(vacancies=0.03), "vacancies: only with init='hex'"),
        (dict(init="hex", vacancies=0.5), "vacancies: expected a fraction"),
        (dict(init="hex", vacancies=-0.1), "vacancies: expected a fraction"),
    ],
)
def test_hex_start_bad_arguments(kwargs, words):
    with pytest.raises(ParameterError, match=words):
        random_disks(20, (0.0, 0.0, 2.0, 2.0), **kwargs)
    with pytest.raises(ParameterError, match="for disks"):
        random_spheres(20, (0.0, 0.0, 0.0, 2.0, 2.0, 2.0), init="hex")


# ================================================ memory, before allocating
def test_a_lattice_too_large_for_the_memory_fails_at_once():
    from grainpolar.errors import ResourceError

    with pytest.raises(ResourceError, match=r"square_lattice: nx x ny = 100000 x 100000 = 10000000000 particles: "
                                            r"needs about .* of memory, .* times the .* available"):
        square_lattice(100_000, 100_000)


@pytest.mark.parametrize(
    "call",
    [
        lambda: square_lattice(1000, 1000),
        lambda: hexagonal_lattice(1000, 1000),
        lambda: simple_cubic_lattice(100, 100, 100),
        lambda: fcc_lattice(63, 63, 63),
        lambda: random_disks(100_000, (0.0, 0.0, 300.0, 300.0)),
        lambda: random_spheres(100_000, (0.0, 0.0, 0.0, 40.0, 40.0, 40.0)),
    ],
)
def test_every_generator_checks_its_memory(call, monkeypatch):
    from grainpolar import _memory
    from grainpolar.errors import ResourceError

    monkeypatch.setattr(_memory, "available_memory", lambda: 1e6)  # 1 MB: far below 1e6 sites
    with pytest.raises(ResourceError, match="times the"):
        call()


def test_cli_pack_too_large_exits_2_with_one_line(tmp_path, capsys):
    from grainpolar.cli import main

    out = tmp_path / "p.csv"
    assert main(["pack", "square", "--n", "100000", "100000", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("grainpolar: error: square_lattice:") and "times the" in err[0]
    assert not out.exists()


def test_cli_pack_hex_start(tmp_path, capsys):
    from grainpolar.cli import main
    from grainpolar.io import read_packing

    out = tmp_path / "p.csv"
    box = (0.0, 0.0, 4.5, 1.0 + math.sqrt(3.0))  # fits 3 rows of 4 disks
    args = ["pack", "random-disks", "--n", "11", "--box", *map(str, box), "--rmin", "0.995", "--rmax",
            "1.005", "--init", "hex", "--vacancies", "0.05", "--seed", "4", "--out", str(out), "--quiet"]
    assert main(args) == 0
    p = read_packing(out)
    q = random_disks(11, box, NEAR_EQUAL, init="hex", vacancies=0.05, seed=4)
    np.testing.assert_allclose(p.centres, q.centres, rtol=0, atol=1e-12)
    assert main(["pack", "square", "--n", "3", "--init", "hex", "--out", str(out)]) == 2
    assert "--init do not apply" in capsys.readouterr().err
