"""Supports and loads: box sides, the surface envelope, particle selections."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ParameterError
from .neighbours import close_pairs
from .packing import Packing

__all__ = [
    "SIDES",
    "side_axis",
    "dof_names",
    "load_names",
    "side_particles",
    "surface_envelope",
    "Support",
    "PressureLoad",
    "PointLoad",
    "pressure_forces",
    "constraints",
    "load_vector",
]

#: side name -> (axis, +1 for the upper side / -1 for the lower side)
SIDES = {
    "left": (0, -1),
    "right": (0, +1),
    "bottom": (1, -1),
    "top": (1, +1),
    "back": (2, -1),
    "front": (2, +1),
}


def side_axis(side: str, dim: int) -> tuple[int, int, tuple[int, ...]]:
    """Normal axis, orientation and tangential axes of a box side.

    Returns
    -------
    axis : int
    sign : int
        +1 on the upper side (outward normal +axis), -1 on the lower side.
    tangential : tuple of int
        The other axes, in increasing order (the first is the one that the
        ``from``/``to`` interval of a pressure refers to).
    """
    if side not in SIDES or SIDES[side][0] >= dim:
        valid = [s for s, (a, _) in SIDES.items() if a < dim]
        msg = f"unknown side {side!r} for a {dim}D packing; expected one of {valid}"
        raise ParameterError(msg)
    axis, sign = SIDES[side]
    return axis, sign, tuple(a for a in range(dim) if a != axis)


def dof_names(dim: int) -> tuple[str, ...]:
    """Names of a particle's DOFs: ``ux uy rot`` (2D), ``ux uy uz rx ry rz`` (3D)."""
    return ("ux", "uy", "rot") if dim == 2 else ("ux", "uy", "uz", "rx", "ry", "rz")


def load_names(dim: int) -> tuple[str, ...]:
    """Names of point-load components: ``fx fy m`` (2D), ``fx fy fz mx my mz`` (3D)."""
    return ("fx", "fy", "m") if dim == 2 else ("fx", "fy", "fz", "mx", "my", "mz")


def side_particles(packing: Packing, side: str, tol: float) -> np.ndarray:
    """Rows of the particles lying on a side of the box.

    A particle lies on a side when its gap to that side is ``<= tol`` times
    its diameter.

    Returns
    -------
    ndarray of int, shape (k,)
    """
    axis, sign, _ = side_axis(side, packing.dim)
    ext = packing.extent
    x, r = packing.centres[:, axis], packing.radii
    if sign > 0:
        gap = ext[packing.dim + axis] - (x + r)
    else:
        gap = (x - r) - ext[axis]
    return np.flatnonzero(gap <= tol * 2.0 * r)


def _heights(packing: Packing, axis: int, sign: int, tangential, points: np.ndarray, cand: np.ndarray):
    """Outward height of each candidate particle's surface above each point.

    Returns an array (P, K) with -inf where the point is outside the particle's
    projection.
    """
    c = packing.centres[cand]
    r = packing.radii[cand]
    dt = points[:, None, :] - c[None, :, list(tangential)]
    rho2 = r[None, :] ** 2 - np.einsum("pkt,pkt->pk", dt, dt)
    h = sign * c[None, :, axis] + np.sqrt(np.where(rho2 >= 0, rho2, 0.0))
    return np.where(rho2 >= 0, h, -np.inf)


