"""Snapshots of other DEM codes: contact-force readers, particle stresses, the ``grainpolar stress`` command."""

import json
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from grainpolar.boundary import PointLoad, Support
from grainpolar.cli import main
from grainpolar.contacts import detect_contacts
from grainpolar.dem import solve_dem
from grainpolar.errors import InputFileError, ParameterError
from grainpolar.generate import RadiusDistribution, random_disks, random_spheres
from grainpolar.io import read_packing
from grainpolar.micropolar import particle_stresses
from grainpolar.packing import Packing
from grainpolar.snapshot import (
    SnapshotWarning,
    read_contacts,
    read_snapshot,
    snapshot_stresses,
    unbalanced,
    virial_pressure,
    write_fstat,
    write_lammps_local,
    write_yade_csv,
)
from grainpolar.snapshot.stress import _arm_sums
from grainpolar.springs import Springs

DATA = Path(__file__).resolve().parents[1] / "data" / "snapshots"
LAMMPS_ROLES = "- id1 id2 fx fy fz p1 p2 p3 p5 p6 p7 p9 p10 p11 p12"


def _dem(dim):
    """A small DEM solution with tangential forces and contact moments."""
    if dim == 2:
        pk = random_disks(60, (0, 0, 8, 8), radii=RadiusDistribution.uniform(0.45, 0.55), seed=1)
        sup = [Support({"ux": 0.0, "uy": 0.0, "rot": 0.0}, side="bottom")]
        load = [PointLoad(np.arange(0, 60, 7), {"fy": -1.0, "fx": 0.4})]
    else:
        pk = random_spheres(60, (0, 0, 0, 4, 4, 4), radii=RadiusDistribution.uniform(0.45, 0.55), seed=2)
        sup = [Support({"ux": 0.0, "uy": 0.0, "uz": 0.0, "rx": 0.0, "ry": 0.0, "rz": 0.0}, side="bottom")]
        load = [PointLoad(np.arange(0, 60, 7), {"fz": -1.0, "fx": 0.4})]
    c = detect_contacts(pk, tol=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_dem(pk, c, Springs(kn=1000.0, ks=400.0, gt=100.0), sup, load)
    return pk, c, res


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def dem(request):
    return _dem(request.param)


def _contacts_csv(path, pk, c, res):
    """grainpolar's own <method>_contacts.csv, by the writer of the stepped cases."""
    from grainpolar.cases.outputs import write_contacts_csv

    n = c.n
    fake = SimpleNamespace(forces=res.forces, local_forces=np.zeros_like(res.forces), open=np.zeros(n, bool),
                           sliding=np.zeros(n, bool), rolling=np.zeros(n, bool), twisting=np.zeros(n, bool),
                           state_codes=np.zeros(n, np.int64))
    write_contacts_csv(path, pk, c, fake)


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("fmt", ["lammps-local", "yade-csv", "mercury-fstat", "grainpolar-contacts"])
def test_round_trip_gives_the_dem_particle_stresses(tmp_path, dem, fmt):
    pk, c, res = dem
    path = tmp_path / ("forces.fstat" if fmt == "mercury-fstat" else "forces.txt")
    writer = {"lammps-local": write_lammps_local, "yade-csv": write_yade_csv, "mercury-fstat": write_fstat,
              "grainpolar-contacts": _contacts_csv}[fmt]
    writer(path, pk, c, res.forces) if fmt != "grainpolar-contacts" else writer(path, pk, c, res)
    snap = read_snapshot(pk, path, None if fmt == "mercury-fstat" else fmt)
    assert snap.contacts.n == c.n and snap.merged == (c.n if fmt == "mercury-fstat" else 0)
    np.testing.assert_array_equal(snap.contacts.i, c.i)
    np.testing.assert_array_equal(snap.contacts.j, c.j)
    expected = res.stresses
    if fmt == "mercury-fstat":  # .fstat has no contact moments
        F = res.forces.copy()
        F[:, pk.dim:] = 0.0
        expected = particle_stresses(pk, c, F)
        assert not snap.has_moments
    else:
        assert np.abs(res.forces[:, pk.dim:]).max() > 1e-6 * np.abs(res.forces).max()  # moments do travel
    S = snapshot_stresses(snap)
    assert np.abs(S - expected).max() <= 1e-12 * np.abs(expected).max()


def test_general_arm_kernel_matches_particle_stresses_and_the_virial(dem):
    pk, c, res = dem
    snap = SimpleNamespace(packing=pk, contacts=c, forces=res.forces, dim=pk.dim)
    half = _arm_sums(pk, c, res.forces, "half-branch") / pk.particle_volumes[:, None]
    assert np.abs(half - res.stresses).max() <= 1e-12 * np.abs(res.stresses).max()
    # any arm, any volume: the volume-weighted sum of the particle stresses is the contacts' virial
    d = pk.dim
    P, p = virial_pressure(snap)
    contact = _arm_sums(pk, c, res.forces, "contact")
    avg = contact.sum(axis=0)[: d * d].reshape(d, d) / pk.volume
    np.testing.assert_allclose(avg, -P, rtol=0, atol=1e-12 * np.abs(P).max())
    assert p == pytest.approx(np.trace(P) / d)


def test_volume_solid_divides_by_the_sphere_volume_also_for_disks(dem):
    pk, c, res = dem
    snap = read_snapshot(pk, _write(pk, c, res), "lammps-local")
    S = snapshot_stresses(snap, volume="solid")
    np.testing.assert_allclose(S * (4.0 / 3.0 * np.pi * pk.radii**3)[:, None],
                               res.stresses * pk.particle_volumes[:, None], rtol=1e-12, atol=1e-12)


def _write(pk, c, res, tmp=[None]):  # noqa: B006 - one scratch file per test run
    import tempfile

    path = Path(tempfile.mkdtemp()) / "f.dump"
    write_lammps_local(path, pk, c, res.forces)
    return path


# ------------------------------------------------------------------ genuine files
def _last_rows(path, n):
    """The last ``n`` lines of a dump as numbers (the last snapshot's entries)."""
    return np.array([[float(v) for v in ln.split()] for ln in Path(path).read_text().splitlines()[-n:]])


def test_genuine_lammps_dump_local():
    pk = read_packing(DATA / "lammps" / "atoms.dump")
    rec = read_contacts(DATA / "lammps" / "contacts.dump", "lammps-local", columns=LAMMPS_ROLES)
    assert rec.timestep == 4000 and rec.id_a.size == 35
    raw = _last_rows(DATA / "lammps" / "contacts.dump", 35)
    np.testing.assert_array_equal(rec.id_a, raw[:, 1])
    np.testing.assert_allclose(rec.force, raw[:, 3:6] + raw[:, 6:9], rtol=1e-15)
    snap = read_snapshot(pk, DATA / "lammps" / "contacts.dump", "lammps-local", columns=LAMMPS_ROLES)
    # LAMMPS' own x_1 - x_2 (p10-p12) is the difference of the positions file's centres matched by id
    rows = {int(v): k for k, v in enumerate(pk.ids)}
    xa = pk.centres[[rows[int(v)] for v in raw[:, 1]]]
    xb = pk.centres[[rows[int(v)] for v in raw[:, 2]]]
    np.testing.assert_allclose(raw[:, 13:16], xa - xb, atol=1e-12)
    assert snap.contacts.n == 35 and snap.has_moments and snap.dim == 3
    assert np.abs(snap.forces[:, 3:]).max() > 0


def test_genuine_lammps_stress_atom_is_the_half_branch_stress_times_the_cell():
    """LAMMPS' own per-atom stress (compute stress/atom NULL pair, dumped beside the positions) is V^a s^a."""
    pk = read_packing(DATA / "lammps" / "atoms.dump")
    snap = read_snapshot(pk, DATA / "lammps" / "contacts.dump", "lammps-local", columns=LAMMPS_ROLES)
    VS = snapshot_stresses(snap) * pk.particle_volumes[:, None]
    sa = _last_rows(DATA / "lammps" / "atoms.dump", 27)[:, 6:12]  # xx yy zz xy xz yz, ids sorted
    ours = VS[:, [0, 4, 8, 1, 2, 5]]  # l_x f_y, not symmetrized, as LAMMPS tallies it
    # pair/local's forces come from the pair style's single(), stress/atom's from compute(): 1e-6 apart here
    assert np.abs(ours - sa).max() <= 2e-6 * np.abs(sa).max()
    sym = (VS[:, 1] + VS[:, 3]) / 2
    assert np.abs(sym - sa[:, 3]).max() > 1e-3 * np.abs(sa).max()


def test_genuine_liggghts_dump_local():
    pk = read_packing(DATA / "liggghts" / "atoms.dump")
    path = DATA / "liggghts" / "contacts.dump"
    snap = read_snapshot(pk, path, "liggghts-local", keywords="pos id force torque delta")
    assert snap.timestep == 20000 and snap.contacts.n == 47
    # no rolling friction in that run: LIGGGHTS' torque is the moment of the tangential force about the centre
    # at the arm r_i - delta/2, so the contact couple left after subtracting r x f vanishes
    f = np.abs(snap.forces[:, :3]).max()
    assert f > 0.1 and np.abs(snap.forces[:, 3:]).max() < 1e-12 * f * pk.radii.max()
    rec = read_contacts(path, "liggghts-local", keywords="pos id force torque delta")
    assert np.abs(rec.torque).max() > 1e-6 * f * pk.radii.max()
    raw = _last_rows(path, 47)
    rows = {int(v): k for k, v in enumerate(pk.ids)}
    ra = np.array([rows[int(v)] for v in raw[:, 6]])
    rb = np.array([rows[int(v)] for v in raw[:, 7]])
    np.testing.assert_allclose(raw[:, 0:3], pk.centres[ra], atol=1e-15)  # 'pos' are the positions file's centres
    np.testing.assert_allclose(raw[:, 3:6], pk.centres[rb], atol=1e-15)
    # 'delta' (the overlap) is minus the gap of the contact geometry built from the positions
    lo, hi = np.minimum(ra, rb), np.maximum(ra, rb)
    key = np.argsort(lo * pk.n + hi)
    np.testing.assert_allclose(-snap.contacts.gap, raw[key, 15], rtol=1e-9)


def test_genuine_yade_csv_reproduces_body_stress_tensors():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the fixed base spheres overlap
        pk = read_packing(DATA / "yade" / "spheres.txt")
    snap = read_snapshot(pk, DATA / "yade" / "contacts.csv")
    assert snap.format == "yade-csv" and snap.has_points and snap.has_moments
    S = snapshot_stresses(snap, arm="contact", volume="solid")
    yade = np.loadtxt(DATA / "yade" / "body_stress.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(yade[:, 0], pk.ids)
    ours = S[:, :9].reshape(-1, 3, 3).transpose(0, 2, 1)  # YADE puts the force index first
    ys = yade[:, 1:].reshape(-1, 3, 3)
    assert np.abs(ours - ys).max() <= 1e-6 * np.abs(ys).max()
    paper = snapshot_stresses(snap)  # the paper's choices differ
    assert np.abs(paper[:, :9].reshape(-1, 3, 3).transpose(0, 2, 1) - ys).max() > 1e-2 * np.abs(ys).max()


def test_genuine_mercury_fstat():
    path = DATA / "mercurydpm" / "MindlinSelfTestFrameIndependence.fstat"
    rec = read_contacts(path)
    assert rec.format == "mercury-fstat" and rec.timestep == pytest.approx(0.237119449)
    last = np.loadtxt(path, comments="#")[-2:]
    np.testing.assert_array_equal(rec.id_a, [0, 1])
    c, delta, n = last[0, 3:6], last[0, 6], last[0, 10:13]
    r = 0.25
    x0, x1 = c + (r - delta / 2) * n, c - (r - delta / 2) * n  # n points from I = 1 to P = 0
    pk = Packing(np.array([x0, x1]), [r, r], box=[-0.5, -0.5, -0.5, 0.5, 0.5, 0.5])
    snap = read_snapshot(pk, path)
    assert snap.contacts.n == 1 and snap.merged == 1 and not snap.has_moments
    f0 = last[0, 8] * n + last[0, 9] * last[0, 13:16]
    np.testing.assert_allclose(snap.forces[0, :3], f0, rtol=1e-15)
    net = unbalanced(snap)
    np.testing.assert_allclose(net[0, :3], f0, rtol=1e-12)
    np.testing.assert_allclose(net[:, :3].sum(axis=0), 0.0, atol=1e-12)
    S = snapshot_stresses(snap)
    l = x1 - x0
    np.testing.assert_allclose(S[0, :9].reshape(3, 3), np.outer(l, f0) / (2 * pk.particle_volumes[0]), rtol=1e-12)


# ------------------------------------------------------------------ bad files
def _lines(path, text):
    path.write_text(text)
    return path


_LOCAL = ("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ENTRIES\n{n}\nITEM: BOX BOUNDS ff ff ff\n0 4\n0 4\n-0.5 0.5\n"
          "ITEM: ENTRIES {cols}\n{rows}")


def _pair():
    return Packing([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]], [0.5, 0.5, 0.5], ids=[10, 20, 30])


def test_lammps_columns_count_must_match(tmp_path):
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=1, cols="c_a[1] c_a[2] c_b[1] c_b[2]", rows="10 20 -1 0\n"))
    with pytest.raises(InputFileError, match=r"c\.dump, line 9: columns: 3 roles given .* for the 4 columns"):
        read_contacts(p, "lammps-local", columns="id1 id2 fx")
    with pytest.raises(InputFileError, match=r"line 9: missing column role\(s\) id1 id2 fx fy.*pass columns="):
        read_contacts(p, "lammps-local")
    with pytest.raises(InputFileError, match="a dump local whose columns are c_ID"):
        read_contacts(p)


