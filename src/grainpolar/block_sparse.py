"""Compiled kernels of the AMG solver on block sparse rows (BSR), on every core.

Products, residuals and block Gauss-Seidel of the cycle, the setup's
Galerkin products (:func:`bsr_matmul`) and row sums, the diagonal-block
inverses, and CG's fused vector updates.

The AMG cycle of :class:`grainpolar.solvers.SAPreconditioner` and the CG
around it spend their time in a few sparse passes over the stiffness
matrix.  scipy's BSR product is a generic kernel on one core (about 5 GB/s
here), and pyamg's Gauss-Seidel works on scalar CSR rows (one 4-byte
column index per 4-byte value) and holds the GIL.  These kernels (numba)
read the matrix as it is assembled, ``b x b`` blocks with one index per
block, and split the block rows into contiguous chunks of equal nonzeros,
one per thread:

* products and residuals are the same whatever the chunks;
* the smoother is *hybrid* block Gauss-Seidel: within a chunk a block row
  uses the chunk's latest values, across chunks the values of the start of
  the sweep (block Jacobi between chunks).  The result does not depend on
  the timing of the threads, only on the number of chunks
  (``numba.get_num_threads()`` for large matrices, one below
  :data:`PARALLEL_BLOCKS` block rows).  The backward sweep with the same
  chunks is the adjoint of the forward one, so a V-cycle of forward
  pre-smoothing and backward post-smoothing stays symmetric.

Measured at 2D 1e6 disks (3e6 unknowns, 7e6 3x3 blocks; two cores):
one fine-level sweep 0.017 s against pyamg's scalar 0.058 s; the residual
0.014 s against scipy's CSR 0.040 s; the float64 product of CG 0.022 s
against scipy's BSR 0.050 s; the AMG setup 2.5 s against 3.7 s.

Kernels are compiled on first use and cached on disk (``cache=True``: a later process loads them in
about 0.3 s; compiling takes about 15 s, once).
"""

from __future__ import annotations

import numpy as np
from numba import get_num_threads, njit, prange  # imported only where the kernels are used (0.2 s)

__all__ = ["BlockMatrix", "abs_row_sums", "block_diagonal_inverse", "bsr_matmul", "chunk_bounds", "cg_step", "cg_dots",
           "cg_direction", "smooth_prolongator", "zero_prescribed", "PARALLEL_BLOCKS"]

#: Block rows below which a matrix is one chunk (a thread's start-up costs more than its share).
PARALLEL_BLOCKS = 20000

# A block row's sums in six scalars (blocks of up to 6 rows: 3 in 2D, 6 in 3D, 2 for MFEM without
# rotations), the unused ones cut by branches on the block size.  The chunk bodies are inlined with
# the block sizes of 2D and 3D as constants, so the compiler unrolls their loops: with the sizes read
# at run time (or the sums in a small array) the sweeps took 2-3x longer (2D 1e6: 0.028 against 0.015 s).

@njit(inline="always")
def _load(v, i0, b, z):
    """The block row ``v[i0 : i0 + b]`` as six scalars (z beyond b)."""
    return (v[i0], v[i0 + 1] if b > 1 else z, v[i0 + 2] if b > 2 else z, v[i0 + 3] if b > 3 else z,
            v[i0 + 4] if b > 4 else z, v[i0 + 5] if b > 5 else z)


@njit(inline="always")
def _add_column(s, blk, q, xq, b):
    """``s + blk[:, q] * xq`` for six sums, the first b of them used."""
    s0, s1, s2, s3, s4, s5 = s
    s0 += blk[0, q] * xq
    if b > 1:
        s1 += blk[1, q] * xq
    if b > 2:
        s2 += blk[2, q] * xq
    if b > 3:
        s3 += blk[3, q] * xq
    if b > 4:
        s4 += blk[4, q] * xq
    if b > 5:
        s5 += blk[5, q] * xq
    return (s0, s1, s2, s3, s4, s5)


@njit(inline="always")
def _dot_column(blk, q, v, b):
    """``blk[:, q] . v`` for a block of b rows, v six scalars."""
    s = blk[0, q] * v[0]
    if b > 1:
        s += blk[1, q] * v[1]
    if b > 2:
        s += blk[2, q] * v[2]
    if b > 3:
        s += blk[3, q] * v[3]
    if b > 4:
        s += blk[4, q] * v[4]
    if b > 5:
        s += blk[5, q] * v[5]
    return s