def _candidates(packing: Packing, axis: int, sign: int, tangential, ranges=None) -> np.ndarray:
    """Particles that may form the outer envelope on a side (within ``ranges``, when given).

    The particles highest at some point of the side (a cheap superset of
    them, :func:`_column_candidates`), less those seen only through holes
    narrower than themselves (:func:`_membrane_filter`): a membrane bridges
    such holes, e.g. the gap between a wall and a surface particle through
    which a deeper particle touching the wall shows.

    With ``ranges`` (the intervals along the tangential axes) the membrane
    filter sees only the candidates centred within ``_INTERVAL_REACH`` largest
    radii of them: a particle that reaches an interval is centred within one
    largest radius of it, and every particle whose projection overlaps its
    own within two more, so its decision is the same as over the whole side.
    A lattice seen along an axis keeps every particle as a column candidate:
    at 3D 1e6 the filter took 5.9 s over the whole top for a load on a
    fifth of its width.
    """
    cand = _column_candidates(packing, axis, sign, tangential)
    if ranges is not None and cand.size:
        reach = _INTERVAL_REACH * float(packing.radii[cand].max())
        t = packing.centres[cand]
        near = np.ones(cand.size, dtype=bool)
        for k, (lo, hi) in zip(tangential, ranges):
            near &= (t[:, k] >= lo - reach) & (t[:, k] <= hi + reach)
        cand = cand[near]
    return _membrane_filter(packing, cand, axis, sign, tangential)


#: largest radii beyond a load's interval within which candidates are kept (:func:`_candidates`)
_INTERVAL_REACH = 3.0


def _membrane_filter(packing: Packing, cand: np.ndarray, axis: int, sign: int, tangential) -> np.ndarray:
    """Drop particles seen only through gaps between their neighbours.

    A membrane laid on the side bridges a gap narrower than a particle (the
    corner column next to a wall, a hole between touching spheres) instead
    of dipping into it: a particle whose top lies more than its own diameter
    below the top of a particle whose projection overlaps its own is not on
    the envelope.  Points that the remaining particles do not cover are
    given to the nearest owner (:func:`_fill_uncovered`).
    """
    if cand.size < 2:
        return cand
    t = packing.centres[np.ix_(cand, list(tangential))]
    r = packing.radii[cand]
    top = sign * packing.centres[cand, axis] + r
    return cand[_membrane_keep(t, r, top)]


#: Most cells of the projection grid of :func:`_membrane_keep`, per particle (beyond it: pairs only).
_MEMBRANE_CELLS_PER_PARTICLE = 16


def _membrane_keep(t: np.ndarray, r: np.ndarray, top: np.ndarray) -> np.ndarray:
    """``top >= local - 2 r``, with ``local`` the highest top among the particles whose projections overlap.

    Overlap: ``|t_j - t_k| <= r_j + r_k`` (as :func:`~grainpolar.neighbours.close_pairs` finds them).
    Listing those pairs costs the depth of the packing per particle when its
    columns line up (a lattice seen along an axis: every particle of a column
    projects onto one point), O(N^(4/3)) in 3D.  Most particles are decided
    on a grid of cells of the median radius instead, by bounds on ``local``:
    from below, the highest particle of each nearby cell that overlaps
    (checked exactly); from above, the highest top of every cell within reach
    ``r_k + r_max``.  A particle whose decision the bounds leave open is
    decided by its exact pairs.  The result is the pairs' result.

    Parameters
    ----------
    t : ndarray, shape (K, m)
        Projected centres on the side (m = 1 or 2).
    r, top : ndarray, shape (K,)

    Returns
    -------
    ndarray of bool, shape (K,)
    """
    from scipy.ndimage import maximum_filter

    K, m = t.shape
    w = float(np.median(r))
    lo = t.min(axis=0)
    cell = np.floor((t - lo) / w).astype(np.int64)
    shape = tuple(int(v) for v in cell.max(axis=0) + 1)
    rmax = float(r.max())
    reach = np.ceil((r + rmax) / w).astype(np.int64)  # cells a particle's overlaps can be away, per axis
    if np.prod(shape, dtype=float) > _MEMBRANE_CELLS_PER_PARTICLE * K + 1e6 or reach.max() > 8:
        return _membrane_keep_pairs(t, r, top, np.arange(K))  # a sparse or very polydisperse projection
    flat = np.ravel_multi_index(tuple(cell.T), shape)
    order = np.lexsort((-top, flat))  # by cell, highest first
    first = order[np.r_[True, flat[order][1:] != flat[order][:-1]]]
    rep = np.full(int(np.prod(shape)), -1, dtype=np.int64)
    rep[flat[first]] = first  # the highest particle of each cell
    highest = np.full(shape, -np.inf)
    highest.flat[flat[first]] = top[first]
    # from above: the highest top within reach (every overlapping particle's cell is within `reach`)
    upper = np.empty(K)
    for k in np.unique(reach):
        sel = reach == k
        upper[sel] = maximum_filter(highest, size=2 * int(k) + 1, mode="constant", cval=-np.inf)[tuple(cell[sel].T)]
    # from below: the cells' highest particles that overlap, exactly
    lower = top.copy()
    span = int(reach.max())
    for offset in np.ndindex(*(2 * span + 1,) * m):
        nb = cell + (np.array(offset) - span)
        inside = np.all((nb >= 0) & (nb < np.array(shape)), axis=1)
        p = np.full(K, -1, dtype=np.int64)
        p[inside] = rep[np.ravel_multi_index(tuple(nb[inside].T), shape)]
        ok = p >= 0
        k, q = np.flatnonzero(ok), p[ok]
        diff = t[q] - t[k]
        near = np.einsum("ij,ij->i", diff, diff) <= (r[k] + r[q]) ** 2
        np.maximum.at(lower, k[near], top[q[near]])
    keep = top >= upper - 2.0 * r
    drop = top < lower - 2.0 * r
    open_ = np.flatnonzero(~keep & ~drop)
    if open_.size:
        keep[open_] = _membrane_keep_pairs(t, r, top, open_)
    return keep


