"""SuperLU of the stepping's tangents with the ordering of the first one kept (grainpolar.stepping.system.OrderedLU)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import splu

import grainpolar as gp
from grainpolar.assembly import block_pattern
from grainpolar.generate import random_disks, random_spheres
from grainpolar.stepping import assemble_tangent
from grainpolar.stepping.system import OrderedLU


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


def test_a_tangent_of_another_structure_is_refused():
    K1, _, _ = _tangents(2, 3)
    other, _, _ = _tangents(2, 4)
    lu = OrderedLU(K1)
    with pytest.raises(ValueError, match="structure"):
        lu.refactor(other)
