"""Tensor-product Lagrange elements on the reference cube ``[-1, 1]^d``.

Elements
--------
Lines (``line2``, ``line3``, ``line4``, used for the edges of quadrilaterals),
quadrilaterals (``quad4``, ``quad9``, ``quad16``) and hexahedra (``hex8``,
``hex27``, ``hex64``) of order 1, 2 and 3 with equally spaced nodes.  The shape
functions are products of 1D Lagrange polynomials through the nodes
``t_a = -1 + 2 a / p``, ``a = 0 .. p``.

Local node ordering
-------------------
Every element numbers its nodes lexicographically with x fastest: the node with
1D indices ``(i, j, k)`` (each in ``0 .. p``) has local index
``i + (p + 1) * j + (p + 1)**2 * k`` and reference coordinates
``(t_i, t_j, t_k)``.  Files use other orders; :func:`meshio_to_local` and
:func:`local_to_meshio` give the permutations.

Sides
-----
The ``2 d`` sides of the reference element are numbered ``2 a`` (``xi_a = -1``)
and ``2 a + 1`` (``xi_a = +1``) for axis ``a``; their names are ``left``,
``right`` (x-, x+), ``bottom``, ``top`` (y-, y+), ``back``, ``front`` (z-, z+).
``side_nodes[s]`` lists the local nodes on side ``s`` in the local order of
``facet_element``, whose reference coordinates are the remaining ``xi``
components in increasing axis order (see :meth:`LagrangeElement.embed_side`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .._validate import as_array
from ..errors import ParameterError

__all__ = [
    "LagrangeElement",
    "ELEMENTS",
    "SIDE_NAMES",
    "element",
    "element_for",
    "meshio_to_local",
    "local_to_meshio",
    "MESHIO_CELL_TYPES",
]

#: Side names in local side order (the first ``2 d`` apply in dimension d).
SIDE_NAMES = ("left", "right", "bottom", "top", "back", "front")

_NAMES = {
    1: {1: "line2", 2: "line3", 3: "line4"},
    2: {1: "quad4", 2: "quad9", 3: "quad16"},
    3: {1: "hex8", 2: "hex27", 3: "hex64"},
}


class LagrangeElement:
    """A tensor-product Lagrange element on ``[-1, 1]^dim``.

    Use :func:`element_for` or :func:`element` rather than the constructor so
    that each element exists once.

    Parameters
    ----------
    dim : int
        Reference dimension, 1, 2 or 3.
    order : int
        Polynomial order per direction, 1, 2 or 3.

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"quad9"``.
    dim, order, n_nodes : int
        Dimension, order ``p`` and number of nodes ``(p + 1)**dim``.
    ref_nodes : ndarray, shape (n_nodes, dim)
        Reference coordinates of the nodes (dimensionless), local order.
    node_ijk : ndarray of int, shape (n_nodes, dim)
        1D node indices ``(i, j, k)`` of each node.
    side_nodes : ndarray of int, shape (2 dim, (p + 1)**(dim - 1))
        Local nodes on each side, in the facet element's local order.
    side_axis : ndarray of int, shape (2 dim,)
        Reference axis normal to each side.
    side_sign : ndarray of float, shape (2 dim,)
        ``-1`` or ``+1``: the value of ``xi[side_axis]`` on the side, which is
        also the direction of the outward reference normal.
    side_names : tuple of str
        ``SIDE_NAMES[: 2 dim]``.
    facet_element : LagrangeElement or None
        The element of dimension ``dim - 1`` and the same order used to
        integrate over a side; ``None`` for lines.
    """

    def __init__(self, dim: int, order: int):
        if dim not in _NAMES or order not in _NAMES[dim]:
            msg = f"no Lagrange element of dimension {dim} and order {order} (dim and order must be 1, 2 or 3)"
            raise ParameterError(msg)
        self.name = _NAMES[dim][order]
        self.dim = dim
        self.order = order
        n1 = order + 1
        self.n_nodes = n1**dim
        self._t = np.linspace(-1.0, 1.0, n1)
        # Monomial coefficients of the 1D Lagrange polynomials: column a holds
        # the coefficients of L_a.  Exact enough for p <= 3 (condition ~ 10).
        self._coef = np.linalg.inv(np.vander(self._t, n1, increasing=True))
        local = np.arange(self.n_nodes)
        self.node_ijk = np.stack([(local // n1**a) % n1 for a in range(dim)], axis=1)
        self.ref_nodes = self._t[self.node_ijk]
        self.side_axis = np.repeat(np.arange(dim), 2)
        self.side_sign = np.tile([-1.0, 1.0], dim)
        fixed = np.where(self.side_sign > 0, order, 0)
        # np.nonzero keeps ascending local order, which is the lexicographic
        # order of the remaining axes: exactly the facet element's order.
        self.side_nodes = np.stack(
            [np.nonzero(self.node_ijk[:, a] == f)[0] for a, f in zip(self.side_axis, fixed)]
        )
        self.side_names = SIDE_NAMES[: 2 * dim]
        self.facet_element = element_for(dim - 1, order) if dim > 1 else None
        for arr in (self.node_ijk, self.ref_nodes, self.side_axis, self.side_sign, self.side_nodes):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return f"LagrangeElement({self.name!r})"

    @property
    def n_sides(self) -> int:
        """Number of sides, ``2 * dim``."""
        return 2 * self.dim

    @property
    def edges(self) -> np.ndarray:
        """Local nodes on the 4 edges of a quadrilateral, shape (4, p + 1)."""
        if self.dim != 2:
            raise AttributeError(f"{self.name}: 'edges' is defined for quadrilaterals; use side_nodes")
        return self.side_nodes

    @property
    def faces(self) -> np.ndarray:
        """Local nodes on the 6 faces of a hexahedron, shape (6, (p + 1)**2)."""
        if self.dim != 3:
            raise AttributeError(f"{self.name}: 'faces' is defined for hexahedra; use side_nodes")
        return self.side_nodes

    # ------------------------------------------------------------------
    # shape functions
    def _basis_1d(self, s: np.ndarray, derivative: bool) -> np.ndarray:
        """1D Lagrange values (or derivatives) at ``s`` (P,), shape (P, p + 1)."""
        n1 = self.order + 1
        # monomials s**m by cumulative products (much cheaper than float powers)
        # (a loop over the few powers: a cumulative product along short rows is slow)
        mono = np.empty((n1, s.shape[0]))
        mono[0] = 1.0
        for k in range(1, n1):
            np.multiply(mono[k - 1], s, out=mono[k])
        if derivative:
            mono[1:] = mono[:-1] * np.arange(1, n1)[:, None]
            mono[0] = 0.0
        return self._coef.T.dot(mono).T

    def _factors(self, xi, derivative: bool) -> list[np.ndarray]:
        """Per-axis 1D factors spread to the nodes, each of shape (P, n_nodes)."""
        return [
            self._basis_1d(xi[:, a], derivative)[:, self.node_ijk[:, a]] for a in range(self.dim)
        ]

    def _check_xi(self, xi) -> np.ndarray:
        return as_array(xi, "xi", (None, self.dim))

    def shape(self, xi) -> np.ndarray:
        """Shape function values.

        Parameters
        ----------
        xi : array_like, shape (P, dim)
            Reference coordinates (dimensionless).

        Returns
        -------
        ndarray, shape (P, n_nodes)
            ``N[p, n]``, the value of shape function ``n`` at point ``p``.
        """
        xi = self._check_xi(xi)
        return _product(self._factors(xi, derivative=False))

    def grad(self, xi) -> np.ndarray:
        """Shape function gradients with respect to the reference coordinates.

        Parameters
        ----------
        xi : array_like, shape (P, dim)
            Reference coordinates (dimensionless).

        Returns
        -------
        ndarray, shape (P, n_nodes, dim)
            ``dN[p, n, a] = d N_n / d xi_a`` at point ``p``.
        """
        return self.shape_and_grad(xi)[1]

    def shape_and_grad(self, xi) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`shape` and :meth:`grad` together, sharing the 1D evaluations.

        Returns
        -------
        N : ndarray, shape (P, n_nodes)
        dN : ndarray, shape (P, n_nodes, dim)
        """
        xi = self._check_xi(xi)
        val = self._factors(xi, derivative=False)
        der = self._factors(xi, derivative=True)
        out = np.empty((xi.shape[0], self.n_nodes, self.dim))
        for a in range(self.dim):
            out[:, :, a] = _product([der[b] if b == a else val[b] for b in range(self.dim)])
        return _product(val), out

    def embed_side(self, side: int, eta) -> np.ndarray:
        """Map facet reference coordinates to this element's reference coordinates.

        Parameters
        ----------
        side : int
            Local side index, ``0 .. 2 dim - 1``.
        eta : array_like, shape (P, dim - 1)
            Reference coordinates on the facet element (dimensionless).

        Returns
        -------
        ndarray, shape (P, dim)
            ``xi`` with ``xi[:, side_axis[side]] = side_sign[side]`` and the other
            components, in increasing axis order, equal to ``eta``.
        """
        if not 0 <= int(side) < self.n_sides:
            raise ParameterError(f"side: expected 0 .. {self.n_sides - 1}, got {side}")
        eta = as_array(eta, "eta", (None, self.dim - 1))
        axis = int(self.side_axis[side])
        others = [a for a in range(self.dim) if a != axis]
        xi = np.empty((eta.shape[0], self.dim))
        xi[:, others] = eta
        xi[:, axis] = self.side_sign[side]
        return xi


