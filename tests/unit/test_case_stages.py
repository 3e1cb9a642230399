"""Nonlinear cases in case files: [contact], [[stage]] (loads, supports, footing), their runner and outputs."""

from __future__ import annotations

import csv
import json
import re
import warnings
from dataclasses import replace

import numpy as np
import pytest

from grainpolar.case import load_case, run_case
from grainpolar.cli import main
from grainpolar.errors import CaseError
from grainpolar.generate import hexagonal_lattice
from grainpolar.io import write_packing
from grainpolar.stepping import GravityLoad, RigidFooting

from casefiles import write  # noqa: E402

HEAD = """\
[packing]
file = "hex.csv"

[springs]
kn = 1000.0
ks = 400.0
gt = 100.0

[[support]]
side = "bottom"
ux = 0.0
uy = 0.0
"""

WALLS = """
[[support]]
side = "left"
ux = 0.0

[[support]]
side = "right"
ux = 0.0
"""

STRIP = """
[[load]]
kind = "pressure"
side = "top"
from = 1.0
to = 4.0
value = 5.0
"""

FOOTING = """
[contact]
friction = 0.3

[solve]
rtol = 1e-9

[[stage]]
name = "gravity"
steps = 2
law = "linear"
[[stage.load]]
kind = "gravity"
density = 1.0
g = 10.0

[[stage]]
name = "footing"
steps = 4
[stage.footing]
settlement = 0.02
from = 0.0
to = 2.5
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A folder with a 6 x 5 hexagonal lattice of unit disks (30 particles)."""
    d = tmp_path_factory.mktemp("stages")
    write_packing(d / "hex.csv", hexagonal_lattice(6, 5, 0.5))
    return d


def error_of(folder, text) -> str:
    with pytest.raises(CaseError) as info:
        load_case(write(folder, text))
    return str(info.value)


# ------------------------------------------------------------------ schema
def test_stages_parse_into_stepping_objects(folder):
    case = load_case(write(folder, HEAD + WALLS + FOOTING + """
[[stage]]
name = "unload"
steps = 3
factor = 0.5
max_cuts = 2
release = 2
[[stage.support]]
side = "bottom"
ux = 0.0
uy = 0.0
[stage.footing]
settlement = -0.01
side = "top"
from = 0.0
to = 2.5
rough = false
"""))
    assert case.nonlinear and case.stepping_rtol == 1e-9
    law = case.contact_law()
    assert law.friction == 0.3 and law.tension and np.isinf(law.rolling)
    st = case.stages()
    assert [s.name for s in st] == ["gravity", "footing", "unload"]
    assert [s.steps for s in st] == [2, 4, 3] and st[0].law == "linear" and st[1].law is None
    assert st[0].loads == (GravityLoad(1.0, 10.0, axis=1),) and st[0].footing is None
    assert len(st[0].supports) == 3 and len(st[2].supports) == 1  # the case's supports unless a stage names its own
    f = st[1].footing
    assert isinstance(f, RigidFooting) and f.settlement == 0.02 and f.rough and (f.start, f.stop) == (0.0, 2.5)
    assert st[2].footing.rough is False and st[2].factor == 0.5 and st[2].max_cuts == 2 and st[2].release == 2
    assert f.rows(case.packing()).size == 3  # the top row's disks under [0, 2.5]


def test_loads_without_stages_make_one_stage_of_solve_steps(folder):
    case = load_case(write(folder, HEAD + STRIP + "\n[contact]\ntension = false\n\n[solve]\nsteps = 7\n"))
    assert case.nonlinear and case.stepping_rtol == 1e-8 and case.contact_law().tension is False
    (stage,) = case.stages()
    assert stage.steps == 7 and len(stage.loads) == 1 and len(stage.supports) == 1
    assert not load_case(write(folder, HEAD + STRIP)).nonlinear  # today's cases are unchanged


