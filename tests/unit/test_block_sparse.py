"""The compiled block kernels against scipy's products and a plain Python block Gauss-Seidel."""

import numpy as np
import pytest
import scipy.sparse as sp

from grainpolar.block_sparse import BlockMatrix, block_diagonal_inverse, chunk_bounds


def _bsr(n_rows, n_cols, b, c, rng, square=False, dtype=np.float64):
    """A random BSR matrix of n_rows x n_cols blocks (b, c); square ones get dominant diagonal blocks."""
    dense = (rng.random((n_rows, n_cols)) < 0.3).astype(float)
    if square:
        np.fill_diagonal(dense, 1.0)
    blocks = np.kron(dense, np.ones((b, c))) * rng.uniform(-1.0, 1.0, (n_rows * b, n_cols * c))
    if square:
        blocks = blocks + blocks.T + np.eye(n_rows * b) * 4.0 * c
    return sp.bsr_matrix(blocks.astype(dtype), blocksize=(b, c))


@pytest.mark.parametrize("b, c", [(3, 3), (6, 6), (2, 2), (2, 3), (3, 6), (6, 3)])
@pytest.mark.parametrize("chunks", [1, 3])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_products_equal_scipys(b, c, chunks, dtype):
    rng = np.random.default_rng(b * 10 + c + chunks)
    A = _bsr(17, 11, b, c, rng, dtype=dtype)
    M = BlockMatrix(A, chunks=chunks)
    assert M.chunks == chunks and M.dtype == dtype
    x = rng.random(A.shape[1]).astype(dtype)
    y = rng.random(A.shape[0]).astype(dtype)
    tol = 1e-12 if dtype == np.float64 else 2e-6
    ref = A.astype(np.float64) @ x.astype(np.float64)
    scale = np.abs(ref).max()
    assert np.abs(M.matvec(x) - ref).max() <= tol * scale
    assert np.abs(M @ x - ref).max() <= tol * scale
    out = y.copy()
    M.prolong_add(x, out)
    assert np.abs(out - (y + ref)).max() <= tol * scale
    back = np.empty(A.shape[1], dtype)
    M.restrict(y, back)
    ref_t = A.T.astype(np.float64) @ y.astype(np.float64)
    assert np.abs(back - ref_t).max() <= tol * np.abs(ref_t).max()
    if b == c:
        S = _bsr(9, 9, b, b, rng, square=True, dtype=dtype)
        Ms = BlockMatrix(S, chunks=chunks)
        x9, r9 = rng.random(S.shape[0]).astype(dtype), rng.random(S.shape[0]).astype(dtype)
        res = Ms.residual(x9, r9, np.empty_like(r9))
        ref_r = r9 - S.astype(np.float64) @ x9.astype(np.float64)
        assert np.abs(res - ref_r).max() <= tol * np.abs(ref_r).max()


def _reference_sweep(S, b, x, rhs, bounds, forward):
    """Hybrid block Gauss-Seidel, written out: within a chunk the latest values, across chunks the start values."""
    D = S.toarray()
    n = S.shape[0] // b
    start = x.copy()
    chunk = np.searchsorted(bounds, np.arange(n), side="right") - 1
    rows = range(n) if forward else range(n - 1, -1, -1)
    for i in rows:
        s = rhs[b * i:b * i + b].astype(np.float64).copy()
        for j in range(n):
            if j == i:
                continue
            src = x if chunk[j] == chunk[i] else start
            s -= D[b * i:b * i + b, b * j:b * j + b] @ src[b * j:b * j + b]
        x[b * i:b * i + b] = np.linalg.solve(D[b * i:b * i + b, b * i:b * i + b], s)
    return x


@pytest.mark.parametrize("b", [2, 3, 6])
@pytest.mark.parametrize("chunks", [1, 3])
@pytest.mark.parametrize("forward", [True, False])
def test_hybrid_gauss_seidel_is_the_written_out_sweep(b, chunks, forward):
    rng = np.random.default_rng(b + 7 * chunks + forward)
    S = _bsr(12, 12, b, b, rng, square=True)
    M = BlockMatrix(S, chunks=chunks)
    dinv = block_diagonal_inverse(M, np.float64)
    x0 = rng.random(S.shape[0])
    rhs = rng.random(S.shape[0])
    got = x0.copy()
    M.gauss_seidel(dinv, got, rhs, forward)
    want = _reference_sweep(S, b, x0.copy(), rhs, M.bounds, forward)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    if chunks == 1:  # one chunk: the classical block Gauss-Seidel, which converges on this SPD matrix
        x = np.zeros_like(rhs)
        for _ in range(200):
            M.gauss_seidel(dinv, x, rhs, forward)
        np.testing.assert_allclose(S @ x, rhs, rtol=0, atol=1e-9 * np.abs(rhs).max())


