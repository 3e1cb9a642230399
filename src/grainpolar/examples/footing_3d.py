"""A three-dimensional example beyond the paper: a square footing on a box of spheres.

A quarter model by symmetry (planes x = 0 and z = 0, y vertical) of about
2000 spheres jammed in a 10 in cube carries a uniform pressure on a
2.5 x 2.5 in patch at the corner of its top face (a 5 x 5 in footing in the
full model).  It is solved by the DEM and by MFEM on 27-node hexahedra, with
and without rotation; the outputs are those of ``grainpolar run`` (the
generic report: fields on the symmetry plane z = 0, surface settlement map,
settlement profile, stress against depth with Boussinesq's solution, force
balance, ParaView files) plus the settlement ratios.
"""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path


__all__ = ["SEED", "STEPS", "make_packing", "case_text", "run"]

SEED = 7
N_PARTICLES = 2000
BOX = (0.0, 0.0, 0.0, 10.0, 10.0, 10.0)
METHODS = ("dem", "mfem", "mfem-no-rotation")
LABELS = {"dem": "DEM", "mfem": "MFEM (27-node hexahedra)", "mfem-no-rotation": "MFEM without rotation"}


def case_text() -> str:
    """The shipped case file (TOML)."""
    return resources.files(__package__).joinpath("footing_3d.toml").read_text()


def make_packing(seed: int = SEED, n: int = N_PARTICLES):
    """About 2000 spheres (radii within +-10 %) jammed in the 10 in cube."""
    from ..generate import RadiusDistribution, random_spheres

    return random_spheres(n, BOX, radii=RadiusDistribution.uniform(0.9, 1.1), seed=seed)


#: The steps ``run`` reports to ``progress`` before the report's own (ParaView, one per figure builder, document).
STEPS = ("packing", "solve (DEM, MFEM, MFEM without rotation)")


def run(out_dir, force: bool = False, progress=None, n: int = N_PARTICLES) -> dict:
    """Run the example end to end and write everything into ``out_dir`` (atomically).

    The figures, ParaView files and report are those of ``grainpolar run``
    (:func:`grainpolar.report.case.write_case_report`: fields on the
    symmetry plane z = 0, the surface settlement map, settlement profile,
    stress against depth with Boussinesq's solution, ...), with the
    example's settlement ratios and symmetry note added.

    Returns
    -------
    dict
        ``table``, ``ratios``, ``findings``, ``files``, ``seconds``.
    """
    from ..case import load_case, run_case
    from ..io import write_packing
    from ..output import check_output_dir, staged_folder
    from ..report.case import write_case_report
    from ..report.data import ReportData
    from ..results import results_format, summary, write_method_particles, write_summary

    report = progress or (lambda *a: None)
    n0 = len(STEPS)
    seconds = {}
    t_all = time.perf_counter()
    check_output_dir(out_dir, force)
    with staged_folder(out_dir, force) as tmp:
        report(STEPS[0], 0, n0 + 1)
        t0 = time.perf_counter()
        packing = make_packing(SEED, n)
        write_packing(tmp / "packing.csv", packing)
        (tmp / "case.toml").write_text(case_text())
        seconds["packing"] = time.perf_counter() - t0

        report(STEPS[1], 1, n0 + 1)
        t0 = time.perf_counter()
        result = run_case(load_case(tmp / "case.toml"), methods=list(METHODS))
        seconds["solve"] = time.perf_counter() - t0
        (tmp / "results").mkdir()
        write_method_particles(tmp / "results", result, results_format(result))  # the format summary.json names
        table = [{"method": LABELS[k], "settlement [in]": result.settlements[k].value, "paper [in]": None,
                  "DOFs": result.results[k].dofs, "residual": result.results[k].residual,
                  "seconds": result.results[k].seconds} for k in METHODS]
        s = {k: result.settlements[k].value for k in METHODS}
        ratios = [{"ratio": "MFEM / DEM", "grainpolar": s["mfem"] / s["dem"], "paper": float("nan")},
                  {"ratio": "no rotation / rotation", "grainpolar": s["mfem-no-rotation"] / s["mfem"],
                   "paper": float("nan")}]

        t0 = time.perf_counter()
        data = ReportData.from_case_result(result, length="in", force="lb")
        info = write_case_report(
            tmp, data,
            progress=lambda label, k, total: report(label, n0 + k, n0 + total),
            title="Square footing on a box of spheres (3D, quarter model)",
            summary=(
                f"{packing.n} spheres with {result.contacts.n} contacts (coordination "
                f"{2 * result.contacts.n / packing.n:.2f}) in a 10 in cube carry 20 lb/in^2 on a 2.5 x 2.5 in "
                f"patch at the corner of the top face: a quarter of a 5 x 5 in footing.  Settlement at the "
                f"footing's centre: DEM {s['dem']:.4f} in, MFEM {s['mfem']:.4f} in, MFEM without rotation "
                f"{s['mfem-no-rotation']:.4f} in."
            ),
            tables={"Settlement ratios": [{"ratio": r["ratio"], "grainpolar": r["grainpolar"]} for r in ratios]},
            notes=["Symmetry: on x = 0, u_x = w_y = w_z = 0; on z = 0, u_z = w_x = w_y = 0 (a rotation is a "
                   "pseudovector: its components in the mirror plane change sign under the mirror)."],
        )
        seconds.update({f"report: {k}": v for k, v in info["seconds"].items()})
        seconds["report"] = time.perf_counter() - t0
        seconds["total"] = time.perf_counter() - t_all

        content = summary(result)
        content["case"] = "case.toml"  # beside the results (it was read from the staging folder)
        content["example"] = {"name": "footing-3d", "seed": SEED, "seconds": seconds,
                              "ratios": [{"ratio": r["ratio"], "grainpolar": r["grainpolar"]} for r in ratios]}
        write_summary(tmp / "results" / "summary.json", content)
    root = Path(out_dir).absolute()
    files = sorted(str(f.relative_to(root)) for f in root.rglob("*") if f.is_file())
    return {"table": table, "ratios": ratios, "findings": [], "files": files, "seconds": seconds}
