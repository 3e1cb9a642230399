"""ParaView output: particles, contacts and the MFEM mesh read back with meshio."""

from pathlib import Path

import meshio
import numpy as np
import pytest

from grainpolar.boundary import PressureLoad, Support
from grainpolar.packing import Packing
from grainpolar.contacts import detect_contacts
from grainpolar.dem import solve_dem
from grainpolar.errors import ParameterError
from grainpolar.io import read_packing
from grainpolar.io.vtk import method_key, write_contacts_vtu, write_mesh_vtu, write_particles_vtu
from grainpolar.mfem import read_mesh, structured_mesh
from grainpolar.mfem.method import solve_mfem
from grainpolar.packing import Packing
from grainpolar.springs import Springs

DATA = Path(__file__).resolve().parents[1] / "data" / "yade_strip_small"
SUPPORTS = [
    Support({"ux": 0.0, "rot": 0.0}, side="left"),
    Support({"ux": 0.0}, side="right"),
    Support({"ux": 0.0, "uy": 0.0}, side="bottom"),
]
LOADS = [PressureLoad("top", 75.0, 0.0, 1.33)]
S = Springs(1000.0, 400.0, 100.0)


@pytest.fixture(scope="module")
def case():
    P = read_packing(DATA / "packing.csv", box=[0.0, 0.0, 5.0, 4.5])
    C = detect_contacts(P, 0.01)
    R = solve_dem(P, C, S, SUPPORTS, LOADS)
    M = structured_mesh(P.extent, (2, 2), 3)
    Rm = solve_mfem(P, C, S, M, SUPPORTS, LOADS)
    Rn = solve_mfem(P, C, S, M, SUPPORTS, LOADS, rotation=False)
    return P, C, {"dem": R, "mfem": Rm, "mfem-no-rotation": Rn}


def test_method_keys():
    assert method_key("mfem-no-rotation") == "mfem_no_rotation"
    assert method_key("MFEM (affine) 2") == "MFEM_affine_2"
    with pytest.raises(ParameterError):
        method_key("--")


def test_particles_2d_round_trip(case, tmp_path):
    P, _, results = case
    path = write_particles_vtu(tmp_path / "out" / "particles.vtu", P, results)
    m = meshio.read(path)
    n = P.n
    assert m.points.shape == (n, 3) and np.allclose(m.points[:, :2], P.centres) and not m.points[:, 2].any()
    assert m.cells[0].type == "vertex" and m.cells[0].data.shape == (n, 1)
    pd = m.point_data
    assert np.allclose(pd["radius"], P.radii) and np.array_equal(pd["id"], P.ids)
    for name, key in [("dem", "dem"), ("mfem", "mfem"), ("mfem-no-rotation", "mfem_no_rotation")]:
        R = results[name]
        assert pd[f"{key}_displacement"].shape == (n, 3)
        assert np.allclose(pd[f"{key}_displacement"][:, :2], R.movements[:, :2])
        assert not pd[f"{key}_displacement"][:, 2].any()
        assert pd[f"{key}_rotation"].shape == (n,) and np.allclose(pd[f"{key}_rotation"], R.movements[:, 2])
        s = pd[f"{key}_stress"]
        assert s.shape == (n, 9)
        full = s.reshape(n, 3, 3)
        assert np.allclose(full[:, :2, :2].reshape(n, 4), R.stresses[:, :4])  # s11 s12 s21 s22
        assert not full[:, 2].any() and not full[:, :, 2].any()
        c = pd[f"{key}_couple_stress"]
        assert c.shape == (n, 3) and np.allclose(c[:, :2], R.stresses[:, 4:6]) and not c[:, 2].any()
        assert pd[f"{key}_removed"].shape == (n,)
    assert not pd["mfem_no_rotation_rotation"].any()


def test_particles_3d_round_trip(tmp_path):
    g = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    P = Packing(g, np.full(len(g), 0.5), box=[0, 0, 0, 3, 3, 3])
    C = detect_contacts(P, 0.01)
    sup = [Support({k: 0.0 for k in ("ux", "uy", "uz", "rx", "ry", "rz")}, side="bottom")]
    R = solve_dem(P, C, S, sup, [PressureLoad("top", 10.0)])
    m = meshio.read(write_particles_vtu(tmp_path / "p3.vtu", P, {"dem": R}))
    pd = m.point_data
    assert np.allclose(m.points, P.centres)
    assert np.allclose(pd["dem_displacement"], R.movements[:, :3])
    assert np.allclose(pd["dem_rotation"], R.movements[:, 3:])
    assert np.allclose(pd["dem_stress"], R.stresses[:, :9]) and np.allclose(pd["dem_couple_stress"], R.stresses[:, 9:])
    m = meshio.read(write_contacts_vtu(tmp_path / "c3.vtu", P, C, {"dem": R}))
    assert m.cell_data["dem_moment"][0].shape == (C.n, 3)


def test_particles_without_results_and_bad_input(case, tmp_path):
    P, _, results = case
    m = meshio.read(write_particles_vtu(tmp_path / "bare.vtu", P))
    assert set(m.point_data) == {"radius", "id"}
    with pytest.raises(ParameterError, match=".vtu"):
        write_particles_vtu(tmp_path / "p.vtk", P, results)
    with pytest.raises(ParameterError, match="both give"):
        write_particles_vtu(tmp_path / "p.vtu", P, {"mfem-x": results["mfem"], "mfem_x": results["dem"]})


