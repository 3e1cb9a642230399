"""The updated geometry's network grows: pairs that come within reach of each other as the packing moves.

The watched pairs of ``[contact] reach`` used to be those of the packing as read, so on the updated
geometry a particle that travelled farther than the reach passed through any particle it met (the quick
strip footing at 0.4 B of settlement: 39 pairs through each other, up to 2.09 radii deep, and the
footing's load fell to nothing).  Each converged step now adds the pairs within reach at the moved
packing (:mod:`grainpolar.stepping.network`).
"""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest

import grainpolar as gp
from grainpolar.boundary import Support
from grainpolar.io import write_packing
from grainpolar.laws import ContactLaw
from grainpolar.packing import Packing
from grainpolar.stepping import RigidFooting, Stage, solve_steps

KN, KS, GT = 1e5, 4e4, 1e3
GAP = 1.0  # A . B: centres 3 apart, 1.5 (r_A + r_B): beyond the reach 0.1 in the packing as read


def _far_row(dim):
    """Disks of radius 1 on the x axis: Z - A touch, A . B are GAP apart, B - C touch; Z, A, C fixed."""
    x = np.zeros((4, dim))
    x[:, 0] = [-2.0, 0.0, 2.0 + GAP, 4.0 + GAP]
    p = Packing(x, np.ones(4))
    names = ("ux", "uy", "rot") if dim == 2 else ("ux", "uy", "uz", "rx", "ry", "rz")
    fixed = Support({k: 0.0 for k in names}, particles=np.array([0, 1, 3]))
    others = Support({k: 0.0 for k in names[1:]}, particles=np.array([2]))
    return p, gp.detect_contacts(p, 0.01), [fixed, others]


