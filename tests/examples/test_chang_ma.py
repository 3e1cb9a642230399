"""The paper's example end to end, and the physics its findings rest on."""

import json

import numpy as np
import pytest

from grainpolar.cli import main
from grainpolar.examples import chang_ma

FIGURES = [
    "fig02_packing", "fig03_boundary_conditions", "fig04_mesh", "fig05_displacements_dem_mfem",
    "fig06_rotations_dem_mfem", "fig07_displacements_rotation", "fig08_vertical_stress",
    "fig09_horizontal_stress", "fig10_shear_stress", "fig11_couple_stress",
]

# the shipped packing (near-crystalline, seed 1990, 276 disks, tolerance 0.05), measured once and kept;
# the settlements are those of the loaded surface particle at the centre line (particle 249)
SHIPPED = {"contacts": 716, "dem": 0.219002, "mfem": 0.203478, "mfem-no-rotation": 0.165867, "row": 249}


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    out = tmp_path_factory.mktemp("ex") / "chang-ma"
    assert main(["example", "chang-ma", "--out", str(out), "--quiet"]) == 0
    return out


# the generic case report's figures (grainpolar run's), drawn beside the paper's
GENERIC = ["settlement_profile", "stress_depth", "displacements", "field_syy", "field_sxx", "difference_uy",
           "out_of_balance", "force_chains"]


def test_every_promised_file_exists_and_is_not_empty(example):
    for name in FIGURES + GENERIC:
        for ext in ("png", "svg"):
            assert (example / "figures" / f"{name}.{ext}").stat().st_size > 1000, name
    pngs = sorted(f.stem for f in (example / "figures").glob("*.png"))
    assert sorted(f.stem for f in (example / "figures").glob("*.svg")) == pngs
    for f in ["report.html", "report.md", "case.toml", "packing.csv", "settlements.csv",
              "results/summary.json", "results/dem_particles.csv", "results/mfem_particles.csv",
              "results/mfem-no-rotation_particles.csv", "paraview/particles.vtu", "paraview/mesh_mfem.vtu",
              "paraview/mesh_mfem_no_rotation.vtu", "paraview/contacts.vtu", "paraview/results.pvd"]:
        assert (example / f).stat().st_size > 0, f
    html = (example / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(pngs)  # every figure embedded
    # the paper's figures come first, then the case figures
    assert html.index("Fig. 11 - couple stress") < html.index("Settlement profile")
    assert "0.278" in html and "0.946" in html and "0.23" in html  # paper values and the radius note
    # the example's tables beside the generic ones
    for heading in ("Settlement ratios", "The packing against the paper", "The other packings",
                    "Rotational spring g_t", "Force balance", "Isotropic moduli", "Findings"):
        assert heading in html, heading


def test_shipped_packing_and_table(example):
    summary = json.loads((example / "results" / "summary.json").read_text())
    assert summary["n_particles"] == 276
    assert 684 <= summary["n_contacts"] <= 722  # near-crystalline recipes give 684-722 (paper 695)
    assert summary["n_contacts"] == SHIPPED["contacts"]
    for k in ("dem", "mfem", "mfem-no-rotation"):
        assert summary["results"][k]["settlement"] == pytest.approx(SHIPPED[k], rel=1e-3)
        assert summary["results"][k]["settlement_particle"] == SHIPPED["row"]
        assert summary["results"][k]["residual"] < 1e-8
    ex = summary["example"]
    assert [(r["ratio"], r["supports"][:5]) for r in ex["ratios"]] == [
        ("MFEM / DEM", "parti"), ("no rotation / rotation", "parti"), ("MFEM / DEM", "nodes"),
        ("no rotation / rotation", "nodes")]
    # every spring joins a pair within the stated tolerance (gap <= 0.05 of the radius sum)
    assert ex["packing"]["gap/(r_i+r_j) q100"] <= 0.05
    # the settlement particle carries load and lies at the surface, not a diameter below it
    sp = ex["settlement_particle"]
    assert sp["load [lb]"] > 1.0
    # the ratio no-rotation / rotation rises with g_t over the decade
    ratios = [r["no rotation / rotation"] for r in ex["gt_sensitivity"]]
    assert ratios == sorted(ratios) and len(ratios) == 5
    assert len(ex["findings"]) == 8 and all(f["count"][1] == 6 for f in ex["findings"])
    mean_r = np.loadtxt(example / "packing.csv", delimiter=",", skiprows=1)[:, -1].mean()
    assert 0.22 < mean_r < 0.24  # not the paper's 0.25: see the theory notes


def test_print_case_is_the_shipped_case(capsys):
    assert main(["example", "chang-ma", "--print-case"]) == 0
    text = capsys.readouterr().out
    assert "value = 75.0" in text and "order = 3" in text and text == chang_ma.case_text()


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    return chang_ma.solve(chang_ma.shipped_packing(), tmp_path_factory.mktemp("shipped"))


def test_removing_rotation_never_adds_energy(shipped):
    """Without rotation the trial space is a subspace of the one with rotation, under the same
    nodal loads and supports: its strain energy (half the work of the loads) cannot be larger."""
    assert shipped.results["mfem-no-rotation"].energy <= shipped.results["mfem"].energy


def test_equilibrium_and_balance(shipped):
    dem, mfem = shipped.results["dem"], shipped.results["mfem"]
    assert dem.residual < 1e-10 and mfem.residual < 1e-10
    total = shipped.case.loads(shipped.packing)[0].forces(shipped.packing)[1][:, 1].sum()
    assert total == pytest.approx(-75.0 * 1.33, rel=1e-12)
    # contact forces cancel in pairs: the out-of-balance forces sum to the applied load (a missing load,
    # a one-sided contact force or a wrong sign would change it), for the DEM and for MFEM
    for res in (dem, mfem):
        np.testing.assert_allclose(res.out_of_balance[:, :2].sum(axis=0), [0.0, total], atol=1e-9)
    # the DEM is in equilibrium at every free particle; MFEM is not (its fields are interpolated)
    free = np.ones(shipped.packing.n, bool)
    for sup in shipped.case.supports(shipped.packing):
        free[sup.rows(shipped.packing, shipped.case.side_tolerance)] = False
    free[shipped.case.loads(shipped.packing)[0].forces(shipped.packing)[0]] = False
    assert np.abs(dem.out_of_balance[free, :2]).max() < 1e-9
    assert mfem.balance["max"] > 1.0


def test_findings_of_the_shipped_packing(shipped):
    """The measured values behind the findings, as recorded for the shipped packing."""
    m = chang_ma.measure(shipped)
    found = chang_ma.findings([m])
    verdicts = [f["holds"] for f in found]
    assert verdicts == [True, True, True, True, True, False, True, True]
    assert m["mfem"]["surface_ux_mean"] < 0 < m["mfem"]["deep_ux_mean"]
    assert m["mfem-no-rotation"]["ux_rms"] < 0.5 * m["mfem"]["ux_rms"]
