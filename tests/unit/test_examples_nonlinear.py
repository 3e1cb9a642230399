"""The nonlinear examples ``biaxial`` and ``strip-footing`` end to end on tiny samples (issue 13, item 5).

The sizes are far below the shipped versions (the steps are about 1 s each on
two cores): ~120 disks, a few steps, rolling resistance 0.1 only, each law's
folder without its figures (``law_reports=False``), a looser equilibrium
tolerance.  The footing reads the friction angle of the biaxial run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from grainpolar.cli import main
from grainpolar.errors import InputFileError, OutputError, ParameterError
from grainpolar.examples import biaxial, example_module, granular, strip_footing

TINY = {"law_reports": False, "laws": ["rolling-0.1"], "rtol": 1e-4}


@pytest.fixture(scope="module")
def biaxial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ex") / "biaxial"
    return out, biaxial.run(out, n=120, steps=2, strain=0.01, **TINY)


def test_biaxial_tiny_writes_its_files_and_a_friction_angle(biaxial_run):
    out, res = biaxial_run
    for f in ("packing.csv", "summary.json", "report.md", "report.html", "figures/stress_strain.png",
              "cases/rolling-0.1.toml", "rolling-0.1/dem_steps.csv", "rolling-0.1/dem_contacts.csv",
              "rolling-0.1/summary.json"):
        assert (out / f).stat().st_size > 0, f
    law = res["laws"]["rolling-0.1"]
    assert 10.0 < law["phi_deg"] < 45.0
    assert law["peak_ratio"] == pytest.approx((1 + np.sin(np.radians(law["phi_deg"]))) /
                                              (1 - np.sin(np.radians(law["phi_deg"]))))
    assert biaxial.read_result(out)["rolling-0.1"]["phi_deg"] == pytest.approx(law["phi_deg"])
    steps = (out / "rolling-0.1" / "dem_steps.csv").read_text().splitlines()
    assert len(steps) > 1 + 2 and "confine" in (out / "cases" / "rolling-0.1.toml").read_text()


def test_strip_footing_tiny_has_a_peak_and_a_positive_n_gamma(biaxial_run, tmp_path):
    bdir, bres = biaxial_run
    out = tmp_path / "footing"
    res = strip_footing.run(out, n=120, width=14.0, half_width=1.5, steps=3, settlement=0.03, biaxial=bdir,
                            mfem=[(2, 2, 1), (2, 2, 2), (30, 30, 1)], **TINY)
    for f in ("packing.csv", "summary.json", "report.md", "report.html", "figures/footing_curves.png",
              "rolling-0.1/dem_steps.csv", "rolling-0.1/dem_contacts.csv", "cases/rolling-0.1.toml",
              "rolling-0.1/mfem_steps.csv", "rolling-0.1/mfem-no-rotation_steps.csv",
              "rolling-0.1/mfem_2x2_p2_steps.csv", "figures/footing_mfem_rolling-0.1.png"):
        assert (out / f).stat().st_size > 0, f
    # MFEM on the same path: one row per mesh and rotation, each with its footing curve's peak
    mfem = json.loads((out / "summary.json").read_text())["mfem"]
    assert [(r["mesh"], r["rotation"]) for r in mfem if r["law"] == "rolling-0.1"] == [
        ("2x2 quad4", True), ("2x2 quad4", False), ("2x2 quad9", True), ("2x2 quad9", False),
        ("30x30 quad4", True), ("30x30 quad4", False)]
    assert all(r["q_peak"] > 0 for r in mfem if r["mesh"] != "30x30 quad4")
    # a mesh too fine for 120 disks is named, not a crash at the end of the run
    assert all(r["stopped"].startswith("not run:") and "hold no particle" in r["stopped"] or "no particle centre"
               in r["stopped"] for r in mfem if r["mesh"] == "30x30 quad4")
    assert "MFEM against the DEM" in (out / "report.md").read_text()
    law = res["laws"]["rolling-0.1"]
    # the footing rows of dem_steps.csv: the load rises from the first step and ends at or below the maximum
    rows = np.genfromtxt(out / "rolling-0.1" / "dem_steps.csv", delimiter=",", names=True)
    load = rows["load"][rows["stage"] == 1]
    assert load.size >= 2 and int(np.argmax(load)) > 0 and load[-1] <= 1.0 * load.max()
    assert law["q_peak"] == pytest.approx(load.max() / 1.5)
    assert law["n_gamma_peak"] > 0
    gamma = json.loads((out / "summary.json").read_text())["gamma"]
    assert law["n_gamma_peak"] == pytest.approx(2 * law["q_peak"] / (gamma * 3.0))
    assert law["phi_deg"] == pytest.approx(bres["laws"]["rolling-0.1"]["phi_deg"])


def test_classical_n_gamma_values():
    """Vesic and Meyerhof at phi = 30 deg (the textbook tables: N_q 18.40, N_gamma 22.40 and 15.67)."""
    v = strip_footing.n_gamma_classical(30.0)
    assert v["N_q"] == pytest.approx(18.40, abs=0.01)
    assert v["vesic"] == pytest.approx(22.40, abs=0.01)
    assert v["meyerhof"] == pytest.approx(15.67, abs=0.01)


def test_mfem_against_a_dem_that_stopped_before_its_footing_says_so():
    """The full example's free-rolling DEM can stop at the switch-on: its MFEM lines said "nan x the DEM's"."""
    assert strip_footing._against_dem(2.0137) == "2.01 x the DEM's"
    assert strip_footing._against_dem(float("nan")) == "the DEM has no footing load to compare with"
    assert strip_footing._against_dem(None) == "the DEM has no footing load to compare with"