def _push_far(dim, geometry, settlement=1.3, steps=20):
    p, c, sup = _far_row(dim)
    push = RigidFooting(settlement, side="right", particles=np.array([2]), rough=False)
    law = ContactLaw(gp.Springs(KN, KS, GT), tension=False, friction=0.5, rolling=0.1, reach=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # B - C opens
        return solve_steps(p, c, law, [Stage(steps, supports=sup, footing=push)], rtol=1e-12, min_contacts=1,
                           geometry=geometry)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_pair_that_comes_within_reach_closes_at_its_gap(dim):
    """B pushed 1.3 towards A, 1.0 away: the load is k_n (s - 1) once the gap closes, exactly, on the updated
    geometry; the pair found on the way is in the network the results are on."""
    res = _push_far(dim, "updated")
    T = res.table
    s = T["settlement"]
    assert res.stopped is None
    np.testing.assert_allclose(T["load"], KN * np.maximum(s - GAP, 0.0), rtol=1e-9, atol=1e-6)
    assert np.array_equal(T["new_contacts"], (s > GAP + 1e-12).astype(int))
    assert res.extra["grown"].tolist() == [[1], [2]]
    net, w = res.extra["network"], res.extra["watched"]
    assert [(int(a), int(b)) for a, b in zip(net.i, net.j)] == [(0, 1), (1, 2), (2, 3)]
    assert w.tolist() == [False, True, False]
    assert res.forces.shape == (3, 3 if dim == 2 else 6)
    assert res.forces[1, 0] == pytest.approx(-KN * (1.3 - GAP), rel=1e-9)  # on A, from B: pushed to -x
    # the grown pair's spring stores 0.5 k_n (s - g)^2; the work of the step it closed in, by the trapezoidal rule,
    # exceeds it by what the closing lost (as for the pairs watched from the start)
    assert T.rows[-1]["stored_energy"] == pytest.approx(0.5 * KN * (1.3 - GAP) ** 2, rel=1e-9)
    np.testing.assert_allclose(T["work"], T["stored_energy"] + T["dissipated_energy"], rtol=1e-9, atol=1e-9)


def test_a_step_that_closes_a_pair_from_beyond_the_reach_is_cut():
    """In 2 steps of 0.65 B meets A within the second, from 2.35 apart (beyond 1.1 (r_A + r_B) = 2.2): the step is
    cut, its first half brings the pair within reach, and the load at the end is k_n (1.3 - 1) again."""
    res = _push_far(2, "updated", steps=2)
    T = res.table
    assert res.stopped is None and T["cuts"].sum() >= 1 and len(T) > 2
    assert T["load"][-1] == pytest.approx(KN * (1.3 - GAP), rel=1e-9)
    assert res.extra["grown"].tolist() == [[1], [2]]


def test_on_the_small_geometry_the_network_does_not_grow():
    """The packing as read keeps its pairs: B passes through A (what the check of overlaps then reports)."""
    from grainpolar.laws.gaps import overlapping_pairs

    res = _push_far(2, "small")
    assert res.stopped is None and not res.table["load"].any() and "grown" not in res.extra
    p, c, _ = _far_row(2)
    found = overlapping_pairs(p, c, res.movements)
    assert found["count"] == 1 and found["largest"] == pytest.approx(0.3, rel=1e-9)


def test_a_case_on_the_updated_geometry_writes_the_grown_network(tmp_path):
    """A footing pushed 1.5 (1.5 diameters) into a deposit: pairs meet that were beyond the reach; the results,
    the contacts file and the check of overlaps are on the network the run ended with, and nothing overlaps."""
    from grainpolar.case import load_case, run_case
    from grainpolar.cases.outputs import write_stepped_results
    from grainpolar.examples.strip_footing import footing_case
    from grainpolar.generate import deposited_disks
    from grainpolar.report.data import ReportData
    from grainpolar.report.steps import fig_contact_states, folder_step_report

    packing = deposited_disks(120, 10.0, seed=3)
    write_packing(tmp_path / "deposit.csv", packing)
    # the strip footing example's case (rolling 0.1, half-width 2, 1.5 in 12 steps, dashpots 1e-3), with a reach of
    # 0.1 (the example's 0.5 on the updated geometry holds most pairs this footing brings together from the start)
    text = footing_case(packing, 0.1, 2.0, 1.5, 12, "deposit.csv", "out", 1e-8, "updated", 1e-3)
    (tmp_path / "case.toml").write_text(text.replace("reach = 0.5\n", "reach = 0.1\n"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_case(load_case(tmp_path / "case.toml"))
        write_stepped_results(out, tmp_path / "out")
    dem = out.results["dem"]
    case_contacts = out.case.contacts(out.packing)
    assert dem.steps.stopped is None
    assert dem.network is not None and out.contacts is dem.network
    grown = dem.steps.extra["grown"]
    assert grown.shape[1] > 0 and dem.network.n == case_contacts.n + grown.shape[1]
    assert dem.forces.shape[0] == dem.open.size == dem.watched.size == dem.network.n
    assert dem.extra["overlaps"]["count"] == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["n_contacts"] == case_contacts.n - int(out.case.watched(out.packing).sum())  # the packing's
    assert summary["n_watched"] == int(dem.watched.sum())
    with open(tmp_path / "out" / "dem_contacts.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == dem.network.n
    # the states at the curve's peak: the table's count of sliding contacts at that step, and the pairs the
    # network found after it apart
    T = dem.steps.table
    on = T["stage"] == 1
    k = int(np.argmax(T["load"][on]))
    peak_step = int(T["step"][on][k])
    assert dem.peak_step == peak_step < int(T["step"][-1])  # the load falls after its peak here
    assert sum(r["state_at_peak"] == "slip" for r in rows) == int(T["sliding"][on][k])
    assert sum(r["state_at_peak"] == "slip" for r in rows) != sum(r["state"] == "slip" for r in rows)
    direct = {f.name: f.data for f in fig_contact_states(out.contacts, {"dem": dem}, out.packing)}
    assert set(direct) == {"contact_states_dem", "contact_states_peak_dem"}
    # grainpolar report of the folder draws both maps again, from the contacts file's state and state_at_peak
    data = ReportData.from_case_result(out, tensor=np.zeros((6, 6)))
    builders, _ = folder_step_report(tmp_path / "out", data)
    again = {f.name: f.data for f in builders[1](data)}
    assert again == direct
