"""The exact static DEM: patch tests, hand-solved small systems, solver back ends.

* Patch test: on lattices with one particle per cell, prescribing the outer layer
  to an affine displacement ``u = u0 + H x`` with rotation equal to the material
  rotation ``psi = (1/2) curl u`` must give the affine field in the interior.
  With rotations ``psi + omega`` the affine field is not in equilibrium: the
  forces on interior particles still cancel but each carries the torque
  ``-Z R d k_s omega`` (2D) or ``-(2Z/3) R d k_s omega`` (3D), derived below.
* Two disks, a chain of disks, two spheres: solved by hand.
* cholmod, superlu and amg agree.
"""

from __future__ import annotations

import numpy as np
import pytest

from grainpolar.boundary import PointLoad, PressureLoad, Support
from grainpolar.contacts import contacts_from_pairs, detect_contacts
from grainpolar.dem import contact_results, out_of_balance, solve_dem
from grainpolar.packing import Packing
from grainpolar.solvers import available_solvers
from grainpolar.springs import Springs

SQ3 = np.sqrt(3.0)
EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0


# ------------------------------------------------------------------ lattices
def hex_lattice(nx, ny, d):
    h = 0.5 * SQ3 * d
    x = np.array([[i * d + 0.5 * d * (j % 2), j * h] for j in range(ny) for i in range(nx)])
    return Packing(x, np.full(len(x), 0.5 * d), [-0.5 * d, -0.5 * h, nx * d - 0.5 * d, ny * h - 0.5 * h])


def square_lattice(nx, ny, d):
    x = np.array([[i * d, j * d] for j in range(ny) for i in range(nx)], dtype=float)
    return Packing(x, np.full(len(x), 0.5 * d), [-0.5 * d, -0.5 * d, (nx - 0.5) * d, (ny - 0.5) * d])


def cubic_lattice(n, d):
    g = np.arange(n) * d
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    lo, hi = -0.5 * d, (n - 0.5) * d
    return Packing(x, np.full(len(x), 0.5 * d), [lo, lo, lo, hi, hi, hi])


def fcc_lattice(n, d):
    """FCC, nearest-neighbour distance d; n = (nx, ny, nz) or an int: conventional cubes of side d sqrt2."""
    nx, ny, nz = (n, n, n) if np.isscalar(n) else n
    a = d * np.sqrt(2.0)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    cells = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3) * a
    x = (cells[:, None, :] + basis[None]).reshape(-1, 3)
    lo = np.full(3, -0.25 * a)
    hi = np.array([nx, ny, nz]) * a - 0.25 * a
    return Packing(x, np.full(len(x), 0.5 * d), np.r_[lo, hi])


LATTICES = {
    # name: (builder, full coordination)
    "hexagonal": (lambda: hex_lattice(9, 8, 1.0), 6),
    "square": (lambda: square_lattice(8, 7, 0.8), 4),
    "simple-cubic": (lambda: cubic_lattice(5, 1.0), 6),
    "fcc": (lambda: fcc_lattice(3, 1.0), 12),
}


def material_rotation(H):
    """psi = (1/2) curl u for u_i = H_ij x_j: psi_i = (1/2) Xi_ijk d_j u_k = (1/2) Xi_ijk H_kj.

    2D: psi_3 = (1/2)(d_1 u_2 - d_2 u_1) = (1/2)(H_21 - H_12).
    """
    if H.shape[0] == 2:
        return 0.5 * (H[1, 0] - H[0, 1])
    return 0.5 * np.einsum("ijk,kj->i", EPS, H)


def affine_field(pk, H, u0, w):
    u = u0 + pk.centres @ H.T
    if pk.dim == 2:
        return np.column_stack([u, np.full(pk.n, w)])
    return np.concatenate([u, np.tile(w, (pk.n, 1))], axis=1)


def prescribe_all(pk, rows, U):
    names = ("ux", "uy", "rot") if pk.dim == 2 else ("ux", "uy", "uz", "rx", "ry", "rz")
    return Support(values={nm: U[rows, k] for k, nm in enumerate(names)}, particles=rows)


def patch_problem(name, seed):
    build, full = LATTICES[name]
    pk = build()
    c = detect_contacts(pk, tol=1e-6)
    counts = c.counts(pk.n)
    assert counts.max() == full
    boundary = np.flatnonzero(counts < full)
    inner = np.flatnonzero(counts == full)
    assert inner.size >= 8
    rng = np.random.default_rng(seed)
    H = 0.01 * rng.normal(size=(pk.dim, pk.dim))
    u0 = 0.01 * rng.normal(size=pk.dim)
    return pk, c, boundary, inner, H, u0


