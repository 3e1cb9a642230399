"""The stepping DEM on an updated geometry (``solve_steps(geometry="updated")``): large turns of loaded contacts.

A rigid turn of a loaded pair moves no contact relative to another: its forces must
turn with it, their magnitudes unchanged.  On the small geometry the same turn,
read through the linearized kinematics of the starting packing, is a squeeze and
a shear of the contact (a quarter turn shortens the branch by ``l``).  These tests
compare with that closed form, not with the code's own earlier numbers.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import grainpolar as gp
from grainpolar.boundary import Support, dof_names
from grainpolar.errors import ParameterError
from grainpolar.generate import hexagonal_lattice, random_spheres
from grainpolar.laws import ContactLaw
from grainpolar.packing import Packing
from grainpolar.stepping import Stage, solve_steps

DELTA, SHEAR = 1e-3, 4e-4  # preload movements: squeeze and shear of the pair [length]


def _pair(dim):
    x = np.zeros((2, dim))
    x[1, 0] = 1.0
    box = np.r_[-np.ones(dim), 2.0 * np.ones(dim)]
    return Packing(x, np.array([0.5, 0.5]), box)


def _turn_stages(p, axis, angle, steps, shear_axis):
    """Preload (squeeze DELTA, shear SHEAR along ``shear_axis``), then a rigid turn about the pair's middle."""
    dim = p.dim
    names = dof_names(dim)
    pre = np.zeros((2, dim))
    pre[1, 0] = -DELTA
    pre[1, shear_axis] = SHEAR
    held = {k: 0.0 for k in names}
    stages = [Stage(1, supports=[Support(held, particles=[0]),
                                 Support(dict(held, **{names[a]: pre[1, a] for a in range(dim)}), particles=[1])])]
    x = p.centres + pre
    mid = x.mean(axis=0)
    for k in range(1, steps + 1):
        th = angle * k / steps
        if dim == 2:
            R, spin = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]), [th]
        else:
            rv = th * np.asarray(axis, float)
            R, spin = Rotation.from_rotvec(rv).as_matrix(), list(rv)
        u = (x - mid) @ R.T + mid - p.centres
        stages.append(Stage(1, supports=[Support(dict(zip(names, list(u[i]) + spin)), particles=[i]) for i in range(2)]))
    return stages, R


def _law(dim):
    springs = gp.Springs(1e5, 4e4, 1e3) if dim == 2 else gp.Springs(kn=1e5, ks=4e4, kt=4e4, gt=1e3, gn=1e3, gs=1e3)
    return ContactLaw(springs, friction=0.5, tension=False)


@pytest.mark.parametrize("dim, axis, shear_axis", [(2, None, 1), (3, (0.0, 0.0, 1.0), 1), (3, (0.0, 0.6, 0.8), 2)])
def test_a_loaded_pair_turned_a_quarter_turn_keeps_its_forces_turned(dim, axis, shear_axis):
    p = _pair(dim)
    c = gp.detect_contacts(p, 0.01)
    steps = 180
    stages, R = _turn_stages(p, axis, np.pi / 2, steps, shear_axis)
    pre = solve_steps(p, c, _law(dim), stages[:1], geometry="updated")
    F0 = pre.forces[0, :dim]  # on particle i, global: the squeeze and the shear
    assert np.linalg.norm(F0) > 0.9 * 1e5 * DELTA and abs(F0[shear_axis]) > 0.5 * 4e4 * SHEAR
    turned = solve_steps(p, c, _law(dim), stages, geometry="updated")
    assert turned.stopped is None
    F = turned.forces[0, :dim]
    # the forces turned with the pair: within a step's turn (d_theta^2 / 2 of the branch, 4e-5: 4 % of the squeeze)
    assert np.linalg.norm(F - R @ F0) < 0.06 * np.linalg.norm(F0)
    branch = np.eye(dim)[0] * (1.0 - DELTA) + np.eye(dim)[shear_axis] * SHEAR
    assert np.allclose(turned.contacts.normal[0], R @ branch / np.linalg.norm(branch), atol=1e-9)  # the frame turned
    small = solve_steps(p, c, _law(dim), stages, geometry="small")
    # the small geometry reads the quarter turn as a squeeze of the whole branch: a force 1000 times the preload
    assert np.linalg.norm(small.forces[0, :dim]) > 100 * np.linalg.norm(F0)


def test_small_movements_on_the_updated_geometry_are_the_small_geometry_path():
    """A footing pushed 1e-4 radii: the geometry hardly moves, and the loads agree to the movements' order."""
    p = hexagonal_lattice(8, 6)
    c = gp.detect_contacts(p, 0.01)
    from grainpolar.stepping import GravityLoad, RigidFooting

    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup),
              Stage(4, supports=sup, footing=RigidFooting(5e-5, side="top", start=0.0, stop=3.0))]
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), friction=0.5, tension=False, rolling=0.1)
    a = solve_steps(p, c, law, stages)
    b = solve_steps(p, c, law, stages, geometry="updated")
    la, lb = np.asarray(a.table["load"]), np.asarray(b.table["load"])
    assert la.size == lb.size and np.all(np.abs(la) > 0)
    # movements of 1e-4 of a radius turn the contacts by about as much: the loads differ by that order, not more
    assert np.max(np.abs(lb - la) / np.abs(la)) < 1e-2
    assert not np.array_equal(la, lb)  # the geometry did move
    assert np.abs(b.movements).max() < 1e-2


