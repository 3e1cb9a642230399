"""Supports, loads and the surface envelope; diagnosis of singular systems.

Expected values come from hand geometry (exact circle intersections, lattice
rows), brute-force sampling of the envelope written here, and the statics of
rigid motions.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from grainpolar.boundary import (
    PointLoad,
    PressureLoad,
    Support,
    constraints,
    load_vector,
    side_particles,
    surface_envelope,
)
from grainpolar.contacts import detect_contacts
from grainpolar.dem import RattlerWarning, solve_dem
from grainpolar.diagnose import free_rigid_motions
from grainpolar.errors import ParameterError, SingularSystemError
from grainpolar.packing import Packing
from grainpolar.springs import Springs

SPRINGS = Springs(kn=1000.0, ks=400.0, gt=100.0)


def square_lattice(nx, ny, d, origin=(0.0, 0.0)):
    x = np.array([[origin[0] + i * d, origin[1] + j * d] for j in range(ny) for i in range(nx)], dtype=float)
    box = [origin[0] - 0.5 * d, origin[1] - 0.5 * d, origin[0] + (nx - 0.5) * d, origin[1] + (ny - 0.5) * d]
    return Packing(x, np.full(len(x), 0.5 * d), box)


def cubic_lattice(n, d):
    g = np.arange(n) * d
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    lo, hi = -0.5 * d, (n - 0.5) * d
    return Packing(x, np.full(len(x), 0.5 * d), [lo, lo, lo, hi, hi, hi])


def rough_surface_2d(seed, length=10.0):
    """An overlapping base row (covers every x of the interval) and random disks on top."""
    rng = np.random.default_rng(seed)
    base_r = 0.4
    xb = np.arange(-0.2, length + 0.5, 0.7)
    base = np.column_stack([xb, np.zeros_like(xb)])
    m = 60
    top = np.column_stack([rng.uniform(0.0, length, m), rng.uniform(0.0, 1.2, m)])
    x = np.concatenate([base, top])
    r = np.concatenate([np.full(len(xb), base_r), rng.uniform(0.15, 0.5, m)])
    return Packing(x, r, [0.0, -base_r, length, 2.0])


def _bridged(pk):
    """Particles a membrane bridges: top more than a diameter below an overlapping neighbour's top."""
    x, r = pk.centres[:, 0], pk.radii
    top = pk.centres[:, 1] + r
    overlap = np.abs(x[:, None] - x[None, :]) <= r[:, None] + r[None, :]
    return np.any(overlap & (top[None, :] > top[:, None] + 2 * r[:, None]), axis=1)


def _arc_heights(pk, xs):
    """Height of every particle's upper arc at xs, shape (P, N), continued outside its projection
    by a wall of slope 1e14 (a gap no particle covers goes half to each side); -inf for the
    particles a membrane bridges."""
    dx = np.abs(xs[:, None] - pk.centres[None, :, 0])
    r = pk.radii[None]
    h = pk.centres[None, :, 1] + np.sqrt(np.maximum(r**2 - dx**2, 0)) - 1e14 * np.maximum(dx - r, 0)
    return np.where(_bridged(pk)[None, :], -np.inf, h)


def brute_force_envelope_2d(pk, a, b, samples=40_001):
    """Owners of the top envelope at fine samples, and exact cut points between them.

    Cuts are found by brentq on the difference of two *extended* arcs (continued outside
    the disk by a wall of slope 1e14 so that the function is continuous)."""
    xs = np.linspace(a, b, samples)
    owner = np.argmax(_arc_heights(pk, xs), axis=1)
    change = np.flatnonzero(owner[1:] != owner[:-1])

    def ext(p, x):
        dx = abs(x - pk.centres[p, 0])
        r = pk.radii[p]
        if dx <= r:
            return pk.centres[p, 1] + np.sqrt(r * r - dx * dx)
        return pk.centres[p, 1] - 1e14 * (dx - r)

    cuts = [a]
    for k in change:
        p, q = owner[k], owner[k + 1]
        cuts.append(brentq(lambda x: ext(p, x) - ext(q, x), xs[k], xs[k + 1], xtol=1e-14))
    cuts.append(b)
    owners = owner[np.r_[0, change + 1]]
    lengths = np.diff(cuts)
    out = {}
    for p, ln in zip(owners, lengths):
        out[int(p)] = out.get(int(p), 0.0) + ln
    return out