@pytest.mark.parametrize("name", ["biaxial", "strip-footing"])
def test_bad_out_is_a_clear_error(name, tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="file.txt"):
        example_module(name).run(blocker / "out", quick=True)
    assert main(["example", name, "--quick", "--out", str(blocker / "out"), "--quiet"]) != 0
    assert "file.txt" in capsys.readouterr().err
    full = tmp_path / "full"
    full.mkdir()
    (full / "mine.txt").write_text("keep")
    assert main(["example", name, "--quick", "--out", str(full), "--quiet"]) == 2
    assert (full / "mine.txt").read_text() == "keep"


def test_bad_biaxial_folder_and_laws_are_clear_errors(tmp_path, capsys):
    with pytest.raises(InputFileError, match="expected the summary.json of a 'grainpolar example biaxial' folder"):
        strip_footing.run(tmp_path / "out", biaxial=tmp_path)
    with pytest.raises(ParameterError, match=r"laws: expected labels from \['rolling-0.1', 'rolling-0'\]"):
        granular.chosen_laws(["rolling-2"])
    assert main(["example", "chang-ma", "--quick", "--out", str(tmp_path / "cm"), "--quiet"]) != 0
    assert "example 'chang-ma' has no --quick option" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "cm").exists()


def test_print_case_of_the_nonlinear_examples(capsys):
    """--print-case prints the case run would write, with --quick and --geometry (they were ignored)."""
    for name, module in (("biaxial", biaxial), ("strip-footing", strip_footing)):
        assert main(["example", name, "--print-case"]) == 0
        text = capsys.readouterr().out
        assert "[contact]" in text and "[[stage]]" in text and 'law = "linear"' in text
        assert f"reach = {granular.REACH!r}" in text and "geometry" not in text
        assert f"steps = {module.FULL['steps']}" in text
        assert main(["example", name, "--print-case", "--quick", "--geometry", "updated"]) == 0
        text = capsys.readouterr().out
        assert 'geometry = "updated"' in text and f"reach = {granular.REACH_UPDATED!r}" in text
        assert f"steps = {module.QUICK['steps']}" in text and f"steps = {module.FULL['steps']}" not in text
        assert main(["example", name, "--print-case", "--stabilize", "1e-4"]) == 0
        assert "stabilize = 0.0001" in capsys.readouterr().out
        assert main(["example", name, "--print-case", "--stabilize", "-1"]) != 0
        assert "stabilize: expected a finite number >= 0" in capsys.readouterr().err
    assert main(["example", "chang-ma", "--print-case", "--quick"]) != 0
    assert "example 'chang-ma' has no --quick option" in capsys.readouterr().err


