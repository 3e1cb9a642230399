"""Tests of grainpolar.io: formats, round trips, validation messages, overlap checks."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grainpolar import Packing
from grainpolar.errors import InputFileError, OutputError, ParameterError
from grainpolar.io import (
    OverlapWarning,
    check_overlaps,
    known_formats,
    read_contact_list,
    read_packing,
    register_format,
    write_contact_list,
    write_packing,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "yade_strip_small"
FUZZ = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _write(tmp_path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _err(path, **kw) -> InputFileError:
    with pytest.raises(InputFileError) as info:
        read_packing(path, **kw)
    return info.value


def _grid_packing(n: int, dim: int, seed: int = 0, ids=None, box=True) -> Packing:
    """n non-overlapping particles on a jittered grid of unit spacing."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n ** (1 / dim)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)[:n]
    c = grid + rng.uniform(-0.05, 0.05, (n, dim))
    r = rng.uniform(0.2, 0.4, n)
    b = np.concatenate([np.full(dim, -1.0), np.full(dim, side + 0.0)]) if box else None
    return Packing(c, r, b, ids)


# ================================================================= registry
def test_known_formats_and_extensions():
    f = known_formats()
    assert f["csv"] == (".csv",)
    assert set(f["yade"]) == {".txt", ".yade"}
    assert set(f["lammps"]) == {".dump", ".lammpstrj", ".lmp"}


def test_unknown_extension_names_known_formats(tmp_path):
    p = _write(tmp_path, "pack.xyz", "x,y,r\n0,0,1\n")
    e = _err(p)
    assert "pack.xyz" in str(e) and "csv" in str(e) and "lammps" in str(e) and "yade" in str(e)


def test_unknown_format_name_suggests(tmp_path):
    p = _write(tmp_path, "pack.csv", "x,y,r\n0,0,1\n")
    e = _err(p, format="cvs")
    assert "unknown format 'cvs'" in str(e) and "did you mean 'csv'" in str(e)


def test_unknown_format_on_write(tmp_path):
    with pytest.raises(InputFileError, match="known formats"):
        write_packing(tmp_path / "out.bin", _grid_packing(3, 2))


def test_write_to_missing_directory_is_output_error(tmp_path):
    with pytest.raises(OutputError, match="cannot write"):
        write_packing(tmp_path / "no" / "such" / "out.csv", _grid_packing(3, 2))


def test_csv_given_to_yade_reader_hints_at_csv(tmp_path):
    e = _err(_write(tmp_path, "p.txt", "x,y,z,r\n0,0,0,1\n"))
    assert e.line == 1 and "format='csv'" in str(e)


def test_explicit_format_overrides_suffix(tmp_path):
    p = _write(tmp_path, "pack.dat", "x,y,r\n0,0,0.5\n2,0,0.5\n")
    assert read_packing(p, format="CSV").n == 2


def test_register_custom_format(tmp_path):
    def reader(path, dim=None, box=None, overlap_threshold=0.05):
        return Packing(np.load(path), np.ones(2))

    def writer(path, packing):
        with open(path, "wb") as f:
            np.save(f, packing.centres)

    register_format("npy-test", ["npyt"], reader, writer)
    pk = Packing([[0.0, 0.0], [3.0, 0.0]], [1.0, 1.0])
    write_packing(tmp_path / "a.npyt", pk)
    assert np.array_equal(read_packing(tmp_path / "a.npyt").centres, pk.centres)


# =============================================================== round trips
FORMATS = ["csv", "yade", "lammps"]
SUFFIX = {"csv": ".csv", "yade": ".txt", "lammps": ".dump"}


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("dim", [2, 3])
def test_round_trip(tmp_path, fmt, dim):
    pk = _grid_packing(50, dim, seed=dim, ids=np.arange(100, 150))
    path = tmp_path / f"p{SUFFIX[fmt]}"
    write_packing(path, pk)
    back = read_packing(path, dim=dim)
    assert back.dim == dim
    assert np.array_equal(back.centres, pk.centres)
    assert np.array_equal(back.radii, pk.radii)
    assert np.array_equal(back.ids, pk.ids)
    if fmt == "lammps":
        assert np.array_equal(back.box, pk.box)


