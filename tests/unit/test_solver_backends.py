"""The AMG hierarchy's tentative prolongator and the CHOLMOD bindings of the ``cholmod`` back end."""

import numpy as np
import pytest
import scipy.sparse as sp

from grainpolar import solvers
from grainpolar.errors import SingularSystemError
from grainpolar.solvers import cholmod_binding, solve, tentative_prolongator


def _block_matrix(seed=0, n=40, b=3):
    """An SPD BSR matrix on a random graph of n nodes (blocks b x b), node 5 isolated (not aggregated)."""
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, 3 * n)
    j = (i + rng.integers(1, 4, i.size)) % n
    keep = (i != 5) & (j != 5)
    G = sp.coo_matrix((np.ones(keep.sum()), (i[keep], j[keep])), shape=(n, n))
    G = ((G + G.T) > 0).astype(float)
    L = sp.diags(np.asarray(G.sum(axis=1)).ravel() + 1.0) - G  # graph Laplacian + I: SPD
    M = rng.random((b, b))
    return sp.kron(L, M @ M.T + b * np.eye(b)).tobsr(blocksize=(b, b))


@pytest.mark.parametrize("m", [1, 3])
def test_tentative_prolongator_is_pyamgs(m):
    from pyamg.aggregation import fit_candidates, standard_aggregation

    A = _block_matrix()
    B = np.random.default_rng(1).random((A.shape[0], m))
    n = A.shape[0] // 3
    C = sp.csr_matrix((np.ones(A.indices.size), A.indices, A.indptr), shape=(n, n))
    agg, _ = standard_aggregation(C)
    T_ref, R_ref = fit_candidates(agg, B)
    T, R = tentative_prolongator(A, B)
    assert T.blocksize == (3, m) and T.shape == T_ref.shape
    assert np.abs(T.toarray()[15:18]).max() == 0.0  # node 5 (rows 15-17): in no aggregate
    np.testing.assert_array_equal(T.toarray(), T_ref.toarray())
    np.testing.assert_array_equal(R, R_ref)


def _spd(n=60):
    return _block_matrix(2, n).tocsr()


@pytest.mark.parametrize("binding", ["cholespy", "scikit-sparse"])
def test_cholmod_bindings_solve_and_refuse_singular_matrices(binding, monkeypatch):
    if binding == "scikit-sparse":
        pytest.importorskip("sksparse.cholmod")
    monkeypatch.setattr(solvers, "cholmod_binding", lambda: binding)
    K = _spd()
    f = np.arange(K.shape[0], dtype=float)
    x, info = solve(K, f, method="cholmod")
    assert info.method == "cholmod"
    assert np.linalg.norm(K @ x - f) <= 1e-12 * np.linalg.norm(f)
    S = K.tolil()
    S[:, 0] = 0.0
    S[0, :] = 0.0  # a free unknown: singular
    with pytest.raises(SingularSystemError, match="not positive definite"):
        solve(S.tocsr(), f, method="cholmod")


def test_cholmod_binding_names_an_installed_one():
    assert cholmod_binding() in ("scikit-sparse", "cholespy")


def test_the_default_rtol_is_one_number_and_as_accurate_as_measured():
    """Case files, solve_dem and solve_mfem default to solvers.DEFAULT_RTOL; AMG at it is within 1e-7 of CHOLMOD.

    benchmarks/rtol_accuracy.py measured errors of at most 1e-8 of the largest value at 1e-8; the bound
    here leaves a factor 10 (a default of 1e-6 gives up to 1.2e-6 on a deposited packing's rotations).
    """
    import inspect

    from grainpolar import generate
    from grainpolar.boundary import PressureLoad, Support
    from grainpolar.cases.schema import SolveSpec
    from grainpolar.contacts import detect_contacts
    from grainpolar.dem import solve_dem
    from grainpolar.mfem.method import solve_mfem
    from grainpolar.springs import Springs

    assert solvers.DEFAULT_RTOL == 1e-8
    assert SolveSpec().rtol == solvers.DEFAULT_RTOL
    for fn in (solve_dem, solve_mfem):
        assert inspect.signature(fn).parameters["rtol"].default == solvers.DEFAULT_RTOL
    p = generate.deposited_disks(20000, 1.2 * np.sqrt(20000), seed=1)  # AMG needs more than 2 levels
    c = detect_contacts(p, 0.01)
    e = p.extent
    sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    load = [PressureLoad("top", 10.0, start=e[0] + 0.4 * (e[2] - e[0]), stop=e[0] + 0.6 * (e[2] - e[0]))]
    springs = Springs(1000.0, 400.0, 25.0)
    ref = solve_dem(p, c, springs, sup, load, solver="cholmod")
    amg = solve_dem(p, c, springs, sup, load, solver="amg")
    assert amg.solve_info.iterations > 5  # an iterative solve, stopped by the default
    for part in (slice(0, 2), slice(2, 3)):
        err = np.abs(amg.movements[:, part] - ref.movements[:, part]).max()
        assert err <= 1e-7 * np.abs(ref.movements[:, part]).max()
    assert np.abs(amg.stresses - ref.stresses).max() <= 1e-7 * np.abs(ref.stresses).max()
