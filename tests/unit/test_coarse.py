"""Coarse-graining: kernels, grids, the chunked kernel sums, VTI files and the ``grainpolar cg`` command."""

import json
import math

import numpy as np
import pytest
from scipy import integrate

from grainpolar.cli import main
from grainpolar.coarse import (
    coarse_grain,
    grid_over,
    make_kernel,
    parse_axes,
    read_vti,
    stress_fields,
    write_vti,
)
from grainpolar.coarse.deposit import _kernel_inplace, deposit
from grainpolar.contacts import detect_contacts
from grainpolar.errors import ParameterError
from grainpolar.generate import RadiusDistribution, random_disks
from grainpolar.io import write_packing
from grainpolar.packing import Packing
from grainpolar.snapshot import write_yade_csv


@pytest.mark.parametrize("name", ["gaussian", "lucy"])
@pytest.mark.parametrize("D", [1, 2, 3])
def test_kernels_are_normalised(name, D):
    k = make_kernel(name, 0.7, D)
    sphere = {1: 2.0, 2: 2.0 * math.pi, 3: 4.0 * math.pi}[D]  # surface of the unit (D-1)-sphere
    total, _ = integrate.quad(lambda r: sphere * r ** (D - 1) * float(k(r * r)), 0.0, k.cutoff, epsabs=1e-14,
                              epsrel=1e-13, limit=200)
    assert total == pytest.approx(1.0, abs=1e-10)
    assert float(k(1.0001 * k.cutoff**2)) == 0.0
    r2 = np.linspace(0.0, 1.2 * k.cutoff**2, 101)
    assert np.allclose(_kernel_inplace(k, r2.copy()), k(r2), rtol=1e-12, atol=1e-13 * k.prefactor)


def test_kernel_and_grid_errors_name_the_parameter():
    with pytest.raises(ParameterError, match=r"kernel: expected one of gaussian, lucy, got 'box'"):
        make_kernel("box", 1.0, 2)
    with pytest.raises(ParameterError, match=r"width: expected a positive length, got -1"):
        make_kernel("lucy", -1, 2)
    with pytest.raises(ParameterError, match=r"grid: expected 1 cell count\(s\), one per resolved axis \(y\), got 2: 4 4"):
        grid_over((0, 0, 1, 1), (4, 4), 2, average=(0,))
    with pytest.raises(ParameterError, match=r"grid: cell counts must be integers >= 1, got 0"):
        grid_over((0, 0, 1, 1), (4, 0), 2)
    with pytest.raises(ParameterError, match=r"average: expected distinct axis letters among 'xy'"):
        parse_axes("z", 2)
    assert parse_axes("zx", 3) == (0, 2)


@pytest.fixture(scope="module")
def snap():
    pk = random_disks(80, (0, 0, 9, 9), radii=RadiusDistribution.uniform(0.4, 0.6), seed=11)
    c = detect_contacts(pk, tol=0.05)
    return pk, c, np.random.default_rng(12).normal(size=(c.n, 3))


def test_chunks_and_threads_give_the_same_sums(snap):
    pk, c, F = snap
    grid = grid_over(pk.extent, (20, 17), 2)
    k = make_kernel("gaussian", 0.8, 2)
    one = stress_fields(grid, k, pk, c, F)
    from grainpolar.coarse.fields import contact_moments

    Q = contact_moments(c, F, 2)
    many = deposit(grid, k, pk.centres[c.i], Q, segments=c.branch, chunk_entries=500, workers=2)
    assert np.abs(many - one).max() < 1e-12 * np.abs(one).max()
    # points far outside the grid contribute nothing and are no error
    far = deposit(grid, k, pk.centres + 100.0, np.ones((pk.n, 1)))
    assert not far.any()


def test_vti_round_trip_in_vtk_order(tmp_path):
    grid = grid_over((0, 0, 4, 3), (4, 3), 2)
    x = grid.nodes()
    path = write_vti(tmp_path / "f.vti", grid, {"x": x[:, 0], "v": np.column_stack([x, np.zeros(12)]),
                                                 "nan": np.full(12, np.nan)})
    meta, arrays = read_vti(path)
    assert meta["extent"] == [0, 3, 0, 2, 0, 0]
    assert meta["origin"] == [0.5, 0.5, 0.0] and meta["spacing"][:2] == [1.0, 1.0]
    assert np.array_equal(arrays["x"][:, 0], np.tile([0.5, 1.5, 2.5, 3.5], 3))  # x fastest
    assert np.array_equal(arrays["v"][:, 1], np.repeat([0.5, 1.5, 2.5], 4))
    assert np.isnan(arrays["nan"]).all()
    with pytest.raises(ParameterError, match="expected shape"):
        write_vti(tmp_path / "g.vti", grid, {"t": np.zeros((12, 2))})


def _files(tmp_path, snap):
    pk, c, F = snap
    write_yade_csv(tmp_path / "f.txt", pk, c, F)
    write_packing(tmp_path / "p0.csv", pk)
    U = 0.01 * np.column_stack([pk.centres @ np.array([[1.0, 0.5], [-0.2, 2.0]])])
    write_packing(tmp_path / "p1.csv", Packing(pk.centres + U, pk.radii, None, pk.ids))
    return U