@st.composite
def packings(draw):
    dim = draw(st.sampled_from([2, 3]))
    n = draw(st.integers(1, 12))
    fl = st.floats(-0.1, 0.1, allow_nan=False, allow_subnormal=True)
    off = np.array(draw(st.lists(fl, min_size=n * dim, max_size=n * dim))).reshape(n, dim)
    grid = np.column_stack([np.arange(n)] + [np.zeros(n)] * (dim - 1)).astype(float)
    radii = np.array(draw(st.lists(st.floats(1e-6, 0.3), min_size=n, max_size=n)))
    ids = np.array(draw(st.lists(st.integers(-(2**40), 2**40), min_size=n, max_size=n, unique=True)))
    return Packing(grid + off, radii, None, ids)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pk=packings(), fmt=st.sampled_from(FORMATS))
def test_round_trip_property(tmp_path, pk, fmt):
    path = tmp_path / f"q{SUFFIX[fmt]}"
    write_packing(path, pk)
    back = read_packing(path, dim=pk.dim)
    order = np.argsort(pk.ids, kind="stable") if fmt == "lammps" else np.arange(pk.n)
    assert np.array_equal(back.centres, pk.centres[order])
    assert np.array_equal(back.radii, pk.radii[order])
    assert np.array_equal(back.ids, pk.ids[order])


def test_contact_list_round_trip(tmp_path):
    i, j = np.array([0, 2, 5]), np.array([1, 3, 4])
    write_contact_list(tmp_path / "c.csv", i, j)
    a, b = read_contact_list(tmp_path / "c.csv", 6)
    assert a.tolist() == [0, 2, 4] and b.tolist() == [1, 3, 5]
    assert a.dtype == np.int64


def test_csv_writer_header_and_precision(tmp_path):
    pk = Packing([[0.1, 1 / 3, 2.0]], [1e-7], None, [7])
    write_packing(tmp_path / "w.csv", pk)
    lines = (tmp_path / "w.csv").read_text().splitlines()
    assert lines[0] == "id,x,y,z,r"
    assert [float(v) for v in lines[1].split(",")] == [7, 0.1, 1 / 3, 2.0, 1e-7]


# ================================================= hand-written real formats
def test_csv_reference_data():
    pk = read_packing(DATA / "packing.csv", box=[0.0, 0.0, 5.0, 4.5])
    assert pk.n == 159 and pk.dim == 2
    assert pk.centres[0].tolist() == [2.473951827850, 0.844003792664]
    assert pk.radii[0] == 0.204621195135
    assert pk.ids.tolist() == list(range(159))


def test_csv_header_variants(tmp_path):
    text = "# comment line\n Radius , note , Y ,id, x\n0.5, a, 1.0, 10, 0.0\n\n0.25, b, 1.0, 11, 2.0\n"
    pk = read_packing(_write(tmp_path, "v.csv", text))
    assert pk.dim == 2
    assert pk.centres.tolist() == [[0.0, 1.0], [2.0, 1.0]]
    assert pk.radii.tolist() == [0.5, 0.25]
    assert pk.ids.tolist() == [10, 11]


def test_csv_3d_and_crlf(tmp_path):
    p = tmp_path / "c.csv"
    p.write_bytes(b"\xef\xbb\xbfx,y,z,r\r\n0,0,0,0.5\r\n1,1,1,0.5\r\n")
    pk = read_packing(p)
    assert pk.dim == 3 and pk.n == 2


def test_csv_dim2_drops_constant_z(tmp_path):
    pk = read_packing(_write(tmp_path, "z.csv", "x,y,z,r\n0,0,3,0.5\n2,0,3,0.5\n"), dim=2)
    assert pk.dim == 2 and pk.centres.tolist() == [[0, 0], [2, 0]]


