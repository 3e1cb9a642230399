"""Generate packings: regular lattices and dense random (jammed) packings.

Lattices
--------
:func:`square_lattice`, :func:`hexagonal_lattice`, :func:`simple_cubic_lattice`
and :func:`fcc_lattice` place equal particles so that neighbours touch exactly
(centre distance ``2 R`` to round-off).  The returned box is the lattice's
periodic cell box: it holds one lattice cell per particle, so that
``box volume / N`` is the volume of the Voronoi cell of a lattice site.

Random packings
---------------
:func:`random_packing` (and the dimension-checking wrappers
:func:`random_disks`, :func:`random_spheres`) builds a dense random packing
in a box with rigid walls by soft-particle energy minimisation:

1. the radii are drawn from a :class:`RadiusDistribution` and the particles
   are placed at random in the box (one particle in each of ``N`` randomly
   chosen cells of a grid, uniformly inside its cell, so that the density is
   uniform on scales above the particle size), at a solid fraction below
   jamming;
2. *growth*: the harmonic overlap energy ``E = 1/2 sum delta^2`` of the
   particle-particle and particle-wall overlaps ``delta`` is minimised
   together with a common radius scale factor ``s`` under a small imposed
   pressure ``p`` (the enthalpy ``H = E - Pi ln s``, ``Pi`` proportional to
   ``p``, is minimised by L-BFGS with the analytic gradient): the particles
   grow while the packing can make room for them and stop when it jams,
   i.e. when the overlap energy can no longer be relaxed at a larger size.
   Growth counts as stalled when ``ln s`` changes by less than ``2e-4`` in
   50 iterations;
3. *unloading*: the radii are shrunk by about twice the mean overlap
   (``ln s -= 2 p``), which takes the packing just below its jamming point,
   and ``E`` is minimised at that fixed size until the overlaps are below
   a tenth of the allowed ``overlap``;
4. steps 2-3 are repeated with ``p = 1e-4`` and then ``1e-5`` (instead
   of ``1e-3``); each repeat closes the gaps that the previous unloading
   opened to a tenth, so that the contacts that carried force at jamming end
   with gaps of a few ``1e-5`` of the radii sums;
5. if an overlap above ``overlap`` is left (the settling ran out of
   iterations), all radii are shrunk uniformly to meet it.

With ``solid_fraction`` given, growth stops at that fraction and step 3
settles there (no unloading, no step 4).

With ``init="hex"`` (disks only) step 1 places the particles instead on the
sites of a hexagonal lattice fitted to the box (see :func:`hexagonal_sites`)
and leaves a random fraction ``vacancies`` of the sites empty; equal or
nearly equal disks then jam into a near-crystalline packing (a hexagonal
crystal with scattered vacancies, here and there a small disordered patch)
whose neighbours touch at small gaps, as equal rods crystallise.

The packing ends just below its jamming point, not exactly at it: growth
is stopped when it has slowed down, while the last few tenths of a percent
of solid fraction would take many times longer to reach.

Neighbour lists are Verlet lists from :class:`scipy.spatial.cKDTree`,
rebuilt only when particles have moved more than half a skin distance; the
energy and its gradient are vectorised over pairs (and split over threads).
Everything is reproducible: the same ``seed`` gives identical arrays.

Deposited packings
------------------
:func:`deposited_disks` (and :func:`deposited_spheres`) drops disks (spheres)
one by one into a box with walls and a floor; each rolls down the deposit to
its first stable rest (sequential deposition, Visscher & Bolsterli 1972).  Unlike the jammed packings, every
disk rests on the disks below it (or a wall or the floor) under gravity, so
a packing made this way has a static equilibrium under its own weight with
no tension and a fixed contact network.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.spatial import cKDTree

from ._memory import require_memory
from ._validate import as_array
from .errors import ParameterError
from .packing import Packing

__all__ = [
    "square_lattice",
    "hexagonal_lattice",
    "simple_cubic_lattice",
    "fcc_lattice",
    "RadiusDistribution",
    "random_packing",
    "random_disks",
    "random_spheres",
    "hexagonal_sites",
    "deposited_disks",
    "deposited_spheres",
]


# ======================================================================
# Argument checks
# ======================================================================
def _positive_int(value, name: str) -> int:
    """``value`` as an int >= 1, or a ParameterError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ParameterError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


