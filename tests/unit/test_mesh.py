"""Meshes: structured construction, sides, isoparametric map, files, point location."""

import meshio
import numpy as np
import pytest

from grainpolar.errors import MeshError, ParameterError
from grainpolar.mfem import Mesh, locate, read_mesh, structured_mesh, write_mesh

BOX2 = (0.5, -1.0, 2.5, 0.5)
BOX3 = (0.0, 0.0, -1.0, 1.0, 2.0, 0.5)
CASES = [(BOX2, (4, 3)), (BOX3, (2, 3, 2))]
rng = np.random.default_rng(7)


def uniform_points(box, n):
    d = len(box) // 2
    return rng.uniform(box[:d], box[d:], (n, d))


def distorted(mesh, amplitude=0.12):
    """Copy of ``mesh`` with interior nodes moved randomly by up to ``amplitude`` cell widths."""
    h = mesh.structured.spacing / mesh.element.order
    boundary = np.unique(np.concatenate([mesh.side_nodes(s) for s in mesh.element.side_names]))
    move = rng.uniform(-amplitude, amplitude, mesh.nodes.shape) * h
    move[boundary] = 0.0
    return Mesh(mesh.nodes + move, mesh.cells, mesh.element)


# ----------------------------------------------------------------------
# structured meshes
@pytest.mark.parametrize("box, shape", CASES)
@pytest.mark.parametrize("order", [1, 2, 3])
def test_structured_counts_and_numbering(box, shape, order):
    m = structured_mesh(box, shape, order)
    d = len(shape)
    assert m.dim == d and m.element.order == order
    assert m.num_nodes == np.prod([order * n + 1 for n in shape])
    assert m.num_cells == np.prod(shape)
    assert m.cells.shape == (m.num_cells, (order + 1) ** d)
    # shared nodes: no two nodes coincide and every node is used
    assert len(np.unique(np.round(m.nodes, 12), axis=0)) == m.num_nodes
    np.testing.assert_array_equal(np.unique(m.cells), np.arange(m.num_nodes))
    # node 0 is the lower corner, numbering x fastest
    np.testing.assert_allclose(m.nodes[0], box[:d])
    np.testing.assert_allclose(m.nodes[1, 0] - m.nodes[0, 0], (box[d] - box[0]) / (order * shape[0]))
    # cell nodes sit where the isoparametric map puts the reference nodes
    x = m.map(np.repeat(np.arange(m.num_cells), m.element.n_nodes), np.tile(m.element.ref_nodes, (m.num_cells, 1)))
    np.testing.assert_allclose(x, m.nodes[m.cells.ravel()], atol=1e-13)
    # neighbours along x share a full side
    shared = np.intersect1d(m.cells[0], m.cells[1])
    assert shared.size == (order + 1) ** (d - 1)
    np.testing.assert_array_equal(np.sort(m.cells[0, m.element.side_nodes[1]]), shared)
    np.testing.assert_array_equal(np.sort(m.cells[1, m.element.side_nodes[0]]), shared)


def test_structured_rejects_bad_input():
    with pytest.raises(ParameterError):
        structured_mesh((0, 0, 1), (2, 2))
    with pytest.raises(ParameterError):
        structured_mesh((0, 0, 0, 1), (2, 2))
    with pytest.raises(ParameterError):
        structured_mesh((0, 0, 1, 1), (0, 2))
    with pytest.raises(ParameterError):
        structured_mesh((0, 0, 1, 1), (2, 2), order=4)


def test_mesh_validation():
    m = structured_mesh(BOX2, (2, 2))
    with pytest.raises(ParameterError, match="cells"):
        Mesh(m.nodes, m.cells[:, :3], m.element)
    with pytest.raises(ParameterError, match="cells"):
        Mesh(m.nodes[:5], m.cells, m.element)
    with pytest.raises(ParameterError, match="nodes"):
        Mesh(np.c_[m.nodes, m.nodes[:, 0]], m.cells, m.element)
    assert not m.nodes.flags.writeable


