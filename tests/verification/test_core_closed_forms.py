"""Closed forms and identities of the micromechanical micropolar model (core, no solve).

Each expected value is independent of the code under test:

* rigid-body motions give no relative movement, force or stress (eqns 1, 2);
* the hexagonal-lattice tensors of the theory notes, and the simple-cubic ones
  derived the same way (``A = (1/2V) sum_c L^T K L`` with ``r^c = -R n``);
* symmetries of ``A^a`` (``a_ijkl = a_klij``, ``c_ijkl = c_klij``, ``b = 0`` for
  centro-symmetric neighbourhoods, positive semi-definite);
* energy equivalence ``(1/2) U^T K U = (1/2) sum_c D.K^c D`` with ``D`` and
  ``K^c`` written out here by hand, particle stress ``= A^a E^a`` for affine
  fields, and the average identity ``(1/V) sum_a V^a s^a = (1/V) sum_c l f``;
* the fabric operator reproduces the relative movements of affine fields (eqns 21, 22).
"""

from __future__ import annotations

import numpy as np
import pytest

from grainpolar.contacts import detect_contacts
from grainpolar.dem import assemble_stiffness, contact_results
from grainpolar.kinematics import contact_forces, relative_movements
from grainpolar.micropolar import (
    average_stress,
    constitutive_tensors,
    fabric_operator,
    particle_stresses,
    strain_from_gradients,
)
from grainpolar.packing import Packing
from grainpolar.springs import Springs, contact_stiffness

SQ3 = np.sqrt(3.0)
EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0


# ------------------------------------------------------------------ lattices
def hex_lattice(nx, ny, d):
    """Hexagonal rows of touching disks; the box holds exactly nx*ny cells of area (sqrt3/2) d^2."""
    h = 0.5 * SQ3 * d
    x = np.array([[i * d + 0.5 * d * (j % 2), j * h] for j in range(ny) for i in range(nx)])
    box = [-0.5 * d, -0.5 * h, nx * d - 0.5 * d, ny * h - 0.5 * h]
    return Packing(x, np.full(len(x), 0.5 * d), box)


def square_lattice(nx, ny, d):
    x = np.array([[i * d, j * d] for j in range(ny) for i in range(nx)], dtype=float)
    return Packing(x, np.full(len(x), 0.5 * d), [-0.5 * d, -0.5 * d, (nx - 0.5) * d, (ny - 0.5) * d])


def cubic_lattice(n, d):
    g = np.arange(n) * d
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    lo, hi = -0.5 * d, (n - 0.5) * d
    return Packing(x, np.full(len(x), 0.5 * d), [lo, lo, lo, hi, hi, hi])


def fcc_lattice(n, d):
    """FCC with nearest-neighbour distance d; n^3 conventional cubes of side d*sqrt2."""
    a = d * np.sqrt(2.0)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    g = np.arange(n) * a
    cells = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = (cells[:, None, :] + basis[None]).reshape(-1, 3)
    lo, hi = -0.25 * a, n * a - 0.25 * a
    return Packing(x, np.full(len(x), 0.5 * d), [lo, lo, lo, hi, hi, hi])


def random_packing(n, dim, seed):
    """Random centres; detected with a large tolerance so that gaps and overlaps both occur."""
    rng = np.random.default_rng(seed)
    box = 6.0 if dim == 2 else 3.0
    x = rng.uniform(0.0, box, size=(n, dim))
    r = rng.uniform(0.35, 0.6, size=n)
    return Packing(x, r)


def random_springs(c, dim, seed, frame_free=True):
    """Per-contact spring arrays.  ``frame_free``: kt = ks and gs = gt (3D), so K^c does
    not depend on the choice of tangents and can be written by hand."""
    rng = np.random.default_rng(seed)
    kn = rng.uniform(1.0, 3.0, c.n)
    ks = rng.uniform(0.2, 1.5, c.n)
    gt = rng.uniform(0.05, 0.5, c.n)
    if dim == 2:
        return Springs(kn=kn, ks=ks, gt=gt)
    gn = rng.uniform(0.05, 0.5, c.n)
    if frame_free:
        return Springs(kn=kn, ks=ks, gt=gt, kt=ks, gn=gn, gs=gt)
    return Springs(kn=kn, ks=ks, gt=gt, kt=rng.uniform(0.2, 1.5, c.n), gn=gn, gs=rng.uniform(0.05, 0.5, c.n))


