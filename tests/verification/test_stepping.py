"""The incremental static DEM against the linear DEM, closed forms of a pair, and the energy balance."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

import grainpolar as gp
from grainpolar.assembly import block_pattern
from grainpolar.boundary import PointLoad, PressureLoad, Support
from grainpolar.generate import random_disks, random_spheres
from grainpolar.kinematics import contact_operator
from grainpolar.laws import ContactLaw
from grainpolar.packing import Packing
from grainpolar.stepping import GravityLoad, RigidFooting, Stage, assemble_tangent, solve_steps, write_steps_csv
from grainpolar.stepping import system as stepping_system

KN, KS, GT = 1000.0, 400.0, 50.0


@pytest.fixture(scope="module")
def disks():
    p = random_disks(80, (0, 0, 8, 8), seed=1)
    return p, gp.detect_contacts(p, 0.01)


@pytest.fixture(scope="module")
def spheres():
    p = random_spheres(60, (0, 0, 0, 4, 4, 4), seed=1)
    return p, gp.detect_contacts(p, 0.01)


def _supports(dim):
    if dim == 2:
        return [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
                Support({"ux": 0.0}, side="right")]
    return [Support({"ux": 0.0, "uy": 0.0, "uz": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
            Support({"ux": 0.0}, side="right"), Support({"uz": 0.0}, side="back"), Support({"uz": 0.0}, side="front")]


@pytest.mark.parametrize("which", ["disks", "spheres"])
def test_linear_law_equals_the_linear_dem_at_every_step(which, request):
    """friction inf, tension allowed: every step is the linear DEM of the loads applied so far (1e-10)."""
    packing, contacts = request.getfixturevalue(which)
    dim = packing.dim
    springs = gp.Springs(KN, KS, GT)
    sup = _supports(dim)
    pressure = [PressureLoad("top", 10.0)]
    top = int(np.argmax(packing.centres[:, 1]))
    point = [PointLoad(np.array([top]), {"fx": 3.0, "m" if dim == 2 else "mz": 0.5})]
    stages = [Stage(3, loads=pressure, supports=sup), Stage(2, loads=point, supports=sup)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_steps(packing, contacts, ContactLaw(springs), stages, rtol=1e-12, keep_movements=True)
        a = gp.solve_dem(packing, contacts, springs, sup, pressure).movements
        b = gp.solve_dem(packing, contacts, springs, sup, pressure + point).movements - a
    expected = [a * t for t in (1 / 3, 2 / 3, 1.0)] + [a + b * t for t in (0.5, 1.0)]
    assert len(res.history) == 5 and res.stopped is None
    for U, E in zip(res.history, expected):
        assert np.abs(U - E).max() <= 1e-10 * np.abs(E).max()
    # one solve, and at most one more where the solver's own tolerance (1e-12) leaves the residual above rtol
    assert np.all(res.table["iterations"] <= 2)
    np.testing.assert_allclose(res.table["work"], res.table["stored_energy"], rtol=1e-9)


def pair(dim):
    x = np.zeros((2, dim))
    x[1, 0] = 2.0
    p = Packing(x, np.ones(2))
    return p, gp.contacts_from_pairs(p, [0], [1])


def _fixed(dim, rows):
    names = ("ux", "uy", "rot") if dim == 2 else ("ux", "uy", "uz", "rx", "ry", "rz")
    return Support({k: 0.0 for k in names}, particles=np.array(rows))


@pytest.mark.parametrize("dim", [2, 3])
def test_preloaded_pair_pushed_tangentially(dim):
    """The footing load saturates at mu f_n, unloads at k_s; dissipation = mu f_n x slip; energy balance."""
    mu, P = 0.4, 10.0
    p, c = pair(dim)
    rot = {"rot": 0.0} if dim == 2 else {"rx": 0.0, "ry": 0.0, "rz": 0.0}
    sup = [_fixed(dim, [0]), Support(rot, particles=np.array([1]))]
    pre = PointLoad(np.array([1]), {"fx": -P})
    push = RigidFooting(0.03, side="top", particles=np.array([1]), rough=False)
    back = RigidFooting(-0.005, side="top", particles=np.array([1]), rough=False)
    stages = [Stage(1, loads=[pre], supports=sup), Stage(30, supports=sup, footing=push),
              Stage(5, supports=sup, footing=back)]
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT), friction=mu), stages, rtol=1e-12)
    T = res.table
    s, load = T["settlement"][1:], T["load"][1:]
    loading = slice(0, 30)
    np.testing.assert_allclose(load[loading], np.minimum(KS * s[loading], mu * P), rtol=1e-9)
    np.testing.assert_allclose(load[30:], mu * P - KS * (0.03 - s[30:]), rtol=1e-9)
    slip = 0.03 - mu * P / KS
    assert T["friction_dissipation"][-1] == pytest.approx(mu * P * slip, rel=1e-9)
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-10)
    assert T["sliding"][30] == 1 and T["sliding"][-1] == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_pulled_apart_opens_at_zero_force_and_closes(dim):
    p, c = pair(dim)
    others = {"uy": 0.0, "rot": 0.0} if dim == 2 else {"uy": 0.0, "uz": 0.0, "rx": 0.0, "ry": 0.0, "rz": 0.0}
    sup = [_fixed(dim, [0]), Support(others, particles=np.array([1]))]
    stages = [Stage(4, supports=sup, footing=RigidFooting(0.01, side="right", particles=np.array([1]), rough=False)),
              Stage(8, supports=sup, footing=RigidFooting(-0.02, side="right", particles=np.array([1]), rough=False)),
              Stage(6, supports=sup, footing=RigidFooting(0.015, side="right", particles=np.array([1]), rough=False))]
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT), tension=False), stages, rtol=1e-12)
    T = res.table
    s = T["settlement"]
    np.testing.assert_allclose(T["load"], KN * np.maximum(s, 0.0), atol=1e-9)
    clear = np.abs(s) > 1e-12  # at u_n = 0 to round-off either flag is right
    assert np.array_equal(T["open"][clear], (s[clear] < 0).astype(int))
    assert T["open"].max() == 1 and T["open"][-1] == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_moment_on_a_pair_is_a_limit_at_eta_rstar_fn(dim):
    """Load control: a moment beyond eta r* f_n has no equilibrium; the limit is found within the cut size."""
    eta, P, M = 0.2, 10.0, 4.0  # capacity eta r* P = 2 (r* = 1): the limit at load factor 0.5
    p, c = pair(dim)
    sup = [_fixed(dim, [0])]
    if dim == 3:
        sup.append(Support({"rx": 0.0, "ry": 0.0, "uz": 0.0}, particles=np.array([1])))
    pre = PointLoad(np.array([1]), {"fx": -P})
    mom = PointLoad(np.array([1]), {"m" if dim == 2 else "mz": M})
    stages = [Stage(1, loads=[pre], supports=sup), Stage(10, loads=[mom], supports=sup, max_cuts=5)]
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT), rolling=eta), stages, rtol=1e-12, min_contacts=1,
                      max_iter=8)
    assert res.limit is not None and res.limit["stage"] == 1
    assert res.limit["load_factor"] * M == pytest.approx(eta * 1.0 * P, abs=M * 0.1 / 2**5 * 1.01)
    assert res.table["rolling"][-1] in (0, 1)


def test_energy_balance_at_every_step_on_a_random_packing():
    """Gravity on frictional contacts: work = stored + dissipated to 1e-8 at every step."""
    p = random_disks(100, (0, 0, 20, 5), seed=2)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), friction=0.5)
    sup = _supports(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_steps(p, c, law, [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup)], rtol=1e-11,
                          max_iter=40)
    T = res.table
    assert res.stopped is None and len(T) == 2
    assert T["sliding"].max() > 0 and T["dissipated_energy"][-1] > 0
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-8)


@pytest.mark.skipif(not stepping_system._pardiso_usable(), reason="pypardiso is not installed")
def test_pardiso_and_superlu_take_the_same_frictional_path():
    """The energy-balance case by each LU of the tangents: the same steps, contact states and movements."""
    p = random_disks(100, (0, 0, 20, 5), seed=2)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), friction=0.5)
    runs = {}
    for lu in ("superlu", "pardiso"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            runs[lu] = solve_steps(p, c, law, [Stage(4, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2))],
                                   rtol=1e-11, max_iter=40, solver=lu)
        assert runs[lu].stopped is None and runs[lu].extra["lu"] == lu
    a, b = runs["superlu"], runs["pardiso"]
    assert b.extra["factorizations"] > 0 and b.extra["superlu_fallbacks"] == 0
    for k in ("sliding", "open", "iterations"):
        assert a.table[k].tolist() == b.table[k].tolist(), k
    np.testing.assert_allclose(b.movements, a.movements, rtol=0, atol=1e-9 * np.abs(a.movements).max())


def test_a_step_out_of_solves_at_the_smallest_cut_is_tried_once_more_with_a_longer_budget():
    """Gravity on 100 frictional disks in one step that cannot be cut needs 15 solves.

    With ``max_iter`` 6 the run used to stop there and call it a limit point;
    the last try with LAST_CHANCE x 6 = 24 solves reaches equilibrium.  With
    ``max_iter`` 2 (8 in the last try) it still stops, and says so.
    """
    from grainpolar.stepping.solve import LAST_CHANCE

    assert LAST_CHANCE * 6 >= 15 > LAST_CHANCE * 2
    p = random_disks(100, (0, 0, 20, 5), seed=2)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), friction=0.5)
    stages = [Stage(1, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2), max_cuts=0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_steps(p, c, law, stages, rtol=1e-11, max_iter=6)
        short = solve_steps(p, c, law, stages, rtol=1e-11, max_iter=2)
    T = res.table
    assert res.stopped is None and res.limit is None and len(T) == 1
    assert 6 < T["iterations"][0] <= LAST_CHANCE * 6
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-8)
    assert short.limit is not None and len(short.table) == 0
    assert f"after {LAST_CHANCE * 2} solves" in short.stopped and "tried last" in short.stopped


def test_non_symmetric_tangent_assembly_equals_the_dense_sum():
    p = random_disks(30, (0, 0, 6, 6), seed=4)
    c = gp.detect_contacts(p, 0.01)
    rng = np.random.default_rng(0)
    Kc = rng.normal(size=(c.n, 3, 3))
    K = assemble_tangent(block_pattern(c.i, c.j, p.n), c, Kc, symmetric=False).toarray()
    Bi, Bj = contact_operator(c)
    ref = np.zeros((p.n * 3, p.n * 3))
    for a, Ba, ia in ((0, Bi, c.i), (1, Bj, c.j)):
        for b, Bb, ib in ((0, Bi, c.i), (1, Bj, c.j)):
            blocks = np.einsum("cki,ckl,clj->cij", Ba, Kc, Bb)
            rows = (ia[:, None] * 3 + np.arange(3))[:, :, None]
            cols = (ib[:, None] * 3 + np.arange(3))[:, None, :]
            np.add.at(ref, (np.broadcast_to(rows, blocks.shape), np.broadcast_to(cols, blocks.shape)), blocks)
    np.testing.assert_allclose(K, ref, atol=1e-12 * np.abs(ref).max())


def test_steps_csv_has_the_columns(tmp_path):
    p, c = pair(2)
    sup = [_fixed(2, [0]), Support({"uy": 0.0, "rot": 0.0}, particles=np.array([1]))]
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT)),
                      [Stage(2, supports=sup, footing=RigidFooting(0.01, side="right", particles=np.array([1])))])
    path = write_steps_csv(tmp_path, res.table, "dem")
    lines = path.read_text().splitlines()
    assert path.name == "dem_steps.csv" and len(lines) == 3
    head = lines[0].split(",")
    for col in ("step", "stage", "load_factor", "settlement", "load", "iterations", "residual", "sliding", "open",
                "rolling", "work", "stored_energy", "dissipated_energy"):
        assert col in head


def test_a_particle_without_contacts_on_a_support_is_removed_not_singular():
    """A contact-free disk on the supported base has a free rotation: it is a rattler, not a mechanism.

    Before: kept because a support held its translations, CHOLMOD found the tangent not
    positive definite and even the linear law stopped at load factor 0.
    """
    x = np.array([[1.0, 1.0], [1.0, 3.0], [6.0, 1.0]])
    p = Packing(x, np.ones(3))
    c = gp.contacts_from_pairs(p, [0], [1])
    sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"rot": 0.0}, particles=np.array([0]))]
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup)]
    with pytest.warns(gp.dem.RattlerWarning, match="removed 1 particle"):
        res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT)), stages, rtol=1e-12)
    assert res.stopped is None and len(res.table) == 2
    assert res.removed.tolist() == [False, False, True]
    weight = 1.0 * 10.0 * np.pi  # the upper disk's, carried by the one contact
    assert res.forces[0, 1] == pytest.approx(-weight, rel=1e-10)


def _column_of_three():
    """Disk 1 between two held disks 0 (below) and 2 (above), loaded by its weight."""
    p = Packing(np.array([[0.0, 0.0], [0.0, 2.0], [0.0, 4.0]]), np.ones(3))
    c = gp.contacts_from_pairs(p, [0, 1], [1, 2])
    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, particles=np.array([0, 2]))]
    return p, c, sup


def test_prestressed_stage_switches_the_law_on_and_releases_the_tension():
    """Stage(law="linear"): the linear state (lower contact pressed by W/2, upper pulled by W/2), then
    tension=False switched on: the upper contact opens, its W/2 is released and the lower carries W.

    Energies (closed form): linear stage W^2/(4 k_n); the opened contact's tension energy
    W^2/(8 k_n) is lost at the switch; the release does 3 W^2/(8 k_n); stored at the end W^2/(2 k_n).
    """
    p, c, sup = _column_of_three()
    W = 1.0 * 10.0 * np.pi
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False)
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear", release=3), Stage(1, supports=sup)]
    res = solve_steps(p, c, law, stages, rtol=1e-12, min_contacts=1)
    T = res.table
    assert res.stopped is None and len(T) == 2 + 3 + 1
    assert T["open"].tolist() == [0, 0, 1, 1, 1, 1] and T["stage"].tolist() == [0] * 5 + [1]
    # the linear stage: both springs share the weight
    assert T["stored_energy"][1] == pytest.approx(W**2 / (4 * KN), rel=1e-10)
    assert res.movements[1, 1] == pytest.approx(-W / KN, rel=1e-10)
    assert res.forces[0, 1] == pytest.approx(-W, rel=1e-10) and res.forces[1, 1] == 0.0
    assert T["opening_loss"][-1] == pytest.approx(W**2 / (8 * KN), rel=1e-10)
    assert T["work"][-1] == pytest.approx(5 * W**2 / (8 * KN), rel=1e-10)
    assert T["stored_energy"][-1] == pytest.approx(W**2 / (2 * KN), rel=1e-10)
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-10)
    # the same end state as the contact law from the stress-free state (path-independent here)
    direct = solve_steps(p, c, law, [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup), Stage(1, supports=sup)],
                         rtol=1e-12, min_contacts=1)
    np.testing.assert_allclose(direct.movements, res.movements, atol=1e-12 * W / KN)


def test_stage_law_and_release_are_checked():
    with pytest.raises(gp.errors.ParameterError, match="stage law: expected None"):
        Stage(1, law="elastic")
    with pytest.raises(gp.errors.ParameterError, match="stage release: expected an integer >= 1"):
        Stage(1, law="linear", release=0)


def _hex_lattice(nx, ny, r=0.5, seed=0):
    """Rows of touching disks (every disk of a row above rests on two below), radii 1e-4 apart."""
    rows = []
    for j in range(ny):
        m = nx - (j % 2)
        rows.append(np.c_[r * (1 + j % 2) + 2 * r * np.arange(m), np.full(m, r + j * r * np.sqrt(3))])
    x = np.vstack(rows)
    radii = np.full(len(x), r) * (1 - 1e-4 * np.random.default_rng(seed).random(len(x)))
    return Packing(x, radii)


def _footing_stages(width, settlement, steps=6):
    sup = _supports(2)
    return [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear", release=1),
            Stage(steps, supports=sup, footing=RigidFooting(settlement, side="top", start=0, stop=width / 4))]


def test_merit_iteration_takes_a_footing_where_newton_chatters():
    """No-tension, friction and rolling on a lattice: prestress, switch-on and footing all reach equilibrium.

    Newton on the out-of-balance norm (the scheme before the merit function) stalls on this path at
    load factor 0.71 of the footing stage (flags chattering); the merit iteration converges every step.
    """
    p = _hex_lattice(8, 8)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    res = solve_steps(p, c, law, _footing_stages(8.0, 0.032), rtol=1e-8)
    T = res.table
    assert res.stopped is None and res.detached.size == 0
    assert T["stage"][-1] == 1 and T["load_factor"][-1] == pytest.approx(1.0)
    assert T["residual"].max() <= 1e-8
    assert T["sliding"][-1] > 0 and T["open"][-1] > 0 and T["rolling"][-1] > 0
    assert np.all(np.diff(T["settlement"][T["stage"] == 1]) > 0)
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-8)
    # the equilibrium is that of the contact law: the out-of-balance of the returned forces is tiny
    from grainpolar.dem import out_of_balance

    f = gp.stepping.gravity_vector(p, GravityLoad(1.0, 10.0)).reshape(p.n, 3)
    net = out_of_balance(p, c, res.forces, f)
    foot = RigidFooting(0.032, side="top", start=0, stop=2.0).rows(p)
    held = np.zeros(p.n, dtype=bool)
    held[foot] = True
    for s in _supports(2):
        from grainpolar.boundary import constraints

        held[constraints(p, [s], 0.05)[0] // 3] = True
    internal = out_of_balance(p, c, res.forces, np.zeros_like(f))  # B^T F, the scale of rtol
    assert np.linalg.norm(net[~held]) <= 1.01e-8 * max(np.linalg.norm(f), np.linalg.norm(internal))


def test_a_disk_that_slides_off_is_detached_and_the_run_goes_on():
    """A disk resting at 45 degrees on one disk of a lattice's top row, mu = 0.5 < tan 45: it has no equilibrium.

    It is detached with a MechanismWarning naming its row; the rest of the path converges.
    """
    base = _hex_lattice(12, 12)
    y = base.centres[:, 1]
    row = np.flatnonzero(y > y.max() - 1e-9)  # the top row, by x
    keep = np.setdiff1d(np.arange(base.n), row[5:6])  # a gap right of row[4]: the new disk touches row[4] only
    x = base.centres[row[4]] + np.array([np.sin(np.pi / 4), np.cos(np.pi / 4)]) * 1.0
    p = Packing(np.vstack([base.centres[keep], x]), np.r_[base.radii[keep], 0.5 * (1 - 1e-9)])
    c = gp.detect_contacts(p, 0.01)
    extra = p.n - 1
    assert ((c.i == extra) | (c.j == extra)).sum() == 1
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2), law="linear", release=1),
              Stage(1, supports=_supports(2))]
    with pytest.warns(gp.stepping.MechanismWarning, match=f"rows {extra}"):
        res = solve_steps(p, c, law, stages, rtol=1e-8, min_contacts=1)
    assert res.stopped is None and res.detached.tolist() == [extra]
    assert res.table["detached"][-1] == 1
    np.testing.assert_allclose(res.table["work"], res.table["stored_energy"] + res.table["dissipated_energy"],
                               rtol=1e-8)
    with pytest.raises(gp.errors.ParameterError, match="mechanisms must be 'detach' or 'stop'"):
        solve_steps(p, c, law, stages, mechanisms="ignore")
    stopped = solve_steps(p, c, law, stages, rtol=1e-8, min_contacts=1, mechanisms="stop")
    assert stopped.stopped is not None and f"rows {extra}" in stopped.stopped and stopped.detached.size == 0


def test_a_footing_step_of_more_than_half_a_radius_is_cut_not_taken_for_a_mechanism():
    """A rough footing pushed 0.6 radii in one step: the first, capped updates carry the disks under it past half
    their radius (the runaway test), though they stand.  The step is cut, and the path is that of two steps, load
    for load.  Before, those disks were detached at once (0.3 of the 64 may be) and the footing pushed a hole:
    17427 instead of 21395, or a negative load with the footing's own disks detached as well."""
    p = _hex_lattice(8, 8)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    one = solve_steps(p, c, law, _footing_stages(8.0, 0.3, steps=1), rtol=1e-8, max_detached=0.3)
    two = solve_steps(p, c, law, _footing_stages(8.0, 0.3, steps=2), rtol=1e-8, max_detached=0.3)
    assert one.stopped is None and one.detached.size == 0 and two.detached.size == 0
    on1, on2 = one.table["stage"] == 1, two.table["stage"] == 1
    assert one.table["cuts"][on1].tolist() == [1, 0] and two.table["cuts"][on2].tolist() == [0, 0]
    np.testing.assert_allclose(one.table["load"][on1], two.table["load"][on2], rtol=1e-12)
    assert one.table["load"][on1][-1] > 2e4