# ---------------------------------------------------------------- 6. patch
@pytest.mark.parametrize("name", list(LATTICES))
def test_patch_test_reproduces_affine_field(name):
    pk, c, boundary, inner, H, u0 = patch_problem(name, seed=7)
    sp = Springs(kn=1000.0, ks=400.0, gt=100.0, gn=60.0)
    U = affine_field(pk, H, u0, material_rotation(H))
    res = solve_dem(pk, c, sp, supports=[prescribe_all(pk, boundary, U)])
    err = np.abs(res.movements - U).max() / np.abs(U).max()
    assert err < 1e-10, f"patch test error {err:.2e}"
    # the affine field with w = psi is in equilibrium on its own: no out-of-balance inside
    _, F, _, _ = contact_results(pk, c, sp, U)
    net = out_of_balance(pk, c, F, np.zeros(pk.n * U.shape[1]))
    fscale = np.abs(F).max()
    assert np.abs(net[inner]).max() <= 1e-12 * fscale * pk.radii.max()


@pytest.mark.parametrize("name", list(LATTICES))
def test_patch_test_with_wrong_rotations_fails(name):
    """Rotations psi + omega on the boundary: the interior is not that affine field."""
    pk, c, boundary, inner, H, u0 = patch_problem(name, seed=8)
    ks, d, R = 400.0, 2 * pk.radii[0], pk.radii[0]
    sp = Springs(kn=1000.0, ks=ks, gt=100.0)
    psi = material_rotation(H)
    omega = 0.01 if pk.dim == 2 else np.array([0.01, -0.004, 0.007])
    U = affine_field(pk, H, u0, psi + omega)
    # the affine field itself: forces balance on interior particles, torques do not
    _, F, _, _ = contact_results(pk, c, sp, U)
    net = out_of_balance(pk, c, F, np.zeros(U.size))
    nd = pk.dim
    fscale = np.abs(F).max()
    assert np.abs(net[inner, :nd]).max() <= 1e-12 * fscale
    Z = int(c.counts(pk.n).max())
    # delta = -omega x l on each contact, f = k_s delta (tangential), torque r x f with r = R n:
    # 2D  sum -R d k_s omega (n x s) = -Z R d k_s omega
    # 3D  sum -R d k_s (omega - n (n.omega)) = -(Z - Z/3) R d k_s omega  (sum nn = Z/3 I)
    want = -Z * R * d * ks * omega if nd == 2 else -(2.0 * Z / 3.0) * R * d * ks * omega
    torque = net[inner, nd:]
    np.testing.assert_allclose(torque, np.broadcast_to(np.atleast_1d(want), torque.shape), rtol=1e-10)
    # and the DEM does not return that field inside
    res = solve_dem(pk, c, sp, supports=[prescribe_all(pk, boundary, U)])
    np.testing.assert_allclose(res.movements[boundary], U[boundary], rtol=0, atol=1e-15)
    dev = np.abs(res.movements[inner, nd:] - U[inner, nd:]).max()
    assert dev > 0.05 * np.abs(omega).max(), f"interior rotations stay at psi + omega (deviation {dev:.2e})"
    # yet it is in equilibrium at the free DOFs
    assert np.abs(res.out_of_balance[inner]).max() <= 1e-9 * fscale


# ----------------------------------------------------- 7. hand-solved cases
def _two_disks(r0=1.0, r1=1.0, x1=2.0):
    pk = Packing(np.array([[0.0, 0.0], [x1, 0.0]]), np.array([r0, r1]))
    return pk, contacts_from_pairs(pk, [0], [1])


FIXED_2D = {"ux": 0.0, "uy": 0.0, "rot": 0.0}


def test_two_disks_axial():
    pk, c = _two_disks()
    kn, ks, gt, F = 250.0, 90.0, 7.0, 3.0
    res = solve_dem(pk, c, Springs(kn=kn, ks=ks, gt=gt), [Support(FIXED_2D, particles=[0])], [PointLoad([1], {"fx": F})])
    np.testing.assert_allclose(res.movements, [[0, 0, 0], [F / kn, 0, 0]], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.forces, [[F, 0, 0]], rtol=1e-12, atol=1e-13)  # tension: on i towards j
    np.testing.assert_allclose(res.energy, 0.5 * F**2 / kn, rtol=1e-12)


