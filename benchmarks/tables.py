"""Markdown tables of benchmarks/results.json (targets, stages, MFEM), for docs/performance.md.

Usage::

    python benchmarks/tables.py [benchmarks/results.json]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

STAGES = [
    ("particles / contacts", None),
    ("unknowns", "dofs"),
    ("write CSV", "write_s"),
    ("read CSV", "read_s"),
    ("contact detection", "contacts_s"),
    ("boundary (supports, pressure envelope, checks)", "boundary_s"),
    ("assembly (K^c + BSR matrix)", "assembly_s"),
    ("constraints (Dirichlet, rigid-body modes)", "constraints_s"),
    ("solve (AMG setup + CG, rtol 1e-8)", "solve_s"),
    ("CG iterations", "iterations"),
    ("post (forces, stresses, balance)", "post_s"),
    ("**end to end**", "end_to_end_s"),
    ("peak RSS [GB]", "peak_rss_gb"),
]


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if abs(v) >= 1e5:
            return f"{v:.3g}"
        return f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def targets(r: dict) -> str:
    rows = ["| target | limit | measured | |", "| --- | --- | --- | --- |"]
    for t in r["targets"].values():
        met = {True: "met", False: "**missed**", None: "-"}[t["met"]]
        rows.append(f"| {t['target']} | {t['sense']} {_fmt(t['limit'])} | **{_fmt(t['measured'])}** | {met} |")
    return "\n".join(rows)


def stages(r: dict) -> str:
    names = list(r["cases"])
    head = "| stage | " + " | ".join(n.replace("_", " ") for n in names) + " |"
    rows = [head, "| --- |" + " --- |" * len(names)]
    for label, key in STAGES:
        cells = []
        for n in names:
            m = r["cases"][n]["median"]
            cells.append(f"{m['n_particles']} / {m['n_contacts']}" if key is None else _fmt(m.get(key)))
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def mfem(r: dict) -> str:
    m = r["mfem"]
    d = m["detail"]
    rows = [
        "| mesh | particles / element (min) | DOFs | MFEM to movements [s] | DEM / MFEM | MFEM with post [s] | settlement vs DEM |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in d["mfem"]:
        rows.append(
            f"| {row['mesh']} | {row['particles_per_element']:.0f} ({row['min_particles_per_element']}) | {row['dofs']} | "
            f"{row['solution_s']:.2f} | {row['dem_over_mfem_solution']:.1f} | {_fmt(row.get('with_post_s'))} | "
            f"{100 * row['settlement_error']:+.2f} % |"
        )
    dem = d["dem"]
    rows.append(f"| DEM ({dem['dofs']} DOFs) | - | {dem['dofs']} | {dem['solution_s']:.1f} | 1 | {dem['with_post_s']:.1f} | "
                f"settlement {dem['settlement']:.4g} |")
    runs = ", ".join(f"{x['dem_over_mfem_solution']:.1f}" for x in m.get("all", []))
    return "\n".join(rows) + (f"\n\nThe table is the first of {m.get('runs', 1)} runs.  First mesh, DEM / MFEM in each run: "
                               f"{runs} (median {m['dem_over_mfem_solution']:.1f}).")


if __name__ == "__main__":
    path = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "results.json")
    r = json.loads(path.read_text())
    print(targets(r), stages(r), mfem(r), sep="\n\n")