def test_particles_that_ran_away_in_larger_tries_go_when_the_smallest_step_has_no_equilibrium(monkeypatch):
    """A disk runs away in a step's first try; the step is cut, and no smaller try converges while it is in.  At the
    smallest step it is detached after all and the run goes on.  Before, the run stopped there (the 1e5-disk
    switch-on: cut to 1/64 of its release with nothing detached, then 1.4e-6 after 320 solves, a limit point)."""
    from grainpolar.stepping import iteration as it

    base = _hex_lattice(6, 6)
    y = base.centres[:, 1]
    top = int(np.flatnonzero(y > y.max() - 1e-9)[2])
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    stages = [Stage(1, loads=[PointLoad([top], {"fy": -1.0})], supports=_supports(2), max_cuts=2)]
    tries = []
    step = it.StepSystem.step

    def forced(self, start, f_ext, cm, uc, guess=None):
        tries.append(bool(self.detached[top]))
        if len(tries) == 1:
            raise it.Runaway("forced runaway", np.array([top]), np.array([top]))
        if not self.detached[top]:
            raise it.StepFailed("forced: no equilibrium while it is in")
        return step(self, start, f_ext, cm, uc, guess)

    monkeypatch.setattr(it.StepSystem, "step", forced)
    with pytest.warns(gp.stepping.MechanismWarning, match=rf"after 1 particle\(s\) ran away in its larger tries; "
                      rf"detached 1 particle\(s\) \(rows {top}\)"):
        res = solve_steps(base, gp.detect_contacts(base, 0.01), law, stages, rtol=1e-8, max_detached=0.05)
    assert res.stopped is None and res.detached.tolist() == [top]
    # tries: the first (runaway, cut), 1/2 and 1/4 (no equilibrium), then 1/4 again without it, and on to the end
    assert tries[:4] == [False, False, False, True] and all(tries[3:])