def test_examples_on_the_updated_geometry(biaxial_run, tmp_path, capsys):
    """``--geometry updated``: the case files ask for it, with the wider reach, and say so in the summary."""
    out = tmp_path / "biaxial_updated"
    res = biaxial.run(out, n=120, steps=2, strain=0.01, geometry="updated", **TINY)
    case = (out / "cases" / "rolling-0.1.toml").read_text()
    assert 'geometry = "updated"' in case and f"reach = {granular.REACH_UPDATED!r}" in case
    assert json.loads((out / "summary.json").read_text())["geometry"] == "updated"
    assert res["lines"][0].startswith("geometry: contacts rebuilt at the moved packing")
    assert "contacts rebuilt at the moved packing" in (out / "report.md").read_text()
    small = (biaxial_run[0] / "cases" / "rolling-0.1.toml").read_text()
    assert "geometry" not in small and f"reach = {granular.REACH!r}" in small
    # the strip footing takes its friction angles only from a biaxial run of its own geometry
    with pytest.raises(InputFileError, match="the biaxial run is on the 'small' geometry, expected 'updated'"):
        strip_footing.run(tmp_path / "footing", biaxial=biaxial_run[0], geometry="updated", **TINY)
    assert biaxial.read_result(out, "updated")["rolling-0.1"]["phi_deg"] == pytest.approx(
        res["laws"]["rolling-0.1"]["phi_deg"])
    with pytest.raises(ParameterError, match="geometry"):
        biaxial.run(tmp_path / "bad", geometry="large")
    # --stabilize: the case files ask for the dashpots, the DEM's steps carry them, the summary and lines say so
    out_s = tmp_path / "biaxial_stabilized"
    res_s = biaxial.run(out_s, n=120, steps=2, strain=0.01, geometry="updated", stabilize=1e-4, **TINY)
    assert "stabilize = 0.0001" in (out_s / "cases" / "rolling-0.1.toml").read_text()
    assert json.loads((out_s / "summary.json").read_text())["stabilize"] == 1e-4
    assert "stabilized by a dashpot of 0.0001 x its springs" in res_s["lines"][0]
    import csv
    with open(out_s / "rolling-0.1" / "dem_steps.csv") as fh:
        largest = max(float(r["viscous_force"]) for r in csv.DictReader(fh))
    stepping = json.loads((out_s / "rolling-0.1" / "summary.json").read_text())["results"]["dem"]["stepping"]
    assert largest > 0 and stepping["viscous"]["largest_force"] == pytest.approx(largest, rel=1e-6)
    assert 0 < stepping["viscous"]["dissipated_over_work"] < 1
    from grainpolar.report.steps import steps_section

    assert "stabilized by dashpots on the contacts" in steps_section("dem", stepping).text
    assert "viscous" not in json.loads((out / "rolling-0.1" / "summary.json").read_text())["results"]["dem"]["stepping"]
    with pytest.raises(ParameterError, match="stabilize: expected a finite number >= 0"):
        strip_footing.run(tmp_path / "bad_s", stabilize=float("nan"), **TINY)
    assert not (tmp_path / "bad_s").exists()
    assert main(["example", "chang-ma", "--geometry", "updated", "--out", str(tmp_path / "cm"), "--quiet"]) != 0
    assert "example 'chang-ma' has no --geometry option" in capsys.readouterr().err