def test_cli_cg_writes_fields_that_the_library_gives(tmp_path, snap, capsys):
    F = snap[2]
    _files(tmp_path, snap)
    out = tmp_path / "out"
    code = main(["cg", str(tmp_path / "p0.csv"), "--forces", str(tmp_path / "f.txt"), "--format", "yade-csv",
                 "--reference", str(tmp_path / "p0.csv"), "--width", "2", "--grid", "10", "8", "--out", str(out),
                 "--json", "--no-figures"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grid"] == [10, 8] and summary["kernel"] == "lucy"
    _, arrays = read_vti(out / "fields.vti")
    from grainpolar.io import read_packing
    from grainpolar.snapshot import read_snapshot

    read = read_snapshot(read_packing(tmp_path / "p0.csv"), tmp_path / "f.txt", "yade-csv")  # the file's digits
    grid, fields = coarse_grain(read.packing, 2.0, (10, 8), contacts=read.contacts, forces=read.forces)
    assert np.abs(read.forces[:, :2] - F[:, :2]).max() < 1e-4  # the same contacts
    s12 = fields["stress"][:, 1].reshape(10, 8).T.ravel()  # VTK order: x fastest
    assert np.allclose(arrays["s12"][:, 0], s12, rtol=1e-9, atol=1e-12 * np.abs(s12).max())
    assert np.abs(arrays["e11"]).max() < 1e-12  # reference = snapshot: no movement
    assert summary["stress_integral"]["s11"] == pytest.approx(
        fields["stress"][:, 0].sum() * grid.cell_volume, rel=1e-12)


def test_cli_cg_movements_from_the_reference(tmp_path, snap):
    _files(tmp_path, snap)
    out = tmp_path / "out"
    assert main(["cg", str(tmp_path / "p1.csv"), "--reference", str(tmp_path / "p0.csv"), "--width", "2.5",
                 "--grid", "6", "6", "--out", str(out), "--no-figures"]) == 0
    _, arrays = read_vti(out / "fields.vti")
    ok = arrays["fit_valid"][:, 0] > 0
    assert ok.sum() > 20
    # u = X @ G with G = 0.01 [[1, 0.5], [-0.2, 2]]: u_j,i = G[i, j]; no rotations in positions files
    for name, value in (("e11", 0.01), ("e12", 0.005), ("e21", -0.002), ("e22", 0.02)):
        assert np.abs(arrays[name][ok, 0] - value).max() < 1e-10
    assert not (out / "figures").exists()


def test_cli_cg_user_errors_are_one_line_exit_2(tmp_path, snap, capsys):
    _files(tmp_path, snap)
    p0 = str(tmp_path / "p0.csv")
    cases = [
        (["--grid", "4", "4", "4"], "grid: expected 2 cell count(s), one per resolved axis (xy), got 3: 4 4 4"),
        (["--grid", "4", "--average", "q"], "average: expected distinct axis letters among 'xy' of a 2D packing"),
        (["--grid", "4", "4", "--width", "0"], "width: expected a positive length, got 0.0"),
        (["--grid", "4", "4", "--reference", p0, "--movements"], "--reference and --movements: expected one source"),
        (["--grid", "4", "4", "--movements"], "--movements: no column ux, uy, rot"),
    ]
    for extra, message in cases:
        args = ["cg", p0, "--width", "2", "--out", str(tmp_path / "bad")]
        code = main(args + extra)
        err = capsys.readouterr().err.strip().split("\n")
        assert code == 2 and len(err) == 1 and message in err[0], (extra, err)
        assert not (tmp_path / "bad").exists()
    other = tmp_path / "other.csv"
    other.write_text("id,x,y,r\n999,1,1,0.5\n")
    assert main(["cg", str(other), "--reference", p0, "--width", "2", "--grid", "3", "3", "--out",
                 str(tmp_path / "bad")]) == 2
    assert "reference: particle id" in capsys.readouterr().err


def test_cli_cg_movement_columns_of_a_particles_csv(tmp_path, snap):
    pk, *_ = snap
    G, w = np.array([[0.3, -0.1], [0.2, 0.4]]), 0.05
    u = pk.centres @ G
    rows = ["id,x,y,r,ux,uy,rot"] + [f"{i},{x:.17g},{y:.17g},{r:.17g},{a:.17g},{b:.17g},{w:.17g}"
                                     for i, (x, y), r, (a, b) in zip(pk.ids, pk.centres, pk.radii, u)]
    path = tmp_path / "dem_particles.csv"
    path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "o"
    assert main(["cg", str(path), "--movements", "--width", "2.5", "--grid", "5", "5", "--out", str(out),
                 "--no-figures", "--kernel", "gaussian", "--width", "1.0"]) == 0
    _, arrays = read_vti(out / "fields.vti")
    ok = arrays["fit_valid"][:, 0] > 0
    assert ok.sum() > 10
    assert np.abs(arrays["e12"][ok, 0] - (G[0, 1] - w)).max() < 1e-10  # e12 = u2,1 - w3
    assert np.abs(arrays["e21"][ok, 0] - (G[1, 0] + w)).max() < 1e-10
    assert np.abs(arrays["w3"][ok, 0] - w).max() < 1e-10


def test_cli_cg_draws_a_figure_per_field(tmp_path, snap):
    _files(tmp_path, snap)
    out = tmp_path / "out"
    assert main(["cg", str(tmp_path / "p0.csv"), "--width", "2", "--grid", "6", "5", "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["number_density.png", "solid_fraction.png"]
    assert main(["cg", str(tmp_path / "p0.csv"), "--width", "2", "--grid", "6", "--average", "y", "--out",
                 str(out), "--force"]) == 0  # a profile along x: curves
    assert (out / "figures" / "solid_fraction.png").stat().st_size > 1000


def test_a_grid_too_large_for_the_memory_is_a_one_line_error(tmp_path, snap, capsys):
    _files(tmp_path, snap)
    code = main(["cg", str(tmp_path / "p0.csv"), "--width", "2", "--grid", "300000", "300000",
                 "--out", str(tmp_path / "big")])
    err = capsys.readouterr().err.strip().split("\n")
    assert code == 2 and len(err) == 1
    assert "coarse-graining onto 300000 x 300000 nodes (2 components, the kernel reaching up to" in err[0]
    assert "needs about" in err[0] and "use a coarser grid, a narrower kernel or fewer fields" in err[0]


def test_cli_cg_periodic_counts_the_mass_beyond_the_sides(tmp_path):
    """`grainpolar cg --periodic xy` on a periodic cell: the stress integral is the particle-stress sum."""
    from grainpolar.io.csv import write_csv
    from grainpolar.micropolar import particle_stresses
    from grainpolar.periodic import periodic_random_packing
    from grainpolar.snapshot import write_lammps_local

    pk = periodic_random_packing(80, 2, solid_fraction=0.86, seed=3)
    c = detect_contacts(pk, tol=0.02)
    F = np.random.default_rng(5).normal(size=(c.n, 3))
    write_csv(tmp_path / "p.csv", pk)
    write_lammps_local(tmp_path / "f.dump", pk, c, F)
    expected = pk.particle_volumes @ particle_stresses(pk, c, F)
    box = [str(v) for v in pk.box]
    totals = {}
    for flag in ("periodic", "flat"):
        extra = ["--periodic", "xy"] if flag == "periodic" else []
        out = tmp_path / flag
        assert main(["cg", str(tmp_path / "p.csv"), "--forces", str(tmp_path / "f.dump"), "--box", *box, *extra,
                     "--width", "2.0", "--grid", "64", "64", "--out", str(out), "--no-figures", "-q"]) == 0
        summary = json.loads((out / "summary.json").read_text())
        totals[flag] = np.array(list(summary["stress_integral"].values()))
        assert ("periodic" in summary) == (flag == "periodic")
    scale = np.abs(expected).max()
    assert np.abs(totals["periodic"] - expected).max() < 1e-5 * scale
    assert np.abs(totals["flat"] - expected).max() > 1e-2 * scale


def test_cli_cg_movements_of_a_periodic_cell_are_to_the_nearest_image(tmp_path):
    """Particles that crossed a side of a pp box moved by the translation, not by a cell length back."""
    from grainpolar.periodic import periodic_random_packing

    p0 = periodic_random_packing(120, 2, seed=4)
    L = p0.box[2:] - p0.box[:2]
    t = np.array([0.35, -0.2])  # a rigid translation: some particles cross a side and are wrapped back in
    moved = p0.box[:2] + np.mod(p0.centres + t - p0.box[:2], L)
    assert np.any(np.abs(moved - p0.centres - t) > 0.5 * L.min())
    write_packing(tmp_path / "p0.dump", p0)
    write_packing(tmp_path / "p1.dump", Packing(moved, p0.radii, p0.box, p0.ids, p0.periodic))
    assert "BOX BOUNDS pp pp ff" in (tmp_path / "p1.dump").read_text()
    args = ["cg", str(tmp_path / "p1.dump"), "--reference", str(tmp_path / "p0.dump"), "--width", "2.5", "--grid",
            "8", "8", "--box", *map(str, p0.box), "--no-figures", "-q"]
    assert main([*args, "--out", str(tmp_path / "cell")]) == 0
    _, arrays = read_vti(tmp_path / "cell" / "fields.vti")
    ok = arrays["fit_valid"][:, 0] > 0
    assert ok.sum() > 40
    for name in ("e11", "e12", "e21", "e22"):
        assert np.abs(arrays[name][ok, 0]).max() < 1e-10
    assert main([*args, "--periodic", "none", "--out", str(tmp_path / "walls")]) == 0
    _, walls = read_vti(tmp_path / "walls" / "fields.vti")
    assert np.abs(walls["e11"][walls["fit_valid"][:, 0] > 0, 0]).max() > 0.01  # a cell length in a few movements