def test_a_particle_carried_by_a_prescribed_movement_is_no_runaway():
    """The runaway test counts the free DOFs only: the footing's own disks, moved 0.6 radii by their prescribed
    settlement in a step that may not be cut, are not falling.  Before, they were named and detached, and the
    footing pushed nothing (a load of -24); now the disk carried under it is (a step too large for the test)."""
    p = _hex_lattice(8, 8)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    footing = RigidFooting(0.3, side="top", start=0, stop=2.0)
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2), law="linear", release=1),
              Stage(1, supports=_supports(2), footing=footing, max_cuts=0)]
    with pytest.warns(gp.stepping.MechanismWarning):
        res = solve_steps(p, c, law, stages, rtol=1e-8, max_detached=0.3)
    assert res.stopped is None and 0 < res.detached.size < 3
    assert not np.isin(res.detached, footing.rows(p)).any()
    assert res.table["load"][-1] > 1e4


def test_a_group_left_joined_only_to_itself_is_detached_with_the_particle_it_stood_on():
    """Two touching disks resting on one disk above a lattice: when that disk is detached, the pair keeps its
    mutual contact but touches nothing held, a rigid-body movement no contact resists.  It goes too; before,
    only particles left with no contact went, and the next tangent was singular (at the law's switch-on on
    1e5 deposited disks, after 937 loose particles were detached: SuperLU, "exactly singular")."""
    from grainpolar.stepping.iteration import StepSystem

    base = _hex_lattice(6, 6)
    y = base.centres[:, 1]
    top = np.flatnonzero(y > y.max() - 1e-9)
    d1 = base.centres[top[2]] + np.array([0.0, 1.0])
    pair = d1 + np.array([[-0.5, np.sqrt(3) / 2], [0.5, np.sqrt(3) / 2]])
    p = Packing(np.vstack([base.centres, d1, pair]), np.r_[base.radii, np.full(3, 0.5 * (1 - 1e-9))])
    c = gp.detect_contacts(p, 0.01)
    a, b, e = base.n, base.n + 1, base.n + 2
    on_pair = ((c.i == b) | (c.j == b) | (c.i == e) | (c.j == e))
    assert on_pair.sum() == 3  # b-e, b-a, e-a: the pair touches a only, and each other
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5)
    sysm = StepSystem(p, c, law, np.arange(p.n), "auto", 1e-8, 20, "merit", 1e-9)
    held = np.zeros((p.n, 3), dtype=bool)
    held[np.flatnonzero(y < 0.5 + 1e-6), :2] = True  # the bottom row
    cut = sysm.detach(np.array([a]), held.ravel())
    assert np.flatnonzero(sysm.detached).tolist() == [a, b, e]
    assert cut[on_pair].all() and cut.sum() == on_pair.sum() + 1  # and a's contact on the lattice
    # without knowing what is held, only the particle itself goes (the former rule): the pair stays
    again = StepSystem(p, c, law, np.arange(p.n), "auto", 1e-8, 20, "merit", 1e-9)
    again.detach(np.array([a]))
    assert np.flatnonzero(again.detached).tolist() == [a]
    # a pair with one prescribed DOF, b's ux (a disk on a side with ux = 0), still moves up and down: it goes
    # (before, one held DOF held its group: the full strip footing's free-rolling switch-on, "exactly singular")
    for dofs, goes in (([0], True), ([0, 1], True), ([0, 1, 2], False)):
        one = held.copy()
        one[b, dofs] = True
        sysm = StepSystem(p, c, law, np.arange(p.n), "auto", 1e-8, 20, "merit", 1e-9)
        sysm.detach(np.array([a]), one.ravel())
        assert np.flatnonzero(sysm.detached).tolist() == ([a, b, e] if goes else [a]), dofs
    # b's and e's ux: the pair may still slide up and down together
    both = held.copy()
    both[[b, e], 0] = True
    sysm = StepSystem(p, c, law, np.arange(p.n), "auto", 1e-8, 20, "merit", 1e-9)
    sysm.detach(np.array([a]), both.ravel())
    assert np.flatnonzero(sysm.detached).tolist() == [a, b, e]
    # b's ux and e's uy, b and e side by side: still the rotation about e's centre; with b's uy too, none is left
    both[e, :] = [False, True, False]
    sysm = StepSystem(p, c, law, np.arange(p.n), "auto", 1e-8, 20, "merit", 1e-9)
    sysm.detach(np.array([a]), both.ravel())
    assert np.flatnonzero(sysm.detached).tolist() == [a, b, e]
    both[b, 1] = True
    sysm = StepSystem(p, c, law, np.arange(p.n), "auto", 1e-8, 20, "merit", 1e-9)
    sysm.detach(np.array([a]), both.ravel())
    assert np.flatnonzero(sysm.detached).tolist() == [a]