def test_diagonal_inverses_and_a_singular_block():
    rng = np.random.default_rng(5)
    S = _bsr(6, 6, 3, 3, rng, square=True).tolil()
    S[3:6, :] = 0.0  # block row 1 carries nothing: its diagonal block is zero
    S[:, 3:6] = 0.0
    M = BlockMatrix(sp.bsr_matrix(S.tocsr(), blocksize=(3, 3)))
    inv = block_diagonal_inverse(M, np.float64)
    D = S.toarray()
    for i in range(6):
        blk = D[3 * i:3 * i + 3, 3 * i:3 * i + 3]
        want = np.zeros((3, 3)) if i == 1 else np.linalg.inv(blk)
        np.testing.assert_allclose(inv[i], want, rtol=1e-12, atol=1e-14)


def test_chunks_cover_the_rows_with_balanced_blocks():
    indptr = np.concatenate([[0], np.cumsum(np.r_[np.full(50, 10), np.full(50, 2)])])
    bounds = chunk_bounds(indptr, 4)
    assert bounds[0] == 0 and bounds[-1] == 100 and np.all(np.diff(bounds) > 0) and bounds.size == 5
    per_chunk = np.diff(indptr[bounds])
    assert per_chunk.max() - per_chunk.min() <= 10  # one dense row apart
    assert chunk_bounds(indptr, 1).tolist() == [0, 100]


def test_amg_v_cycle_stays_symmetric_with_chunks():
    """Forward pre-smoothing and backward post-smoothing with the same chunks: u . M(v) = v . M(u)."""
    import grainpolar as gp
    from grainpolar import block_sparse, solvers
    from grainpolar.boundary import PressureLoad, Support
    from grainpolar.dem import solve_dem

    p = gp.generate.hexagonal_lattice(60, 40, 0.5)
    c = gp.detect_contacts(p, 0.01)
    cap = {}
    real = solvers.SAPreconditioner

    def keep(K, near_null, **kw):
        cap.update(K=K, B=near_null)
        return real(K, near_null, **kw)

    solvers.SAPreconditioner = keep
    try:
        solve_dem(p, c, gp.Springs(1000.0, 400.0, 100.0), [Support({"ux": 0.0, "uy": 0.0}, side="bottom")],
                  [PressureLoad("top", 5.0)], solver="amg")
    finally:
        solvers.SAPreconditioner = real
    old = block_sparse.PARALLEL_BLOCKS
    block_sparse.PARALLEL_BLOCKS = 10  # several chunks on every level of this small problem
    try:
        M = real(cap["K"], cap["B"], coarse_dofs=300)
    finally:
        block_sparse.PARALLEL_BLOCKS = old
    assert len(M.levels) >= 2
    rng = np.random.default_rng(0)
    u, v = rng.random(M.sizes[0]), rng.random(M.sizes[0])
    Mu, Mv = M.apply(u, np.empty_like(u)), M.apply(v, np.empty_like(v))
    assert abs(u @ Mv - v @ Mu) <= 1e-5 * abs(u @ Mv)
    assert u @ Mu > 0 and v @ Mv > 0


_FORK_PROBE = """
import multiprocessing as mp
import numpy as np
import grainpolar as gp
from grainpolar import block_sparse
from grainpolar.boundary import PressureLoad, Support
from grainpolar.dem import solve_dem

block_sparse.PARALLEL_BLOCKS = 10  # every level in chunks: the setup's second thread makes them
p = gp.generate.hexagonal_lattice(100, 90, 0.5)  # 27,000 unknowns: one coarse level (25,000 in 2D)
solve_dem(p, gp.detect_contacts(p, 0.01), gp.Springs(1000.0, 400.0, 100.0),
          [Support({"ux": 0.0, "uy": 0.0}, side="bottom")], [PressureLoad("top", 5.0)], solver="amg")
child = mp.get_context("fork").Process(target=print, args=("child",))
child.start()
child.join()
"""