def _product(factors: list[np.ndarray]) -> np.ndarray:
    """Elementwise product of equally shaped arrays (no stacked temporary)."""
    out = factors[0].copy()
    for f in factors[1:]:
        out *= f
    return out


@lru_cache(maxsize=None)
def element_for(dim: int, order: int) -> LagrangeElement:
    """The Lagrange element of dimension ``dim`` and order ``order`` (both 1..3)."""
    return LagrangeElement(int(dim), int(order))


#: Registry: element name -> (dim, order).
ELEMENTS = {name: (dim, order) for dim, names in _NAMES.items() for order, name in names.items()}


def element(name: str) -> LagrangeElement:
    """The element registered as ``name`` (``"quad4"``, ..., ``"hex64"``, ``"line2"``, ...)."""
    try:
        dim, order = ELEMENTS[name]
    except KeyError:
        raise ParameterError(f"unknown element {name!r}; known: {', '.join(ELEMENTS)}") from None
    return element_for(dim, order)


# ----------------------------------------------------------------------
# node orders of files (via meshio)
#
# Each generator below returns the 1D index tuples (i, j[, k]) of the nodes
# in a file's order; the permutation to the local order follows from them.


def _corners(dim: int, p: int) -> np.ndarray:
    """Corner ijk in VTK/gmsh order: counter-clockwise bottom face, then top."""
    quad = np.array([[0, 0], [p, 0], [p, p], [0, p]])
    if dim == 1:
        return np.array([[0], [p]])
    if dim == 2:
        return quad
    return np.concatenate([np.c_[quad, np.zeros(4, int)], np.c_[quad, np.full(4, p)]])


