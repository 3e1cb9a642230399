"""Grouping rows by an integer key in linear time (a counting sort).

Used wherever per-particle or per-contact rows are summed by element or by
particle with dense matrix products instead of scattered adds.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["group_order", "add_by_key", "padded_groups", "segment_products"]

_CHUNK_ROWS = 2**14  # rows per chunk of add_by_key: its temporaries stay in cache
_CHUNK_BYTES = 8 * 2**20  # one chunk's padded work arrays: reused by the allocator, near the cache


def group_order(keys: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """Stable order that groups ``keys``, and the size of each group.

    A counting sort (scipy's CSR -> CSC transpose): linear in rows + keys.
    ``np.argsort(kind="stable")`` of int64 keys takes 5x longer for 1e6 rows.

    Parameters
    ----------
    keys : ndarray of int, shape (P,)
        Values in ``[0, n_keys)``.
    n_keys : int

    Returns
    -------
    order : ndarray of int64, shape (P,)
        Row indices, key by key, rows of one key in their original order.
    counts : ndarray of int64, shape (n_keys,)
    """
    P = keys.size
    m = sp.csr_matrix((np.arange(P, dtype=np.int64), keys, np.arange(P + 1)), shape=(P, n_keys), copy=False)
    t = m.tocsc()
    return np.asarray(t.data, dtype=np.int64), np.diff(t.indptr).astype(np.int64)


def add_by_key(out: np.ndarray, keys: np.ndarray, values) -> None:
    """``out[keys[k], col] += value_col(k)`` for per-row values computed chunk by chunk.

    Rows are taken in chunks grouped by key, so each chunk touches a
    contiguous range of ``out`` and its weighted ``bincount`` sums are short and
    stay in cache; the values are computed inside the chunk, so no
    temporaries as long as ``keys`` exist (fresh memory is slow to touch).
    Keys that come sorted (the ``i`` side of contacts) are read in slices,
    without gathers.

    Parameters
    ----------
    out : ndarray, shape (n, K)
        Accumulated in place.
    keys : ndarray of int, shape (P,)
        Values in ``[0, n)``.
    values : callable
        ``values(rows)`` with ``rows`` a slice or an index array into the
        ``P`` rows; returns (or yields) ``K`` arrays of the chunk's length (or
        scalars), column by column.
    """
    n = out.shape[0]
    if keys.size == 0:
        return
    order = None if np.all(keys[1:] >= keys[:-1]) else group_order(keys, n)[0]
    for s0 in range(0, keys.size, _CHUNK_ROWS):
        rows = slice(s0, s0 + _CHUNK_ROWS) if order is None else order[s0 : s0 + _CHUNK_ROWS]
        p = keys[rows]
        lo, hi = int(p[0]), int(p[-1]) + 1
        loc = p - lo
        target = out[lo:hi]
        for col, w in enumerate(values(rows)):
            if np.ndim(w) == 0:
                w = np.full(loc.size, float(w))
            target[:, col] += np.bincount(loc, weights=w, minlength=hi - lo)


def padded_groups(keys: np.ndarray, n_keys: int, row_bytes: int, chunk_bytes: int = _CHUNK_BYTES):
    """Rows grouped by key and padded to the largest group, a range of keys at a time.

    Yields ``(k0, k1, src, pad)``: for keys ``k0 .. k1 - 1`` the row of each padded
    slot, ``src`` of shape ``(k1 - k0, n_max)``, and ``pad`` (True where the slot
    lies past its group: ``src`` repeats a row of the group there, to be zeroed).
    The ranges are sized so that a chunk's padded rows take about ``chunk_bytes``:
    small enough for the allocator to reuse (fresh memory is slow to touch).

    Parameters
    ----------
    keys : ndarray of int, shape (P,)
    n_keys : int
    row_bytes : int
        Bytes of the padded work per row, to size the chunks.
    """
    order, counts = group_order(keys, n_keys)
    if keys.size == 0:
        return
    first = np.cumsum(counts) - counts
    n_max = int(counts.max())
    slot = np.arange(n_max)
    chunk = max(1, chunk_bytes // (n_max * row_bytes))
    for k0 in range(0, n_keys, chunk):
        k1 = min(k0 + chunk, n_keys)
        pad = slot >= counts[k0:k1, None]
        # (a padded slot repeats a row of the packing; min() keeps trailing empty groups in range)
        src = order[np.minimum(np.where(pad, first[k0:k1, None], first[k0:k1, None] + slot), keys.size - 1)]
        yield k0, k1, src, pad


def segment_products(keys: np.ndarray, a: np.ndarray, b: np.ndarray, n_keys: int) -> np.ndarray:
    """Sums ``out[e] = sum_{k: keys[k] = e} a[k]^T b[k]`` of small matrix products.

    Rows are grouped by key and zero-padded to the largest group, so that each
    group's sum is one matrix product with a long inner dimension (BLAS) rather
    than a stack of tiny products or scattered adds.

    Parameters
    ----------
    keys : ndarray of int, shape (P,)
    a : ndarray, shape (P, r, m)
    b : ndarray, shape (P, r, n)
    n_keys : int

    Returns
    -------
    ndarray, shape (n_keys, m, n)
    """
    P, r, m = a.shape
    n = b.shape[2]
    out = np.zeros((n_keys, m, n))
    a2, b2 = a.reshape(P, r * m), b.reshape(P, r * n)
    for k0, k1, src, pad in padded_groups(keys, n_keys, 8 * r * (m + n)):
        ce, n_max = src.shape
        ap = np.take(a2, src.ravel(), axis=0).reshape(ce, n_max, r * m)
        ap[pad] = 0.0  # a zero row in one factor is enough
        bp = np.take(b2, src.ravel(), axis=0).reshape(ce, n_max * r, n)
        out[k0:k1] = np.matmul(np.swapaxes(ap.reshape(ce, n_max * r, m), 1, 2), bp)
    return out