YADE_TEXT = "#format x_y_z_r\n0.5\t0.5\t0.5\t0.5\n1.5\t0.5\t0.5\t0.5\n0.5\t1.5\t0.7\t0.4\n"

YADE_TEXTEXT = """#format x_y_z_r_matId
# sample from export.textExt(format='x_y_z_r_matId', comment='two disks')
0.2\t0.3\t0\t0.1\t0
0.5\t0.3\t0\t0.15\t1
0.9\t0.35\t0\t0.2\t1
"""

YADE_ATTRS = """#format x_y_z_r_attrs
# x y z r dstN dstV_x dstV_y dstV_z
1\t2\t3\t0.5\t3.74166\t1\t2\t3
4\t5\t6\t0.5\t8.77496\t4\t5\t6
"""

YADE_ID = """#format id_x_y_z_r_matId
7\t0\t0\t0\t1\t0
3\t5\t0\t0\t1\t0
"""


def test_yade_export_text_3d(tmp_path):
    pk = read_packing(_write(tmp_path, "s.txt", YADE_TEXT))
    assert pk.dim == 3 and pk.n == 3
    assert pk.centres[2].tolist() == [0.5, 1.5, 0.7]
    assert pk.radii.tolist() == [0.5, 0.5, 0.4]


def test_yade_textext_matid_2d(tmp_path):
    pk = read_packing(_write(tmp_path, "s.yade", YADE_TEXTEXT))
    assert pk.dim == 2 and pk.n == 3
    assert pk.centres.tolist() == [[0.2, 0.3], [0.5, 0.3], [0.9, 0.35]]
    assert pk.radii.tolist() == [0.1, 0.15, 0.2]
    assert read_packing(tmp_path / "s.yade", dim=3).dim == 3


def test_yade_attrs_and_id_formats(tmp_path):
    pk = read_packing(_write(tmp_path, "a.txt", YADE_ATTRS))
    assert pk.dim == 3 and pk.centres.tolist() == [[1, 2, 3], [4, 5, 6]]
    pk = read_packing(_write(tmp_path, "i.txt", YADE_ID))
    assert pk.ids.tolist() == [7, 3] and pk.radii.tolist() == [1, 1] and pk.dim == 2


def test_yade_without_format_line(tmp_path):
    pk = read_packing(_write(tmp_path, "n.txt", "0 0 0 0.5\n1 0 1 0.5\n"))
    assert pk.dim == 3 and pk.n == 2


def test_yade_unsupported_format(tmp_path):
    e = _err(_write(tmp_path, "j.txt", "#format jointedPM\n1 2 3\n"))
    assert "x_y_z_r" in str(e) and "line 1" in str(e)


LAMMPS_DUMP = """ITEM: TIMESTEP
0
ITEM: NUMBER OF ATOMS
3
ITEM: BOX BOUNDS pp pp ff
0.0 10.0
0.0 4.0
-1.0 1.0
ITEM: ATOMS id type xs ys zs radius vx
3 1 0.9 0.5 0.5 0.5 0.0
1 1 0.1 0.5 0.5 0.5 0.0
2 2 0.5 0.5 0.5 0.5 0.0
ITEM: TIMESTEP
1000
ITEM: UNITS
lj
ITEM: NUMBER OF ATOMS
3
ITEM: BOX BOUNDS pp pp ff
0.0 10.0
0.0 4.0
-1.0 1.0
ITEM: ATOMS id type xs ys zs diameter vx
3 1 0.8 0.5 0.75 1.0 0.1
1 1 0.2 0.25 0.25 0.5 0.0
2 2 0.5 0.5 0.5 1.2 0.0
"""


@pytest.mark.filterwarnings("ignore::grainpolar.io.lammps.PeriodicBoxWarning")  # pp bounds: tested apart
def test_lammps_last_snapshot_scaled(tmp_path):
    pk = read_packing(_write(tmp_path, "run.lammpstrj", LAMMPS_DUMP))
    assert pk.dim == 3
    assert pk.ids.tolist() == [1, 2, 3]
    assert np.allclose(pk.centres, [[2.0, 1.0, -0.5], [5.0, 2.0, 0.0], [8.0, 2.0, 0.5]])
    assert np.allclose(pk.radii, [0.25, 0.6, 0.5])
    assert pk.box.tolist() == [0, 0, -1, 10, 4, 1]