def test_a_falling_disk_is_detached_within_a_few_solves(monkeypatch):
    """A particle past half its radius while its updates are still capped is falling: detached at once.

    Before, the step spent ``max_iter`` solves (80) on the fall before the runaway was named: 87 solves in
    all against 10 now, with the same detached disk and the same converged path (at 1e4 deposited disks the
    switch-on spent 80 solves on each such fall).
    """
    from grainpolar.stepping import system

    count = [0]
    solve = system.TangentSolver.solve

    def counted(self, rhs):
        count[0] += 1
        return solve(self, rhs)

    monkeypatch.setattr(system.TangentSolver, "solve", counted)
    p, _, _ = _disk_at_45_degrees()
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2), law="linear", release=1),
              Stage(1, supports=_supports(2))]
    with pytest.warns(gp.stepping.MechanismWarning, match=f"rows {p.n - 1}"):
        res = solve_steps(p, gp.detect_contacts(p, 0.01), law, stages, rtol=1e-8, min_contacts=1)
    assert res.stopped is None and res.detached.tolist() == [p.n - 1]
    assert count[0] <= 20


def test_a_stall_held_by_a_few_particles_is_a_local_mechanism(monkeypatch):
    """Iterations that make no progress while the out-of-balance sits on a few particles detach them.

    The stall is forced (no line search succeeds, the iterate stays) with the whole out-of-balance on one
    loaded disk; at 1e4 deposited disks three surface particles, whose contacts flipped between states at
    a kink of the law, stalled a footing step through 300 solves this way.  Before, such a step ran its
    max_iter solves and was cut, down to the smallest step, and the run stopped.
    """
    from grainpolar.stepping import iteration as it

    base = _hex_lattice(6, 6)
    y = base.centres[:, 1]
    top = int(np.flatnonzero(y > y.max() - 1e-9)[2])
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    stages = [Stage(1, loads=[PointLoad([top], {"fy": -1.0})], supports=_supports(2))]
    c = gp.detect_contacts(base, 0.01)
    monkeypatch.setattr(it.StepSystem, "_search", lambda self, *a, **k: (None, 0.0, None))  # the iterate never moves
    with pytest.warns(gp.stepping.MechanismWarning, match=rf"1 particle\(s\) hold the whole out-of-balance .*rows {top}\)"):
        res = solve_steps(base, c, law, stages, rtol=1e-8, max_detached=0.05)
    assert res.stopped is None and res.detached.tolist() == [top]
    monkeypatch.setattr(it, "STALL_PARTICLES", 0)  # a stall on more particles than that: cut, then stopped
    stopped = solve_steps(base, c, law, stages, rtol=1e-8, max_detached=0.05)
    assert stopped.stopped is not None and stopped.detached.size == 0