# -------------------------------------------------------------- side particles
def test_side_particles_on_a_lattice():
    nx, ny, d = 6, 5, 1.0
    pk = square_lattice(nx, ny, d)
    rows = np.arange(pk.n).reshape(ny, nx)
    np.testing.assert_array_equal(side_particles(pk, "left", 0.05), rows[:, 0])
    np.testing.assert_array_equal(side_particles(pk, "right", 0.05), rows[:, -1])
    np.testing.assert_array_equal(side_particles(pk, "bottom", 0.05), rows[0])
    np.testing.assert_array_equal(side_particles(pk, "top", 0.05), rows[-1])
    with pytest.raises(ParameterError):
        side_particles(pk, "front", 0.05)  # no z in 2D


def test_side_particles_tolerance_in_diameters():
    # gaps to the bottom (y = 0): 0.04 d, 0.06 d, -0.1 d (sticking out), 0.2 d (d = 1, 2, 1, 1)
    r = np.array([0.5, 1.0, 0.5, 0.5])
    gaps = np.array([0.04, 0.06 * 2, -0.1, 0.2])
    x = np.column_stack([[0.0, 3.0, 6.0, 9.0], r + gaps])
    pk = Packing(x, r, [-1.0, 0.0, 11.0, 5.0])
    np.testing.assert_array_equal(side_particles(pk, "bottom", 0.05), [0, 2])
    np.testing.assert_array_equal(side_particles(pk, "bottom", 0.06 + 1e-12), [0, 1, 2])


def test_side_particles_3d():
    pk = cubic_lattice(3, 1.0)
    z = pk.centres[:, 2]
    np.testing.assert_array_equal(side_particles(pk, "back", 0.05), np.flatnonzero(z == 0))
    np.testing.assert_array_equal(side_particles(pk, "front", 0.05), np.flatnonzero(z == 2))


# ------------------------------------------------------------ surface envelope


@pytest.mark.parametrize(
    "d",
    [1.0, 0.6],
)
def test_envelope_row_of_touching_disks(d):
    nx = 7
    pk = square_lattice(nx, 3, d)
    rows, lengths = surface_envelope(pk, "top")
    np.testing.assert_allclose(lengths.sum(), nx * d, rtol=0, atol=1e-12)
    top = np.arange(pk.n).reshape(3, nx)[-1]
    np.testing.assert_array_equal(rows, top)
    np.testing.assert_allclose(lengths, d, rtol=0, atol=1e-12)


def test_envelope_interval_beyond_the_particles():
    """An interval reaching past the outermost top disks: the uncovered ends belong to the
    end disks of the top row (where a membrane would rest), not to buried ones."""
    pk = square_lattice(7, 3, 1.0)  # top row: particles 14..20 at x = 0..6, y = 2
    rows, lengths = surface_envelope(pk, "top", interval=(-1.5, 7.0))
    np.testing.assert_allclose(lengths.sum(), 8.5, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rows, np.arange(14, 21))
    np.testing.assert_allclose(lengths, [2.0, 1, 1, 1, 1, 1, 1.5], rtol=0, atol=1e-12)


def test_envelope_single_row_interval():
    """Equal touching disks, an interval ending inside disks: interior ones get exactly d."""
    d = 1.0
    x = np.column_stack([np.arange(8) * d, np.zeros(8)])
    pk = Packing(x, np.full(8, 0.5 * d))
    a, b = 0.8, 5.3
    rows, lengths = surface_envelope(pk, "top", interval=(a, b))
    np.testing.assert_array_equal(rows, [1, 2, 3, 4, 5])
    np.testing.assert_allclose(lengths, [0.7, 1.0, 1.0, 1.0, 0.8], rtol=0, atol=1e-12)
    np.testing.assert_allclose(lengths.sum(), b - a, rtol=0, atol=1e-12)