# ---------------------------------------------- hand-written reference maths
def hand_relative(pk, c, U):
    """delta = (u_j + w_j x r^c) - (u_i + w_i x r), theta = w_j - w_i, contact by contact."""
    d = pk.dim
    out = []
    for k in range(c.n):
        a, b = c.i[k], c.j[k]
        xc = c.point[k]
        r = np.zeros(3)
        rc = np.zeros(3)
        r[:d] = xc - pk.centres[a]
        rc[:d] = xc - pk.centres[b]
        ua, ub, wa, wb = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        ua[:d], ub[:d] = U[a, :d], U[b, :d]
        if d == 2:
            wa[2], wb[2] = U[a, 2], U[b, 2]
        else:
            wa, wb = U[a, 3:], U[b, 3:]
        delta = ub + np.cross(wb, rc) - ua - np.cross(wa, r)
        theta = wb - wa
        out.append(np.r_[delta[:2], theta[2]] if d == 2 else np.r_[delta, theta])
    return np.array(out)


def hand_stiffness(c, sp):
    """K^c written out: 2D [[kn nn + ks ss, 0], [0, gt]]; 3D with kt = ks and gs = gt."""
    d = c.dim
    v = {k: np.broadcast_to(np.asarray(getattr(sp, k), dtype=float), (c.n,)) for k in ("kn", "ks", "gt")}
    v["gn"] = v["gt"] if sp.gn is None else np.broadcast_to(np.asarray(sp.gn, dtype=float), (c.n,))
    out = []
    for k in range(c.n):
        n = c.branch[k] / np.linalg.norm(c.branch[k])
        nn = np.outer(n, n)
        if d == 2:
            s = np.array([-n[1], n[0]])
            K = np.zeros((3, 3))
            K[:2, :2] = v["kn"][k] * nn + v["ks"][k] * np.outer(s, s)
            K[2, 2] = v["gt"][k]
        else:
            gn = v["gn"][k]
            K = np.zeros((6, 6))
            K[:3, :3] = v["ks"][k] * np.eye(3) + (v["kn"][k] - v["ks"][k]) * nn
            K[3:, 3:] = v["gt"][k] * np.eye(3) + (gn - v["gt"][k]) * nn
        out.append(K)
    return np.array(out)


def hand_strain(H, w, G):
    """E = (e, g) at one point from u_i = H_ij x_j, w (the rotation there), d_j w_i = G_ij.

    e_ji = d_j u_i - Xi_jik w_k, g_ji = d_j w_i; 2D: w scalar (w3), G a 2-vector (d_j w3).
    Order: 2D (e11, e12, e21, e22, g13, g23); 3D e row-major in (j, i), then g.
    """
    d = H.shape[0]
    if d == 2:
        e = np.array([[H[0, 0], H[1, 0] - w], [H[0, 1] + w, H[1, 1]]])  # e[j, i]
        return np.r_[e.ravel(), G]
    e = np.empty((3, 3))
    g = np.empty((3, 3))
    for j in range(3):
        for i in range(3):
            e[j, i] = H[i, j] - sum(EPS[j, i, k] * w[k] for k in range(3))
            g[j, i] = G[i, j]
    return np.r_[e.ravel(), g.ravel()]


def affine_movements(pk, H, u0, w0, G):
    """u = u0 + H x, w = w0 + G x (2D: w3 = w0 + G . x)."""
    x = pk.centres
    u = u0 + x @ H.T
    w = w0 + x @ G.T if pk.dim == 3 else w0 + x @ G
    return np.concatenate([u, w[:, None] if pk.dim == 2 else w], axis=1)


def random_affine(dim, rng, with_gradient=True):
    H = rng.normal(size=(dim, dim))
    u0 = rng.normal(size=dim)
    if dim == 2:
        w0 = rng.normal()
        G = rng.normal(size=2) if with_gradient else np.zeros(2)
    else:
        w0 = rng.normal(size=3)
        G = rng.normal(size=(3, 3)) if with_gradient else np.zeros((3, 3))
    return H, u0, w0, G


def rotation_at(pk, w0, G):
    return (w0 + pk.centres @ G) if pk.dim == 2 else (w0 + pk.centres @ G.T)


def interior(c, n, full):
    return np.flatnonzero(c.counts(n) == full)


