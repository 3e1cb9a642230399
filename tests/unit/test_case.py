"""Case files: schema, checks against the packing, runner, settlement, results writing."""

from __future__ import annotations

import atexit
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from grainpolar import case as case_mod
from grainpolar import results as results_mod
from grainpolar.boundary import PressureLoad, Support
from grainpolar.case import METHODS, Case, CaseWarning, case_from_dict, case_steps, load_case, run_case
from grainpolar.errors import CaseError, GrainpolarError, OutputError
from grainpolar.results import particle_columns, write_results

from casefiles import DATA, HEAD, write  # noqa: E402

PRESSURE = """
[[load]]
kind = "pressure"
side = "top"
from = 0.0
to = 1.33
value = 75.0
"""


def error_of(folder, text) -> str:
    with pytest.raises(CaseError) as info:
        load_case(write(folder, text))
    return str(info.value)


def validate_error(folder, text) -> str:
    case = load_case(write(folder, text))
    with pytest.raises(CaseError) as info:
        case.validate()
    return str(info.value)


# ================================================================ loading
def test_load_reference_case_resolves_paths_and_computes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths refer to the case file, not the cwd
    case = load_case(DATA / "case.toml")
    assert isinstance(case, Case)
    assert case.packing_file == (DATA / "packing.csv").absolute()
    assert case.output_dir == (DATA / "results").absolute()
    assert case.methods == ["dem"]
    assert case.spec.springs.kn == 1000.0 and case.spec.springs.gt == 100.0
    assert case.spec.mfem.elements == [2, 2] and case.spec.mfem.order == 3
    assert len(case.spec.support) == 3 and len(case.spec.load) == 1
    assert case._cache == {}  # nothing read yet


def test_objects_built_from_case(folder):
    case = load_case(write(folder, HEAD + PRESSURE))
    p = case.packing()
    assert p is case.packing()  # cached
    assert p.n == 159 and p.dim == 2
    np.testing.assert_allclose(p.extent, [0, 0, 5, 4.5])
    sup = case.supports()
    assert [type(s) for s in sup] == [Support, Support]
    assert sup[0].side == "bottom" and sup[0].values == {"ux": 0.0, "uy": 0.0}
    (ld,) = case.loads()
    assert isinstance(ld, PressureLoad) and (ld.start, ld.stop, ld.value) == (0.0, 1.33, 75.0)
    s = case.springs()
    assert (s.kn, s.ks, s.gt) == (1000.0, 400.0, 100.0)
    assert case.contacts(p).n == 292


def test_case_from_dict_defaults(folder):
    case = case_from_dict({"packing": {"file": "packing.csv"}, "springs": {"kn": 1.0, "ks": 0.5}}, base=folder)
    assert case.spec.springs.gt == 0.0
    assert case.spec.solve.methods == ["dem"] and case.spec.solve.solver == "auto"
    assert case.spec.packing.contact_tolerance == 0.01 and case.spec.packing.side_tolerance == 0.05
    assert case.output_dir == folder / "results"


