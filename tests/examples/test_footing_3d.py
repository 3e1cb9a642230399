"""The 3D footing example end to end."""

import json

from grainpolar.cli import main


def test_footing_3d_end_to_end(tmp_path):
    out = tmp_path / "footing"
    assert main(["example", "footing-3d", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "results" / "summary.json").read_text())
    assert summary["dim"] == 3
    res = summary["results"]
    for k in ("dem", "mfem", "mfem-no-rotation"):
        assert res[k]["residual"] < 1e-8 and res[k]["settlement"] > 0
    # the supports stop rotations on the symmetry planes only: removing rotation stiffens
    assert res["mfem-no-rotation"]["energy"] <= res["mfem"]["energy"]
    assert len(list((out / "figures").glob("*.png"))) == 4
    for f in ["report.html", "report.md", "paraview/particles.vtu", "paraview/mesh_mfem.vtu"]:
        assert (out / f).stat().st_size > 0
    assert main(["example", "footing-3d", "--out", str(out), "--quiet"]) == 2  # exists: needs --force
