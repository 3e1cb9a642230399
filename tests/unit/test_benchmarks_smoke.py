"""Smoke test of the performance benchmark script (its quick mode, the 1e4 sizes)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "run.py"

STAGES = ("write_s", "read_s", "contacts_s", "boundary_s", "assembly_s", "constraints_s", "solve_s", "post_s", "end_to_end_s")


@pytest.mark.skipif(not SCRIPT.exists(), reason="benchmarks/run.py not in this checkout")
def test_quick_benchmark_runs_and_reports():
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--no-write"],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    for key in ("machine", "settings", "cases", "baseline", "targets", "total_s"):
        assert key in out
    assert out["settings"]["quick"] is True and out["settings"]["rtol"] == 1e-8
    assert out["settings"]["repeats"] == 1 and out["settings"]["repeats_large"] == 1
    assert set(out["cases"]) == {"2d_1e4", "3d_1e4"}
    for name, case in out["cases"].items():
        med = case["median"]
        assert "error" not in case["all"][0], case["all"][0]
        for stage in STAGES:
            assert med[stage] >= 0.0, (name, stage)
        assert med["n_contacts"] > 0 and med["dofs"] > 0 and med["peak_rss_gb"] > 0
        assert med["residual"] < 1e-6
        assert med["assembly_contacts_per_s"] > 0 and med["assembly_extra_over_matrix"] > 0
        assert med["solver"] in ("cholmod", "amg", "pardiso", "superlu")
    assert 2.5 < out["cases"]["2d_1e4"]["median"]["contacts_per_particle"] < 3.1
    base = out["baseline"]
    assert "error" not in base, base
    assert base["max_difference_over_max_displacement"] < 1e-6
    assert base["scipy_total_s"] > 0 and base["speedup_assembly_solve"] > 0
    for t in out["targets"].values():
        assert {"target", "limit", "measured", "met"} <= set(t)
    mf = out["mfem"]
    assert "error" not in mf, mf
    assert mf["min_particles_per_element"] >= 100 and mf["dofs"] > 0
    assert abs(mf["settlement_error"]) < 0.05  # MFEM settles within 5 % of the DEM even at 1e4 disks
    assert mf["solution_s"] > 0 and mf["dem_solution_s"] > 0
    assert out["targets"]["mfem_ratio"]["measured"] is None  # judged at 1e6 only


@pytest.mark.skipif(not SCRIPT.exists(), reason="benchmarks/run.py not in this checkout")
def test_the_documented_command_gives_medians_of_three_at_every_size():
    """docs/performance.md: `python benchmarks/run.py` reports medians of 3, the 2D 1e6 size and MFEM included
    (issue 16: `--repeats-large` defaulted to 1, and the MFEM table showed a first run)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("benchmarks_run", SCRIPT)
    run = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run)
    args = run.parser().parse_args([])
    assert args.repeats == 3 and args.repeats_large == 3 and not args.quick