@pytest.mark.filterwarnings("ignore::grainpolar.io.lammps.PeriodicBoxWarning")  # pp bounds: tested apart
def test_lammps_2d(tmp_path):
    text = (
        "ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 4\n0 2\n-0.5 0.5\n"
        "ITEM: ATOMS id type x y z radius\n2 1 3 1 0 0.5\n1 1 1 1 0 0.5\n"
    )
    pk = read_packing(_write(tmp_path, "d.dump", text))
    assert pk.dim == 2 and pk.box.tolist() == [0, 0, 4, 2]
    assert pk.centres.tolist() == [[1, 1], [3, 1]]


def test_lammps_triclinic_rejected(tmp_path):
    text = (
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS xy xz yz pp pp pp\n"
        "0 10 1\n0 10 0\n0 10 0\nITEM: ATOMS id x y z radius\n1 1 1 1 0.5\n"
    )
    e = _err(_write(tmp_path, "t.dump", text))
    assert "triclinic" in str(e) and "line 5" in str(e)


def test_lammps_truncated(tmp_path):
    text = LAMMPS_DUMP.rsplit("\n", 2)[0] + "\n"
    e = _err(_write(tmp_path, "tr.dump", text))
    assert "expected 3 atoms" in str(e) and "found 2" in str(e) and "truncated" in str(e)


def test_lammps_missing_radius_column(tmp_path):
    text = LAMMPS_DUMP.replace("zs diameter vx", "zs diamter vx")
    e = _err(_write(tmp_path, "m.dump", text))
    assert "'radius' (or 'diameter')" in str(e) and "did you mean 'diameter'" in str(e) and "line 23" in str(e)


def test_lammps_not_a_dump(tmp_path):
    e = _err(_write(tmp_path, "x.dump", "hello\n"))
    assert "not a LAMMPS dump" in str(e)


def test_lammps_error_line_numbers_point_into_last_snapshot(tmp_path):
    text = LAMMPS_DUMP.replace("1 1 0.2 0.25 0.25 0.5 0.0", "1 1 0.2 0.25 0.25 -0.5 0.0")
    e = _err(_write(tmp_path, "neg.dump", text))
    assert e.line == 25 and "particle id 1" in str(e) and "radius -0.25" in str(e)


# ================================================================== errors
def test_missing_file(tmp_path):
    e = _err(tmp_path / "nope.csv")
    assert "file not found" in str(e) and "nope.csv" in str(e)


def test_directory(tmp_path):
    (tmp_path / "d.csv").mkdir()
    assert "directory" in str(_err(tmp_path / "d.csv"))


@pytest.mark.parametrize("name", ["e.csv", "e.txt", "e.dump"])
def test_empty_file(tmp_path, name):
    e = _err(_write(tmp_path, name, ""))
    assert "empty" in str(e)


def test_whitespace_only_file(tmp_path):
    assert "empty" in str(_err(_write(tmp_path, "w.csv", "  \n\n \n")))


def test_header_only(tmp_path):
    assert "no particle rows" in str(_err(_write(tmp_path, "h.csv", "x,y,r\n")))


def test_misspelt_column_suggests(tmp_path):
    e = _err(_write(tmp_path, "s.csv", "x,y,radious\n0,0,1\n"))
    assert "missing column 'r'" in str(e)
    assert "column 'radious' unknown; did you mean 'radius'?" in str(e)
    assert e.line == 1


def test_missing_x_column(tmp_path):
    e = _err(_write(tmp_path, "s.csv", "xx,y,r\n0,0,1\n"))
    assert "missing column 'x'" in str(e) and "did you mean 'x'" in str(e)