def _run(a: np.ndarray, b: np.ndarray, p: int) -> np.ndarray:
    """The p - 1 interior grid points from corner ``a`` towards corner ``b``."""
    s = np.arange(1, p)[:, None]
    return a + s * (b - a) // p


def _vtk_lagrange_index(ijk, p: int, legacy: bool) -> int:
    """Index of node ``ijk`` in VTK's Lagrange ordering (vtkHigherOrder*::PointIndexFromIJK).

    ``legacy`` selects, for hexahedra, the numbering of VTK < 9 and of XML
    files of version < 2.2, which swaps the vertical edges at (x=1, y=1) and
    (x=0, y=1).  meshio writes and reads VTU version 0.1/1.0, so VTK reads
    meshio's files with the legacy numbering.
    """
    dim = len(ijk)
    on = [c in (0, p) for c in ijk]
    nb = sum(on)
    m = p - 1  # interior nodes per edge
    i, j = ijk[0], ijk[1] if dim > 1 else 0
    if dim == 1:
        return (0 if i == 0 else 1) if nb == 1 else 2 + (i - 1)
    corner = (2 if j else 1) if i else (3 if j else 0)
    if nb == dim:
        return corner + (4 if dim == 3 and ijk[2] else 0)
    if dim == 2:
        if nb == 1:
            if not on[0]:
                return 4 + (i - 1) + (2 * m if j else 0)
            return 4 + (j - 1) + (m if i else 3 * m)
        return 4 + 4 * m + (i - 1) + m * (j - 1)
    k = ijk[2]
    off = 8
    if nb == 2:
        if not on[0]:
            return off + (i - 1) + (2 * m if j else 0) + (4 * m if k else 0)
        if not on[1]:
            return off + (j - 1) + (m if i else 3 * m) + (4 * m if k else 0)
        vert = ((3 if j else 1) if i else (2 if j else 0)) if legacy else corner
        return off + 8 * m + (k - 1) + m * vert
    off += 12 * m
    if nb == 1:
        if on[0]:
            return off + (j - 1) + m * (k - 1) + (m * m if i else 0)
        off += 2 * m * m
        if on[1]:
            return off + (i - 1) + m * (k - 1) + (m * m if j else 0)
        off += 2 * m * m
        return off + (i - 1) + m * (j - 1) + (m * m if k else 0)
    off += 6 * m * m
    return off + (i - 1) + m * ((j - 1) + m * (k - 1))