def test_truncated_dump_local_names_the_count(tmp_path):
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=3, cols="id1 id2 fx fy", rows="10 20 -1 0\n20 30 -1 0\n"))
    with pytest.raises(InputFileError, match=r"expected 3 entries .*line 4.*found 2 rows; is the file truncated"):
        read_contacts(p)


def test_bad_number_in_dump_local_names_its_line(tmp_path):
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols="id1 id2 fx fy", rows="10 20 -1 0\n20 30 x 0\n"))
    with pytest.raises(InputFileError, match=r"c\.dump, line 11: column 'fx'.*expected a number, found 'x'"):
        read_contacts(p)
    p = _lines(tmp_path / "d.dump", _LOCAL.format(n=1, cols="id1 id2 fx fy", rows="10.5 20 -1 0\n"))
    with pytest.raises(InputFileError, match=r"line 10: column 'id1': expected an integer particle id, found 10.5"):
        read_contacts(p)


def test_unknown_ids_warn_or_fail(tmp_path):
    pk = _pair()
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols="id1 id2 fx fy", rows="10 20 -1 0\n20 99 -1 0\n"))
    with pytest.warns(SnapshotWarning, match=r"1 contact\(s\) naming an id not in the positions file left out .*line 11, id 99"):
        snap = read_snapshot(pk, p)
    assert snap.contacts.n == 1 and snap.left_out == 1
    p = _lines(tmp_path / "d.dump", _LOCAL.format(n=1, cols="id1 id2 fx fy", rows="1 2 -1 0\n"))
    with pytest.raises(InputFileError, match=r"d\.dump, line 10: no contact names a particle .*id 1 is not among"):
        read_snapshot(pk, p)


