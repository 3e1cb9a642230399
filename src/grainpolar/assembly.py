"""Block-sparse assembly of the contact stiffness: the pattern once, the values in one pass.

The fast path, :func:`assemble_contact_stiffness`, writes the per-contact
blocks ``K_ab = B_a^T K^c B_b`` in closed form straight into preallocated BSR
block data, a chunk of contacts at a time (the chunk's temporaries stay in
cache and are reused), with the diagonal blocks summed by sorted runs.  The
general :func:`contact_blocks` / :func:`assemble_blocks` pair (any ``B``)
is kept for other operators and as a reference.

Closed form.  With the contact operators of :mod:`grainpolar.kinematics`,
``B_i = -E(r)`` and ``B_j = E(r^c)`` where, for a contact vector ``p``,

* 2D: ``E(p) = [[1, 0, -p2], [0, 1, p1], [0, 0, 1]]`` (``w x p = w (-p2, p1)``),
* 3D: ``E(p) = [[I, -[p]x], [0, I]]`` (``w x p = -[p]x w``).

Writing ``K^c = [[A, b], [c, d]]`` (blocks by displacement/rotation) and
``E(p) = [[I, Q_p], [0, I]]``,

    E(p)^T K^c E(q) = [[A, A Q_q + b], [Q_p^T A + c, (Q_p^T A + c) Q_q + Q_p^T b + d]]

so ``K_ii = E(r)^T K^c E(r)``, ``K_jj = E(r^c)^T K^c E(r^c)`` and
``K_ij = -E(r)^T K^c E(r^c)``.  In 3D ``M Q_q`` has rows ``q x M_a`` and
``Q_p^T M`` has columns ``p x M_b``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import SingularSystemError

__all__ = [
    "BlockPattern",
    "block_pattern",
    "contact_blocks",
    "assemble_blocks",
    "assemble_contact_stiffness",
    "assemble_spring_stiffness",
    "spring_stiffness",
    "apply_dirichlet",
]

#: contacts per chunk of the fast path: the chunk's temporaries (a few dozen
#: arrays of this length) stay in the L2 cache; 4096-16384 measured within 5 %
_CHUNK = {2: 8192, 3: 4096}


@dataclass(frozen=True)
class BlockPattern:
    """Where each contact's blocks go in a BSR matrix over a graph of N nodes.

    Built for pairs ``i < j`` sorted lexicographically (as :class:`Contacts`
    keeps them).  Each block row ``p`` holds, in column order, the blocks of
    the pairs with ``j = p`` (columns ``i < p``), the diagonal, and the pairs
    with ``i = p`` (columns ``j > p``), so no sort of the blocks is needed.

    Attributes
    ----------
    n : int
        Block rows (nodes).
    indptr : ndarray, shape (N + 1,)
    indices : ndarray, shape (N + 2 P,)
        Block column of each stored block.
    upper, lower : ndarray, shape (P,)
        Storage slot of block ``(i, j)`` and of block ``(j, i)`` of each pair.
    diagonal : ndarray, shape (N,)
        Storage slot of block ``(p, p)``.
    """

    n: int
    indptr: np.ndarray
    indices: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    diagonal: np.ndarray

    @property
    def n_blocks(self) -> int:
        return self.indices.shape[0]

    def matrix(self, data: np.ndarray) -> sp.bsr_matrix:
        """A BSR matrix with this pattern and ``data`` of shape (n_blocks, b, b) (not copied)."""
        b = data.shape[1]
        return sp.bsr_matrix((data, self.indices, self.indptr), shape=(self.n * b, self.n * b), copy=False)

    def row_of_block(self) -> np.ndarray:
        """Block row of each stored block, shape (n_blocks,)."""
        return np.repeat(np.arange(self.n), np.diff(self.indptr))


def _spring_rows(v: dict, frame: list, s: int, e: int, d: int, out: np.ndarray, exact: bool = True) -> np.ndarray:
    """K^c of contacts ``s:e`` in the spring form, as (b*b, m) rows (one row per entry).

    With ``exact`` the products of :func:`grainpolar.springs.contact_stiffness` in
    its order (``k_n (n_a n_b) + k_s (s_a s_b) [+ k_t (t_a t_b)]``), so the numbers
    are the same bit for bit.  Without it, equal scalar tangential springs use
    ``k_s I + (k_n - k_s) n n^T`` (and ``g I`` for equal rotation springs): the
    same in exact arithmetic (``n, s, t`` orthonormal), a few ulps apart, 3x fewer
    operations.  ``v``: spring constants (scalars or per-contact arrays);
    ``frame``: the normal and tangents, each (C, d); ``out``: (b*b, >= m) buffer
    whose zero entries stay zero.
    """
    b = 3 if d == 2 else 6
    m = e - s
    w = out[:, :m].reshape(b, b, m)
    groups = [(("kn", "ks"), 0)] if d == 2 else [(("kn", "ks", "kt"), 0), (("gn", "gs", "gt"), 3)]
    scalar = {name: float(v[name]) for names, _ in groups for name in names if np.ndim(v[name]) == 0}
    n_only = None
    for names, off in groups:
        if not exact and all(nm in scalar for nm in names) and all(scalar[nm] == scalar[names[1]] for nm in names[1:]):
            # isotropic in the tangent plane: k_t I + (k_n - k_t) n n^T
            if n_only is None:
                n_only = np.ascontiguousarray(frame[0][s:e].T)
            kt, dk = scalar[names[1]], scalar[names[0]] - scalar[names[1]]
            for a in range(d):
                for c in range(a, d):
                    if dk:
                        val = dk * (n_only[a] * n_only[c])
                        if c == a:
                            val += kt
                    else:
                        val = kt if c == a else 0.0
                    w[off + a, off + c] = val
                    if c != a:
                        w[off + c, off + a] = val
            continue
        vecs = [np.ascontiguousarray(f[s:e].T) for f in frame]  # (d, m) each
        ks = [v[name] if np.ndim(v[name]) == 0 else v[name][s:e] for name in names]
        for a in range(d):
            for c in range(a, d):
                val = ks[0] * (vecs[0][a] * vecs[0][c])
                for k, vec in zip(ks[1:], vecs[1:]):
                    val = val + k * (vec[a] * vec[c])
                w[off + a, off + c] = val
                if c != a:
                    w[off + c, off + a] = val
    if d == 2:
        w[2, 2] = v["gt"] if np.ndim(v["gt"]) == 0 else v["gt"][s:e]
    return out[:, :m]


def _frame(contacts) -> list:
    return [contacts.normal] + [contacts.tangents[:, k] for k in range(contacts.dim - 1)]


def spring_stiffness(contacts, springs) -> np.ndarray:
    """K^c of :func:`grainpolar.springs.contact_stiffness`, bit for bit, 4-5x faster.

    The same products in the same order, entry by entry over chunks of
    contacts that stay in cache, instead of (C, d, d) outer-product temporaries.

    Returns
    -------
    ndarray, shape (C, 3, 3) in 2D or (C, 6, 6) in 3D
    """
    d = contacts.dim
    C = contacts.n
    v = springs.values(C, d, broadcast=False)
    b = 3 if d == 2 else 6
    K = np.empty((C, b, b))
    step = 8192
    buf = np.zeros((b * b, min(step, C)))  # zero blocks stay zero; the rest is overwritten
    frame = _frame(contacts)
    for s in range(0, C, step):
        e = min(s + step, C)
        K[s:e] = _spring_rows(v, frame, s, e, d, buf).T.reshape(e - s, b, b)
    return K


def _by_second(i: np.ndarray, j: np.ndarray, n: int, counts_i: np.ndarray) -> np.ndarray:
    """Pair indices in ``(j, i)`` order for pairs sorted by ``(i, j)``.

    A counting sort (scipy's CSR -> CSC transpose, linear in pairs + nodes),
    stable, so ``i`` stays ascending within equal ``j``.  np.argsort(kind="stable")
    gives the same order but takes 0.6 s for 3e6 pairs of a randomly numbered
    packing (0.07 s here).
    """
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts_i, out=ptr[1:])
    m = sp.csr_matrix((np.arange(i.size, dtype=np.int64), j, ptr), shape=(n, n), copy=False)
    return np.asarray(m.tocsc().data, dtype=np.int64)


def block_pattern(i: np.ndarray, j: np.ndarray, n: int) -> BlockPattern:
    """The BSR pattern of a symmetric matrix coupling pairs ``(i, j)`` of n nodes.

    Parameters
    ----------
    i, j : ndarray of int, shape (P,)
        Pairs with ``i < j``, sorted by ``(i, j)``, without duplicates.
    n : int
        Number of nodes.
    """
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    cnt_up = np.bincount(i, minlength=n)
    cnt_lo = np.bincount(j, minlength=n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(cnt_lo + 1 + cnt_up, out=indptr[1:])
    diagonal = indptr[:-1] + cnt_lo
    first_up = np.cumsum(cnt_up) - cnt_up  # first pair index of each i (pairs sorted by i)
    upper = diagonal[i] + 1 + (np.arange(i.size) - first_up[i])
    lower = np.empty(i.size, dtype=np.int64)
    if i.size:
        order = _by_second(i, j, n, cnt_up)  # (j, i) order: i already ascending within equal j
        first_lo = np.cumsum(cnt_lo) - cnt_lo
        jo = j[order]
        lower[order] = indptr[jo] + (np.arange(i.size) - first_lo[jo])
    idx_type = np.int32 if indptr[-1] < 2**31 - 1 else np.int64
    indices = np.empty(indptr[-1], dtype=idx_type)
    indices[upper] = j
    indices[lower] = i
    indices[diagonal] = np.arange(n)
    return BlockPattern(
        n=n,
        indptr=indptr.astype(idx_type),
        indices=indices,
        upper=upper,
        lower=lower,
        diagonal=diagonal,
    )


def contact_blocks(Bi: np.ndarray, Bj: np.ndarray, Kc: np.ndarray):
    """Per-contact stiffness blocks ``K_ab = B_a^T K^c B_b``.

    Parameters
    ----------
    Bi, Bj : ndarray, shape (C, m, b)
        Contact operators (``D = Bi U_i + Bj U_j``).
    Kc : ndarray, shape (C, m, m)
        Generalized contact stiffness.

    Returns
    -------
    Kii, Kij, Kjj : ndarray, shape (C, b, b)
        ``Kji = Kij^T``.
    """
    KBi = np.matmul(Kc, Bi)
    KBj = np.matmul(Kc, Bj)
    BiT = np.swapaxes(Bi, 1, 2)
    return np.matmul(BiT, KBi), np.matmul(BiT, KBj), np.matmul(np.swapaxes(Bj, 1, 2), KBj)


def _sum_by_key(diag: np.ndarray, keys: np.ndarray, vals: np.ndarray, expand: np.ndarray | None = None) -> None:
    """``diag[k] += sum of the columns of vals (r, m) with key k``, summed in column order.

    One np.bincount per row of ``vals`` over the keys' range (or over the
    distinct keys when the range is much wider than the chunk); 1.6x faster
    here than a sparse incidence product and 2x faster than np.add.reduceat,
    and the keys need not be sorted.  With ``expand``, column ``q`` of ``diag``
    takes the sum of row ``expand[q]`` (symmetric blocks: each distinct entry
    summed once, written to both of its places).
    """
    m = keys.shape[0]
    k0 = int(keys.min())
    L = int(keys.max()) - k0 + 1
    if L <= 2 * m + 1024:
        kk = keys - k0
        rows = slice(k0, k0 + L)
    else:  # a wide spread of keys (random numbering of a large packing)
        rows, kk = np.unique(keys, return_inverse=True)
        L = rows.size
    sums = [np.bincount(kk, weights=v, minlength=L) for v in vals]
    acc = np.empty((L, diag.shape[1]))
    for q in range(diag.shape[1]):
        acc[:, q] = sums[q if expand is None else expand[q]]
    diag[rows] += acc


def assemble_blocks(pattern: BlockPattern, i, j, Kii, Kij, Kjj, out: np.ndarray | None = None) -> np.ndarray:
    """Fill BSR block data from per-pair blocks; diagonal blocks are summed.

    Returns
    -------
    ndarray, shape (n_blocks, b, b)
    """
    C, b, _ = Kij.shape
    if out is None:
        out = np.empty((pattern.n_blocks, b, b))
    out[pattern.upper] = Kij
    out[pattern.lower] = np.swapaxes(Kij, 1, 2)
    diag = np.zeros((pattern.n, b * b))
    if C:
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        _sum_by_key(diag, i, Kii.reshape(C, b * b).T)
        _sum_by_key(diag, j, Kjj.reshape(C, b * b).T)
    out.reshape(pattern.n_blocks, b * b)[pattern.diagonal] = diag
    return out


# ------------------------------------------------------------ closed form
class _Work2D:
    """Per-chunk buffers of the 2D kernel, allocated once per assembly and reused.

    Blocks are built as (9, m) arrays, one row per entry, so that every store
    is contiguous (a strided store into (m, 9) costs 2-3x more here).
    """

    def __init__(self, m: int):
        self.q = np.empty((4, m))  # Q_r, Q_rc
        self.t = np.empty((10, m))
        self.s = np.empty(m)
        self.ii = np.empty((9, m))
        self.ij = np.empty((9, m))
        self.jj = np.empty((9, m))


def _lin(out, a, x, b, y, c, s):
    """``out = a x + b y + c`` (contiguous 1-D arrays; s is scratch)."""
    np.multiply(a, x, out=out)
    np.multiply(b, y, out=s)
    out += s
    out += c


def _blocks_2d(w: _Work2D, K: np.ndarray, ri: np.ndarray, rj: np.ndarray, m: int, symmetric: bool = False):
    """Closed-form 2D blocks of a chunk of m contacts: K_ii, K_ij, K_jj as (9, m) views of w.

    K : (9, m) entries of K^c row by row; ri, rj : (2, m) contact vectors r, r^c.
    ``symmetric``: K^c is symmetric, so ``Q^T A + c = (A Q + b)^T``.
    """
    A00, A01, b0, A10, A11, b1, c0, c1, d = K
    qi0, qi1, qj0, qj1 = (x[:m] for x in w.q)
    np.negative(ri[1], out=qi0)  # Q_p = (-p2, p1): the rotation column of E(p)
    qi1[:] = ri[0]
    np.negative(rj[1], out=qj0)
    qj1[:] = rj[0]
    s = w.s[:m]
    lj0, lj1, bi, bj = (x[:m] for x in w.t[:4])
    ii, ij, jj = w.ii[:, :m], w.ij[:, :m], w.jj[:, :m]
    ii[0], ii[1], ii[3], ii[4] = A00, A01, A10, A11
    _lin(ii[2], A00, qi0, A01, qi1, b0, s)  # A Q + b
    _lin(ii[5], A10, qi0, A11, qi1, b1, s)
    jj[0], jj[1], jj[3], jj[4] = A00, A01, A10, A11
    _lin(jj[2], A00, qj0, A01, qj1, b0, s)
    _lin(jj[5], A10, qj0, A11, qj1, b1, s)
    if symmetric:
        ii[6], ii[7], jj[6], jj[7] = ii[2], ii[5], jj[2], jj[5]
    else:
        _lin(ii[6], qi0, A00, qi1, A10, c0, s)  # Q^T A + c
        _lin(ii[7], qi0, A01, qi1, A11, c1, s)
        _lin(jj[6], qj0, A00, qj1, A10, c0, s)
        _lin(jj[7], qj0, A01, qj1, A11, c1, s)
    _lin(bi, qi0, b0, qi1, b1, d, s)  # Q^T b + d
    _lin(bj, qj0, b0, qj1, b1, d, s)
    # corners (Q_p^T A + c) Q_q + Q_p^T b + d
    _lin(ii[8], ii[6], qi0, ii[7], qi1, bi, s)
    _lin(jj[8], jj[6], qj0, jj[7], qj1, bj, s)
    _lin(ij[8], ii[6], qj0, ii[7], qj1, bi, s)
    np.negative(jj[:6], out=ij[:6])
    np.negative(ii[6:8], out=ij[6:8])
    np.negative(ij[8], out=ij[8])
    return ii, ij, jj


def _rowcross(q: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``M Q_q`` for q (3, m), M (3, 3, m): row a is ``q x M[a, :]``."""
    out = np.empty_like(M)
    out[:, 0] = q[1] * M[:, 2] - q[2] * M[:, 1]
    out[:, 1] = q[2] * M[:, 0] - q[0] * M[:, 2]
    out[:, 2] = q[0] * M[:, 1] - q[1] * M[:, 0]
    return out


