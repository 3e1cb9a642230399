"""MFEM supports hold exactly, and removing rotation never raises the energy (a Ritz bound).

With ``supports = "particles"`` (and supports given as particle rows) the
interpolated movements of the supported particles must equal the prescribed
values to round-off, with and without rotation, in 2D and 3D.  The
no-rotation trial space is the rotation one with ``w = 0``: under the same
supports and loads its strain energy (half the work of the loads) cannot be
larger.
"""

import numpy as np
import pytest

from grainpolar.boundary import PressureLoad, Support, constraints
from grainpolar.contacts import detect_contacts
from grainpolar.generate import random_disks, random_spheres
from grainpolar.mfem import structured_mesh
from grainpolar.mfem.method import solve_mfem
from grainpolar.springs import Springs

SPRINGS_2D = Springs(1000.0, 400.0, 100.0)
SPRINGS_3D = Springs(1000.0, 400.0, 100.0, kt=400.0, gn=100.0, gs=100.0)


@pytest.fixture(scope="module")
def disks():
    p = random_disks(160, (0.0, 0.0, 6.0, 5.0), seed=11)
    return p, detect_contacts(p, 0.05)


@pytest.fixture(scope="module")
def spheres():
    p = random_spheres(220, (0.0, 0.0, 0.0, 5.0, 4.0, 4.0), seed=5)
    return p, detect_contacts(p, 0.05)


def _case(dim):
    if dim == 2:
        supports = [
            Support({"ux": 0.0, "rot": 0.0}, side="left"),
            Support({"ux": 0.0}, side="right"),
            Support({"ux": 0.0, "uy": -0.002}, side="bottom"),  # uniform: the trial space holds it
        ]
        return SPRINGS_2D, supports, [PressureLoad("top", 75.0, 0.0, 2.0)], (2, 2)
    supports = [
        Support({"ux": 0.0, "rx": 0.0}, side="left"),
        Support({"uz": 0.0}, side="back"),
        Support({"ux": 0.0, "uy": -0.001, "uz": 0.0}, side="bottom"),
    ]
    return SPRINGS_3D, supports, [PressureLoad("top", 10.0, 0.0, 2.0, 0.0, 2.0)], (2, 2, 2)


def _prescribed(packing, supports, rotation):
    dofs, vals = constraints(packing, supports, 0.05)
    nd = 3 if packing.dim == 2 else 6
    p, k = np.divmod(dofs, nd)
    keep = k < packing.dim if not rotation else np.ones(dofs.size, bool)
    return p[keep], k[keep], vals[keep]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("rotation", [True, False])
@pytest.mark.parametrize("kinematics", ["affine", "interpolated"])
def test_supported_particles_move_as_prescribed(dim, rotation, kinematics, disks, spheres):
    packing, contacts = disks if dim == 2 else spheres
    springs, supports, loads, elements = _case(dim)
    order = 1 if (dim, kinematics) == (3, "interpolated") else 2  # 27 nodes need > 27 spheres an element
    mesh = structured_mesh(packing.extent, elements, order)
    res = solve_mfem(packing, contacts, springs, mesh, supports, loads, kinematics=kinematics,
                     rotation=rotation, support_mode="particles", post=False)
    p, k, v = _prescribed(packing, supports, rotation)
    scale = np.abs(res.movements[:, :dim]).max()
    assert np.abs(res.movements[p, k] - v).max() <= 1e-9 * scale
    if not rotation:
        assert np.all(res.movements[:, dim:] == 0.0)


@pytest.mark.parametrize("mode", ["nodes", "particles"])
def test_supports_by_particle_rows_hold_in_both_modes(mode, disks):
    packing, contacts = disks
    springs, side_supports, loads, _ = _case(2)
    rows = np.flatnonzero(packing.centres[:, 1] - packing.radii < 0.3)  # the base row, by rows
    supports = side_supports[:2] + [Support({"ux": 0.0, "uy": 0.0}, particles=rows)]
    mesh = structured_mesh(packing.extent, (3, 3), 1)
    for rotation in (True, False):
        res = solve_mfem(packing, contacts, springs, mesh, supports, loads, rotation=rotation,
                         support_mode=mode, post=False)
        assert np.abs(res.movements[rows, :2]).max() <= 1e-9 * np.abs(res.movements[:, :2]).max()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mode", ["nodes", "particles"])
def test_no_rotation_energy_is_a_ritz_bound(dim, mode, disks, spheres):
    packing, contacts = disks if dim == 2 else spheres
    springs, supports, loads, elements = _case(dim)
    supports = [Support({k: 0.0 for k in s.values}, side=s.side) for s in supports]  # homogeneous
    mesh = structured_mesh(packing.extent, elements, 2)
    e = {
        rot: solve_mfem(packing, contacts, springs, mesh, supports, loads, rotation=rot,
                        support_mode=mode, post=False).energy
        for rot in (True, False)
    }
    assert 0.0 < e[False] <= e[True] * (1 + 1e-10)


@pytest.mark.parametrize("rotation", [True, False])
def test_particle_supports_that_fix_every_nodal_dof_are_refused(rotation, spheres):
    """One 27-node hexahedron held by the particles of five sides: nothing is left to move.
    A clear error, not an almost-zero solution."""
    from grainpolar.errors import MeshError

    packing, contacts = spheres
    supports = [
        Support({"ux": 0.0, "ry": 0.0, "rz": 0.0}, side="left"),
        Support({"uz": 0.0, "rx": 0.0, "ry": 0.0}, side="back"),
        Support({"ux": 0.0}, side="right"),
        Support({"uz": 0.0}, side="front"),
        Support({"ux": 0.0, "uy": 0.0, "uz": 0.0}, side="bottom"),
    ]
    mesh = structured_mesh(packing.extent, (1, 1, 1), 2)
    with pytest.raises(MeshError, match="fix every nodal DOF"):
        solve_mfem(packing, contacts, SPRINGS_3D, mesh, supports, _case(3)[2], rotation=rotation,
                   support_mode="particles", post=False)