@pytest.mark.parametrize(
    "text, words",
    [
        ("[packing\nfile = 1", ["line 1", "TOML syntax error"]),
        (HEAD + "\n[springs2]\nkn = 1\n", ["unknown key 'springs2'", "did you mean 'springs'"]),
        (HEAD.replace("ks = 400.0", "ks = 400.0\nkss = 1.0"), ["unknown key 'kss'", "[springs]", "did you mean 'ks'"]),
        (HEAD.replace("kn = 1000.0", 'kn = "1000"'), ["springs.kn", "expected a number", "string '1000'"]),
        (HEAD.replace("kn = 1000.0", "kn = true"), ["springs.kn", "expected a number", "boolean true"]),
        (HEAD.replace("kn = 1000.0", "kn = inf"), ["springs.kn", "finite"]),
        (HEAD.replace("kn = 1000.0", "kn = -1.0"), ["springs.kn", "> 0", "-1.0"]),
        (HEAD.replace("ks = 400.0", "ks = -1.0"), ["springs.ks", ">= 0"]),
        (HEAD.replace("kn = 1000.0\n", ""), ["springs.kn", "missing required key"]),
        (HEAD.replace('file = "packing.csv"\n', ""), ["packing.file", "missing required key"]),
        (HEAD.replace('file = "packing.csv"', 'file = "nothere.csv"'), ["packing.file", "file not found", "nothere.csv"]),
        (HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]", "box = [0.0, 0.0, 5.0]"), ["packing.box", "4 numbers", "found 3"]),
        (HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]", "box = [0.0, 0.0, -5.0, 4.5]"), ["packing.box", "upper corner"]),
        (HEAD.replace('side = "left"', 'side = "lefft"'), ["support[1].side", "unknown side 'lefft'", "did you mean 'left'"]),
        (HEAD.replace('side = "left"', 'side = "left"\nparticles = [1]'), ["support[1]", "exactly one of 'side' or 'particles'"]),
        (HEAD.replace("ux = 0.0\n", "", 1).replace("uy = 0.0\n", "", 1), ["support[0]", "at least one prescribed DOF"]),
        (HEAD.replace('side = "left"\nux = 0.0', 'side = "left"\nux = [0.0, 1.0]'), ["support[1].ux", "needs 'particles'"]),
        (HEAD + "[[support]]\nparticles = [1, 2, 3]\nuy = [0.0, 1.0]\n", ["support[2].uy", "3 (one per particle)", "found 2"]),
        (HEAD + "[[support]]\nparticles = [1, 2, 1]\nuy = 0.0\n", ["support[2].particles", "row 1 is listed twice"]),
        (HEAD + "[[support]]\nparticles = []\nuy = 0.0\n", ["support[2].particles", "at least one"]),
        (HEAD + "[[support]]\nparticles = [-1]\nuy = 0.0\n", ["support[2].particles[0]", ">= 0"]),
        (HEAD + "[[support]]\nparticles = [1]\nrotation = 0.0\n", ["unknown key 'rotation'", "support[2]", "not a DOF"]),
        (HEAD + '[[load]]\nside = "top"\nvalue = 1.0\n', ["load[0]", "'kind'", "'pressure' or 'force'"]),
        (HEAD + '[[load]]\nkind = "presure"\nside = "top"\nvalue = 1.0\n', ["load[0].kind", "did you mean 'pressure'"]),
        (HEAD + '[[load]]\nkind = "pressure"\nsid = "top"\nvalue = 1.0\n', ["unknown key 'sid'", "did you mean 'side'"]),
        (HEAD + '[[load]]\nkind = "pressure"\nside = "top"\nfrom = 2.0\nto = 1.0\nvalue = 1.0\n', ["load[0]", "from < to"]),
        (HEAD + '[[load]]\nkind = "force"\nparticles = [1, 2]\n', ["load[0]", "at least one component"]),
        (HEAD + '[[load]]\nkind = "force"\nparticles = [1, 2]\nfy = [1.0, "a"]\n', ["load[0].fy", "item 1"]),
        (HEAD + '[[load]]\nkind = "force"\nparticles = [1, 2]\nfx = 1.0\nfq = 2\n', ["unknown key 'fq'", "not a load component"]),
        (HEAD + '[solve]\nmethods = ["dme"]\n', ["solve.methods[0]", "unknown method 'dme'", "known methods: dem"]),
        (HEAD + '[solve]\nmethods = ["dem", "dem"]\n', ["solve.methods[1]", "twice"]),
        (HEAD + "[solve]\nmethods = []\n", ["solve.methods", "at least one method"]),
        (HEAD + '[solve]\nsolver = "mumps"\n', ["solve.solver", "expected one of", "cholmod"]),
        (HEAD + "[solve]\nrtol = 0.0\n", ["solve.rtol", "> 0"]),
        (HEAD + "[mfem]\nelements = [2, 0]\n", ["mfem.elements[1]", "> 0"]),
        (HEAD + "[mfem]\nelements = [2, 2.5]\n", ["mfem.elements[1]", "integer"]),
        (HEAD + "[mfem]\nelements = [2]\n", ["mfem.elements", "2 (2D) or 3 (3D)"]),
        (HEAD + "[mfem]\norder = 4\n", ["mfem.order", "1, 2 or 3", "4"]),
        (HEAD + '[mfem]\nkinematics = "linear"\n', ["mfem.kinematics", "affine"]),
        (HEAD + "[output]\ndir = 3\n", ["output.dir", "expected a string", "integer 3"]),
        (HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]\n", "") + "[packing.box]\n", ["packing.box", "expected an array", "a table"]),
    ],
)
def test_schema_errors(folder, text, words):
    msg = error_of(folder, text)
    assert "\n" not in msg
    assert "case.toml" in msg
    for w in words:
        assert w in msg, (w, msg)