@pytest.mark.parametrize("order", [1, 2, 3])
def test_side_nodes_and_facets_2d(order):
    nx, ny = 4, 3
    m = structured_mesh(BOX2, (nx, ny), order)
    el = m.element
    expected = {
        "left": (0, BOX2[0], ny),
        "right": (0, BOX2[2], ny),
        "bottom": (1, BOX2[1], nx),
        "top": (1, BOX2[3], nx),
    }
    for side, (axis, value, n_facets) in expected.items():
        nodes = m.side_nodes(side)
        np.testing.assert_allclose(m.nodes[nodes, axis], value)
        other = m.nodes[:, axis] != value
        assert nodes.size == m.num_nodes - other.sum() == order * (ny if axis == 0 else nx) + 1
        f = m.side_facets(side)
        assert f.nodes.shape == (n_facets, order + 1)
        np.testing.assert_array_equal(f.nodes, m.cells[f.cell[:, None], el.side_nodes[f.local_side]])
        np.testing.assert_allclose(m.nodes[f.nodes, axis], value)
        np.testing.assert_array_equal(np.unique(f.nodes), nodes)
        # structured cells are axis-aligned, so global and local sides agree
        assert {el.side_names[s] for s in f.local_side} == {side}
    with pytest.raises(ParameterError, match="side"):
        m.side_nodes("front")


def test_side_facets_3d():
    nx, ny, nz = 2, 3, 2
    m = structured_mesh(BOX3, (nx, ny, nz), order=2)
    counts = {"left": ny * nz, "right": ny * nz, "bottom": nx * nz, "top": nx * nz, "back": nx * ny, "front": nx * ny}
    for side, n in counts.items():
        f = m.side_facets(side)
        assert f.nodes.shape == (n, 9)
        assert np.array_equal(np.unique(f.nodes), m.side_nodes(side))


def test_side_facets_of_a_rotated_cell():
    """A cell whose local numbering is rotated still reports its side on the box side."""
    m = structured_mesh((0, 0, 1, 1), (1, 1), order=2)
    ijk = m.element.node_ijk
    rot = (2 - ijk[:, 1]) + 3 * ijk[:, 0]  # local node -> node of the rotated numbering
    r = Mesh(m.nodes, m.cells[:, rot], m.element)
    assert np.all(np.linalg.det(r.jacobian([0], [[0.0, 0.0]])) > 0)
    f = r.side_facets("left")
    assert f.nodes.shape == (1, 3)
    np.testing.assert_allclose(r.nodes[f.nodes, 0], 0.0)
    assert f.local_side[0] != 0


# ----------------------------------------------------------------------
# isoparametric map
@pytest.mark.parametrize("box, shape", CASES)
def test_jacobian_structured(box, shape):
    m = structured_mesh(box, shape, order=2)
    d = len(shape)
    h = (np.array(box[d:]) - box[:d]) / shape
    cells = rng.integers(0, m.num_cells, 20)
    xi = rng.uniform(-1, 1, (20, d))
    np.testing.assert_allclose(m.jacobian(cells, xi), np.broadcast_to(np.diag(h / 2), (20, d, d)), atol=1e-13)


@pytest.mark.parametrize("box, shape", CASES)
@pytest.mark.parametrize("order", [1, 2, 3])
def test_physical_grad_on_distorted_mesh(box, shape, order):
    m = distorted(structured_mesh(box, shape, order))
    cells = rng.integers(0, m.num_cells, 30)
    xi = rng.uniform(-1, 1, (30, m.dim))
    dN = m.physical_grad(cells, xi)
    assert dN.shape == (30, m.element.n_nodes, m.dim)
    # the gradient of the interpolated coordinates is the identity
    X = m.nodes[m.cells[cells]]
    eye = np.broadcast_to(np.eye(m.dim), (30, m.dim, m.dim))
    np.testing.assert_allclose(np.einsum("pni,pnj->pij", X, dN), eye, atol=1e-11)
    # chain rule against finite differences of the shape functions along xi
    h = 1e-6
    J = m.jacobian(cells, xi)
    for a in range(m.dim):
        e = np.zeros(m.dim)
        e[a] = h
        fd = (m.element.shape(xi + e) - m.element.shape(xi - e)) / (2 * h)
        np.testing.assert_allclose(np.einsum("pni,pi->pn", dN, J[:, :, a]), fd, atol=1e-6)


def test_physical_grad_degenerate_cell():
    m = structured_mesh((0, 0, 1, 1), (1, 1))
    flat = Mesh(np.c_[m.nodes[:, 0], np.zeros(4)], m.cells, m.element)
    with pytest.raises(MeshError, match="singular"):
        flat.physical_grad([0], [[0.0, 0.0]])