@pytest.mark.parametrize("extra, expected", [
    ("[[stage]]\nsteps = 2\nfactr = 1.0\n",
     "unknown key 'factr' in stage[0]; did you mean 'factor'?"),
    ("[[stage]]\n[[stage]]\n[stage.footing]\nsettlement = \"a\"\n",
     "stage[1].footing.settlement: expected a number, found the string 'a'"),
    ("[[stage]]\n[stage.footing]\nside = \"top\"\n",
     "stage[0].footing.settlement: missing required key; expected the footing's settlement"),
    ("[[stage]]\n[stage.footing]\nsettlement = 0.1\nside = \"tpo\"\n",
     "stage[0].footing.side: unknown side 'tpo'; expected one of left, right, bottom, top, back, front; did you mean 'top'?"),
    ("[[stage]]\nsteps = 0\n", "stage[0].steps: expected a value >= 1, found the integer 0"),
    ("[[stage]]\nlaw = \"linar\"\n", "stage[0].law: expected one of 'contact' or 'linear', found the string 'linar'; "
                                     "did you mean 'linear'?"),
    ("[[stage]]\n[[stage.load]]\nkind = \"gravty\"\ndensity = 1.0\n",
     "stage[0].load[0].kind: expected 'pressure', 'force' or 'gravity', found the string 'gravty'; did you mean 'gravity'?"),
    ("[[stage]]\n[[stage.load]]\nkind = \"gravity\"\ndensity = -1.0\n",
     "stage[0].load[0].density: expected a value >= 0.0, found the number -1.0"),
    ("[[stage]]\n[[stage.support]]\nside = \"bottom\"\nuz2 = 0.0\n",
     "unknown key 'uz2' in stage[0].support[0] (not a DOF"),
    ("[[load]]\nkind = \"gravity\"\ndensity = 1.0\n",
     "load[0].kind: a 'gravity' load goes in a stage ([[stage.load]]); a [[load]] is 'pressure' or 'force'"),
    ("[contact]\nfrictoin = 0.5\n", "unknown key 'frictoin' in [contact]; did you mean 'friction'?"),
    ("[contact]\nfriction = -0.5\n", "contact.friction: expected a value >= 0.0, found the number -0.5"),
    ("[contact]\ntension = 1\n", "contact.tension: expected true or false, found the integer 1"),
    ("[contact]\n[solve]\nnewton = \"quasi\"\n", "solve.newton: expected one of 'full' or 'modified'"),
    ("[[stage]]\n" + STRIP, "load: a case with [[stage]] tables takes its loads inside the stages ([[stage.load]])"),
    ("[output]\nevery = 0\n", "output.every: expected a value >= 1, found the integer 0"),
    ("[solve]\nmax_iter = 5\n", "solve.max_iter: only for a nonlinear case (one with [contact] or [[stage]] tables)"),
    ("[solve]\nmax_detached = 0.1\n", "solve.max_detached: only for a nonlinear case"),
    ("[contact]\n[solve]\nmax_detached = 2\n", "solve.max_detached: expected a value <= 1.0, found the integer 2"),
    ("[output]\nevery = 2\n", "output.every: only for a nonlinear case"),
    ("[solve]\ngeometry = \"updated\"\n", "solve.geometry: only for a nonlinear case"),
    ("[contact]\n[solve]\ngeometry = \"large\"\n", "solve.geometry: expected one of 'small' or 'updated'"),
    ("[contact]\n[solve]\ngeometry = \"updated\"\nmethods = [\"dem\", \"mfem\"]\n",
     "solve.geometry: 'updated' is for the DEM only (method 'dem'); methods also lists 'mfem'"),
    ("[solve]\nstabilize = 1e-4\n", "solve.stabilize: only for a nonlinear case"),
    ("[contact]\n[solve]\nstabilize = -1e-4\n", "solve.stabilize: expected a value >= 0.0, found the number -0.0001"),
    ("[contact]\n[solve]\nstabilize = 1e-4\nmethods = [\"dem\", \"mfem\"]\n",
     "solve.stabilize: the viscous stabilization is for the DEM only (method 'dem'); methods also lists 'mfem'"),
    ("[contact]\n[solve]\nstabilize = 1e-4\niteration = \"newton\"\n",
     "solve.stabilize: the viscous stabilization needs iteration = \"merit\", found 'newton'"),
    ("[solve]\nsteps = 4\n[[stage]]\n", "solve.steps: a case with [[stage]] tables takes the steps of each stage"),
])
def test_error_messages_name_the_key(folder, extra, expected):
    msg = error_of(folder, HEAD + extra)
    assert expected in msg and "\n" not in msg