def test_envelope_two_overlapping_disks_exact_crossing():
    c1, r1 = np.array([0.0, 0.0]), 1.0
    c2, r2 = np.array([1.5, 0.3]), 0.8
    pk = Packing(np.array([c1, c2]), np.array([r1, r2]))
    # circle intersection: along the line of centres at distance a from c1
    dist = np.linalg.norm(c2 - c1)
    a = (dist**2 + r1**2 - r2**2) / (2 * dist)
    h = np.sqrt(r1**2 - a**2)
    e = (c2 - c1) / dist
    perp = np.array([-e[1], e[0]])
    p_up = c1 + a * e + h * perp  # the upper intersection (perp has a positive y)
    assert p_up[1] > c1[1] and p_up[1] > c2[1]  # it lies on both upper arcs
    rows, lengths = surface_envelope(pk, "top")
    np.testing.assert_array_equal(rows, [0, 1])
    lo, hi = c1[0] - r1, c2[0] + r2
    np.testing.assert_allclose(lengths, [p_up[0] - lo, hi - p_up[0]], rtol=0, atol=1e-12)
    # the bottom: the lower intersection
    p_dn = c1 + a * e - h * perp
    rows, lengths = surface_envelope(pk, "bottom")
    np.testing.assert_allclose(lengths, [p_dn[0] - lo, hi - p_dn[0]], rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_envelope_rough_surface_against_brute_force(seed):
    pk = rough_surface_2d(seed)
    for a, b in ((0.0, 10.0), (1.37, 7.9)):
        rows, lengths = surface_envelope(pk, "top", interval=(a, b))
        np.testing.assert_allclose(lengths.sum(), b - a, rtol=0, atol=1e-12)
        assert np.all(lengths > 0)
        want = brute_force_envelope_2d(pk, a, b)
        assert set(rows.tolist()) == set(want)
        got = dict(zip(rows.tolist(), lengths))
        for p in want:
            assert abs(got[p] - want[p]) <= 1e-12, (p, got[p], want[p])


def test_envelope_left_and_right_sides():
    """The envelope of a side works in the side's own axes (here x: transposed rough surface)."""
    pk0 = rough_surface_2d(4)
    pk = Packing(pk0.centres[:, ::-1].copy(), pk0.radii, [-0.4, 0.0, 2.0, 10.0])
    rows, lengths = surface_envelope(pk, "right", interval=(0.5, 9.5))
    want = brute_force_envelope_2d(pk0, 0.5, 9.5)
    got = dict(zip(rows.tolist(), lengths))
    assert set(got) == set(want)
    for p in want:
        assert abs(got[p] - want[p]) <= 1e-12


def test_envelope_3d_areas():
    rng = np.random.default_rng(5)
    m = 150
    x = np.column_stack([rng.uniform(0, 3, m), rng.uniform(0, 1, m), rng.uniform(0, 2, m)])
    pk = Packing(x, rng.uniform(0.2, 0.4, m), [0, 0, 0, 3, 1.4, 2])
    rows, area = surface_envelope(pk, "top", interval=(0.3, 2.6), interval2=(0.1, 1.7))
    np.testing.assert_allclose(area.sum(), (2.6 - 0.3) * (1.7 - 0.1), rtol=1e-12)
    assert np.all(area > 0) and np.unique(rows).size == rows.size


def _membrane_visible(pk):
    """Brute force: spheres whose top is within their diameter of the top of every sphere
    whose projection overlaps theirs."""
    t = pk.centres[:, [0, 2]]
    top = pk.centres[:, 1] + pk.radii
    near = np.linalg.norm(t[:, None] - t[None], axis=-1) <= pk.radii[:, None] + pk.radii[None, :]
    local = np.max(np.where(near, top[None, :], -np.inf), axis=1)
    return top >= local - 2 * pk.radii


def test_envelope_3d_rough_surface_against_brute_force():
    """Owners at the same cell-centred samples, found over all particles a membrane can
    reach (no candidate filter), holes given to the nearest owner: the areas must agree."""
    rng = np.random.default_rng(8)
    g = np.arange(-0.1, 3.2, 0.45)
    base = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    m = 120
    xz = np.concatenate([base, rng.uniform(0, 3, (m, 2))])
    y = np.concatenate([np.zeros(len(base)), rng.uniform(0.0, 1.0, m)])
    # the smallest sphere lies on top: the samples' spacing is set by the spheres forming the envelope
    xz = np.concatenate([xz, [[1.3, 1.6]]])
    y = np.r_[y, 1.3]
    radii = np.r_[np.full(len(base), 0.35), rng.uniform(0.15, 0.45, m), 0.14]
    pk = Packing(np.column_stack([xz[:, 0], y, xz[:, 1]]), radii, [0, -0.35, 0, 3, 1.5, 3])
    (a0, b0), (a1, b1), res = (0.2, 2.7), (0.4, 2.9), 8
    rows, area = surface_envelope(pk, "top", interval=(a0, b0), interval2=(a1, b1), resolution=res)
    h = pk.radii.min() / res
    e0 = np.linspace(a0, b0, int(np.ceil((b0 - a0) / h)) + 1)
    e1 = np.linspace(a1, b1, int(np.ceil((b1 - a1) / h)) + 1)
    c0, c1 = 0.5 * (e0[1:] + e0[:-1]), 0.5 * (e1[1:] + e1[:-1])
    cell = np.outer(np.diff(e0), np.diff(e1))
    X, Z = np.meshgrid(c0, c1, indexing="ij")
    best = np.full(X.shape, -np.inf)
    owner = np.full(X.shape, -1)
    for p in np.flatnonzero(_membrane_visible(pk)):
        rho2 = pk.radii[p] ** 2 - (X - pk.centres[p, 0]) ** 2 - (Z - pk.centres[p, 2]) ** 2
        hp = np.where(rho2 >= 0, pk.centres[p, 1] + np.sqrt(np.maximum(rho2, 0)), -np.inf)
        win = hp > best
        best[win], owner[win] = hp[win], p
    hole = owner < 0
    if hole.any():
        from scipy.spatial import cKDTree

        pts = np.stack([X.ravel(), Z.ravel()], 1)
        _, k = cKDTree(pts[~hole.ravel()]).query(pts[hole.ravel()])
        owner.ravel()[np.flatnonzero(hole.ravel())] = owner.ravel()[~hole.ravel()][k]
    want = np.bincount(owner.ravel(), weights=cell.ravel(), minlength=pk.n)
    np.testing.assert_array_equal(rows, np.flatnonzero(want))
    np.testing.assert_allclose(area, want[rows], rtol=1e-12)
    assert np.any(pk.centres[rows, 1] > 0) and np.any(pk.centres[rows, 1] == 0)  # a rough surface


def test_envelope_3d_cubic_areas_sum():
    pk = cubic_lattice(4, 1.0)
    rows, area = surface_envelope(pk, "top", resolution=16)
    np.testing.assert_allclose(area.sum(), 16.0, rtol=1e-12)


def test_envelope_3d_cubic_top_layer():
    """Equal spheres in a square grid: each top sphere owns its square of side d."""
    d, n = 1.0, 4
    pk = cubic_lattice(n, d)
    rows, area = surface_envelope(pk, "top", resolution=16)  # 'top' is +y
    np.testing.assert_array_equal(rows, np.flatnonzero(pk.centres[:, 1] == (n - 1) * d))
    h = 0.5 * d / 16
    np.testing.assert_allclose(area, d * d, rtol=0, atol=4 * d * h)


def test_envelope_bad_interval():
    pk = square_lattice(3, 2, 1.0)
    with pytest.raises(ParameterError):
        surface_envelope(pk, "top", interval=(2.0, 1.0))


# ----------------------------------------------------------------------- loads
def test_pressure_total_force_2d():
    pk = rough_surface_2d(7)
    for p, start, stop in ((3.5, None, None), (-2.0, 1.2, 4.4)):
        ld = PressureLoad("top", p, start, stop)
        rows, f = ld.forces(pk)
        length = (stop if stop is not None else 10.0) - (start if start is not None else 0.0)
        np.testing.assert_allclose(f[:, 1].sum(), -p * length, rtol=1e-12)
        np.testing.assert_allclose(f[:, 0], 0.0, atol=0)
        F = load_vector(pk, [ld]).reshape(pk.n, 3)
        np.testing.assert_allclose(F[:, 1].sum(), -p * length, rtol=1e-12)
        np.testing.assert_allclose(F[:, 2], 0.0, atol=0)
        assert set(np.flatnonzero(F[:, 1])) <= set(rows.tolist())
    # on the left side the pressure pushes in +x
    rows, f = PressureLoad("left", 2.0).forces(pk)
    np.testing.assert_allclose(f[:, 0].sum(), 2.0 * (2.0 + 0.4), rtol=1e-12)


def test_pressure_total_force_3d():
    pk = cubic_lattice(3, 1.0)
    ld = PressureLoad("top", 4.0, 0.0, 1.5, -0.5, 1.0)
    F = load_vector(pk, [ld]).reshape(pk.n, 6)
    np.testing.assert_allclose(F[:, 1].sum(), -4.0 * 1.5 * 1.5, rtol=1e-12)
    np.testing.assert_allclose(F[:, [0, 2, 3, 4, 5]], 0.0, atol=0)


def test_point_loads_add_up():
    pk = square_lattice(3, 3, 1.0)
    F = load_vector(pk, [PointLoad([1, 4, 1], {"fx": [1.0, 2.0, 3.0], "m": 0.5}), PointLoad([4], {"fy": -1.0})])
    F = F.reshape(pk.n, 3)
    np.testing.assert_allclose(F[1], [4.0, 0.0, 1.0])
    np.testing.assert_allclose(F[4], [2.0, -1.0, 0.5])
    assert np.count_nonzero(F) == 5
    with pytest.raises(ParameterError):
        load_vector(pk, [PointLoad([0], {"mz": 1.0})])
    with pytest.raises(ParameterError):
        load_vector(pk, [PointLoad([9], {"fx": 1.0})])


# ----------------------------------------------------------------- constraints
def test_constraints_indices_and_values():
    pk = square_lattice(4, 3, 1.0)
    dofs, vals = constraints(pk, [Support({"uy": 0.0}, side="bottom"), Support({"rot": [0.1, 0.2]}, particles=[5, 2])])
    want = {p * 3 + 1: 0.0 for p in range(4)} | {5 * 3 + 2: 0.1, 2 * 3 + 2: 0.2}
    np.testing.assert_array_equal(dofs, sorted(want))
    np.testing.assert_allclose(vals, [want[k] for k in sorted(want)])


def test_constraints_same_value_twice_is_fine_conflict_raises():
    pk = square_lattice(4, 3, 1.0)
    dofs, vals = constraints(pk, [Support({"ux": 0.0}, side="left"), Support({"ux": 0.0}, side="bottom")])
    assert dofs.size == 3 + 4 - 1
    with pytest.raises(ParameterError, match="twice"):
        constraints(pk, [Support({"ux": 0.0}, side="left"), Support({"ux": 0.01}, side="bottom")])
    with pytest.raises(ParameterError, match="twice"):
        constraints(pk, [Support({"uy": [0.0, 1.0]}, particles=[3, 3])])


def test_constraints_bad_input():
    pk = square_lattice(4, 3, 1.0)
    with pytest.raises(ParameterError):
        constraints(pk, [Support({"uz": 0.0}, side="left")])  # no uz in 2D
    with pytest.raises(ParameterError):
        constraints(pk, [Support({"ux": [0.0, 1.0]}, side="left")])  # 3 particles on the side
    with pytest.raises(ParameterError):
        constraints(pk, [Support({"ux": 0.0}, particles=[12])])
    with pytest.raises(ParameterError):
        constraints(pk, [Support({"ux": 0.0})])  # neither side nor particles


# --------------------------------------------------------------- diagnosis
def _lattice_problem(nx=5, ny=4):
    pk = square_lattice(nx, ny, 1.0)
    return pk, detect_contacts(pk, tol=1e-6)


@pytest.mark.parametrize(
    ("supports", "free"),
    [
        ([Support({"uy": 0.0}, side="bottom")], ["translation in x"]),
        ([Support({"ux": 0.0}, side="left")], ["translation in y"]),
        ([Support({"rot": 0.0}, side="left")], ["translation in x", "translation in y"]),
        ([Support({"ux": 0.0, "uy": 0.0}, particles=[0])], ["rotation about"]),
    ],
)
def test_free_rigid_motions_named(supports, free):
    pk, c = _lattice_problem()
    loads = [PointLoad([7], {"fy": -1.0})]
    with pytest.raises(SingularSystemError) as info:
        solve_dem(pk, c, SPRINGS, supports, loads)
    for name in free:
        assert name in str(info.value)
    for name in {"translation in x", "translation in y", "rotation about z"} - set(free):
        assert name not in str(info.value)


def test_enough_supports_solve():
    pk, c = _lattice_problem()
    # uy on the base stops translation y and rotation; ux on one particle stops translation x
    res = solve_dem(pk, c, SPRINGS, [Support({"uy": 0.0}, side="bottom"), Support({"ux": 0.0}, particles=[0])],
                    [PointLoad([17], {"fx": 1.0})])
    assert res.residual < 1e-10
    # statics: out_of_balance = load + contact forces; zero at free DOFs, and the only
    # horizontal support (ux of particle 0) takes the whole horizontal load
    net = res.out_of_balance
    free = np.ones_like(net, dtype=bool)
    free[0:5, 1] = False
    free[0, 0] = False
    assert np.abs(net[free]).max() < 1e-12
    np.testing.assert_allclose(net[0, 0], 1.0, rtol=1e-10)
    np.testing.assert_allclose(net[:, 0].sum(), 1.0, rtol=1e-12)


def test_free_rigid_motions_3d():
    pk = cubic_lattice(3, 1.0)
    back = np.flatnonzero(pk.centres[:, 2] == 0)
    cm = np.zeros((pk.n, 6), dtype=bool)
    cm[back, 2] = True  # only uz on the back face
    free = free_rigid_motions(pk.centres, cm.ravel())
    assert sorted(free) == ["rotation about z", "translation in x", "translation in y"]
    cm[back, :3] = True
    assert free_rigid_motions(pk.centres, cm.ravel()) == []
    c = detect_contacts(pk, tol=1e-6)
    with pytest.raises(SingularSystemError, match="rotation about z"):
        solve_dem(pk, c, SPRINGS, [Support({"uz": 0.0}, side="back")], [PointLoad([13], {"fz": 1.0})])


def _with_rattler(pair=False):
    """A 5 x 4 lattice plus one isolated particle (row 20) or an isolated touching pair (20, 21)."""
    pk0 = square_lattice(5, 4, 1.0)
    extra = np.array([[20.0, 0.0], [21.0, 0.0]]) if pair else np.array([[10.0, 10.0]])
    pk = Packing(np.concatenate([pk0.centres, extra]), np.full(pk0.n + len(extra), 0.5))
    return pk, detect_contacts(pk, tol=1e-6)


SUP = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, particles=np.arange(5))]
LOAD = [PointLoad([17], {"fy": -1.0, "fx": 0.3})]


