"""The LUs of the stepping's tangents, their ordering found on the first one and kept: SuperLU
(grainpolar.stepping.system.OrderedLU) and PARDISO (PardisoLU)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import splu

import grainpolar as gp
from grainpolar.assembly import block_pattern
from grainpolar.errors import ParameterError, SingularSystemError
from grainpolar.generate import random_disks, random_spheres
from grainpolar.stepping import assemble_tangent, system
from grainpolar.stepping.system import OrderedLU, PardisoLU, direct_factor

pardiso = pytest.mark.skipif(not system._pardiso_usable(), reason="pypardiso is not installed")


def _tangents(dim, seed):
    p = random_disks(120, (0, 0, 10, 10), seed=seed) if dim == 2 else random_spheres(60, (0, 0, 0, 4, 4, 4), seed=seed)
    c = gp.detect_contacts(p, 0.02)
    pattern = block_pattern(c.i, c.j, p.n)
    rng = np.random.default_rng(seed)
    m = 3 if dim == 2 else 6
    out = []
    for _ in range(3):  # non-symmetric contact tangents, plus a diagonal that keeps the matrix regular
        t = rng.normal(size=(c.n, m, m)) + 4.0 * np.eye(m)
        K = assemble_tangent(pattern, c, t, symmetric=False)
        K = sp.bsr_matrix((K.data.copy(), K.indices, K.indptr), shape=K.shape)
        K.data[pattern.diagonal] += 50.0 * np.eye(m)
        out.append(K)
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_every_tangent_is_solved_as_by_its_own_factorization(dim):
    K1, K2, K3 = _tangents(dim, 3)
    lu = OrderedLU(K1)
    rng = np.random.default_rng(0)
    for K in (K1, K2, K3):
        if K is not K1:
            lu.refactor(K)
        f = rng.normal(size=K.shape[0])
        x, _ = lu.solve(f)
        ref = splu(sp.csc_matrix(K), permc_spec="MMD_AT_PLUS_A").solve(f)
        np.testing.assert_allclose(x, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
        np.testing.assert_allclose(K @ x, f, rtol=0, atol=1e-9 * np.abs(f).max())
    # the kept ordering fills in as the first tangent's own minimum degree did
    first = splu(sp.csc_matrix(K1), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.01, options={"SymmetricMode": True})
    assert lu.lu.L.nnz + lu.lu.U.nnz <= 1.05 * (first.L.nnz + first.U.nnz)


@pardiso
@pytest.mark.parametrize("dim", [2, 3])
def test_pardiso_solves_every_tangent_as_superlu_does(dim):
    """PARDISO's LU, analysed on the first tangent and refactored on the others, against SuperLU of each."""
    tangents = _tangents(dim, 5)
    lu = PardisoLU(tangents[0])
    rng = np.random.default_rng(1)
    for K in tangents:
        if K is not tangents[0]:
            assert lu.refactor(K) is lu
        f = rng.normal(size=K.shape[0])
        x, _ = lu.solve(f)
        ref = splu(sp.csc_matrix(K), permc_spec="MMD_AT_PLUS_A").solve(f)
        np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())
    assert lu.fallbacks == 0


@pardiso
def test_pardiso_names_a_singular_tangent_instead_of_perturbing_its_pivots():
    """A particle whose contacts all carry nothing has no stiffness: PARDISO would perturb its zero pivots and
    return a movement; the residual check hands the tangent to SuperLU, which finds it singular."""
    K1, _, _ = _tangents(2, 3)
    K = sp.bsr_matrix((K1.data.copy(), K1.indices, K1.indptr), shape=K1.shape)
    loose = 7
    rows = slice(K.indptr[loose], K.indptr[loose + 1])
    K.data[rows] = 0.0  # the particle's block row: no stiffness of its own
    K.data[K.indices == loose] = 0.0  # nor on its neighbours
    lu = PardisoLU(K1)
    lu.refactor(K)
    f = np.zeros(K.shape[0])
    f[3 * loose] = 1.0  # a force on the loose particle
    with pytest.raises(SingularSystemError, match="singular"):
        lu.solve(f)
    with pytest.raises(SingularSystemError):
        OrderedLU(K)  # SuperLU: the same


