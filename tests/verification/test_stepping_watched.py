"""Watched pairs (``ContactLaw(reach=...)``): neighbours that become contacts when their gap closes.

Expected values by hand: a disk pushed by a prescribed movement ``s`` towards a
fixed neighbour it is ``g`` away from carries ``k_n max(s - g, 0)``; without
a reach it passes through the neighbour and carries nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

import grainpolar as gp
from grainpolar.boundary import Support
from grainpolar.errors import ParameterError
from grainpolar.generate import random_disks
from grainpolar.laws import ContactLaw, frozen_potential, update_local
from grainpolar.laws.gaps import with_watched_pairs
from grainpolar.laws.potential import caps
from grainpolar.laws.state import initial_state
from grainpolar.packing import Packing
from grainpolar.stepping import RigidFooting, Stage, solve_steps

KN, KS, GT = 1000.0, 400.0, 50.0
GAP = 0.1


def _row(dim):
    """Disks (spheres) of radius 1 on the x axis: Z - A touch, A . B are GAP apart, B - C touch; Z, A, C fixed."""
    x = np.zeros((4, dim))
    x[:, 0] = [-2.0, 0.0, 2.0 + GAP, 4.0 + GAP]
    p = Packing(x, np.ones(4))
    contacts = gp.detect_contacts(p, 0.01)
    assert {(int(a), int(b)) for a, b in zip(contacts.i, contacts.j)} == {(0, 1), (2, 3)}
    names = ("ux", "uy", "rot") if dim == 2 else ("ux", "uy", "uz", "rx", "ry", "rz")
    fixed = Support({k: 0.0 for k in names}, particles=np.array([0, 1, 3]))
    others = Support({k: 0.0 for k in names[1:]}, particles=np.array([2]))
    return p, contacts, [fixed, others]


def _push(dim, reach, settlement=0.25, steps=10):
    p, c, sup = _row(dim)
    # B pushed from the right towards A: its contact with C opens, its gap with A closes at s = GAP
    push = RigidFooting(settlement, side="right", particles=np.array([2]), rough=False)
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False, friction=0.5, rolling=0.1, reach=reach)
    return solve_steps(p, c, law, [Stage(steps, supports=sup, footing=push)], rtol=1e-12, min_contacts=1)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_watched_pair_closes_at_its_gap(dim):
    res = _push(dim, reach=0.2)
    T = res.table
    s = T["settlement"]
    np.testing.assert_allclose(T["load"], KN * np.maximum(s - GAP, 0.0), rtol=1e-9, atol=1e-9)
    closed = s > GAP + 1e-12
    assert np.array_equal(T["new_contacts"], closed.astype(int))
    assert np.all(T["open"] == 1)  # B - C opened at the first step and stays open
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-9, atol=1e-12)
    net = res.extra["network"]
    assert net.n == 3 and res.extra["watched"].tolist() == [False, True, False]  # pairs (0, 1), (1, 2), (2, 3)
    # the force on particle i = A (row 1) of the pair (A, B): pushed away from B, along -x
    assert res.forces.shape[0] == 3 and res.forces[1, 0] == pytest.approx(-KN * (0.25 - GAP), rel=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_without_a_reach_the_disk_passes_through_its_neighbour(dim):
    res = _push(dim, reach=0.0)
    np.testing.assert_allclose(res.table["load"], 0.0, atol=1e-9)
    assert np.all(res.table["new_contacts"] == 0) and "network" not in res.extra


def test_a_linear_stage_leaves_the_watched_pairs_apart():
    """A linear stage gives them no stiffness; they count as new contacts only once their gap has closed."""
    p, c, sup = _row(2)
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False, friction=0.5, reach=0.2)
    push = RigidFooting(0.25, side="right", particles=np.array([2]), rough=False)
    stages = [Stage(1, supports=sup, law="linear"), Stage(5, supports=sup, footing=push)]
    T = solve_steps(p, c, law, stages, rtol=1e-12, min_contacts=1).table
    assert T["new_contacts"][0] == 0 and T["new_contacts"][-1] == 1
    foot = T["stage"] == 1
    np.testing.assert_allclose(T["load"][foot], KN * np.maximum(T["settlement"][foot] - GAP, 0.0), rtol=1e-9,
                               atol=1e-9)


def test_a_pair_beyond_the_reach_is_not_watched():
    res = _push(2, reach=0.04)  # the gap is 0.1 of a diameter sum 2: 0.05 > 0.04
    np.testing.assert_allclose(res.table["load"], 0.0, atol=1e-9)


def test_watched_pairs_are_the_pairs_within_the_reach_that_are_not_contacts():
    p = random_disks(200, (0, 0, 14, 14), seed=3)
    c = gp.detect_contacts(p, 0.01)
    merged, watched = with_watched_pairs(p, c, 0.15)
    near = gp.detect_contacts(p, 0.15)
    assert merged.n == near.n and watched.sum() == near.n - c.n
    key = merged.i * p.n + merged.j
    assert np.all(np.diff(key) > 0)  # sorted by pair, as the assembly needs
    np.testing.assert_array_equal(merged.i[~watched], c.i)  # the packing's contacts are the others
    np.testing.assert_array_equal(merged.j[~watched], c.j)
    np.testing.assert_allclose(merged.normal[~watched], c.normal, rtol=0, atol=1e-15)
    pairs = {(int(a), int(b)) for a, b in zip(merged.i, merged.j)}
    assert pairs == {(int(a), int(b)) for a, b in zip(near.i, near.j)}
    assert np.all(merged.gap[watched] > 0.01 * (p.radii[merged.i] + p.radii[merged.j])[watched] - 1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_frozen_potential_counts_the_gap_in(dim):
    """Its forces are those of the return mapping at the current caps, and its gradient is them (FD 1e-6)."""
    rng = np.random.default_rng(dim)
    p = random_disks(60, (0, 0, 8, 8), seed=4) if dim == 2 else gp.generate.random_spheres(50, (0, 0, 0, 4, 4, 4), seed=4)
    c0 = gp.detect_contacts(p, 0.01)
    c, watched = with_watched_pairs(p, c0, 0.3)
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False, friction=0.4, rolling=0.2, reach=0.3).bind(p, c, watched)
    assert np.all(law.gap[~watched] == 0) and np.all(law.gap[watched] > 0)
    state = initial_state(c.n, dim)
    scale = np.where(watched, law.gap, 0.01)[:, None]
    total = rng.normal(size=(c.n, law.stiffness.shape[1])) * scale  # watched pairs on both sides of closing
    new, _ = update_local(law, state, total)
    closing = watched & ~new.open
    assert closing.any() and (watched & new.open).any()
    np.testing.assert_allclose(new.forces[closing, 0], KN * (total[closing, 0] + law.gap[closing]), rtol=1e-12)
    g = caps(law, new.forces[:, 0], ~new.open)
    _, F, _, _ = frozen_potential(law, state, total, g)
    np.testing.assert_allclose(F, new.forces, rtol=1e-10, atol=1e-10)
    h = 1e-7
    for comp in range(total.shape[1]):
        dt = np.zeros_like(total)
        dt[:, comp] = h
        fd = (frozen_potential(law, state, total + dt, g)[0] - frozen_potential(law, state, total - dt, g)[0]) / (2 * h)
        np.testing.assert_allclose(fd, F[:, comp], rtol=1e-6, atol=1e-6 * np.abs(F).max())


def test_reach_needs_no_tension_and_springs():
    with pytest.raises(ParameterError, match="reach"):
        ContactLaw(gp.Springs(KN, KS, GT), reach=0.1)
    with pytest.raises(ParameterError, match="reach"):
        ContactLaw(gp.Springs(KN, KS, GT), tension=False, reach=-1.0)


def _hanging_rows(cols=6, rows=5, gap=0.02):
    """Rows of touching disks (r = 0.5) stacked ``gap`` apart: only the watched pairs can carry a row's weight."""
    x, y = np.meshgrid(np.arange(cols, dtype=float), np.arange(rows) * (1.0 + gap))
    return Packing(np.column_stack([x.ravel(), y.ravel()]), np.full(cols * rows, 0.5))