def test_syntax_error_has_line_and_column(folder):
    text = HEAD + "\n[solve]\nrtol = = 1\n"
    with pytest.raises(CaseError) as info:
        load_case(write(folder, text))
    line = text.splitlines().index("rtol = = 1") + 1
    assert info.value.line == line and info.value.column == 8
    assert f"line {line}, column 8" in str(info.value)


def test_unreadable_case_files(folder):
    with pytest.raises(CaseError, match="case file not found"):
        load_case(folder / "missing.toml")
    with pytest.raises(CaseError, match="folder"):
        load_case(folder)
    p = folder / "bad.toml"
    p.write_bytes(b"[packing]\nfile = \"\xff\"\n")
    with pytest.raises(CaseError, match="UTF-8") as info:
        load_case(p)
    assert info.value.line == 2


@pytest.mark.parametrize(
    "extra, words",
    [
        ('[[load]]\nkind = "pressure"\nside = "front"\nvalue = 1.0\n', ["load[0].side", "'front'", "3D", "left, right, bottom, top"]),
        ("[[support]]\nparticles = [1]\nrz = 0.0\n", ["support[2].rz", "DOF 'rz'", "ux, uy, rot"]),
        ('[[load]]\nkind = "force"\nparticles = [1]\nfz = 1.0\n', ["load[0].fz", "fx, fy, m"]),
        ('[[load]]\nkind = "force"\nparticles = [1, 159]\nfy = 1.0\n', ["load[0].particles", "row 159 does not exist", "0..158"]),
        ('[[load]]\nkind = "pressure"\nside = "top"\nfrom = -1.0\nto = 1.0\nvalue = 1.0\n', ["load[0]", "outside side 'top'", "[0, 5]"]),
        ('[[load]]\nkind = "pressure"\nside = "top"\nfrom = 4.0\nto = 6.0\nvalue = 1.0\n', ["outside side 'top'"]),
        ('[[load]]\nkind = "pressure"\nside = "top"\nfrom = 4.0\nvalue = 1.0\nfrom2 = 0.0\n', ["load[0].from2", "3D"]),
        ("[[support]]\nparticles = [4]\nux = 1.0\n", ["support", "twice with different values"]),
        ("[mfem]\nelements = [2, 2, 2]\n", ["mfem.elements", "expected 2", "found 3"]),
    ],
)
def test_checks_against_the_packing(folder, extra, words):
    msg = validate_error(folder, HEAD + extra)
    for w in words:
        assert w in msg, (w, msg)


def test_springs_3d_only_constants_in_2d(folder):
    msg = validate_error(folder, HEAD.replace("gt = 100.0", "gt = 100.0\nkt = 5.0"))
    assert "springs.kt" in msg and "3D" in msg


def test_side_without_particles_and_empty_interval(folder):
    big = HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]", "box = [0.0, 0.0, 20.0, 20.0]")
    msg = validate_error(folder, big + '[[support]]\nside = "right"\nux = 0.0\n')
    assert "support[2].side" in msg and "no particle lies on side 'right'" in msg
    msg = validate_error(folder, big + '[[load]]\nkind = "pressure"\nside = "top"\nfrom = 10.0\nto = 15.0\nvalue = 1.0\n')
    assert "load[0]" in msg and "no particle lies under" in msg and "'top'" in msg


def test_zero_springs_warn(folder):
    case = load_case(write(folder, HEAD.replace("gt = 100.0", "gt = 0.0")))
    with pytest.warns(CaseWarning, match="gt = 0"):
        case.springs()


# ================================================================ running
@pytest.fixture(scope="module")
def reference_result():
    return run_case(load_case(DATA / "case.toml"))


def test_run_reference_case(reference_result):
    r = reference_result
    assert list(r.results) == ["dem"]
    res = r.results["dem"]
    assert res.residual < 1e-10
    assert res.movements.shape == (159, 3) and res.stresses.shape == (159, 6)
    assert set(r.seconds) >= {"read", "contacts", "dem"}


