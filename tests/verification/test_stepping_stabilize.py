"""Viscous stabilization of the stepping DEM (``solve_steps(stabilize=...)``, docs/theory.md).

A stabilized step is in equilibrium with dashpots beside the springs: a force ``c L (U - U_start)`` on
each contact, ``c = stabilize x`` its springs' stiffness, scaled by the nominal step over the step's size.
Checked against what does not come from the code:

* a pair loaded along its normal in steps: the movements of the recursion
  ``(k_n + c) u_k = F_k + c u_{k-1}``, the viscous force left and its work, by hand;
* the energy balance ``work = stored + dissipated`` (viscous included) on a frictional random packing,
  over stages (the viscous force of the last step is carried into the next);
* the static path as the limit: the stabilized footing's loads differ from the static solution's by
  first order in ``stabilize`` (halving it halves the difference);
* the errors of the option.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import grainpolar as gp
from grainpolar.boundary import PointLoad, Support
from grainpolar.generate import random_disks
from grainpolar.laws import ContactLaw
from grainpolar.packing import Packing
from grainpolar.stepping import GravityLoad, RigidFooting, Stage, solve_steps

KN, KS, GT = 1000.0, 400.0, 50.0


def _pair():
    p = Packing(np.array([[0.0, 0.0], [2.0, 0.0]]), np.ones(2))
    return p, gp.contacts_from_pairs(p, [0], [1])


def test_a_stabilized_pair_follows_the_viscous_recursion():
    """Disk 1 pushed onto disk 0 by F in 4 steps: (k_n + c) u_k = F_k + c u_{k-1}, c = s k_n (the normal dashpot)."""
    s, P, n = 0.3, 10.0, 4
    p, c = _pair()
    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, particles=np.array([0])),
           Support({"uy": 0.0, "rot": 0.0}, particles=np.array([1]))]
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False, friction=0.5)
    stages = [Stage(n, loads=[PointLoad(np.array([1]), {"fx": -P})], supports=sup),
              Stage(3, supports=sup)]  # the load held: the viscous force relaxes
    res = solve_steps(p, c, law, stages, rtol=1e-13, min_contacts=1, stabilize=s, keep_movements=True)
    T = res.table
    cvis = s * KN  # the contact's normal dashpot
    u, expected, force, work = 0.0, [], [], 0.0
    f_last = 0.0
    for k in range(1, n + 4):
        F = -P * min(k, n) / n
        u_new = (F + cvis * u) / (KN + cvis)
        f_visc = cvis * (u_new - u)
        work += 0.5 * (f_last + f_visc) * (u_new - u)
        expected.append(u_new)
        # over the load scale: the larger of |f_ext| and |B^T F| (both disks carry the contact force)
        force.append(abs(f_visc) / max(abs(F), np.sqrt(2.0) * KN * abs(u_new)))
        u, f_last = u_new, f_visc
    ux = np.array([h[1, 0] for h in res.history])
    np.testing.assert_allclose(ux, expected, rtol=1e-10)
    assert abs(ux[-1]) < P / KN  # still short of the static movement, by the force the damping holds
    np.testing.assert_allclose(T["viscous_force"], force, rtol=1e-8)
    assert T["viscous_dissipation"][-1] == pytest.approx(work, rel=1e-9)
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-10)
    static = solve_steps(p, c, law, stages, rtol=1e-13, min_contacts=1, keep_movements=True)
    assert static.history[n - 1][1, 0] == pytest.approx(-P / KN, rel=1e-10)
    assert not static.table["viscous_force"].any() and not static.table["viscous_dissipation"].any()


def test_a_rigid_movement_carries_no_viscous_force():
    """Disk 0 moved by 0.03 in 3 steps drags disk 1 along rigidly: the dashpots see no relative movement.

    (A damping of the particles' own movements would make disk 1 lag, by
    ``k (u_1 - u_0) + c (u_1 - u_1') = 0`` each step.)
    """
    p, c = _pair()
    sup = [Support({"uy": 0.0, "rot": 0.0}, particles=np.array([1]))]
    law = ContactLaw(gp.Springs(KN, KS, GT), friction=0.5)  # pulled along by its spring: tension on
    stages = [Stage(3, supports=sup, footing=RigidFooting(0.03, side="left", particles=np.array([0])))]
    res = solve_steps(p, c, law, stages, rtol=1e-13, min_contacts=1, stabilize=0.3, keep_movements=True)
    ux = np.array([h[:, 0] for h in res.history])
    np.testing.assert_allclose(ux[:, 0], [0.01, 0.02, 0.03], rtol=1e-12)
    np.testing.assert_allclose(ux[:, 1], ux[:, 0], rtol=1e-10)
    assert np.abs(res.table["viscous_force"]).max() < 1e-10 and abs(res.table["viscous_dissipation"][-1]) < 1e-14


def test_the_energy_balance_holds_with_the_viscous_work_over_stages():
    """Gravity on frictional contacts, stabilized, then the load held: work = stored + dissipated to 1e-8."""
    p = random_disks(100, (0, 0, 20, 5), seed=2)
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), friction=0.5)
    sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup), Stage(2, supports=sup)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_steps(p, c, law, stages, rtol=1e-11, max_iter=40, stabilize=1e-2)
    T = res.table
    assert res.stopped is None and len(T) == 4
    assert T["sliding"].max() > 0 and T["viscous_dissipation"][-1] > 0
    assert T["viscous_force"][2] < T["viscous_force"][1]  # held: the packing creeps to rest
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-8)
    parts = T["friction_dissipation"] + T["rolling_dissipation"] + T["opening_loss"] + T["viscous_dissipation"]
    np.testing.assert_allclose(T["dissipated_energy"], parts, rtol=1e-12)


def _footing_case():
    """The lattice footing of test_stepping's merit test: prestress, switch-on, 6 footing steps, no particle lost."""
    rows = []
    for j in range(8):  # rows of touching disks, each disk of a row above on two below, radii 1e-4 apart
        m = 8 - (j % 2)
        rows.append(np.c_[0.5 * (1 + j % 2) + np.arange(m), np.full(m, 0.5 + j * 0.5 * np.sqrt(3))])
    x = np.vstack(rows)
    p = Packing(x, np.full(len(x), 0.5) * (1 - 1e-4 * np.random.default_rng(0).random(len(x))))
    c = gp.detect_contacts(p, 0.01)
    law = ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1)
    sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
           Support({"ux": 0.0}, side="right")]
    stages = [Stage(2, loads=[GravityLoad(1.0, 10.0)], supports=sup, law="linear", release=1),
              Stage(6, supports=sup, footing=RigidFooting(0.032, side="top", start=0.0, stop=2.0))]
    return p, c, law, stages