@pardiso
def test_a_tangent_whose_pardiso_solve_stays_off_is_solved_by_superlu(monkeypatch):
    """Where PARDISO's refined residual stays above RESIDUAL (in a run: a particle about to fall, held by the
    floor stiffness alone; tests/verification/test_stepping.py's mechanism), that tangent goes to SuperLU,
    its factor kept for that tangent's later solves; the next tangent goes to PARDISO again."""
    K1, K2, K3 = _tangents(2, 3)
    rng = np.random.default_rng(2)
    f = rng.normal(size=K1.shape[0])
    lu = PardisoLU(K1)
    monkeypatch.setattr(PardisoLU, "RESIDUAL", -1.0)  # every PARDISO solve "off"
    lu.refactor(K2)
    x, _ = lu.solve(f)
    assert lu.fallbacks == 1 and lu.on_superlu
    ref = splu(sp.csc_matrix(K2), permc_spec="MMD_AT_PLUS_A").solve(f)
    np.testing.assert_allclose(x, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    lu.solve(2.0 * f)
    assert lu.fallbacks == 1  # the same tangent: SuperLU's factor is kept
    monkeypatch.setattr(PardisoLU, "RESIDUAL", 1e-8)
    lu.refactor(K3)
    x3, _ = lu.solve(f)
    assert lu.fallbacks == 1 and not lu.on_superlu
    np.testing.assert_allclose(K3 @ x3, f, atol=1e-10 * np.abs(f).max())


@pytest.mark.parametrize("cls", [OrderedLU, pytest.param(PardisoLU, marks=pardiso)])
def test_a_tangent_of_another_structure_is_refused(cls):
    K1, _, _ = _tangents(2, 3)
    other, _, _ = _tangents(2, 4)
    lu = cls(K1)
    with pytest.raises(ValueError, match="structure"):
        lu.refactor(other)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_lu_is_pardiso_for_large_systems_where_pypardiso_works(monkeypatch, dim):
    big = system.PARDISO_FROM[dim]
    small = big - 1
    assert direct_factor("superlu", big, dim) == "superlu"
    monkeypatch.setattr(system, "_pardiso_usable", lambda: True)
    assert direct_factor("auto", big, dim) == direct_factor("pardiso", small, dim) == "pardiso"
    assert direct_factor("auto", small, dim) == "superlu"  # no gain there, and independent of the thread count
    assert system.PARDISO_FROM[3] < system.PARDISO_FROM[2]  # 3D fills in faster
    monkeypatch.setattr(system, "_pardiso_usable", lambda: False)
    assert direct_factor("auto", big, dim) == "superlu"
    with pytest.raises(ParameterError, match="pypardiso"):
        direct_factor("pardiso", big, dim)


@pytest.mark.parametrize(("dofs", "dim", "lu"), [
    (30_000, 2, "pardiso"),  # the 1e4-disk footing on the updated geometry: 0.08-0.10 s against 0.21-0.24 s
    (13_986, 2, "superlu"),  # the full strip footing: its switch-on stalls on PARDISO's path, not on SuperLU's
    (900, 2, "superlu"),  # the quick strip footing's size: 0.002 s both, SuperLU's answer free of the thread count
    (3_000, 3, "pardiso"),  # random spheres: 0.010 s against 0.039 s
])
def test_auto_takes_pardiso_where_it_was_measured_faster(monkeypatch, dofs, dim, lu):
    monkeypatch.setattr(system, "_pardiso_usable", lambda: True)
    assert direct_factor("auto", dofs, dim) == lu


@pytest.mark.parametrize(("exported", "seen"), [(None, "0"), ("200", "200")])
def test_mkl_threads_sleep_between_pardiso_calls_unless_the_user_says_otherwise(exported, seen):
    """``KMP_BLOCKTIME`` defaults to 0 once grainpolar's solvers are imported (before MKL loads); an exported value wins.

    MKL's threads spinning 200 ms after each PARDISO call took the second core from numpy between the calls: the
    1e4-disk footing on the updated geometry reached 0.125 of its stage in 215.7 s, and in 165.2 s with the default.
    """
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "KMP_BLOCKTIME"}
    if exported is not None:
        env["KMP_BLOCKTIME"] = exported
    code = "import os, grainpolar.solvers; print(os.environ.get('KMP_BLOCKTIME'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == seen