def _check_removed(pk, res, removed):
    np.testing.assert_array_equal(np.flatnonzero(res.removed), removed)
    np.testing.assert_array_equal(res.movements[removed], 0.0)
    assert res.dofs == 20 * 3
    # the lattice is solved as if the extra particles were not there
    pk_l = square_lattice(5, 4, 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ref = solve_dem(pk_l, detect_contacts(pk_l, tol=1e-6), SPRINGS, SUP, LOAD)
    np.testing.assert_allclose(res.movements[:20], ref.movements, rtol=1e-12, atol=1e-15)


def test_rattler_removed_with_warning():
    pk, c = _with_rattler()
    with pytest.warns(RattlerWarning):
        res = solve_dem(pk, c, SPRINGS, SUP, LOAD)
    _check_removed(pk, res, [20])


def test_unsupported_cluster_removed_with_warning():
    pk, c = _with_rattler(pair=True)
    with pytest.warns(RattlerWarning):
        res = solve_dem(pk, c, SPRINGS, SUP, LOAD)
    _check_removed(pk, res, [20, 21])


def test_rattlers_error_mode_and_loaded_rattler():
    pk, c = _with_rattler()
    with pytest.raises(SingularSystemError, match="no contacts"):
        solve_dem(pk, c, SPRINGS, SUP, LOAD, rattlers="error")
    with pytest.raises(SingularSystemError, match="loaded"):
        solve_dem(pk, c, SPRINGS, SUP, [PointLoad([20], {"fy": -1.0})])
    pk, c = _with_rattler(pair=True)
    with pytest.raises(SingularSystemError, match="not connected to any support"):
        solve_dem(pk, c, SPRINGS, SUP, LOAD, rattlers="error")
    with pytest.raises(ParameterError):
        solve_dem(pk, c, SPRINGS, SUP, [], rattlers="ignore")


def test_envelope_3d_skips_spheres_seen_through_holes():
    """A sphere in the corner column below the top layer shows through the gap at the
    walls; a membrane would not reach it, so it carries no pressure."""
    top = cubic_lattice(4, 1.0)
    x = top.centres.copy()
    layer = x[:, 1] == x[:, 1].max()
    deep = np.array([[0.2, 0.7, 0.2]])  # low, next to the corner, radius 0.2
    pk = Packing(np.concatenate([x[layer] + [0.3, 0, 0.3], deep]), np.r_[top.radii[layer], 0.2],
                 [0, -0.5, 0, 4.3, 3.6, 4.3])
    rows, area = surface_envelope(pk, "top", interval=(0.0, 4.3), interval2=(0.0, 4.3), resolution=8)
    assert pk.n - 1 not in rows
    np.testing.assert_allclose(area.sum(), 4.3 * 4.3, rtol=1e-12)


def test_a_pressure_envelope_is_found_once_per_packing_load_and_removed_set(monkeypatch):
    """The DEM's load vector and the case's settlement ask for the same envelope (3D 1e5 spheres: 1.2 s
    each); it is kept on the packing, and the forces scale with the value."""
    import grainpolar.boundary as b
    from grainpolar.generate import RadiusDistribution, random_disks

    p = random_disks(200, (0, 0, 14, 14), radii=RadiusDistribution.uniform(0.45, 0.55), seed=2)
    calls = []
    real = b.surface_envelope
    monkeypatch.setattr(b, "surface_envelope", lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    load = b.PressureLoad("top", 3.0, 2.0, 9.0)
    rows, f = b.pressure_forces(p, load)
    rows2, f2 = b.pressure_forces(p, b.PressureLoad("top", -1.5, 2.0, 9.0))
    assert len(calls) == 1
    np.testing.assert_array_equal(rows2, rows)
    np.testing.assert_array_equal(f2, -0.5 * f)
    # against the envelope computed afresh
    r0, m0 = real(p, "top", (2.0, 9.0))
    np.testing.assert_array_equal(rows, r0)
    np.testing.assert_array_equal(f[:, 1], -3.0 * m0)
    drop = np.zeros(p.n, dtype=bool)
    drop[rows[0]] = True  # a removed surface particle: another envelope, under it
    rows3, _ = b.pressure_forces(p, load, drop)
    assert len(calls) == 2 and rows[0] not in rows3
    b.pressure_forces(p, load, drop.copy())
    assert len(calls) == 2
    rows3[:] = -1  # the caller's copy: the kept envelope is untouched
    assert b.pressure_forces(p, load, drop)[0].min() >= 0


@pytest.mark.parametrize("kind", ["random", "lattice"])
def test_the_chunked_search_of_the_highest_particle_equals_the_brute_force_one(kind, monkeypatch):
    """_top_at works in strips, and in 3D in blocks of a strip, each against the candidates within reach; at
    every sample point it must pick the particle that the search over all candidates picks, ties (a lattice)
    included."""
    import grainpolar.boundary as b
    from grainpolar.generate import RadiusDistribution, random_spheres

    if kind == "random":
        p = random_spheres(600, (0, 0, 0, 7, 7, 7), radii=RadiusDistribution.uniform(0.3, 0.7), seed=8)
    else:
        g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
        p = Packing(g, np.full(len(g), 0.5), box=[0, 0, 0, 6, 6, 6])
    axis, sign, tang = b.side_axis("top", 3)
    cand = b._candidates(p, axis, sign, tang)
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.uniform(0, 7, (3000, 2)), np.stack(np.meshgrid(np.arange(0, 6.01, 0.25),
                                                                             np.arange(0, 6.01, 0.25)), -1).reshape(-1, 2)])
    monkeypatch.setattr(b, "_BLOCK", 64)  # many blocks
    got = b._top_at(p, axis, sign, tang, cand, pts, budget=20_000)  # many strips
    want = b._highest(p, axis, sign, tang, cand, pts, np.arange(cand.size))
    np.testing.assert_array_equal(got, want)
    assert (want >= 0).any() and (want < 0).any()


