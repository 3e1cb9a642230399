"""MFEM verification: affine patch tests and the Ritz bound of the interpolated kinematics."""

import numpy as np
import pytest

import handcalc as hc
from grainpolar.boundary import PointLoad, Support
from grainpolar.contacts import detect_contacts
from grainpolar.dem import assemble_stiffness, solve_dem
from grainpolar.mfem import structured_mesh
from grainpolar.mfem.method import solve_mfem
from grainpolar.packing import Packing
from grainpolar.springs import Springs


def hexagonal(nx, ny, R=0.5):
    d = 2 * R
    j, i = np.mgrid[0:ny, 0:nx]
    x = R + i * d + (j % 2) * R
    y = R + j * d * np.sqrt(3) / 2
    c = np.stack([x.ravel(), y.ravel()], axis=1)
    return Packing(c, np.full(len(c), R))


def cubic(n, R=0.5):
    g = np.mgrid[0:n, 0:n, 0:n].reshape(3, -1).T
    c = R + 2 * R * g.astype(float)
    return Packing(c, np.full(len(c), R))


def affine_field(packing, H, seed=0):
    """u = H x (+ u0), w = psi = material rotation of the field."""
    x = packing.centres
    u = x @ H.T + 0.01
    if packing.dim == 2:
        psi = 0.5 * (H[1, 0] - H[0, 1])
        return np.concatenate([u, np.full((packing.n, 1), psi)], axis=1)
    W = 0.5 * (H - H.T)  # u_i = H_ij x_j; rotation vector of the skew part
    psi = np.array([W[2, 1], W[0, 2], W[1, 0]])
    return np.concatenate([u, np.tile(psi, (packing.n, 1))], axis=1)


def spring_values(springs, dim):
    """The scalar spring constants as the dict of ``handcalc.contact_forces``."""
    raw = {"kn": springs.kn, "ks": springs.ks, "gt": springs.gt}
    if dim == 3:
        raw.update(kt=springs.kt if springs.kt is not None else springs.ks,
                   gn=springs.gn if springs.gn is not None else springs.gt,
                   gs=springs.gs if springs.gs is not None else springs.gt)
    return raw


def affine_loads(packing, contacts, springs, U_aff):
    """Particle loads balancing the contact forces of U_aff, by eqns 1, 2, 7 written out (handcalc)."""
    g = hc.geometry(packing, contacts)
    D = hc.relative_movements(g, U_aff)
    return hc.balancing_loads(packing.n, g, hc.contact_forces(g, spring_values(springs, packing.dim), D))


def patch_problem(packing, springs, U_aff):
    """Independent loads of U_aff on all particles and just enough particle supports to stop rigid motion."""
    contacts = detect_contacts(packing, 1e-6)
    f = affine_loads(packing, contacts, springs, U_aff)
    d = packing.dim
    names = ("fx", "fy", "m") if d == 2 else ("fx", "fy", "fz", "mx", "my", "mz")
    loads = [PointLoad(np.arange(packing.n), {k: f[:, c] for c, k in enumerate(names)})]
    x = packing.centres
    a = int(np.argmin(x.sum(axis=1)))
    b = int(np.argmax(x[:, 0] - x[:, 1:].sum(axis=1)))  # far along x
    if d == 2:
        supports = [
            Support({"ux": U_aff[a, 0], "uy": U_aff[a, 1]}, particles=[a]),
            Support({"uy": U_aff[b, 1]}, particles=[b]),
        ]
    else:
        c = int(np.argmax(x[:, 1] - x[:, 0] - x[:, 2]))  # far along y
        supports = [
            Support({"ux": U_aff[a, 0], "uy": U_aff[a, 1], "uz": U_aff[a, 2]}, particles=[a]),
            Support({"uy": U_aff[b, 1], "uz": U_aff[b, 2]}, particles=[b]),
            Support({"uz": U_aff[c, 2]}, particles=[c]),
        ]
    return contacts, supports, loads


SPRINGS = Springs(kn=1000.0, ks=400.0, gt=100.0)
H2 = np.array([[0.011, -0.004], [0.007, -0.013]])
H3 = np.array([[0.011, -0.004, 0.002], [0.007, -0.013, 0.003], [-0.005, 0.006, 0.009]])


@pytest.mark.parametrize("lattice,H,springs", [
    ("hexagonal", H2, SPRINGS),
    ("cubic", H3, Springs(1000.0, 400.0, 100.0, kt=300.0, gn=80.0, gs=90.0)),
])
def test_dem_unique_solution_is_the_affine_field(lattice, H, springs):
    """Loaded by the hand-summed contact forces of the affine field, the DEM returns that field;
    the package's K applied to it gives the same loads."""
    P = hexagonal(10, 10) if lattice == "hexagonal" else cubic(4)
    U = affine_field(P, H)
    C, sup, ld = patch_problem(P, springs, U)
    f = affine_loads(P, C, springs, U)
    K, _ = assemble_stiffness(P, C, springs)
    assert np.abs(K @ U.ravel() - f.ravel()).max() <= 1e-12 * np.abs(f).max()
    R = solve_dem(P, C, springs, sup, ld)
    assert np.abs(R.movements - U).max() <= 1e-9 * np.abs(U).max()