def test_the_stabilized_path_tends_to_the_static_one_at_first_order():
    """A footing on a frictional, rolling-resistant packing: load(s) - load(0) = O(s)."""
    p, c, law, stages = _footing_case()
    loads = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for s in (0.0, 1e-3, 5e-4):
            res = solve_steps(p, c, law, stages, rtol=1e-10, stabilize=s)
            assert res.stopped is None and res.detached.size == 0
            loads[s] = res.table["load"][res.table["stage"] == 1]
    d1 = np.abs(loads[1e-3] - loads[0.0]).max() / np.abs(loads[0.0]).max()
    d2 = np.abs(loads[5e-4] - loads[0.0]).max() / np.abs(loads[0.0]).max()
    assert 0 < d1 < 0.05, (d1, d2)
    assert 1.6 < d1 / d2 < 2.4, (d1, d2)


def test_stabilize_is_checked():
    p, c = _pair()
    law = ContactLaw(gp.Springs(KN, KS, GT), friction=0.5)
    stages = [Stage(1, loads=[PointLoad(np.array([1]), {"fx": -1.0})],
                    supports=[Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, particles=np.array([0]))])]
    for bad in (-1e-3, float("nan"), float("inf")):
        with pytest.raises(gp.errors.ParameterError, match="stabilize must be a finite number >= 0"):
            solve_steps(p, c, law, stages, stabilize=bad)
    with pytest.raises(gp.errors.ParameterError, match="stabilize needs iteration='merit'"):
        solve_steps(p, c, law, stages, stabilize=1e-3, iteration="newton")
