"""3D MFEM verification: rigid-body modes, the energy of affine fields, patch tests.

Every reference value is computed here, independently of the package's assembly:
the contact forces and energies by the hand-written eqns 1, 2 and 7 of
``handcalc``, the generalized strain of an affine field and the strain operator
of eqn 20 written out below, ``V^a = v^a / n`` from the radii and the box.  The
packing is a jittered, polydisperse FCC block (12 contacts a sphere, none of
them centro-symmetric, so the coupling block ``b`` of ``A^a`` is not zero) with
anisotropic springs.
"""

import numpy as np
import pytest

import handcalc as hc
from grainpolar import Packing, Springs, detect_contacts
from grainpolar.boundary import PointLoad, Support
from grainpolar.generate import fcc_lattice
from grainpolar.mfem import structured_mesh
from grainpolar.mfem.locate import locate
from grainpolar.mfem.method import solve_mfem
from grainpolar.mfem.stiffness import element_stiffness
from grainpolar.micropolar import constitutive_tensors

SPRING_VALUES = {"kn": 1000.0, "ks": 400.0, "kt": 300.0, "gn": 80.0, "gs": 90.0, "gt": 100.0}
SPRINGS = Springs(**SPRING_VALUES)
EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0

# an affine field u = u0 + H x, w = w0 + G x (d_j u_i = H_ij, d_j w_i = G_ij)
U0 = np.array([0.003, -0.002, 0.001])
H = np.array([[0.011, -0.004, 0.002], [0.007, -0.013, 0.003], [-0.005, 0.006, 0.009]])
W0 = np.array([0.004, -0.006, 0.002])  # not the material rotation of H: e is not symmetric
G = np.array([[0.002, -0.001, 0.0015], [0.0005, 0.001, -0.002], [-0.001, 0.0025, 0.0005]])


def jittered_fcc(cells, seed):
    """FCC block with centres jittered by 2 % and radii 0.46 .. 0.5 of the lattice's 0.5."""
    lattice = fcc_lattice(cells, cells, cells)
    rng = np.random.default_rng(seed)
    x = lattice.centres + rng.uniform(-0.02, 0.02, lattice.centres.shape)
    return Packing(x, rng.uniform(0.46, 0.5, lattice.n), lattice.box)


@pytest.fixture(scope="module")
def small():
    P = jittered_fcc(3, seed=1)  # 108 spheres
    return P, detect_contacts(P, 0.2)


@pytest.fixture(scope="module")
def block():
    P = jittered_fcc(4, seed=2)  # 256 spheres, 32 an element of a 2 x 2 x 2 mesh
    return P, detect_contacts(P, 0.2)


def affine(x, u0=U0, H=H, w0=W0, G=G):
    """Generalized movements ``(u, w)`` of the affine field at points x, shape (P, 6)."""
    return np.concatenate([u0 + x @ H.T, w0 + x @ G.T], axis=1)


def affine_strain(x, H=H, w0=W0, G=G):
    """``e_ji = d_j u_i - Xi_jik w_k``, ``g_ji = d_j w_i`` at points x (eqn 19), shape (P, 18)."""
    w = w0 + x @ G.T
    e = H.T[None] - np.einsum("jik,pk->pji", EPS, w)
    return np.concatenate([e.reshape(-1, 9), np.broadcast_to(G.T.ravel(), (len(x), 9))], axis=1)


def strain_operator_by_hand(shape, dshape):
    """Eqn 20 on eqn 53: ``B`` with ``E(x_a) = B_a U_e``, local DOFs node-major, (P, 18, 6 nen)."""
    P, nen, _ = dshape.shape
    B = np.zeros((P, 2, 3, 3, nen, 6))  # (P, e|g, j, i, node, dof)
    for j in range(3):
        for i in range(3):
            B[:, 0, j, i, :, i] = dshape[:, :, j]  # d_j u_i
            B[:, 1, j, i, :, 3 + i] = dshape[:, :, j]  # d_j w_i
            for k in range(3):
                B[:, 0, j, i, :, 3 + k] -= EPS[j, i, k] * shape  # - Xi_jik w_k
    return B.reshape(P, 18, nen * 6)


def contact_energy_of(P, C, U):
    g = hc.geometry(P, C)
    D = hc.relative_movements(g, U)
    return hc.energy(D, hc.contact_forces(g, SPRING_VALUES, D))


def element_energy(P, C, mesh, nodal):
    """``(1/2) sum_e U_e^T C_e U_e`` with the package's element sums (eqn 58), V^a by hand."""
    cell, xi = locate(mesh, P.centres)
    A = constitutive_tensors(P, C, SPRINGS) * hc.cell_volumes(P)[:, None, None]
    Ce = element_stiffness(cell, mesh.element.shape(xi), mesh.physical_grad(cell, xi), A, mesh.num_cells)
    Ue = nodal[mesh.cells].reshape(mesh.num_cells, -1)
    per_element = 0.5 * np.einsum("ei,eij,ej->e", Ue, Ce, Ue)
    return per_element, Ce, Ue