def test_the_merit_iteration_evaluates_each_iterate_once(monkeypatch):
    """The full step the line search took is not evaluated again by the next iteration, and the path is unchanged.

    The search evaluates the full Newton step (it is taken when it halves the out-of-balance force); the next
    iteration evaluated the same movements again: 457 of 3766 evaluations of a 500-disk footing.
    """
    from grainpolar.stepping import iteration as it

    base = _hex_lattice(6, 6)
    y = base.centres[:, 1]
    top = int(np.flatnonzero(y > y.max() - 1e-9)[2])
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    stages = [Stage(4, loads=[PointLoad([top], {"fx": 300.0, "fy": -1000.0})], supports=_supports(2))]
    c = gp.detect_contacts(base, 0.01)
    calls = []
    evaluate = it.StepSystem.evaluate

    def recorded(self, state_n, U):
        calls.append((state_n, U.copy()))  # the state itself: an id may be reused once a state is freed
        return evaluate(self, state_n, U)

    monkeypatch.setattr(it.StepSystem, "evaluate", recorded)
    res = solve_steps(base, c, law, stages, rtol=1e-10)
    assert res.stopped is None and res.table["sliding"].max() > 0  # iterations with the flags changing
    twice = sum(a[0] is b[0] and np.array_equal(a[1], b[1]) for a, b in itertools.pairwise(calls))
    assert twice == 0
    # the hand-over changes nothing: the iterations without it (the search's evaluation dropped) take the same path
    search = it.StepSystem._search
    monkeypatch.setattr(it.StepSystem, "_search", lambda self, *a, **k: search(self, *a, **k)[:2] + (None,))
    calls.clear()
    again = solve_steps(base, c, law, stages, rtol=1e-10)
    assert sum(a[0] is b[0] and np.array_equal(a[1], b[1]) for a, b in itertools.pairwise(calls)) > 0
    assert np.array_equal(again.table["iterations"], res.table["iterations"])
    assert np.array_equal(again.movements, res.movements)