def test_no_header(tmp_path):
    e = _err(_write(tmp_path, "n.csv", "0,0,1\n1,1,1\n"))
    assert "header" in str(e) and e.line == 1


def test_duplicate_column(tmp_path):
    e = _err(_write(tmp_path, "d.csv", "x,y,r,radius\n0,0,1,1\n"))
    assert "given twice" in str(e)


def test_non_numeric_value(tmp_path):
    e = _err(_write(tmp_path, "n.csv", "x,y,r\n0,0,1\n# note\n3,abc,1\n"))
    assert e.line == 4 and "column 'y'" in str(e) and "'abc'" in str(e) and "expected a number" in str(e)


def test_too_few_fields(tmp_path):
    e = _err(_write(tmp_path, "f.csv", "x,y,r\n0,0,1\n3,4\n"))
    assert e.line == 3 and "expected at least 3 fields" in str(e) and "found 2" in str(e)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
def test_nan_or_infinite(tmp_path, value):
    e = _err(_write(tmp_path, "n.csv", f"x,y,r\n0,0,1\n5,{value},1\n"))
    assert e.line == 3 and "column 'y'" in str(e) and "finite" in str(e)


@pytest.mark.parametrize("radius", ["0", "-0.5"])
def test_zero_or_negative_radius(tmp_path, radius):
    e = _err(_write(tmp_path, "r.csv", f"id,x,y,radius\n4,0,0,1\n9,5,0,{radius}\n"))
    assert e.line == 3 and "particle id 9" in str(e) and "> 0" in str(e) and "'radius'" in str(e)


def test_error_line_skips_comments_and_blank_lines(tmp_path):
    e = _err(_write(tmp_path, "r.csv", "# made by hand\nx,y,r\n# c\n\n0,0,1\n\n5,0,-1\n"))
    assert e.line == 7 and "particle id 1" in str(e)


def test_duplicated_particles(tmp_path):
    e = _err(_write(tmp_path, "d.csv", "id,x,y,r\n1,0,0,1\n2,5,0,1\n3,0,0,1\n"))
    assert "duplicated particle" in str(e) and "ids 1 and 3" in str(e) and "lines 2 and 4" in str(e)


def test_duplicated_ids(tmp_path):
    e = _err(_write(tmp_path, "d.csv", "id,x,y,r\n1,0,0,1\n1,5,0,1\n"))
    assert "id 1 is used twice" in str(e) and e.line == 3


def test_non_integer_id(tmp_path):
    e = _err(_write(tmp_path, "d.csv", "id,x,y,r\n1.5,0,0,1\n"))
    assert "integer id" in str(e) and e.line == 2


def test_outside_box(tmp_path):
    p = _write(tmp_path, "b.csv", "x,y,r\n1,1,0.5\n7,1,0.5\n3,9,0.5\n8,8,0.5\n")
    e = _err(p, box=[0, 0, 5, 5])
    assert "3 particle centre(s) outside the box" in str(e) and "particle id 1" in str(e) and e.line == 3


def test_box_of_wrong_dimension(tmp_path):
    e = _err(_write(tmp_path, "b.csv", "x,y,r\n1,1,0.5\n"), box=[0, 0, 0, 5, 5, 5])
    assert "2D packing" in str(e) and "4 values" in str(e)


def test_lammps_atom_outside_its_box(tmp_path):
    text = LAMMPS_DUMP.replace("3 1 0.8 0.5 0.75 1.0 0.1", "3 1 1.8 0.5 0.75 1.0 0.1")
    e = _err(_write(tmp_path, "o.dump", text))
    assert "outside the box" in str(e) and "particle id 3" in str(e) and e.line == 24


def test_3d_file_read_as_2d(tmp_path):
    e = _err(_write(tmp_path, "t.csv", "x,y,z,r\n0,0,0,1\n5,0,0,1\n9,0,2,1\n"), dim=2)
    assert "dim=2" in str(e) and "z varies" in str(e) and e.line == 4
    e = _err(_write(tmp_path, "t.txt", YADE_TEXT), dim=2)
    assert "dim=2" in str(e) and e.line == 4


