"""Progress of long work: the packing's jamming stages and the DEM's solve stages (issue 12)."""

from __future__ import annotations

import numpy as np

from grainpolar import cli
from grainpolar.case import load_case, run_case
from grainpolar.generate import random_disks

from casefiles import HEAD, PRESSURE, write  # noqa: E402


def test_random_packing_reports_its_jamming_stages_and_is_unchanged_by_it():
    calls = []
    p = random_disks(200, (0, 0, 12, 12), seed=5, progress=lambda *a: calls.append(a))
    q = random_disks(200, (0, 0, 12, 12), seed=5)
    assert np.array_equal(p.centres, q.centres) and np.array_equal(p.radii, q.radii)
    # grow and settle at each of three pressures, then the end: stage indices 0..6 of 6, in order
    assert [c[2] for c in calls] == [6] * len(calls)
    stages = [c[1] for c in calls]
    assert stages == sorted(stages) and set(stages) == set(range(7))
    assert calls[0][0] == "jamming: grow at p=0.001" and calls[-1][0].startswith("jammed: ")
    assert any("iterations" in c[0] and c[1] < 6 for c in calls)  # reports within a stage too


def test_pack_draws_a_bar_on_a_terminal_only(tmp_path, capsys, monkeypatch):
    argv = ["pack", "random-disks", "--n", "150", "--box", "0", "0", "10", "10", "--seed", "1"]
    assert cli.main(argv + ["--out", str(tmp_path / "a.csv")]) == 0
    assert "jamming" not in capsys.readouterr().err  # not a terminal: no bar
    monkeypatch.setattr(cli, "_isatty", lambda stream: True)
    assert cli.main(argv + ["--out", str(tmp_path / "b.csv")]) == 0
    err = capsys.readouterr().err
    assert "jamming: grow" in err and "6/6" in err
    assert cli.main(argv + ["--out", str(tmp_path / "c.csv"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()


def test_run_case_reports_the_dem_stages_under_its_step(folder):
    case = load_case(write(folder, HEAD + PRESSURE))
    calls = []
    run_case(case, methods=["dem"], progress=lambda *a: calls.append(a))
    labels = [c[0] for c in calls]
    stages = [lab for lab in labels if lab.startswith("solve dem: ")]
    assert stages == [f"solve dem: {s}" for s in ("boundary", "assembly", "constraints", "solve", "post")]
    assert all(c[1] == 2 and c[2] == 3 for c in calls if c[0].startswith("solve dem"))
    assert labels[0] == "read packing" and labels[-1] == "done"
