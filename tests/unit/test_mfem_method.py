"""MFEM unit tests: loads, supports, rank checks, the no-rotation variant, meshes from files."""

import pathlib

import numpy as np
import pytest

from grainpolar.boundary import PressureLoad, Support
from grainpolar.contacts import detect_contacts
from grainpolar.errors import MeshError, SingularSystemError
from grainpolar.mfem import structured_mesh, write_mesh, read_mesh
from grainpolar.mfem.loads import pressure_nodal_forces
from grainpolar.mfem.locate import locate
from grainpolar.mfem.method import solve_mfem
from grainpolar.mfem.post import equilibrium_residuals
from grainpolar.mfem.stiffness import strain_operator
from grainpolar.micropolar import strain_from_gradients
from grainpolar.packing import Packing
from grainpolar.springs import Springs

DATA = pathlib.Path(__file__).parents[1] / "data" / "yade_strip_small"
SPRINGS = Springs(1000.0, 400.0, 100.0)
SUPPORTS = [
    Support({"ux": 0.0, "rot": 0.0}, side="left"),
    Support({"ux": 0.0}, side="right"),
    Support({"ux": 0.0, "uy": 0.0}, side="bottom"),
]
LOADS = [PressureLoad("top", 75.0, 0.0, 1.33)]


@pytest.fixture(scope="module")
def strip():
    data = np.loadtxt(DATA / "packing.csv", delimiter=",", skiprows=1)
    P = Packing(data[:, :2], data[:, 2], box=[0.0, 0.0, 5.0, 4.5])
    return P, detect_contacts(P, 0.01)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("interval", [(0.0, 1.33), (0.4, 3.7), (0.0, 5.0)])
def test_pressure_nodal_forces_total_and_moment(order, interval):
    mesh = structured_mesh([0.0, 0.0, 5.0, 4.5], (3, 2), order)
    nodes, f = pressure_nodal_forces(mesh, "top", 75.0, interval)
    a, b = interval
    assert f[:, 1].sum() == pytest.approx(-75.0 * (b - a), rel=1e-12)
    assert np.allclose(f[:, 0], 0.0)
    # first moment about x = 0: exact for the clipped uniform load
    x = mesh.nodes[nodes, 0]
    assert (f[:, 1] * x).sum() == pytest.approx(-75.0 * (b * b - a * a) / 2, rel=1e-12)
    assert np.allclose(mesh.nodes[nodes, 1], 4.5)


def test_pressure_nodal_forces_3d_rectangle():
    mesh = structured_mesh([0, 0, 0, 4.0, 3.0, 5.0], (2, 2, 3), 2)
    nodes, f = pressure_nodal_forces(mesh, "top", 10.0, (0.5, 1.7), (0.0, 2.2))
    assert f[:, 1].sum() == pytest.approx(-10.0 * 1.2 * 2.2, rel=1e-12)


def test_strain_operator_matches_the_strain_of_a_linear_field():
    rng = np.random.default_rng(3)
    mesh = structured_mesh([0, 0, 2, 1], (1, 1), 2)
    xi = rng.uniform(-1, 1, (5, 2))
    N = mesh.element.shape(xi)
    dN = mesh.physical_grad(np.zeros(5, int), xi)
    H = rng.normal(size=(2, 2))
    w0, G = 0.3, rng.normal(size=2)
    X = mesh.nodes[mesh.cells[0]]
    U = np.concatenate([X @ H.T, (w0 + X @ G)[:, None]], axis=1).ravel()
    E = strain_operator(N, dN) @ U
    x = N @ X
    expect = strain_from_gradients(np.broadcast_to(H.T, (5, 2, 2)), w0 + x @ G, np.broadcast_to(G, (5, 2)))
    assert np.allclose(E, expect, atol=1e-12)


def test_no_rotation_has_zero_rotations_and_settles_less(strip):
    P, C = strip
    mesh = structured_mesh(P.extent, (2, 2), 3)
    rot = solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS)
    norot = solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS, rotation=False)
    assert np.all(norot.movements[:, 2] == 0.0)
    assert norot.dofs == 2 * mesh.num_nodes and rot.dofs == 3 * mesh.num_nodes
    ref = LOADS[0].settlement_particle(P)
    assert -norot.movements[ref, 1] < -rot.movements[ref, 1]
    assert rot.residual < 1e-10 and norot.residual < 1e-10
    # the supports hold at zero: the work of the eqn-59 nodal loads is twice the strain energy
    nodes, f = pressure_nodal_forces(mesh, "top", 75.0, LOADS[0].interval(P)[0])
    for r in (rot, norot):
        work = float(np.sum(f * r.nodal[nodes, :2]))
        assert r.energy == pytest.approx(0.5 * work, rel=1e-9)
    assert norot.energy < rot.energy  # a subspace under the same loads stores less


