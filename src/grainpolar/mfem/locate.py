"""Find the element that holds a point and the point's reference coordinates.

Two paths:

* structured meshes (``mesh.structured`` set by ``structured_mesh``): the
  cell follows from floor division of the coordinates by the spacing, ``xi``
  from the affine map.  A point on an edge shared by two cells goes to the
  cell on its upper side (the one with the larger index along that axis);
  points on the upper boundary go to the last cell.
* any other mesh: candidate cells are the ``k`` cells whose centres are
  nearest (a ``scipy.spatial.cKDTree``), pruned by the cells' bounding boxes;
  the isoparametric map is inverted by Newton iterations for all
  (point, candidate) pairs at once, and the nearest candidate with
  ``max |xi| <= 1 + tol`` wins.  Points left over get a second, exhaustive
  search among all cells whose centre is close enough to hold them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .._validate import as_array
from ..errors import MeshError, ParameterError
from .mesh import Mesh, StructuredGrid

__all__ = ["locate"]

_MAX_NEWTON = 30
_CLIP = 2.5  # keep Newton iterates for far candidates bounded; |xi| > 1 is rejected anyway
_BOX_MARGIN = 0.25  # relative to a cell's extent: curved cells may bulge past their nodes
_FIRST_K = 4  # nearest centres tried before the full k
_PAIR_BUDGET = 2_000_000  # floats per work array of the general path


def locate(mesh: Mesh, points, tol: float = 1e-9, k: int = 12):
    """Cells holding ``points`` and the points' reference coordinates.

    Parameters
    ----------
    mesh : Mesh
    points : array_like, shape (P, d)
        Physical coordinates (length).
    tol : float
        Tolerance on the reference coordinates: a point belongs to a cell when
        ``max |xi| <= 1 + tol`` (dimensionless).
    k : int
        Number of nearest cell centres tried first on unstructured meshes.

    Returns
    -------
    cell : ndarray of int, shape (P,)
    xi : ndarray, shape (P, d)
        ``mesh.map(cell, xi)`` reproduces ``points``.

    Raises
    ------
    MeshError
        If some points lie in no cell; says how many and lists the first few.
    """
    points = as_array(points, "points", (None, mesh.dim))
    if not tol >= 0:
        raise ParameterError(f"tol: expected a non-negative number, got {tol}")
    if int(k) < 1:
        raise ParameterError(f"k: expected a positive integer, got {k}")
    if mesh.structured is not None:
        cell, xi, found = _locate_structured(mesh.structured, points, tol)
    else:
        cell, xi, found = _locate_general(mesh, points, tol, int(k))
    if not np.all(found):
        missing = points[~found]
        listed = "; ".join("(" + ", ".join(f"{c:.6g}" for c in p) + ")" for p in missing[:5])
        more = ", ..." if len(missing) > 5 else ""
        msg = f"{len(missing)} of {len(points)} point(s) lie in no element of the mesh (tol={tol:g}): {listed}{more}"
        raise MeshError(msg)
    return cell, xi


def _locate_structured(grid: StructuredGrid, points: np.ndarray, tol: float):
    """Floor division on the affine grid."""
    n = np.asarray(grid.shape)
    t = (points - grid.lower) / grid.spacing  # in cell widths
    # a cell width is 2 in xi, so |xi| <= 1 + tol means a slack of tol / 2 here
    found = np.all((t >= -tol / 2) & (t <= n + tol / 2), axis=1)
    idx = np.clip(np.floor(t), 0, n - 1).astype(np.int64)
    xi = 2.0 * (t - idx) - 1.0
    strides = np.cumprod(np.r_[1, n[:-1]])
    return idx @ strides, xi, found


def _search_data(mesh: Mesh) -> dict:
    """Centre tree, padded bounding boxes and reach of the cells (cached on the mesh)."""
    data = mesh._cache.get("locate")
    if data is None:
        coords = mesh.nodes[mesh.cells]  # (E, n, d)
        centres = mesh.centroids()
        lo, hi = coords.min(axis=1), coords.max(axis=1)
        pad = _BOX_MARGIN * (hi - lo).max(axis=1, keepdims=True)
        # no cell reaches farther from its centre than its farthest node, give
        # or take the bulge of curved sides
        reach = np.linalg.norm(coords - centres[:, None, :], axis=2).max(axis=1)
        # Newton converges when its step drops below what rounding resolves
        # at the cell's coordinate magnitude, relative to its size
        size = (hi - lo).max(axis=1)
        mag = np.abs(coords).max(axis=(1, 2))
        data = {
            "tree": cKDTree(centres),
            "lo": lo - pad,
            "hi": hi + pad,
            "radius": (1.0 + _BOX_MARGIN) * float(reach.max()),
            "step_tol": np.maximum(1e-12, 100 * np.finfo(float).eps * mag / size),
        }
        mesh._cache["locate"] = data
    return data


def _locate_general(mesh: Mesh, points: np.ndarray, tol: float, k: int):
    P, E = len(points), mesh.num_cells
    cell = np.full(P, -1, dtype=np.int64)
    xi = np.zeros((P, mesh.dim))
    if P == 0 or E == 0:
        return cell, xi, cell >= 0
    data = _search_data(mesh)
    # chunks bound the (pair, node, axis) work arrays to a few tens of MB
    chunk = max(1, _PAIR_BUDGET // (mesh.element.n_nodes * mesh.dim))
    for start in range(0, P, chunk):
        part = slice(start, start + chunk)
        _locate_chunk(mesh, points[part], tol, k, data, cell[part], xi[part])
    return cell, xi, cell >= 0


def _locate_chunk(mesh, points, tol, k, data, cell, xi) -> None:
    """Fill the views ``cell`` (-1 where not found) and ``xi`` for one chunk of points."""
    E = mesh.num_cells

    # pass 1: the k nearest centres, nearest first; most points sit in the
    # cell of the nearest centre, so later ranks see only the few left over
    # (the tree is queried for a few neighbours first, as deep queries cost)
    kk = min(k, E)
    tried = 0
    for depth in sorted({min(_FIRST_K, kk), kk}):
        todo = np.nonzero(cell < 0)[0]
        if todo.size == 0:
            return
        _, cand = data["tree"].query(points[todo], k=depth)
        cand = np.asarray(cand).reshape(todo.size, depth)
        for rank in range(tried, depth):
            left = cell[todo] < 0
            _try(mesh, points, todo[left], cand[left, rank], tol, data, cell, xi)
        tried = depth

    # pass 2: every cell whose centre is within reach, nearest first; points
    # outside all padded cell boxes cannot be in any cell and are skipped
    rest = np.nonzero(cell < 0)[0]
    lo, hi = data["lo"].min(axis=0), data["hi"].max(axis=0)
    rest = rest[np.all((points[rest] >= lo) & (points[rest] <= hi), axis=1)]
    if rest.size == 0 or kk == E:
        return
    counts = data["tree"].query_ball_point(points[rest], data["radius"], return_length=True)
    # groups of points with a bounded number of pairs each
    budget = max(1, _PAIR_BUDGET // (mesh.element.n_nodes * mesh.dim))
    group = np.cumsum(counts) // budget
    for g in np.unique(group):
        sub = rest[group == g]
        pairs = cKDTree(points[sub]).sparse_distance_matrix(data["tree"], data["radius"], output_type="ndarray")
        pairs = pairs[np.lexsort((pairs["v"], pairs["i"]))]
        _try(mesh, points, sub[pairs["i"]], pairs["j"].astype(np.int64), tol, data, cell, xi)


def _try(mesh, points, pi, ci, tol, data, cell, xi) -> None:
    """Test (point, cell) pairs; fill ``cell``/``xi`` of each point from its first hit.

    ``pi`` must list each point's pairs in order of preference.
    """
    x = points[pi]
    inside = np.all((x >= data["lo"][ci]) & (x <= data["hi"][ci]), axis=1)
    pi, ci, x = pi[inside], ci[inside], x[inside]
    ref, ok = _invert_map(mesh, ci, x, data["step_tol"][ci])
    ok &= np.all(np.abs(ref) <= 1.0 + tol, axis=1)
    hit = np.nonzero(ok)[0]
    pts, first = np.unique(pi[hit], return_index=True)  # first occurrence = preferred
    sel = hit[first]
    cell[pts] = ci[sel]
    xi[pts] = ref[sel]


def _invert_map(mesh: Mesh, ci: np.ndarray, x: np.ndarray, step_tol: np.ndarray):
    """Newton iterations for ``map(ci, xi) = x`` on all pairs at once.

    Parameters
    ----------
    ci : ndarray of int, shape (Q,)
    x : ndarray, shape (Q, d)
    step_tol : ndarray, shape (Q,)
        Newton step (in xi) below which a pair has converged.

    Returns
    -------
    xi : ndarray, shape (Q, d)
    converged : ndarray of bool, shape (Q,)
    """
    el, d = mesh.element, mesh.dim
    coords_t = mesh.nodes[mesh.cells[ci]].transpose(0, 2, 1)  # (Q, d, n)
    ref = np.zeros((len(ci), d))
    converged = np.zeros(len(ci), dtype=bool)
    active = np.arange(len(ci))
    for _ in range(_MAX_NEWTON):
        if active.size == 0:
            break
        Xt, r_xi = coords_t[active], ref[active]
        N, dN = el.shape_and_grad(r_xi)
        resid = (Xt @ N[:, :, None])[:, :, 0] - x[active]
        jac = Xt @ dN  # (Q, d, d): d x_i / d xi_a
        # a singular Jacobian (a degenerate cell, or a far iterate of a curved
        # one) ends the pair: it cannot hold the point there
        scale = np.abs(jac).max(axis=(1, 2))
        regular = np.abs(np.linalg.det(jac)) > 1e-12 * scale**d
        step = np.zeros_like(r_xi)
        step[regular] = np.linalg.solve(jac[regular], resid[regular][..., None])[..., 0]
        ref[active] = np.clip(r_xi - step, -_CLIP, _CLIP)
        done = regular & (np.abs(step).max(axis=1) <= step_tol[active])
        converged[active[done]] = True
        active = active[regular & ~done]
    return ref, converged