def _disk_at_45_degrees():
    """The lattice of the test above with its disk at 45 degrees on row[4] of the top row (no equilibrium)."""
    base = _hex_lattice(12, 12)
    y = base.centres[:, 1]
    row = np.flatnonzero(y > y.max() - 1e-9)
    keep = np.setdiff1d(np.arange(base.n), row[5:6])
    x = base.centres[row[4]] + np.array([np.sin(np.pi / 4), np.cos(np.pi / 4)]) * 1.0
    with_disk = Packing(np.vstack([base.centres[keep], x]), np.r_[base.radii[keep], 0.5 * (1 - 1e-9)])
    return with_disk, base.subset(keep), float(x[0])


def test_a_footing_pushes_the_surface_that_a_detached_disk_left():
    """The disk falls out at the switch-on; a footing over it then acts on the particles below it.

    Its path equals the footing's on the same packing without that disk (a detached disk carries nothing);
    before, the footing's rows still held the detached disk, fixed where it was, and the footing pushed a
    different surface with that disk's weight in its load.
    """
    p, without, x = _disk_at_45_degrees()
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)

    def stages():
        return [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2), law="linear", release=1),
                Stage(3, supports=_supports(2), footing=RigidFooting(0.01, side="top", start=x - 3.0, stop=x + 0.6))]

    with pytest.warns(gp.stepping.MechanismWarning):
        res = solve_steps(p, gp.detect_contacts(p, 0.01), law, stages(), rtol=1e-9, min_contacts=1)
    ref = solve_steps(without, gp.detect_contacts(without, 0.01), law, stages(), rtol=1e-9, min_contacts=1)
    assert res.stopped is None and res.detached.tolist() == [p.n - 1]
    on, on_ref = res.table["stage"] == 1, ref.table["stage"] == 1
    assert on.sum() == on_ref.sum() == 3
    # (7e-6: the disk pressed on row[4] through the gravity stage and the switch-on, a history the reference lacks)
    np.testing.assert_allclose(res.table["load"][on], ref.table["load"][on_ref], rtol=1e-4)
    # the detached disk is out of the count: more may be refused
    with pytest.raises(gp.errors.ParameterError, match=r"max_detached must be a fraction in \[0, 1\], got 2"):
        solve_steps(p, gp.detect_contacts(p, 0.01), law, stages(), max_detached=2)
    refused = solve_steps(p, gp.detect_contacts(p, 0.01), law, stages(), rtol=1e-9, min_contacts=1, max_detached=0.0)
    assert refused.stopped is not None and refused.detached.size == 0