def test_a_fork_after_an_amg_solve_says_nothing():
    """numba's threads start on the calling thread, not the setup's second one: numba's TBB layer then does not
    warn at the report's forks ('Attempted to fork from a non-main thread', twice a run at 3D 1e5)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _FORK_PROBE], capture_output=True, text=True, timeout=300, check=True)
    assert "child" in out.stdout and "fork" not in out.stderr.lower(), out.stderr


@pytest.mark.parametrize("b, r, m", [(3, 3, 3), (6, 6, 6), (2, 2, 3), (3, 3, 6), (6, 3, 2)])
@pytest.mark.parametrize("chunks", [1, 3])
def test_block_product_equals_scipys(b, r, m, chunks, monkeypatch):
    """A @ B by the two-pass block product, with empty rows and columns, sorted within rows."""
    from grainpolar import block_sparse
    from grainpolar.block_sparse import bsr_matmul

    rng = np.random.default_rng(b + r + m)
    A = _bsr(23, 17, b, r, rng).tolil()
    A[b * 4:b * 7, :] = 0.0  # empty block rows
    A[:, r * 2:r * 3] = 0.0
    A = sp.bsr_matrix(A.tocsr(), blocksize=(b, r))
    A.eliminate_zeros()
    B = _bsr(17, 9, r, m, rng)
    monkeypatch.setattr(block_sparse, "PARALLEL_BLOCKS", 1)
    C = bsr_matmul(A, B, threads=chunks)
    assert C.blocksize == (b, m) and C.shape == (A.shape[0], B.shape[1])
    np.testing.assert_allclose(C.toarray(), (A @ B).toarray(), rtol=0, atol=1e-14)
    for i in range(C.shape[0] // b):
        cols = C.indices[C.indptr[i]:C.indptr[i + 1]]
        assert np.all(np.diff(cols) > 0)
    with pytest.raises(ValueError, match="blocks"):
        bsr_matmul(A, _bsr(17, 9, r + 1, m, rng))


def test_cg_passes_equal_numpys_and_repeat_to_the_bit():
    from grainpolar.block_sparse import cg_direction, cg_dots, cg_step

    rng = np.random.default_rng(11)
    n = 100_003
    x, r, p, q, z, zo = (rng.standard_normal(n) for _ in range(6))
    x2, r2 = x.copy(), r.copy()
    rr = cg_step(x2, r2, p, q, 0.37)
    np.testing.assert_allclose(x2, x + 0.37 * p, rtol=1e-15)
    np.testing.assert_allclose(r2, r - 0.37 * q, rtol=1e-15, atol=1e-15)
    assert rr == pytest.approx(r2 @ r2, rel=1e-12)
    a, c = cg_dots(r, z, zo)
    assert a == pytest.approx(r @ z, rel=1e-12) and c == pytest.approx(r @ zo, rel=1e-12)
    assert (a, c) == cg_dots(r, z, zo)  # fixed chunks: the same sums every call
    p2 = p.copy()
    cg_direction(p2, z, -1.5)
    np.testing.assert_allclose(p2, z - 1.5 * p, rtol=1e-15, atol=1e-15)


def test_pcg_is_the_textbook_iteration():
    """pcg with fused passes against the same flexible CG written with numpy (a Jacobi preconditioner)."""
    from grainpolar.solvers import pcg

    rng = np.random.default_rng(12)
    S = _bsr(40, 40, 3, 3, rng, square=True)
    f = rng.standard_normal(S.shape[0])
    d = S.diagonal()

    def jacobi(v, out):
        out[:] = v / d
        return out

    x, its, relres = pcg(S, f, jacobi, 1e-10)
    # the reference
    xr, r = np.zeros_like(f), f.copy()
    z = r / d
    pr, rz, k = z.copy(), r @ z, 0
    while True:
        q = S @ pr
        a = rz / (pr @ q)
        xr, r = xr + a * pr, r - a * q
        k += 1
        if np.linalg.norm(r) / np.linalg.norm(f) <= 1e-10:
            break
        z_new = r / d
        beta = (r @ z_new - r @ z) / rz
        rz, z = r @ z_new, z_new
        pr = z + beta * pr
    assert its == k and relres <= 1e-10
    np.testing.assert_allclose(x, xr, rtol=1e-9, atol=1e-12 * np.abs(xr).max())
    np.testing.assert_allclose(S @ x, f, atol=1e-9 * np.abs(f).max())
    assert np.array_equal(pcg(S, f, jacobi, 1e-10)[0], x)  # the same bits again


@pytest.mark.parametrize("b, c", [(3, 3), (6, 6), (2, 3)])
def test_abs_row_sums(b, c):
    from grainpolar.block_sparse import abs_row_sums

    A = _bsr(13, 7, b, c, np.random.default_rng(b * c))
    np.testing.assert_allclose(abs_row_sums(A), np.abs(A.toarray()).sum(axis=1), rtol=1e-14)


@pytest.mark.parametrize("b, r, m", [(3, 3, 3), (6, 6, 6), (3, 2, 3), (6, 3, 2)])
def test_transposed_block_product_equals_scipys(b, r, m, monkeypatch):
    """A.T @ B without forming A.T (the AMG setup's P^T (A P)), with empty rows and columns."""
    from grainpolar import block_sparse
    from grainpolar.block_sparse import bsr_matmul

    rng = np.random.default_rng(b * r * m)
    A = _bsr(19, 11, r, b, rng).tolil()  # blocks (r, b): A.T has blocks (b, r)
    A[:, b * 3:b * 5] = 0.0  # empty rows of A.T
    A = sp.bsr_matrix(A.tocsr(), blocksize=(r, b))
    A.eliminate_zeros()
    B = _bsr(19, 8, r, m, rng)
    for chunks in (1, 3):
        monkeypatch.setattr(block_sparse, "PARALLEL_BLOCKS", 1)
        C = bsr_matmul(A, B, threads=chunks, transpose_a=True)
        assert C.blocksize == (b, m) and C.shape == (A.shape[1], B.shape[1])
        np.testing.assert_allclose(C.toarray(), (A.T @ B).toarray(), rtol=0, atol=1e-14)
        assert all(np.all(np.diff(C.indices[C.indptr[i]:C.indptr[i + 1]]) > 0) for i in range(C.shape[0] // b))


def test_a_rank_deficient_diagonal_block_gets_its_pseudo_inverse():
    rng = np.random.default_rng(8)
    S = _bsr(5, 5, 3, 3, rng, square=True).toarray()
    v = np.array([1.0, 2.0, -1.0])
    S[6:9, 6:9] = np.outer(v, v)  # block row 2: a rank-one diagonal block, its off-diagonal blocks kept
    M = BlockMatrix(sp.bsr_matrix(S, blocksize=(3, 3)))
    inv = block_diagonal_inverse(M, np.float64)
    np.testing.assert_allclose(inv[2], np.linalg.pinv(np.outer(v, v)), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(inv[0], np.linalg.inv(S[0:3, 0:3]), rtol=1e-12)


@pytest.mark.parametrize("b", [2, 3, 6])
def test_prolongator_smoothed_in_place_equals_scipys_difference(b):
    """P = T - diag(w) A T written into A T's blocks: the numbers of scipy's ``T - AT``, to the bit."""
    from grainpolar.block_sparse import bsr_matmul, smooth_prolongator

    rng = np.random.default_rng(b)
    A = _bsr(23, 23, b, b, rng, square=True)
    agg = rng.integers(0, 7, 23)
    agg[[4, 11]] = -1  # two nodes in no aggregate: empty rows of T
    rows = np.flatnonzero(agg >= 0)
    T = sp.bsr_matrix((rng.uniform(-1, 1, (rows.size, b, b)), agg[rows], np.r_[0, np.cumsum(agg >= 0)]),
                      shape=(23 * b, 7 * b))
    w = rng.uniform(0.1, 2.0, 23 * b)
    AT = bsr_matmul(A, T)
    ref = AT.copy()
    ref.data *= np.repeat(w.reshape(-1, b), np.diff(ref.indptr), axis=0)[:, :, None]
    ref = (T - ref).toarray()
    assert smooth_prolongator(AT, w, T)
    assert np.array_equal(AT.toarray(), ref)


def test_prolongator_with_a_block_outside_the_pattern_says_so():
    from grainpolar.block_sparse import smooth_prolongator

    A = sp.bsr_matrix(np.kron(np.array([[0.0, 1.0], [1.0, 0.0]]), np.ones((2, 2))), blocksize=(2, 2))  # no diagonal
    T = sp.bsr_matrix(np.kron(np.eye(2), np.ones((2, 2))), blocksize=(2, 2))
    AT = sp.bsr_matrix(A.toarray() @ T.toarray(), blocksize=(2, 2))
    AT.sort_indices()
    assert not smooth_prolongator(AT, np.ones(4), T)


@pytest.mark.parametrize("b", [2, 3, 6])
def test_prescribed_rows_and_columns_zeroed_as_dense(b):
    from grainpolar.block_sparse import zero_prescribed

    rng = np.random.default_rng(7 + b)
    K = _bsr(31, 31, b, b, rng, square=True)
    cm = rng.random((31, b)) < 0.15
    cm[5] = True  # a whole particle
    ref = K.toarray()
    flat = cm.ravel()
    ref[flat, :] = 0.0
    ref[:, flat] = 0.0
    zero_prescribed(K, cm)
    assert np.array_equal(K.toarray(), ref)