def test_2d_file_read_as_3d(tmp_path):
    e = _err(_write(tmp_path, "t.csv", "x,y,r\n0,0,1\n"), dim=3)
    assert "dim=3" in str(e) and "no z" in str(e)


def test_bad_dim_argument(tmp_path):
    with pytest.raises(ParameterError):
        read_packing(_write(tmp_path, "t.csv", "x,y,r\n0,0,1\n"), dim=4)


def test_not_utf8(tmp_path):
    p = tmp_path / "b.csv"
    p.write_bytes(b"x,y,r\n0,0,1\n\xff\xfe,1,1\n")
    e = _err(p)
    assert "UTF-8" in str(e) and e.line == 3


# ============================================================ contact lists
def test_contacts_merged_and_normalised(tmp_path):
    p = _write(tmp_path, "c.csv", " I , j ,kn\n3,1,5\n1,3,5\n\n0,2,1\n2,0,1\n")
    i, j = read_contact_list(p, 4)
    assert i.tolist() == [0, 1] and j.tolist() == [2, 3]


def test_contacts_header_only(tmp_path):
    i, j = read_contact_list(_write(tmp_path, "c.csv", "i,j\n"), 4)
    assert i.size == 0 and j.size == 0


@pytest.mark.parametrize("row, words", [("0,4", ["particle 4", "0..3"]), ("-1,2", ["particle -1", "does not exist"])])
def test_contacts_out_of_range(tmp_path, row, words):
    p = _write(tmp_path, "c.csv", f"i,j\n0,1\n{row}\n")
    with pytest.raises(InputFileError) as info:
        read_contact_list(p, 4)
    assert info.value.line == 3 and all(w in str(info.value) for w in words)


def test_contacts_self(tmp_path):
    with pytest.raises(InputFileError) as info:
        read_contact_list(_write(tmp_path, "c.csv", "i,j\n0,1\n2,2\n"), 4)
    assert info.value.line == 3 and "itself" in str(info.value)


def test_contacts_bad_values(tmp_path):
    with pytest.raises(InputFileError, match=r"line 2.*integer"):
        read_contact_list(_write(tmp_path, "c.csv", "i,j\n0.5,1\n"), 4)
    with pytest.raises(InputFileError, match=r"line 3.*'j'.*expected a number"):
        read_contact_list(_write(tmp_path, "d.csv", "i,j\n0,1\n0,x\n"), 4)


def test_contacts_missing_column(tmp_path):
    with pytest.raises(InputFileError, match="missing column 'j'"):
        read_contact_list(_write(tmp_path, "c.csv", "i,k\n0,1\n"), 4)


def test_contacts_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        read_contact_list(tmp_path / "none.csv", 4)


# ================================================================= overlaps
def test_overlap_warning_on_read(tmp_path):
    p = _write(tmp_path, "o.csv", "id,x,y,r\n10,0,0,1\n20,1.8,0,1\n30,10,0,1\n")
    with pytest.warns(OverlapWarning, match=r"id 10 and id 20.*10\.0% of the smaller diameter"):
        pk = read_packing(p)
    assert pk.n == 3