@pytest.mark.parametrize(("r0", "r1", "x1"), [(1.0, 1.0, 2.0), (1.0, 0.5, 1.6), (0.7, 1.2, 1.7)])
def test_two_disks_transverse_and_moment(r0, r1, x1):
    """Right disk j free, left fixed.  Contact point on the line of centres at
    x_c = r0 + g/2; j's arm r^c = (-a, 0) with a = x1 - x_c.

    delta = (u_x, u_y - a w), theta = w; f (on i) = (kn u_x, ks (u_y - a w)), m = gt w.
    On j: force -f, moment -gt w + a ks (u_y - a w).  Equilibrium with load (0, F, M):
      ks (u_y - a w) = F,   gt w = a F + M
    so w = (a F + M)/gt, u_y = F/ks + a w.
    """
    pk, c = _two_disks(r0, r1, x1)
    g = x1 - r0 - r1
    a = x1 - (r0 + 0.5 * g)
    kn, ks, gt = 300.0, 120.0, 4.5
    sp = Springs(kn=kn, ks=ks, gt=gt)
    sup = [Support(FIXED_2D, particles=[0])]
    for F, M in ((2.0, 0.0), (0.0, 1.5), (-1.0, 0.4)):
        res = solve_dem(pk, c, sp, sup, [PointLoad([1], {"fy": F, "m": M})])
        w = (a * F + M) / gt
        uy = F / ks + a * w
        np.testing.assert_allclose(res.movements[1], [0.0, uy, w], rtol=1e-12, atol=1e-15)
        # reaction at the fixed disk: the contact's action on it balances the load, and its
        # moment about x_0 balances the load's moment M + F x1
        np.testing.assert_allclose(res.out_of_balance[0], [0.0, F, M + F * x1], rtol=1e-12, atol=1e-12)
        assert np.abs(res.out_of_balance[1]).max() <= 1e-12 * (abs(F) + abs(M))


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, 0.8), (-0.28, 0.96)])
def test_chain_in_series(direction):
    """n + 1 collinear disks, the first fixed, an axial force on the last: u_k = F sum_{c<k} 1/kn_c."""
    e = np.asarray(direction)
    n_springs = 4
    rng = np.random.default_rng(3)
    r = rng.uniform(0.3, 0.8, n_springs + 1)
    s = np.concatenate([[0.0], np.cumsum(r[:-1] + r[1:])])  # touching
    x = s[:, None] * e[None]
    pk = Packing(x, r)
    c = detect_contacts(pk, tol=1e-9)
    assert c.n == n_springs
    kn = rng.uniform(50.0, 200.0, n_springs)
    F = 2.5
    res = solve_dem(
        pk, c, Springs(kn=kn, ks=30.0, gt=2.0), [Support(FIXED_2D, particles=[0])],
        [PointLoad([n_springs], {"fx": F * e[0], "fy": F * e[1]})],
    )
    along = F * np.concatenate([[0.0], np.cumsum(1.0 / kn)])
    want = np.column_stack([along * e[0], along * e[1], np.zeros(n_springs + 1)])
    np.testing.assert_allclose(res.movements, want, rtol=0, atol=1e-12 * along.max())
    np.testing.assert_allclose(res.movements[-1, :2] @ e, F * np.sum(1.0 / kn), rtol=1e-12)


def test_chain_equal_springs_u_end():
    n_springs, kn, F = 5, 80.0, 1.3
    pk = Packing(np.column_stack([np.arange(n_springs + 1.0), np.zeros(n_springs + 1)]), np.full(n_springs + 1, 0.5))
    c = detect_contacts(pk, tol=1e-9)
    res = solve_dem(pk, c, Springs(kn=kn, ks=20.0, gt=1.0), [Support(FIXED_2D, particles=[0])], [PointLoad([n_springs], {"fx": F})])
    np.testing.assert_allclose(res.movements[-1], [n_springs * F / kn, 0, 0], rtol=1e-12, atol=1e-14)
    # every spring carries F in tension
    np.testing.assert_allclose(res.forces[:, 0], F, rtol=1e-12)


FIXED_3D = {k: 0.0 for k in ("ux", "uy", "uz", "rx", "ry", "rz")}


