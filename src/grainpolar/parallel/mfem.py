"""MFEM over MPI: each rank sums its own particles into the element stiffness (eqn 58), the ranks add them.

The particle work (contacts, particle tensors, element sums) is what grows
with the packing; the nodal system of a mesh is small (32x32 quad4: 3267
DOFs at a million disks), so rank 0 solves it with the case's solver
(``petsc`` included, on one process) and post-processes, as the serial MFEM.
"""

from __future__ import annotations

import numpy as np

from ..mfem.locate import locate
from ..mfem.mesh import Mesh
from ..mfem.method import _by_moments, element_matrices
from ..packing import Packing
from ..springs import Springs
from .dem import LocalContacts

__all__ = ["local_element_sums", "element_sums"]


def local_element_sums(packing: Packing, lc: LocalContacts, springs: Springs, mesh: Mesh, rotation: bool,
                       kinematics: str = "affine") -> tuple[np.ndarray, np.ndarray]:
    """This rank's share of the element stiffness sums and of the particles per element.

    Returns
    -------
    Ce : ndarray, shape (E, n, n)
    counts : ndarray of int, shape (E,)
    """
    cell, xi = locate(mesh, packing.centres[lc.own])
    shape = mesh.element.shape(xi)
    dshape = None if _by_moments(mesh, kinematics) else mesh.physical_grad(cell, xi)
    own = np.arange(lc.own_start, lc.own_start + lc.n_own)
    Ce = element_matrices(lc.packing, lc.contacts, springs, mesh, cell, xi, shape, dshape, rotation, kinematics,
                          rows=own)
    return Ce, np.bincount(cell, minlength=mesh.num_cells).astype(np.int64)


def element_sums(share: tuple[np.ndarray, np.ndarray], comm) -> tuple[np.ndarray, np.ndarray]:
    """The ranks' shares added: the element stiffness sums and particles per element of the whole packing."""
    from mpi4py import MPI

    Ce, counts = (np.ascontiguousarray(a) for a in share)
    comm.Allreduce(MPI.IN_PLACE, Ce, op=MPI.SUM)
    comm.Allreduce(MPI.IN_PLACE, counts, op=MPI.SUM)
    return Ce, counts
