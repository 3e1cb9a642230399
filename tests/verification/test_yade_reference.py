"""External check: the static DEM of `grainpolar run` against YADE on a small strip load.

See tests/data/yade_strip_small/README.md: YADE's damped-dynamics answer carries a
relative error of about 5e-6, so an exact static solver of the same model must agree
with it to 1e-5 of the largest displacement.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from grainpolar import cli
from grainpolar.micropolar import component_names

DATA = Path(__file__).resolve().parents[1] / "data" / "yade_strip_small"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("yade") / "out"
    code = cli.main(["run", str(DATA / "case.toml"), "--out", str(out), "--quiet"])
    assert code == 0
    return out


def read_csv(path: Path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_dem_matches_yade(run_dir):
    header, ours = read_csv(run_dir / "dem_particles.csv")
    yheader, yade = read_csv(DATA / "yade_result.csv")
    assert yheader == ["id", "ux", "uy", "rot"]
    col = {n: k for k, n in enumerate(header)}
    # match rows by id
    order = np.argsort(ours[:, col["id"]])
    yorder = np.argsort(yade[:, 0])
    np.testing.assert_array_equal(ours[order, col["id"]], yade[yorder, 0])
    mine = ours[order][:, [col["ux"], col["uy"], col["rot"]]]
    ref = yade[yorder][:, 1:4]
    scale = np.abs(ref[:, :2]).max()
    assert scale > 0.2  # the settlement is about 0.25 in
    err = np.abs(mine - ref).max()
    assert err <= 1e-5 * scale, f"max |difference| {err:.3e} > 1e-5 x {scale:.5g}"


def test_settlement_matches_yade(run_dir):
    s = json.loads((run_dir / "summary.json").read_text())
    d = s["results"]["dem"]
    # no pressure load: the force-loaded particle moving most along its (downward) force
    yade = np.loadtxt(DATA / "yade_result.csv", delimiter=",", skiprows=1)
    loaded = [158, 119, 157, 122, 155]
    k = loaded[int(np.argmax(-yade[loaded, 2]))]
    assert d["settlement_particle"] == k and d["settlement_rule"] == "force"
    assert d["settlement"] == pytest.approx(-yade[k, 2], rel=1e-5)


def test_summary_and_columns(run_dir):
    s = json.loads((run_dir / "summary.json").read_text())
    for key in ("n_particles", "n_contacts", "dim", "coordination", "solid_fraction", "case", "versions", "results"):
        assert key in s, key
    assert (s["n_particles"], s["n_contacts"], s["dim"]) == (159, 292, 2)  # as the README says
    assert s["coordination"] == pytest.approx(2 * 292 / 159)
    assert 0.5 < s["solid_fraction"] < 0.95
    assert s["case"].endswith("case.toml")
    assert {"grainpolar", "numpy", "scipy", "python"} <= set(s["versions"])
    d = s["results"]["dem"]
    for key in ("settlement", "dofs", "seconds", "residual", "energy", "solver", "removed_particles"):
        assert key in d, key
    assert d["dofs"] == 159 * 3 and d["removed_particles"] == 0
    assert d["residual"] < 1e-10 and d["energy"] > 0 and d["seconds"] > 0
    header, table = read_csv(run_dir / "dem_particles.csv")
    assert header == ["id", "x", "y", "r", "ux", "uy", "rot"] + component_names(2)
    assert table.shape == (159, 13)
    # the work of the loads equals twice the strain energy (linear elasticity, supports fixed at zero)
    fy = np.array([-24.547298524962407, -21.936022677894737, -25.27115500984961, -27.153211042293226, -1.0923127450000203])
    uy = table[[158, 119, 157, 122, 155], header.index("uy")]
    assert 0.5 * float(fy @ uy) == pytest.approx(d["energy"], rel=1e-8)