def test_rows_held_only_by_watched_pairs_settle_on_them_and_mfem_on_the_particles_follows():
    """Each row falls by the gap onto the one below; the weight then reaches the base (the DEM and MFEM alike).

    Without a reach no static equilibrium exists (a row hangs on nothing): the check that the pairs do carry it.
    MFEM with interpolated kinematics and a node on each particle is the DEM itself, watched pairs included.
    """
    from grainpolar.mfem import structured_mesh
    from grainpolar.mfem.stepping import solve_mfem_steps
    from grainpolar.stepping import GravityLoad

    P = _hanging_rows()
    c = gp.detect_contacts(P, 0.01)
    assert np.allclose(np.abs(c.normal[:, 0]), 1.0)  # the packing's contacts are horizontal only
    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    stages = [Stage(4, loads=[GravityLoad(1.0, 10.0)], supports=sup)]
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1, reach=0.05)
    dem = solve_steps(P, c, law, stages, rtol=1e-10)
    assert dem.stopped is None
    assert dem.table["new_contacts"][-1] == 24  # 6 columns x 4 gaps between the 5 rows
    base = P.centres[:, 1] < 0.1
    weight = 10.0 * float(np.sum(np.pi * P.radii[~base] ** 2))  # of the rows above the base
    up = dem.movements[:, 1]
    assert np.all(up[~base] < -0.02)  # every row above the base fell by its gap and more
    net = dem.extra["network"]
    fy = np.zeros(P.n)
    np.add.at(fy, net.i, dem.forces[:, 1])  # the force on i; on j it is minus that
    np.add.at(fy, net.j, -dem.forces[:, 1])
    assert fy[~base].sum() == pytest.approx(weight, rel=1e-8)  # the contacts carry the rows' weight
    w = dem.extra["watched"]
    assert np.abs(dem.forces[~w, 1]).max() <= 1e-8 * weight  # and the packing's horizontal contacts none of it
    lo, hi = P.centres.min(axis=0), P.centres.max(axis=0)
    mesh = structured_mesh([lo[0], lo[1], hi[0], hi[1]], (5, 4), 1)
    mf = solve_mfem_steps(P, c, law, mesh, stages, kinematics="interpolated", rtol=1e-10)
    assert len(mf.table) == len(dem.table) and mf.table["new_contacts"][-1] == 24
    assert np.abs(mf.movements - dem.movements).max() <= 1e-9 * np.abs(dem.movements).max()
    fixed = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    alone = solve_steps(P, c, fixed, stages, rtol=1e-10)
    assert len(alone.table) == 0 and "singular" in alone.stopped  # the rows have nothing to rest on