def test_settlement_force_rule(reference_result):
    """No pressure: the first force load's particle with the largest displacement along its force."""
    st = reference_result.settlements["dem"]
    U = reference_result.results["dem"].movements
    rows = [158, 119, 157, 122, 155]
    along = -U[rows, 1]  # the forces all point down
    assert st.rule == "force"
    assert st.row == rows[int(np.argmax(np.abs(along)))]
    assert st.value == pytest.approx(along.max())
    np.testing.assert_allclose(st.direction, [0.0, -1.0])
    assert reference_result.settlement("dem") == st.value


def _loaded_nearest(p, a, b, x0):
    """Independently: of the particles highest at some x in [a, b] (brute force), the centre nearest x0."""
    c, rad = p.centres, p.radii
    xs = np.linspace(a, b, 4001)
    dx = c[None, :, 0] - xs[:, None]
    cover = np.abs(dx) < rad
    top = np.where(cover, c[None, :, 1] + np.sqrt(np.maximum(rad**2 - dx**2, 0)), -np.inf)
    owners = np.unique(np.argmax(top, axis=1)[cover.any(axis=1)])
    return int(owners[np.argmin(np.abs(c[owners, 0] - x0))])


def test_settlement_pressure_rule(folder):
    first = PRESSURE.replace("from = 0.0", "from = 0.05")
    second = PRESSURE.replace("from = 0.0", "from = 3.0").replace("to = 1.33", "to = 4.0")
    case = load_case(write(folder, HEAD + first + second))
    r = run_case(case)
    p = case.packing()
    st = r.settlements["dem"]
    assert st.rule == "pressure"
    assert st.row == case.loads()[0].settlement_particle(p) == _loaded_nearest(p, 0.05, 1.33, 0.05)  # the FIRST pressure
    np.testing.assert_allclose(st.direction, [0.0, -1.0])
    assert st.value == pytest.approx(-r.results["dem"].movements[st.row, 1])
    assert st.value > 0  # pushed down: a positive (inward) settlement
    # the load-weighted settlement, written out: sum f.u / sum |f| over the first pressure's particles
    rows, f = case.loads()[0].forces(p)
    u = r.results["dem"].movements[rows, :2]
    assert st.weighted == pytest.approx(np.sum(f * u) / np.sum(np.abs(f[:, 1])), rel=1e-12)
    assert 0 < st.weighted
    from grainpolar.results import summary

    d = summary(r)["results"]["dem"]
    assert d["settlement_weighted"] == st.weighted and d["settlement_particle"] == st.row


def test_settlement_particle_at_uncovered_start(folder):
    """No particle covers x = 0 (the packing starts 3.6e-6 right of it): still the surface particle."""
    case = load_case(write(folder, HEAD + PRESSURE))
    assert case.loads()[0].settlement_particle(case.packing()) == 158


def test_settlement_none_for_moments_only(folder):
    case = load_case(write(folder, HEAD + '[[load]]\nkind = "force"\nparticles = [100]\nm = 1.0\n'))
    r = run_case(case)
    assert r.settlements["dem"].value is None and r.settlements["dem"].rule == "none"


def test_progress_and_method_registry(folder, monkeypatch):
    calls = []

    def fake(case, packing, contacts):
        return METHODS["dem"](case, packing, contacts)

    monkeypatch.setitem(METHODS, "fake", fake)
    case = load_case(write(folder, HEAD + PRESSURE + '[solve]\nmethods = ["dem", "fake"]\n'))
    r = run_case(case, progress=lambda label, k, n: calls.append((label, k, n)))
    assert list(r.results) == ["dem", "fake"]
    steps = [c for c in calls if ": " not in c[0]]  # the DEM's stages ("solve dem: assembly") come between
    assert steps == [(s, k, 4) for k, s in enumerate(case_steps(case))] + [("done", 4, 4)]
    assert [c[0] for c in steps[:4]] == ["read packing", "contacts", "solve dem", "solve fake"]
    np.testing.assert_array_equal(r.results["dem"].movements, r.results["fake"].movements)
    with pytest.raises(CaseError, match="unknown method 'nope'.*known methods: dem"):
        run_case(case, methods=["nope"])


