"""The one hot loop of coarse-graining: kernel-weighted sums of point or segment quantities at grid nodes.

``deposit`` computes, at every node ``x`` of a :class:`~grainpolar.coarse.grid.Grid`,

* points:   ``F(x) = sum_p W_p phi(x - X_p)``;
* segments: ``F(x) = sum_p W_p int_0^1 phi(x - X_p - s L_p) ds``, the
  integral along the segment from ``X_p`` to ``X_p + L_p`` (the branch-vector
  line integral of the contact stress, Goldhirsch 2010, Weinhart et al.
  2012) by ``nq``-point Gauss-Legendre quadrature.  By default over the whole
  segment: a sum of ``nq`` kernels whose weights add up to 1, so the field
  integrates over space to ``sum_p W_p`` **exactly** for any ``nq`` (where
  the cutoff crosses the segment the value at a node is off by up to 2e-3 of
  the largest at ``nq = 4``).  With ``clip=True`` over the part of the
  segment inside the kernel's support (found per node and segment from the
  roots of ``|x - X_p - s L_p| = c``): the Gaussian is smooth there, and
  Lucy's polynomial (odd powers of ``r``) on each side of the segment's point
  nearest the node, where the interval is split: 4 points (on each piece)
  give the integral to about 1e-5 of its largest value, 12 points to 1e-8
  (over the whole segment, across the cutoff: 2e-3 and 5e-4), but its
  integral over space is then only as exact as the quadrature (4.5e-3 at
  ``nq = 2``, 7e-5 at 3, 5e-6 at 6, measured on 40 spheres);

and, for points, the first and second moments ``sum_p W_p phi dX_k`` and
``sum_p W_p phi dX_k dX_l`` with ``dX = X_p - x`` (the local linear fits of
:mod:`grainpolar.coarse.fields`).

How: each point (or segment midpoint) lies in one cell; the nodes its kernel
can reach form a fixed stencil of ``prod(2 K_k + 1)`` index offsets,
``K_k = ceil((c + |L_k|/2) / h_k + 1/2)``.  For a chunk of points the kernel
is evaluated on the whole (points x stencil) block at once (one numpy pass per
axis and quadrature point: loops over small local indices only), the entries
outside the grid or beyond the cutoff dropped, and the block summed into the
nodes as one sparse (nodes x points) matrix times the (points x q) weights.
Memory is bounded by the chunk: about ``chunk_entries`` (point, node) pairs,
some 100 bytes each.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError

__all__ = ["deposit", "gauss_segment_rule"]

#: (point, node) pairs evaluated per chunk (cache-sized: 1 << 21 ran 2x slower in 2D).
CHUNK_ENTRIES = 1 << 18


def gauss_segment_rule(nq: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes ``s`` and weights on [0, 1], shape (nq,) each (weights sum to 1)."""
    if int(nq) != nq or nq < 1:
        msg = f"nq: expected a number of quadrature points >= 1, got {nq!r}"
        raise ParameterError(msg)
    x, w = np.polynomial.legendre.leggauss(int(nq))
    return 0.5 * (x + 1.0), 0.5 * w


def _stencil(grid, kernel, half: np.ndarray) -> np.ndarray:
    """Index offsets a point's kernel can reach, shape (S, D).

    The point lies in the cell of node 0 (at most ``h/2`` from it along each
    axis); a segment midpoint is at most ``half`` from the segment's points.
    Offsets whose nearest possible distance exceeds the cutoff are left out.
    """
    h, c = grid.spacing, kernel.cutoff
    reach = np.ceil((c + half) / h + 0.5).astype(np.int64)
    ranges = [np.arange(-k, k + 1) for k in reach]
    mesh = np.meshgrid(*ranges, indexing="ij")
    off = np.column_stack([m.ravel() for m in mesh]).astype(np.int64)
    gap = np.maximum(0.0, (np.abs(off) - 0.5) * h - half)
    return off[(gap**2).sum(axis=1) < c * c]


def _scale2(kernel) -> float:
    """``sigma^2`` with ``q2 = r^2 / sigma^2`` the argument of :func:`_shape_inplace`: ``c^2`` (Lucy), ``2 w^2`` (Gaussian)."""
    return kernel.cutoff**2 if kernel.name == "lucy" else 2.0 * kernel.width**2


