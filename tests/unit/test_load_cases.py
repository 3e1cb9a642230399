"""Several load cases on one assembled system: the same answers as separate solves, one setup."""

import numpy as np
import pytest

import grainpolar.solvers as solvers
from grainpolar import Packing, PointLoad, PressureLoad, Springs, Support, detect_contacts, solve_dem, solve_dem_cases
from grainpolar.errors import SingularSystemError
from grainpolar.generate import random_disks

SPRINGS = Springs(1000.0, 400.0, 50.0)
pytestmark = pytest.mark.filterwarnings("ignore::grainpolar.dem.RattlerWarning")  # the random packing has two


@pytest.fixture(scope="module")
def packing():
    P = random_disks(1500, (0, 0, 30, 30), seed=7)
    return P, detect_contacts(P, 0.05)


def _cases():
    return [
        [PressureLoad("top", 10.0, 5.0, 12.0)],
        [PressureLoad("top", 4.0, 15.0, 25.0), PointLoad([3], {"fx": 2.0, "m": 0.5})],
        [PointLoad([10, 20], {"fy": -1.0})],
    ]


@pytest.mark.parametrize("solver", ["cholmod", "amg"])
def test_load_cases_equal_separate_solves(packing, solver):
    P, C = packing
    # a prescribed non-zero displacement too: f - K u_c must be formed for every case
    supports = [Support({"uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left"),
                Support({"ux": -0.01}, side="right")]
    together = solve_dem_cases(P, C, SPRINGS, supports, _cases(), solver=solver, rtol=1e-12)
    assert len(together) == 3
    for loads, r in zip(_cases(), together):
        alone = solve_dem(P, C, SPRINGS, supports, loads, solver=solver, rtol=1e-12)
        scale = np.abs(alone.movements).max()
        assert np.abs(r.movements - alone.movements).max() <= 1e-9 * scale
        assert r.energy == pytest.approx(alone.energy, rel=1e-9)
        assert r.residual < 1e-8


def test_the_solver_is_set_up_once(packing, monkeypatch):
    P, C = packing
    calls = []
    original = solvers._SOLVERS["cholmod"]

    def counting(K, near_null, rtol):
        calls.append(K.shape)
        return original(K, near_null, rtol)

    monkeypatch.setitem(solvers._SOLVERS, "cholmod", counting)
    supports = [Support({"ux": 0.0, "uy": 0.0}, side="bottom")]
    out = solve_dem_cases(P, C, SPRINGS, supports, _cases(), solver="cholmod")
    # the factor is made once (the timing that follows from it: benchmarks/bench_load_cases.py)
    assert len(calls) == 1 and len(out) == 3


def test_a_point_load_on_a_rattler_in_any_case_is_an_error():
    P = Packing(np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]]), np.full(3, 0.5))
    C = detect_contacts(P, 0.01)
    supports = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, particles=[0])]
    with pytest.raises(SingularSystemError, match="loaded"):
        solve_dem_cases(P, C, SPRINGS, supports, [[PointLoad([1], {"fy": 1.0})], [PointLoad([2], {"fy": 1.0})]])
