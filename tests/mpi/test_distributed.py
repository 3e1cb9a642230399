"""The DEM over MPI (PETSc) against the serial direct solution.

Each test launches ``mpiexec -n P``; all are skipped, with the reason shown
in pytest's summary (``-rs``), when mpi4py, petsc4py or mpiexec is missing
here (``scripts/install_mpi.sh`` installs them).
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from grainpolar.contacts import detect_contacts
from grainpolar.dem import solve_dem
from grainpolar.io.csv import write_csv
from grainpolar.io.table import read_table
from grainpolar.parallel.partition import partition

sys.path.insert(0, str(Path(__file__).parent))
from problems import TOL, problem

HERE = Path(__file__).parent


@functools.lru_cache(maxsize=1)
def _missing() -> str | None:
    """Why MPI runs cannot happen here, or None."""
    for module in ("mpi4py", "petsc4py"):
        try:
            __import__(module)
        except ImportError:
            return f"{module} is not installed (scripts/install_mpi.sh installs the MPI extra)"
    if shutil.which("mpiexec") is None:
        return "no mpiexec on PATH (scripts/install_mpi.sh installs Open MPI)"
    try:
        run = _mpiexec(2, [sys.executable, "-c", "from mpi4py import MPI; assert MPI.COMM_WORLD.size == 2"],
                       check=False, timeout=60)
    except subprocess.TimeoutExpired:
        return "mpiexec -n 2 did not finish a two-rank hello in 60 s here"
    if run.returncode:
        return f"mpiexec -n 2 fails here: {run.stderr.strip()[-300:]}"
    return None


def _env() -> dict:
    env = dict(os.environ)
    # Open MPI refuses root and more ranks than cores unless told (CI runs as root on 2 cores)
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    return env


def _mpiexec(ranks: int, command: list, check: bool = True, cwd=None, timeout: float = 300):
    run = subprocess.run(["mpiexec", "-n", str(ranks), *map(str, command)], capture_output=True, text=True,
                         env=_env(), cwd=cwd, timeout=timeout, check=False)
    if check:
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    return run


@pytest.fixture(autouse=True)
def _require_mpi():
    if _missing() is not None:
        pytest.skip(f"MPI tests skipped: {_missing()}")


def _serial(dim: int, ranks: int):
    pk, springs, supports, loads = problem(dim, ranks)
    c = detect_contacts(pk, TOL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = solve_dem(pk, c, springs, supports, loads, solver="cholmod")
    return pk, c, ref, supports, loads


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize(("dim", "ranks"), [(2, 2), (3, 2), (2, 3)])
def test_mpi_matches_serial_direct_solution(tmp_path, dim, ranks):
    """Displacements and rotations to 1e-8 of CHOLMOD's, the same contacts, the cuts through loads and supports."""
    out = tmp_path / "mpi.npz"
    _mpiexec(ranks, [sys.executable, HERE / "distributed_driver.py", dim, out])
    got = np.load(out)
    pk, c, ref, supports, loads = _serial(dim, ranks)

    assert got["i"].size == c.n
    np.testing.assert_array_equal(got["i"], c.i)
    np.testing.assert_array_equal(got["j"], c.j)
    np.testing.assert_array_equal(got["removed"], ref.removed)
    assert int(got["ranks"]) == ranks and min(got["ghosts"]) > 0
    U, V = got["movements"], ref.movements
    assert _relative(U[:, :dim], V[:, :dim]) < 1e-8
    assert _relative(U[:, dim:], V[:, dim:]) < 1e-8
    assert float(got["residual"]) < 1e-10

    # the partition cuts through the supported base and the pressed top, and through particles with point
    # loads and supports of their own, on every rank
    owner = partition(pk.centres, ranks).owner(np.arange(pk.n))
    bottom = supports[0].rows(pk, 0.05)
    pressed, _ = loads[0].forces(pk)
    for rows in (bottom, pressed):
        assert np.unique(owner[rows]).size >= 2
    cut = owner[c.i] != owner[c.j]
    interface = np.unique(np.r_[c.i[cut], c.j[cut]])
    for rows in (np.asarray(loads[1].particles), supports[2].particles):
        assert set(np.unique(owner[rows])) == set(range(ranks)) and np.isin(rows, interface).all()


METHODS = ("dem", "mfem", "mfem-no-rotation")