# -------------------------------------------------------- 1. rigid motions
@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_body_motion_gives_nothing(dim):
    pk = random_packing(80 if dim == 2 else 90, dim, seed=21 + dim)
    c = detect_contacts(pk, tol=0.4)
    assert c.n > 50
    sp = random_springs(c, dim, seed=5)
    rng = np.random.default_rng(31)
    x = pk.centres
    if dim == 2:
        u0, w0 = rng.normal(size=2), rng.normal()
        U = np.column_stack([u0[0] - w0 * x[:, 1], u0[1] + w0 * x[:, 0], np.full(pk.n, w0)])
    else:
        u0, w0 = rng.normal(size=3), rng.normal(size=3)
        U = np.concatenate([u0 + np.cross(w0, x), np.tile(w0, (pk.n, 1))], axis=1)
    scale = np.abs(U).max()
    D = relative_movements(c, U)
    assert np.abs(D).max() <= 1e-14 * scale
    F = contact_forces(contact_stiffness(c, sp), D)
    S = particle_stresses(pk, c, F)
    assert np.abs(F).max() <= 1e-13 * scale
    assert np.abs(S).max() <= 1e-13 * scale
    K, _ = assemble_stiffness(pk, c, sp)
    assert np.abs(K @ U.ravel()).max() <= 1e-13 * scale * abs(K).max()
    # the strain of a rigid motion is zero (e = grad u - Xi w, g = grad w)
    Hrig = np.array([[0, -w0], [w0, 0]]) if dim == 2 else np.einsum("ikj,k->ij", EPS, w0)
    E = strain_from_gradients(Hrig.T, w0, np.zeros(2) if dim == 2 else np.zeros((3, 3)))
    np.testing.assert_allclose(E, 0, atol=1e-15)


# --------------------------------------------------- 2. lattice closed forms
def hex_closed_form(kn, ks, gt, R):
    dl = np.eye(2)
    A = np.zeros((6, 6))
    for i in range(2):
        for j in range(2):
            for k in range(2):
                for l in range(2):
                    sym = dl[i, k] * dl[j, l] + dl[i, j] * dl[k, l] + dl[i, l] * dl[j, k]
                    A[2 * i + j, 2 * k + l] = (0.75 * (kn - ks) * sym + 3 * ks * dl[i, k] * dl[j, l]) / SQ3
    A[4:, 4:] = SQ3 * (gt + ks * R**2) * np.eye(2)
    return A


@pytest.mark.parametrize(
    ("kn", "ks", "gt", "R"),
    [(1000.0, 400.0, 100.0, 0.25), (1.0, 0.0, 0.0, 1.0), (2.5, 2.5, 0.3, 0.7), (3.0, 7.0, 0.0, 1.3), (1.0, 0.3, 5.0, 0.05)],
)
def test_hexagonal_closed_form(kn, ks, gt, R):
    d = 2 * R
    pk = hex_lattice(7, 6, d)
    vcell = 0.5 * SQ3 * d**2
    np.testing.assert_allclose(pk.particle_volumes, vcell, rtol=1e-13)
    c = detect_contacts(pk, tol=1e-6)
    A = constitutive_tensors(pk, c, Springs(kn=kn, ks=ks, gt=gt))
    inner = interior(c, pk.n, 6)
    assert inner.size == 20
    want = hex_closed_form(kn, ks, gt, R)
    scale = np.abs(want).max()
    for a in inner:
        np.testing.assert_allclose(A[a], want, rtol=0, atol=1e-13 * scale)


def test_hexagonal_closed_form_rescaled_in_another_box():
    """Same lattice, box twice as large: V^a doubles, A^a halves; rescaling by V^a/Vcell recovers it."""
    kn, ks, gt, R = 5.0, 2.0, 0.7, 0.4
    d = 2 * R
    pk0 = hex_lattice(6, 6, d)
    e = pk0.extent
    pk = pk0.with_box([e[0], e[1], e[0] + 2 * (e[2] - e[0]), e[3]])
    c = detect_contacts(pk, tol=1e-6)
    A = constitutive_tensors(pk, c, Springs(kn=kn, ks=ks, gt=gt))
    vcell = 0.5 * SQ3 * d**2
    want = hex_closed_form(kn, ks, gt, R)
    for a in interior(c, pk.n, 6):
        np.testing.assert_allclose(A[a] * pk.particle_volumes[a] / vcell, want, rtol=0, atol=1e-13 * np.abs(want).max())