# ----------------------------------------------------------------------
# point location
@pytest.mark.parametrize("box, shape", CASES)
@pytest.mark.parametrize("order", [1, 3])
def test_locate_structured(box, shape, order):
    m = structured_mesh(box, shape, order)
    pts = uniform_points(box, 500)
    cell, xi = locate(m, pts)
    assert cell.shape == (500,) and xi.shape == (500, m.dim)
    assert np.all(np.abs(xi) <= 1 + 1e-12)
    np.testing.assert_allclose(m.map(cell, xi), pts, atol=1e-12)


def test_locate_structured_edges_and_boundary():
    m = structured_mesh((0, 0, 2, 1), (2, 1))
    pts = np.array([[1.0, 0.5], [1.0, 0.0], [0.0, 0.0], [2.0, 1.0], [2.0, 0.3], [0.7, 1.0]])
    cell, xi = locate(m, pts)
    # shared edge x = 1 -> the upper cell; the outer boundary -> its boundary cell
    np.testing.assert_array_equal(cell, [1, 1, 0, 1, 1, 0])
    np.testing.assert_allclose(xi[:2, 0], -1.0)
    np.testing.assert_allclose(m.map(cell, xi), pts, atol=1e-14)
    # the same points through the general path land in a cell that holds them
    general = Mesh(m.nodes, m.cells, m.element)
    cell_g, xi_g = locate(general, pts)
    np.testing.assert_allclose(general.map(cell_g, xi_g), pts, atol=1e-12)


@pytest.mark.parametrize("box, shape", CASES)
def test_locate_outside_raises(box, shape):
    for m in (structured_mesh(box, shape), distorted(structured_mesh(box, shape))):
        d = m.dim
        pts = uniform_points(box, 10)
        pts[[2, 5], 0] = box[d] + 0.1
        pts[7] = np.array(box[:d]) - 1e-6
        with pytest.raises(MeshError, match="3 of 10 point"):
            locate(m, pts)


def test_locate_tolerance():
    m = structured_mesh((0, 0, 1, 1), (2, 2))
    cell, xi = locate(m, [[1 + 1e-12, 0.25]])
    assert cell[0] == 1
    with pytest.raises(MeshError):
        locate(m, [[1 + 1e-6, 0.25]])
    with pytest.raises(ParameterError):
        locate(m, [[0.5, 0.5]], tol=-1)
    assert locate(m, np.zeros((0, 2)))[0].shape == (0,)


@pytest.mark.parametrize(
    "box, shape, order, suffix",
    [(BOX2, (5, 4), 2, ".vtu"), (BOX2, (5, 4), 2, ".msh"), (BOX3, (3, 3, 2), 1, ".vtu"), (BOX3, (3, 3, 2), 1, ".msh")],
)
def test_locate_on_distorted_mesh_from_file(tmp_path, box, shape, order, suffix):
    m = distorted(structured_mesh(box, shape, order), amplitude=0.2)
    path = tmp_path / f"distorted{suffix}"
    write_mesh(path, m)
    r = read_mesh(path)
    assert r.structured is None
    np.testing.assert_allclose(r.nodes, m.nodes, atol=1e-14)
    np.testing.assert_array_equal(r.cells, m.cells)
    pts = np.vstack([uniform_points(box, 400), r.nodes[::7]])  # nodes are on shared sides
    cell, xi = locate(r, pts)
    assert np.all(np.abs(xi) <= 1 + 1e-9)
    np.testing.assert_allclose(r.map(cell, xi), pts, atol=1e-10)


def test_locate_graded_mesh_needs_second_pass():
    """A big cell among many small ones is not among the k nearest centres."""
    x = np.r_[np.linspace(0, 1, 41), 11.0]
    m = structured_mesh((0, 0, 1, 1), (40, 1))
    nodes = np.c_[np.tile(x, 2), np.repeat([0.0, 1.0], 42)]
    cells = np.c_[np.arange(41), np.arange(1, 42), np.arange(42, 83), np.arange(43, 84)]
    g = Mesh(nodes, cells, m.element)
    pts = np.array([[1.05, 0.5], [0.5, 0.2]])
    cell, xi = locate(g, pts, k=4)
    assert cell[0] == 40
    np.testing.assert_allclose(g.map(cell, xi), pts, atol=1e-12)