@pytest.mark.parametrize("order", [1, 2, 3])
def test_interpolated_kinematics_passes_the_patch_test_2d(order):
    P = hexagonal(12, 12)
    U = affine_field(P, H2)
    C, sup, ld = patch_problem(P, SPRINGS, U)
    mesh = structured_mesh(P.extent, (2, 2), order)
    R = solve_mfem(P, C, SPRINGS, mesh, sup, ld, kinematics="interpolated", support_mode="particles")
    assert np.abs(R.movements - U).max() <= 1e-9 * np.abs(U).max()


@pytest.mark.parametrize("order", [1, 2])
def test_interpolated_kinematics_passes_the_patch_test_3d(order):
    P = cubic(6)
    U = affine_field(P, H3)
    C, sup, ld = patch_problem(P, Springs(1000.0, 400.0, 100.0, kt=300.0, gn=80.0, gs=90.0), U)
    mesh = structured_mesh(P.extent, (2, 2, 2), order)
    R = solve_mfem(P, C, Springs(1000.0, 400.0, 100.0, kt=300.0, gn=80.0, gs=90.0), mesh, sup, ld,
                   kinematics="interpolated", support_mode="particles")
    assert np.abs(R.movements - U).max() <= 1e-9 * np.abs(U).max()


def _affine_departure(n_cells, order):
    P = hexagonal(n_cells, n_cells)
    U = affine_field(P, H2)
    C, sup, ld = patch_problem(P, SPRINGS, U)
    mesh = structured_mesh(P.extent, (2, 2), order)
    R = solve_mfem(P, C, SPRINGS, mesh, sup, ld, kinematics="affine", support_mode="particles")
    return np.abs(R.movements[:, :2] - U[:, :2]).max() / np.abs(U[:, :2]).max()


#: max relative departure of the paper's kinematics from the affine field, 2 x 2 elements on
#: hexagonal patches of 8 / 16 / 32 cells a side (the rows of docs/verification.md)
AFFINE_DEPARTURE = {1: (2.49e-2, 7.70e-3, 2.06e-3), 2: (4.77e-2, 2.56e-2, 8.13e-3), 3: (3.86e-2, 3.42e-2, 1.47e-2)}


@pytest.mark.parametrize("order", [1, 2, 3])
def test_affine_kinematics_departure_shrinks_with_particles_per_element(order):
    """Particle sums are not exact quadrature: the paper's kinematics misses the
    patch test, by less as elements hold more particles (the boundary layer,
    where particles lack neighbours, weighs less)."""
    dep = [_affine_departure(n, order) for n in (8, 16, 32)]
    assert dep == pytest.approx(AFFINE_DEPARTURE[order], rel=5e-3)  # the documented values
    assert dep[2] < dep[1] < dep[0]  # it converges


@pytest.mark.parametrize("shape,order", [((1, 1), 3), ((2, 2), 1), ((2, 2), 2), ((3, 3), 2), ((4, 4), 1)])
def test_ritz_bound_with_particle_supports(shape, order):
    """With supports on particles and point loads, interpolated MFEM is a Ritz
    approximation of the DEM: its strain energy is never above the DEM's."""
    P = Packing(*_strip_packing())
    C = detect_contacts(P, 0.01)
    sup, ld = _strip_bc()
    dem = solve_dem(P, C, SPRINGS, sup, ld)
    mesh = structured_mesh(P.extent, shape, order)
    r = solve_mfem(P, C, SPRINGS, mesh, sup, ld, kinematics="interpolated", support_mode="particles")
    work = 0.5 * float(sum(np.sum(ld[0].values["fy"] * r.movements[ld[0].particles, 1]) for _ in [0]))
    assert r.energy == pytest.approx(work, rel=1e-8)  # energy is half the work of the loads
    assert r.energy <= dem.energy * (1 + 1e-12)
    assert r.extra["contact_energy"] == pytest.approx(r.energy, rel=1e-9)


def test_nodal_supports_can_break_the_bound():
    """With the paper's nodal supports the MFEM model is not a subspace of the DEM's."""
    P = Packing(*_strip_packing())
    C = detect_contacts(P, 0.01)
    sup_p, ld = _strip_bc()
    dem = solve_dem(P, C, SPRINGS, sup_p, ld)
    side = [Support({"ux": 0.0, "rot": 0.0}, side="left"), Support({"ux": 0.0}, side="right"),
            Support({"ux": 0.0, "uy": 0.0}, side="bottom")]
    energies = []
    for shape, order in [((4, 4), 2), ((3, 3), 3)]:
        mesh = structured_mesh(P.extent, shape, order)
        energies.append(solve_mfem(P, C, SPRINGS, mesh, side, ld, kinematics="interpolated").energy)
    assert max(energies) > dem.energy


def _strip_packing():
    import pathlib
    data = np.loadtxt(pathlib.Path(__file__).parents[1] / "data/yade_strip_small/packing.csv", delimiter=",", skiprows=1)
    return data[:, :2], data[:, 2], [0.0, 0.0, 5.0, 4.5]


def _strip_bc():
    sup = [Support({"ux": 0.0, "rot": 0.0}, particles=[10, 21, 36, 71, 88, 92, 121, 145, 150, 158]),
           Support({"ux": 0.0}, particles=[4, 33, 34, 42, 53, 79, 112, 128, 144]),
           Support({"ux": 0.0, "uy": 0.0}, particles=[4, 7, 23, 35, 49, 60, 62, 64, 89, 90, 97, 110])]
    ld = [PointLoad(np.array([158, 119, 157, 122, 155]),
                    {"fy": np.array([-24.5473, -21.9360, -25.2712, -27.1532, -1.0923])})]
    return sup, ld