def cubic_closed_form(kn, ks, gn, gt, R):
    """Simple cubic, spacing d = 2R, V = d^3, six contacts +-e_p, r^c = -R n, kt = ks, gs = gt.

    a_ijkl = (1/2V) sum l_i K_jl l_k = (1/d)[ks d_ik d_jl + (kn - ks) d_ijkl]
    c_jklm = (1/2V) sum l_j l_l M_km, M = (ks R^2 + gt)(I - nn) + gn nn
           = (1/d) d_jl [(ks R^2 + gt)(d_km - d_jk d_jm) + gn d_jk d_jm]
    """
    d = 2 * R
    dl = np.eye(3)
    A = np.zeros((18, 18))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                for l in range(3):
                    allsame = float(i == j == k == l)
                    A[3 * i + j, 3 * k + l] = (ks * dl[i, k] * dl[j, l] + (kn - ks) * allsame) / d
                    # c block: rows g_ij, columns g_kl (here j,k,l,m -> i,j,k,l)
                    A[9 + 3 * i + j, 9 + 3 * k + l] = (
                        dl[i, k] * ((ks * R**2 + gt) * (dl[j, l] - dl[i, j] * dl[i, l]) + gn * dl[i, j] * dl[i, l]) / d
                    )
    return A


@pytest.mark.parametrize(("kn", "ks", "gn", "gt", "R"), [(2.0, 0.5, 0.3, 0.1, 0.5), (1.0, 3.0, 0.0, 2.0, 1.7)])
def test_simple_cubic_closed_form(kn, ks, gn, gt, R):
    d = 2 * R
    pk = cubic_lattice(4, d)
    np.testing.assert_allclose(pk.particle_volumes, d**3, rtol=1e-13)
    c = detect_contacts(pk, tol=1e-6)
    A = constitutive_tensors(pk, c, Springs(kn=kn, ks=ks, gt=gt, gn=gn))
    inner = interior(c, pk.n, 6)
    assert inner.size == 8
    want = cubic_closed_form(kn, ks, gn, gt, R)
    for a in inner:
        np.testing.assert_allclose(A[a], want, rtol=0, atol=1e-13 * np.abs(want).max())


# ----------------------------------------------------------- 3. symmetries
@pytest.mark.parametrize("dim", [2, 3])
def test_tensor_symmetry_and_psd_on_random_packing(dim):
    pk = random_packing(70, dim, seed=41 + dim)
    c = detect_contacts(pk, tol=0.4)
    sp = random_springs(c, dim, seed=7, frame_free=False)
    A = constitutive_tensors(pk, c, sp)
    m = 6 if dim == 2 else 18
    assert A.shape == (pk.n, m, m)
    h = 4 if dim == 2 else 9  # size of the a block
    for a in range(pk.n):
        s = np.abs(A[a]).max()
        np.testing.assert_allclose(A[a], A[a].T, rtol=0, atol=1e-14 * max(s, 1))
        ev = np.linalg.eigvalsh(A[a])
        assert ev.min() >= -1e-12 * max(s, 1)
        # a_ijkl = a_klij and c_ijkl = c_klij are the diagonal blocks of that symmetry
        np.testing.assert_allclose(A[a][:h, :h], A[a][:h, :h].T, atol=1e-14 * max(s, 1))
    # b != 0 for a particle whose neighbourhood is not centro-symmetric
    bmax = max(np.abs(A[a][:h, h:]).max() / np.abs(A[a]).max() for a in range(pk.n) if c.counts(pk.n)[a] > 0)
    assert bmax > 1e-3


@pytest.mark.parametrize(
    ("build", "full"),
    [
        (lambda: square_lattice(5, 5, 1.0), 4),
        (lambda: hex_lattice(6, 5, 0.8), 6),
        (lambda: cubic_lattice(4, 0.6), 6),
        (lambda: fcc_lattice(3, 1.0), 12),
    ],
    ids=["square", "hexagonal", "simple-cubic", "fcc"],
)
def test_b_vanishes_for_centro_symmetric_neighbourhoods(build, full):
    pk = build()
    c = detect_contacts(pk, tol=1e-6)
    sp = Springs(kn=2.0, ks=0.7, gt=0.3, gn=0.2)
    A = constitutive_tensors(pk, c, sp)
    h = 4 if pk.dim == 2 else 9
    inner = interior(c, pk.n, full)
    assert inner.size > 0
    for a in inner:
        assert np.abs(A[a][:h, h:]).max() <= 1e-14 * np.abs(A[a]).max()
    # a boundary particle has a one-sided neighbourhood: b does not vanish
    edge = np.flatnonzero((c.counts(pk.n) < full) & (c.counts(pk.n) > 0))
    assert max(np.abs(A[a][:h, h:]).max() for a in edge) > 1e-3 * np.abs(A[inner[0]]).max()