def _membrane_keep_pairs(t: np.ndarray, r: np.ndarray, top: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """:func:`_membrane_keep` for ``rows`` by their pairs with every particle."""
    from scipy.spatial import cKDTree

    if rows.size == t.shape[0]:
        i, j, _ = close_pairs(t, r, what="surface envelope")  # projections that overlap
        local = top.copy()
        np.maximum.at(local, i, top[j])
        np.maximum.at(local, j, top[i])
        return top >= local - 2.0 * r
    reach = float(r[rows].max() + r.max())
    pairs = cKDTree(t[rows]).sparse_distance_matrix(cKDTree(t), reach, output_type="ndarray")
    a, b = pairs["i"], pairs["j"]
    diff = t[b] - t[rows[a]]
    near = np.einsum("ij,ij->i", diff, diff) <= (r[rows[a]] + r[b]) ** 2
    local = top[rows].copy()
    np.maximum.at(local, a[near], top[b[near]])
    return top[rows] >= local - 2.0 * r[rows]


def _column_candidates(packing: Packing, axis: int, sign: int, tangential) -> np.ndarray:
    """Particles that may form the outer envelope on a side (a superset, cheap).

    The side is cut into columns (2D) or square cells (3D) of width ``w``
    set by the median radius.  A particle at least ``w`` (2D) or ``w sqrt 2``
    (3D) in radius, centred in a cell, covers all of it at least to its
    centre height, so the envelope there is at least the highest such
    centre.  A particle whose top is below that bound over every cell its
    projection spans cannot reach the envelope.  Particles are tested in
    radius classes, each against the bound minimised over its own span: the
    cost depends on the typical particle, never on one outlier.
    """
    from scipy.ndimage import minimum_filter

    x = packing.centres
    r = packing.radii
    m = len(tangential)
    h_top = sign * x[:, axis] + r
    h_c = sign * x[:, axis]
    cover = np.sqrt(m)  # a cell of side w lies inside a circle of radius w sqrt(m) centred in it
    w = float(np.median(r)) / cover
    t = x[:, list(tangential)]
    t0 = t.min(axis=0)
    cell = ((t - t0) / w).astype(np.int64)
    bound = np.full(tuple(cell.max(axis=0) + 1), -np.inf)
    big = r >= w * cover
    np.maximum.at(bound, tuple(cell[big].T), h_c[big])
    # an empty cell bounds nothing (-inf), so particles spanning it stay candidates
    span = np.ceil(r / w).astype(np.int64) + 1
    level = np.ceil(np.log2(span)).astype(np.int64)
    keep = np.zeros(packing.n, dtype=bool)
    for k in np.unique(level):
        sel = np.flatnonzero(level == k)
        low = minimum_filter(bound, size=2 * (1 << int(k)) + 1, mode="nearest")
        keep[sel] = h_top[sel] >= low[tuple(cell[sel].T)] - 1e-9 * r[sel]
    return np.flatnonzero(keep)


def surface_envelope(packing: Packing, side: str, interval=None, interval2=None, resolution: int | None = None):
    """The particles forming the outer envelope of a side, and their shares of it.

    The envelope is the surface a flexible membrane laid on the side would
    touch: for the top, the particle whose upper surface is the highest at
    each x.  Surface particles need not touch the box.

    Parameters
    ----------
    packing : Packing
    side : str
        ``left right bottom top`` (and ``back front`` in 3D).
    interval : (float, float), optional
        Range along the side's first tangential axis (default: the extent).
    interval2 : (float, float), optional
        3D only: range along the second tangential axis (default: the extent).
    resolution : int, optional
        Sample points per smallest radius: default 64 in 2D, where the lengths
        are then refined to the exact crossing points of neighbouring arcs,
        and 12 in 3D, where each particle's area is a sum of sample cells
        (about 1 % of a particle's share; the total is exact either way).

    Returns
    -------
    particles : ndarray of int, shape (k,)
        Rows of the particles forming the envelope within the interval.
    measure : ndarray, shape (k,)
        Length (2D) or area (3D) of the interval over which each forms it;
        they sum to the interval's length or area exactly.
    """
    axis, sign, tang = side_axis(side, packing.dim)
    ext = packing.extent
    d = packing.dim
    ranges = []
    for k, iv in zip(tang, (interval, interval2)):
        lo, hi = (ext[k], ext[d + k]) if iv is None else (float(iv[0]), float(iv[1]))
        if not hi > lo:
            msg = f"interval on side {side!r}: 'to' ({hi}) must exceed 'from' ({lo})"
            raise ParameterError(msg)
        ranges.append((lo, hi))
    cand = _candidates(packing, axis, sign, tang, ranges)
    if resolution is None:
        resolution = 64 if d == 2 else 12
    h = _sample_step(packing, cand, tang, ranges, resolution)
    if d == 2:
        return _envelope_2d(packing, axis, sign, tang, cand, ranges[0], h)
    return _envelope_3d(packing, axis, sign, tang, cand, ranges, h)


def _sample_step(packing: Packing, cand: np.ndarray, tang, ranges, resolution: int) -> float:
    """Spacing of the envelope's sample points [length].

    ``resolution`` points per smallest radius of the particles that may form
    the envelope within the interval, but never more than ``16 resolution``
    points (2D) or ``16 resolution^2`` (3D) per such particle: a tiny
    particle (e.g. a rattler) cannot make every pressure load sample the
    side at its scale.  A particle narrower than the spacing may then miss
    its share (it goes to its neighbours); the shares still sum exactly.
    """
    t = packing.centres[np.ix_(cand, list(tang))]
    r = packing.radii[cand]
    inside = np.ones(cand.size, dtype=bool)
    for k, (lo, hi) in enumerate(ranges):
        inside &= (t[:, k] + r >= lo) & (t[:, k] - r <= hi)
    r_in = r[inside] if inside.any() else r
    m = len(ranges)
    measure = float(np.prod([hi - lo for lo, hi in ranges]))
    h_min = (measure / (16.0 * resolution**m * r_in.size)) ** (1.0 / m)
    return max(float(r_in.min()) / resolution, h_min)


def _top_at(packing, axis, sign, tang, cand, pts, budget=4_000_000):
    """Index into ``cand`` of the highest particle at each point, shape (P,).

    -1 where no particle's projection covers the point.  Points are taken in
    chunks along the first tangential axis, each against the candidates
    whose projections can reach it, so that a chunk's (points x candidates)
    array stays within ``budget`` entries.
    """
    out = np.full(pts.shape[0], -1, dtype=np.int64)
    c_t = packing.centres[cand][:, list(tang)]
    r = packing.radii[cand]
    # the few much larger than typical are tested against every chunk, the rest by a window
    large = np.flatnonzero(r > 4.0 * np.median(r))
    small = np.setdiff1d(np.arange(cand.size), large, assume_unique=True)
    small_sorted = c_t[small, 0]
    s_order = np.argsort(small_sorted)
    small, small_sorted = small[s_order], small_sorted[s_order]
    reach = r[small].max() if small.size else 0.0
    p_order = np.argsort(pts[:, 0], kind="stable")
    t_pts = pts[p_order, 0]

    def reaching(s, e):
        lo = np.searchsorted(small_sorted, t_pts[s] - reach, "left")
        hi = np.searchsorted(small_sorted, t_pts[e - 1] + reach, "right")
        near = large[(c_t[large, 0] + r[large] >= t_pts[s]) & (c_t[large, 0] - r[large] <= t_pts[e - 1])]
        return np.concatenate([small[lo:hi], near])

    s = 0
    while s < pts.shape[0]:
        e = min(pts.shape[0], s + 4096)
        sub = reaching(s, e)
        while e - s > 16 and sub.size * (e - s) > budget:
            e = s + (e - s) // 2
            sub = reaching(s, e)
        idx = p_order[s:e]
        s = e
        if sub.size == 0:  # no candidate within reach of these points
            continue
        if len(tang) == 1:
            out[idx] = _highest(packing, axis, sign, tang, cand, pts[idx], sub)
            continue
        # 3D: a chunk is a strip across the whole side; blocks of it along the second axis meet only the
        # strip's candidates within reach there (3D 1e5 spheres: 1.8 s -> 0.4 s), kept in their order so that
        # a tie goes to the same particle
        y = pts[idx, 1]
        by_y = np.argsort(y, kind="stable")
        for b in range(0, idx.size, _BLOCK):
            blk = by_y[b:b + _BLOCK]
            y0, y1 = y[blk[0]], y[blk[-1]]
            mine = sub[(c_t[sub, 1] + r[sub] >= y0) & (c_t[sub, 1] - r[sub] <= y1)]
            if mine.size:
                out[idx[blk]] = _highest(packing, axis, sign, tang, cand, pts[idx[blk]], mine)
    return out


#: points of a block of :func:`_top_at` in 3D
_BLOCK = 512


def _highest(packing, axis, sign, tang, cand, pts, sub) -> np.ndarray:
    """Index into ``cand`` of the highest of the candidates ``sub`` at each point; -1 where none covers it."""
    H = _heights(packing, axis, sign, tang, pts, cand[sub])
    best = np.argmax(H, axis=1)
    covered = np.isfinite(H[np.arange(pts.shape[0]), best])
    return np.where(covered, sub[best], -1)


def side_of(axis: int) -> str:
    return [name for name, (a, sg) in SIDES.items() if a == axis][0]


def _covered(top: np.ndarray, side: str) -> np.ndarray:
    """Which samples a particle covers (``top >= 0``); an error when none is."""
    covered = top >= 0
    if not covered.any():
        msg = f"no particle forms the surface on side {side!r} within the load interval"
        raise ParameterError(msg)
    return covered


def _fill_uncovered(top: np.ndarray, pts: np.ndarray, side: str) -> np.ndarray:
    """Give points that no particle covers to the owner of the nearest covered point.

    A membrane laid on the side bridges such gaps (e.g. between the box edge
    and the first particle) and rests on the particles next to them.
    """
    covered = _covered(top, side)
    if covered.all():
        return top
    from scipy.spatial import cKDTree

    _, k = cKDTree(pts[covered]).query(pts[~covered])
    top = top.copy()
    top[~covered] = top[covered][k]
    return top


def _fill_gaps_2d(packing, axis, sign, tang, cand, top, xs):
    """Give each sample that no particle covers to the nearer of the owners on either side.

    The membrane bridges the gap and rests on the particles at its ends;
    "nearer" by the continued arcs of :func:`_arc`, so that the samples
    bracket the cut that the bisection then finds at the gap's middle.
    """
    covered = _covered(top, side_of(axis))
    if covered.all():
        return top
    k = np.arange(top.size)
    left = np.maximum.accumulate(np.where(covered, k, -1))
    right = np.minimum.accumulate(np.where(covered, k, top.size)[::-1])[::-1]
    a = top[np.where(left >= 0, left, right)]
    b = top[np.where(right < top.size, right, left)]
    take_a = _arc(packing, axis, sign, tang, cand[a], xs) >= _arc(packing, axis, sign, tang, cand[b], xs)
    return np.where(covered, top, np.where(take_a, a, b))


def _envelope_2d(packing, axis, sign, tang, cand, rng, h):
    a, b = rng
    n = max(int(np.ceil((b - a) / h)), 1)
    xs = np.linspace(a, b, n + 1)
    top = _fill_gaps_2d(packing, axis, sign, tang, cand, _top_at(packing, axis, sign, tang, cand, xs[:, None]), xs)
    change = np.flatnonzero(top[1:] != top[:-1])
    # refine each change of top particle by bisection between the samples
    lo, hi = xs[change].copy(), xs[change + 1].copy()
    pa, pb = cand[top[change]], cand[top[change + 1]]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ha = _arc(packing, axis, sign, tang, pa, mid)
        hb = _arc(packing, axis, sign, tang, pb, mid)
        left = ha >= hb
        lo = np.where(left, mid, lo)
        hi = np.where(left, hi, mid)
    cuts = np.concatenate([[a], 0.5 * (lo + hi), [b]])
    owners = cand[top[np.concatenate([[0], change + 1])]]
    lengths = np.diff(cuts)
    uniq, inv = np.unique(owners, return_inverse=True)
    return uniq, np.bincount(inv, weights=lengths)


def _arc(packing, axis, sign, tang, p, x):
    """Outward height of particles ``p``'s arcs at ``x``, continued outside their projections.

    Outside, the height falls by a wall of slope 1e14 with the distance to
    the projection, so that across a gap that no particle covers the cut
    between two owners lies at the gap's middle (each owner takes its nearer
    half, as :func:`_fill_uncovered` gives the samples).
    """
    c = packing.centres[p]
    r = packing.radii[p]
    dx = np.abs(x - c[:, tang[0]])
    return sign * c[:, axis] + np.sqrt(np.maximum(r**2 - dx**2, 0.0)) - 1e14 * np.maximum(dx - r, 0.0)


def _envelope_3d(packing, axis, sign, tang, cand, ranges, h):
    (a0, b0), (a1, b1) = ranges
    n0 = max(int(np.ceil((b0 - a0) / h)), 1)
    n1 = max(int(np.ceil((b1 - a1) / h)), 1)
    # cell-centred samples; each cell's area is exact, so the areas sum exactly
    e0 = np.linspace(a0, b0, n0 + 1)
    e1 = np.linspace(a1, b1, n1 + 1)
    c0, c1 = 0.5 * (e0[1:] + e0[:-1]), 0.5 * (e1[1:] + e1[:-1])
    area = np.outer(np.diff(e0), np.diff(e1)).ravel()
    pts = np.stack(np.meshgrid(c0, c1, indexing="ij"), axis=-1).reshape(-1, 2)
    top = _fill_uncovered(_top_at(packing, axis, sign, tang, cand, pts), pts, side_of(axis))
    owners = cand[top]
    uniq, inv = np.unique(owners, return_inverse=True)
    return uniq, np.bincount(inv, weights=area)


# --------------------------------------------------------------------- specs
@dataclass
class Support:
    """Prescribed DOFs on a side's particles or on given particle rows.

    Parameters
    ----------
    values : dict
        DOF name (see :func:`dof_names`) -> prescribed value [length or rad],
        a scalar or one value per selected particle.
    side : str, optional
        Box side; particles within ``side_tolerance`` diameters of it.
    particles : array_like of int, optional
        0-based particle rows.
    """

    values: dict
    side: str | None = None
    particles: np.ndarray | None = None

    def rows(self, packing: Packing, side_tolerance: float) -> np.ndarray:
        if self.particles is not None:
            return _check_rows(packing, self.particles, "support")
        if self.side is None:
            msg = "a support needs 'side' or 'particles'"
            raise ParameterError(msg)
        return side_particles(packing, self.side, side_tolerance)


@dataclass
class PressureLoad:
    """A uniform pressure on an interval of a side, pushing inward.

    Parameters
    ----------
    side : str
    value : float
        Force per unit length (2D) or area (3D).
    start, stop : float, optional
        Interval along the side's first tangential axis (default: whole side).
    start2, stop2 : float, optional
        3D: interval along the second tangential axis.
    """

    side: str
    value: float
    start: float | None = None
    stop: float | None = None
    start2: float | None = None
    stop2: float | None = None

    def interval(self, packing: Packing):
        _, _, tang = side_axis(self.side, packing.dim)
        ext, d = packing.extent, packing.dim
        iv = (ext[tang[0]] if self.start is None else self.start, ext[d + tang[0]] if self.stop is None else self.stop)
        iv2 = None
        if d == 3:
            iv2 = (
                ext[tang[1]] if self.start2 is None else self.start2,
                ext[d + tang[1]] if self.stop2 is None else self.stop2,
            )
        return iv, iv2

    def forces(self, packing: Packing) -> tuple[np.ndarray, np.ndarray]:
        """Rows and force vectors ``(k, d)`` on the envelope particles."""
        axis, sign, _ = side_axis(self.side, packing.dim)
        iv, iv2 = self.interval(packing)
        rows, measure = surface_envelope(packing, self.side, iv, iv2)
        f = np.zeros((rows.size, packing.dim))
        f[:, axis] = -sign * self.value * measure
        return rows, f

    def settlement_particle(self, packing: Packing, rows: np.ndarray | None = None) -> int:
        """The loaded particle nearest the interval's start: where the settlement is read.

        Among the particles forming the envelope within the interval (those
        that receive a share of the pressure), the one whose centre is
        nearest the start ``(from[, from2])`` along the side.  The choice
        moves with ``from`` only where two centres are equally near, and a
        particle buried below the surface is never picked (it forms no
        envelope, :func:`surface_envelope`).

        Parameters
        ----------
        packing : Packing
        rows : ndarray of int, optional
            The envelope rows, when known (:meth:`forces`).

        Returns
        -------
        int
            A row of ``packing``.
        """
        _, _, tang = side_axis(self.side, packing.dim)
        rows = self.forces(packing)[0] if rows is None else rows
        iv, iv2 = self.interval(packing)
        start = np.array([iv[0]] if packing.dim == 2 else [iv[0], iv2[0]])
        dist = np.linalg.norm(packing.centres[np.ix_(rows, list(tang))] - start, axis=1)
        return int(rows[np.argmin(dist)])


def pressure_forces(packing: Packing, load: PressureLoad, exclude=None) -> tuple[np.ndarray, np.ndarray]:
    """Rows and force vectors ``(k, d)`` of a pressure, on the envelope of the kept particles.

    Parameters
    ----------
    exclude : ndarray of bool, shape (N,), optional
        Particles left out of the system (e.g. rattlers): the pressure acts
        on the envelope of the others.

    Notes
    -----
    The envelope is kept on the packing, by the load's side and interval and
    the excluded particles: the DEM's load vector and the case's settlement
    ask for the same one (3D 1e5 spheres: 1.2 s each time).  The value only
    scales the forces.
    """
    mask = None if exclude is None or not np.any(exclude) else np.asarray(exclude, dtype=bool)
    key = (load.side, load.start, load.stop, load.start2, load.stop2,
           None if mask is None else np.packbits(mask).tobytes())
    kept_envelopes = packing.__dict__.setdefault("_envelopes", {})  # a frozen dataclass: its own dict
    if key not in kept_envelopes:
        unit = replace(load, value=1.0)
        if mask is None:
            rows, f = unit.forces(packing)
        else:
            kept = np.flatnonzero(~mask)
            rows, f = unit.forces(packing.subset(kept))
            rows = kept[rows]
        kept_envelopes[key] = (rows, f)
    rows, f = kept_envelopes[key]
    return rows.copy(), f * load.value


@dataclass
class PointLoad:
    """Point forces and moments on particles.

    Parameters
    ----------
    particles : array_like of int
        0-based rows.
    values : dict
        Component name (see :func:`load_names`) -> a scalar or one value per particle.
    """

    particles: np.ndarray
    values: dict = field(default_factory=dict)


def _check_rows(packing: Packing, rows, what: str) -> np.ndarray:
    rows = np.asarray(rows)
    if rows.ndim != 1 or (rows.size and rows.dtype.kind not in "iu"):
        msg = f"{what}: particles must be a list of integer rows"
        raise ParameterError(msg)
    rows = rows.astype(np.int64)
    bad = (rows < 0) | (rows >= packing.n)
    if bad.any():
        msg = f"{what}: particle row {int(rows[bad][0])} does not exist (0..{packing.n - 1})"
        raise ParameterError(msg)
    return rows


def _per_particle(value, n: int, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        return np.full(n, float(v))
    if v.shape != (n,):
        msg = f"{what}: expected one value or {n} values (one per particle), got {v.size}"
        raise ParameterError(msg)
    return v


def constraints(packing: Packing, supports, side_tolerance: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Global DOF indices and prescribed values of all supports.

    DOF index of particle ``p``, component ``k`` is ``p * ndof + k``.
    The same DOF prescribed twice must get the same value.

    Returns
    -------
    dofs : ndarray of int, shape (m,)
        Sorted, unique.
    values : ndarray, shape (m,)
    """
    names = dof_names(packing.dim)
    ndof = len(names)
    all_d, all_v = [], []
    for s in supports:
        rows = s.rows(packing, side_tolerance)
        for key, val in s.values.items():
            if key not in names:
                msg = f"support: unknown DOF {key!r}; expected one of {list(names)}"
                raise ParameterError(msg)
            all_d.append(rows * ndof + names.index(key))
            all_v.append(_per_particle(val, rows.size, f"support {key}"))
    if not all_d:
        return np.zeros(0, np.int64), np.zeros(0)
    d = np.concatenate(all_d)
    v = np.concatenate(all_v)
    uniq, first, inv = np.unique(d, return_index=True, return_inverse=True)
    vals = v[first]
    clash = np.abs(v - vals[inv]) > 1e-12 * (1 + np.abs(vals[inv]))
    if clash.any():
        k = int(np.flatnonzero(clash)[0])
        p, c = divmod(int(d[k]), ndof)
        msg = f"supports prescribe {names[c]} of particle {p} twice with different values ({vals[inv][k]} and {v[k]})"
        raise ParameterError(msg)
    return uniq, vals


def load_vector(packing: Packing, loads, exclude=None) -> np.ndarray:
    """Global load vector from pressures and point loads, shape (N * ndof,).

    Parameters
    ----------
    packing : Packing
    loads : sequence of PressureLoad or PointLoad
    exclude : ndarray of bool, shape (N,), optional
        Particles left out of the system (e.g. rattlers): pressures act on
        the envelope of the others.
    """
    names = load_names(packing.dim)
    ndof = len(names)
    f = np.zeros((packing.n, ndof))
    for ld in loads:
        if isinstance(ld, PressureLoad):
            rows, force = pressure_forces(packing, ld, exclude)
            np.add.at(f[:, : packing.dim], rows, force)
        else:
            rows = _check_rows(packing, ld.particles, "force load")
            for key, val in ld.values.items():
                if key not in names:
                    msg = f"force load: unknown component {key!r}; expected one of {list(names)}"
                    raise ParameterError(msg)
                np.add.at(f[:, names.index(key)], rows, _per_particle(val, rows.size, f"force load {key}"))
    return f.ravel()