@njit(inline="always")
def _product_chunk(indptr, indices, data, x, base, out, lo, hi, sign, with_base, b, c):
    z = x[0] * 0  # a zero of the vector's precision
    for i in range(lo, hi):
        i0 = b * i
        s = (z, z, z, z, z, z)
        for k in range(indptr[i], indptr[i + 1]):
            j0 = c * indices[k]
            for q in range(c):
                s = _add_column(s, data[k], q, x[j0 + q], b)
        for p in range(b):
            out[i0 + p] = base[i0 + p] + sign * s[p] if with_base else s[p]


@njit(parallel=True, cache=True, nogil=True)
def _product(indptr, indices, data, x, base, out, bounds, sign, with_base):
    """out = (base + sign * A x) if with_base else A x, blocks (b <= 6, c)."""
    b, c = data.shape[1], data.shape[2]
    for t in prange(bounds.size - 1):
        lo, hi = bounds[t], bounds[t + 1]
        if b == 3 and c == 3:
            _product_chunk(indptr, indices, data, x, base, out, lo, hi, sign, with_base, 3, 3)
        elif b == 6 and c == 6:
            _product_chunk(indptr, indices, data, x, base, out, lo, hi, sign, with_base, 6, 6)
        else:
            _product_chunk(indptr, indices, data, x, base, out, lo, hi, sign, with_base, b, c)


@njit(inline="always")
def _sweep_chunk(indptr, indices, data, dinv, x, xold, rhs, lo, hi, forward, b):
    z = rhs[0] * 0
    for step in range(hi - lo):
        i = lo + step if forward else hi - 1 - step
        i0 = b * i
        s = _load(rhs, i0, b, z)
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j == i:
                continue
            src = x if lo <= j < hi else xold  # across chunks: the values at the sweep's start
            j0 = b * j
            for q in range(b):
                s = _add_column(s, data[k], q, -src[j0 + q], b)
        d = dinv[i]
        for p in range(b):  # x_i = D_i^-1 s: row p of D_i^-1 is column p of its transpose
            x[i0 + p] = _dot_column(d.T, p, s, b)


@njit(parallel=True, cache=True, nogil=True)
def _gauss_seidel(indptr, indices, data, dinv, x, xold, rhs, bounds, forward):
    b = data.shape[1]
    for t in prange(bounds.size - 1):
        lo, hi = bounds[t], bounds[t + 1]
        if b == 3:
            _sweep_chunk(indptr, indices, data, dinv, x, xold, rhs, lo, hi, forward, 3)
        elif b == 6:
            _sweep_chunk(indptr, indices, data, dinv, x, xold, rhs, lo, hi, forward, 6)
        else:
            _sweep_chunk(indptr, indices, data, dinv, x, xold, rhs, lo, hi, forward, b)


@njit(inline="always")
def _restrict_chunk(indptr, indices, data, r, out, lo, hi, b, c):
    z = r[0] * 0
    out[:] = 0
    for i in range(lo, hi):
        ri = _load(r, b * i, b, z)
        for k in range(indptr[i], indptr[i + 1]):
            j0 = c * indices[k]
            for q in range(c):
                out[j0 + q] += _dot_column(data[k], q, ri, b)


@njit(parallel=True, cache=True, nogil=True)
def _restrict(indptr, indices, data, r, parts, bounds):
    """parts[t] = P^T r over chunk t's rows, blocks (b <= 6, c)."""
    b, c = data.shape[1], data.shape[2]
    for t in prange(bounds.size - 1):
        lo, hi = bounds[t], bounds[t + 1]
        if b == 3 and c == 3:
            _restrict_chunk(indptr, indices, data, r, parts[t], lo, hi, 3, 3)
        elif b == 6 and c == 6:
            _restrict_chunk(indptr, indices, data, r, parts[t], lo, hi, 6, 6)
        else:
            _restrict_chunk(indptr, indices, data, r, parts[t], lo, hi, b, c)

