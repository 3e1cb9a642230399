"""MFEM reports its stages to ``progress`` like the DEM does, so ``grainpolar run`` shows them (issue 12)."""

from __future__ import annotations

import numpy as np

from grainpolar.case import load_case, run_case

from casefiles import HEAD, PRESSURE, write  # noqa: E402

MFEM = """
[mfem]
elements = [2, 2]
order = 2
"""

STAGES = ("locate", "assembly", "boundary", "solve", "movements", "post")


def test_run_case_reports_the_mfem_stages_under_each_mfem_step(folder):
    case = load_case(write(folder, HEAD + PRESSURE + MFEM))
    calls = []
    res = run_case(case, methods=["dem", "mfem", "mfem-no-rotation"], progress=lambda *a: calls.append(a))
    labels = [c[0] for c in calls]
    for k, m in enumerate(("mfem", "mfem-no-rotation")):
        mine = [c for c in calls if c[0].startswith(f"solve {m}: ")]
        assert [c[0] for c in mine] == [f"solve {m}: {s}" for s in STAGES]
        assert all(c[1] == 3 + k and c[2] == 5 for c in mine)  # under the method's own step
        assert set(res.results[m].timings) == set(STAGES)  # the labels are the stages timed
    assert labels[-1] == "done"
    # reporting changes nothing
    quiet = run_case(load_case(write(folder, HEAD + PRESSURE + MFEM)), methods=["mfem"])
    assert np.array_equal(quiet.results["mfem"].movements, res.results["mfem"].movements)
