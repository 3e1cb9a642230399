"""Lagrange elements: shape functions, sides and file node orders."""

import itertools

import numpy as np
import pytest

from grainpolar.errors import ParameterError
from grainpolar.mfem.elements import (
    ELEMENTS,
    MESHIO_CELL_TYPES,
    element,
    element_for,
    local_to_meshio,
    meshio_to_local,
)

ALL = sorted(ELEMENTS, key=lambda n: ELEMENTS[n])
rng = np.random.default_rng(1234)


def random_xi(el, n=50):
    return rng.uniform(-1, 1, (n, el.dim))


@pytest.mark.parametrize("name", ALL)
def test_counts_and_shapes(name):
    el = element(name)
    dim, order = ELEMENTS[name]
    assert (el.dim, el.order, el.n_nodes) == (dim, order, (order + 1) ** dim)
    assert el.ref_nodes.shape == (el.n_nodes, dim)
    xi = random_xi(el, 7)
    assert el.shape(xi).shape == (7, el.n_nodes)
    assert el.grad(xi).shape == (7, el.n_nodes, dim)
    assert el.shape(np.zeros((0, dim))).shape == (0, el.n_nodes)


@pytest.mark.parametrize("name", ALL)
def test_lexicographic_order(name):
    el = element(name)
    t = np.linspace(-1, 1, el.order + 1)
    expected = np.array(list(itertools.product(t, repeat=el.dim)))[:, ::-1]  # x fastest
    np.testing.assert_allclose(el.ref_nodes, expected, atol=1e-15)


@pytest.mark.parametrize("name", ALL)
def test_partition_of_unity(name):
    el = element(name)
    xi = random_xi(el)
    np.testing.assert_allclose(el.shape(xi).sum(axis=1), 1.0, atol=1e-13)
    np.testing.assert_allclose(el.grad(xi).sum(axis=1), 0.0, atol=1e-12)


@pytest.mark.parametrize("name", ALL)
def test_kronecker_property(name):
    el = element(name)
    np.testing.assert_allclose(el.shape(el.ref_nodes), np.eye(el.n_nodes), atol=1e-13)


@pytest.mark.parametrize("name", ALL)
def test_gradient_matches_finite_differences(name):
    el = element(name)
    xi = random_xi(el, 20)
    h = 1e-6
    fd = np.empty((len(xi), el.n_nodes, el.dim))
    for a in range(el.dim):
        e = np.zeros(el.dim)
        e[a] = h
        fd[:, :, a] = (el.shape(xi + e) - el.shape(xi - e)) / (2 * h)
    np.testing.assert_allclose(el.grad(xi), fd, atol=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_reproduces_tensor_polynomials(name):
    """Interpolation at the nodes is exact for every monomial of degree <= p per axis."""
    el = element(name)
    xi = random_xi(el)
    N, G = el.shape(xi), el.grad(xi)
    for powers in itertools.product(range(el.order + 1), repeat=el.dim):
        powers = np.array(powers)
        f_nodes = np.prod(el.ref_nodes**powers, axis=1)
        np.testing.assert_allclose(N @ f_nodes, np.prod(xi**powers, axis=1), atol=1e-12)
        for a in range(el.dim):
            dp = powers.copy()
            dp[a] = max(dp[a] - 1, 0)
            exact = powers[a] * np.prod(xi**dp, axis=1)
            np.testing.assert_allclose(G[:, :, a] @ f_nodes, exact, atol=1e-11)


def test_registry():
    assert set(ELEMENTS) >= {"quad4", "quad9", "quad16", "hex8", "hex27", "hex64"}
    assert element_for(2, 2) is element("quad9")
    assert element_for(3, 3).name == "hex64"
    with pytest.raises(ParameterError, match="unknown element"):
        element("tri3")
    with pytest.raises(ParameterError):
        element_for(2, 4)


def test_bad_xi_shape():
    with pytest.raises(ParameterError, match="xi"):
        element("quad4").shape(np.zeros((3, 3)))


@pytest.mark.parametrize("name", [n for n in ALL if ELEMENTS[n][0] > 1])
def test_sides(name):
    el = element(name)
    fe = el.facet_element
    assert (fe.dim, fe.order) == (el.dim - 1, el.order)
    assert el.side_nodes.shape == (2 * el.dim, fe.n_nodes)
    assert el.side_names == ("left", "right", "bottom", "top", "back", "front")[: 2 * el.dim]
    if el.dim == 2:
        assert el.edges is el.side_nodes
        with pytest.raises(AttributeError):
            el.faces
    else:
        assert el.faces is el.side_nodes
    eta = rng.uniform(-1, 1, (10, el.dim - 1))
    for s in range(el.n_sides):
        axis, sign = el.side_axis[s], el.side_sign[s]
        nodes = el.ref_nodes[el.side_nodes[s]]
        np.testing.assert_array_equal(nodes[:, axis], sign)
        # the facet nodes come in the facet element's own order
        np.testing.assert_array_equal(np.delete(nodes, axis, axis=1), fe.ref_nodes)
        # restricted to the side, the element's shape functions are the facet's
        N = el.shape(el.embed_side(s, eta))
        np.testing.assert_allclose(N[:, el.side_nodes[s]], fe.shape(eta), atol=1e-13)
        off = np.setdiff1d(np.arange(el.n_nodes), el.side_nodes[s])
        np.testing.assert_allclose(N[:, off], 0.0, atol=1e-13)


# ----------------------------------------------------------------------
# file orders, written out from the VTK and gmsh documentation
def _file_ref_coords(el, cell_type):
    """Reference coordinates of the nodes in the file's order."""
    ctype, perm = local_to_meshio(el, "gmsh" if cell_type in ("quad16", "hexahedron64") else "vtk")
    assert ctype == cell_type
    return el.ref_nodes[perm]


QUAD9_VTK = [(-1, -1), (1, -1), (1, 1), (-1, 1), (0, -1), (1, 0), (0, 1), (-1, 0), (0, 0)]
a = 1 / 3
# gmsh: edges follow the counter-clockwise loop; interior like a quad4
QUAD16_GMSH = [(-1, -1), (1, -1), (1, 1), (-1, 1),
               (-a, -1), (a, -1), (1, -a), (1, a), (a, 1), (-a, 1), (-1, a), (-1, -a),
               (-a, -a), (a, -a), (a, a), (-a, a)]  # fmt: skip
# VTK Lagrange: every edge run goes in increasing parameter
QUAD16_VTK = [(-1, -1), (1, -1), (1, 1), (-1, 1),
              (-a, -1), (a, -1), (1, -a), (1, a), (-a, 1), (a, 1), (-1, -a), (-1, a),
              (-a, -a), (a, -a), (-a, a), (a, a)]  # fmt: skip
# vtkTriQuadraticHexahedron parametric coordinates, mapped from [0,1] to [-1,1]
HEX27_VTK = [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1),
             (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1),
             (0, -1, -1), (1, 0, -1), (0, 1, -1), (-1, 0, -1),
             (0, -1, 1), (1, 0, 1), (0, 1, 1), (-1, 0, 1),
             (-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0),
             (-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1), (0, 0, 0)]  # fmt: skip