@njit(cache=True, nogil=True)
def _inverses(indptr, indices, data, out, ok):
    """Each block row's diagonal block inverted into ``out`` (Gauss-Jordan, partial pivoting, in float64).

    ok[i] False where the row has no diagonal block or a pivot is lost (then out[i] is zero).
    """
    n, b = indptr.size - 1, data.shape[1]
    a = np.empty((b, 2 * b))
    for i in range(n):
        out[i] = 0
        k_diag = -1
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] == i:
                k_diag = k
        good = k_diag >= 0
        scale = 0.0
        if good:
            for p in range(b):
                for q in range(b):
                    a[p, q] = data[k_diag, p, q]
                    a[p, b + q] = 1.0 if p == q else 0.0
                    scale = max(scale, abs(a[p, q]))
            good = scale > 0.0
        for col in range(b):
            if not good:
                break
            piv = col
            for p in range(col + 1, b):
                if abs(a[p, col]) > abs(a[piv, col]):
                    piv = p
            if abs(a[piv, col]) <= 1e-7 * scale:
                good = False
                break
            if piv != col:
                for q in range(2 * b):
                    a[col, q], a[piv, q] = a[piv, q], a[col, q]
            inv_p = 1.0 / a[col, col]
            for q in range(2 * b):
                a[col, q] *= inv_p
            for p in range(b):
                if p != col and a[p, col] != 0.0:
                    f = a[p, col]
                    for q in range(2 * b):
                        a[p, q] -= f * a[col, q]
        ok[i] = good
        if good:
            for p in range(b):
                for q in range(b):
                    out[i, p, q] = a[p, b + q]


@njit(parallel=True, cache=True, nogil=True)
def _matmul_count(a_ptr, a_idx, b_ptr, b_idx, n_cols, bounds, counts):
    """counts[i] = the distinct block columns of row i of A B (Gustavson's symbolic pass)."""
    for t in prange(bounds.size - 1):
        mark = np.full(n_cols, -1, dtype=np.int64)
        for i in range(bounds[t], bounds[t + 1]):
            c = 0
            for ka in range(a_ptr[i], a_ptr[i + 1]):
                j = a_idx[ka]
                for kb in range(b_ptr[j], b_ptr[j + 1]):
                    col = b_idx[kb]
                    if mark[col] != i:
                        mark[col] = i
                        c += 1
            counts[i] = c


@njit(inline="always")
def _matmul_rows(a_ptr, a_idx, a_perm, a_data, b_ptr, b_idx, b_data, c_ptr, c_idx, c_data, slot, lo, hi, b, r, m,
                 trans):
    for i in range(lo, hi):
        start, c = c_ptr[i], 0
        for ka in range(a_ptr[i], a_ptr[i + 1]):  # the row's columns (slots of earlier rows are below start)
            for kb in range(b_ptr[a_idx[ka]], b_ptr[a_idx[ka] + 1]):
                col = b_idx[kb]
                if slot[col] < start:
                    slot[col] = start + c
                    c_idx[start + c] = col
                    c += 1
        c_idx[start:start + c].sort()  # sorted within the row, as scipy's sort_indices leaves them
        for e in range(start, start + c):
            slot[c_idx[e]] = e
            c_data[e] = 0
        for ka in range(a_ptr[i], a_ptr[i + 1]):
            ablk = a_data[a_perm[ka]] if trans else a_data[ka]
            for kb in range(b_ptr[a_idx[ka]], b_ptr[a_idx[ka] + 1]):
                bblk = b_data[kb]
                out = c_data[slot[b_idx[kb]]]
                for p in range(b):
                    for q in range(m):
                        s = out[p, q]
                        for x in range(r):
                            s += (ablk[x, p] if trans else ablk[p, x]) * bblk[x, q]
                        out[p, q] = s