@pytest.mark.parametrize("extra, expected", [
    ("[[stage]]\n[[stage.load]]\nkind = \"gravity\"\ndensity = 1.0\naxis = \"z\"\n",
     "stage[0].load[0].axis: axis 'z' needs a 3D packing; the packing is 2D"),
    ("[[stage]]\n[stage.footing]\nsettlement = 0.1\nfrom = 50.0\nto = 60.0\n",
     "stage[0].footing: interval [50.0, 60.0] (from, to) along x is outside side 'top'"),
    ("[[stage]]\n[stage.footing]\nsettlement = 0.1\nparticles = [99]\n",
     "stage[0].footing.particles: particle row 99 does not exist"),
    ("[[stage]]\n[[stage.support]]\nside = \"back\"\nux = 0.0\n",
     "stage[0].support[0].side: side 'back' needs a 3D packing"),
    ("[contact]\ntwisting = 0.1\n", "contact.twisting: only for 3D packings"),
])
def test_checks_against_the_packing_name_the_key(folder, extra, expected):
    case = load_case(write(folder, HEAD + extra))
    with pytest.raises(CaseError) as info:
        case.validate()
    assert expected in str(info.value)


# ------------------------------------------------------------------ runner
def test_linear_law_stepped_case_equals_the_linear_run(folder):
    linear = run_case(load_case(write(folder, HEAD + STRIP, "linear.toml")))
    stepped = run_case(load_case(write(folder, HEAD + STRIP + "\n[contact]\n\n[solve]\nsteps = 3\nrtol = 1e-13\n",
                                       "stepped.toml")))
    a, b = linear.results["dem"], stepped.results["dem"]
    assert b.steps.stopped is None and len(b.steps.table) == 3
    for name in ("movements", "forces", "stresses", "out_of_balance"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.abs(x - y).max() <= 1e-9 * np.abs(x).max(), name
    assert b.energy == pytest.approx(a.energy, rel=1e-9)
    sa, sb = linear.settlements["dem"], stepped.settlements["dem"]
    assert (sb.rule, sb.row) == (sa.rule, sa.row) and sb.value == pytest.approx(sa.value, rel=1e-9)
    # the last row of the steps: the full load, its work stored
    last = b.steps.table.rows[-1]
    assert last["load_factor"] == 1.0 and last["work"] == pytest.approx(a.energy, rel=1e-8)


@pytest.mark.parametrize("key, viscous", [('geometry = "updated"', False), ("stabilize = 1e-3", True)])
def test_solve_keys_reach_the_dem(folder, key, viscous):
    """``[solve] geometry = "updated"`` and ``stabilize``: the footing's loads move by them, a little, and only
    the stabilized steps carry a viscous force (their table says how much)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = run_case(load_case(write(folder, HEAD + WALLS + FOOTING, "plain.toml"))).results["dem"]
        text = HEAD + WALLS + FOOTING.replace("rtol = 1e-9\n", f"rtol = 1e-9\n{key}\n")
        other = run_case(load_case(write(folder, text, "other.toml"))).results["dem"]
    a, b = plain.steps.table, other.steps.table
    assert other.steps.stopped is None and len(a) == len(b)
    assert not np.array_equal(a["load"], b["load"]) and np.allclose(a["load"], b["load"], rtol=0.05)
    assert not a["viscous_force"].any()
    assert (b["viscous_force"].max() > 0 and b["viscous_dissipation"][-1] > 0) == viscous


def test_mfem_runs_a_nonlinear_case_on_the_dem_path(folder):
    """methods = dem, mfem, mfem-no-rotation on one case: each its own steps table on the same stages;
    with the law linear (infinite friction, tension) MFEM's stepped path is its linear solution."""
    text = HEAD + STRIP + "\n[contact]\n\n[mfem]\nelements = [2, 2]\n\n[solve]\nsteps = 2\nrtol = 1e-12\n"
    case = load_case(write(folder, text, "mfem_stepped.toml"))
    stepped = run_case(case, methods=["dem", "mfem", "mfem-no-rotation"])
    linear = run_case(load_case(write(folder, HEAD + STRIP + "\n[mfem]\nelements = [2, 2]\n", "mfem_linear.toml")),
                      methods=["mfem", "mfem-no-rotation"])
    for m in ("mfem", "mfem-no-rotation"):
        res = stepped.results[m]
        assert len(res.steps.table) == 2 and res.steps.stopped is None
        x = linear.results[m].movements
        assert np.abs(res.movements - x).max() <= 1e-9 * np.abs(x).max(), m
    assert not np.allclose(stepped.results["mfem"].movements, stepped.results["dem"].movements)


def test_mfem_fit_top_meshes_the_deposit_to_its_surface(tmp_path):
    """[mfem] fit = "top": the mesh's top side is the deposit's surface; a box mesh's top elements are nearly empty."""
    from grainpolar.generate import deposited_disks
    from grainpolar.mfem.locate import locate
    from grainpolar.mfem.methods import case_mesh

    p = deposited_disks(400, 24.0, seed=2)
    write_packing(tmp_path / "dep.csv", p)
    head = HEAD.replace("hex.csv", "dep.csv")
    box = case_mesh(load_case(write(tmp_path, head + "\n[mfem]\nelements = [8, 6]\norder = 1\n", "box.toml")), p)
    fit = case_mesh(load_case(write(tmp_path, head + "\n[mfem]\nelements = [8, 6]\norder = 1\nfit = \"top\"\n",
                                    "fit.toml")), p)
    counts = [np.bincount(locate(m, p.centres)[0], minlength=m.num_cells) for m in (box, fit)]
    assert counts[1].min() > 2 * counts[0].min()  # the box mesh's top elements hold few particles
    assert np.ptp(fit.nodes[fit.side_nodes("top"), 1]) > 0.1
    with pytest.raises(CaseError, match="mfem.fit: surface mesh: no particle centre within"):
        case_mesh(load_case(write(tmp_path, head + "\n[mfem]\nelements = [400, 2]\nfit = \"top\"\n", "bad.toml")), p)


@pytest.fixture(scope="module")
def footing_run(folder):
    """grainpolar run on the hexagonal lattice: gravity (linear) then a rough footing with friction 0.3."""
    case = write(folder, HEAD + WALLS + FOOTING + '\n[output]\ndir = "out"\nsteps = [1, 3]\nevery = 5\n', "footing.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["run", str(case), "--no-report", "--force", "-q"])
    assert code == 0
    return folder / "out"


def test_cli_writes_the_steps_csv_with_the_issue_columns(footing_run):
    with open(footing_run / "dem_steps.csv") as fh:
        rows = list(csv.DictReader(fh))
    for col in ("step", "stage", "load_factor", "settlement", "load", "iterations", "residual", "sliding", "open",
                "rolling", "work", "stored_energy", "dissipated_energy"):
        assert col in rows[0], col
    assert [int(r["step"]) for r in rows] == list(range(1, len(rows) + 1))
    foot = [r for r in rows if r["stage"] == "1"]
    assert len(foot) == 4 and float(foot[-1]["settlement"]) == pytest.approx(0.02)
    assert all(float(r["load"]) > 0 for r in foot) and max(int(r["sliding"]) for r in rows) > 0
    for r in rows:  # the energy balance, row by row
        w, e, dis = float(r["work"]), float(r["stored_energy"]), float(r["dissipated_energy"])
        assert w == pytest.approx(e + dis, rel=1e-6)
    s = json.loads((footing_run / "summary.json").read_text())
    info = s["results"]["dem"]["stepping"]
    assert info["stopped"] is None and info["steps"] == len(rows) and info["curve"] == "footing"
    assert info["peak_load"] == pytest.approx(max(float(r["load"]) for r in foot))
    assert info["settlement_at_peak"] == pytest.approx(0.02) and info["stages"] == ["gravity", "footing"]
    assert s["results"]["dem"]["settlement_rule"] == "footing" and s["contact"]["friction"] == 0.3


def test_cli_writes_the_final_contacts_with_their_states(footing_run):
    with open(footing_run / "dem_contacts.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["id_i", "id_j", "fx", "fy", "m", "fn", "fs", "open", "sliding", "rolling", "twisting",
                             "watched", "state", "state_at_peak"]
    assert {r["watched"] for r in rows} == {"0"}  # no [contact] reach: every row is a contact of the packing
    steps = list(csv.DictReader(open(footing_run / "dem_steps.csv")))
    foot = [r for r in steps if r["stage"] == "1"]
    at_peak = max(foot, key=lambda r: float(r["load"]))  # the table counts the sliding contacts of every step
    assert sum(r["state_at_peak"] == "slip" for r in rows) == int(at_peak["sliding"])
    assert sum(r["state"] == "slip" for r in rows) == int(steps[-1]["sliding"]) > 0
    assert {r["state"] for r in rows} <= {"stick", "slip", "open", "rolling"}
    for r in rows:  # Coulomb: |f_s| <= mu max(-f_n, 0), on the cone when sliding
        cap = 0.3 * max(-float(r["fn"]), 0.0)
        assert float(r["fs"]) <= cap * (1 + 1e-9) + 1e-12
        if r["state"] == "slip":
            assert float(r["fs"]) == pytest.approx(cap, rel=1e-9, abs=1e-12)


def test_particle_fields_of_chosen_steps_as_a_vtu_series(footing_run):
    import meshio

    pvd = (footing_run / "paraview" / "steps_dem.pvd").read_text()
    # 2 gravity steps, 4 sub-steps releasing what the friction cones remove, 4 footing steps
    assert len(list(csv.DictReader(open(footing_run / "dem_steps.csv")))) == 10
    assert [int(t) for t in re.findall(r'timestep="(\d+)"', pvd)] == [1, 3, 5, 10]
    m = meshio.read(footing_run / "paraview" / "steps" / "dem_step_00010.vtu")  # the last step: the final state
    U = np.loadtxt(footing_run / "dem_particles.csv", delimiter=",", skiprows=1)[:, 4:6]
    np.testing.assert_allclose(m.point_data["displacement"][:, :2], U, rtol=0, atol=1e-15)


def test_bad_stage_key_is_a_user_error_with_one_line(folder, capsys):
    case = write(folder, HEAD + "[[stage]]\nsteps = 2\n[stage.footing]\nsettlement = 0.1\nrogh = true\n", "bad.toml")
    assert main(["run", str(case), "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "unknown key 'rogh' in [stage[0].footing]; did you mean 'rough'?" in err and "bad.toml" in err


def test_step_figures(folder):
    from grainpolar.report.steps import fig_contact_states, fig_load_settlement

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_case(load_case(write(folder, HEAD + WALLS + FOOTING, "fig.toml")))
    dem = res.results["dem"]
    (curve,) = fig_load_settlement({"dem": dem})
    T = dem.steps.table
    on = T["stage"] == 1
    np.testing.assert_array_equal(curve.data["dem"]["load"][1:], T["load"][on])  # the footing stage only, from 0
    (states,) = fig_contact_states(res.contacts, {"dem": dem}, res.packing)
    assert states.data["slip"] == T.rows[-1]["sliding"] and sum(states.data.values()) == res.contacts.n
    # a run that stopped before its footing stage has no curve: the figure says so (before: matplotlib's warning
    # "No artists with labels found to put in legend", printed by the CLI)
    stopped = replace(dem, footing_stages=[7])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (empty,) = fig_load_settlement({"dem": stopped})
    assert empty.data == {} and "no converged step on the curve" in [t.get_text() for t in empty.fig.axes[0].texts]


def test_report_redraw_reads_the_step_figures_back_from_the_folder(footing_run, folder):
    """grainpolar report OUTDIR: the step figures come from dem_steps.csv/dem_contacts.csv/summary.json."""
    from grainpolar.report.data import ReportData
    from grainpolar.report.steps import fig_contact_states, fig_load_settlement, folder_step_report

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_case(load_case(folder / "footing.toml"))
    data = ReportData.from_case_result(res, tensor=np.zeros((6, 6)))
    builders, sections = folder_step_report(footing_run, data)
    assert len(builders) == 3 and [s.title for s in sections] == ["Load steps (DEM)"]
    (curve,), (states,), mechanism = (b(data) for b in builders)
    assert mechanism == []  # the folder keeps no movements of the peak step and the one before
    (direct,) = fig_load_settlement(res.results)
    (direct_states,) = fig_contact_states(res.contacts, res.results, res.packing)
    np.testing.assert_array_equal(curve.data["dem"]["load"], direct.data["dem"]["load"])
    assert states.data == direct_states.data and states.data["slip"] > 0
    assert folder_step_report(folder, data) == ([], [])  # no summary.json there: a linear folder draws nothing more


def test_failure_mechanism_is_the_increment_of_the_peak_step(folder):
    from grainpolar.report.data import ReportData
    from grainpolar.report.steps import fig_mechanism

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_case(load_case(write(folder, HEAD + WALLS + FOOTING + "\n[output]\nevery = 1\n", "mech.toml")))
    dem = res.results["dem"]
    T = dem.steps.table
    foot = np.flatnonzero(T["stage"] == 1)
    peak = int(T["step"][foot[np.argmax(T["load"][foot])]])
    assert sorted(dem.kept_steps) == list(range(1, len(T) + 1))
    data = ReportData.from_case_result(res, tensor=np.zeros((6, 6)))
    (fig,) = fig_mechanism(data, res.results)
    assert fig.name == "mechanism_dem" and fig.data["step"] == peak and f"step {peak}," in fig.caption
    X, Y, U, V = fig.data["arrows"]["DEM"]
    dU = dem.kept_steps[peak] - dem.kept_steps[peak - 1]
    np.testing.assert_array_equal(np.column_stack([U, V]), dU[:, :2])
    dem.kept_steps.pop(peak - 1)
    assert dem.peak_increment() is None and fig_mechanism(data, res.results) == []


def test_the_stepping_solvers_and_the_case_file_share_the_default_max_iter():
    """One number for the solves a step may take (80; 160 was measured and not taken, see DEFAULT_MAX_ITER):
    solve_steps, the MFEM stepping and [solve] max_iter."""
    import inspect

    from grainpolar.cases.schema import SolveSpec
    from grainpolar.mfem import stepping as mfem_stepping
    from grainpolar.stepping import solve as stepping_solve

    assert stepping_solve.DEFAULT_MAX_ITER == 80
    assert SolveSpec().max_iter == stepping_solve.DEFAULT_MAX_ITER
    fns = [stepping_solve.solve_steps, mfem_stepping.mfem_step_system, mfem_stepping.solve_mfem_steps]
    for fn in fns:
        assert inspect.signature(fn).parameters["max_iter"].default == stepping_solve.DEFAULT_MAX_ITER, fn


def test_a_reach_watches_the_near_pairs_and_writes_them(tmp_path):
    """[contact] reach: the pairs within it join the contacts as watched pairs, in every output (report included)."""
    from grainpolar.contacts import detect_contacts
    from grainpolar.generate import deposited_disks

    p = deposited_disks(150, 12.0, seed=3)
    write_packing(tmp_path / "dep.csv", p)
    law = "friction = 0.5\ntension = false\nrolling = 0.1\nreach = 0.2"
    text = HEAD.replace("hex.csv", "dep.csv") + WALLS + FOOTING.replace("friction = 0.3", law) + '[output]\ndir = "out"\n'
    case = write(tmp_path, text, "reach.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["run", str(case), "--force", "-q"]) == 0
    out = tmp_path / "out"
    own, near = detect_contacts(p, 0.01).n, detect_contacts(p, 0.2).n
    s = json.loads((out / "summary.json").read_text())
    assert s["n_contacts"] == own and s["n_watched"] == near - own > 0
    assert f"({near}, {near - own} of them watched pairs" in s["files"]["dem_contacts.csv"]
    over = s["results"]["dem"]["stepping"]["overlapping_pairs"]  # pairs outside the network that came to overlap
    assert over["count"] >= 0 and (over["count"] == 0) == (over["largest_over_radius"] == 0.0)
    assert f"outside the contact network that overlap at the end: {over['count']}" in (out / "report.md").read_text()
    rows = list(csv.DictReader(open(out / "dem_contacts.csv")))
    watched = [r for r in rows if r["watched"] == "1"]
    assert len(rows) == near and len(watched) == near - own
    assert {r["state"] for r in watched} <= {"apart", "stick", "slip", "rolling"} and "apart" in {r["state"] for r in watched}
    assert "apart" not in {r["state"] for r in rows if r["watched"] == "0"}
    steps = list(csv.DictReader(open(out / "dem_steps.csv")))
    closed = sum(r["state"] != "apart" for r in watched)
    assert int(steps[-1]["new_contacts"]) == closed
    assert int(steps[-1]["open"]) == sum(r["state"] == "open" for r in rows)
    assert (out / "report.html").stat().st_size > 0 and (out / "figures" / "contact_states_dem.png").is_file()
    from grainpolar.report.data import ReportData
    from grainpolar.report.steps import folder_step_report

    data = ReportData.load(out)
    builders, _ = folder_step_report(out, data)
    (states,) = [f for b in builders for f in b(data) if f.name == "contact_states_dem"]
    assert set(states.data) == {"stick", "slip", "open", "rolling"}  # the pairs still apart are not drawn
    assert sum(states.data.values()) == sum(r["state"] != "apart" for r in rows)


def test_a_reach_with_tension_is_a_case_error_naming_the_table(tmp_path):
    write_packing(tmp_path / "hex.csv", hexagonal_lattice(6, 6))
    text = HEAD + WALLS + FOOTING.replace("friction = 0.3", "friction = 0.3\nreach = 0.1")
    case = load_case(write(tmp_path, text, "bad.toml"))
    with pytest.raises(CaseError, match=r"contact: contact law reach: .*tension = false"):
        case.contacts()
    assert main(["run", str(write(tmp_path, text, "bad2.toml")), "--out", str(tmp_path / "o"), "-q"]) == 2
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_without_a_reach_the_watched_pairs_search_nothing(tmp_path, monkeypatch):
    """summary() asks for them after every run: an MPI root, whose contacts are distributed, must not detect again."""
    from grainpolar.cases import case as case_module

    write_packing(tmp_path / "hex.csv", hexagonal_lattice(6, 6))
    case = load_case(write(tmp_path, HEAD + WALLS + STRIP, "linear.toml"))
    monkeypatch.setattr(case_module, "detect_contacts", lambda *a, **k: pytest.fail("contacts detected"))
    assert case.reach == 0 and case.watched() is None