def _write_case(folder: Path, dim: int, solve: str = "") -> Path:
    """The problem's packing under a pressure, by the DEM and both MFEMs (2D: structured quad4, summed by
    moments; 3D: hex8, summed particle by particle)."""
    pk, _, _, _ = problem(dim, 2)
    write_csv(folder / "packing.csv", pk)
    sides = '[[support]]\nside = "bottom"\nux = 0.0\nuy = 0.0\n' + ('uz = 0.0\n' if dim == 3 else "")
    springs = "kn = 1.0e5\nks = 4.0e4\ngt = 50.0\n"
    elements = "[6, 2]" if dim == 2 else "[3, 2, 2]"
    text = (f'[packing]\nfile = "packing.csv"\ncontact_tolerance = {TOL}\n\n[springs]\n{springs}\n{sides}\n'
            '[[load]]\nkind = "pressure"\nside = "top"\nvalue = 80.0\nfrom = 20.0\nto = 21.0\n\n'
            f'[solve]\nmethods = {list(METHODS)}\nrtol = 1e-12\n{solve}\n[mfem]\nelements = {elements}\norder = 1\n'
            'supports = "particles"\n').replace("'", '"')
    path = folder / "case.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("dim", [2, 3])
def test_mpiexec_grainpolar_run_writes_the_serial_results(tmp_path, dim):
    """``mpiexec -n 2 grainpolar run`` and ``grainpolar run`` write the same particles (DEM and both MFEMs)
    and contact count."""
    case = _write_case(tmp_path, dim)
    exe = [sys.executable, "-c", "import sys; from grainpolar.cli import main; sys.exit(main())"]
    serial = subprocess.run([*exe, "run", case, "--out", tmp_path / "serial", "--no-report", "-q"],
                            capture_output=True, text=True, env=_env(), timeout=300, check=False)
    assert serial.returncode == 0, serial.stderr
    _mpiexec(2, [*exe, "run", case, "--out", tmp_path / "mpi", "--no-report", "-q"])
    a = json.loads((tmp_path / "serial" / "summary.json").read_text())
    b = json.loads((tmp_path / "mpi" / "summary.json").read_text())
    assert b["results"]["dem"]["solver"] == "petsc"
    split = b["results"]["dem"]["mpi"]
    assert split["ranks"] == 2 and sum(split["particles"]) == a["n_particles"]
    assert a["n_contacts"] == b["n_contacts"]
    for m in METHODS:
        sa, sb = a["results"][m]["settlement"], b["results"][m]["settlement"]
        assert abs(sb - sa) < 1e-8 * abs(sa), m
        pa = read_table(tmp_path / "serial" / f"{m}_particles.csv")
        pb = read_table(tmp_path / "mpi" / f"{m}_particles.csv")
        names = [k for k in pa if k.startswith(("u", "rot", "s", "m")) or k in ("rx", "ry", "rz")]
        assert len(names) > 6
        for k in names:
            scale = np.abs(pa[k]).max() or 1.0
            assert np.abs(pb[k] - pa[k]).max() / scale < 1e-8, (m, k)


def test_a_case_error_under_mpiexec_is_said_once_and_ends_every_rank(tmp_path):
    """A serial solver under mpiexec: the run stops with exit code 2 and one message, no rank left waiting."""
    case = _write_case(tmp_path, 2, solve='solver = "cholmod"\n')
    exe = [sys.executable, "-c", "import sys; from grainpolar.cli import main; sys.exit(main())"]
    run = _mpiexec(2, [*exe, "run", case, "--out", tmp_path / "o"], check=False, timeout=120)
    assert run.returncode != 0
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("grainpolar: error:")]
    assert len(lines) == 1 and "is a serial solver: under MPI use 'auto' or 'petsc'" in lines[0], run.stderr
    assert not (tmp_path / "o").exists()


def test_commands_other_than_run_refuse_mpiexec(tmp_path):
    """``mpiexec -n 2 grainpolar pack`` would write one file twice at once: it stops, said once, exit code 2."""
    exe = [sys.executable, "-c", "import sys; from grainpolar.cli import main; sys.exit(main())"]
    run = _mpiexec(2, [*exe, "pack", "square", "--n", "4", "4", "--out", tmp_path / "p.csv"], check=False, timeout=120)
    assert run.returncode != 0
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("grainpolar: error:")]
    assert len(lines) == 1 and "only 'grainpolar run' shares its work" in lines[0], run.stderr
    assert not (tmp_path / "p.csv").exists()