def test_a_second_detachment_names_its_own_contacts():
    """The 45-degree disk falls at the switch-on (1 contact); a disk on two disks of the top row, pushed sideways
    in a later stage, is detached with its 2 contacts.  Before, the warning counted every contact cut so far (3)."""
    p0, _, _ = _disk_at_45_degrees()
    y = p0.centres[:, 1]
    row = np.flatnonzero(np.abs(y - y[:-1].max()) < 1e-6)
    row = row[np.argsort(p0.centres[row, 0])]
    on_two = 0.5 * (p0.centres[row[8]] + p0.centres[row[9]]) + np.array([0.0, np.sqrt(3) / 2])
    p = Packing(np.vstack([p0.centres, on_two]), np.r_[p0.radii, 0.5 * (1 - 1e-9)])
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=_supports(2), law="linear", release=1),
              Stage(1, supports=_supports(2)),
              Stage(2, loads=[PointLoad([p.n - 1], {"fx": 20.0})], supports=_supports(2))]
    with pytest.warns(gp.stepping.MechanismWarning) as caught:
        res = solve_steps(p, c, law, stages, rtol=1e-8, min_contacts=1, max_detached=0.05)
    assert res.stopped is None and res.detached.tolist() == [p.n - 2, p.n - 1]
    said = [str(w.message) for w in caught if isinstance(w.message, gp.stepping.MechanismWarning)]
    assert len(said) == 2
    assert f"(rows {p.n - 2}): they stay where they are and their 1 contact(s)" in said[0]
    assert f"(rows {p.n - 1}): they stay where they are and their 2 contact(s)" in said[1]