def _shape_inplace(kernel, q2: np.ndarray) -> np.ndarray:
    """``phi / phi(0)`` at ``q2 = r^2 / sigma^2``, overwriting ``q2`` where it can (few temporaries)."""
    if kernel.name == "gaussian":
        outside = q2 >= 4.5  # r >= 3 w
        np.negative(q2, out=q2)
        np.exp(q2, out=q2)
        q2[outside] = 0.0
        return q2
    np.clip(q2, 0.0, 1.0, out=q2)  # (1 + 3q)(1 - q)^3 is exactly 0 at q = 1
    q = np.sqrt(q2)
    q *= -3.0
    q += 8.0
    q *= np.sqrt(q2)
    q -= 6.0
    q *= q2
    q += 1.0  # 1 - 6 q^2 + 8 q^3 - 3 q^4 = (1 + 3q)(1 - q)^3
    return q


def _kernel_inplace(kernel, r2: np.ndarray) -> np.ndarray:
    """``phi(r2)`` (the values of :meth:`Kernel.__call__`), overwriting ``r2``."""
    r2 *= 1.0 / _scale2(kernel)
    out = _shape_inplace(kernel, r2)
    out *= kernel.prefactor
    return out


try:  # the kernel scipy's own CSC @ dense uses, accumulating in place (no dense result per chunk)
    from scipy.sparse._sparsetools import csc_matvecs as _csc_matvecs
except ImportError:  # pragma: no cover - a scipy without it: the public product
    _csc_matvecs = None


def _accumulate(out: np.ndarray, data, rows, indptr, values: np.ndarray) -> None:
    """``out += A @ values`` for the CSC matrix ``A = (data, rows, indptr)`` of shape (len(out), len(values))."""
    values = np.ascontiguousarray(values, dtype=float)
    data = np.ascontiguousarray(data, dtype=float).ravel()
    if _csc_matvecs is not None:
        _csc_matvecs(out.shape[0], values.shape[0], values.shape[1], indptr, rows, data, values.ravel(), out.reshape(-1))
    else:  # pragma: no cover
        out += sp.csc_matrix((data, rows, indptr), shape=(out.shape[0], values.shape[0])) @ values