def test_explicit_contact_list(folder):
    from grainpolar.contacts import detect_contacts

    case0 = load_case(write(folder, HEAD))
    c = detect_contacts(case0.packing(), 0.01)
    keep = np.arange(c.n) % 7 != 0
    lines = ["i,j"] + [f"{a},{b}" for a, b in zip(c.i[keep], c.j[keep])]
    (folder / "contacts.csv").write_text("\n".join(lines) + "\n")
    case = load_case(write(folder, HEAD.replace('file = "packing.csv"', 'file = "packing.csv"\ncontacts = "contacts.csv"')))
    got = case.contacts()
    assert got.n == int(keep.sum())
    np.testing.assert_array_equal(got.i, c.i[keep])


# ================================================================ results
def test_write_results_files(reference_result, tmp_path):
    out = write_results(reference_result, tmp_path / "out")
    assert sorted(p.name for p in out.iterdir()) == [".grainpolar-output", "case.toml", "dem_particles.csv", "summary.json"]
    s = json.loads((out / "summary.json").read_text())
    for key in ("n_particles", "n_contacts", "dim", "coordination", "solid_fraction", "case", "versions", "results"):
        assert key in s
    assert s["n_particles"] == 159 and s["n_contacts"] == 292 and s["dim"] == 2
    assert s["coordination"] == pytest.approx(2 * 292 / 159)
    assert s["case"] == str((DATA / "case.toml").absolute())
    d = s["results"]["dem"]
    for key in ("settlement", "dofs", "seconds", "residual", "energy", "solver", "removed_particles"):
        assert key in d
    assert d["settlement"] == pytest.approx(reference_result.settlement("dem"))
    assert d["removed_particles"] == 0 and d["solver"] == "cholmod"
    header = (out / "dem_particles.csv").read_text().splitlines()[0]
    assert header.split(",") == particle_columns(2)
    table = np.loadtxt(out / "dem_particles.csv", delimiter=",", skiprows=1)
    res = reference_result.results["dem"]
    np.testing.assert_array_equal(table[:, 4:7], res.movements)  # exact round trip
    np.testing.assert_array_equal(table[:, 7:], res.stresses)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary folders left


def test_particle_columns_3d():
    cols = particle_columns(3)
    assert cols[:11] == ["id", "x", "y", "z", "r", "ux", "uy", "uz", "rx", "ry", "rz"]
    assert len(cols) == 29 and cols[11] == "s11" and cols[-1] == "m33"