def _colcross(p: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``Q_p^T M`` for p (3, m), M (3, 3, m): column b is ``p x M[:, b]``."""
    out = np.empty_like(M)
    out[0] = p[1] * M[2] - p[2] * M[1]
    out[1] = p[2] * M[0] - p[0] * M[2]
    out[2] = p[0] * M[1] - p[1] * M[0]
    return out


def _blocks_3d(K: np.ndarray, ri: np.ndarray, rj: np.ndarray, coupled: bool, symmetric: bool = False):
    """Closed-form 3D blocks of a chunk: K_ii, K_ij, K_jj as (36, m) arrays.

    K : (6, 6, m) K^c; ri, rj : (3, m).  ``coupled=False`` when the
    displacement-rotation blocks of K^c are zero (the spring form), which
    skips their terms; ``symmetric``: K^c is symmetric, so ``Q^T A + c = (A Q + b)^T``.
    """
    A, B, C, D = K[:3, :3], K[:3, 3:], K[3:, :3], K[3:, 3:]
    m = K.shape[2]
    Kii = np.empty((6, 6, m))
    Kij = np.empty((6, 6, m))
    Kjj = np.empty((6, 6, m))
    Ui, Li = Kii[:3, 3:], Kii[3:, :3]
    Uj, Lj = Kjj[:3, 3:], Kjj[3:, :3]
    Ui[:] = _rowcross(ri, A)
    Uj[:] = _rowcross(rj, A)
    if coupled:
        Ui += B
        Uj += B
    if symmetric:
        Li[:] = Ui.transpose(1, 0, 2)
        Lj[:] = Uj.transpose(1, 0, 2)
    else:
        Li[:] = _colcross(ri, A)
        Lj[:] = _colcross(rj, A)
        if coupled:
            Li += C
            Lj += C
    if coupled:
        Bi = _colcross(ri, B)
        Bi += D
        Bj = _colcross(rj, B)
        Bj += D
    else:
        Bi = Bj = D
    Kii[:3, :3] = A
    np.add(_rowcross(ri, Li), Bi, out=Kii[3:, 3:])
    Kjj[:3, :3] = A
    np.add(_rowcross(rj, Lj), Bj, out=Kjj[3:, 3:])
    np.negative(Kjj[:3], out=Kij[:3])
    np.negative(Li, out=Kij[3:, :3])
    np.add(_rowcross(rj, Li), Bi, out=Kij[3:, 3:])
    np.negative(Kij[3:, 3:], out=Kij[3:, 3:])
    return Kii.reshape(36, m), Kij.reshape(36, m), Kjj.reshape(36, m)


def assemble_contact_stiffness(
    pattern: BlockPattern,
    i: np.ndarray,
    j: np.ndarray,
    Kc: np.ndarray,
    arm_i: np.ndarray,
    arm_j: np.ndarray,
    out: np.ndarray | None = None,
    coupled: bool | None = None,
    symmetric: bool | None = None,
) -> np.ndarray:
    """BSR block data of ``K = sum_c B_c^T K^c B_c`` for the contact operators of
    :func:`grainpolar.kinematics.contact_operator`, in closed form.

    Equal (to rounding) to ``assemble_blocks(pattern, i, j, *contact_blocks(*contact_operator(c), Kc))``
    without its (C, b, b) temporaries: chunks of contacts are transformed in
    cache (reused buffers) and written straight into the block slots; the
    diagonal blocks are summed over sorted runs of ``i`` (and of ``j``
    within the chunk).  Extra memory: one (N, b*b) diagonal buffer plus
    per-chunk temporaries.

    Parameters
    ----------
    pattern : BlockPattern
        From :func:`block_pattern` for the same ``i, j``.
    i, j : ndarray of int, shape (C,)
        Contact particle rows, ``i < j``, sorted by ``(i, j)``.
    Kc : ndarray, shape (C, 3, 3) or (C, 6, 6)
        Generalized contact stiffness (any matrix, not only the spring form;
        as in :func:`assemble_blocks`, block ``(j, i)`` is stored as ``K_ij^T``).
    arm_i, arm_j : ndarray, shape (C, d)
        Contact vectors ``r`` and ``r^c``.
    out : ndarray, shape (n_blocks, b, b), optional
        Reused storage.
    coupled : bool, optional
        Whether K^c couples displacements and rotations (nonzero off-diagonal
        d x d blocks).  Found from Kc when not given; False (the spring form
        of :func:`grainpolar.springs.contact_stiffness`) skips those terms.
    symmetric : bool, optional
        Whether every K^c is symmetric (found from Kc when not given).  True
        (the spring form) skips the transposed terms and sums only the
        distinct entries of the diagonal blocks (6 of 9, 21 of 36).

    Returns
    -------
    ndarray, shape (n_blocks, b, b)
    """
    C, b, _ = Kc.shape
    d = b // 2 if b == 6 else 2
    if C:
        if coupled is None:
            coupled = bool(Kc[:, :d, d:].any() or Kc[:, d:, :d].any())
        if symmetric is None:
            symmetric = bool(np.array_equal(Kc, np.swapaxes(Kc, 1, 2)))
    Kflat = Kc.reshape(C, b * b)
    return _assemble(pattern, i, j, lambda s, e: Kflat[s:e].T.copy(), b, arm_i, arm_j, out, coupled, symmetric)


def assemble_spring_stiffness(pattern: BlockPattern, contacts, springs, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`assemble_contact_stiffness` for the spring form, with K^c made chunk by chunk.

    The same numbers as ``assemble_contact_stiffness(pattern, i, j,
    spring_stiffness(contacts, springs), arm_i, arm_j)`` (bit for bit with
    per-contact springs, to a few ulps with equal scalar tangential springs,
    whose K^c is formed as ``k_s I + (k_n - k_s) n n^T``), without the (C, b, b)
    array of K^c: each chunk's K^c is built in cache from the contact frames
    and the spring constants (scalars are not spread per contact).  From
    ``_COMPILED_ROWS`` nodes on, :func:`grainpolar._assembly_kernels.spring_blocks`
    makes the same blocks (to rounding) block row by block row on every core.

    Parameters
    ----------
    pattern : BlockPattern
    contacts : Contacts
        Sorted by ``(i, j)``.
    springs : Springs
    out : ndarray, shape (n_blocks, b, b), optional
    """
    if pattern.n >= _COMPILED_ROWS and contacts.n:  # compiled, row by row on every core (2D 1e6: 0.5 -> 0.17 s)
        from ._assembly_kernels import spring_blocks

        return spring_blocks(pattern, contacts, springs, out)
    d = contacts.dim
    b = 3 if d == 2 else 6
    v = springs.values(contacts.n, d, broadcast=False)
    frame = _frame(contacts)
    buf = np.zeros((b * b, _CHUNK[d]))
    return _assemble(pattern, contacts.i, contacts.j, lambda s, e: _spring_rows(v, frame, s, e, d, buf, exact=False),
                     b, contacts.arm_i, contacts.arm_j, out, False, True)


def _assemble(pattern, i, j, chunk_K, b, arm_i, arm_j, out, coupled, symmetric) -> np.ndarray:
    """The chunk loop: ``chunk_K(s, e)`` gives K^c of contacts s:e as (b*b, m) rows."""
    C = i.shape[0]
    bb = b * b
    if out is None:
        out = np.empty((pattern.n_blocks, b, b))
    flat = out.reshape(pattern.n_blocks, bb)
    if C:
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        if np.any(i[1:] < i[:-1]):
            msg = "assemble_contact_stiffness: contacts must be sorted by (i, j)"
            raise ValueError(msg)
        # diagonal sums over the distinct entries only when the blocks are symmetric
        pq = np.arange(bb).reshape(b, b)
        distinct = pq[np.triu_indices(b)] if symmetric else pq.ravel()
        expand = np.searchsorted(distinct, np.minimum(pq, pq.T).ravel()) if symmetric else None
        # the distinct sums go to all their places in the chunk in 2D (the final write is a
        # plain row copy); in 3D (21 of 36) once at the end, cheaper than 36 columns a chunk
        late = b == 6 and symmetric
        diag = np.zeros((pattern.n, distinct.size if late else bb))
        step = _CHUNK[2 if b == 3 else 3]
        work = _Work2D(step) if b == 3 else None
        transpose = np.arange(bb).reshape(b, b).T.ravel()  # entry (p, q) -> (q, p)
        lower_rows = np.empty((bb, step)) if b == 6 else None
        for s in range(0, C, step):
            e = min(s + step, C)
            m = e - s
            K = chunk_K(s, e)
            ri = arm_i[s:e].T.copy()
            rj = arm_j[s:e].T.copy()
            if b == 3:
                Kii, Kij, Kjj = _blocks_2d(work, K, ri, rj, m, symmetric)
            else:
                Kii, Kij, Kjj = _blocks_3d(K.reshape(6, 6, m), ri, rj, coupled, symmetric)
            flat[pattern.upper[s:e]] = Kij.T
            # block (j, i) = K_ij^T: in 2D from the 9 rows permuted; in 3D its 36 rows copied
            # block-transposed into a reused buffer first (per chunk of 4096: 0.34 ms against
            # 0.51 ms permuted and 0.68 ms from a transposed view)
            if b == 3:
                flat[pattern.lower[s:e]] = Kij[transpose].T
            else:
                rows = lower_rows[:, :m]
                np.copyto(rows.reshape(b, b, m), Kij.reshape(b, b, m).transpose(1, 0, 2))
                flat[pattern.lower[s:e]] = rows.T
            now = None if late else expand
            _sum_by_key(diag, i[s:e], Kii[distinct] if symmetric else Kii, now)
            _sum_by_key(diag, j[s:e], Kjj[distinct] if symmetric else Kjj, now)
        flat[pattern.diagonal] = diag[:, expand] if late else diag
    else:
        flat[pattern.diagonal] = 0.0
    return out


def apply_dirichlet(K: sp.bsr_matrix, pattern: BlockPattern, f: np.ndarray, constrained: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Prescribe DOFs of a BSR system in place; returns the right-hand side.

    Rows and columns of prescribed DOFs are zeroed, their diagonal kept, and
    ``rhs = f - K u_c`` on the free DOFs, ``rhs = diag * u_c`` on the
    prescribed ones, so the solution holds the prescribed values.  This keeps
    the block structure (good for AMG) and the symmetry, and needs no copy of
    the matrix.

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix, shape (n b, n b)
        With the pattern ``pattern`` (diagonal blocks stored).
    pattern : BlockPattern
    f : ndarray, shape (n b,)
    constrained : ndarray of bool, shape (n b,)
    values : ndarray, shape (n b,)
        Prescribed values (read where ``constrained``).

    Returns
    -------
    ndarray, shape (n b,)

    Raises
    ------
    SingularSystemError
        A prescribed DOF without stiffness.
    """
    ndof = K.blocksize[0]
    uc = np.where(constrained, values, 0.0)
    rhs = f - K @ uc if uc.any() else np.array(f, dtype=float)  # K @ 0 = 0: skip the product
    cm = constrained.reshape(-1, ndof)
    if not cm.any():
        return rhs
    t_rows = np.flatnonzero(cm.any(axis=1))
    slots = pattern.diagonal[t_rows]
    dd = K.data[slots]  # the diagonal blocks of the touched rows only
    p, k = np.nonzero(cm[t_rows])  # in the order of the flat mask ``constrained``
    diag_vals = dd[p, k, k]
    if np.any(diag_vals <= 0):
        raise SingularSystemError("a supported DOF has no stiffness")
    if cm.shape[0] >= _COMPILED_ROWS:
        from .block_sparse import zero_prescribed

        zero_prescribed(K, cm)
    else:
        _zero_prescribed(K, cm)
    dd = K.data[slots]
    dd[p, k, k] = diag_vals
    K.data[slots] = dd
    rhs[constrained] = diag_vals * uc[constrained]
    return rhs


#: Block rows from which :func:`assemble_spring_stiffness` and :func:`apply_dirichlet` use
#: compiled kernels (:mod:`grainpolar._assembly_kernels`, 2D 1e6 disks 0.5 -> 0.17 s warm;
#: :func:`grainpolar.block_sparse.zero_prescribed`, 0.23 -> 0.05 s); below, numpy, and a
#: small case does not load numba (0.5 s).
_COMPILED_ROWS = 20000


def _zero_prescribed(K: sp.bsr_matrix, cm: np.ndarray) -> None:
    """Zero the rows and columns of the prescribed unknowns ``cm`` (n, b) in place, with numpy."""
    touched = cm.any(axis=1)
    # the blocks in touched rows (contiguous ranges) or touched columns, without a
    # row index for every stored block (np.repeat over all blocks: 0.3 s at 1e6 disks)
    ptr, cols = K.indptr, K.indices
    t_rows = np.flatnonzero(touched)
    lengths = ptr[t_rows + 1] - ptr[t_rows]
    starts = np.repeat(ptr[t_rows] - np.cumsum(lengths) + lengths, lengths)
    in_rows = starts + np.arange(starts.size)
    hit = np.union1d(in_rows, np.flatnonzero(touched[cols]))
    rows_hit = np.searchsorted(ptr, hit, side="right") - 1
    blk = K.data[hit]
    blk[cm[rows_hit]] = 0.0  # rows
    blk.transpose(0, 2, 1)[cm[cols[hit]]] = 0.0  # columns
    K.data[hit] = blk