def test_contacts_round_trip(case, tmp_path):
    P, C, results = case
    m = meshio.read(write_contacts_vtu(tmp_path / "contacts.vtu", P, C, {"dem": results["dem"]}))
    assert m.cells[0].type == "line" and np.array_equal(m.cells[0].data, np.stack([C.i, C.j], 1))
    F = results["dem"].forces
    assert np.allclose(m.cell_data["dem_force"][0][:, :2], F[:, :2])
    assert np.allclose(m.cell_data["dem_normal_force"][0], np.einsum("cd,cd->c", F[:, :2], C.normal))
    assert m.cell_data["dem_normal_force"][0].min() < 0  # compression under the load
    assert np.allclose(m.cell_data["gap"][0], C.gap)


@pytest.mark.parametrize("order, cell_type", [(1, "quad"), (2, "quad9"), (3, "VTK_LAGRANGE_QUADRILATERAL")])
def test_mesh_round_trip(case, tmp_path, order, cell_type):
    P, C, results = case
    if order == 3:
        Rm = results["mfem"]
    else:
        Rm = solve_mfem(P, C, S, structured_mesh(P.extent, (2, 2), order), SUPPORTS, LOADS)
    path = write_mesh_vtu(tmp_path / f"mesh{order}.vtu", Rm)
    m = meshio.read(path)
    M = Rm.mesh.num_nodes
    assert m.cells[0].type == cell_type and len(m.cells[0].data) == 4
    pd = m.point_data
    assert pd["displacement"].shape == (M, 3) and np.allclose(pd["displacement"][:, :2], Rm.nodal[:, :2])
    assert pd["rotation"].shape == (M,) and np.allclose(pd["rotation"], Rm.nodal[:, 2])
    assert pd["stress"].shape == (M, 9) and np.allclose(pd["stress"][:, [0, 1, 3, 4]], Rm.nodal_stresses[:, :4])
    assert pd["couple_stress"].shape == (M, 3) and np.allclose(pd["couple_stress"][:, :2], Rm.nodal_stresses[:, 4:])
    assert np.array_equal(m.cell_data["particles"][0], Rm.particles_per_element)
    back = read_mesh(path)  # the node order survives the file
    assert np.allclose(back.nodes, Rm.mesh.nodes) and np.array_equal(back.cells, Rm.mesh.cells)


def test_mesh_needs_an_mfem_result(case, tmp_path):
    with pytest.raises(ParameterError, match="MFEM"):
        write_mesh_vtu(tmp_path / "m.vtu", case[2]["dem"])


def test_particle_and_contact_arrays_are_appended_raw_once(case, tmp_path):
    """Binary, uncompressed, each array once: the file is its arrays' bytes plus an XML header."""
    from grainpolar.io.vtk import particle_fields

    P, C, results = case
    path = write_particles_vtu(tmp_path / "p.vtu", P, results)
    raw = path.read_bytes()
    assert b'<AppendedData encoding="raw">' in raw[:20000] and b"compressor" not in raw[:20000]
    arrays = particle_fields(P, results)
    # float64 points; Int32 connectivity and offsets (they fit), UInt8 types
    payload = P.n * 3 * 8 + P.n * (4 + 4 + 1) + sum(np.asarray(a).nbytes for a in arrays.values())
    n_arrays = 4 + len(arrays)  # points, connectivity, offsets, types, the fields
    header = raw.index(b"_", raw.index(b"<AppendedData")) + 1
    assert len(raw) - header == payload + 8 * n_arrays + len(b"\n</AppendedData>\n</VTKFile>\n")
    m = meshio.read(path)  # bit for bit
    assert np.array_equal(m.point_data["mfem_stress"][:, [0, 1, 3, 4]], results["mfem"].stresses[:, :4])
    assert m.point_data["dem_removed"].dtype == np.int8 and m.point_data["id"].dtype == np.int64
    assert b'type="Int32" Name="connectivity"' in raw[:header] and b'type="Int32" Name="offsets"' in raw[:header]
    c = meshio.read(write_contacts_vtu(tmp_path / "c.vtu", P, C, results))
    assert np.array_equal(c.cell_data["dem_moment"][0], results["dem"].forces[:, 2])


@pytest.mark.parametrize("float32", [False, True])
def test_meshio_reads_the_particle_file_of_every_size(tmp_path, float32):
    """meshio relabels the raw blocks' offsets as it re-encodes them; the file's block order keeps its lookups apart.

    With the blocks in the XML's order, files of 4, 28, 36 and 44 particles (float32 fields) could not be read.
    """
    rng = np.random.default_rng(3)
    bad = []
    for n in range(1, 61):
        p = Packing(rng.random((n, 2)) * 10, np.full(n, 0.5))
        path = write_particles_vtu(tmp_path / "p.vtu", p, float32=float32)
        try:
            m = meshio.read(path)
        except SystemExit:  # meshio's way of saying it cannot read a file
            bad.append(n)
            continue
        assert np.array_equal(m.point_data["id"], p.ids) and np.array_equal(m.points[:, :2], p.centres)
    assert bad == []