def test_existing_output_needs_force(reference_result, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    write_results(reference_result, out)  # an empty folder is fine
    (out / "mine.txt").write_text("keep")
    with pytest.raises(OutputError, match="not empty"):
        write_results(reference_result, out)
    assert (out / "mine.txt").exists()
    with pytest.raises(OutputError, match="grainpolar did not write.*mine.txt"):  # force never deletes a user's file
        write_results(reference_result, out, force=True)
    assert (out / "mine.txt").read_text() == "keep"
    (out / "mine.txt").unlink()
    write_results(reference_result, out, force=True)
    assert (out / "summary.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        write_results(reference_result, f, force=True)


def test_nan_results_refused(reference_result, tmp_path):
    import copy

    bad = copy.copy(reference_result)
    res = copy.copy(bad.results["dem"])
    res.stresses = res.stresses.copy()
    res.stresses[7, 2] = np.nan
    bad.results = {"dem": res}
    with pytest.raises(OutputError, match="'dem'.*'stresses'.*row 7"):
        write_results(bad, tmp_path / "out")
    assert list(tmp_path.iterdir()) == []
    res.stresses[7, 2] = 0.0
    res.energy = np.inf
    with pytest.raises(OutputError, match="'dem'.*'energy'"):
        write_results(bad, tmp_path / "out")


def test_interrupted_write_keeps_old_results(reference_result, tmp_path, monkeypatch):
    out = write_results(reference_result, tmp_path / "out")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = results_mod.write_particles_csv

    def half(path, packing, result):
        real(path, packing, result)
        Path(path).write_text("id,x\n0,")  # half-written
        raise KeyboardInterrupt

    monkeypatch.setattr(results_mod, "write_particles_csv", half)
    with pytest.raises(KeyboardInterrupt):
        write_results(reference_result, out, force=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


# ============================================================ fuzzing
_FUZZ_DIR = Path(tempfile.mkdtemp(prefix="grainpolar-fuzz-"))
atexit.register(shutil.rmtree, _FUZZ_DIR, True)
shutil.copy(DATA / "packing.csv", _FUZZ_DIR / "packing.csv")
_VALID = HEAD + PRESSURE + '[[load]]\nkind = "force"\nparticles = [1, 2]\nfy = [-1.0, -2.0]\n[solve]\nmethods = ["dem"]\n[mfem]\nelements = [2, 2]\norder = 3\n[output]\ndir = "results"\n'


def _check_loads_or_case_error(text: str) -> None:
    path = _FUZZ_DIR / "fuzz.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        case = load_case(path)
    except CaseError as exc:
        assert "\n" not in str(exc)  # one line
        return
    assert isinstance(case, Case)


try:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover - hypothesis is in the test extra
    st = None

if st is None:  # pragma: no cover

    @pytest.mark.skip(reason="needs hypothesis")
    def test_fuzz_load_case_loads_or_raises_case_error():
        pass

else:
    _KEYS = sorted(
        {k for m in case_mod._SECTIONS.values() for k in case_mod._keys(m)} | {"kind", "from", "to", "value", "x", "kn2"}
    )
    _SECTIONS = ["packing", "springs", "solve", "mfem", "output", "extra"]
    _ARRAYS = ["support", "load"]

    _scalars = st.one_of(
        st.integers(min_value=-(2**70), max_value=2**70),
        st.floats(allow_nan=True, allow_infinity=True),
        st.booleans(),
        st.text(max_size=12),
        st.sampled_from(["packing.csv", "pressure", "force", "top", "left", "front", "dem", "mfem", "affine", "error"]),
    )
    _values = st.one_of(_scalars, st.lists(_scalars, max_size=4), st.lists(st.integers(-3, 200), max_size=5))


    def _toml_value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(repr(v), repr(v))
        if isinstance(v, str):
            return json.dumps(v)
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"


    _tables = st.dictionaries(st.sampled_from(_KEYS), _values, max_size=6)


    @st.composite
    def _documents(draw):
        parts = []
        for name in draw(st.lists(st.sampled_from(_SECTIONS), unique=True, max_size=6)):
            parts.append(f"[{name}]")
            parts += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in draw(_tables).items()]
        for name in draw(st.lists(st.sampled_from(_ARRAYS), max_size=4)):
            parts.append(f"[[{name}]]")
            parts += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in draw(_tables).items()]
        return "\n".join(parts) + "\n"


    @st.composite
    def _mutations(draw):
        text = _VALID
        for _ in range(draw(st.integers(1, 3))):
            a = draw(st.integers(0, len(text)))
            b = draw(st.integers(a, min(len(text), a + 12)))
            new = draw(st.text(alphabet=st.sampled_from(list('[]{}=".,#\n 0123456789-+eExyzabc\'\\\t')), max_size=8))
            text = text[:a] + new + text[b:]
        return text


    @st.composite
    def _edits(draw):
        """Valid TOML: lines of the valid case dropped, duplicated as other keys, or given other values."""
        lines = _VALID.splitlines()
        for _ in range(draw(st.integers(1, 4))):
            k = draw(st.integers(0, len(lines) - 1))
            if "=" not in lines[k]:
                continue
            key = lines[k].split("=", 1)[0].strip()
            action = draw(st.sampled_from(["drop", "value", "rename"]))
            if action == "drop":
                lines[k] = ""
            elif action == "value":
                lines[k] = f"{key} = {_toml_value(draw(_values))}"
            else:
                lines[k] = f"{json.dumps(draw(st.sampled_from(_KEYS)))} = {lines[k].split('=', 1)[1]}"
        return "\n".join(lines) + "\n"


    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.one_of(_mutations(), _documents(), _edits(), st.text(max_size=60)))
    def test_fuzz_load_case_loads_or_raises_case_error(text):
        _check_loads_or_case_error(text)


def test_fuzzed_errors_are_grainpolar_errors():
    assert issubclass(CaseError, GrainpolarError)
    # the valid base document of the mutations does load
    _check_loads_or_case_error(_VALID)
    assert isinstance(load_case(_FUZZ_DIR / "fuzz.toml"), Case)


def test_results_print_a_short_summary_and_carry_their_settlement(folder):
    case = load_case(write(folder, HEAD + PRESSURE))
    r = run_case(case)
    res = r.results["dem"]
    assert res.settlement is r.settlements["dem"]
    text = repr(res)
    assert len(text) < 300 and f"settlement {res.settlement.value:.6g}" in text and "DOFs" in text
    assert len(repr(r)) < 300 and "dem: settlement" in repr(r)