@njit(parallel=True, cache=True, nogil=True)
def _matmul_fill(a_ptr, a_idx, a_perm, a_data, b_ptr, b_idx, b_data, c_ptr, c_idx, c_data, n_cols, bounds, trans):
    """The blocks of A B into the pattern of :func:`_matmul_count` (columns sorted within rows).

    With ``trans`` the left factor is given as the transpose pattern of a matrix M (``a_ptr``,
    ``a_idx``) whose block ``e`` is ``a_data[a_perm[e]]`` used transposed: the product is M^T B.
    """
    r = b_data.shape[1]
    b = a_data.shape[2] if trans else a_data.shape[1]
    m = b_data.shape[2]
    for t in prange(bounds.size - 1):
        slot = np.full(n_cols, -1, dtype=np.int64)
        lo, hi = bounds[t], bounds[t + 1]
        if b == 3 and r == 3 and m == 3:
            _matmul_rows(a_ptr, a_idx, a_perm, a_data, b_ptr, b_idx, b_data, c_ptr, c_idx, c_data, slot, lo, hi,
                         3, 3, 3, trans)
        elif b == 6 and r == 6 and m == 6:
            _matmul_rows(a_ptr, a_idx, a_perm, a_data, b_ptr, b_idx, b_data, c_ptr, c_idx, c_data, slot, lo, hi,
                         6, 6, 6, trans)
        else:
            _matmul_rows(a_ptr, a_idx, a_perm, a_data, b_ptr, b_idx, b_data, c_ptr, c_idx, c_data, slot, lo, hi,
                         b, r, m, trans)


def bsr_matmul(A, B, threads: int | None = None, transpose_a: bool = False):
    """``A @ B`` (or ``A.T @ B``) of two BSR matrices with matching blocks, on every core; sorted rows.

    Parameters
    ----------
    A : scipy.sparse.bsr_matrix, blocks (b, r) (with ``transpose_a``: (r, b))
    B : scipy.sparse.bsr_matrix, blocks (r, m)
    threads : int, optional
        As :class:`BlockMatrix` (default ``numba.get_num_threads()``; call it on the main thread).
    transpose_a : bool
        Multiply by ``A``'s transpose without forming it: only its pattern (an
        index per block) is made, the blocks are read transposed in place (the
        AMG setup's ``P^T (A P)``: 0.19 GB less at the peak of 2D 1e6).

    Returns
    -------
    scipy.sparse.bsr_matrix, blocks (b, m), float64

    Notes
    -----
    Gustavson's row-by-row product in two passes (count, then fill), the
    block rows in chunks of about equal work, one per thread.  scipy's
    ``bsr_matmat`` runs on one core and leaves the columns unsorted: at 2D
    1e6 disks the AMG setup's ``A P`` took 0.97 s in it.
    """
    import scipy.sparse as sp

    if transpose_a:
        (r, b), (r2, m) = A.blocksize, B.blocksize
        n, inner = A.shape[1] // b, A.shape[0]
        # the transpose's pattern: the blocks by column (stable), each pointing at its block of A
        rows = np.repeat(np.arange(A.shape[0] // r, dtype=np.int64), np.diff(A.indptr))
        a_perm = np.argsort(A.indices, kind="stable")
        a_idx = rows[a_perm]
        a_ptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(A.indices, minlength=n), out=a_ptr[1:])
        del rows
    else:
        (b, r), (r2, m) = A.blocksize, B.blocksize
        n, inner = A.shape[0] // b, A.shape[1]
        a_ptr, a_idx, a_perm = A.indptr.astype(np.int64), A.indices, np.zeros(0, dtype=np.int64)
    if r != r2 or inner != B.shape[0]:
        raise ValueError(f"bsr_matmul: blocks {A.blocksize} and {B.blocksize}, shapes {A.shape} and {B.shape}"
                         + (" (A transposed)" if transpose_a else ""))
    n_cols = B.shape[1] // m
    b_ptr = B.indptr.astype(np.int64)
    a_data = np.ascontiguousarray(A.data, dtype=np.float64)
    b_data = np.ascontiguousarray(B.data, dtype=np.float64)
    # work per row: the blocks of B its blocks reach
    work = np.zeros(n + 1, dtype=np.int64)
    if a_idx.size:
        np.cumsum(np.add.reduceat(np.diff(b_ptr)[a_idx], a_ptr[:-1].clip(max=a_idx.size - 1))
                  * (np.diff(a_ptr) > 0), out=work[1:])
    bounds = chunk_bounds(work, _chunk_count(n, threads))
    counts = np.zeros(n, dtype=np.int64)
    _matmul_count(a_ptr, a_idx, b_ptr, B.indices, n_cols, bounds, counts)
    c_ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=c_ptr[1:])
    index = np.int32 if max(n_cols, c_ptr[-1]) < 2**31 else np.int64
    c_idx = np.empty(c_ptr[-1], dtype=index)
    c_data = np.empty((c_ptr[-1], b, m))
    _matmul_fill(a_ptr, a_idx, a_perm, a_data, b_ptr, B.indices, b_data, c_ptr, c_idx, c_data, n_cols, bounds,
                 transpose_a)
    C = sp.bsr_matrix((c_data, c_idx, c_ptr.astype(index)), shape=(n * b, B.shape[1]))
    C.has_sorted_indices = True
    return C