# ------------------------------------------------------ 4. energy and stress
@pytest.mark.parametrize("dim", [2, 3])
def test_energy_equivalence_random_movements(dim):
    pk = random_packing(70, dim, seed=51 + dim)
    c = detect_contacts(pk, tol=0.4)
    sp = random_springs(c, dim, seed=9)
    rng = np.random.default_rng(61)
    U = rng.normal(size=(pk.n, 3 if dim == 2 else 6))
    D = hand_relative(pk, c, U)
    Kc = hand_stiffness(c, sp)
    want = 0.5 * np.einsum("ca,cab,cb->", D, Kc, D)
    K, _ = assemble_stiffness(pk, c, sp)
    got = 0.5 * U.ravel() @ (K @ U.ravel())
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # K is symmetric
    Kd = K.toarray()
    np.testing.assert_allclose(Kd, Kd.T, atol=1e-14 * np.abs(Kd).max())
    # the library's own pieces agree with the hand-written ones
    np.testing.assert_allclose(relative_movements(c, U), D, atol=1e-13 * np.abs(D).max())
    np.testing.assert_allclose(contact_stiffness(c, sp), Kc, atol=1e-14 * np.abs(Kc).max())
    _, _, _, energy = contact_results(pk, c, sp, U)
    np.testing.assert_allclose(energy, want, rtol=1e-12)


def test_energy_equivalence_3d_anisotropic_frames():
    """kt != ks and gs != gt: K^c from the contact's own frame (n, s, t)."""
    pk = random_packing(60, 3, seed=71)
    c = detect_contacts(pk, tol=0.4)
    sp = random_springs(c, 3, seed=10, frame_free=False)
    v = sp.values(c.n, 3)
    rng = np.random.default_rng(72)
    U = rng.normal(size=(pk.n, 6))
    D = hand_relative(pk, c, U)
    want = 0.0
    for k in range(c.n):
        n = c.normal[k]
        s, t = c.tangents[k]
        dl, th = D[k, :3], D[k, 3:]
        want += 0.5 * (v["kn"][k] * (dl @ n) ** 2 + v["ks"][k] * (dl @ s) ** 2 + v["kt"][k] * (dl @ t) ** 2)
        want += 0.5 * (v["gn"][k] * (th @ n) ** 2 + v["gs"][k] * (th @ s) ** 2 + v["gt"][k] * (th @ t) ** 2)
    K, _ = assemble_stiffness(pk, c, sp)
    np.testing.assert_allclose(0.5 * U.ravel() @ (K @ U.ravel()), want, rtol=1e-12)