def test_contact_listed_twice_with_different_forces(tmp_path):
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols="id1 id2 fx fy", rows="10 20 -1 0\n20 10 -2 0\n"))
    with pytest.raises(InputFileError, match=r"line 11: .*id 10 and id 20 is listed twice \(lines 10 and 11\)"):
        read_snapshot(_pair(), p)
    q = _lines(tmp_path / "d.dump", _LOCAL.format(n=2, cols="id1 id2 fx fy", rows="10 20 -1 0\n20 10 1 0\n"))
    snap = read_snapshot(_pair(), q)  # the same contact seen from both particles: one contact
    assert snap.contacts.n == 1 and snap.merged == 1


def test_fstat_errors(tmp_path):
    p = _lines(tmp_path / "a.fstat", "# 0 1\n# 0 0 0 1 1 1\n# 0.5 0.5 0 0 0 0\n0 0 1 0 0 0 0.01 0 1 0 1 0 0 0 0\n")
    with pytest.raises(InputFileError, match=r"a\.fstat, line 4: .*16"):
        read_contacts(p)
    q = _lines(tmp_path / "b.fstat", "0 0 1\n")
    with pytest.raises(InputFileError, match=r"b\.fstat, line 1: no header line"):
        read_contacts(q)
    w = _lines(tmp_path / "w.fstat", "# 0 1\n# 0 0 0 4 4 1\n# 0.5 0.5 0 0 0 0\n"
                                     "0 0 -1 1 0.5 0 0.01 0 1 0 0 1 0 0 0 0\n0 0 1 1.5 1 0 0.01 0 1 0 -1 0 0 0 0 0\n")
    pk = Packing([[1.0, 1.0], [2.0, 1.0]], [0.5, 0.5], ids=[0, 1])
    with pytest.warns(SnapshotWarning, match=r"1 contact\(s\) with a body not in the positions file taken as external forces .*"
                                              r"line 4, id -1"):
        snap = read_snapshot(pk, w)
    assert snap.contacts.n == 1 and snap.left_out == 0 and snap.boundary.n == 1
    # the wall (I = -1) pushes particle 0 up at its bottom; particle 1 pushes it along -x
    np.testing.assert_allclose(unbalanced(snap), [[-1.0, 1.0, 0.0], [1.0, 0.0, 0.0]], atol=1e-15)


