"""The fast assembly and solver paths agree with the reference ones."""

import numpy as np
import pytest
import scipy.sparse as sp

from grainpolar.assembly import (
    assemble_blocks,
    assemble_contact_stiffness,
    assemble_spring_stiffness,
    block_pattern,
    contact_blocks,
    spring_stiffness,
)
from grainpolar.contacts import detect_contacts
from grainpolar.dem import assemble_stiffness
from grainpolar.kinematics import contact_operator, rigid_body_modes
from grainpolar.packing import Packing
from grainpolar.solvers import DIRECT_LIMIT, SAPreconditioner, choose_solver, pcg, solve
from grainpolar.springs import Springs, contact_stiffness


def _lattice(dim, n_side, seed=0, shuffle=True):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * dim, indexing="ij"), axis=-1).reshape(-1, dim).astype(float)
    x = g + 0.5 + 0.001 * (rng.random(g.shape) - 0.5)
    r = 0.5 * (1.0 - 0.004 * rng.random(x.shape[0]))
    if shuffle:  # random numbering: contacts' j are not near i
        p = rng.permutation(x.shape[0])
        x, r = x[p], r[p]
    return Packing(x, r, [0.0] * dim + [float(n_side) + 0.5] * dim)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["spring", "symmetric", "general"])
def test_closed_form_assembly_matches_matrix_products(dim, kind):
    p = _lattice(dim, 12 if dim == 2 else 6)
    c = detect_contacts(p, 0.01)
    b = 3 if dim == 2 else 6
    rng = np.random.default_rng(1)
    G = rng.standard_normal((c.n, b, b))
    Kc = {"spring": contact_stiffness(c, Springs(1e3, 400.0, 25.0)), "symmetric": G + G.transpose(0, 2, 1), "general": G}[kind]
    pat = block_pattern(c.i, c.j, p.n)
    Bi, Bj = contact_operator(c)
    ref = assemble_blocks(pat, c.i, c.j, *contact_blocks(Bi, Bj, Kc))
    for flags in ({}, {"coupled": True, "symmetric": False}):
        new = assemble_contact_stiffness(pat, c.i, c.j, Kc, c.arm_i, c.arm_j, **flags)
        np.testing.assert_allclose(new, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


def _dense_galerkin(c, springs, K) -> np.ndarray:
    """``sum_c B_c^T K^c B_c`` written out densely, the shape of K."""
    Kc = contact_stiffness(c, springs)
    Bi, Bj = contact_operator(c)
    b = K.blocksize[0]
    dense = np.zeros(K.shape)
    for k in range(c.n):
        idx = np.r_[c.i[k] * b : c.i[k] * b + b, c.j[k] * b : c.j[k] * b + b]
        B = np.concatenate([Bi[k], Bj[k]], axis=1)
        dense[np.ix_(idx, idx)] += B.T @ Kc[k] @ B
    return dense


@pytest.mark.parametrize("dim", [2, 3])
def test_assembly_matches_dense_galerkin_sum(dim):
    p = _lattice(dim, 6 if dim == 2 else 4)
    c = detect_contacts(p, 0.01)
    springs = Springs(kn=1e3, ks=400.0, gt=25.0)
    K, _ = assemble_stiffness(p, c, springs)
    dense = _dense_galerkin(c, springs, K)
    np.testing.assert_allclose(K.toarray(), dense, rtol=0, atol=1e-12 * np.abs(dense).max())
    # rigid-body modes are in the null space of the unsupported stiffness
    R = rigid_body_modes(p.centres)
    assert np.abs(K @ R).max() < 1e-9 * np.abs(dense).max() * np.abs(p.centres).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_spring_stiffness_is_contact_stiffness_bit_for_bit(dim):
    p = _lattice(dim, 10 if dim == 2 else 5)
    c = detect_contacts(p, 0.01)
    rng = np.random.default_rng(2)
    for s in (
        Springs(kn=1e3, ks=400.0, gt=25.0),
        Springs(kn=rng.random(c.n) + 1, ks=rng.random(c.n), gt=rng.random(c.n), kt=rng.random(c.n), gn=rng.random(c.n)),
    ):
        assert np.array_equal(spring_stiffness(c, s), contact_stiffness(c, s))


@pytest.mark.parametrize("dim", [2, 3])
def test_spring_assembly_without_kc_array_equals_the_kc_path(dim):
    p = _lattice(dim, 40 if dim == 2 else 12)  # several chunks of contacts
    c = detect_contacts(p, 0.01)
    rng = np.random.default_rng(3)
    pat = block_pattern(c.i, c.j, p.n)
    cases = (
        (Springs(kn=1e3, ks=400.0, gt=25.0), 1e-15),  # isotropic tangent plane: ks I + (kn - ks) nn
        (Springs(kn=1e3, ks=400.0, kt=300.0, gt=25.0, gn=10.0, gs=15.0), 0.0),  # anisotropic: the exact sums
        (Springs(kn=1e3, ks=400.0, kt=400.0, gt=25.0, gn=10.0), 1e-15),
        (Springs(kn=rng.random(c.n) + 1, ks=rng.random(c.n), gt=rng.random(c.n)), 0.0),  # bit for bit
    )
    for s, tol in cases:
        if dim == 2 and s.kt is not None:
            continue
        ref = assemble_contact_stiffness(pat, c.i, c.j, spring_stiffness(c, s), c.arm_i, c.arm_j, coupled=False, symmetric=True)
        new = assemble_spring_stiffness(pat, c, s)
        assert np.abs(new - ref).max() <= tol * np.abs(ref).max()


def test_block_pattern_random_numbering():
    p = _lattice(2, 15)
    c = detect_contacts(p, 0.01)
    pat = block_pattern(c.i, c.j, p.n)
    M = pat.matrix(np.ones((pat.n_blocks, 1, 1)))
    M.sort_indices()
    assert np.array_equal(M.indices, pat.indices)  # rows already in column order
    assert np.array_equal(pat.indices[pat.upper], c.j) and np.array_equal(pat.indices[pat.lower], c.i)
    assert np.array_equal(pat.indices[pat.diagonal], np.arange(p.n))


@pytest.mark.parametrize("dim", [2, 3])
def test_amg_pcg_matches_direct(dim):
    p = _lattice(dim, 40 if dim == 2 else 9, shuffle=False)
    c = detect_contacts(p, 0.01)
    K, pat = assemble_stiffness(p, c, Springs(kn=1e3, ks=400.0, gt=25.0))
    b = K.blocksize[0]
    # clamp the first layer of particles
    fixed = np.flatnonzero(p.centres[:, 1] < 1.0)
    dofs = (fixed[:, None] * b + np.arange(b)).ravel()
    keep = np.setdiff1d(np.arange(K.shape[0]), dofs)
    Kr = K.tocsr()[keep][:, keep].tobsr(blocksize=(b, b))
    rng = np.random.default_rng(0)
    f = rng.standard_normal(Kr.shape[0])
    B = rigid_body_modes(p.centres)[keep]
    x_ref = sp.linalg.spsolve(Kr.tocsc(), f)
    M = SAPreconditioner(Kr, B, coarse_dofs=300)
    assert len(M.sizes) >= 3
    x, its, relres = pcg(Kr, f, M.apply, 1e-10)
    assert relres <= 1e-10 and its < 60
    assert np.abs(x - x_ref).max() <= 1e-8 * np.abs(x_ref).max()


def test_auto_choice_and_reason():
    name, reason = choose_solver(DIRECT_LIMIT[2], 2, warm=False)
    assert name == "cholmod" and "DOFs" in reason
    name, reason = choose_solver(DIRECT_LIMIT[2] + 1, 2, warm=False)
    assert name == "amg" and "measured" in reason
    assert choose_solver(DIRECT_LIMIT[3] + 1, 3, warm=False)[0] == "amg"


def test_auto_takes_amg_earlier_once_the_kernels_are_loaded(monkeypatch):
    """MFEM's 28812 nodal DOFs at 2D 1e6, after the DEM loaded numba: AMG (0.07 s), not CHOLMOD (0.72 s)."""
    from grainpolar import _numba_preload
    from grainpolar.solvers import DIRECT_LIMIT_WARM

    assert choose_solver(28812, 2, warm=True)[0] == "amg" and choose_solver(28812, 2, warm=False)[0] == "cholmod"
    assert choose_solver(DIRECT_LIMIT_WARM[3] + 1, 3, warm=True)[0] == "amg"
    for state in (True, False):  # by default the process's own state decides
        monkeypatch.setattr(_numba_preload, "loaded", lambda state=state: state)
        assert choose_solver(28812, 2)[0] == ("amg" if state else "cholmod")


def test_solve_auto_logs_choice(caplog):
    p = _lattice(2, 120, shuffle=False)  # 43200 DOFs, above DIRECT_LIMIT[2]
    c = detect_contacts(p, 0.01)
    K, _ = assemble_stiffness(p, c, Springs(kn=1e3, ks=400.0, gt=25.0))
    n = K.shape[0]
    K = (K + sp.identity(n, format="csr")).tobsr(blocksize=(3, 3))  # supported everywhere
    f = np.ones(n)
    with caplog.at_level("INFO", logger="grainpolar.solvers"):
        x, info = solve(K, f, dim=2, near_null=rigid_body_modes(p.centres), rtol=1e-10)
    assert info.method == "amg" and info.reason in caplog.text
    assert np.linalg.norm(K @ x - f) <= 1e-9 * np.linalg.norm(f)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("compiled", [False, True])
def test_prescribed_dofs_solve_the_reduced_system(dim, compiled, monkeypatch):
    """apply_dirichlet (numpy and compiled zeroing): the modified system's solution is the reduced system's."""
    from grainpolar import assembly

    monkeypatch.setattr(assembly, "_COMPILED_ROWS", 0 if compiled else 10**9)
    p = _lattice(dim, 7 if dim == 2 else 4)
    c = detect_contacts(p, 0.01)
    K, pat = assemble_stiffness(p, c, Springs(kn=1e3, ks=400.0, gt=25.0))
    rng = np.random.default_rng(dim)
    n = K.shape[0]
    cm = rng.random(n) < 0.2
    cm[: K.blocksize[0]] = True  # a whole particle
    values = np.where(cm, rng.uniform(-1, 1, n), 0.0)
    f = rng.standard_normal(n)
    dense = K.toarray()
    rhs = assembly.apply_dirichlet(K, pat, f, cm, values)
    x = np.linalg.solve(K.toarray(), rhs)
    free = ~cm
    ref = np.linalg.solve(dense[np.ix_(free, free)], f[free] - dense[np.ix_(free, cm)] @ values[cm])
    np.testing.assert_allclose(x[cm], values[cm], rtol=1e-12, atol=0)
    np.testing.assert_allclose(x[free], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    assert np.array_equal(K.toarray(), K.toarray().T)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("per_contact", [False, True])
def test_compiled_spring_assembly_equals_the_dense_galerkin_sum(dim, per_contact, monkeypatch):
    """The compiled row-by-row assembly (large systems) against sum_c B_c^T K^c B_c written out densely."""
    from grainpolar import assembly

    monkeypatch.setattr(assembly, "_COMPILED_ROWS", 0)
    p = _lattice(dim, 7 if dim == 2 else 4)
    c = detect_contacts(p, 0.01)
    rng = np.random.default_rng(dim)
    kn = rng.uniform(5e2, 2e3, c.n) if per_contact else 1e3
    springs = Springs(kn=kn, ks=400.0, gt=25.0, **({"kt": 300.0, "gn": 5.0, "gs": 7.0} if dim == 3 else {}))
    K, _ = assemble_stiffness(p, c, springs)
    dense = _dense_galerkin(c, springs, K)
    np.testing.assert_allclose(K.toarray(), dense, rtol=0, atol=1e-12 * np.abs(dense).max())
