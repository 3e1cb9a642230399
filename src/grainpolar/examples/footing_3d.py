"""A three-dimensional example beyond the paper: a square footing on a box of spheres.

A quarter model by symmetry (planes x = 0 and z = 0, y vertical) of about
2000 spheres jammed in a 10 in cube carries a uniform pressure on a
2.5 x 2.5 in patch at the corner of its top face (a 5 x 5 in footing in the
full model).  It is solved by the DEM and by MFEM on 27-node hexahedra, with
and without rotation; the outputs are a settlement table, fields on the
symmetry plane z = 0, ParaView files and a report.
"""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["SEED", "make_packing", "case_text", "run"]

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


def _figures(result, fig_dir: Path) -> list:
    from .. import plots

    p = result.packing
    out = []
    plt = plots._pyplot()
    quantities = [
        ("uy", lambda r: r.movements[:, 1], "vertical displacement u_y", "in", True),
        ("rot", lambda r: r.movements[:, 5], "rotation w_z", "rad", True),
        ("s22", lambda r: r.stresses[:, 4], "vertical stress s_yy (tension +)", "lb/in^2", True),
        ("s11", lambda r: r.stresses[:, 0], "horizontal stress s_xx (tension +)", "lb/in^2", True),
    ]
    depth = 0.5 * float(p.radii.mean())
    for name, get, label, units, div in quantities:
        vals = {k: get(result.results[k]) for k in METHODS}
        vmax = max(float(np.abs(v).max()) for v in vals.values()) or 1.0
        fig, axes = plt.subplots(1, 3, figsize=(15.5, 5.0), layout="constrained", sharey=True)
        for ax, k in zip(axes, METHODS):
            plots.plot_slice(p, vals[k], axis="z", position=depth, ax=ax, label=label, units=units,
                             vmax=vmax, diverging=div)
            ax.set_title(f"{LABELS[k]}\nplane z = {depth:.2f} in (next to the symmetry plane)", fontsize="medium")
        out.append((plots.save_figure(fig, fig_dir / f"slice_z0_{name}", close=True),
                    f"{label} on the symmetry plane z = 0 (spheres cut by z = {depth:.2f} in)."))
    return out


def run(out_dir, force: bool = False, progress=None, n: int = N_PARTICLES) -> dict:
    """Run the example end to end and write everything into ``out_dir`` (atomically).

    Returns
    -------
    dict
        ``table``, ``files``, ``seconds``.
    """
    from ..case import load_case, run_case
    from ..io import write_packing
    from ..io.vtk import write_mesh_vtu, write_particles_vtu
    from ..output import check_output_dir, staged_folder
    from ..report import collect_versions, packing_statistics, write_report
    from ..results import summary, write_particles_csv, write_summary

    steps = ["packing", "solve (DEM, MFEM, MFEM without rotation)", "figures", "ParaView files", "report"]
    report = progress or (lambda *a: None)
    seconds = {}
    t_all = time.perf_counter()
    check_output_dir(out_dir, force)
    with staged_folder(out_dir, force) as tmp:
        report(steps[0], 0, len(steps))
        t0 = time.perf_counter()
        packing = make_packing(SEED, n)
        write_packing(tmp / "packing.csv", packing)
        (tmp / "case.toml").write_text(case_text())
        seconds["packing"] = time.perf_counter() - t0

        report(steps[1], 1, len(steps))
        t0 = time.perf_counter()
        result = run_case(load_case(tmp / "case.toml"), methods=list(METHODS))
        seconds["solve"] = time.perf_counter() - t0
        (tmp / "results").mkdir()
        for name, res in result.results.items():
            write_particles_csv(tmp / "results" / f"{name}_particles.csv", packing, res)
        table = [{"method": LABELS[k], "settlement [in]": result.settlements[k].value, "paper [in]": None,
                  "DOFs": result.results[k].dofs, "residual": result.results[k].residual,
                  "seconds": result.results[k].seconds} for k in METHODS]
        s = {k: result.settlements[k].value for k in METHODS}
        ratios = [{"ratio": "MFEM / DEM", "grainpolar": s["mfem"] / s["dem"], "paper": float("nan")},
                  {"ratio": "no rotation / rotation", "grainpolar": s["mfem-no-rotation"] / s["mfem"],
                   "paper": float("nan")}]

        report(steps[2], 2, len(steps))
        t0 = time.perf_counter()
        figures = _figures(result, tmp / "figures")
        seconds["figures"] = time.perf_counter() - t0

        report(steps[3], 3, len(steps))
        t0 = time.perf_counter()
        (tmp / "paraview").mkdir()
        write_particles_vtu(tmp / "paraview" / "particles.vtu", packing, result.results)
        for k in ("mfem", "mfem-no-rotation"):
            write_mesh_vtu(tmp / "paraview" / f"mesh_{k}.vtu", result.results[k])
        seconds["paraview"] = time.perf_counter() - t0

        content = summary(result)
        content["case"] = "case.toml"  # beside the results (it was read from the staging folder)
        content["example"] = {"name": "footing-3d", "seed": SEED, "seconds": seconds,
                              "ratios": [{"ratio": r["ratio"], "grainpolar": r["grainpolar"]} for r in ratios]}
        write_summary(tmp / "results" / "summary.json", content)

        report(steps[4], 4, len(steps))
        write_report(
            tmp,
            "Square footing on a box of spheres (3D, quarter model)",
            summary=(
                f"{packing.n} spheres with {result.contacts.n} contacts (coordination "
                f"{2 * result.contacts.n / packing.n:.2f}) in a 10 in cube carry 20 lb/in^2 on a 2.5 x 2.5 in "
                f"patch at the corner of the top face: a quarter of a 5 x 5 in footing.  Settlement at the "
                f"footing's centre: DEM {s['dem']:.4f} in, MFEM {s['mfem']:.4f} in, MFEM without rotation "
                f"{s['mfem-no-rotation']:.4f} in."
            ),
            settlement=table,
            tables={"Settlement ratios": [{"ratio": r["ratio"], "grainpolar": r["grainpolar"]} for r in ratios]},
            packing=packing_statistics(packing, result.contacts),
            figures=figures,
            timings={LABELS[k]: result.results[k].timings for k in METHODS},
            versions=collect_versions(),
            case_text=case_text(),
            notes=["Symmetry: on x = 0, u_x = w_y = w_z = 0; on z = 0, u_z = w_x = w_y = 0 (a rotation is a "
                   "pseudovector: its components in the mirror plane change sign under the mirror)."],
        )
        seconds["total"] = time.perf_counter() - t_all
    root = Path(out_dir).absolute()
    files = sorted(str(f.relative_to(root)) for f in root.rglob("*") if f.is_file())
    return {"table": table, "ratios": ratios, "findings": [], "files": files, "seconds": seconds}