def test_yade_csv_missing_column(tmp_path):
    p = _lines(tmp_path / "c.csv", "id1,id2,cx,cy,cz,fnx,fny,fnz,fsx,fsy,fsq\n0,1,0,0,0,1,0,0,0,0,0\n")
    with pytest.raises(InputFileError, match=r"c\.csv, line 1: missing column 'fsz'.*did you mean 'fsz'"):
        read_contacts(p, "yade-csv")
    with pytest.raises(InputFileError, match=r"missing column 'fsz'"):
        read_contacts(p)  # detected as YADE's by its id1, id2, fnx
    q = _lines(tmp_path / "q.csv", "a,b,c\n1,2,3\n")
    with pytest.raises(InputFileError, match=r"q\.csv, line 1: cannot tell the contact-force format .*pass --format"):
        read_contacts(q)


def test_unknown_format_and_option(tmp_path):
    p = _lines(tmp_path / "c.csv", "id_i,id_j,fx,fy,m\n10,20,1,0,0\n")
    with pytest.raises(InputFileError, match=r"unknown contact-force format 'lammps-locall'; did you mean 'lammps-local'"):
        read_contacts(p, "lammps-locall")
    with pytest.raises(InputFileError, match=r"option 'columns' is not one of format 'grainpolar-contacts'"):
        read_contacts(p, columns="id1 id2")
    with pytest.raises(ParameterError, match="arm: expected one of half-branch, contact"):
        snapshot_stresses(read_snapshot(_pair(), p), arm="branch")


