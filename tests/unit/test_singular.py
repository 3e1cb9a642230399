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
