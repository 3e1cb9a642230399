"""Compiled assembly of the spring stiffness into BSR blocks, block row by block row, on every core.

The numpy closed form of :func:`grainpolar.assembly.assemble_spring_stiffness`
scatters each chunk's blocks into the matrix (fancy-indexed stores into
memory touched for the first time) and sums the diagonal blocks with
``bincount``: 1.2 s at 2D 1e6 disks, 10 s at 3D 1e6 spheres.  Here each
block row is made whole by one thread: for every stored block of row ``p``
the contact it belongs to is looked up (``slot_contact``), its K^c is formed
from the contact frame and the springs, and

* the off-diagonal block is ``K_ij = -E(r)^T K^c E(r^c)`` (row ``i``) or
  its transpose (row ``j``: the same numbers, so the matrix is exactly
  symmetric),
* the diagonal block gains ``E(a)^T K^c E(a)``, ``a`` the contact vector of
  ``p``'s side (``r`` in row ``i``, ``r^c`` in row ``j``).

Each contact is thus formed twice, once per row, and the rows are written
in order, without races and without a diagonal buffer.  The same numbers as
the numpy path to rounding (the products are grouped differently).
Imported only where used (numba).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["slot_contacts", "spring_blocks"]


def slot_contacts(pattern, n_contacts: int) -> np.ndarray:
    """For each stored block: its contact ``c`` (row ``i``), ``-2 - c`` (row ``j``) or -1 (diagonal)."""
    index = np.int32 if n_contacts < 2**31 - 2 else np.int64
    sc = np.full(pattern.n_blocks, -1, dtype=index)
    c = np.arange(n_contacts, dtype=index)
    sc[pattern.upper] = c
    sc[pattern.lower] = -2 - c
    return sc


@njit(inline="always")
def _q(p, Q, d):
    """``Q_p`` of ``E(p) = [[I, Q_p], [0, I]]``: ``w x p`` as a product, 2D (2, 1), 3D ``-[p]x`` (3, 3)."""
    if d == 2:
        Q[0, 0] = -p[1]
        Q[1, 0] = p[0]
    else:
        Q[0, 0] = 0.0
        Q[0, 1] = p[2]
        Q[0, 2] = -p[1]
        Q[1, 0] = -p[2]
        Q[1, 1] = 0.0
        Q[1, 2] = p[0]
        Q[2, 0] = p[1]
        Q[2, 1] = -p[0]
        Q[2, 2] = 0.0


@njit(inline="always")
def _put(out, k, x, y, v, add, transpose):
    if transpose:
        x, y = y, x
    out[k, x, y] = out[k, x, y] + v if add else v


@njit(inline="always")
def _transformed(A, D, Qa, Qq, out, k, sign, add, transpose, d, r):
    """``out[k] (+)= sign * E(a)^T K^c E(q)`` (its transpose with ``transpose``), ``K^c = [[A, 0], [0, D]]``."""
    for x in range(d):
        for y in range(d):
            _put(out, k, x, y, sign * A[x, y], add, transpose)
        for y in range(r):  # A Q_q
            s = 0.0
            for z in range(d):
                s += A[x, z] * Qq[z, y]
            _put(out, k, x, d + y, sign * s, add, transpose)
    for x in range(r):
        for y in range(d):  # Q_a^T A
            s = 0.0
            for z in range(d):
                s += Qa[z, x] * A[z, y]
            _put(out, k, d + x, y, sign * s, add, transpose)
        for y in range(r):  # Q_a^T A Q_q + D
            s = D[x, y]
            for z in range(d):
                t = 0.0
                for w in range(d):
                    t += A[z, w] * Qq[w, y]
                s += Qa[z, x] * t
            _put(out, k, d + x, d + y, sign * s, add, transpose)


@njit(inline="always")
def _fr(normal, tangents, f, c, x):
    """Component x of frame vector f (0: the normal, 1, 2: the tangents) of contact c."""
    return normal[c, x] if f == 0 else tangents[c, f - 1, x]


@njit(inline="always")
def _rows(indptr, sc, normal, tangents, arm_i, arm_j, springs, out, lo, hi, d, r):
    A = np.empty((d, d))
    D = np.zeros((r, r))
    Qa = np.empty((d, r))
    Qo = np.empty((d, r))
    per = springs.shape[1] > 1  # one value per contact, or one for all
    for p in range(lo, hi):
        diag = -1
        for k in range(indptr[p], indptr[p + 1]):
            if sc[k] == -1:
                diag = k
                break
        if diag >= 0:
            for x in range(d + r):
                for y in range(d + r):
                    out[diag, x, y] = 0.0
        for k in range(indptr[p], indptr[p + 1]):
            e = sc[k]
            if e == -1:
                continue
            c = e if e >= 0 else -2 - e
            w = c if per else 0
            # K^c: A = k_n n n^T + k_s s s^T (+ k_t t t^T); D = g_t (2D) or g_n n n^T + g_s s s^T + g_t t t^T
            for x in range(d):
                for y in range(d):
                    s = 0.0
                    for f in range(d):
                        s += springs[f, w] * (_fr(normal, tangents, f, c, x) * _fr(normal, tangents, f, c, y))
                    A[x, y] = s
            if d == 2:
                D[0, 0] = springs[2, w]
            else:
                for x in range(3):
                    for y in range(3):
                        s = 0.0
                        for f in range(3):
                            s += springs[3 + f, w] * (_fr(normal, tangents, f, c, x) * _fr(normal, tangents, f, c, y))
                        D[x, y] = s
            # K_ij = -E(r)^T K^c E(r^c) from both rows (row j stores its transpose: the matrix is exactly
            # symmetric); the diagonal gains E(a)^T K^c E(a) with a the row's own contact vector
            _q(arm_i[c], Qa, d)
            _q(arm_j[c], Qo, d)
            _transformed(A, D, Qa, Qo, out, k, -1.0, False, e < 0, d, r)
            if diag >= 0:
                if e >= 0:
                    _transformed(A, D, Qa, Qa, out, diag, 1.0, True, False, d, r)
                else:
                    _transformed(A, D, Qo, Qo, out, diag, 1.0, True, False, d, r)
        if diag >= 0:  # the upper triangle's sums mirrored: exactly symmetric (the rotation block's
            for x in range(d + r):  # two triangles are summed in different orders)
                for y in range(x + 1, d + r):
                    out[diag, y, x] = out[diag, x, y]


@njit(parallel=True, cache=True, nogil=True)
def _spring_blocks(indptr, sc, normal, tangents, arm_i, arm_j, springs, out, bounds):
    d = normal.shape[1]
    for t in prange(bounds.size - 1):
        if d == 2:
            _rows(indptr, sc, normal, tangents, arm_i, arm_j, springs, out, bounds[t], bounds[t + 1], 2, 1)
        else:
            _rows(indptr, sc, normal, tangents, arm_i, arm_j, springs, out, bounds[t], bounds[t + 1], 3, 3)


def spring_blocks(pattern, contacts, springs, out: np.ndarray | None = None) -> np.ndarray:
    """BSR block data of the spring stiffness ``sum_c B_c^T K^c B_c``, shape (n_blocks, b, b).

    Parameters
    ----------
    pattern : grainpolar.assembly.BlockPattern
        Of ``contacts.i, contacts.j``.
    contacts : Contacts
        Sorted by ``(i, j)``.
    springs : Springs
    out : ndarray, shape (n_blocks, b, b), optional
    """
    from .block_sparse import _chunk_count, chunk_bounds

    d = contacts.dim
    b = 3 if d == 2 else 6
    names = ("kn", "ks", "gt") if d == 2 else ("kn", "ks", "kt", "gn", "gs", "gt")
    v = springs.values(contacts.n, d, broadcast=False)
    C = contacts.n
    width = C if any(np.ndim(v[k]) for k in names) else 1  # one column, or one per contact
    table = np.empty((len(names), width))
    for q, k in enumerate(names):
        table[q] = v[k]  # a scalar fills its row
    if out is None:
        out = np.empty((pattern.n_blocks, b, b))
    indptr = np.ascontiguousarray(pattern.indptr, dtype=np.int64)
    bounds = chunk_bounds(indptr, _chunk_count(pattern.n, None))  # the block kernels' rule: one chunk a thread
    f = [np.ascontiguousarray(a, dtype=float) for a in (contacts.normal, contacts.tangents, contacts.arm_i, contacts.arm_j)]
    _spring_blocks(indptr, slot_contacts(pattern, C), *f, table, out, bounds)
    return out