@pytest.mark.parametrize("dim", [2, 3])
def test_the_envelope_of_an_interval_filters_only_the_candidates_near_it(dim, monkeypatch):
    """The membrane filter sees only the candidates within three largest radii of the load's interval (at
    3D 1e6 it took 5.9 s over the whole top for a load on a fifth of it); the envelope is the one found
    over the whole side, on random packings and on a lattice (whose every particle is a column candidate)."""
    import grainpolar.boundary as b
    from grainpolar.generate import RadiusDistribution, random_disks, random_spheres

    if dim == 2:
        packings = [random_disks(500, (0, 0, 20, 20), radii=RadiusDistribution.uniform(0.3, 0.7), seed=3)]
        g = np.stack(np.meshgrid(np.arange(20), np.arange(10), indexing="ij"), -1).reshape(-1, 2) + 0.5
        packings.append(Packing(g, np.full(len(g), 0.5), box=[0, 0, 20, 10]))
    else:
        packings = [random_spheres(700, (0, 0, 0, 8, 8, 8), radii=RadiusDistribution.uniform(0.3, 0.7), seed=3)]
        g = np.stack(np.meshgrid(*[np.arange(8)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
        packings.append(Packing(g, np.full(len(g), 0.5), box=[0, 0, 0, 8, 8, 8]))
    seen = []
    real = b._membrane_filter
    monkeypatch.setattr(b, "_membrane_filter", lambda p, cand, *a: seen.append(cand.size) or real(p, cand, *a))
    for p in packings:
        ivs = ((6.0, 9.5), None) if dim == 2 else ((2.0, 4.0), (1.0, 3.0))
        for side in ("top", "left"):
            seen.clear()
            rows, m = b.surface_envelope(p, side, *ivs)
            monkeypatch.setattr(b, "_INTERVAL_REACH", np.inf)  # every candidate: the whole side's filter
            rows0, m0 = b.surface_envelope(p, side, *ivs)
            monkeypatch.setattr(b, "_INTERVAL_REACH", 3.0)
            np.testing.assert_array_equal(rows, rows0)
            np.testing.assert_array_equal(m, m0)
            assert seen[0] < seen[1]