def test_small_overlap_no_warning(tmp_path):
    p = _write(tmp_path, "o.csv", "x,y,r\n0,0,1\n1.95,0,1\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_packing(p)
        worst, i, j = check_overlaps(read_packing(p, overlap_threshold=1.0))
    assert worst == pytest.approx(0.025) and (i, j) == (0, 1)


def test_check_overlaps_no_contact():
    assert check_overlaps(_grid_packing(30, 3)) == (0.0, -1, -1)


def test_check_overlaps_matches_brute_force():
    rng = np.random.default_rng(3)
    c, r = rng.uniform(0, 10, (300, 2)), rng.uniform(0.1, 0.5, 300)
    pk = Packing(c, r)
    with pytest.warns(OverlapWarning):
        worst, i, j = check_overlaps(pk)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    rel = (r[:, None] + r[None] - d) / (2 * np.minimum(r[:, None], r[None]))
    np.fill_diagonal(rel, -np.inf)
    assert worst == pytest.approx(rel.max())
    assert rel[i, j] == pytest.approx(rel.max()) and i < j


# =============================================================== fuzzing
JUNK = st.one_of(
    st.sampled_from(["", " ", "nan", "inf", "-0", "x", "1,2", '"3"', "#", "1_0", "\x00", "é", "1e999", "0x10"]),
    st.text(max_size=6),
)
NUMBER = st.one_of(
    st.integers(-3, 30).map(str), st.floats(-50, 50).map(repr), st.floats(0.01, 2).map(lambda v: f"{v:.3g}")
)
CELLS = st.one_of(NUMBER, NUMBER, NUMBER, JUNK)
HEADERS = st.sampled_from(
    [["x", "y", "r"], ["x", "y", "z", "r"], ["id", "x", "y", "radius"], [" R ", "note", "Y", "X"]]
)
NAMES = st.one_of(st.sampled_from(["x", "y", "z", "r", "radius", "id", " X ", "radious", "", "q"]), st.text(max_size=5))


@st.composite
def csv_texts(draw):
    """Mostly well-formed headers with rows of random, often numeric, cells; sometimes garbage."""
    names = draw(st.one_of(HEADERS, HEADERS.flatmap(st.permutations), st.lists(NAMES, max_size=6)))
    width = st.integers(max(0, len(names) - 1), len(names) + 1)
    rows = draw(st.lists(width.flatmap(lambda w: st.lists(CELLS, min_size=w, max_size=w)), max_size=8))
    sep = draw(st.sampled_from(["\n", "\r\n", "\n\n", "\n# c\n"]))
    return sep.join([",".join(names)] + [",".join(row) for row in rows])


def _read_or_input_error(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OverlapWarning)
        try:
            pk = read_packing(path, **kw)
        except InputFileError:
            return None
    assert isinstance(pk, Packing)
    return pk


@FUZZ
@given(text=csv_texts(), dim=st.sampled_from([None, 2, 3]))
def test_fuzz_csv_text(tmp_path, text, dim):
    p = tmp_path / "fuzz.csv"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    _read_or_input_error(p, dim=dim)


@FUZZ
@given(data=st.binary(max_size=200), prefix=st.sampled_from([b"", b"x,y,r\n", b"id,x,y,z,r\n"]))
def test_fuzz_csv_bytes(tmp_path, data, prefix):
    p = tmp_path / "fuzz.csv"
    p.write_bytes(prefix + data)
    _read_or_input_error(p)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=120), fmt=st.sampled_from(["yade", "lammps"]))
def test_fuzz_other_formats(tmp_path, data, fmt):
    head = b"#format x_y_z_r\n" if fmt == "yade" else LAMMPS_DUMP.encode()[:-60]
    p = tmp_path / "fuzz.any"
    p.write_bytes(head + data)
    _read_or_input_error(p, format=fmt)


def test_lammps_periodic_box_warns_that_sides_are_walls(tmp_path):
    """'pp' bounds are periodic in LAMMPS; read as walls they must not pass silently (2D: z ignored)."""
    from grainpolar.io.lammps import PeriodicBoxWarning

    head = "ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS {}\n0 4\n0 2\n-0.5 0.5\n"
    atoms = "ITEM: ATOMS id x y z radius\n1 1.0 1.0 0.0 0.5\n2 2.0 1.0 0.0 0.5\n"
    f = tmp_path / "a.dump"
    f.write_text(head.format("pp ff pp") + atoms)
    with pytest.warns(PeriodicBoxWarning, match=r"a.dump, line 5: the box is periodic along x \(BOX BOUNDS 'pp'\)"):
        read_packing(f)
    f.write_text(head.format("ff ff pp") + atoms)  # periodic in z only: nothing to say for disks
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_packing(f).dim == 2
