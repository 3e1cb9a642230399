"""Singular and ill-posed systems are diagnosed with their cause, before a factorisation fails."""

import numpy as np
import pytest

from grainpolar import Packing, PointLoad, Springs, Support, detect_contacts, solve_dem
from grainpolar.cli import main
from grainpolar.errors import SingularSystemError


def chain(n=3):
    P = Packing(np.c_[np.arange(n, dtype=float), np.zeros(n)], np.full(n, 0.5))
    return P, detect_contacts(P, 0.01)


def test_particle_with_a_single_contact_and_no_rotation_spring():
    P, C = chain()
    with pytest.raises(SingularSystemError, match=r"mechanism: particle 2 has 1 contact\(s\) and no gt spring"):
        solve_dem(P, C, Springs(1000.0, 400.0, 0.0), [Support({"ux": 0, "uy": 0, "rot": 0}, particles=[0])],
                  [PointLoad([2], {"fy": 1.0})])


def test_the_same_chain_with_a_rotation_spring_solves():
    P, C = chain()
    r = solve_dem(P, C, Springs(1000.0, 400.0, 100.0), [Support({"ux": 0, "uy": 0, "rot": 0}, particles=[0])],
                  [PointLoad([2], {"fy": 1.0})])
    assert r.residual < 1e-12


def test_free_rotation_is_named():
    P, C = chain()
    with pytest.raises(SingularSystemError, match=r"rotation about \(0, 0\)"):
        solve_dem(P, C, Springs(1000.0, 400.0, 100.0), [Support({"ux": 0, "uy": 0}, particles=[0])],
                  [PointLoad([2], {"fy": 1.0})])


def test_cli_reports_a_singular_case_with_exit_code_2(tmp_path, capsys):
    (tmp_path / "p.csv").write_text("x,y,r\n0,0,0.5\n1,0,0.5\n2,0,0.5\n")
    (tmp_path / "case.toml").write_text(
        '[packing]\nfile = "p.csv"\n[springs]\nkn = 1000.0\nks = 400.0\ngt = 0.0\n'
        '[[support]]\nparticles = [0]\nux = 0.0\nuy = 0.0\nrot = 0.0\n'
        '[[load]]\nkind = "force"\nparticles = [2]\nfy = -1.0\n'
    )
    code = main(["run", str(tmp_path / "case.toml"), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "mechanism" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_rattler_on_the_loaded_surface_is_removed_and_the_pressure_moves_on():
    """A contact-less disk lying on the surface would carry part of the pressure; removed, it
    passes its share to the envelope of the others, and the total load is kept."""
    import warnings

    from grainpolar import PressureLoad
    from grainpolar.dem import RattlerWarning

    x = np.c_[np.arange(6, dtype=float), np.zeros(6)]
    x = np.r_[x, [[2.5, 1.5]]]  # a rattler above the row, no contact with it
    P = Packing(x, np.full(7, 0.5), [-0.5, -0.5, 5.5, 2.2])
    C = detect_contacts(P, 0.01)
    sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, particles=[0, 5])]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = solve_dem(P, C, Springs(1000.0, 400.0, 100.0), sup, [PressureLoad("top", 2.0, 1.0, 4.0)])
    assert any(issubclass(x.category, RattlerWarning) for x in w)
    assert r.removed[6] and r.residual < 1e-10
    reactions = -r.out_of_balance[[0, 5], 1].sum()
    assert reactions == pytest.approx(2.0 * 3.0, rel=1e-12)  # the whole pressure reached the supports
