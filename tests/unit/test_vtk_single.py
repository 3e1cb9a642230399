"""The report's ParaView files in single precision: the same fields, half the bytes."""

import meshio
import numpy as np

import grainpolar as gp
from grainpolar.boundary import PressureLoad, Support
from grainpolar.dem import solve_dem
from grainpolar.io.vtk import write_contacts_vtu, write_particles_vtu


def test_float32_fields_read_back_as_the_rounded_float64_ones(tmp_path):
    p = gp.generate.hexagonal_lattice(8, 6, 0.5)
    c = gp.detect_contacts(p, 0.01)
    res = solve_dem(p, c, gp.Springs(1000.0, 400.0, 100.0), [Support({"ux": 0.0, "uy": 0.0}, side="bottom")],
                    [PressureLoad("top", 5.0)])
    for write, name in ((write_particles_vtu, "particles"), (write_contacts_vtu, "contacts")):
        args = (p, {"dem": res}) if name == "particles" else (p, c, {"dem": res})
        full = write(tmp_path / f"{name}64.vtu", *args)
        half = write(tmp_path / f"{name}32.vtu", *args, float32=True)
        a, b = meshio.read(full), meshio.read(half)
        data_a = a.point_data if name == "particles" else {k: v[0] for k, v in a.cell_data.items()}
        data_b = b.point_data if name == "particles" else {k: v[0] for k, v in b.cell_data.items()}
        assert data_a.keys() == data_b.keys() and data_a
        for k in data_a:
            if data_a[k].dtype == np.float64:
                assert data_b[k].dtype == np.float32, k
                np.testing.assert_array_equal(data_b[k], data_a[k].astype(np.float32))
        np.testing.assert_array_equal(a.points, b.points)  # positions stay double
        assert half.stat().st_size < 0.75 * full.stat().st_size


def test_float32_fields_3d_and_the_contact_lines(tmp_path):
    """3D: every float field rounded from the float64 file's, the lines' ends the contacts' pairs (Int32)."""
    p = gp.generate.simple_cubic_lattice(4, 4, 3, 0.5)
    c = gp.detect_contacts(p, 0.01)
    res = solve_dem(p, c, gp.Springs(1000.0, 400.0, 100.0, 50.0),
                    [Support({"ux": 0.0, "uy": 0.0, "uz": 0.0}, side="bottom")], [PressureLoad("top", 5.0)])
    full = meshio.read(write_contacts_vtu(tmp_path / "c64.vtu", p, c, {"dem": res}))
    half_path = write_contacts_vtu(tmp_path / "c32.vtu", p, c, {"dem": res}, float32=True)
    half = meshio.read(half_path)
    assert set(full.cell_data) == set(half.cell_data) >= {"gap", "normal", "dem_force", "dem_moment"}
    for k, v in full.cell_data.items():
        np.testing.assert_array_equal(half.cell_data[k][0], v[0].astype(np.float32))
    np.testing.assert_array_equal(half.cell_data["dem_moment"][0], res.forces[:, 3:6].astype(np.float32))
    np.testing.assert_array_equal(half.cells[0].data, np.stack([c.i, c.j], axis=1))
    head = half_path.read_bytes()[:4000]
    assert b'type="Int32" Name="connectivity"' in head
    pts = meshio.read(write_particles_vtu(tmp_path / "p32.vtu", p, {"dem": res}, float32=True))
    np.testing.assert_array_equal(pts.point_data["dem_rotation"], res.movements[:, 3:6].astype(np.float32))
    np.testing.assert_array_equal(pts.point_data["dem_couple_stress"], res.stresses[:, 9:18].astype(np.float32))