@njit(parallel=True, cache=True, nogil=True)
def _smooth_prolongator(indptr, indices, data, w, t_ptr, t_idx, t_data, found):
    b, m = data.shape[1], data.shape[2]
    for i in prange(indptr.size - 1):
        lo, hi = indptr[i], indptr[i + 1]
        for k in range(lo, hi):
            for p in range(b):
                wp = w[b * i + p]
                for q in range(m):
                    data[k, p, q] = -(wp * data[k, p, q])
        ok = True
        for kt in range(t_ptr[i], t_ptr[i + 1]):  # T's blocks of this row, in the sorted row by bisection
            c = t_idx[kt]
            a, z = lo, hi
            while a < z:
                mid = (a + z) // 2
                if indices[mid] < c:
                    a = mid + 1
                else:
                    z = mid
            if a < hi and indices[a] == c:
                for p in range(b):
                    for q in range(m):
                        data[a, p, q] += t_data[kt, p, q]
            else:
                ok = False
        found[i] = ok


def smooth_prolongator(AT, w: np.ndarray, T) -> bool:
    """``P = T - diag(w) (A T)`` in place of ``A T`` (sorted rows, from :func:`bsr_matmul`).

    The same numbers as scipy's ``T - AT`` after scaling the rows of ``AT``
    by ``w`` (``t - w x`` and ``-(w x) + t`` round alike), without the
    difference's new matrix and its row-weight copy (2D 1e6 disks: 0.19 GB
    and 0.06 GB).  Returns False, with ``AT`` scaled but incomplete, when a
    block of ``T`` lies outside ``AT``'s pattern (a node not coupled to
    itself): then form the difference otherwise.
    """
    found = np.empty(AT.shape[0] // AT.blocksize[0], dtype=np.bool_)
    _smooth_prolongator(AT.indptr.astype(np.int64), AT.indices, AT.data, np.asarray(w, dtype=np.float64),
                        T.indptr.astype(np.int64), T.indices, np.ascontiguousarray(T.data, dtype=np.float64), found)
    return bool(found.all())


@njit(parallel=True, cache=True, nogil=True)
def _zero_prescribed(indptr, indices, data, cm, touched):
    b, c = data.shape[1], data.shape[2]
    for i in prange(indptr.size - 1):
        ti = touched[i]
        for k in range(indptr[i], indptr[i + 1]):
            if ti:
                for p in range(b):
                    if cm[i, p]:
                        for q in range(c):
                            data[k, p, q] = 0.0
            j = indices[k]
            if touched[j]:
                for q in range(c):
                    if cm[j, q]:
                        for p in range(b):
                            data[k, p, q] = 0.0


def zero_prescribed(K, prescribed: np.ndarray) -> None:
    """Zero the rows and columns of the prescribed unknowns of a square BSR matrix, in place (diagonal too).

    One pass over the blocks on every core, without a copy of the touched
    blocks or a row index per block (2D 1e6 disks: 0.02 s against 0.3 s).

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix, blocks (b, b)
    prescribed : ndarray of bool, shape (n, b)
    """
    cm = np.ascontiguousarray(prescribed, dtype=np.bool_)
    _zero_prescribed(K.indptr.astype(np.int64), K.indices, K.data, cm, cm.any(axis=1))


# The sums of CG's updates in fixed chunks, added in order: the same bits in every run (numba's prange
# reductions follow the threads' scheduling, and changed the last digits from run to run).
_VECTOR_CHUNKS = 16


@njit(parallel=True, cache=True, nogil=True)
def _cg_step(x, r, p, q, alpha, parts):
    n, k = x.size, parts.size
    for t in prange(k):
        s = 0.0
        for i in range(t * n // k, (t + 1) * n // k):
            x[i] += alpha * p[i]
            ri = r[i] - alpha * q[i]
            r[i] = ri
            s += ri * ri
        parts[t] = s


def cg_step(x, r, p, q, alpha: float) -> float:
    """CG's update in one pass: ``x += alpha p``, ``r -= alpha q``; returns ``r . r``."""
    parts = np.empty(min(_VECTOR_CHUNKS, max(1, x.size)))
    _cg_step(x, r, p, q, alpha, parts)
    return float(parts.sum())


@njit(parallel=True, cache=True, nogil=True)
def _cg_dots(r, z, z_old, parts):
    n, k = r.size, parts.shape[0]
    for t in prange(k):
        a = 0.0
        c = 0.0
        for i in range(t * n // k, (t + 1) * n // k):
            a += r[i] * z[i]
            c += r[i] * z_old[i]
        parts[t, 0] = a
        parts[t, 1] = c


def cg_dots(r, z, z_old) -> tuple[float, float]:
    """``(r . z, r . z_old)`` in one pass (flexible CG's Polak-Ribiere beta)."""
    parts = np.empty((min(_VECTOR_CHUNKS, max(1, r.size)), 2))
    _cg_dots(r, z, z_old, parts)
    a, c = parts.sum(axis=0)
    return float(a), float(c)


@njit(parallel=True, cache=True, nogil=True)
def cg_direction(p, z, beta):
    """``p = z + beta p`` in place."""
    for i in prange(p.size):
        p[i] = z[i] + beta * p[i]


@njit(parallel=True, cache=True, nogil=True)
def _abs_row_sums(indptr, data, out):
    b = data.shape[1]
    for i in prange(indptr.size - 1):
        for p in range(b):
            s = 0.0
            for k in range(indptr[i], indptr[i + 1]):
                for q in range(data.shape[2]):
                    s += abs(data[k, p, q])
            out[b * i + p] = s


def abs_row_sums(M) -> np.ndarray:
    """``sum_j |m_ij|`` of each row of a BSR matrix, without an absolute-valued copy of its blocks."""
    b = M.blocksize[0]
    out = np.empty(M.shape[0])
    _abs_row_sums(M.indptr.astype(np.int64), M.data.reshape(-1, b, M.blocksize[1]), out)
    return out


def _chunk_count(block_rows: int, threads: int | None) -> int:
    """One chunk per thread from :data:`PARALLEL_BLOCKS` block rows on, else one."""
    if block_rows < PARALLEL_BLOCKS:
        return 1
    return get_num_threads() if threads is None else threads


def chunk_bounds(indptr: np.ndarray, chunks: int) -> np.ndarray:
    """Block-row bounds of ``chunks`` contiguous chunks with about equal nonzero blocks, shape (chunks + 1,)."""
    n = indptr.size - 1
    chunks = max(1, min(int(chunks), n))
    cuts = np.searchsorted(indptr, indptr[-1] * np.arange(1, chunks) / chunks)
    return np.unique(np.concatenate([[0], np.clip(cuts, 0, n), [n]])).astype(np.int64)


def block_diagonal_inverse(M: "BlockMatrix", dtype=np.float32) -> np.ndarray:
    """Inverses of the diagonal blocks of a square block matrix, shape (n, b, b).

    A singular diagonal block (a node whose unknowns carry nothing, e.g.
    empty aggregates on a coarse level) gets its pseudo-inverse: those
    unknowns are left at zero by the smoother, as a point Gauss-Seidel
    skips rows with a zero diagonal.
    """
    n, b = M.block_rows, M.data.shape[1]
    inv = np.empty((n, b, b), dtype=dtype)
    good = np.empty(n, dtype=bool)
    _inverses(M.indptr, M.indices, M.data, inv, good)  # straight from the blocks: no (n, b, b) copies
    if not good.all():  # pseudo-inverses of the few singular ones (numpy's batched inv: 1.2 s at 1e6 blocks)
        bad = np.flatnonzero(~good)
        counts = np.diff(M.indptr)[bad]
        owner = np.repeat(np.arange(bad.size), counts)  # the bad rows' blocks, row by row
        blocks = np.repeat(M.indptr[bad] - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        on = M.indices[blocks] == bad[owner]
        diag = np.zeros((bad.size, b, b))
        diag[owner[on]] = M.data[blocks[on]]
        inv[bad] = np.linalg.pinv(diag, rcond=1e-7)
    return inv


class BlockMatrix:
    """A BSR matrix for the kernels: ``indptr``, ``indices``, ``data`` (nnzb, b, c) in one dtype, and its chunks.

    Parameters
    ----------
    M : scipy.sparse.bsr_matrix
        Blocks ``(b, c)``; its indices must be sorted within rows only for speed.
    dtype : numpy dtype, optional
        The blocks' dtype (default the matrix's); float32 halves the bytes a pass reads.
    chunks : int, optional
        Number of chunks (default: ``threads`` when the matrix has at least
        :data:`PARALLEL_BLOCKS` block rows, else 1).
    threads : int, optional
        Default ``numba.get_num_threads()``.  That call starts numba's
        threads: make it on the main thread (and pass its value to matrices
        made on other threads), else numba's TBB layer takes the other thread
        for the main one and warns at every later fork of the process.

    Attributes
    ----------
    shape : (int, int)
    block_rows : int
    """

    def __init__(self, M, dtype=None, chunks: int | None = None, threads: int | None = None):
        b, c = M.blocksize
        self.shape = M.shape
        self.block_rows = M.shape[0] // b
        self.indptr = np.ascontiguousarray(M.indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(M.indices, dtype=np.int64 if M.shape[1] // c >= 2**31 else np.int32)
        data = M.data.reshape(-1, b, c)
        self.data = np.ascontiguousarray(data if dtype is None else data.astype(dtype, copy=False))
        self.dtype = self.data.dtype
        self.bounds = chunk_bounds(self.indptr, _chunk_count(self.block_rows, threads) if chunks is None else chunks)

    @property
    def chunks(self) -> int:
        return self.bounds.size - 1

    def matvec(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``A x`` (in ``out`` when given), in the matrix's dtype."""
        out = np.empty(self.shape[0], self.dtype) if out is None else out
        _product(self.indptr, self.indices, self.data, x, out, out, self.bounds, 1.0, False)
        return out

    def __matmul__(self, x):
        return self.matvec(np.asarray(x, dtype=self.dtype))

    def residual(self, x: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out = rhs - A x``."""
        _product(self.indptr, self.indices, self.data, x, rhs, out, self.bounds, -1.0, True)
        return out

    def gauss_seidel(self, dinv: np.ndarray, x: np.ndarray, rhs: np.ndarray, forward: bool,
                     scratch: np.ndarray | None = None) -> None:
        """One hybrid block Gauss-Seidel sweep on ``A x = rhs`` in place (see the module notes).

        ``dinv`` from :func:`block_diagonal_inverse`; ``scratch`` (the size of
        ``x``) holds the sweep's start values when there are several chunks.
        """
        if self.chunks > 1:
            xold = np.empty_like(x) if scratch is None else scratch
            xold[:] = x
        else:
            xold = x  # one chunk: every column is the chunk's own
        _gauss_seidel(self.indptr, self.indices, self.data, dinv, x, xold, rhs, self.bounds, forward)

    def prolong_add(self, xc: np.ndarray, x: np.ndarray) -> None:
        """``x += P xc`` for this matrix as the prolongation ``P``."""
        _product(self.indptr, self.indices, self.data, xc, x, x, self.bounds, 1.0, True)

    def restrict(self, r: np.ndarray, out: np.ndarray, parts: np.ndarray | None = None) -> np.ndarray:
        """``out = P^T r`` for this matrix as ``P`` (each chunk sums into its row of ``parts``, then added)."""
        if parts is None:
            parts = np.empty((self.chunks, self.shape[1]), self.dtype)
        _restrict(self.indptr, self.indices, self.data, r, parts, self.bounds)
        if self.chunks == 1:
            out[:] = parts[0]
        else:
            np.sum(parts, axis=0, out=out)
        return out