# ------------------------------------------------------------------ the command
def test_cli_stress_writes_the_tables(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["stress", str(DATA / "lammps" / "atoms.dump"), "--forces", str(DATA / "lammps" / "contacts.dump"),
                 "--format", "lammps-local", "--columns", LAMMPS_ROLES, "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary == json.loads(capsys.readouterr().out)
    assert summary["n_contacts"] == 35 and summary["arm"] == "half-branch"
    table = np.loadtxt(out / "particle_stresses.csv", delimiter=",", skiprows=1)
    header = (out / "particle_stresses.csv").read_text().split("\n")[0].split(",")
    assert header[:5] == ["id", "x", "y", "z", "r"] and header[5] == "s11" and header[-1] == "mz_net"
    assert table.shape == (27, 5 + 18 + 6)
    ub = summary["unbalanced"]
    assert ub["max_force"] == pytest.approx(np.linalg.norm(table[:, 23:26], axis=1).max(), rel=1e-12)
    avg = np.array([summary["average_stress"][k] for k in ("s11", "s22", "s33")])
    assert np.trace(np.array(summary["virial"]["pressure_tensor"])) == pytest.approx(-avg.sum(), rel=1e-12)


def test_cli_stress_bad_file_exit_2_and_nothing_written(tmp_path, capsys):
    bad = _lines(tmp_path / "c.dump", _LOCAL.format(n=3, cols="id1 id2 fx fy", rows="10 20 -1 0\n"))
    pk = tmp_path / "p.csv"
    pk.write_text("id,x,y,r\n10,1,1,0.5\n20,2,1,0.5\n30,3,1,0.5\n")
    out = tmp_path / "out"
    code = main(["stress", str(pk), "--forces", str(bad), "--out", str(out)])
    err = capsys.readouterr().err.strip().split("\n")
    assert code == 2 and len(err) == 1 and "is the file truncated" in err[0] and "line 9" in err[0]
    assert not out.exists() and not any(p.name.startswith(".gp-tmp") for p in tmp_path.iterdir())
    good = _lines(tmp_path / "g.dump", _LOCAL.format(n=1, cols="id1 id2 fx fy", rows="10 20 -1 0\n"))
    assert main(["stress", str(pk), "--forces", str(good), "--out", str(out)]) == 0
    assert main(["stress", str(pk), "--forces", str(good), "--out", str(out)]) == 2  # exists: --force needed
    assert "use --force" in capsys.readouterr().err
    assert main(["stress", str(pk), "--forces", str(good), "--out", str(out), "--force", "--arm", "contact"]) == 0
    assert main(["stress", str(pk), "--forces", str(good), "--out", str(out), "--arm", "x"]) == 2


def test_lammps_separation_must_be_the_positions(tmp_path):
    pk = _pair()
    cols = "id1 id2 fx fy p10 p11 p12"
    rows = "10 20 -1 0 -1 0 0\n20 30 -1 0 2 0 0\n"  # the second: x_20 - x_30 is -1, not 2 (a periodic image)
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols=cols, rows=rows))
    with pytest.warns(SnapshotWarning, match=r"1 contact\(s\) whose x_1 - x_2 is not the positions file's left out .*line 11"):
        snap = read_snapshot(pk, p)
    assert snap.contacts.n == 1 and snap.left_out == 1
    q = _lines(tmp_path / "d.dump", _LOCAL.format(n=1, cols=cols, rows="10 20 -1 0 -1.5 0 0\n"))
    with pytest.raises(InputFileError, match=r"d\.dump, line 10: no contact's x_1 - x_2 .*same timestep"):
        read_snapshot(pk, q)


