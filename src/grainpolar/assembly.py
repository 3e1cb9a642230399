"""Block-sparse assembly of the contact stiffness: the pattern once, the values in one pass."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["BlockPattern", "block_pattern", "contact_blocks", "assemble_blocks"]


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
        """A BSR matrix with this pattern and ``data`` of shape (n_blocks, b, b)."""
        b = data.shape[1]
        return sp.bsr_matrix((data, self.indices, self.indptr), shape=(self.n * b, self.n * b))

    def row_of_block(self) -> np.ndarray:
        """Block row of each stored block, shape (n_blocks,)."""
        return np.repeat(np.arange(self.n), np.diff(self.indptr))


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
    order = np.argsort(j, kind="stable")  # (j, i) order: i already ascending within equal j
    rank = np.empty(i.size, dtype=np.int64)
    first_lo = np.cumsum(cnt_lo) - cnt_lo
    rank[order] = np.arange(i.size) - first_lo[j[order]]
    lower = indptr[j] + rank
    indices = np.empty(indptr[-1], dtype=np.int64)
    indices[upper] = j
    indices[lower] = i
    indices[diagonal] = np.arange(n)
    idx_type = np.int32 if indptr[-1] < 2**31 - 1 else np.int64
    return BlockPattern(
        n=n,
        indptr=indptr.astype(idx_type),
        indices=indices.astype(idx_type),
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
    ii, jj = Kii.reshape(C, b * b), Kjj.reshape(C, b * b)
    for k in range(b * b):
        diag[:, k] = np.bincount(i, weights=ii[:, k], minlength=pattern.n) + np.bincount(
            j, weights=jj[:, k], minlength=pattern.n
        )
    out[pattern.diagonal] = diag.reshape(pattern.n, b, b)
    return out