def test_nodal_supports_hold_on_the_mesh_sides(strip):
    P, C = strip
    mesh = structured_mesh(P.extent, (2, 2), 2)
    r = solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS)
    left = mesh.side_nodes("left")
    bottom = mesh.side_nodes("bottom")
    assert np.allclose(r.nodal[left, 0], 0) and np.allclose(r.nodal[left, 2], 0)
    assert np.allclose(r.nodal[bottom, :2], 0)
    assert r.nodal_stresses.shape == (mesh.num_nodes, 6)
    # MFEM is not in particle equilibrium: the out-of-balance forces, summed by hand from the
    # interpolated movements (eqns 1, 2, 7) and the envelope loads, relative to the mean contact force
    net, mean_f = _out_of_balance_by_hand(P, C, r.movements, LOADS)
    size = np.linalg.norm(net, axis=1)
    assert set(r.balance) == {"max", "rms"}
    assert r.balance["max"] == pytest.approx(size.max() / mean_f, rel=1e-9)
    assert r.balance["rms"] == pytest.approx(np.sqrt(np.mean(size**2)) / mean_f, rel=1e-9)
    assert r.balance["max"] > 0.1
    # the nodal stresses are the V^a-weighted least-squares fit of the particle stresses
    cell, xi = locate(mesh, P.centres)
    Phi = np.zeros((P.n, mesh.num_nodes))
    np.add.at(Phi, (np.arange(P.n)[:, None], mesh.cells[cell]), mesh.element.shape(xi))
    W = P.particle_volumes[:, None]
    normal = Phi.T @ (W * (Phi @ r.nodal_stresses - r.stresses))
    assert np.abs(normal).max() <= 1e-8 * np.abs(Phi.T @ (W * r.stresses)).max()


def _out_of_balance_by_hand(P, C, U, loads):
    """Net force on each particle, envelope loads plus contact forces (eqns 1, 2, 7 written out)."""
    i, j = C.i, C.j
    x, R = P.centres, P.radii
    l = x[j] - x[i]
    dist = np.linalg.norm(l, axis=1)
    n = l / dist[:, None]
    s = np.stack([-n[:, 1], n[:, 0]], axis=1)
    xc = x[i] + (R[i] + (dist - R[i] - R[j]) / 2)[:, None] * n
    cross = lambda w, r: w[:, None] * np.stack([-r[:, 1], r[:, 0]], axis=1)  # noqa: E731
    delta = (U[j, :2] + cross(U[j, 2], xc - x[j])) - (U[i, :2] + cross(U[i, 2], xc - x[i]))
    f = SPRINGS.kn * np.sum(delta * n, axis=1)[:, None] * n + SPRINGS.ks * np.sum(delta * s, axis=1)[:, None] * s
    net = np.zeros((P.n, 2))
    np.add.at(net, i, f)  # f acts on i, -f on j
    np.add.at(net, j, -f)
    for ld in loads:
        rows, fl = ld.forces(P)
        np.add.at(net, rows, fl)
    return net, float(np.mean(np.linalg.norm(f, axis=1)))


def test_equilibrium_residuals_of_a_linear_stress_field(strip):
    """Eqns 48, 49 on a linear nodal stress field (exact on quad9): the residuals are
    ``d_i s_ij`` and ``d_i m_i3 - (s12 - s21)``, in closed form at every particle."""
    P, _ = strip
    mesh = structured_mesh(P.extent, (2, 2), 2)
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=6), rng.normal(size=(6, 2))  # s_k(x) = a_k + b_k . x
    nodal = a + mesh.nodes @ b.T
    cell, xi = locate(mesh, P.centres)
    res = equilibrium_residuals(mesh, cell, mesh.element.shape(xi), mesh.physical_grad(cell, xi), nodal, P)
    s = a + P.centres @ b.T  # (s11, s12, s21, s22, m13, m23) at the particles
    div = np.array([b[0, 0] + b[2, 1], b[1, 0] + b[3, 1]])  # d_1 s_1j + d_2 s_2j, constant
    moment = b[4, 0] + b[5, 1] - (s[:, 1] - s[:, 2])
    s_rms = np.sqrt(np.mean(np.sum(s[:, :4] ** 2, axis=1)))
    L = max(P.extent[2] - P.extent[0], P.extent[3] - P.extent[1])
    assert res["force"] == pytest.approx(np.linalg.norm(div) * L / s_rms, rel=1e-10)
    assert res["moment"] == pytest.approx(np.sqrt(np.mean(moment**2)) / s_rms, rel=1e-10)


def test_too_few_particles_in_an_element_is_named(strip):
    P, C = strip
    mesh = structured_mesh(P.extent, (8, 8), 3)
    with pytest.raises(MeshError, match=r"element \d+ holds \d+ particle"):
        solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS)


def test_empty_element_is_named(strip):
    P, C = strip
    mesh = structured_mesh([0.0, 0.0, 5.0, 9.0], (2, 2), 1)  # the upper half holds nothing
    with pytest.raises(MeshError, match="hold no particle"):
        solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS)


def test_particles_outside_the_mesh(strip):
    P, C = strip
    mesh = structured_mesh([0.0, 0.0, 5.0, 3.0], (2, 2), 1)
    with pytest.raises(MeshError, match="lie in no element"):
        solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS)


def test_free_rigid_motion_is_named(strip):
    P, C = strip
    mesh = structured_mesh(P.extent, (2, 2), 2)
    with pytest.raises(SingularSystemError, match="translation in x"):
        solve_mfem(P, C, SPRINGS, mesh, [Support({"uy": 0.0}, side="bottom")], LOADS)


def test_mesh_from_file_gives_the_same_answer(strip, tmp_path):
    P, C = strip
    mesh = structured_mesh(P.extent, (2, 2), 2)
    path = tmp_path / "mesh.vtu"
    write_mesh(path, mesh)
    from_file = read_mesh(path)
    assert from_file.structured is None
    a = solve_mfem(P, C, SPRINGS, mesh, SUPPORTS, LOADS)
    b = solve_mfem(P, C, SPRINGS, from_file, SUPPORTS, LOADS)
    assert np.allclose(a.movements, b.movements, rtol=1e-9, atol=1e-12)
