"""One call from a snapshot (and a reference) to every coarse-grained field, and its summary."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .fields import density_fields, kinematic_fields, stress_fields
from .grid import grid_over
from .kernels import make_kernel

__all__ = ["coarse_grain", "movements_between"]


def movements_between(reference, current, rotations=None) -> np.ndarray:
    """Movements of the particles from ``reference`` to ``current`` (two packings), matched by id.

    Parameters
    ----------
    reference, current : Packing
        Positions at the two instants; every id of ``reference`` must be in ``current``.
    rotations : ndarray, shape (N, 1) or (N, 3), optional
        Rotations of the reference's particles [rad] (default zero).

    Returns
    -------
    ndarray, shape (N, 3) in 2D or (N, 6) in 3D
        ``u = x_current - x_reference`` (to the nearest image when ``current``
        is a periodic cell) and the rotations, rows of ``reference``.

    Raises
    ------
    ParameterError
        Different dimensions, or ids of the reference missing from the current packing.
    """
    if reference.dim != current.dim:
        msg = f"reference is {reference.dim}D and the snapshot {current.dim}D; expected the same particles"
        raise ParameterError(msg)
    order = np.argsort(current.ids, kind="stable")
    pos = np.searchsorted(current.ids[order], reference.ids)
    pos = np.minimum(pos, max(current.n - 1, 0))
    found = current.ids[order][pos] == reference.ids if current.n else np.zeros(reference.n, bool)
    if not found.all():
        k = int(np.flatnonzero(~found)[0])
        msg = (f"reference: particle id {int(reference.ids[k])} is not in the snapshot ({int((~found).sum())} of "
               f"{reference.n} ids missing); expected the same particles at two instants")
        raise ParameterError(msg)
    rows = order[pos]
    # in a periodic cell a particle that crossed a side is a cell length away: its movement is to the nearest
    # image (exact while every particle moved less than half the cell)
    u = current.minimum_image(current.centres[rows] - reference.centres)
    nr = 1 if reference.dim == 2 else 3
    w = np.zeros((reference.n, nr)) if rotations is None else np.asarray(rotations, dtype=float).reshape(reference.n, nr)
    return np.column_stack([u, w])


def coarse_grain(packing, width: float, shape, *, kernel: str = "lucy", contacts=None, forces=None,
                 movements=None, reference=None, box=None, average=(), nq: int = 4,
                 clip: bool = False) -> tuple:
    """Every field the inputs allow, on a grid over the packing's box.

    Parameters
    ----------
    packing : Packing
        The particles (the snapshot).
    width : float
        Kernel width w [length] (Gaussian: standard deviation, cutoff 3w; Lucy: cutoff).
    shape : sequence of int
        Cells along each resolved axis.
    kernel : {"lucy", "gaussian"}
    contacts, forces : Contacts and ndarray, optional
        The snapshot's contacts and forces (:class:`~grainpolar.snapshot.Snapshot`): stress fields.
    movements : ndarray, shape (N, 3|6), optional
        Movements of ``reference``'s particles (or of ``packing``'s, without a reference).
    reference : Packing, optional
        Where the movement fits are made (default ``packing``).
    box : array_like, shape (2 d,), optional
        Region gridded (default ``packing.extent``).
    average : sequence of int
        Axes averaged over.
    nq : int
        Gauss points along each branch vector.
    clip : bool
        Gauss points on the part of the branch vector inside the kernel's
        support (:func:`~grainpolar.coarse.fields.stress_fields`).

    Returns
    -------
    grid : Grid
    fields : dict
        ``solid_fraction``, ``number_density``; ``stress`` (G, 6|18) with
        forces; ``displacement``, ``rotation``, ``strain``, ``fit_valid`` with movements.
    """
    d = packing.dim
    grid = grid_over(packing.extent if box is None else box, shape, d, average)
    k = make_kernel(kernel, width, grid.D)
    fields = dict(density_fields(grid, k, packing))
    if forces is not None:
        fields["stress"] = stress_fields(grid, k, packing, contacts, forces, nq=nq, clip=clip)
    if movements is not None:
        fields.update(kinematic_fields(grid, k, reference if reference is not None else packing, movements))
    return grid, fields


def cg_summary(grid, kernel_name: str, width: float, fields: dict, packing) -> dict:
    """JSON-ready description of a run: grid, kernel, field ranges and the stress integral check."""
    from ..micropolar import component_names
    from .kernels import make_kernel

    k = make_kernel(kernel_name, width, grid.D)
    out = {"dim": packing.dim, "n_particles": int(packing.n), "grid": list(grid.shape),
           "resolved_axes": grid.axis_names(), "lower": grid.lower.tolist(), "upper": grid.upper.tolist(),
           "spacing": grid.spacing.tolist(), "kernel": kernel_name, "width": float(width), "cutoff": k.cutoff,
           "fields": sorted(fields)}
    if packing.is_periodic:
        out["periodic"] = [bool(v) for v in packing.periodic]  # the kernel mass beyond a side counted on the other
    if "stress" in fields:
        integral = fields["stress"].sum(axis=0) * grid.cell_volume * grid.averaged_length
        out["stress_integral"] = {n: float(v) for n, v in zip(component_names(packing.dim), integral)}
    if "fit_valid" in fields:
        out["fit_valid_nodes"] = int(np.count_nonzero(fields["fit_valid"]))
    return out


def read_movement_columns(path, packing) -> np.ndarray:
    """The movements ``ux, uy, rot`` (2D) or ``ux, uy, uz, rx, ry, rz`` (3D) of a grainpolar ``<method>_particles.csv``.

    Rows in the file's order (the packing read from the same file).

    Raises
    ------
    InputFileError
        The file is not a CSV with those columns, or has another row count.
    """
    from ..errors import InputFileError
    from ..results import particle_columns

    d = packing.dim
    want = particle_columns(d)[d + 2: d + 2 + (3 if d == 2 else 6)]
    try:
        import pyarrow.csv as pacsv

        table = pacsv.read_csv(str(path), read_options=pacsv.ReadOptions(), parse_options=pacsv.ParseOptions())
    except Exception as exc:  # noqa: BLE001 - pyarrow's many parse errors, one message
        msg = f"--movements: expected a grainpolar <method>_particles.csv with columns {', '.join(want)} ({exc})"
        raise InputFileError(path, " ".join(msg.split())) from None
    names = {n.strip().lower(): n for n in table.column_names}
    missing = [w for w in want if w not in names]
    if missing:
        msg = (f"--movements: no column {', '.join(missing)}; expected a grainpolar <method>_particles.csv with "
               f"columns {', '.join(want)}")
        raise InputFileError(path, msg)
    U = np.column_stack([table.column(names[w]).to_numpy().astype(float) for w in want])
    if U.shape[0] != packing.n:
        raise InputFileError(path, f"--movements: {U.shape[0]} rows for {packing.n} particles")
    return U