def test_out_of_plane_components_of_a_2d_snapshot_warn(tmp_path):
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols="id1 id2 fx fy fz", rows="10 20 -1 0 0\n20 30 -1 0 0.5\n"))
    with pytest.warns(SnapshotWarning, match=r"2D but 1 contact\(s\) have out-of-plane .*line 11"):
        snap = read_snapshot(_pair(), p)
    assert snap.forces.shape == (2, 3)


def test_cli_stress_positions_of_another_timestep(tmp_path, capsys):
    text = (DATA / "lammps" / "contacts.dump").read_text()
    first = text[: text.index("ITEM: TIMESTEP", 1)]  # the snapshot of timestep 0 only
    forces = _lines(tmp_path / "c0.dump", first)
    args = ["stress", str(DATA / "lammps" / "atoms.dump"), "--forces", str(forces), "--out", str(tmp_path / "out")]
    assert main([*args, "--columns", LAMMPS_ROLES]) == 2  # the separations p10-p12 tell first
    assert "no contact's x_1 - x_2 (p10-p12) is the difference of the positions" in capsys.readouterr().err
    assert main([*args, "--columns", LAMMPS_ROLES.replace("p10 p11 p12", "- - -")]) == 2
    err = capsys.readouterr().err
    assert "positions are of timestep 4000" in err and "are of timestep 0" in err
    assert not (tmp_path / "out").exists()


def test_yade_wall_contacts_are_external_forces(tmp_path):
    pk = Packing([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]], [1.0, 1.0], ids=[1, 2])
    p = _lines(tmp_path / "c.csv", "id1,id2,cx,cy,cz,fnx,fny,fnz,fsx,fsy,fsz,mx,my,mz\n"
                                   "0,1,0,0,0,0,0,5,1,0,0,0,0.2,0\n"  # the wall (body 0) on sphere 1, at its bottom
                                   "1,2,0,0,2,0,0,1,0,0,0,0,0,0\n")
    with pytest.warns(SnapshotWarning, match=r"1 contact\(s\) with a body not in the positions file taken as external forces"):
        snap = read_snapshot(pk, p)
    assert snap.contacts.n == 1 and snap.boundary.n == 1
    # on sphere 1: the wall's (1, 0, 5) at arm (0, 0, -1) and couple (0, 0.2, 0); sphere 2's (0, 0, -1)
    np.testing.assert_allclose(unbalanced(snap), [[1, 0, 4, 0, -0.8, 0], [0, 0, 1, 0, 0, 0]], atol=1e-15)
    S = snapshot_stresses(snap)  # the particle stresses sum over particle contacts only
    np.testing.assert_allclose(S[0, 8], 2.0 * -1.0 / (2 * pk.particle_volumes[0]), rtol=1e-12)