def test_merit_iteration_needs_circular_cones():
    p, c = pair(3)
    law = ContactLaw(gp.Springs(KN, KS, GT, kt=300.0), friction=0.5)
    with pytest.raises(gp.errors.ParameterError, match="needs circular cones .* ks = 400.0 and kt = 300.0"):
        solve_steps(p, c, law, [Stage(1, supports=[_fixed(3, [0])])], min_contacts=1)


def test_gmres_with_the_hessian_v_cycle_gives_the_direct_path():
    """The Krylov solves of large systems (forced here on a small one) reach the same path as SuperLU."""
    p = _hex_lattice(6, 6)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    direct = solve_steps(p, c, law, _footing_stages(6.0, 0.008, 2), rtol=1e-10, krylov=False)
    krylov = solve_steps(p, c, law, _footing_stages(6.0, 0.008, 2), rtol=1e-10, krylov=True)
    assert direct.table["sliding"][-1] > 0 and direct.table["open"][-1] > 0
    assert direct.stopped is None and krylov.stopped is None
    assert len(krylov.table) == len(direct.table)
    np.testing.assert_allclose(krylov.table["load"], direct.table["load"], rtol=1e-7)
    scale = np.abs(direct.movements).max()
    assert np.abs(krylov.movements - direct.movements).max() <= 1e-6 * scale


def test_halving_the_footing_steps_moves_its_curve_by_less_than_one_percent():
    """Step-size objectivity on the lattice footing: 6 and 12 steps give the same load-settlement curve."""
    p = _hex_lattice(8, 8)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    curves = []
    for n in (6, 12):
        res = solve_steps(p, c, law, _footing_stages(8.0, 0.032, n), rtol=1e-10)
        T = res.table
        assert res.stopped is None
        on = T["stage"] == 1
        curves.append((T["settlement"][on], T["load"][on]))
    (s1, q1), (s2, q2) = curves
    assert q1.max() > 0 and np.all(np.diff(s1) > 0)
    fine = np.interp(s1, s2, q2)
    assert np.abs(fine - q1).max() <= 0.01 * q1.max()


def test_a_tall_column_settles_under_its_weight_in_one_solve_of_the_linear_stage():
    """A linear (prestress) stage is solved exactly by its first solve, however far the particles move.

    The update cap of the nonlinear iterations (a quarter of the mean radius) held this 300-disk column,
    whose top settles by about 70 radii, to capped updates until the step failed after 80 solves (a 1e6-disk
    MFEM run spent 30 minutes in its gravity step so).
    """
    from grainpolar.dem import solve_dem
    from grainpolar.generate import square_lattice

    p = square_lattice(3, 300)
    c = gp.detect_contacts(p, 0.01)
    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    springs = gp.Springs(1e4, 4e3, 1e2)
    law = ContactLaw(springs, friction=0.5, tension=False)
    res = solve_steps(p, c, law, [Stage(1, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear")], rtol=1e-10,
                      min_contacts=1)
    assert res.stopped is None and res.table["iterations"].tolist() == [1]
    f = gp.stepping.gravity_vector(p, GravityLoad(1.0, 10.0)).reshape(p.n, 3)
    ref = solve_dem(p, c, springs, sup, [gp.PointLoad(np.arange(p.n), {"fx": f[:, 0], "fy": f[:, 1]})])
    assert np.abs(ref.movements[:, 1]).max() > 60 * 0.5  # far beyond the cap
    assert np.abs(res.movements - ref.movements).max() <= 1e-9 * np.abs(ref.movements).max()