@pytest.mark.parametrize("order", [1, 2, 3])
def test_rigid_body_modes_have_zero_energy_only_with_the_rigid_rotation(small, order):
    """hex8, hex27, hex64: u = u0 + w0 x x with w = w0 costs nothing; with w = 0 it strains
    every contact, and the element sums then give the contacts' energy (eqns 1, 2, 7)."""
    P, C = small
    mesh = structured_mesh(P.extent, (2, 2, 2), order)
    X = mesh.nodes
    rigid = np.concatenate([U0 + np.cross(W0, X), np.tile(W0, (len(X), 1))], axis=1)
    no_w = rigid.copy()
    no_w[:, 3:] = 0.0
    e_rigid, Ce, Ue = element_energy(P, C, mesh, rigid)
    e_no_w = element_energy(P, C, mesh, no_w)[0].sum()
    x = P.centres
    reference = contact_energy_of(P, C, np.concatenate([U0 + np.cross(W0, x), np.zeros_like(x)], axis=1))
    assert reference > 0
    assert e_no_w == pytest.approx(reference, rel=1e-10)
    assert np.abs(e_rigid).max() <= 1e-13 * e_no_w
    # C_e annihilates the rigid mode, element by element
    scale = np.abs(Ce).max(axis=(1, 2)) * np.abs(Ue).max(axis=1)
    assert np.all(np.abs(np.einsum("eij,ej->ei", Ce, Ue)).max(axis=1) <= 1e-12 * scale)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_energy_of_an_affine_field_is_the_particle_sum_and_the_contact_energy(small, order):
    """(1/2) U^T C U = sum_a (1/2) V^a E:A^a:E = (1/2) sum_c D.K D for u = u0 + H x, w = w0 + G x."""
    P, C = small
    mesh = structured_mesh(P.extent, (2, 2, 2), order)
    energy = element_energy(P, C, mesh, affine(mesh.nodes))[0].sum()
    E = affine_strain(P.centres)
    A = constitutive_tensors(P, C, SPRINGS)
    particle_sum = 0.5 * np.einsum("a,ai,aij,aj->", hc.cell_volumes(P), E, A, E)
    contacts = contact_energy_of(P, C, affine(P.centres))
    assert particle_sum == pytest.approx(contacts, rel=1e-12)  # D = L E exactly for affine fields
    assert energy == pytest.approx(contacts, rel=1e-10)


def _rigid_stops(P, U):
    """Particle supports that stop the six rigid motions, at the values of U."""
    x = P.centres
    a = int(np.argmin(x.sum(axis=1)))
    b = int(np.argmax(x[:, 0] - x[:, 1:].sum(axis=1)))  # far along x
    c = int(np.argmax(x[:, 1] - x[:, 0] - x[:, 2]))  # far along y
    return [
        Support({"ux": U[a, 0], "uy": U[a, 1], "uz": U[a, 2]}, particles=[a]),
        Support({"uy": U[b, 1], "uz": U[b, 2]}, particles=[b]),
        Support({"uz": U[c, 2]}, particles=[c]),
    ]


def _point_loads(P, f):
    names = ("fx", "fy", "fz", "mx", "my", "mz")
    return [PointLoad(np.arange(P.n), {k: f[:, c] for c, k in enumerate(names)})]


@pytest.mark.parametrize("order", [1, 2])
def test_affine_kinematics_reproduces_an_affine_field_under_its_nodal_forces(block, order):
    """The paper's kinematics (eqn 58) loaded by the nodal forces of an affine field,
    ``F^p = sum_a B_p(x_a)^T V^a S^a`` with ``V^a S^a = (1/2) sum_c [l f, l (m + r^c x f)]``
    of the field's contact forces, has that field as its solution."""
    P, C = block
    mesh = structured_mesh(P.extent, (2, 2, 2), order)
    cell, xi = locate(mesh, P.centres)
    shape, dshape = mesh.element.shape(xi), mesh.physical_grad(cell, xi)
    U = affine(P.centres)
    g = hc.geometry(P, C)
    D = hc.relative_movements(g, U)
    F = hc.contact_forces(g, SPRING_VALUES, D)
    VS = hc.volume_stress_sums(P.n, g, F)  # (N, 18), V^a cancels
    B = strain_operator_by_hand(shape, dshape)
    local = np.einsum("pci,pc->pi", B, VS).reshape(P.n, -1, 6)
    nodal = np.zeros((mesh.num_nodes, 6))
    np.add.at(nodal, mesh.cells[cell], local)
    # particle loads f with T^T f = F (T interpolates each DOF by the shape functions)
    Phi = np.zeros((P.n, mesh.num_nodes))
    np.add.at(Phi, (np.arange(P.n)[:, None], mesh.cells[cell]), shape)
    f = np.linalg.lstsq(Phi.T, nodal, rcond=None)[0]
    assert np.abs(Phi.T @ f - nodal).max() <= 1e-10 * np.abs(nodal).max()
    R = solve_mfem(P, C, SPRINGS, mesh, _rigid_stops(P, U), _point_loads(P, f),
                   kinematics="affine", support_mode="particles")
    assert np.abs(R.movements - U).max() <= 1e-8 * np.abs(U).max()
    reference = hc.energy(D, F)
    assert R.energy == pytest.approx(reference, rel=1e-8)
    assert R.energy == pytest.approx(0.5 * float(np.sum(f * R.movements)), rel=1e-8)  # half the work


def test_interpolated_kinematics_passes_the_patch_test(block, order=1):
    """T^T K_DEM T loaded by the particle loads that balance the affine field's contact
    forces (summed by hand) has the affine field as its solution."""
    P, C = block
    mesh = structured_mesh(P.extent, (2, 2, 2), order)
    U = affine(P.centres)
    g = hc.geometry(P, C)
    D = hc.relative_movements(g, U)
    F = hc.contact_forces(g, SPRING_VALUES, D)
    f = hc.balancing_loads(P.n, g, F)
    R = solve_mfem(P, C, SPRINGS, mesh, _rigid_stops(P, U), _point_loads(P, f),
                   kinematics="interpolated", support_mode="particles")
    assert np.abs(R.movements - U).max() <= 1e-9 * np.abs(U).max()
    assert R.energy == pytest.approx(hc.energy(D, F), rel=1e-9)
    assert R.extra["contact_energy"] == pytest.approx(hc.energy(D, F), rel=1e-9)