def _positive_float(value, name: str) -> float:
    """``value`` as a finite float > 0, or a ParameterError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"{name}: expected a finite number > 0, got {value!r}")
    return v


def _check_memory(n: int, bytes_per_particle: float, what: str) -> None:
    """Refuse a request whose arrays would not fit the memory available, before allocating them.

    Parameters
    ----------
    n : int
        Number of particles requested.
    bytes_per_particle : float
        Measured peak memory of the generator per particle [bytes].
    what : str
        The request, for the message (e.g. ``"square_lattice: nx x ny = 1000 x 1000"``).

    Raises
    ------
    ResourceError
        ``"<what> = <n> particles: needs about <X> of memory, <k> times the <Y> available"``.
    """
    require_memory(f"{what} = {n} particles", float(n) * bytes_per_particle)


# Peak memory of the generators per particle [bytes], measured with tracemalloc
# (1e6 lattice sites, 1e5 random disks, 3e4 random spheres) and rounded up.
_LATTICE_BYTES = {"square": 40, "hexagonal": 72, "cubic": 56, "fcc": 80}
_RANDOM_BYTES = {2: 700, 3: 1200}


# ======================================================================
# Lattices
# ======================================================================
def _grid(*counts: int) -> np.ndarray:
    """Integer lattice indices, shape (prod(counts), len(counts)), first index slowest."""
    axes = [np.arange(n, dtype=float) for n in counts]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(counts))


def square_lattice(nx: int, ny: int, radius: float = 0.5) -> Packing:
    """Disks of equal radius on a square lattice, each touching 4 neighbours.

    Parameters
    ----------
    nx, ny : int
        Number of particles along x and y (N = nx ny).
    radius : float
        Disk radius R [length]; the lattice spacing is the diameter 2 R.

    Returns
    -------
    Packing
        Centres ``(R + 2 R i, R + 2 R j)``, box ``(0, 0, 2 R nx, 2 R ny)``
        (area per particle ``(2 R)^2``, solid fraction pi / 4).
    """
    nx, ny = _positive_int(nx, "nx"), _positive_int(ny, "ny")
    r = _positive_float(radius, "radius")
    _check_memory(nx * ny, _LATTICE_BYTES["square"], f"square_lattice: nx x ny = {nx} x {ny}")
    d = 2.0 * r
    centres = (_grid(nx, ny) + 0.5) * d
    return Packing(centres, np.full(nx * ny, r), np.array([0.0, 0.0, nx * d, ny * d]))


def hexagonal_lattice(nx: int, ny: int, radius: float = 0.5) -> Packing:
    """Disks of equal radius on a hexagonal (triangular) lattice.

    Rows are ``sqrt(3) R`` apart and every other row is shifted by ``R``, so
    every interior disk touches 6 neighbours at centre distance ``2 R``.

    Parameters
    ----------
    nx : int
        Disks per row.
    ny : int
        Number of rows (N = nx ny).  Use an even ``ny`` for a box that is a
        periodic cell of the lattice in y as well as in x.
    radius : float
        Disk radius R [length].

    Returns
    -------
    Packing
        Box ``(0, 0, 2 R nx, sqrt(3) R ny)``: area per particle
        ``(sqrt(3) / 2) (2 R)^2``, solid fraction ``pi / (2 sqrt(3))``.  The
        lattice is centred in the box (rows at ``x = R/2 + 2 R i`` and
        ``3 R/2 + 2 R i``, ``y = (j + 1/2) sqrt(3) R``), so the centres are
        inside it but the outermost disks stick out of it: the box is the
        periodic cell, not a container.
    """
    nx, ny = _positive_int(nx, "nx"), _positive_int(ny, "ny")
    r = _positive_float(radius, "radius")
    _check_memory(nx * ny, _LATTICE_BYTES["hexagonal"], f"hexagonal_lattice: nx x ny = {nx} x {ny}")
    d, h = 2.0 * r, math.sqrt(3.0) * r
    ij = _grid(ny, nx)  # row index j slowest, so particles are stored row by row
    row, col = ij[:, 0], ij[:, 1]
    # Even rows at x = (i + 1/4) d, odd rows at (i + 3/4) d: the rows are
    # shifted by exactly R and the lattice is centred in its cell box with
    # every centre inside it.  The offsets are exact binary fractions of d,
    # so the diagonal distance sqrt(R^2 + 3 R^2) = 2 R is exact to round-off.
    x = (col + 0.25 + 0.5 * (row % 2)) * d
    y = (row + 0.5) * h
    return Packing(np.column_stack([x, y]), np.full(nx * ny, r), np.array([0.0, 0.0, nx * d, ny * h]))


def simple_cubic_lattice(nx: int, ny: int, nz: int, radius: float = 0.5) -> Packing:
    """Spheres of equal radius on a simple cubic lattice, each touching 6 neighbours.

    Parameters
    ----------
    nx, ny, nz : int
        Number of particles along x, y and z (N = nx ny nz).
    radius : float
        Sphere radius R [length]; the lattice spacing is 2 R.

    Returns
    -------
    Packing
        First centre at ``(R, R, R)``, box ``(0, 0, 0, 2 R nx, 2 R ny, 2 R nz)``
        (volume per particle ``(2 R)^3``, solid fraction pi / 6).
    """
    nx, ny, nz = (_positive_int(v, k) for v, k in ((nx, "nx"), (ny, "ny"), (nz, "nz")))
    r = _positive_float(radius, "radius")
    _check_memory(nx * ny * nz, _LATTICE_BYTES["cubic"], f"simple_cubic_lattice: nx x ny x nz = {nx} x {ny} x {nz}")
    d = 2.0 * r
    centres = (_grid(nx, ny, nz) + 0.5) * d
    box = np.array([0.0, 0.0, 0.0, nx * d, ny * d, nz * d])
    return Packing(centres, np.full(nx * ny * nz, r), box)


# The 4 sites of the conventional fcc cell, in units of the cell edge.
_FCC_BASIS = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])


def fcc_lattice(nx: int, ny: int, nz: int, radius: float = 0.5) -> Packing:
    """Spheres of equal radius on a face-centred cubic lattice (12 touching neighbours).

    Parameters
    ----------
    nx, ny, nz : int
        Number of cubic cells along x, y and z; each holds 4 spheres
        (N = 4 nx ny nz).
    radius : float
        Sphere radius R [length]; the cubic cell edge is ``a = 2 sqrt(2) R``
        so that the nearest centre distance ``a / sqrt(2)`` is ``2 R``.

    Returns
    -------
    Packing
        Box ``(0, 0, 0, a nx, a ny, a nz)``: volume per particle ``a^3 / 4``,
        solid fraction ``pi / (3 sqrt(2))``.  The sites are shifted by
        ``a / 4`` in each direction so the lattice is centred in its cell box;
        the outermost spheres stick out of it (periodic cell, not a container).
    """
    nx, ny, nz = (_positive_int(v, k) for v, k in ((nx, "nx"), (ny, "ny"), (nz, "nz")))
    r = _positive_float(radius, "radius")
    _check_memory(4 * nx * ny * nz, _LATTICE_BYTES["fcc"], f"fcc_lattice: 4 nx ny nz = 4 x {nx} x {ny} x {nz}")
    a = 2.0 * math.sqrt(2.0) * r
    cells = _grid(nx, ny, nz)
    # Sites in units of a are multiples of 1/4, exact in binary, so the only
    # rounding is the final multiplication by a: distances are 2 R to round-off.
    sites = (cells[:, None, :] + _FCC_BASIS[None, :, :] + 0.25).reshape(-1, 3)
    box = np.array([0.0, 0.0, 0.0, nx * a, ny * a, nz * a])
    return Packing(sites * a, np.full(sites.shape[0], r), box)


_H = math.sqrt(3.0) / 2.0  # row pitch of a hexagonal lattice / its spacing
# A distortion eps of the start lattice opens the bonds of one direction by
# about 0.75 eps once jammed: 1 % distortion costs as much as 4 % more sites.
_DISTORTION_WEIGHT = 4.0


def _hex_layout(lengths: np.ndarray, min_sites: int) -> tuple:
    """The hexagonal lattice of at least ``min_sites`` sites that fits a 2D box best.

    Candidates: rows along x or along y, of ``nu`` sites each or
    alternately ``nu`` and ``nu - 1`` (one shorter), ``nv`` rows.  Fitted
    to the box as a container, a lattice of spacing ``d`` spans
    ``(nu + 1/2) d`` (or ``nu d``) along its rows and ``(1 + (nv - 1) sqrt(3)/2) d``
    across them, so it fits exactly only with two spacings ``d_u``, ``d_v``;
    the cost ``4 |ln(d_v / d_u)| + ln(sites / min_sites)`` weighs this
    distortion (once jammed, a distortion eps opens the bonds of one
    direction by about 0.75 eps) against surplus sites.

    Returns
    -------
    axis : int
        Direction of the rows (0: x, 1: y).
    nu, nv : int
        Sites per (full) row and number of rows.
    short : int
        1 if every other row has ``nu - 1`` sites, else 0.
    """
    best = None
    for axis in (0, 1):
        lu, lv = float(lengths[axis]), float(lengths[1 - axis])
        nu = np.arange(1, 2 * math.ceil(math.sqrt(min_sites * lu / (_H * lv))) + 3)
        for short in (0, 1):
            du = lu / (nu + 0.5 - 0.5 * short)
            ideal = (lv / du - 1.0) / _H + 1.0
            for nv in (np.maximum(np.floor(ideal), 1.0), np.maximum(np.ceil(ideal), 1.0)):
                sites = nu * nv - short * np.floor(nv / 2.0)
                dv = lv / (1.0 + (nv - 1.0) * _H)
                cost = _DISTORTION_WEIGHT * np.abs(np.log(dv / du)) + np.log(np.maximum(sites, 1.0) / min_sites)
                cost[(sites < min_sites) | ((nu < 2) & (short == 1))] = np.inf
                k = int(np.argmin(cost))
                if math.isfinite(cost[k]) and (best is None or cost[k] < best[0]):
                    best = (float(cost[k]), axis, int(nu[k]), int(nv[k]), short)
    return best[1:]


def hexagonal_sites(n: int, box, vacancies: float = 0.0) -> np.ndarray:
    """The hexagonal lattice sites that ``random_packing(..., init="hex")`` starts from.

    The lattice has at least ``n / (1 - vacancies)`` sites and is fitted to
    the box as a container of touching disks would be: outer sites half a
    spacing from the walls, rows (along x or y, whichever fits better)
    alternately shifted by half a spacing.  An exact fit needs slightly
    different spacings along and across the rows; the lattice chosen keeps
    this distortion and the number of surplus sites small together (see
    :func:`_hex_layout`).  The realised vacancy fraction
    ``1 - n / len(sites)`` is therefore at least ``vacancies``, typically
    1-5 percentage points above it (``vacancies=0.03``: 276 disks in the
    7 x 8.1 box get 290 sites, 4.8 %; 2000 disks in a 40 x 40 square 2150
    sites, 7.0 %).  Above about 10 % vacancies the jammed packing loses
    its order (the disks rearrange into the holes).

    Parameters
    ----------
    n : int
        Number of disks to place (N).
    box : array_like, shape (4,)
        ``(x0, y0, x1, y1)`` [length].
    vacancies : float
        Smallest fraction of the sites to leave empty, in [0, 0.5).

    Returns
    -------
    ndarray, shape (M, 2)
        Site coordinates [length], row by row, with ``M >= n / (1 - vacancies)``.
    """
    n = _positive_int(n, "n")
    b = as_array(box, "box", (4,))
    lo, lengths = b[:2], b[2:] - b[:2]
    if not np.all(lengths > 0):
        raise ParameterError(f"box: upper corner {b[2:].tolist()} must exceed lower corner {lo.tolist()}")
    v = float(vacancies)
    if not 0.0 <= v < 0.5:
        raise ParameterError(f"vacancies: expected a fraction of the lattice sites in [0, 0.5), got {vacancies!r}")
    axis, nu, nv, short = _hex_layout(lengths, math.ceil(n / (1.0 - v) - 1e-9))
    lu, lv = lengths[axis], lengths[1 - axis]
    row, col = np.divmod(np.arange(nu * nv), nu)  # row slowest: stored row by row
    keep = ~((row % 2 == 1) & (col == nu - 1)) if short else slice(None)
    row, col = row[keep], col[keep]
    u = (col + 0.5 + 0.5 * (row % 2)) * (lu / (nu + 0.5 - 0.5 * short))
    w = (0.5 + row * _H) * (lv / (1.0 + (nv - 1) * _H))
    sites = np.column_stack([u, w] if axis == 0 else [w, u])
    return lo + sites


# ======================================================================
# Radius distributions
# ======================================================================
@dataclass(frozen=True)
class RadiusDistribution:
    """Distribution of particle radii for :func:`random_packing`.

    Build one with :meth:`mono`, :meth:`uniform` or :meth:`bidisperse`.

    Parameters
    ----------
    kind : {"mono", "uniform", "bidisperse"}
        Family of the distribution.
    r1 : float
        ``mono``: the radius; ``uniform``: the smallest radius;
        ``bidisperse``: the radius of the first species [length].
    r2 : float
        ``uniform``: the largest radius; ``bidisperse``: the radius of the
        second species; ignored for ``mono`` [length].
    fraction : float
        ``bidisperse`` only: number fraction of particles of radius ``r1``,
        in [0, 1].
    """

    kind: str
    r1: float
    r2: float = 0.0
    fraction: float = 0.5

    def __post_init__(self):
        if self.kind not in ("mono", "uniform", "bidisperse"):
            raise ParameterError(f"radii: kind must be 'mono', 'uniform' or 'bidisperse', got {self.kind!r}")
        object.__setattr__(self, "r1", _positive_float(self.r1, "radii: r1"))
        if self.kind == "mono":
            object.__setattr__(self, "r2", self.r1)
            return
        object.__setattr__(self, "r2", _positive_float(self.r2, "radii: r2"))
        if self.kind == "uniform" and self.r2 < self.r1:
            raise ParameterError(f"radii: uniform range needs rmin <= rmax, got ({self.r1}, {self.r2})")
        f = float(self.fraction)
        if not 0.0 <= f <= 1.0:
            raise ParameterError(f"radii: fraction must be in [0, 1], got {self.fraction!r}")
        object.__setattr__(self, "fraction", f)

    @classmethod
    def mono(cls, radius: float) -> "RadiusDistribution":
        """All particles of radius ``radius`` [length]."""
        return cls("mono", radius)

    @classmethod
    def uniform(cls, rmin: float, rmax: float) -> "RadiusDistribution":
        """Radii uniformly distributed in ``[rmin, rmax]`` [length]."""
        return cls("uniform", rmin, rmax)

    @classmethod
    def bidisperse(cls, r1: float, r2: float, fraction: float = 0.5) -> "RadiusDistribution":
        """A number ``fraction`` of particles of radius ``r1``, the others of radius ``r2``."""
        return cls("bidisperse", r1, r2, fraction)

    @property
    def rmin(self) -> float:
        """Smallest possible radius [length]."""
        return min(self.r1, self.r2)

    @property
    def rmax(self) -> float:
        """Largest possible radius [length]."""
        return max(self.r1, self.r2)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` radii, shape (n,) [length].

        A bidisperse sample has exactly ``round(fraction n)`` particles of
        radius ``r1``, in random order.
        """
        if self.kind == "mono":
            return np.full(n, self.r1)
        if self.kind == "uniform":
            return rng.uniform(self.r1, self.r2, n)
        n1 = int(round(self.fraction * n))
        radii = np.where(np.arange(n) < n1, self.r1, self.r2)
        return radii[rng.permutation(n)]


def _sample_radii(radii, n: int, rng: np.random.Generator) -> np.ndarray:
    """Radii, shape (n,), from a distribution, a single number or an explicit array."""
    if isinstance(radii, RadiusDistribution):
        return radii.sample(n, rng)
    if np.ndim(radii) == 0:
        return RadiusDistribution.mono(radii).sample(n, rng)
    if np.ndim(radii) == 1 and np.size(radii) != n:
        msg = (
            f"radii: expected {n} radii, got {np.size(radii)} "
            "(use RadiusDistribution.uniform(rmin, rmax) for a range)"
        )
        raise ParameterError(msg)
    r = as_array(radii, "radii", (n,))
    if not np.all(r > 0):
        raise ParameterError("radii: all radii must be > 0")
    return r.copy()


# ======================================================================
# Soft-particle energy
# ======================================================================
def _dot(u: np.ndarray, v: np.ndarray) -> float:
    """Inner product of two 1-D arrays without BLAS.

    A multithreaded BLAS ``ddot`` hands work to its worker threads; on a
    busy machine one hand-off can stall for a scheduler time slice
    (milliseconds), far more than the product itself costs here.
    """
    return float(np.einsum("i,i->", u, v))


def _volume_factor(dim: int) -> float:
    """``v = c r^d``: pi (disk area) or 4 pi / 3 (sphere volume)."""
    return math.pi if dim == 2 else 4.0 * math.pi / 3.0


@dataclass(frozen=True)
class _Chunk:
    """A slice of the pair list, with indices local to the particle ranges it touches.

    Pairs are sorted by i and particles are ordered in space, so a chunk's
    i and j each fall in a short index range; scattering the forces into
    those ranges (not into arrays of length N) keeps the per-chunk cost
    proportional to the chunk.
    """

    i: np.ndarray  # (P_c,) first particle
    j: np.ndarray  # (P_c,) second particle
    sig0: np.ndarray  # (P_c,) a_i + a_j
    i_loc: np.ndarray  # i - i0
    j_loc: np.ndarray  # j - j0
    i0: int
    ni: int
    j0: int
    nj: int

    @classmethod
    def make(cls, i: np.ndarray, j: np.ndarray, sig0: np.ndarray) -> "_Chunk":
        i0, j0 = int(i.min()), int(j.min())
        ni, nj = int(i.max()) - i0 + 1, int(j.max()) - j0 + 1
        return cls(i, j, sig0, i - i0, j - j0, i0, ni, j0, nj)