def _vtk_lagrange_ijk(dim: int, p: int, legacy: bool = False) -> np.ndarray:
    """Node ijk in VTK Lagrange order, shape ((p + 1)**dim, dim)."""
    ijk = element_for(dim, p).node_ijk
    vtk = np.array([_vtk_lagrange_index(tuple(int(c) for c in row), p, legacy) for row in ijk])
    out = np.empty_like(ijk)
    out[vtk] = ijk
    return out


# gmsh: hexahedron edges and faces by corner numbers, edges oriented from the
# first to the second corner, face interiors ordered like a quadrilateral
# whose corners are the listed ones (gmsh manual, "Node ordering"; same as
# PETSc's plexgmsh.c).
_GMSH_HEX_EDGES = ((0, 1), (0, 3), (0, 4), (1, 2), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 7), (5, 6), (6, 7))
_GMSH_HEX_FACES = ((0, 3, 2, 1), (0, 1, 5, 4), (0, 4, 7, 3), (1, 2, 6, 5), (2, 3, 7, 6), (4, 5, 6, 7))


def _gmsh_ijk(dim: int, p: int) -> np.ndarray:
    """Node ijk in gmsh order (recursive: corners, edges, faces, interior)."""
    if p == 0:
        return np.zeros((1, dim), int)
    c = _corners(dim, p)
    parts = [c]
    if p == 1:
        return c
    if dim == 1:
        return np.concatenate([c, _run(c[0], c[1], p)])
    if dim == 2:
        parts += [_run(c[e], c[(e + 1) % 4], p) for e in range(4)]
    else:
        parts += [_run(c[a], c[b], p) for a, b in _GMSH_HEX_EDGES]
        sub = _gmsh_ijk(2, p - 2) + 1
        for f0, f1, _, f3 in _GMSH_HEX_FACES:
            u, w = (c[f1] - c[f0]) // p, (c[f3] - c[f0]) // p
            parts.append(c[f0] + sub[:, :1] * u + sub[:, 1:] * w)
    parts.append(_gmsh_ijk(dim, p - 2) + 1)
    return np.concatenate(parts)


# meshio cell type -> (dim, fixed order or None, node-order family)
_MESHIO_TYPES = {
    "line": (1, 1, "vtk"),
    "line3": (1, 2, "vtk"),
    "line4": (1, 3, "gmsh"),
    "quad": (2, 1, "vtk"),
    "quad9": (2, 2, "vtk"),
    "quad16": (2, 3, "gmsh"),
    "hexahedron": (3, 1, "vtk"),
    "hexahedron27": (3, 2, "vtk"),
    "hexahedron64": (3, 3, "gmsh"),
    "VTK_LAGRANGE_CURVE": (1, None, "vtk"),
    "VTK_LAGRANGE_QUADRILATERAL": (2, None, "vtk"),
    "VTK_LAGRANGE_HEXAHEDRON": (3, None, "vtk"),
}

#: meshio cell types that :func:`meshio_to_local` accepts.
MESHIO_CELL_TYPES = tuple(_MESHIO_TYPES)


