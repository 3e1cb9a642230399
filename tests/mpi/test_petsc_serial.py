"""``solver = "petsc"`` on one process: PETSc's CG with GAMG against CHOLMOD, and its failure message."""

import warnings

import numpy as np
import pytest

from grainpolar.contacts import detect_contacts
from grainpolar.dem import assemble_stiffness, solve_dem
from grainpolar.errors import SingularSystemError
from grainpolar.kinematics import rigid_body_modes

pytest.importorskip("petsc4py", reason="petsc4py is not installed (scripts/install_mpi.sh installs the MPI extra)")

from problems import TOL, problem


@pytest.mark.parametrize("dim", [2, 3])
def test_petsc_solver_matches_cholmod(dim):
    pk, springs, supports, loads = problem(dim, 2)
    c = detect_contacts(pk, TOL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = solve_dem(pk, c, springs, supports, loads, solver="cholmod")
        got = solve_dem(pk, c, springs, supports, loads, solver="petsc", rtol=1e-12)
    assert got.solve_info.method == "petsc" and 0 < got.solve_info.iterations < 200
    scale = np.abs(ref.movements).max()
    assert np.abs(got.movements - ref.movements).max() / scale < 1e-8


def test_petsc_names_a_singular_system():
    """A packing with no supports: its rigid motions make CG with GAMG fail, and the error says what that means."""
    from grainpolar.parallel.petsc import GamgSolver, block_matrix, near_null_space

    pk, springs, _, _ = problem(2, 2)
    c = detect_contacts(pk, TOL)
    keep = np.unique(np.r_[c.i, c.j])
    K, pattern = assemble_stiffness(pk, c, springs)
    A = block_matrix(pattern.indptr, pattern.indices, K.data, pk.n, pk.n)
    near_null_space(A, rigid_body_modes(pk.centres))
    b = A.createVecLeft()
    f = np.zeros(pk.n * 3)
    f[3 * keep[0]] = 1.0  # a net force: no equilibrium without supports
    b.setArray(f)
    with pytest.raises(SingularSystemError, match="singular or nearly so"):
        GamgSolver(A, 1e-10).solve(b)


def test_petsc_solver_runs_the_papers_case_by_every_method(tmp_path):
    """The chang-ma case with solver = "petsc": DEM and both MFEMs settle as with CHOLMOD (1e-8)."""
    import shutil
    from importlib import resources

    from grainpolar.case import load_case, run_case

    src = resources.files("grainpolar.examples")
    text = src.joinpath("chang_ma.toml").read_text()
    with resources.as_file(src.joinpath("chang_ma_packing.csv")) as path:
        shutil.copy(path, tmp_path / "packing.csv")
    (tmp_path / "direct.toml").write_text(text)
    assert "[solve]\n" in text
    (tmp_path / "petsc.toml").write_text(text.replace("[solve]\n", '[solve]\nsolver = "petsc"\nrtol = 1e-12\n'))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = run_case(load_case(tmp_path / "direct.toml"))
        got = run_case(load_case(tmp_path / "petsc.toml"))
    assert list(got.results) == ["dem", "mfem", "mfem-no-rotation"]
    for m, res in got.results.items():
        assert res.solve_info.method == "petsc"
        assert abs(got.settlement(m) - ref.settlement(m)) < 1e-8 * abs(ref.settlement(m)), m