def test_moved_contacts_at_no_movement_are_the_contacts():
    p = random_spheres(60, (0, 0, 0, 5, 5, 5), seed=2)
    c = gp.detect_contacts(p, 0.05)
    assert c.n > 60
    m = c.moved(p.centres, p.radii)
    for f in ("branch", "distance", "normal", "tangents", "gap", "point", "arm_i", "arm_j"):
        assert np.allclose(getattr(m, f), getattr(c, f), atol=1e-12), f


def test_moved_tangents_follow_a_rigid_turn_of_the_packing():
    """Turned about an axis across the normal, the smallest rotation of the frame is the turn itself."""
    p = _pair(3)
    c = gp.detect_contacts(p, 0.01)
    R = Rotation.from_rotvec([0.0, 0.3, 0.4]).as_matrix()  # axis across the branch (along x)
    m = c.moved(p.centres @ R.T, p.radii)
    assert np.allclose(m.normal[0], R @ c.normal[0], atol=1e-12)
    assert np.allclose(m.tangents[0], c.tangents[0] @ R.T, atol=1e-12)
    frame = np.vstack([m.normal[0], m.tangents[0]])
    assert np.allclose(frame @ frame.T, np.eye(3), atol=1e-12) and np.linalg.det(frame) > 0


def test_updated_geometry_names_what_it_cannot_do():
    p = _pair(2)
    c = gp.detect_contacts(p, 0.01)
    stages, _ = _turn_stages(p, None, 0.1, 1, 1)
    with pytest.raises(ParameterError, match="geometry"):
        solve_steps(p, c, _law(2), stages, geometry="large")
    cell = Packing(p.centres + 0.5, p.radii, np.array([0.0, 0.0, 3.0, 2.0]), periodic=(True, False))
    with pytest.raises(ParameterError, match="geometry 'updated' is not available for a periodic packing"):
        solve_steps(cell, gp.detect_contacts(cell, 0.01), _law(2), stages, geometry="updated")


def test_energy_balance_on_the_updated_geometry_is_first_order_in_the_step():
    """Work = stored + dissipated to O(step): the frames turn between steps, with forces the loads did not turn.

    Measured on this footing (settlement 0.3 in 15, 30, 60 steps): 9.7e-4, 5.0e-4, 2.5e-4 of the work; the
    small geometry's balance holds to the equilibrium tolerance (2e-12).
    """
    from grainpolar.stepping import GravityLoad, RigidFooting

    p = hexagonal_lattice(10, 8)
    c = gp.detect_contacts(p, 0.01)
    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), friction=0.5, tension=False, rolling=0.1)
    errors, loads = [], []
    for n, geometry in ((15, "updated"), (30, "updated"), (30, "small")):
        stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear"),
                  Stage(n, supports=sup, footing=RigidFooting(0.3, side="top", start=0.0, stop=3.0))]
        T = solve_steps(p, c, law, stages, geometry=geometry).table
        work = np.asarray(T["work"])
        errors.append(np.abs(work - np.asarray(T["stored_energy"]) - np.asarray(T["dissipated_energy"])).max()
                      / np.abs(work).max())
        loads.append(T["load"][-1])
    assert errors[2] < 1e-10
    assert 1e-5 < errors[1] < 1e-3 and 0.4 < errors[1] / errors[0] < 0.6  # halved with the step
    assert abs(loads[1] - loads[0]) < 2e-3 * loads[1]  # the path converges with the step too


def test_the_kept_operator_pattern_gives_the_operator_of_the_moved_contacts():
    """``update_geometry`` writes the moved geometry's values into L's kept structure: the same L as built anew."""
    from grainpolar.laws import contact_frames_of
    from grainpolar.stepping.iteration import StepSystem, contact_frame_operator

    p = random_spheres(40, (0, 0, 0, 4, 4, 4), seed=5)
    c = gp.detect_contacts(p, 0.05)
    s = StepSystem(p, c, _law(3), np.arange(p.n), "superlu", 1e-8, 80, "merit", 1e-9)
    rng = np.random.default_rng(1)
    for _ in range(2):  # the first update keeps the pattern, the second reuses it
        U = rng.normal(0.0, 1e-2, p.n * 6)
        s.update_geometry(U, s._local(U))
        assert np.allclose(s.contacts.branch, (p.centres + U.reshape(-1, 6)[:, :3])[c.j] - (p.centres + U.reshape(-1, 6)[:, :3])[c.i])
        L = contact_frame_operator(s.contacts, contact_frames_of(s.contacts), p.n)
        assert abs(s.L - L).max() == 0 and abs(s.LT - L.T).max() == 0
