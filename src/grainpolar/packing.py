"""The packing: particle centres, radii and the box that holds them."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ._validate import as_array
from .errors import ParameterError

__all__ = ["Packing"]


@dataclass(frozen=True, eq=False)
class Packing:
    """N disks (2D) or spheres (3D).

    Parameters
    ----------
    centres : array_like, shape (N, d)
        Particle centres, d = 2 (disks) or 3 (spheres) [length].
    radii : array_like, shape (N,)
        Particle radii [length], all > 0.
    box : array_like, shape (2 d,), optional
        ``(x0, y0, x1, y1)`` in 2D, ``(x0, y0, z0, x1, y1, z1)`` in 3D.  When
        absent, :attr:`extent` is the bounding box of the particles.
    ids : array_like of int, shape (N,), optional
        User identifiers carried through to the outputs (default ``0..N-1``).
    periodic : bool or sequence of d bool, optional
        Axes along which the box is a periodic cell (LAMMPS ``pp``, a YADE
        periodic cell): contacts across it by minimum image (docs/periodic.md).
        Needs the box.  Default: no axis.

    Notes
    -----
    Particle volume ``v^a`` is the disk area (2D, per unit thickness) or the
    sphere volume (3D).  The particle's share of the assembly
    ``V^a = v^a / n`` with ``n = sum v^a / V`` the solid fraction (eqns 25-26;
    the paper calls ``n`` the porosity).
    """

    centres: np.ndarray
    radii: np.ndarray
    box: np.ndarray | None = None
    ids: np.ndarray | None = field(default=None)
    periodic: tuple | None = None

    def __post_init__(self):
        c = as_array(self.centres, "centres", (None, None))
        if c.shape[1] not in (2, 3):
            msg = f"centres: expected shape (N, 2) or (N, 3), got {c.shape}"
            raise ParameterError(msg)
        r = as_array(self.radii, "radii", (c.shape[0],))
        if r.size and not np.all(r > 0):
            k = int(np.flatnonzero(~(r > 0))[0])
            msg = f"radii: must be > 0, particle {k} has radius {r[k]}"
            raise ParameterError(msg)
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "radii", r)
        if self.box is not None:
            b = as_array(self.box, "box", (2 * c.shape[1],))
            d = c.shape[1]
            if not np.all(b[d:] > b[:d]):
                msg = f"box: upper corner {b[d:].tolist()} must exceed lower corner {b[:d].tolist()}"
                raise ParameterError(msg)
            object.__setattr__(self, "box", b)
        if self.ids is None:
            object.__setattr__(self, "ids", np.arange(c.shape[0]))
        else:
            ids = as_array(self.ids, "ids", (c.shape[0],), dtype=np.int64)
            object.__setattr__(self, "ids", ids)
        flags = np.asarray(False if self.periodic is None else self.periodic)
        if flags.ndim == 0:
            flags = np.full(c.shape[1], flags)
        if flags.shape != (c.shape[1],) or flags.dtype != bool:
            msg = f"periodic: expected True/False or {c.shape[1]} flags (one per axis), got {self.periodic!r}"
            raise ParameterError(msg)
        if flags.any() and self.box is None:
            msg = "periodic: a periodic cell needs the box (its sides are the cell's)"
            raise ParameterError(msg)
        object.__setattr__(self, "periodic", tuple(bool(f) for f in flags))

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of particles N."""
        return self.centres.shape[0]

    def __len__(self) -> int:
        return self.n

    @property
    def dim(self) -> int:
        """Spatial dimension d (2 or 3)."""
        return self.centres.shape[1]

    @property
    def dofs_per_particle(self) -> int:
        """3 for a disk (u1, u2, w3), 6 for a sphere (u1, u2, u3, w1, w2, w3)."""
        return 3 if self.dim == 2 else 6

    @property
    def is_periodic(self) -> bool:
        """Whether the box is periodic along some axis."""
        return any(self.periodic)

    @property
    def period(self) -> np.ndarray:
        """Cell lengths along the periodic axes, 0 along the others, shape (d,) [length]."""
        if not self.is_periodic:
            return np.zeros(self.dim)
        return np.where(self.periodic, self.box[self.dim:] - self.box[: self.dim], 0.0)

    def minimum_image(self, vectors: np.ndarray) -> np.ndarray:
        """Vectors (K, d) brought to their shortest periodic image (unchanged when not periodic)."""
        if not self.is_periodic:
            return vectors
        L = self.period
        per = L > 0
        out = np.array(vectors, dtype=float, copy=True)
        out[:, per] -= L[per] * np.round(out[:, per] / L[per])
        return out

    # -------------------------------------------------------------- geometry
    @cached_property
    def extent(self) -> np.ndarray:
        """The box, or the particles' bounding box (centres +- radii), shape (2 d,).

        Computed once (a packing's arrays are not changed after it is made):
        the supports, loads and reports ask for it again and again, 0.08 s a
        time at a million disks.
        """
        if self.box is not None:
            return self.box
        if self.n == 0:
            return np.zeros(2 * self.dim)
        lo = (self.centres - self.radii[:, None]).min(axis=0)
        hi = (self.centres + self.radii[:, None]).max(axis=0)
        return np.concatenate([lo, hi])

    @property
    def volume(self) -> float:
        """Volume V of the box (area in 2D) [length^d]."""
        e = self.extent
        return float(np.prod(e[self.dim:] - e[: self.dim]))

    @property
    def solid_volumes(self) -> np.ndarray:
        """Solid volume v^a of each particle, shape (N,) [length^d]."""
        if self.dim == 2:
            return np.pi * self.radii**2
        return (4.0 / 3.0) * np.pi * self.radii**3

    @property
    def solid_fraction(self) -> float:
        """n = sum v^a / V (eqn 26)."""
        return float(self.solid_volumes.sum() / self.volume)

    @property
    def particle_volumes(self) -> np.ndarray:
        """V^a = v^a / n, shape (N,); they sum to the box volume V (eqn 25)."""
        return self.solid_volumes / self.solid_fraction

    def subset(self, keep) -> "Packing":
        """The packing restricted to ``keep`` (bool mask or indices), same box, ids kept."""
        keep = np.asarray(keep)
        return Packing(self.centres[keep], self.radii[keep], self.box, self.ids[keep], self.periodic)

    def with_box(self, box) -> "Packing":
        """The same particles in another box (periodic along the same axes)."""
        return Packing(self.centres, self.radii, box, self.ids, self.periodic)

    def __repr__(self) -> str:
        kind = "disks" if self.dim == 2 else "spheres"
        cell = f", periodic={list(self.periodic)}" if self.is_periodic else ""
        return f"Packing({self.n} {kind}, extent={np.round(self.extent, 6).tolist()}{cell})"
