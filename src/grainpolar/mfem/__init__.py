"""Microstructural finite element method (MFEM): geometry layer.

Lagrange elements (:mod:`.elements`), meshes and mesh files (:mod:`.mesh`) and
point location (:mod:`.locate`).
"""

from .elements import ELEMENTS, SIDE_NAMES, LagrangeElement, element, element_for, local_to_meshio, meshio_to_local
from .locate import locate
from .mesh import Facets, Mesh, StructuredGrid, read_mesh, structured_mesh, write_mesh

__all__ = [
    "ELEMENTS",
    "SIDE_NAMES",
    "LagrangeElement",
    "element",
    "element_for",
    "meshio_to_local",
    "local_to_meshio",
    "Mesh",
    "StructuredGrid",
    "Facets",
    "structured_mesh",
    "read_mesh",
    "write_mesh",
    "locate",
]