@pytest.mark.parametrize(
    "build",
    [
        lambda: hex_lattice(6, 6, 1.0),
        lambda: square_lattice(5, 5, 0.7),
        lambda: cubic_lattice(4, 1.0),
        lambda: fcc_lattice(2, 1.0),
        lambda: random_packing(60, 2, 81),
        lambda: random_packing(60, 3, 82),
    ],
    ids=["hexagonal", "square", "simple-cubic", "fcc", "random-2d", "random-3d"],
)
def test_affine_field_stress_is_A_times_E(build):
    """For u = u0 + H x and w = w0 + G x, every particle's stress is A^a E^a,
    E^a the strain at its centre (the rotation there enters e, G is the polar strain)."""
    pk = build()
    dim = pk.dim
    c = detect_contacts(pk, tol=1e-6 if pk.radii.std() == 0 else 0.4)
    sp = Springs(kn=2.0, ks=0.6, gt=0.25, gn=0.4)
    rng = np.random.default_rng(91)
    H, u0, w0, G = random_affine(dim, rng)
    U = affine_movements(pk, H, u0, w0, G)
    _, _, S, _ = contact_results(pk, c, sp, U)
    A = constitutive_tensors(pk, c, sp)
    wa = rotation_at(pk, w0, G)
    E = np.array([hand_strain(H, wa[a], G) for a in range(pk.n)])
    # the library's strain helper gives the same E (grad_u[j, i] = d_j u_i = H_ij)
    if dim == 2:
        E_lib = strain_from_gradients(np.broadcast_to(H.T, (pk.n, 2, 2)), wa, np.broadcast_to(G, (pk.n, 2)))
    else:
        E_lib = strain_from_gradients(np.broadcast_to(H.T, (pk.n, 3, 3)), wa, np.broadcast_to(G.T, (pk.n, 3, 3)))
    np.testing.assert_allclose(E_lib, E, atol=1e-14 * np.abs(E).max())
    want = np.einsum("aij,aj->ai", A, E)
    scale = np.abs(want).max()
    np.testing.assert_allclose(S, want, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("dim", [2, 3])
def test_average_stress_identity(dim):
    pk = random_packing(80, dim, seed=101 + dim)
    c = detect_contacts(pk, tol=0.4)
    sp = random_springs(c, dim, seed=11, frame_free=False)
    rng = np.random.default_rng(102)
    U = rng.normal(size=(pk.n, 3 if dim == 2 else 6))
    _, F, S, _ = contact_results(pk, c, sp, U)
    avg = average_stress(pk, S)
    V = pk.volume
    # Cauchy part: (1/V) sum_contacts l (x) f, each contact once
    lf = np.zeros((dim, dim))
    # couple part: (1/2V) sum_c l (x) (2 m + (r + r^c) x f)
    mu = np.zeros((dim, 3))
    for k in range(c.n):
        l = c.branch[k]
        f = F[k, :dim]
        lf += np.outer(l, f)
        r3, rc3, f3 = np.zeros(3), np.zeros(3), np.zeros(3)
        r3[:dim], rc3[:dim], f3[:dim] = c.arm_i[k], c.arm_j[k], f
        m3 = np.r_[0, 0, F[k, 2]] if dim == 2 else F[k, 3:]
        mu += 0.5 * np.outer(l, 2 * m3 + np.cross(r3 + rc3, f3))
    want = np.r_[lf.ravel(), mu[:, 2]] / V if dim == 2 else np.r_[lf.ravel(), mu.ravel()] / V
    np.testing.assert_allclose(avg, want, rtol=0, atol=1e-13 * np.abs(want).max())
    # and the weights V^a sum to the box volume
    np.testing.assert_allclose(pk.particle_volumes.sum(), V, rtol=1e-14)


# -------------------------------------------------- 5. fabric operator
@pytest.mark.parametrize("dim", [2, 3])
def test_fabric_operator_reproduces_affine_relative_movements(dim):
    pk = random_packing(80, dim, seed=111 + dim)
    c = detect_contacts(pk, tol=0.4)
    rng = np.random.default_rng(112)
    H, u0, w0, G = random_affine(dim, rng)
    U = affine_movements(pk, H, u0, w0, G)
    D = relative_movements(c, U)
    np.testing.assert_allclose(D, hand_relative(pk, c, U), atol=1e-13 * np.abs(D).max())
    wa = rotation_at(pk, w0, G)
    Ei = np.array([hand_strain(H, wa[a], G) for a in c.i])
    Ej = np.array([hand_strain(H, wa[b], G) for b in c.j])
    from_i = np.einsum("kab,kb->ka", fabric_operator(c.branch, c.arm_j), Ei)
    from_j = np.einsum("kab,kb->ka", fabric_operator(-c.branch, c.arm_i), Ej)
    scale = np.abs(D).max()
    np.testing.assert_allclose(from_i, D, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(from_j, -D, rtol=0, atol=1e-13 * scale)


def test_fabric_operator_hand_case_2d():
    """One contact, l = (2, 1), r^c = (-0.5, 0.3): the formula of eqns 21-22 term by term."""
    l = np.array([[2.0, 1.0]])
    rc = np.array([[-0.5, 0.3]])
    L = fabric_operator(l, rc)[0]
    # delta_1 = e11 l1 + e21 l2 - (l1 g13 + l2 g23) rc2 ; delta_2 = e12 l1 + e22 l2 + (l . g) rc1
    want = np.array(
        [
            [2.0, 0.0, 1.0, 0.0, -0.6, -0.3],
            [0.0, 2.0, 0.0, 1.0, -1.0, -0.5],
            [0.0, 0.0, 0.0, 0.0, 2.0, 1.0],
        ]
    )
    np.testing.assert_allclose(L, want, atol=1e-15)