class _SoftSystem:
    """Harmonic overlap energy of N particles in a box with rigid walls.

    Internal units: lengths are scaled so that the mean base diameter is 1.
    Positions are stored as X, shape (d, N) (one contiguous row per
    coordinate, which makes the per-pair gathers cheap), in the box
    ``[0, L_q]`` along each axis q.  Radii are ``s a`` with base radii a,
    shape (N,), and a common scale factor s.

    The energy is ``E = 1/2 sum_pairs delta_ij^2 + 1/2 sum_walls delta_iw^2``
    with ``delta_ij = s (a_i + a_j) - |x_j - x_i|`` and
    ``delta_iw = s a_i - (distance from centre i to wall w)``, both counted
    only where positive.

    Parameters
    ----------
    lengths : ndarray, shape (d,)
        Box side lengths L [internal length].
    a : ndarray, shape (N,)
        Base radii [internal length].
    skin : float
        Verlet skin [internal length]: pairs are listed when their gap is
        below ``skin``, and the list stays valid until particles have moved
        (or grown) by half of it.
    pool : ThreadPoolExecutor or None
        Threads over which the chunks of the pair list are shared out.  The
        chunks do not depend on the number of threads and their results are
        summed in a fixed order, so the result does not either.
    """

    _PAIRS_PER_CHUNK = 40_000
    _MAX_CHUNKS = 8

    def __init__(self, lengths: np.ndarray, a: np.ndarray, skin: float, pool: ThreadPoolExecutor | None):
        self.lengths = np.asarray(lengths, dtype=float)
        self.a = a
        self.amax = float(a.max())
        self.skin = float(skin)
        self.pool = pool
        self.n, self.dim = a.size, self.lengths.size
        self._x_ref = None
        self._s_ref = 0.0
        self.n_builds = 0
        self.n_evals = 0

    # ---------------------------------------------------------- pair list
    def _build(self, X: np.ndarray, s: float) -> None:
        """Rebuild the Verlet list of pairs with gap < skin at positions X, scale s."""
        tree = cKDTree(X.T, balanced_tree=False, compact_nodes=False)
        pairs = tree.query_pairs(2.0 * s * self.amax + self.skin, output_type="ndarray")
        i, j = pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)
        # The tree search uses the largest radius for every pair; keep only
        # pairs that can actually touch before the list is rebuilt.
        reach = s * (self.a[i] + self.a[j]) + self.skin
        d2 = sum((X[q, j] - X[q, i]) ** 2 for q in range(self.dim))
        keep = np.flatnonzero(d2 < reach * reach)
        # Sorting by i keeps the gathers and scatters local in memory.
        keep = keep[np.argsort(i[keep], kind="stable")]
        i, j = i[keep], j[keep]
        sig0 = self.a[i] + self.a[j]
        n_chunks = min(self._MAX_CHUNKS, max(1, i.size // self._PAIRS_PER_CHUNK))
        bounds = np.linspace(0, i.size, n_chunks + 1).astype(int)
        self._chunks = [
            _Chunk.make(i[b0:b1], j[b0:b1], sig0[b0:b1]) for b0, b1 in zip(bounds[:-1], bounds[1:]) if b1 > b0
        ]
        # Only particles within a skin of a wall can touch it before the next build.
        wall_reach = s * self.a + self.skin
        self._near_lo = [np.flatnonzero(X[q] < wall_reach) for q in range(self.dim)]
        self._near_hi = [np.flatnonzero(X[q] > self.lengths[q] - wall_reach) for q in range(self.dim)]
        self._x_ref = X.copy()
        self._s_ref = s
        self.n_builds += 1

    def _update_list(self, X: np.ndarray, s: float) -> None:
        """Rebuild the pair list if a pair may have come within reach since the last build."""
        if self._x_ref is not None:
            disp2 = sum((X[q] - self._x_ref[q]) ** 2 for q in range(self.dim))
            # Two particles approach by at most twice the largest move, and
            # growth closes every gap by at most 2 (s - s_ref) a_max.
            moved = 2.0 * math.sqrt(float(disp2.max())) + 2.0 * max(s - self._s_ref, 0.0) * self.amax
            if moved < self.skin:
                return
        self._build(X, s)

    def _map(self, func):
        """``[func(chunk) for chunk in chunks]``, on the pool when there is more than one chunk."""
        if self.pool is not None and len(self._chunks) > 1:
            return list(self.pool.map(func, self._chunks))
        return [func(chunk) for chunk in self._chunks]

    # ------------------------------------------------------------- energy
    def _pair_terms(self, X: np.ndarray, s: float, ch: _Chunk) -> tuple:
        """One chunk's share: (dE/dx_i (d, ni), dE/dx_j (d, nj), E, dE/dln s, sum delta/sigma)."""
        dX = [X[q, ch.j] - X[q, ch.i] for q in range(self.dim)]
        d2 = dX[0] * dX[0]
        for q in range(1, self.dim):
            d2 += dX[q] * dX[q]
        sig = s * ch.sig0
        dist = np.sqrt(d2)
        # Guards the division; exactly coincident centres (a null set) get no force.
        np.maximum(dist, 1e-12, out=dist)
        # c = delta / dist turns the centre-to-centre vector into the
        # repulsive force; it is zero for pairs that do not overlap.
        c = sig / dist
        c -= 1.0
        np.maximum(c, 0.0, out=c)
        delta = c * dist
        g_i = np.empty((self.dim, ch.ni))
        g_j = np.empty((self.dim, ch.nj))
        for q in range(self.dim):
            f = dX[q] * c  # force on j along q; -f on i
            g_i[q] = np.bincount(ch.i_loc, f, ch.ni)
            g_j[q] = np.bincount(ch.j_loc, f, ch.nj)
        return g_i, g_j, 0.5 * _dot(delta, delta), _dot(delta, sig), float(np.sum(delta / sig))

    def evaluate(self, X: np.ndarray, s: float) -> tuple:
        """Energy and its derivatives at positions X, shape (d, N), and scale s.

        Returns
        -------
        energy : float
            E [internal length^2].
        grad : ndarray, shape (d, N)
            dE/dX [internal length].
        virial : float
            dE/d(ln s): ``sum delta_ij s (a_i + a_j)`` over pairs plus
            ``sum delta_iw s a_i`` over walls [internal length^2].
        mean_overlap : float
            ``(sum_pairs delta/sigma + sum_walls delta/(2 r)) / (N d)``, about
            the mean relative overlap of the contacts of an isostatic packing
            (which has N d contacts).
        """
        self.n_evals += 1
        self._update_list(X, s)
        grad = np.zeros((self.dim, self.n))
        energy = virial = eps_sum = 0.0
        for (g_i, g_j, e, v, eps), ch in zip(self._map(lambda ch: self._pair_terms(X, s, ch)), self._chunks):
            grad[:, ch.i0 : ch.i0 + ch.ni] += g_i
            grad[:, ch.j0 : ch.j0 + ch.nj] -= g_j
            energy += e
            virial += v
            eps_sum += eps
        # Walls: the lower one at 0 and the upper one at L_q along each axis.
        for q in range(self.dim):
            for idx, sign in ((self._near_lo[q], -1.0), (self._near_hi[q], 1.0)):
                r = s * self.a[idx]
                gap = X[q, idx] if sign < 0 else self.lengths[q] - X[q, idx]
                delta = np.maximum(r - gap, 0.0)
                grad[q, idx] += sign * delta
                energy += 0.5 * _dot(delta, delta)
                virial += _dot(delta, r)
                eps_sum += float(np.sum(delta / (2.0 * r)))
        return energy, grad, virial, eps_sum / (self.n * self.dim)

    def max_overlap(self, X: np.ndarray, s: float) -> float:
        """Largest relative overlap: delta / (r_i + r_j) over pairs, delta / r_i over walls (0 if none)."""
        self._update_list(X, s)

        def worst_pair(ch):
            d2 = sum((X[q, ch.j] - X[q, ch.i]) ** 2 for q in range(self.dim))
            return float(np.max(1.0 - np.sqrt(d2) / (s * ch.sig0)))

        worst = max([0.0, *self._map(worst_pair)])
        for q in range(self.dim):
            for idx, gap in ((self._near_lo[q], X[q]), (self._near_hi[q], self.lengths[q] - X[q])):
                if idx.size:
                    worst = max(worst, float(np.max(1.0 - gap[idx] / (s * self.a[idx]))))
        return worst


# ======================================================================
# Minimiser
# ======================================================================
class _LBFGS:
    """Limited-memory BFGS on a flat vector, with a capped step and Armijo backtracking.

    SciPy's L-BFGS-B costs far more per iteration than one energy
    evaluation of 1e5 particles, so this lean version is used instead.

    Parameters
    ----------
    fun : callable
        ``fun(z) -> (f, g)``: the objective and its gradient, shape (m,).
    step_cap : callable
        ``step_cap(p) -> t_max``: the largest step length along direction p.
        It keeps particle moves below a fraction of their size, so that the
        minimiser does not jump over contacts and the neighbour list is not
        rebuilt at every step.
    memory : int
        Number of correction pairs kept.
    """

    def __init__(self, fun, step_cap, memory: int):
        self.fun = fun
        self.step_cap = step_cap
        self.memory = memory

    def run(self, z: np.ndarray, max_iter: int, converged) -> tuple:
        """Minimise from z for at most ``max_iter`` iterations.

        ``converged(z, f, g) -> bool`` is asked after every iteration.
        Returns ``(z, f, g, iterations)``.
        """
        f, g = self.fun(z)
        s_hist, y_hist, rho_hist = [], [], []
        it = 0
        for it in range(1, max_iter + 1):
            p = self._direction(g, s_hist, y_hist, rho_hist)
            slope = _dot(g, p)
            if not slope < 0.0:
                # Lost the descent direction (curvature noise): restart.
                s_hist.clear(), y_hist.clear(), rho_hist.clear()
                p = -g
                slope = _dot(g, p)
                if not slope < 0.0:
                    break  # zero gradient: a stationary point
            t = min(1.0, self.step_cap(p))
            while True:
                z_new = z + t * p
                f_new, g_new = self.fun(z_new)
                if f_new <= f + 1e-4 * t * slope or t < 1e-12:
                    break
                t *= 0.5
            s_vec, y_vec = z_new - z, g_new - g
            sy = _dot(s_vec, y_vec)
            if sy > 1e-12 * _dot(y_vec, y_vec):
                s_hist.append(s_vec), y_hist.append(y_vec), rho_hist.append(1.0 / sy)
                if len(s_hist) > self.memory:
                    s_hist.pop(0), y_hist.pop(0), rho_hist.pop(0)
            z, f, g = z_new, f_new, g_new
            if converged(z, f, g):
                break
        return z, f, g, it

    @staticmethod
    def _direction(g, s_hist, y_hist, rho_hist) -> np.ndarray:
        """The two-loop recursion: ``-H g`` with the implicit inverse Hessian H."""
        q = g.copy()
        tmp = np.empty_like(q)  # in-place updates: no temporaries of size m
        alphas = []
        for s_vec, y_vec, rho in zip(reversed(s_hist), reversed(y_hist), reversed(rho_hist)):
            alpha = rho * _dot(s_vec, q)
            alphas.append(alpha)
            q -= np.multiply(y_vec, alpha, out=tmp)
        if s_hist:
            q *= _dot(s_hist[-1], y_hist[-1]) / _dot(y_hist[-1], y_hist[-1])
        else:
            # First step: steepest descent, scaled so the largest move is 1
            # (the step cap then shortens it).
            q /= max(float(np.abs(q).max()), 1e-300)
        for s_vec, y_vec, rho, alpha in zip(s_hist, y_hist, rho_hist, reversed(alphas)):
            beta = rho * _dot(y_vec, q)
            q += np.multiply(s_vec, alpha - beta, out=tmp)
        return np.negative(q, out=q)


# ======================================================================
# Random packing protocol
# ======================================================================
# Protocol constants, in internal units (mean base diameter 1).
_MAX_MOVE = 0.1  # largest move of a particle per L-BFGS step
_MAX_DLNS = 0.01  # largest change of ln s per step
_SKIN = 0.3  # Verlet skin
_MEMORY = 5  # L-BFGS correction pairs (more does not converge faster here)
# Mean relative overlaps imposed by the growth stages: the first grows the
# packing to jamming quickly, each later one closes the gaps that the
# previous unloading opened to a tenth (a few hundred iterations each).
_PRESSURES = (1e-3, 1e-4, 1e-5)
_UNLOAD = 2.0  # after a growth stage, shrink ln s by this times its pressure
_PLATEAU_WINDOW = 50  # iterations between two growth checks
_PLATEAU_DLNS = 2e-4  # change of ln s per window below which growth has stalled
_FORCE_TOL = 1e-3  # net force / mean contact force counted as balanced
_SETTLE_OVERLAP = 0.1  # settle until overlaps are below this fraction of `overlap`
_DEFAULT_MAX_ITER = 5000  # iteration budget of growth and settling together
# Start fractions (below the jamming fractions of fast quenches, ~0.83 and
# ~0.62 with walls): the random start overlaps less and growth is cheap.
_PHI_START = {2: 0.72, 3: 0.50}


def _random_positions(lengths: np.ndarray, a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random centres, shape (d, N), one in each of N randomly chosen cells of a grid.

    Purely uniform (Poisson) positions have density fluctuations on every
    scale, and relaxing the long-wavelength ones dominates the cost of the
    minimisation; one particle per grid cell keeps the positions random at
    the particle scale but the density uniform above it.  Cells are taken in
    grid order, so that particles close in space are mostly close in memory.
    """
    n, dim = a.size, lengths.size
    spacing = (float(np.prod(lengths)) / n) ** (1.0 / dim)
    counts = np.maximum(np.ceil(lengths / spacing).astype(int), 1)
    cells = np.sort(rng.choice(int(np.prod(counts)), size=n, replace=False))
    index = np.stack(np.unravel_index(cells, tuple(counts)))  # (d, N)
    X = (index + rng.uniform(0.0, 1.0, (dim, n))) * (lengths / counts)[:, None]
    # Start clear of the walls where the box allows it.
    for q in range(dim):
        X[q] = np.clip(X[q], np.minimum(a, lengths[q] / 2), np.maximum(lengths[q] - a, lengths[q] / 2))
    return X


def _grow(
    system: _SoftSystem, X: np.ndarray, lns: float, lns_max: float, pressure: float, max_iter: int, on_iter=None
) -> tuple:
    """Grow the particles under a small imposed pressure until the packing jams.

    Minimises ``H = E - Pi ln s`` over the positions and the scale s, with
    ``Pi = N d <sigma^2> p`` and ``p = pressure``: wherever
    ``dE/dln s < Pi`` the packing can still grow, and at the minimum the
    mean relative overlap of the contacts is about p.  Stops when the growth
    stalls (less than ``_PLATEAU_DLNS`` in ln s over ``_PLATEAU_WINDOW``
    iterations), when s reaches ``exp(lns_max)``, or after ``max_iter``
    iterations.

    Parameters
    ----------
    system : _SoftSystem
    X : ndarray, shape (d, N)
        Start positions [internal length].
    lns : float
        Start value of ln s.
    lns_max : float
        Largest ln s wanted (``inf`` to grow until jammed).
    pressure : float
        Imposed mean relative overlap p (dimensionless).
    max_iter : int
        Iteration budget.
    on_iter : callable, optional
        ``on_iter(iterations)`` after every iteration (progress).

    Returns
    -------
    X : ndarray, shape (d, N)
    lns : float
        Final ln s, at most ``lns_max``.
    iterations : int
    """
    n, dim = system.n, system.dim
    root_n = math.sqrt(n)
    pi_target = n * dim * float(np.mean((2.0 * system.a) ** 2)) * pressure
    lns0 = lns
    state = {}

    # The scale enters as mu = sqrt(N) (ln s - ln s0): the curvature of H in
    # ln s is of order N (every contact responds to it), in mu it is of
    # order 1 like in a particle coordinate, which keeps L-BFGS well scaled.
    def fun(z):
        lns = lns0 + z[-1] / root_n
        energy, grad, virial, _ = system.evaluate(z[:-1].reshape(dim, n), math.exp(lns))
        state["dH"] = virial - pi_target
        return energy - pi_target * lns, np.append(grad.ravel(), (virial - pi_target) / root_n)

    def step_cap(p):
        move = float(np.abs(p[:-1]).max())
        t_move = _MAX_MOVE / move if move > 0 else np.inf
        t_scale = _MAX_DLNS * root_n / abs(p[-1]) if p[-1] != 0 else np.inf
        return min(t_move, t_scale)

    history = [0.0]  # mu every _PLATEAU_WINDOW iterations
    count = [0]
    force_tol = _FORCE_TOL * pressure

    def converged(z, h, g):
        count[0] += 1
        if on_iter is not None:
            on_iter(count[0])
        if lns0 + z[-1] / root_n >= lns_max:
            return True
        if count[0] % _PLATEAU_WINDOW == 0:
            history.append(float(z[-1]))
            # Skip the first windows: s first shrinks (the random start
            # overlaps a lot) and the turn from shrinking to growing is no
            # plateau.
            if len(history) > 4 and abs(history[-1] - history[-2]) / root_n < _PLATEAU_DLNS:
                return True
        return float(np.abs(g[:-1]).max()) < force_tol and abs(state["dH"]) < _FORCE_TOL * pi_target

    z0 = np.append(X.ravel(), 0.0)
    z, _, _, it = _LBFGS(fun, step_cap, _MEMORY).run(z0, max_iter, converged)
    return z[:-1].reshape(dim, n).copy(), min(lns0 + z[-1] / root_n, lns_max), it


def _settle(system: _SoftSystem, X: np.ndarray, s: float, overlap: float, max_iter: int, on_iter=None) -> tuple:
    """Minimise E over the positions at fixed radii until no relative overlap exceeds ``overlap``.

    Also stops when the net forces balance (the packing is jammed at this
    size and its overlaps cannot be relaxed) or after ``max_iter``
    iterations.  ``on_iter(iterations)`` is called after every iteration.

    Returns
    -------
    X : ndarray, shape (d, N)
    iterations : int
    max_overlap : float
        Largest relative overlap at the end (see :meth:`_SoftSystem.max_overlap`).
    """
    n, dim = system.n, system.dim
    state = {"iteration": 0}
    # A pair (or wall contact) with relative overlap above `overlap` stores
    # more than this energy: below it no overlap can exceed `overlap`.
    e_floor = 0.5 * (overlap * s * float(system.a.min())) ** 2

    def fun(z):
        energy, grad, _, mean_ov = system.evaluate(z.reshape(dim, n), s)
        state["mean_overlap"] = mean_ov
        return energy, grad.ravel()

    def step_cap(p):
        move = float(np.abs(p).max())
        return _MAX_MOVE / move if move > 0 else np.inf

    def converged(z, e, g):
        state["iteration"] += 1
        if on_iter is not None:
            on_iter(state["iteration"])
        if e <= e_floor:
            return True
        # Many small overlaps can hold more energy than one large one: look
        # at the overlaps themselves now and then (it costs an evaluation).
        if state["iteration"] % 10 == 0 and system.max_overlap(z.reshape(dim, n), s) <= overlap:
            return True
        return float(np.abs(g).max()) < _FORCE_TOL * state["mean_overlap"]

    z, _, _, it = _LBFGS(fun, step_cap, _MEMORY).run(X.ravel(), max_iter, converged)
    X = z.reshape(dim, n).copy()
    return X, it, system.max_overlap(X, s)


#: Iterations between two progress reports of the jamming.
_PROGRESS_EVERY = 20


def _jam(system: _SoftSystem, X: np.ndarray, lns_target: float, overlap: float, max_iter: int,
         progress=None) -> tuple:
    """Grow the packing to jamming (or to ``lns_target``) and relax its overlaps.

    Jammed mode (``lns_target = inf``): for each pressure of ``_PRESSURES``,
    grow under that pressure until growth stalls, unload by shrinking ln s
    by ``_UNLOAD`` times the pressure (about twice the mean overlap, which
    takes the packing just below its jamming point) and settle at that size.
    Target mode: grow under the first pressure up to ``lns_target`` and
    settle there.  ``progress(label, index, total)`` (optional) is called at
    the start of each grow and settle stage (``index`` of ``total`` stages)
    and every :data:`_PROGRESS_EVERY` iterations within one (the label then
    counts the iterations).

    Returns
    -------
    X : ndarray, shape (d, N)
    lns : float
    max_overlap : float
        Largest relative overlap after the last settling.
    """
    used = 0
    # Settling normally takes some tens of iterations; keep a reserve for it.
    reserve = max(1, max_iter // 5)
    pressures = _PRESSURES if math.isinf(lns_target) else _PRESSURES[:1]
    total = 2 * len(pressures)

    def stage(index, label):
        if progress is None:
            return None
        progress(label, index, total)

        def on_iter(it):
            if it % _PROGRESS_EVERY == 0:
                progress(f"{label}: {used + it} iterations", index, total)

        return on_iter

    lns, worst = 0.0, math.inf
    for k, p in enumerate(pressures):
        if lns_target > 0.0:  # else the start is already at the target fraction
            tick = stage(2 * k, f"jamming: grow at p={p:g}")
            X, lns, it = _grow(system, X, lns, lns_target, p, max(1, max_iter - used - reserve), tick)
            used += it
        lns = lns_target if math.isfinite(lns_target) else lns - _UNLOAD * p
        tick = stage(2 * k + 1, f"jamming: settle at p={p:g}")
        X, it, worst = _settle(system, X, math.exp(lns), _SETTLE_OVERLAP * overlap, max(1, max_iter - used), tick)
        used += it
    if progress is not None:
        progress(f"jammed: {used} iterations", total, total)
    return X, lns, worst


def _resolve_seed(seed) -> np.random.Generator:
    """A Generator from an int, None, a SeedSequence or a Generator."""
    try:
        return np.random.default_rng(seed)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"seed: cannot make a random generator from {seed!r} ({exc})") from None


def _default_workers() -> int:
    """Number of CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def random_packing(
    n: int,
    box,
    radii=RadiusDistribution("uniform", 0.4, 0.6),
    *,
    seed=0,
    solid_fraction="jammed",
    fixed: str = "box",
    overlap: float = 1e-3,
    max_iter: int | None = None,
    workers: int | None = None,
    init: str = "random",
    vacancies: float | None = None,
    progress=None,
) -> Packing:
    """A dense random packing of ``n`` disks (2D) or spheres (3D) in a box with rigid walls.

    The particles are placed at random and grown by soft-particle energy
    minimisation until they jam (or reach ``solid_fraction``), then relaxed
    at fixed size until the overlaps are tiny; see the module docstring.

    Parameters
    ----------
    n : int
        Number of particles N.
    box : array_like, shape (2 d,)
        ``(x0, y0, x1, y1)`` or ``(x0, y0, z0, x1, y1, z1)`` [length]; its
        length sets the dimension d.
    radii : RadiusDistribution or float or array_like of shape (N,)
        Particle radii [length]: a distribution to sample, one radius for
        all, or the N radii themselves.  With ``fixed="box"`` only their
        ratios matter (all are scaled by one factor).
    seed : int or numpy.random.Generator or None
        Seed of :func:`numpy.random.default_rng`; the same seed gives
        identical arrays (for the same arguments and library versions).
    solid_fraction : "jammed" or float
        ``"jammed"``: grow until the packing jams.  A number in (0, 1):
        grow only up to this solid fraction (a looser packing); it must
        be below the jamming fraction of the protocol (about 0.83 for
        polydisperse disks and 0.62 for polydisperse spheres in a box with
        walls, a bit less for small N).
    fixed : {"box", "radii"}
        What the final packing keeps exactly.  ``"box"``: the box is
        ``box`` and all radii are scaled by one common factor.  ``"radii"``:
        the radii are the sampled (or given) ones and the box is scaled
        about its lower corner, keeping its aspect ratio.
    overlap : float
        Largest relative overlap allowed in the result: ``delta / (r_i + r_j)``
        for pairs and ``delta / r_i`` for walls, with ``delta`` the overlap
        depth.  The relaxation aims at a tenth of it; if it cannot get there
        (jammed beyond it) the radii are shrunk uniformly to meet it.
    max_iter : int, optional
        Iteration budget of growth and settling together (default 5000; a
        fifth is kept for settling).  Typical runs need 1300-1600.
    workers : int, optional
        Threads for the pair loop (default: the CPUs available).  The result
        does not depend on it.
    init : {"random", "hex"}
        Start positions.  ``"random"``: one particle in each of N random
        cells of a grid (a disordered packing).  ``"hex"`` (disks only): the
        sites of :func:`hexagonal_sites`, a random fraction ``vacancies``
        of them left empty; with radii within about +-0.5 % this gives a
        near-crystalline packing (a hexagonal crystal with vacancies and
        small disordered patches) whose neighbours touch at small gaps.
    vacancies : float, optional
        ``init="hex"`` only: smallest fraction of the lattice sites left
        empty, in [0, 0.5) (default 0.03); the realised fraction is
        ``1 - N / len(hexagonal_sites(n, box, vacancies))``, a little more.
    progress : callable, optional
        ``progress(label, index, total)``: at the start of each of the
        jamming's stages (grow and settle per pressure: ``index`` of
        ``total`` stages done) and every few tens of iterations within one
        (the label counts the iterations).  The library prints nothing; the
        CLI draws a bar from it.  The result does not depend on it.

    Returns
    -------
    Packing
        Centres ``(N, d)``, radii ``(N,)`` and the box; ids ``0..N-1``.  The
        particle order follows a grid, not the random draw order of the radii.

    Raises
    ------
    ParameterError
        Bad arguments, or a ``solid_fraction`` that the packing cannot reach
        without overlaps above ``overlap`` (it jams first).

    Notes
    -----
    The result is a packing just below its jamming point: overlaps are below
    a tenth of ``overlap`` (unless the final shrink was needed), and the
    pairs that carried force at jamming have gaps of a few 1e-5 of
    ``r_i + r_j``.  For 1e4 disks with radii uniform in [0.4, 0.6] the solid
    fraction is about 0.83 (0.61 for 1e4 spheres), with 4.0 (6.0)
    neighbours per particle at gaps up to 1 % of ``r_i + r_j``, 3.7 (5.3)
    up to 0.1 % and 3.5 (5.0) up to 0.01 %; about 4 % (6 %) of the
    particles have fewer than d + 1 neighbours at 1 % (rattlers).  Walls
    lower the solid fraction of small packings.

    Cost is linear in N: a few seconds for 1e4 disks or spheres and under
    a minute for 1e5 disks on 2 cores.

    With ``init="hex"``, ``vacancies=0.03`` and radii uniform in
    ``[0.995, 1.005]``, 276 disks in the 7 x 8.1 box of Chang & Ma's
    example jam at a mean radius of 0.232 with about 700 pairs at gaps up
    to 5 % of ``r_i + r_j`` (2.5 per particle), against about 550 for the
    default disordered start.

    Examples
    --------
    The near-crystalline packing of the paper's example (276 rods, box in inches):

    >>> p = random_disks(276, (0, 0, 7, 8.1), radii=RadiusDistribution.uniform(0.995, 1.005),
    ...                  init="hex", vacancies=0.03, seed=1990)  # doctest: +SKIP
    """
    n = _positive_int(n, "n")
    b = as_array(box, "box", (None,))
    if b.size not in (4, 6):
        raise ParameterError(f"box: expected 4 values (2D) or 6 values (3D), got {b.size}")
    dim = b.size // 2
    lo, lengths = b[:dim], b[dim:] - b[:dim]
    if not np.all(lengths > 0):
        raise ParameterError(f"box: upper corner {b[dim:].tolist()} must exceed lower corner {lo.tolist()}")
    if fixed not in ("box", "radii"):
        raise ParameterError(f"fixed: expected 'box' or 'radii', got {fixed!r}")
    overlap = _positive_float(overlap, "overlap")
    if overlap >= 0.1:
        raise ParameterError(f"overlap: expected a small relative overlap (< 0.1), got {overlap}")
    if isinstance(solid_fraction, str):
        if solid_fraction != "jammed":
            raise ParameterError(f"solid_fraction: expected 'jammed' or a number, got {solid_fraction!r}")
        phi_target = None
    else:
        phi_target = _positive_float(solid_fraction, "solid_fraction")
        if phi_target >= 1.0:
            raise ParameterError(f"solid_fraction: expected a number in (0, 1), got {phi_target}")
    if init not in ("random", "hex"):
        raise ParameterError(f"init: expected 'random' or 'hex', got {init!r}")
    if init == "hex" and dim != 2:
        raise ParameterError("init: 'hex' (a hexagonal lattice start) is for disks (2D); use init='random' for spheres")
    if vacancies is not None and init != "hex":
        raise ParameterError(f"vacancies: only with init='hex' (got init={init!r})")
    max_iter = _DEFAULT_MAX_ITER if max_iter is None else _positive_int(max_iter, "max_iter")
    workers = _default_workers() if workers is None else _positive_int(workers, "workers")
    _check_memory(n, _RANDOM_BYTES[dim], "random_packing: n")
    sites = hexagonal_sites(n, b, 0.03 if vacancies is None else vacancies) if init == "hex" else None
    rng = _resolve_seed(seed)

    radii_in = _sample_radii(radii, n, rng)
    # Internal units: mean diameter 1, box sized for the start fraction.
    unit = 2.0 * float(radii_in.mean())
    a = radii_in / unit
    phi_start = _PHI_START[dim] if phi_target is None else min(_PHI_START[dim], phi_target)
    solid = _volume_factor(dim) * float(np.sum(a**dim))
    scale = (solid / (phi_start * float(np.prod(lengths)))) ** (1.0 / dim)  # internal / user length
    L = lengths * scale
    if sites is None:
        X = _random_positions(L, a, rng)
    else:  # n of the sites, in internal units, kept in row order
        X = ((sites[np.sort(rng.choice(sites.shape[0], n, replace=False))] - lo) * scale).T.copy()
    lns_target = math.inf if phi_target is None else math.log(phi_target / phi_start) / dim

    pool = ThreadPoolExecutor(workers) if workers > 1 else None
    try:
        system = _SoftSystem(L, a, _SKIN, pool)
        X, lns, worst = _jam(system, X, lns_target, overlap, max_iter, progress)
    finally:
        if pool is not None:
            pool.shutdown()

    if worst > overlap:
        if phi_target is not None:
            raise ParameterError(
                f"solid_fraction: {phi_target} is not reachable with overlaps below {overlap} "
                f"(largest relative overlap {worst:.2g}); the packing jams below it, "
                "use solid_fraction='jammed'"
            )
        # Jammed beyond the tolerance: shrink all radii so that the worst
        # overlap becomes overlap/2 (pairs and walls scale alike).
        lns += math.log((1.0 - worst) / (1.0 - 0.5 * overlap))
    s = math.exp(lns)
    if fixed == "box":
        out_scale = 1.0 / scale
        box_out = b.copy()
    else:
        # Internal radius s a must map to the sampled radius a * unit.
        out_scale = unit / s
        box_out = np.concatenate([lo, lo + L * out_scale])
    centres = lo + X.T * out_scale
    radii_out = s * a * out_scale if fixed == "box" else radii_in
    return Packing(centres, radii_out, box_out)


def random_disks(n: int, box, radii=RadiusDistribution("uniform", 0.4, 0.6), **kwargs) -> Packing:
    """:func:`random_packing` for disks: ``box`` must be ``(x0, y0, x1, y1)``."""
    if np.size(box) != 4:
        raise ParameterError(f"box: expected (x0, y0, x1, y1) for disks, got {np.size(box)} values")
    return random_packing(n, box, radii, **kwargs)


def random_spheres(n: int, box, radii=RadiusDistribution("uniform", 0.4, 0.6), **kwargs) -> Packing:
    """:func:`random_packing` for spheres: ``box`` must be ``(x0, y0, z0, x1, y1, z1)``."""
    if np.size(box) != 6:
        raise ParameterError(f"box: expected (x0, y0, z0, x1, y1, z1) for spheres, got {np.size(box)} values")
    return random_packing(n, box, radii, **kwargs)


# ======================================================================
# Sequential deposition under gravity
# ======================================================================
# Support codes of a resting disk besides the disk rows 0..N-1.
_FLOOR, _LEFT_WALL, _RIGHT_WALL = -1, -2, -3
_ANGLE_TOL = 1e-12  # [rad] events this close to the current position happen now
_MAX_MOVES = 10_000  # roll/fall moves of one drop: a drop always descends, this only guards a bug


class _Deposit:
    """The disks deposited so far, in a grid of square cells, and one drop's path.

    The cells have side ``c = 2 r_max`` (no pair of disks touches across more
    than one cell); ``cells[row, col, :]`` holds the rows of the disks whose
    centre is in the cell (-1: free slot) and ``top[col]`` the highest row
    holding a disk, so a drop looks only at the cells next to its path.

    Parameters
    ----------
    n : int
        Number of disks to deposit (sizes the arrays).
    width : float
        Box width W; walls at x = 0 and x = W [length].
    rmax : float
        Largest radius [length].
    mean_area : float
        Mean disk area [length^2], to size the cells' slots (they grow if needed).
    height : float
        Expected deposit height, to size the grid (it grows if needed) [length].
    """

    def __init__(self, n: int, width: float, rmax: float, mean_area: float, height: float):
        self.width = width
        self.rmax = rmax
        self.c = 2.0 * rmax
        self.ncols = max(1, math.ceil(width / self.c))
        cap = math.ceil(2.0 * self.c**2 / mean_area) + 1  # twice the mean count of a full cell
        rows = math.ceil(1.5 * height / self.c) + 4
        self.cells = np.full((rows, self.ncols, cap), -1, dtype=np.int64)
        self.count = np.zeros((rows, self.ncols), dtype=np.int64)
        self.top = np.full(self.ncols, -1, dtype=np.int64)
        self.xyr = np.empty((3, n))  # x, y, r of the disks at rest, by row
        self.x, self.y, self.r = self.xyr  # views
        self.xs: list[float] = []  # the same as Python floats, for scalar use
        self.ys: list[float] = []
        self.rs: list[float] = []
        self.n = 0

    # -------------------------------------------------------------- grid
    def _col(self, x: float) -> int:
        return min(max(int(x // self.c), 0), self.ncols - 1)

    def _row(self, y: float) -> int:
        return max(int(y // self.c), 0)

    def _gather(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """Rows of the disks in cells ``[r0, r1] x [c0, c1]`` (inclusive)."""
        block = self.cells[r0 : r1 + 1, c0 : c1 + 1].ravel()
        return block[block >= 0]

    def add(self, x: float, y: float, r: float) -> None:
        """Store a resting disk."""
        k = self.n
        self.xyr[:, k] = x, y, r
        self.xs.append(x)
        self.ys.append(y)
        self.rs.append(r)
        row, col = self._row(y), self._col(x)
        if row >= self.cells.shape[0]:
            extra = max(row + 1, 2 * self.cells.shape[0]) - self.cells.shape[0]
            self.cells = np.concatenate([self.cells, np.full((extra,) + self.cells.shape[1:], -1, np.int64)])
            self.count = np.concatenate([self.count, np.zeros((extra, self.ncols), np.int64)])
        slot = self.count[row, col]
        if slot == self.cells.shape[2]:  # a crowded cell: double every cell's slots
            more = np.full(self.cells.shape[:2] + (self.cells.shape[2],), -1, np.int64)
            self.cells = np.concatenate([self.cells, more], axis=2)
        self.cells[row, col, slot] = k
        self.count[row, col] = slot + 1
        self.top[col] = max(self.top[col], row)
        self.n = k + 1

    # -------------------------------------------------------------- moves
    def fall(self, x: float, y_from: float, r: float, skip: int) -> tuple[int, float]:
        """Fall vertically from height ``y_from``: the first disk (or the floor) hit.

        Returns
        -------
        k : int
            Row of the disk hit, or ``_FLOOR``.
        y : float
            Centre height at the hit [length].
        """
        reach = r + self.rmax
        c0, c1 = self._col(x - reach), self._col(x + reach)
        hi = int(self.top[c0 : c1 + 1].max())
        if math.isfinite(y_from):
            hi = min(hi, self._row(y_from))
        best, best_y = _FLOOR, r
        while hi >= 0:
            lo = max(hi - 2, 0)
            idx = self._gather(lo, hi, c0, c1)
            if idx.size:
                xk, yk, rk = self.xyr[:, idx]
                h2 = (r + rk) ** 2 - (x - xk) ** 2
                yc = yk + np.sqrt(np.maximum(h2, 0.0))
                yc[(h2 <= 0.0) | (yc > y_from + _ANGLE_TOL * reach) | (idx == skip)] = -np.inf
                m = int(np.argmax(yc))
                if yc[m] > best_y:
                    best, best_y = int(idx[m]), float(yc[m])
            # disks below row lo have centres below lo c: they cannot be hit higher than lo c + reach
            if best_y >= lo * self.c + reach:
                break
            hi = lo - 1
        return best, best_y

    def roll(self, p: int, x: float, y: float, r: float, s: int, skip: int):
        """Roll on disk ``p`` (towards ``s`` = +1: +x, -1: -x) from ``(x, y)`` to the first event.

        The centre moves on the circle of radius ``R = r + r_p`` about disk
        ``p``'s centre, its elevation ``psi`` above ``p``'s horizontal
        decreasing to 0 (the equator, where the disk leaves ``p`` and falls).

        Returns
        -------
        event : int
            A disk row hit, ``_FLOOR``, ``_LEFT_WALL``/``_RIGHT_WALL``, or None (equator reached).
        x, y : float
            The centre at the event [length].
        """
        xp, yp = self.xs[p], self.ys[p]
        R = r + self.rs[p]
        psi0 = math.atan2(y - yp, s * (x - xp))
        psi0 = min(max(psi0, 0.0), 0.5 * math.pi)
        event, psi = None, 0.0
        qf = (r - yp) / R  # the floor at sin(psi) = qf
        if qf >= 0.0:
            event, psi = _FLOOR, math.asin(min(qf, 1.0))
        qw = ((self.width - r - xp) if s > 0 else (xp - r)) / R  # the wall at cos(psi) = qw
        if qw < 1.0:
            pw = math.acos(max(qw, -1.0))
            if pw > psi:
                event, psi = (_RIGHT_WALL if s > 0 else _LEFT_WALL), pw
        reach = r + self.rmax
        xa, xb = (x - reach, xp + R + reach) if s > 0 else (xp - R - reach, x + reach)
        idx = self._gather(self._row(yp - reach), self._row(y + reach), self._col(xa), self._col(xb))
        xk, yk, rk = self.xyr[:, idx]
        a = s * (xk - xp)
        b = yk - yp
        d2 = np.maximum(a * a + b * b, 1e-300)  # the pivot itself (d = 0) is skipped below
        m = (R * R + d2 - (r + rk) ** 2) / (2.0 * R * np.sqrt(d2))  # cos(psi - alpha) at contact
        hit = np.flatnonzero((np.abs(m) <= 1.0) & (idx != p) & (idx != skip))
        if hit.size:
            # the disk enters k's reach at psi = alpha + beta as psi decreases
            entry = np.arctan2(b[hit], a[hit]) + np.arccos(m[hit])
            entry[(entry < 0.0) | (entry > psi0 + _ANGLE_TOL)] = -np.inf
            k = int(np.argmax(entry))
            if entry[k] > psi:
                event, psi = int(idx[hit[k]]), min(float(entry[k]), psi0)
        psi = min(psi, psi0)
        return event, xp + s * R * math.cos(psi), yp + R * math.sin(psi)

    def drop(self, x: float, r: float):
        """Drop a disk of radius ``r`` at ``x`` and follow it to rest.

        Returns
        -------
        (x, y, a, b)
            The resting centre [length] and its two supports (disk rows,
            ``_FLOOR`` twice on the floor, or a disk and a wall).
        """
        y, p, skip, s = math.inf, None, -1, 1
        for _ in range(_MAX_MOVES):
            if p is None:  # falling
                p, y = self.fall(x, y, r, skip)
                if p == _FLOOR:
                    return x, y, _FLOOR, _FLOOR
                s, skip = (1 if x >= self.xs[p] else -1), -1
                continue
            event, x, y = self.roll(p, x, y, r, s, skip)
            if event is None:  # the equator of p: fall from there
                p, skip = None, p
            elif event < 0:  # the floor or a wall stops it: touch it exactly
                if event == _FLOOR:
                    y = r
                else:
                    x = r if event == _LEFT_WALL else self.width - r
                return x, y, p, event
            elif s * (self.xs[event] - x) > 0.0:  # a contact on the far side: at rest
                return x, y, p, event
            else:  # both supports behind: roll on on the new one
                p, skip = event, p
        msg = f"deposition: a drop at x = {x} did not come to rest in {_MAX_MOVES} moves"
        raise RuntimeError(msg)


# Peak memory of deposited_disks per disk [bytes], measured with tracemalloc (2e4 disks: 205), rounded up.
_DEPOSIT_BYTES = 256


def deposited_disks(
    n: int,
    width: float,
    radii=RadiusDistribution("uniform", 0.4, 0.6),
    seed=None,
    progress=None,
    *,
    trials: int = 1,
) -> Packing:
    """Disks deposited one by one under gravity in a box open at the top.

    Sequential deposition after Visscher & Bolsterli (1972): the box has
    vertical walls at ``x = 0`` and ``x = width`` and a floor at ``y = 0``.
    Each disk, its radius drawn from ``radii``, is dropped at a random
    ``x`` (uniform in ``[r, width - r]``), falls vertically onto the
    deposit and rolls down its surface (on one disk at a time, falling
    again where it passes a disk's equator) to the first stable rest: on
    the floor; against a wall and on a disk; or on two disks, its centre
    horizontally between them.  A disk never moves once at rest.  With
    ``trials = k > 1`` each disk is followed from ``k`` random drop points
    and rests at the lowest of the ``k`` rests found (a denser packing).

    The rests are exact tangencies: every disk touches its supports at
    gaps of round-off (``|gap| < 1e-13 (r_i + r_j)``) and overlaps no other
    disk.  Each disk is held by its contacts with the disks deposited before
    it (and the walls and floor) by compressive contact forces alone:
    gravity lies in the cone of their contact normals.  One support is
    below the centre and behind the disk's last roll; the other is below the
    centre on the far side, or (about 5 % of polydisperse disks, under 1 %
    of equal disks) a disk on the far side whose contact is *above* the
    centre, under whose flank the disk came to rest wedged (frictionless, that
    wedge is stable).

    Parameters
    ----------
    n : int
        Number of disks N.
    width : float
        Box width W [length]; must exceed the largest diameter.
    radii : RadiusDistribution or float or array_like of shape (N,)
        Radii [length]: a distribution to sample, one radius for all, or
        the N radii themselves (deposited in that order).
    seed : int or numpy.random.Generator or None
        Seed of :func:`numpy.random.default_rng`; the same seed gives
        identical arrays.
    progress : callable, optional
        ``progress(label, index, total)``: every N/100 disks (``index``
        of ``total = N`` deposited).  The result does not depend on it.
    trials : int
        Drop points tried per disk, k >= 1 (k = 1: plain Visscher-Bolsterli).
        The cost grows as k.

    Returns
    -------
    Packing
        Centres ``(N, 2)`` and radii ``(N,)`` in deposition order (row
        ``i`` rests only on rows ``< i``), ids ``0..N-1``, box
        ``(0, 0, W, H)`` with ``H`` the top of the highest disk.

    Raises
    ------
    ParameterError
        Bad arguments, e.g. ``"width: expected more than the largest
        diameter 2 r_max = 1.2, got 1.0"``.

    Notes
    -----
    Measured for radii uniform in [0.4, 0.6], 2000 disks in width 40 (about
    52 high), seeds 0-9 (k = 16: seeds 0-2):

    ====== ====================== ====================== =====================
    k      ``solid_fraction``     bulk (y in [5, H-10])  coordination at 0.01
    ====== ====================== ====================== =====================
    1      0.759-0.777            0.799-0.806            3.93-3.94
    4      0.794-0.800            0.806-0.811            3.93-3.94
    16     0.802-0.803            0.812-0.815            3.94-3.96
    ====== ====================== ====================== =====================

    ``solid_fraction`` uses the box up to the highest disk, so it counts the
    rough top (the wider the box, the rougher: 2e4 disks, k = 1, give 0.80,
    0.79 and 0.73 in widths 40, 100 and 400, in the bulk 0.80-0.81 for all).
    Equal disks: 0.79 (bulk 0.81) for 2e4 in width 100.  Coordination at
    contact tolerance 0.01 is 3.98-4.00 for 2e4 disks; at 1e-9 (the exact
    tangencies) 3.94-3.97, just under 4, the two supports of every disk
    counted from both sides (a disk on the floor has one disk support or
    none).

    Cost: a Python loop over the disks with O(1) numpy work each (a grid
    of cells ``2 r_max`` wide gives the few disks next to a disk's path):
    about 0.3 s of CPU for 2e3 disks and 3.5-4.5 s for 2e4 disks (k = 1;
    k times that for ``trials = k``), about 200 bytes a disk.

    Examples
    --------
    >>> p = deposited_disks(2000, 40.0, seed=1)  # doctest: +SKIP
    """
    n = _positive_int(n, "n")
    width = _positive_float(width, "width")
    trials = _positive_int(trials, "trials")
    _check_memory(n, _DEPOSIT_BYTES, "deposited_disks: n")
    rng = _resolve_seed(seed)
    r = _sample_radii(radii, n, rng)
    rmax = radii.rmax if isinstance(radii, RadiusDistribution) else float(r.max())
    if not width > 2.0 * rmax:
        msg = f"width: expected more than the largest diameter 2 r_max = {2.0 * rmax:g}, got {width:g}"
        raise ParameterError(msg)
    mean_area = math.pi * float(np.mean(r * r))
    deposit = _Deposit(n, width, rmax, mean_area, n * mean_area / (0.8 * width))
    every = max(1, n // 100)
    for i in range(n):
        ri = float(r[i])
        best = None
        for x in rng.uniform(ri, width - ri, trials):
            rest = deposit.drop(float(x), ri)
            if best is None or rest[1] < best[1]:
                best = rest
        deposit.add(best[0], best[1], ri)
        if progress is not None and (i + 1) % every == 0:
            progress(f"deposition: {i + 1} disks", i + 1, n)
    top = float(np.max(deposit.y + r))
    return Packing(np.column_stack([deposit.x, deposit.y]), r, np.array([0.0, 0.0, width, top]))


_UP = np.array([0.0, 1.0, 0.0])
_GRAVITY = -_UP


def _descent(normals) -> tuple[tuple, tuple]:
    """The motion of a resting-or-rolling sphere under gravity on its active contacts.

    Solves the complementarity problem of the contacts (unit normals ``n_i``
    pointing into the sphere, at most a few): the acceleration
    ``v = g + sum_S lam_i n_i`` with ``n_i . v = 0`` and ``lam_i >= 0`` on the
    contacts ``S`` that stay closed, and ``n_j . v > 0`` (clearly) on the
    others, trying the subsets ``S`` from the smallest.  Plain floats: the
    systems are 3 x 3 at most.

    Parameters
    ----------
    normals : sequence of 3-tuples
        The active contacts' unit normals.

    Returns
    -------
    S : tuple of int
        Indices of the contacts that stay closed.
    v : tuple of 3 floats
        The acceleration per unit gravity; ``(0, 0, 0)`` at rest.
    """
    k = len(normals)
    for size in range(min(k, 3) + 1):
        for S in combinations(range(k), size):
            v = _project(normals, S)
            if v is None:
                continue
            if any(sum(a * b for a, b in zip(normals[j], v)) < 1e-9 for j in range(k) if j not in S):
                continue  # a contact that would not clearly separate stays in S
            if v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < 1e-20:
                return S, (0.0, 0.0, 0.0)
            return S, v
    return tuple(range(k)), (0.0, 0.0, 0.0)  # no descent found: held


def _project(normals, S):
    """``v = g + sum_S lam_i n_i`` with ``n_i . v = 0`` on S, or None if singular or some ``lam_i < 0``."""
    gx, gy, gz = 0.0, -1.0, 0.0
    if not S:
        return gx, gy, gz
    ns = [normals[i] for i in S]
    m = len(ns)
    G = [[sum(a * b for a, b in zip(ns[i], ns[j])) for j in range(m)] for i in range(m)]
    rhs = [ns[i][1] for i in range(m)]  # -n_i . g
    if m == 1:
        lam = [rhs[0] / G[0][0]]
    elif m == 2:
        det = G[0][0] * G[1][1] - G[0][1] * G[1][0]
        if abs(det) < 1e-14:
            return None
        lam = [(rhs[0] * G[1][1] - G[0][1] * rhs[1]) / det, (G[0][0] * rhs[1] - G[1][0] * rhs[0]) / det]
    else:
        (a, b, c), (d, e, f), (g, h, i) = G
        det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
        if abs(det) < 1e-14:
            return None
        r0, r1, r2 = rhs
        lam = [
            (r0 * (e * i - f * h) - b * (r1 * i - f * r2) + c * (r1 * h - e * r2)) / det,
            (a * (r1 * i - f * r2) - r0 * (d * i - f * g) + c * (d * r2 - r1 * g)) / det,
            (a * (e * r2 - r1 * h) - b * (d * r2 - r1 * g) + r0 * (d * h - e * g)) / det,
        ]
    if min(lam) < -1e-12:
        return None
    for l, n in zip(lam, ns):
        gx += l * n[0]
        gy += l * n[1]
        gz += l * n[2]
    return gx, gy, gz


_PLANES = np.array([_FLOOR, -2, -3, -4, -5])  # floor, walls x = 0, x = Lx, z = 0, z = Lz
_PLANE_NORMALS = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


class _SphereDeposit:
    """Spheres at rest in a grid of cubic cells of side ``2 r_max``; one drop's path.

    The vertical axis is y.  A constraint is a sphere row ``>= 0`` (the centre
    stays at distance ``r + r_k`` from it) or a plane: ``_FLOOR``, the walls
    ``-2, -3`` (x = 0, x = Lx) and ``-4, -5`` (z = 0, z = Lz).
    """

    def __init__(self, n: int, lx: float, lz: float, rmax: float, mean_volume: float, height: float):
        self.lx, self.lz, self.rmax = lx, lz, rmax
        self.c = 2.0 * rmax
        self.nx = max(1, math.ceil(lx / self.c))
        self.nz = max(1, math.ceil(lz / self.c))
        cap = math.ceil(2.0 * self.c**3 / mean_volume) + 1
        rows = math.ceil(1.5 * height / self.c) + 4
        self.cells = np.full((rows, self.nx, self.nz, cap), -1, dtype=np.int64)
        self.count = np.zeros((rows, self.nx, self.nz), dtype=np.int64)
        self.top = np.full((self.nx, self.nz), -1, dtype=np.int64)
        self.xyz = np.empty((n, 3))
        self.r = np.empty(n)
        self.n = 0

    def _cx(self, x):
        return min(max(int(x // self.c), 0), self.nx - 1)

    def _cz(self, z):
        return min(max(int(z // self.c), 0), self.nz - 1)

    def _cy(self, y):
        return max(int(y // self.c), 0)

    def _gather(self, lo, hi):
        """Rows of the spheres in the cells covering the box ``lo``-``hi`` (3,)."""
        r0, r1 = self._cy(lo[1]), min(self._cy(hi[1]), self.cells.shape[0] - 1)
        if r1 < r0:
            return np.empty(0, dtype=np.int64)
        block = self.cells[r0 : r1 + 1, self._cx(lo[0]) : self._cx(hi[0]) + 1, self._cz(lo[2]) : self._cz(hi[2]) + 1]
        block = block.ravel()
        return block[block >= 0]

    def add(self, c: np.ndarray, r: float) -> None:
        k = self.n
        self.xyz[k], self.r[k] = c, r
        row, ix, iz = self._cy(c[1]), self._cx(c[0]), self._cz(c[2])
        if row >= self.cells.shape[0]:
            extra = max(row + 1, 2 * self.cells.shape[0]) - self.cells.shape[0]
            self.cells = np.concatenate([self.cells, np.full((extra,) + self.cells.shape[1:], -1, np.int64)])
            self.count = np.concatenate([self.count, np.zeros((extra,) + self.count.shape[1:], np.int64)])
        slot = self.count[row, ix, iz]
        if slot == self.cells.shape[3]:
            self.cells = np.concatenate([self.cells, np.full(self.cells.shape, -1, np.int64)], axis=3)
        self.cells[row, ix, iz, slot] = k
        self.count[row, ix, iz] = slot + 1
        self.top[ix, iz] = max(self.top[ix, iz], row)
        self.n = k + 1

    # ---------------------------------------------------------- constraints
    def _plane(self, w: int, r: float):
        """Plane constraint ``w``: (unit normal into the allowed side, offset h): n . c >= h."""
        if w == _FLOOR:
            return _UP, r
        if w == -2:
            return np.array([1.0, 0.0, 0.0]), r
        if w == -3:
            return np.array([-1.0, 0.0, 0.0]), r - self.lx
        if w == -4:
            return np.array([0.0, 0.0, 1.0]), r
        return np.array([0.0, 0.0, -1.0]), r - self.lz

    def normal(self, w: int, c: np.ndarray, r: float) -> np.ndarray:
        """Unit normal of constraint ``w`` at centre ``c``, pointing into the sphere."""
        if w >= 0:
            d = c - self.xyz[w]
            return d / np.linalg.norm(d)
        return self._plane(w, r)[0]

    # ---------------------------------------------------------- moves
    def fall(self, c: np.ndarray, r: float, skip) -> tuple[int, float]:
        """Fall vertically from ``c``: the first sphere (or the floor) hit and the centre height there."""
        x, y, z = c
        reach = r + self.rmax
        ix0, ix1, iz0, iz1 = self._cx(x - reach), self._cx(x + reach), self._cz(z - reach), self._cz(z + reach)
        hi = int(self.top[ix0 : ix1 + 1, iz0 : iz1 + 1].max())
        if math.isfinite(y):
            hi = min(hi, self._cy(y))
        best, best_y = _FLOOR, r
        while hi >= 0:
            lo = max(hi - 2, 0)
            block = self.cells[lo : hi + 1, ix0 : ix1 + 1, iz0 : iz1 + 1].ravel()
            idx = block[block >= 0]
            if idx.size:
                p = self.xyz[idx]
                h2 = (r + self.r[idx]) ** 2 - (x - p[:, 0]) ** 2 - (z - p[:, 2]) ** 2
                yc = p[:, 1] + np.sqrt(np.maximum(h2, 0.0))
                out = (h2 <= 0.0) | (yc > y + _ANGLE_TOL * reach)
                for w in skip:
                    out |= idx == w
                yc[out] = -np.inf
                m = int(np.argmax(yc))
                if yc[m] > best_y:
                    best, best_y = int(idx[m]), float(yc[m])
            if best_y >= lo * self.c + reach:
                break
            hi = lo - 1
        return best, best_y

    def circle(self, S, c: np.ndarray, r: float):
        """The path of the centre kept on the constraints ``S`` (one sphere, or two constraints).

        Returns
        -------
        (C0, rho, e1, e2, theta0, theta_end, ends) or None
            The path ``C0 + rho (cos t e1 + sin t e2)`` for ``t`` from ``theta0``
            up to ``theta_end`` (height falls as ``t`` grows), and what happens
            at ``theta_end``: the constraint left there, or None (the lowest
            point, a rest).  None when the path is horizontal (held).
        """
        if len(S) == 1:
            (a,) = S
            C0 = self.xyz[a]
            rho = r + self.r[a]
            h = c - C0
            h[1] = 0.0
            nh = np.linalg.norm(h)
            e1 = h / nh if nh > 1e-12 * rho else np.array([1.0, 0.0, 0.0])
            e2 = _GRAVITY
            s0 = min(max(float((c - C0) @ e2) / rho, -1.0), 1.0)
            return C0, rho, e1, e2, math.asin(s0), 0.0, a
        a, b = S
        if a < 0 and b < 0:
            return None  # two walls: a vertical edge, nothing to roll on
        if a < 0:
            a, b = b, a
        ca, Ra = self.xyz[a], r + self.r[a]
        if b >= 0:
            cb, Rb = self.xyz[b], r + self.r[b]
            D = float(np.linalg.norm(cb - ca))
            u = (cb - ca) / D
            t = (Ra * Ra - Rb * Rb + D * D) / (2.0 * D)
            C0 = ca + t * u
        else:
            u, h = self._plane(b, r)
            t = h - float(u @ ca)
            C0 = ca + t * u
        rho2 = Ra * Ra - t * t
        if rho2 <= 0.0:
            return None
        rho = math.sqrt(rho2)
        e1 = np.cross(_UP, u)
        sigma = float(np.linalg.norm(e1))
        if sigma < 1e-9:
            return None  # a horizontal circle: gravity does no work along it
        e1 /= sigma
        e2 = np.cross(u, e1)
        if e2[1] > 0.0:
            e2 = -e2
        w0 = (c - C0) / rho
        if float(w0 @ e1) < 0.0:
            e1 = -e1
        s0 = min(max(float(w0 @ e2), -1.0), 1.0)
        theta0 = math.asin(s0)
        # contact i's force vanishes where sin t = rho u_y / (alpha_j sigma), j the other one
        # (a plane j: alpha infinite, sin t = 0), alpha_j = (C0 - c_j) . u
        end, ends = 0.5 * math.pi, None
        for keep, other in ((a, b), (b, a)):
            if other >= 0:
                alpha = float((C0 - self.xyz[other]) @ u)
                q = rho * u[1] / (alpha * sigma) if abs(alpha) > 1e-300 else math.copysign(math.inf, u[1])
            else:
                q = 0.0
            if s0 + 1e-12 < q <= 1.0:
                te = math.asin(q)
                if te < end:  # q from `other` is where `keep`'s force vanishes: the sphere leaves it
                    end, ends = te, keep
        return C0, rho, e1, e2, theta0, max(end, theta0), ends

    def roll(self, S, c: np.ndarray, r: float):
        """Follow the path on ``S`` to the first event.

        Returns
        -------
        (event, c, leaves)
            ``event``: the obstacle hit (sphere row or plane), or None at the
            path's end; ``c``: the centre there; ``leaves``: at the end, the
            constraint left (None: at rest at the path's lowest point).
        """
        path = self.circle(S, c, r)
        if path is None:
            return None, c, "held"
        C0, rho, e1, e2, t0, t1, ends = path
        reach = r + self.rmax
        lo = C0 - rho - reach
        hi = C0 + rho + reach
        hi[1] = c[1] + reach
        idx = self._gather(lo, hi)
        for w in S:
            idx = idx[idx != w]
        # every obstacle as a zone a cos t + b sin t > m: spheres (within r + r_k) and planes (behind)
        E = np.stack([e1, e2])
        keep = [q for q, w in enumerate(_PLANES) if w not in S]
        nw = _PLANE_NORMALS[keep]
        h = np.array([r, r, r - self.lx, r, r - self.lz])[keep]
        v = self.xyz[idx] - C0
        ab = np.concatenate([v @ E.T, -(nw @ E.T)])
        m = np.concatenate([
            (rho * rho + np.einsum("ij,ij->i", v, v) - (r + self.r[idx]) ** 2) / (2.0 * rho),
            (nw @ C0 - h) / rho,
        ])
        who = np.concatenate([idx, _PLANES[keep]])
        a, b = ab[:, 0], ab[:, 1]
        amp = np.hypot(a, b)
        ok = (amp > 0.0) & (np.abs(m) <= amp)
        event, t = None, t1
        if ok.any():
            a, b, m, amp, who = a[ok], b[ok], m[ok], amp[ok], who[ok]
            entry = np.arctan2(b, a) - np.arccos(np.clip(m / amp, -1.0, 1.0))
            travel = np.mod(entry - t0 + _ANGLE_TOL, 2.0 * np.pi) - _ANGLE_TOL
            travel[travel > t1 - t0] = np.inf
            k = int(np.argmin(travel))
            if math.isfinite(travel[k]):
                event, t = int(who[k]), t0 + max(float(travel[k]), 0.0)
        cnew = C0 + rho * (math.cos(t) * e1 + math.sin(t) * e2)
        return event, cnew, (ends if event is None else None)

    def _snap(self, c: np.ndarray, S, r: float) -> np.ndarray:
        """``c`` with the coordinates fixed by the planes in ``S`` set exactly (no round-off past a wall)."""
        c = c.copy()
        for w in S:
            if w < 0:
                nw, h = self._plane(w, r)
                axis = int(np.argmax(np.abs(nw)))
                c[axis] = h * nw[axis]
        return c

    def drop(self, x: float, z: float, r: float):
        """Drop a sphere at ``(x, z)`` and follow it to rest: (centre (3,), supports tuple)."""
        c = np.array([x, math.inf, z])
        active: list[int] = []
        skip: list[int] = []
        for _ in range(_MAX_MOVES):
            if not active:
                k, y = self.fall(c, r, skip)
                c = np.array([c[0], y, c[2]])
                if k == _FLOOR:
                    return c, (_FLOOR,)
                active, skip = [k], []
            normals = [tuple(self.normal(w, c, r)) for w in active]
            S, v = _descent(normals)
            S = [active[i] for i in S]
            if not any(v):
                if len(S) == 1 and S[0] >= 0:  # balanced on top of one sphere: nudge it off
                    c = c + 1e-9 * r * np.array([1.0, 0.0, 0.0])
                    continue
                return self._snap(c, S, r), tuple(S)
            if not S or all(w < 0 and w != _FLOOR for w in S):  # free, or sliding down walls
                skip, active = list(active), []
                continue
            event, c, leaves = self.roll(S, c, r)
            if event is None:
                if leaves == "held" or leaves is None:
                    return self._snap(c, S, r), tuple(S)
                active = [w for w in S if w != leaves]
                if not active or all(w < 0 for w in active):
                    skip, active = list(S), []
            else:
                active = S + [event]
        msg = f"deposition: a drop at x = {x}, z = {z} did not come to rest in {_MAX_MOVES} moves"
        raise RuntimeError(msg)


# Peak memory of deposited_spheres per sphere [bytes], measured with tracemalloc (3e3 spheres: 130), rounded up.
_DEPOSIT_SPHERE_BYTES = 256


def deposited_spheres(
    n: int,
    width: float,
    radii=RadiusDistribution("uniform", 0.4, 0.6),
    seed=None,
    progress=None,
    *,
    depth: float | None = None,
    trials: int = 1,
) -> Packing:
    """Spheres deposited one by one under gravity (along -y) in a box open at the top.

    The 3D counterpart of :func:`deposited_disks`: walls at ``x = 0``,
    ``x = width``, ``z = 0`` and ``z = depth``, a floor at ``y = 0``.  Each
    sphere is dropped at a random ``(x, z)``, falls vertically onto the
    deposit and moves down it by steepest descent on the spheres (and walls)
    it touches: it rolls on one sphere along a meridian, on two along the
    circle that keeps it touching both, leaves a contact where that
    contact's force would turn to tension, and comes to rest where gravity
    lies in the cone of its contact normals: generically on three spheres
    (or walls) below it, its centre above the triangle of the contacts, or
    on the floor.  The motion at each contact is found by the complementarity
    conditions of the (at most three) active contacts.

    Parameters
    ----------
    n : int
        Number of spheres N.
    width : float
        Box size along x [length]; must exceed the largest diameter.
    radii : RadiusDistribution or float or array_like of shape (N,)
        Radii [length], as for :func:`deposited_disks`.
    seed : int or numpy.random.Generator or None
        Seed of :func:`numpy.random.default_rng`.
    progress : callable, optional
        ``progress(label, index, total)`` every N/100 spheres.
    depth : float, optional
        Box size along z (default: ``width``) [length].
    trials : int
        Drop points tried per sphere, k >= 1; the lowest rest is kept.

    Returns
    -------
    Packing
        Centres ``(N, 3)``, radii ``(N,)`` in deposition order, box
        ``(0, 0, 0, width, H, depth)`` with ``H`` the top of the highest sphere.

    Raises
    ------
    ParameterError
        Bad arguments (``width``/``depth`` not above the largest diameter, ...).

    Notes
    -----
    Measured for radii uniform in [0.4, 0.6], 2000 spheres in an 8 x 8 box
    (about 12 high; seeds 0-2, k = 4: seeds 0-1): solid fraction (box up to
    the highest sphere) 0.511-0.514 for k = 1 and 0.533-0.534 for k = 4, in
    the bulk (y in [3, H - 5]) 0.533-0.536 and 0.549; coordination at
    contact tolerance 0.01 5.48-5.50 (at 1e-9, the exact tangencies,
    5.33-5.36).  The walls of so narrow a box lower the density: 8000 equal
    spheres in a 20 x 20 box fill 0.584 of the box's interior (2 from the
    walls, 3 above the floor and 5 below the top), Visscher & Bolsterli's
    0.582.  Spheres rest on three spheres or walls but for about 1.5 % on
    the floor and 0.5 % on two (the lowest point of a two-contact path).
    About 10 % of the spheres (equal or not) touch an earlier sphere whose
    centre is above theirs: wedged under a neighbour's flank, held by
    compression alone as in 2D (see :func:`deposited_disks`).

    Cost: about 1.4 ms of CPU a sphere (2000 spheres: 2.6-3.3 s; k times
    that for ``trials = k``), about 130 bytes a sphere.

    Examples
    --------
    >>> p = deposited_spheres(2000, 8.0, seed=1)  # doctest: +SKIP
    """
    n = _positive_int(n, "n")
    width = _positive_float(width, "width")
    depth = width if depth is None else _positive_float(depth, "depth")
    trials = _positive_int(trials, "trials")
    _check_memory(n, _DEPOSIT_SPHERE_BYTES, "deposited_spheres: n")
    rng = _resolve_seed(seed)
    r = _sample_radii(radii, n, rng)
    rmax = radii.rmax if isinstance(radii, RadiusDistribution) else float(r.max())
    for value, name in ((width, "width"), (depth, "depth")):
        if not value > 2.0 * rmax:
            msg = f"{name}: expected more than the largest diameter 2 r_max = {2.0 * rmax:g}, got {value:g}"
            raise ParameterError(msg)
    mean_volume = 4.0 / 3.0 * math.pi * float(np.mean(r**3))
    deposit = _SphereDeposit(n, width, depth, rmax, mean_volume, n * mean_volume / (0.55 * width * depth))
    every = max(1, n // 100)
    for i in range(n):
        ri = float(r[i])
        best = None
        for x, z in zip(rng.uniform(ri, width - ri, trials), rng.uniform(ri, depth - ri, trials)):
            centre, _ = deposit.drop(float(x), float(z), ri)
            if best is None or centre[1] < best[1]:
                best = centre
        deposit.add(best, ri)
        if progress is not None and (i + 1) % every == 0:
            progress(f"deposition: {i + 1} spheres", i + 1, n)
    top = float(np.max(deposit.xyz[:, 1] + r))
    return Packing(deposit.xyz, r, np.array([0.0, 0.0, 0.0, width, top, depth]))