def test_liggghts_layout_periodic_flag_and_missing_force(tmp_path):
    cols = "c_p[1] c_p[2] c_p[3] c_p[4] c_p[5] c_p[6]"  # keywords id force: id1 id2 periodic-flag fx fy fz
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols=cols, rows="10 20 0 -1 0 0\n20 30 1 -1 0 0\n"))
    with pytest.warns(SnapshotWarning, match=r"1 contact\(s\) across a periodic boundary .* left out"):
        snap = read_snapshot(_pair(), p, keywords="force id")  # the compute's order, whatever the keywords' order
    assert snap.format == "liggghts-local" and snap.contacts.n == 1 and snap.left_out == 1
    np.testing.assert_allclose(snap.forces, [[-1.0, 0.0, 0.0]])
    with pytest.raises(InputFileError, match=r"line 9: the force .* is not among the columns"):
        read_contacts(p, "liggghts-local", keywords="id")
    with pytest.raises(InputFileError, match=r"unknown compute pair/gran/local keyword 'forces'"):
        read_contacts(p, "liggghts-local", keywords="id forces")


# ------------------------------------------------------------------ periodic cells (issue 15, item 4)
def test_a_contact_through_a_side_of_a_periodic_cell_is_kept():
    """Particles at x = 0.6 and 3.5 of a cell [0, 4): their contact runs through the side, the file's
    x_1 - x_2 = 1.1 is to the image (x_1 - x_2 of the positions: -2.9, a cell length away)."""
    from grainpolar.periodic import make_periodic

    flat = Packing([[0.6, 1.0], [3.5, 1.0], [1.6, 1.0]], [0.5, 0.5, 0.5], box=[0, 0, 4, 2], ids=[10, 20, 30])
    cols = "id1 id2 fx fy p10 p11 p12"
    rows = "10 20 1 0 1.1 0 0\n10 30 -1 0 -1.0 0 0\n"
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        p = _lines(Path(tmp) / "c.dump", _LOCAL.format(n=2, cols=cols, rows=rows))
        with pytest.warns(SnapshotWarning, match=r"1 contact\(s\) whose x_1 - x_2 is not the positions file's"):
            assert read_snapshot(flat, p).contacts.n == 1
        cell = make_periodic(flat, (True, False))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            snap = read_snapshot(cell, p)
    assert snap.contacts.n == 2
    k = int(np.flatnonzero((snap.contacts.i == 0) & (snap.contacts.j == 1))[0])
    np.testing.assert_allclose(snap.contacts.branch[k], [-1.1, 0.0])  # to the image of 20 at x = -0.5


def test_periodic_snapshot_round_trip_gives_the_particle_stresses(tmp_path):
    from grainpolar.periodic import periodic_random_packing

    pk = periodic_random_packing(80, 2, solid_fraction=0.86, seed=3)
    c = detect_contacts(pk, tol=0.02)
    end = pk.centres[c.i] + c.branch
    assert np.any((end < pk.box[:2]) | (end > pk.box[2:]))  # contacts through the sides
    F = np.random.default_rng(5).normal(size=(c.n, 3))
    for fmt, writer in (("lammps-local", write_lammps_local), ("yade-csv", write_yade_csv)):
        path = tmp_path / f"{fmt}.txt"
        writer(path, pk, c, F)
        snap = read_snapshot(pk, path, fmt)
        assert snap.contacts.n == c.n
        expected = particle_stresses(pk, c, F)
        assert np.abs(snapshot_stresses(snap) - expected).max() <= 1e-12 * np.abs(expected).max()


