"""Fields for figures at any size: colour limits chosen by the data, particles binned on grids.

Nothing here draws; each function returns the numbers a figure shows, so
that tests check the data behind a figure rather than its pixels.

* :func:`color_scale` chooses a diverging map centred at zero for a field
  that changes sign, a sequential one between the data limits for a
  one-signed field;
* :func:`grid_for` sizes a grid of about ``cells`` square cells over a 2D extent;
* :func:`bin_particles` sums or averages a per-particle value in the cells
  (sums conserve the total exactly);
* :func:`coarse_displacements` averages particle movements per cell, for a
  quiver that stays readable at a million particles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ParameterError

__all__ = ["ColorScale", "color_scale", "Grid", "grid_for", "bin_particles", "coarse_displacements", "SIGN_TOLERANCE"]

#: A field "changes sign" when both its minimum and maximum pass this
#: fraction of its largest magnitude (round-off of a one-signed field does not).
SIGN_TOLERANCE = 1e-3
#: A magnitude whose largest value is more than this many times its median
#: is drawn on a log scale: on a linear one everything but its few peaks (the
#: couple stress under a load's edges and at the walls) is the darkest colour.
LOG_SPAN = 100.0
#: A log scale reaches down to this fraction of its largest value.
LOG_FLOOR = 1e-4


class ColorScale(NamedTuple):
    """Colour limits and map of one figure (shared by all its panels); ``log``: a logarithmic scale."""

    vmin: float
    vmax: float
    cmap: str
    diverging: bool
    log: bool = False

    def norm(self):
        """The matplotlib normalization of this scale."""
        from matplotlib.colors import LogNorm, Normalize

        return (LogNorm if self.log else Normalize)(self.vmin, self.vmax)

    def shown(self, values) -> np.ndarray:
        """``values`` as drawn: on a log scale those below ``vmin`` (zeros too) at ``vmin``, NaN kept."""
        v = np.asarray(values, dtype=float)
        return np.where(v < self.vmin, self.vmin, v) if self.log else v


def color_scale(values_list, diverging: bool | None = None) -> ColorScale:
    """Colour limits and map for one or several arrays shown on one colour bar.

    Parameters
    ----------
    values_list : sequence of array_like
        The panels' values; NaN is ignored.
    diverging : bool, optional
        Force a diverging (True) or sequential (False) scale; default: by the data.

    Returns
    -------
    ColorScale
        A field whose minimum is below ``-SIGN_TOLERANCE * max|v|`` and whose
        maximum is above ``+SIGN_TOLERANCE * max|v|`` changes sign: limits
        ``[-a, a]`` with ``a = max|v|`` and the diverging ``RdBu_r`` (negative
        blue, positive red).  A one-signed field gets its data limits and a
        sequential map: ``Blues_r`` for a non-positive field (the most
        negative darkest, so compression stays blue as in the diverging map),
        ``Reds`` for a non-negative signed field, ``viridis`` for magnitudes
        (``diverging=False`` given); a magnitude whose maximum passes its
        median ``LOG_SPAN`` times gets a log scale from ``LOG_FLOOR`` times
        its maximum (or its least positive value) up.  All-NaN or constant
        fields get a unit range.
    """
    arrays = [np.asarray(v, dtype=float).ravel() for v in values_list]
    finite = np.concatenate([a[np.isfinite(a)] for a in arrays]) if arrays else np.zeros(0)
    if finite.size == 0:
        return ColorScale(-1.0, 1.0, "RdBu_r", True) if diverging else ColorScale(0.0, 1.0, "viridis", False)
    lo, hi = float(finite.min()), float(finite.max())
    top = max(abs(lo), abs(hi))
    tol = SIGN_TOLERANCE * top
    changes = lo < -tol and hi > tol
    if diverging is None:
        diverging = changes
        cmap_seq = "Blues_r" if hi <= tol else "Reds"
    else:
        cmap_seq = "viridis"
    if diverging:
        a = top if top > 0 else 1.0
        return ColorScale(-a, a, "RdBu_r", True)
    if hi <= lo:
        lo, hi = (lo - 0.5, hi + 0.5) if lo == 0 else (lo - 0.05 * abs(lo), hi + 0.05 * abs(hi))
    elif cmap_seq == "viridis" and lo >= 0 and hi > LOG_SPAN * float(np.median(finite)):
        positive = finite[finite > 0]
        return ColorScale(max(float(positive.min()), LOG_FLOOR * hi), hi, cmap_seq, False, True)
    return ColorScale(lo, hi, cmap_seq, False)


class Grid(NamedTuple):
    """A regular grid of ``shape = (nx, ny)`` cells over ``extent = (x0, y0, x1, y1)``."""

    extent: tuple
    shape: tuple

    @property
    def cell(self) -> tuple:
        x0, y0, x1, y1 = self.extent
        return ((x1 - x0) / self.shape[0], (y1 - y0) / self.shape[1])

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres ``X, Y``, each of shape ``(ny, nx)`` (image order: rows are y)."""
        x0, y0, x1, y1 = self.extent
        hx, hy = self.cell
        xc = x0 + hx * (np.arange(self.shape[0]) + 0.5)
        yc = y0 + hy * (np.arange(self.shape[1]) + 0.5)
        return np.meshgrid(xc, yc)

    def index(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index ``iy * nx + ix`` of each point (K, 2); points outside are clipped in."""
        x0, y0, _, _ = self.extent
        hx, hy = self.cell
        ix = np.clip(((xy[:, 0] - x0) / hx).astype(np.int64), 0, self.shape[0] - 1)
        iy = np.clip(((xy[:, 1] - y0) / hy).astype(np.int64), 0, self.shape[1] - 1)
        return iy * self.shape[0] + ix


def grid_for(extent, cells: int = 10_000, min_size: float = 0.0) -> Grid:
    """A grid of about ``cells`` square-ish cells, none smaller than ``min_size``.

    Parameters
    ----------
    extent : (x0, y0, x1, y1)
    cells : int
        Wanted number of cells (> 0).
    min_size : float
        Smallest cell edge [length], e.g. two particle diameters so that a
        cell holds several particles.
    """
    x0, y0, x1, y1 = (float(v) for v in extent)
    w, h = x1 - x0, y1 - y0
    if not (w > 0 and h > 0):
        raise ParameterError(f"extent: expected x1 > x0 and y1 > y0, got {tuple(extent)}")
    if int(cells) < 1:
        raise ParameterError(f"cells: expected a positive count, got {cells}")
    size = max(np.sqrt(w * h / int(cells)), float(min_size))
    return Grid((x0, y0, x1, y1), (max(1, int(round(w / size))), max(1, int(round(h / size)))))


def bin_particles(xy, values, grid: Grid, mode: str = "mean", weights=None, index=None) -> np.ndarray:
    """A per-particle value gathered in the cells of a grid.

    Parameters
    ----------
    xy : array_like, shape (K, 2)
        Particle positions in the grid's plane [length].
    values : array_like, shape (K,) or (K, q)
        NaN values are left out.
    grid : Grid
    mode : {"mean", "sum"}
        ``"sum"`` adds the values of a cell (the cell sums add up to the
        particle total exactly: use it for forces); ``"mean"`` is the
        ``weights``-weighted mean (default weights 1).
    weights : array_like, shape (K,), optional
    index : ndarray of int, shape (K,), optional
        ``grid.index(xy)``, when the caller bins several fields of the same
        points (at 1e6 particles 30 ms a field).

    Returns
    -------
    ndarray, shape (ny, nx) or (ny, nx, q)
        Image order (rows are y); cells without a particle are NaN in
        ``"mean"`` mode and 0 in ``"sum"`` mode.
    """
    xy = np.asarray(xy, dtype=float)
    v = np.asarray(values, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or v.shape[0] != xy.shape[0]:
        raise ParameterError(f"xy and values: expected shapes (K, 2) and (K, ...), got {xy.shape} and {v.shape}")
    if mode not in ("mean", "sum"):
        raise ParameterError(f"mode: expected 'mean' or 'sum', got {mode!r}")
    vec = v.ndim == 2
    v2 = v if vec else v[:, None]
    ok = np.all(np.isfinite(v2), axis=1)
    every = bool(ok.all())  # no NaN: no masked copies
    if index is None:
        idx = grid.index(xy if every else xy[ok])
    else:
        idx = np.asarray(index) if every else np.asarray(index)[ok]
    nx, ny = grid.shape
    ncell = nx * ny
    w = None if weights is None else np.asarray(weights, dtype=float)[ok]
    count = np.bincount(idx, w, minlength=ncell) if mode == "mean" else None
    out = np.empty((ncell, v2.shape[1]))
    for k in range(v2.shape[1]):  # components, not particles
        vk = v2[:, k] if every else v2[ok, k]
        if mode == "sum":
            out[:, k] = np.bincount(idx, vk, minlength=ncell)
        else:
            s = np.bincount(idx, vk if w is None else vk * w, minlength=ncell)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[:, k] = np.where(count > 0, s / np.where(count > 0, count, 1.0), np.nan)
    out = out.reshape(ny, nx, v2.shape[1])
    return out if vec else out[:, :, 0]


def coarse_displacements(xy, u, grid: Grid):
    """Mean in-plane movement per cell, for a quiver on a coarse grid.

    Parameters
    ----------
    xy : array_like, shape (K, 2)
    u : array_like, shape (K, 2)
        In-plane displacements [length].
    grid : Grid

    Returns
    -------
    X, Y, U, V : ndarray, each of shape (k,)
        The cells holding particles: the mean position of their particles
        and their mean displacement.
    """
    pos = bin_particles(xy, xy, grid, "mean").reshape(-1, 2)
    mean = bin_particles(xy, u, grid, "mean").reshape(-1, 2)
    keep = np.all(np.isfinite(mean), axis=1)
    return pos[keep, 0], pos[keep, 1], mean[keep, 0], mean[keep, 1]