def test_two_spheres_along_z():
    """Spheres of radius 1 at z = 0 and 2, the lower fixed.  r^c = (0, 0, -a), a = 1.

    w x r^c = (-a w_y, a w_x, 0) so delta = (u_x - a w_y, u_y + a w_x, u_z), theta = w.
    r^c x f = (a f_y, -a f_x, 0); j's moment: -g w - r^c x f.  With kt = ks, gs = gt:
      F_x: ks (u_x - a w_y) = F,  gt w_y = a F     F_y: ks (u_y + a w_x) = F,  gt w_x = -a F
      F_z: u_z = F/kn                              M_z: w_z = M/gn (twist)
      M_x: f = 0 so u_y = -a w_x, gt w_x = M
    """
    pk = Packing(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]]), np.ones(2))
    c = contacts_from_pairs(pk, [0], [1])
    kn, ks, gt, gn, a = 500.0, 150.0, 12.0, 3.0, 1.0
    sp = Springs(kn=kn, ks=ks, gt=gt, gn=gn)
    sup = [Support(FIXED_3D, particles=[0])]
    F, M = 2.0, 0.7
    cases = [
        ({"fz": F}, [0, 0, F / kn, 0, 0, 0]),
        ({"fx": F}, [F / ks + a**2 * F / gt, 0, 0, 0, a * F / gt, 0]),
        ({"fy": F}, [0, F / ks + a**2 * F / gt, 0, -a * F / gt, 0, 0]),
        ({"mz": M}, [0, 0, 0, 0, 0, M / gn]),
        ({"mx": M}, [0, -a * M / gt, 0, M / gt, 0, 0]),
    ]
    for load, want in cases:
        res = solve_dem(pk, c, sp, sup, [PointLoad([1], load)])
        np.testing.assert_allclose(res.movements[1], want, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(res.movements[0], 0, atol=0)


def test_two_spheres_oblique_axial():
    rng = np.random.default_rng(5)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    pk = Packing(np.array([[0.0, 0.0, 0.0], 1.5 * n]), np.array([0.9, 0.7]))  # overlap 0.1
    c = contacts_from_pairs(pk, [0], [1])
    kn, F = 40.0, 0.3
    res = solve_dem(pk, c, Springs(kn=kn, ks=10.0, gt=1.0, kt=17.0, gs=0.4), [Support(FIXED_3D, particles=[0])],
                    [PointLoad([1], dict(zip(("fx", "fy", "fz"), F * n)))])
    np.testing.assert_allclose(res.movements[1], np.r_[F / kn * n, 0, 0, 0], rtol=0, atol=1e-14)


# --------------------------------------------------------- 10. solvers
def _perturbed(pk, amp, seed):
    rng = np.random.default_rng(seed)
    return Packing(pk.centres + amp * rng.uniform(-1, 1, pk.centres.shape), pk.radii, pk.box)


def _solver_problem(dim):
    """Perturbed lattices of more than 1000 particles, so that AMG builds a real hierarchy
    (pyamg counts BSR block rows against max_coarse) instead of one dense coarse solve."""
    if dim == 2:
        pk = _perturbed(hex_lattice(36, 32, 1.0), 0.03, 1)
        fixed = FIXED_2D
    else:
        pk = _perturbed(fcc_lattice((6, 7, 6), 1.0), 0.02, 2)
        fixed = FIXED_3D
    c = detect_contacts(pk, tol=0.1)
    rng = np.random.default_rng(9)
    sp = Springs(kn=rng.uniform(500, 1500, c.n), ks=rng.uniform(100, 500, c.n), gt=rng.uniform(10, 100, c.n))
    names = ("fx", "fy", "m") if dim == 2 else ("fx", "fy", "fz", "mx", "my", "mz")
    point = PointLoad(np.arange(pk.n), {k: rng.normal(size=pk.n) for k in names})
    loads = [point, PressureLoad("top", 10.0)] if dim == 2 else [point]
    return pk, c, sp, [Support(fixed, side="bottom")], loads


@pytest.mark.parametrize("dim", [2, 3])
def test_solver_back_ends_agree(dim):
    pk, c, sp, sup, loads = _solver_problem(dim)
    names = [s for s in ("cholmod", "superlu", "amg") if s in available_solvers()]
    assert set(names) == {"cholmod", "superlu", "amg"}
    out = {s: solve_dem(pk, c, sp, sup, loads, solver=s, rtol=1e-13) for s in names}
    ref = out["superlu"].movements
    scale = np.abs(ref).max()
    assert scale > 0
    for s in names:
        assert out[s].solve_info.method == s
        err = np.abs(out[s].movements - ref).max() / scale
        assert err < 1e-8, f"{s} differs from superlu by {err:.2e}"
        assert out[s].residual < 1e-8
    # and the direct solution is in equilibrium at every free DOF (supports only at the base)
    res = out["cholmod"]
    assert res.residual < 1e-10