def test_liggghts_contacts_flagged_periodic_are_kept_in_a_periodic_cell(tmp_path):
    from grainpolar.periodic import make_periodic

    cell = make_periodic(Packing([[0.6, 1.0], [3.5, 1.0], [1.6, 1.0]], [0.5, 0.5, 0.5], box=[0, 0, 4, 2],
                                 ids=[10, 20, 30]), (True, False))
    cols = "c_p[1] c_p[2] c_p[3] c_p[4] c_p[5] c_p[6]"
    p = _lines(tmp_path / "c.dump", _LOCAL.format(n=2, cols=cols, rows="10 20 1 2 0 0\n10 30 0 -1 0 0\n"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        snap = read_snapshot(cell, p, keywords="id force")
    assert snap.contacts.n == 2 and snap.left_out == 0
    k = int(np.flatnonzero(snap.contacts.j == 1)[0])
    np.testing.assert_allclose(snap.contacts.branch[k], [-1.1, 0.0])  # through the side, to the image
    np.testing.assert_allclose(snap.forces[k], [2.0, 0.0, 0.0])


# ------------------------------------------------------------------ a genuine periodic cell (LAMMPS pp box)
def test_genuine_lammps_periodic_cell_gives_lammps_stress_atom():
    """A LAMMPS run in a pp pp ff box: read as its cell, every contact is kept and V^a s^a is LAMMPS' stress/atom.

    Read as walls (the Python default), the 27 contacts through the sides are left out and the particle
    stresses at the sides are off by half the largest.
    """
    atoms, contacts = DATA / "lammps_periodic" / "atoms.dump", DATA / "lammps_periodic" / "contacts.dump"
    sa = _last_rows(atoms, 48)[:, 6:12]
    pk = read_packing(atoms, periodic="file")
    assert pk.periodic == (True, True, False)
    snap = read_snapshot(pk, contacts, "lammps-local", columns=LAMMPS_ROLES)
    assert snap.contacts.n == 113 and snap.left_out == 0
    through = np.any((pk.centres[snap.contacts.i] + snap.contacts.branch < pk.box[:3]) |
                     (pk.centres[snap.contacts.i] + snap.contacts.branch > pk.box[3:]), axis=1)
    assert through.sum() == 27
    ours = (snapshot_stresses(snap) * pk.particle_volumes[:, None])[:, [0, 4, 8, 1, 2, 5]]
    assert np.abs(ours - sa).max() <= 2e-6 * np.abs(sa).max()
    with pytest.warns(Warning):
        walls = read_snapshot(read_packing(atoms), contacts, "lammps-local", columns=LAMMPS_ROLES)
    assert walls.contacts.n == 113 - 27
    wrong = (snapshot_stresses(walls) * walls.packing.particle_volumes[:, None])[:, [0, 4, 8, 1, 2, 5]]
    assert np.abs(wrong - sa).max() > 0.1 * np.abs(sa).max()


def test_cli_stress_reads_a_pp_box_as_its_periodic_cell(tmp_path, capsys):
    atoms, contacts = DATA / "lammps_periodic" / "atoms.dump", DATA / "lammps_periodic" / "contacts.dump"
    common = ["--forces", str(contacts), "--columns", LAMMPS_ROLES, "--json", "-q"]
    assert main(["stress", str(atoms), *common, "--out", str(tmp_path / "cell")]) == 0
    cell = json.loads((tmp_path / "cell" / "summary.json").read_text())
    assert cell["n_contacts"] == 113 and cell["contacts_left_out"] == 0 and cell["periodic"] == ["x", "y"]
    assert main(["stress", str(atoms), *common, "--periodic", "none", "--out", str(tmp_path / "walls")]) == 0
    assert "27 contact(s) whose x_1 - x_2 is not the positions file's left out" in capsys.readouterr().err
    walls = json.loads((tmp_path / "walls" / "summary.json").read_text())
    assert walls["n_contacts"] == 86 and walls["contacts_left_out"] == 27 and walls["periodic"] == []


def test_lammps_atoms_outside_a_periodic_side_are_wrapped_into_the_cell(tmp_path):
    """LAMMPS wraps atoms only when it re-neighbours: a dump may hold x a little outside a pp side."""
    f = tmp_path / "a.dump"
    f.write_text("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS pp ff pp\n0 4\n0 2\n-0.5 0.5\n"
                 "ITEM: ATOMS id x y z radius\n1 -0.2 1.0 0.0 0.25\n2 1.0 1.0 0.0 0.25\n3 4.3 1.0 0.0 0.25\n")
    pk = read_packing(f, periodic="file")
    np.testing.assert_allclose(pk.centres[:, 0], [3.8, 1.0, 0.3])
    assert pk.periodic == (True, False)
    c = detect_contacts(pk, 0.01)  # the first and the last touch through the side
    assert c.n == 1 and {int(c.i[0]), int(c.j[0])} == {0, 2}
    np.testing.assert_allclose(np.abs(c.branch[0]), [0.5, 0.0], atol=1e-12)
    with pytest.raises(InputFileError, match=r"a.dump, line 10: 2 particle centre\(s\) outside the box"):
        read_packing(f)  # as walls the atoms outside are an error, as before