def _file_ijk(cell_type: str, dim: int, order: int, legacy: bool) -> np.ndarray:
    family = _MESHIO_TYPES[cell_type][2]
    if family == "gmsh":
        return _gmsh_ijk(dim, order)
    # meshio's fixed VTK types (quad9, hexahedron27, ...) follow VTK's classic
    # quadratic cells, which equal the current (non-legacy) Lagrange order.
    return _vtk_lagrange_ijk(dim, order, legacy=legacy and cell_type.startswith("VTK_LAGRANGE"))


def _flat(el: LagrangeElement, ijk: np.ndarray) -> np.ndarray:
    return ijk @ (el.order + 1) ** np.arange(el.dim)


def meshio_to_local(cell_type: str, n_nodes: int, vtk_legacy: bool = True):
    """Element and permutation for a meshio cell block.

    Parameters
    ----------
    cell_type : str
        meshio cell type: ``line``, ``line3``, ``line4``, ``quad``, ``quad9``,
        ``quad16``, ``hexahedron``, ``hexahedron27``, ``hexahedron64`` or
        ``VTK_LAGRANGE_CURVE`` / ``_QUADRILATERAL`` / ``_HEXAHEDRON``.
        ``quad``, ``quad9``, ``hexahedron``, ``hexahedron27`` are in VTK order
        (meshio converts gmsh files to it), ``quad16``, ``hexahedron64``,
        ``line4`` in gmsh order (meshio passes them through), ``VTK_LAGRANGE_*``
        in VTK's Lagrange order.
    n_nodes : int
        Nodes per cell, which gives the order of ``VTK_LAGRANGE_*`` cells.
    vtk_legacy : bool
        For ``VTK_LAGRANGE_HEXAHEDRON``: the edge numbering of VTK XML files of
        version < 2.2 (all that meshio reads and writes) and legacy files of
        version < 5.1.

    Returns
    -------
    element : LagrangeElement
    perm : ndarray of int, shape (n_nodes,)
        ``local_cells = file_cells[:, perm]``.

    Raises
    ------
    ParameterError
        Unsupported type or node count.
    """
    if cell_type not in _MESHIO_TYPES:
        raise ParameterError(
            f"unsupported cell type {cell_type!r}; supported: {', '.join(_MESHIO_TYPES)}"
        )
    dim, order, _ = _MESHIO_TYPES[cell_type]
    if order is None:
        order = round(n_nodes ** (1.0 / dim)) - 1
    if order not in (1, 2, 3) or (order + 1) ** dim != n_nodes:
        raise ParameterError(f"cell type {cell_type!r} with {n_nodes} nodes is not supported")
    el = element_for(dim, order)
    file_to_local = _flat(el, _file_ijk(cell_type, dim, order, vtk_legacy))
    return el, np.argsort(file_to_local)


def local_to_meshio(el: LagrangeElement, flavour: str = "vtk"):
    """meshio cell type and permutation to write cells of element ``el``.

    Parameters
    ----------
    el : LagrangeElement
    flavour : {"vtk", "gmsh"}
        ``"vtk"``: order 1, 2 as ``quad``/``quad9``/``hexahedron``/
        ``hexahedron27``, order 3 as ``VTK_LAGRANGE_*`` (legacy hexahedron
        numbering, matching the VTU version meshio writes); ``"gmsh"``: the
        meshio types ``quad16``/``hexahedron64`` for order 3.

    Returns
    -------
    cell_type : str
    perm : ndarray of int, shape (n_nodes,)
        ``file_cells = local_cells[:, perm]``.
    """
    if flavour not in ("vtk", "gmsh"):
        raise ParameterError(f"flavour: expected 'vtk' or 'gmsh', got {flavour!r}")
    fixed = {
        (1, 1): "line", (1, 2): "line3", (1, 3): "line4",
        (2, 1): "quad", (2, 2): "quad9", (2, 3): "quad16",
        (3, 1): "hexahedron", (3, 2): "hexahedron27", (3, 3): "hexahedron64",
    }  # fmt: skip
    cell_type = fixed[(el.dim, el.order)]
    if flavour == "vtk" and el.order == 3:
        cell_type = ("VTK_LAGRANGE_CURVE", "VTK_LAGRANGE_QUADRILATERAL", "VTK_LAGRANGE_HEXAHEDRON")[el.dim - 1]
    return cell_type, _flat(el, _file_ijk(cell_type, el.dim, el.order, legacy=True))