# ----------------------------------------------------------------------
# files
@pytest.mark.parametrize("box, shape", CASES)
@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("suffix", [".vtu", ".msh"])
def test_roundtrip(tmp_path, box, shape, order, suffix):
    m = distorted(structured_mesh(box, shape, order))
    path = tmp_path / f"m{suffix}"
    u = np.sin(m.nodes)
    write_mesh(path, m, point_data={"u": u, "s": m.nodes[:, 0]}, cell_data={"id": np.arange(m.num_cells)})
    r = read_mesh(path)
    assert r.element is m.element
    np.testing.assert_allclose(r.nodes, m.nodes, atol=1e-14)
    np.testing.assert_array_equal(r.cells, m.cells)
    raw = meshio.read(path, file_format="vtu" if suffix == ".vtu" else "gmsh")
    np.testing.assert_allclose(raw.point_data["u"][:, : m.dim], u)
    if m.dim == 2:  # vectors padded for ParaView
        np.testing.assert_array_equal(raw.point_data["u"][:, 2], 0.0)


def test_vtu_cell_types(tmp_path):
    for order, expected in [(1, "quad"), (2, "quad9"), (3, "VTK_LAGRANGE_QUADRILATERAL")]:
        write_mesh(tmp_path / "a.vtu", structured_mesh(BOX2, (2, 2), order))
        assert meshio.read(tmp_path / "a.vtu").cells[0].type == expected
    write_mesh(tmp_path / "a.msh", structured_mesh(BOX3, (1, 1, 1), 3))
    assert meshio.read(tmp_path / "a.msh", file_format="gmsh").cells[0].type == "hexahedron64"


def test_read_gmsh_with_boundary_lines_and_unused_nodes(tmp_path):
    m = structured_mesh((0, 0, 1, 1), (2, 2), order=2)
    f = m.side_facets("bottom")
    points = np.vstack([np.c_[m.nodes, np.zeros(m.num_nodes)], [[5.0, 5.0, 0.0]]])  # last node unused
    # file order by hand: local node of each file node (corners ccw, mid-edges, centre)
    vtk9 = [0, 2, 8, 6, 1, 5, 7, 3, 4]
    cells = [("line3", f.nodes[:, [0, 2, 1]]), ("quad9", m.cells[:, vtk9])]
    meshio.write_points_cells(tmp_path / "b.msh", points, cells, file_format="gmsh22", binary=False)
    r = read_mesh(tmp_path / "b.msh")
    assert r.num_nodes == m.num_nodes and r.num_cells == 4
    np.testing.assert_allclose(r.nodes, m.nodes)
    np.testing.assert_array_equal(r.cells, m.cells)


def test_read_errors(tmp_path):
    m = structured_mesh((0, 0, 1, 1), (2, 1))
    pts = np.c_[m.nodes, np.zeros(m.num_nodes)]
    quads = m.cells[:, [0, 1, 3, 2]]  # local -> VTK order

    def write(name, points, cells):
        path = tmp_path / name
        meshio.write_points_cells(path, points, cells)
        return path

    p = write("mixed.vtu", pts, [("quad", quads[:1]), ("triangle", np.array([[1, 4, 5]]))])
    with pytest.raises(MeshError, match=r"mixed\.vtu.*mixed cell types"):
        read_mesh(p)
    p = write("tri.vtu", pts, [("triangle", np.array([[0, 1, 3]]))])
    with pytest.raises(MeshError, match=r"tri\.vtu.*unsupported cell type 'triangle'"):
        read_mesh(p)
    p = write("inverted.vtu", pts, [("quad", np.r_[quads[:1], quads[1:, ::-1]])])
    with pytest.raises(MeshError, match=r"inverted\.vtu: 1 cell\(s\) inverted.*cell 1"):
        read_mesh(p)
    bent = pts.copy()
    bent[0, 2] = 0.1
    p = write("bent.vtu", bent, [("quad", quads)])
    with pytest.raises(MeshError, match="plane"):
        read_mesh(p)
    (tmp_path / "junk.msh").write_text("not a mesh\n")
    with pytest.raises(MeshError, match=r"junk\.msh: cannot read"):
        read_mesh(tmp_path / "junk.msh")
    with pytest.raises(MeshError, match="no such file"):
        read_mesh(tmp_path / "missing.vtu")


def test_write_errors(tmp_path):
    m = structured_mesh((0, 0, 1, 1), (2, 1))
    with pytest.raises(ParameterError, match="suffix|supports"):
        write_mesh(tmp_path / "a.stl", m)
    with pytest.raises(ParameterError, match="point_data"):
        write_mesh(tmp_path / "a.vtu", m, point_data={"u": np.zeros(3)})