# gmsh manual, "Node ordering", hexahedron 27
HEX27_GMSH = [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1),
              (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1),
              (0, -1, -1), (-1, 0, -1), (-1, -1, 0), (1, 0, -1), (1, -1, 0), (0, 1, -1),
              (1, 1, 0), (-1, 1, 0), (0, -1, 1), (-1, 0, 1), (1, 0, 1), (0, 1, 1),
              (0, 0, -1), (0, -1, 0), (-1, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 0)]  # fmt: skip


def test_quad_orders():
    np.testing.assert_allclose(_file_ref_coords(element("quad4"), "quad"), QUAD9_VTK[:4])
    np.testing.assert_allclose(_file_ref_coords(element("quad9"), "quad9"), QUAD9_VTK)
    np.testing.assert_allclose(_file_ref_coords(element("quad16"), "quad16"), QUAD16_GMSH, atol=1e-15)
    np.testing.assert_allclose(
        _file_ref_coords(element("quad16"), "VTK_LAGRANGE_QUADRILATERAL"), QUAD16_VTK, atol=1e-15
    )


def test_hex_orders():
    np.testing.assert_allclose(_file_ref_coords(element("hex8"), "hexahedron"), HEX27_VTK[:8])
    np.testing.assert_allclose(_file_ref_coords(element("hex27"), "hexahedron27"), HEX27_VTK)


def test_gmsh_hex27_order_matches_manual():
    from grainpolar.mfem.elements import _gmsh_ijk

    np.testing.assert_array_equal(_gmsh_ijk(3, 2) - 1, HEX27_GMSH)


def test_vtk_lagrange_hex_legacy_swaps_vertical_edges():
    """VTK < 9 / XML < 2.2 swap the edges at (x=1, y=1) and (x=0, y=1)."""
    el = element("hex27")
    _, new = meshio_to_local("VTK_LAGRANGE_HEXAHEDRON", 27, vtk_legacy=False)
    _, old = meshio_to_local("VTK_LAGRANGE_HEXAHEDRON", 27, vtk_legacy=True)
    _, classic = meshio_to_local("hexahedron27", 27)
    np.testing.assert_array_equal(new, classic)
    file_new = el.ref_nodes[np.argsort(new)]
    file_old = el.ref_nodes[np.argsort(old)]
    np.testing.assert_array_equal(file_old[[18, 19]], file_new[[19, 18]])
    keep = np.setdiff1d(np.arange(27), [18, 19])
    np.testing.assert_array_equal(file_old[keep], file_new[keep])


@pytest.mark.parametrize("name", ["quad4", "quad9", "quad16", "hex8", "hex27", "hex64"])
@pytest.mark.parametrize("flavour", ["vtk", "gmsh"])
def test_permutations_invert(name, flavour):
    el = element(name)
    ctype, out = local_to_meshio(el, flavour)
    assert ctype in MESHIO_CELL_TYPES
    el2, inp = meshio_to_local(ctype, el.n_nodes)
    assert el2 is el
    np.testing.assert_array_equal(out[inp], np.arange(el.n_nodes))
    # corners always come first, counter-clockwise (then the top face)
    corner_ref = np.array(HEX27_VTK[:8])[:, : el.dim][: 2**el.dim]
    np.testing.assert_array_equal(el.ref_nodes[out[: 2**el.dim]], corner_ref)


def test_meshio_to_local_rejects():
    with pytest.raises(ParameterError, match="unsupported"):
        meshio_to_local("triangle", 3)
    with pytest.raises(ParameterError):
        meshio_to_local("VTK_LAGRANGE_QUADRILATERAL", 25)
    with pytest.raises(ParameterError):
        local_to_meshio(element("quad4"), "abaqus")