def test_overlaps_are_found_at_the_moved_packing_however_far_apart_the_pair_started():
    """A disk that travels 2.5 radii into one it started 1.5 (r_i + r_j) from overlaps it by 0.5 radii.

    The check used to look only at pairs within 1.3 (r_i + r_j) of each other in the packing as read, so on
    the updated geometry (reach 0.5) it found none of the pairs that had passed through each other.
    """
    from grainpolar.laws.gaps import overlapping_pairs

    p = Packing(np.array([[0.0, 0.0], [6.0, 0.0], [3.1, 5.0]]), np.ones(3))
    network = gp.detect_contacts(p, 0.01)
    assert network.n == 0
    u = np.zeros((3, 3))
    u[1, 0] = -4.5  # centres 1.5 apart: 2 - 1.5 = 0.5 of a radius deep
    found = overlapping_pairs(p, network, u)
    assert found["count"] == 1 and found["rows"] == [0, 1]
    assert found["largest"] == pytest.approx(0.5, rel=1e-12)
    assert overlapping_pairs(p, network, u, exclude=np.array([False, True, False]))["count"] == 0
    u[2] = [-3.1, -4.0, 0.0]  # the third comes down on the first: 1.0 apart, and 1.5 - 1 = 0.5 from the second
    found = overlapping_pairs(p, network, u)
    assert found["count"] == 3 and found["largest"] == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("reach", [0.0, 0.2])
def test_the_pairs_a_solution_makes_overlap_are_found_and_warned_about(reach):
    """Without a reach the pushed disk ends 0.15 into its neighbour (s - g = 0.25 - 0.1, radius 1): found and warned."""
    from grainpolar.cases.steps import OverlapWarning, _overlaps
    from grainpolar.laws.gaps import overlapping_pairs

    res = _push(2, reach=reach)
    network = res.extra.get("network", res.contacts)
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False, reach=reach)
    if reach == 0:
        found = overlapping_pairs(_row(2)[0], network, res.movements)
        assert found["count"] == 1 and found["rows"] == [1, 2]
        assert found["largest"] == pytest.approx(0.25 - GAP, rel=1e-9)
        with pytest.warns(OverlapWarning, match=r"1 pair\(s\) .* by up to 0\.15 .*give \[contact\] reach"):
            _overlaps(_row(2)[0], network, res.movements, law, "dem")
    else:  # the pair became a contact: nothing overlaps outside the network
        assert overlapping_pairs(_row(2)[0], network, res.movements)["count"] == 0