def deposit(grid, kernel, points, weights, *, segments=None, nq: int = 4, clip: bool = False, w1=None, w2=None,
            chunk_entries: int = CHUNK_ENTRIES, workers: int | None = None, period=None):
    """Kernel sums at the grid nodes (module notes).

    Parameters
    ----------
    grid : Grid
        D resolved axes; ``kernel.dim`` must be D.
    kernel : Kernel
    points : ndarray, shape (P, D)
        Point positions (segment starts) in the resolved axes [length].
    weights : ndarray, shape (P, q)
        Quantities summed with ``phi``.
    segments : ndarray, shape (P, D), optional
        Segment vectors ``L_p`` in the resolved axes: the line integral.
    nq : int
        Quadrature points along a segment.
    clip : bool
        Segments: the Gauss points on the part inside the kernel's support
        (accurate values) instead of the whole segment (exact integral).
    w1, w2 : ndarray, shape (P, q1) and (P, q2), optional
        Points only: quantities summed with ``phi dX_k`` and ``phi dX_k dX_l``.
    chunk_entries : int
        (point, node) pairs per chunk (memory: about 60 bytes each, per worker).
    workers : int, optional
        Threads over chunks (default: 2, or 1 for small inputs).
    period : array_like, shape (D,), optional
        A periodic cell: its length along each resolved axis that is
        periodic, 0 along the others [length].  The grid must span the cell
        along those axes; points are wrapped into it and the kernel mass that
        falls beyond a side is added on the opposite side (every image of a
        point within reach counts, also for kernels wider than the cell).

    Returns
    -------
    out : ndarray, shape (G, q)
    out1 : ndarray, shape (G, D, q1), only with ``w1``
    out2 : ndarray, shape (G, D, D, q2), only with ``w2``
    """
    D = grid.D
    if kernel.dim != D:
        msg = f"kernel of dimension {kernel.dim} on a grid of {D} resolved axes"
        raise ParameterError(msg)
    X = np.ascontiguousarray(points, dtype=float).reshape(-1, D)
    W = np.asarray(weights, dtype=float).reshape(X.shape[0], -1)
    w1 = None if w1 is None else np.asarray(w1, dtype=float).reshape(X.shape[0], -1)
    w2 = None if w2 is None else np.asarray(w2, dtype=float).reshape(X.shape[0], -1)
    h, lo, n = grid.spacing, grid.lower, np.asarray(grid.shape, dtype=np.int64)
    c = kernel.cutoff
    per = np.zeros(D, dtype=bool) if period is None else np.asarray(period, dtype=float).reshape(D) > 0
    if per.any():
        L_cell = np.asarray(period, dtype=float).reshape(D)
        span = grid.upper - grid.lower
        bad = per & (np.abs(span - L_cell) > 1e-9 * L_cell)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            msg = (f"periodic cell: along axis {'xyz'[grid.axes[k]]} the grid spans {span[k]:g}, the cell "
                   f"{L_cell[k]:g}: a periodic field needs the grid over the whole cell (its box)")
            raise ParameterError(msg)
        X = X.copy()
        X[:, per] = lo[per] + np.mod(X[:, per] - lo[per], L_cell[per])  # points into the cell
    if segments is not None:
        L = np.asarray(segments, dtype=float).reshape(X.shape[0], D)
        centre = X + 0.5 * L
        half = 0.5 * np.abs(L).max(axis=0) if X.shape[0] else np.zeros(D)
        s_q, w_q = gauss_segment_rule(nq)
    else:
        L, centre, half = None, X, np.zeros(D)
    q_all = W.shape[1] + (0 if w1 is None else D * w1.shape[1]) + (0 if w2 is None else D * D * w2.shape[1])
    reach = np.ceil((c + half) / h + 0.5)
    n_box, g_pad = float(np.prod(2.0 * reach + 1.0)), float(np.prod(n + 4.0 * reach))
    from .._memory import require_memory

    require_memory(f"coarse-graining onto {' x '.join(str(int(v)) for v in n)} nodes ({q_all} components, the kernel "
                   f"reaching up to {n_box:.3g} nodes per point)",
                   8.0 * g_pad * q_all * 4 + 8.0 * n_box * (D + 2) * 4 + 60.0 * int(chunk_entries) * 2,
                   hint="use a coarser grid, a narrower kernel or fewer fields")
    off = _stencil(grid, kernel, half)
    pad = np.abs(off).max(axis=0) if off.size else np.zeros(D, np.int64)
    # deposit on a padded grid, no bounds checks per entry, crop at the end: a point that can reach a node lies
    # within `pad` cells of the grid, and its stencil `pad` further, so the margin is twice the stencil's
    margin = 2 * pad
    npad = n + 2 * margin
    cell = np.floor((centre - lo) / h).astype(np.int64)
    inside = np.all((cell >= -pad) & (cell < n + pad), axis=1)  # others cannot reach a node
    if not inside.all():
        keep = np.flatnonzero(inside)
        X, W, cell, centre = X[keep], W[keep], cell[keep], centre[keep]
        L = None if L is None else L[keep]
        w1 = None if w1 is None else w1[keep]
        w2 = None if w2 is None else w2[keep]
    P, S = X.shape[0], off.shape[0]
    Gp = int(np.prod(npad))
    itype = np.int32 if Gp < 2**31 - 1 and P * S < 2**31 - 1 else np.int64
    strides = np.array([int(np.prod(npad[k + 1:])) for k in range(D)], dtype=np.int64)
    off_flat = (off @ strides).astype(itype)
    strides = strides.astype(itype)
    off_h = off * h
    oo = (off_h**2).sum(axis=1)
    # |b + o|^2 = [b, |b|^2, 1] . [2 o, 1, |o|^2]: one matrix product per chunk and quadrature point
    sigma = np.sqrt(_scale2(kernel))  # distances in units of sigma: the kernel's shape is a function of q2
    off_aug = np.column_stack([2.0 * off_h / sigma, np.ones(S), oo / sigma**2]).T.copy()  # (D + 2, S)
    step = max(1, int(chunk_entries) // max(S, 1))
    starts = list(range(0, P, step))

    def work(chunk_starts):
        out = np.zeros((Gp, W.shape[1]))
        out1 = None if w1 is None else np.zeros((D, Gp, w1.shape[1]))
        out2 = None if w2 is None else np.zeros((D, D, Gp, w2.shape[1]))
        for start in chunk_starts:
            sl = slice(start, min(P, start + step))
            cl = cell[sl]
            p_count = cl.shape[0]
            base = lo + (cl + 0.5) * h - X[sl]  # node 0 minus the point, (p, D)
            flat = ((cl + margin).astype(itype) @ strides)[:, None] + off_flat[None, :]

            def sq_dist(b):  # q2 = |b + o h|^2 / sigma^2; einsum, not matmul: a multithreaded BLAS on busy cores
                b = b / sigma  # ran it 20x slower
                return np.einsum("pk,ks->ps", np.column_stack([b, (b**2).sum(axis=1), np.ones(b.shape[0])]), off_aug)

            if L is None:
                phi = _shape_inplace(kernel, sq_dist(base))
            elif not clip:  # Gauss points on the whole segment: each integrates to exactly 1 over space
                Ls = L[sl]
                phi = None
                for s_, wq in zip(s_q, w_q):
                    k = _shape_inplace(kernel, sq_dist(base - s_ * Ls))
                    k *= wq
                    phi = k if phi is None else phi.__iadd__(k)
            else:
                # |x - x_i - s L|^2 = bb - 2 s bl + s^2 a, b = x - x_i; Gauss points on the part of [0, 1]
                # inside the cutoff ball (where the kernel is smooth), the roots of bb - 2 s bl + s^2 a = c^2
                Ls = L[sl]
                a = (Ls**2).sum(axis=1)[:, None]
                flat_seg = a[:, 0] <= 0.0  # no extent along the resolved axes (averaged profiles): a point
                a[flat_seg] = 1.0
                bb = (base**2).sum(axis=1)[:, None] + oo[None, :]
                bb += 2.0 * (base @ off_h.T)
                bl = (base * Ls).sum(axis=1)[:, None] + Ls @ off_h.T
                disc = bl * bl - a * (bb - c * c)
                np.maximum(disc, 0.0, out=disc)
                np.sqrt(disc, out=disc)
                s0 = np.clip((bl - disc) / a, 0.0, 1.0)
                ln = np.clip((bl + disc) / a, 0.0, 1.0)
                ln -= s0
                if flat_seg.any():
                    s0[flat_seg] = 0.0
                    ln[flat_seg] = bb[flat_seg] < c * c
                if kernel.name == "lucy":  # |r|^3 in Lucy's polynomial: split at the point nearest the node
                    mid = np.clip(bl / a, s0, s0 + ln)
                    pieces = ((s0, mid - s0), (mid, s0 + ln - mid))
                else:
                    pieces = ((s0, ln),)
                phi = np.zeros_like(bb)
                for start_s, length in pieces:
                    part = np.zeros_like(bb)
                    for t, wq in zip(s_q, w_q):
                        sq = length * t
                        sq += start_s
                        r2 = sq * a
                        r2 -= 2.0 * bl
                        r2 *= sq
                        r2 += bb
                        r2 *= 1.0 / sigma**2
                        part += wq * _shape_inplace(kernel, r2)
                    part *= length
                    phi += part
            indptr = np.arange(0, p_count * S + 1, S, dtype=itype)
            rows = flat.ravel()
            _accumulate(out, phi, rows, indptr, W[sl])
            if out1 is not None or out2 is not None:
                dX = [-(base[:, k:k + 1] + off_h[None, :, k]) for k in range(D)]  # X_p - x, (p, S)
                for k in range(D):
                    if out1 is not None:
                        _accumulate(out1[k], phi * dX[k], rows, indptr, w1[sl])
                    if out2 is not None:
                        for m in range(k, D):
                            _accumulate(out2[k, m], phi * dX[k] * dX[m], rows, indptr, w2[sl])
        if out2 is not None:
            for k in range(D):
                for m in range(k + 1, D):
                    out2[m, k] = out2[k, m]
        return out, out1, out2

    if workers is None:
        workers = 2 if P * S > 4 * int(chunk_entries) else 1
    workers = max(1, min(int(workers), len(starts) or 1))
    if workers == 1:
        parts = [work(starts)]
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers) as pool:
            parts = list(pool.map(work, [starts[k::workers] for k in range(workers)]))
    crop = tuple(slice(int(pk), int(pk + nk)) for pk, nk in zip(margin, n))

    def fold(a, lead: int):
        """Padded (..., npad..., q) -> (..., n..., q): cropped, or wrapped onto the cell along periodic axes."""
        for k in range(D):
            axis = lead + k
            if not per[k]:
                a = a[(slice(None),) * axis + (crop[k],)]
                continue
            out = np.zeros(a.shape[:axis] + (int(n[k]),) + a.shape[axis + 1:])
            for i in range(int(npad[k])):  # each padded slab onto its node of the cell
                j = (i - int(margin[k])) % int(n[k])
                out[(slice(None),) * axis + (j,)] += a[(slice(None),) * axis + (i,)]
            a = out
        return a

    def total(index):
        acc = parts[0][index]
        for part in parts[1:]:
            acc += part[index]
        return acc

    def cropped(a):  # (..., Gp, q) -> (G, ..., q)
        lead = a.shape[:-2]
        a = a.reshape(lead + tuple(int(v) for v in npad) + (a.shape[-1],))
        a = fold(a, len(lead))
        a = a.reshape(lead + (grid.size, a.shape[-1]))
        return np.moveaxis(a, -2, 0) if lead else a

    result = [cropped(total(0)) * kernel.prefactor]
    if w1 is not None:
        result.append(cropped(total(1)) * kernel.prefactor)
    if w2 is not None:
        result.append(cropped(total(2)) * kernel.prefactor)
    return result[0] if len(result) == 1 else tuple(result)


def stencil_size(grid, kernel, half=None) -> int:
    """Number of stencil nodes per point (for cost estimates)."""
    half = np.zeros(grid.D) if half is None else np.asarray(half, dtype=float)
    return int(_stencil(grid, kernel, half).shape[0])
