"""The paper's example (section 4): a disk packing under a strip load, DEM against MFEM.

``grainpolar example chang-ma`` generates a packing like the paper's Fig. 2
(276 disks in a 7 in x 8.1 in box, about 695 contacts), poses the boundary
value problem of Fig. 3 (the shipped case file), solves it by the DEM, by
MFEM on the paper's mesh (Fig. 4: 2 x 2 elements of 16 nodes) and by MFEM
without rotation, and writes the settlement table, the counterparts of
Figs 2-11, ParaView files and a report.  The qualitative findings of the
paper are checked on the computed fields for the shipped packing and for
five other seeds.

The paper states a radius of 0.25 in, but 276 such disks would cover 95.6 %
of the box, more than any packing of them can; keeping the count, the box
and the contact number needs a mean radius of about 0.23 in.  The paper's
rods have one radius: equal rods randomly placed crystallise into hexagonal
patches, which is how 276 rods make 695 contacts.  The shipped packing is
made so (a hexagonal start with 3 % vacancies, radii within +-0.5 %, grown
until it jams); its springs join pairs within 5 % of their radius sum.
"""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = [
    "SEED",
    "STEPS",
    "OTHER_SEEDS",
    "PAPER",
    "make_packing",
    "shipped_packing",
    "case_text",
    "solve",
    "measure",
    "findings",
    "variants",
    "gt_sensitivity",
    "run",
]

SEED = 1990  # the year of the packing's predecessor, Chang & Liao (1990)
OTHER_SEEDS = (1, 2, 3, 4, 5)
N_PARTICLES = 276
BOX = (0.0, 0.0, 7.0, 8.1)
PAPER = {"dem": 0.278, "mfem": 0.263, "mfem-no-rotation": 0.227}
PAPER_RATIOS = {"MFEM / DEM": 0.946, "no rotation / rotation": 0.863}
PAPER_PACKING = {"particles": 276, "contacts": 695, "coordination": 2 * 695 / 276, "radius [in]": 0.25}
GT_VALUES = (40.0, 70.0, 100.0, 200.0, 400.0)  # lb in/rad, a decade around the paper's 100
LOAD_WIDTH = 1.33
METHODS = ("dem", "mfem", "mfem-no-rotation")
LABELS = {"dem": "DEM", "mfem": "MFEM", "mfem-no-rotation": "MFEM without rotation"}


def case_text() -> str:
    """The shipped case file (TOML)."""
    return resources.files(__package__).joinpath("chang_ma.toml").read_text()


def make_packing(seed: int = SEED):
    """A packing like the paper's: 276 near-equal disks jammed in the 7 x 8.1 in box.

    Near-crystalline, as equal rods pack: a hexagonal-lattice start with 3 %
    vacancies and radii within +-0.5 %, grown until it jams
    (:func:`grainpolar.generate.random_disks` with ``init="hex"``).

    Parameters
    ----------
    seed : int
        Seed of the generator (the shipped packing, :func:`shipped_packing`,
        was made with :data:`SEED`).

    Returns
    -------
    Packing
    """
    from ..generate import RadiusDistribution, random_disks

    return random_disks(N_PARTICLES, BOX, radii=RadiusDistribution.uniform(0.995, 1.005), init="hex",
                        vacancies=0.03, seed=seed)


def shipped_packing():
    """The shipped packing (``chang_ma_packing.csv``, :func:`make_packing` of :data:`SEED`)."""
    from ..io import read_packing

    with resources.as_file(resources.files(__package__).joinpath("chang_ma_packing.csv")) as path:
        return read_packing(path, box=BOX)


def solve(packing, workdir: Path, methods=METHODS):
    """Run the shipped case on ``packing``; the case and packing files go to ``workdir``.

    Returns
    -------
    grainpolar.case.CaseResult
    """
    from ..case import load_case, run_case
    from ..io import write_packing

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    write_packing(workdir / "packing.csv", packing)
    (workdir / "case.toml").write_text(case_text())
    case = load_case(workdir / "case.toml")
    return run_case(case, methods=list(methods))


def measure(result) -> dict:
    """The quantities behind the paper's qualitative findings, from the computed fields.

    Regions (x from the centre line, depth from the top of the box, H = 8.1 in):
    *surface under the load* -- the particles that carry the pressure;
    *deep* -- centres in the lower half, x <= 3.5 in, off the base row;
    *below the load* -- x <= 1.33 in (under the load), depth between 0.25 H and 0.75 H.

    Returns
    -------
    dict
    """
    p = result.packing
    x, y = p.centres[:, 0], p.centres[:, 1]
    H = BOX[3] - BOX[1]
    loads = result.case.loads(p)
    surface = loads[0].forces(p)[0]
    deep = (y < BOX[1] + 0.5 * H) & (x <= 3.5) & (y - p.radii > BOX[1] + 2.5 * p.radii.mean())
    depth = BOX[3] - y
    below = (x <= LOAD_WIDTH) & (depth >= 0.25 * H) & (depth <= 0.75 * H)
    region = x <= 3.5
    m = {}
    for k in METHODS:
        if k not in result.results:
            continue
        r = result.results[k]
        ux = r.movements[:, 0]
        s11 = r.stresses[:, 0]
        m[k] = {
            "settlement": result.settlements[k].value,
            "energy": r.energy,
            "surface_ux_mean": float(ux[surface].mean()),
            "deep_ux_mean": float(ux[deep].mean()),
            "ux_rms": float(np.sqrt(np.mean(ux[region] ** 2))),
            "uy_rms": float(np.sqrt(np.mean(r.movements[region, 1] ** 2))),
            "below_s11_mean": float(s11[below].mean()),
            "below_tensile_fraction": float(np.mean(s11[below] > 0)),
            "shear_rms": float(np.sqrt(np.mean(0.25 * (r.stresses[region, 1] + r.stresses[region, 2]) ** 2))),
            "s22_rms": float(np.sqrt(np.mean(r.stresses[region, 3] ** 2))),
        }
    return m


def findings(measured: list[dict]) -> list[dict]:
    """The paper's findings checked on each measured packing (first = the shipped one).

    Returns
    -------
    list of dict
        ``statement``, ``values`` (shipped packing), ``holds`` (shipped packing),
        ``count`` (holds, total).
    """
    checks = [
        (
            "MFEM settles less than the DEM (paper: 0.263 < 0.278 in)",
            lambda m: m["mfem"]["settlement"] < m["dem"]["settlement"],
            lambda m: {"DEM [in]": m["dem"]["settlement"], "MFEM [in]": m["mfem"]["settlement"]},
        ),
        (
            "MFEM without rotation settles less than with rotation (paper: 0.227 < 0.263 in)",
            lambda m: m["mfem-no-rotation"]["settlement"] < m["mfem"]["settlement"],
            lambda m: {"with [in]": m["mfem"]["settlement"], "without [in]": m["mfem-no-rotation"]["settlement"]},
        ),
        (
            "With rotation, surface particles under the load move toward the centre line (mean u1 < 0)",
            lambda m: m["mfem"]["surface_ux_mean"] < 0,
            lambda m: {"MFEM mean u1 [in]": m["mfem"]["surface_ux_mean"], "DEM mean u1 [in]": m["dem"]["surface_ux_mean"]},
        ),
        (
            "With rotation, deep particles move away from the centre line (mean u1 > 0)",
            lambda m: m["mfem"]["deep_ux_mean"] > 0,
            lambda m: {"MFEM mean u1 [in]": m["mfem"]["deep_ux_mean"], "DEM mean u1 [in]": m["dem"]["deep_ux_mean"]},
        ),
        (
            "Without rotation horizontal movements are small in comparison (RMS u1 below half of that with rotation)",
            lambda m: m["mfem-no-rotation"]["ux_rms"] < 0.5 * m["mfem"]["ux_rms"],
            lambda m: {"with [in]": m["mfem"]["ux_rms"], "without [in]": m["mfem-no-rotation"]["ux_rms"]},
        ),
        (
            "A region below the load has tensile horizontal stress with rotation only (mean s11 > 0 there "
            "with rotation, <= 0 without)",
            lambda m: m["mfem"]["below_s11_mean"] > 0 >= m["mfem-no-rotation"]["below_s11_mean"],
            lambda m: {
                "with [lb/in]": m["mfem"]["below_s11_mean"],
                "without [lb/in]": m["mfem-no-rotation"]["below_s11_mean"],
                "tensile share with": m["mfem"]["below_tensile_fraction"],
                "tensile share without": m["mfem-no-rotation"]["below_tensile_fraction"],
            },
        ),
        (
            "Rotation brings more shear stress (RMS symmetric shear with > without)",
            lambda m: m["mfem"]["shear_rms"] > m["mfem-no-rotation"]["shear_rms"],
            lambda m: {"with [lb/in]": m["mfem"]["shear_rms"], "without [lb/in]": m["mfem-no-rotation"]["shear_rms"]},
        ),
        (
            "Vertical stress nearly the same with and without rotation (RMS s22 within 15 %)",
            lambda m: abs(m["mfem"]["s22_rms"] / m["mfem-no-rotation"]["s22_rms"] - 1) < 0.15,
            lambda m: {"with [lb/in]": m["mfem"]["s22_rms"], "without [lb/in]": m["mfem-no-rotation"]["s22_rms"]},
        ),
    ]
    out = []
    for statement, test, values in checks:
        verdicts = [bool(test(m)) for m in measured]
        out.append(
            {
                "statement": statement,
                "values": values(measured[0]),
                "holds": verdicts[0],
                "count": (sum(verdicts), len(verdicts)),
            }
        )
    return out


def _figure_builders(result) -> list:
    """Figs 2-11 as report figure builders (``builder(data)`` -> list of Figure), one per figure.

    They are drawn by :func:`grainpolar.report.case.draw_figures` beside the
    case figures, in the same forked workers.
    """
    from .. import plots
    from ..report.figures import Figure

    p = result.packing
    res = result.results
    dem, mf, nr = res["dem"], res["mfem"], res["mfem-no-rotation"]
    case = result.case

    def builder(name, caption, draw):
        def build(data):
            obj = draw()
            return [Figure(name, getattr(obj, "figure", obj) if not hasattr(obj, "savefig") else obj, caption)]

        build.__name__ = name
        return build

    def packing():
        return plots.plot_packing(p, result.contacts, title=f"Packing: {p.n} disks, {result.contacts.n} contacts")

    def boundary():
        ax = plots.plot_boundary_conditions(p, case.supports(p), case.loads(p), case.side_tolerance)
        row = result.settlements["dem"].row
        ax.plot(*p.centres[row], marker="*", markersize=14, color="crimson", zorder=10,
                label=f"settlement read here (particle {row})")
        ax.legend(loc="lower right", fontsize=8)
        return ax

    def compare(fields, kind):
        return lambda: plots.comparison_figure(p, fields, kind=kind)

    out = [
        builder("fig02_packing", "Fig. 2 - the packing and its contact network.", packing),
        builder("fig03_boundary_conditions", "Fig. 3 - boundary conditions and the strip load (half model); the "
                "star marks the particle whose movement is the settlement.", boundary),
        builder("fig04_mesh", "Fig. 4 - the MFEM mesh: 2 x 2 bicubic elements of 16 nodes over the packing.",
                lambda: plots.plot_mesh(p, mf.mesh)),
        builder("fig05_displacements_dem_mfem", "Fig. 5 - particle displacements, DEM against MFEM (same arrow "
                "scale).", compare({"DEM": dem, "MFEM": mf}, "displacement")),
        builder("fig06_rotations_dem_mfem", "Fig. 6 - particle rotations, DEM against MFEM.",
                compare({"DEM": dem, "MFEM": mf}, "rotation")),
        builder("fig07_displacements_rotation", "Fig. 7 - particle displacements by MFEM with and without rotation.",
                compare({"MFEM with rotation": mf, "MFEM without rotation": nr}, "displacement")),
    ]
    pair = {"with rotation": mf, "without rotation": nr}
    for num, name, q, what in [
        (8, "vertical_stress", "s22", "vertical stress s22"),
        (9, "horizontal_stress", "s11", "horizontal stress s11"),
        (10, "shear_stress", "shear", "shear stress (s12 + s21)/2"),
    ]:
        out.append(builder(f"fig{num:02d}_{name}", f"Fig. {num} - {what} by MFEM with and without rotation "
                           "(tension positive).", compare(pair, q)))
    out.append(builder("fig11_couple_stress", "Fig. 11 - couple stress magnitude |m| = |(m13, m23)|, MFEM and DEM.",
                       compare({"MFEM": mf, "DEM": dem}, "couple")))
    return out


#: The steps ``run`` reports to ``progress`` before the report's own (ParaView, one per figure builder, document).
STEPS = ("packing", "solve (DEM, MFEM, MFEM without rotation)", "findings on more packings")


def run(out_dir, force: bool = False, progress=None, seeds=OTHER_SEEDS) -> dict:
    """Run the example end to end and write everything into ``out_dir`` (atomically).

    The generic part (the case figures, ParaView files, settlement, force
    balance and moduli tables, timings) is
    :func:`grainpolar.report.case.write_case_report`, as for
    ``grainpolar run``; the example adds Figs 2-11, the paper's columns,
    ratios with both support modes, the g_t table, the packing against the
    paper's, the findings and the other seeds.

    Parameters
    ----------
    out_dir : path-like
    force : bool
        Replace an existing non-empty ``out_dir``.
    progress : callable, optional
        ``progress(label, index, total)`` at the start of each step.
    seeds : sequence of int
        The other packings the findings are checked on.

    Returns
    -------
    dict
        ``table`` (settlements), ``ratios``, ``findings``, ``files`` and ``seconds``.
    """
    from .. import __version__
    from ..output import check_output_dir, staged_folder
    from ..report.case import write_case_report
    from ..report.data import ReportData
    from ..results import results_format, summary, write_method_particles, write_summary

    report = progress or (lambda *a: None)
    n0 = len(STEPS)
    t_all = time.perf_counter()
    seconds = {}
    check_output_dir(out_dir, force)
    with staged_folder(out_dir, force) as tmp:
        report(STEPS[0], 0, n0 + 1)
        t0 = time.perf_counter()
        packing = shipped_packing()
        seconds["packing"] = time.perf_counter() - t0

        report(STEPS[1], 1, n0 + 1)
        t0 = time.perf_counter()
        result = solve(packing, tmp)
        seconds["solve"] = time.perf_counter() - t0
        (tmp / "results").mkdir()
        write_method_particles(tmp / "results", result, results_format(result))  # the format summary.json names
        content = summary(result)
        content["case"] = "case.toml"  # beside the results (it was read from the staging folder)

        table = []
        for k in METHODS:
            table.append({
                "method": LABELS[k],
                "settlement [in]": result.settlements[k].value,
                "paper [in]": PAPER[k],
                "load-weighted [in]": result.settlements[k].weighted,
                "DOFs": result.results[k].dofs,
                "residual": result.results[k].residual,
                "seconds": result.results[k].seconds,
            })
        s = {k: result.settlements[k].value for k in METHODS}
        sensitivity = variants(result)
        nodal = next(v for v in sensitivity if v["kinematics"] == "affine" and v["supports"] == "nodes")
        ratios = [
            {"ratio": "MFEM / DEM", "supports": "particles (as the DEM)", "grainpolar": s["mfem"] / s["dem"],
             "paper": PAPER_RATIOS["MFEM / DEM"]},
            {"ratio": "no rotation / rotation", "supports": "particles (as the DEM)",
             "grainpolar": s["mfem-no-rotation"] / s["mfem"], "paper": PAPER_RATIOS["no rotation / rotation"]},
            {"ratio": "MFEM / DEM", "supports": "nodes (the paper's)",
             "grainpolar": nodal["with rotation [in]"] / s["dem"], "paper": PAPER_RATIOS["MFEM / DEM"]},
            {"ratio": "no rotation / rotation", "supports": "nodes (the paper's)",
             "grainpolar": nodal["without rotation [in]"] / nodal["with rotation [in]"],
             "paper": PAPER_RATIOS["no rotation / rotation"]},
        ]
        _write_table(tmp / "settlements.csv", table, ratios)

        report(f"findings on {len(seeds)} more packings", 2, n0 + 1)
        t0 = time.perf_counter()
        measured = [measure(result)]
        others = []
        for sd in seeds:
            r = solve(make_packing(sd), tmp / ".seeds" / f"seed{sd}")
            measured.append(measure(r))
            others.append({"seed": sd, "contacts": r.contacts.n,
                           **{LABELS[k]: r.settlements[k].value for k in METHODS}})
        _remove_tree(tmp / ".seeds")
        found = findings(measured)
        gt_table = gt_sensitivity(result)
        seconds["findings"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        sp = _settlement_particle(result)
        data = ReportData.from_case_result(result, length="in", force="lb")
        info = write_case_report(
            tmp, data,
            progress=lambda label, k, n: report(label, n0 + k, n0 + n),
            title="Chang & Ma (section 4): strip load on a disk packing",
            summary=_summary_text(result, s, ratios),
            findings=[{**f, "unit": "packings"} for f in found],
            tables={"Settlement": table,
                    "Settlement ratios": ratios,
                    "The packing against the paper's": [structure_vs_paper(packing, result.contacts)],
                    "The other packings": others,
                    "MFEM on the paper's mesh: kinematics and supports": sensitivity,
                    "Rotational spring g_t: the ratios over a decade": gt_table},
            figure_builders=_figure_builders(result),
            notes=[
                "The paper gives a radius of 0.25 in; 276 such disks would cover 95.6 % of the 7 x 8.1 in box. "
                "Equal rods placed at random crystallise into hexagonal patches, which is how the paper's 276 rods "
                "make 695 contacts: the shipped packing is near-crystalline (a hexagonal start with 3 % vacancies, "
                "radii within +-0.5 %, jammed), its mean radius "
                f"{packing.radii.mean():.3f} in (solid fraction {packing.solid_fraction:.3f}); its springs join "
                "pairs whose gap is within 5 % of their radius sum (the table of the packing gives the gaps).",
                f"Settlement: the downward movement of particle {sp['row']} (id {sp['id']}), the loaded surface "
                f"particle nearest the centre line (its top {sp['depth [in]']:.3g} in below the box top; it carries "
                f"{sp['load [lb]']:.3g} lb of the pressure).  Beside it, the load-weighted settlement "
                "sum f.u / sum |f| over the loaded particles (work-conjugate to the pressure).",
                "Like with like: the paper's argument for MFEM settling less than the DEM (fewer degrees of "
                "freedom) is a Ritz argument and holds only when both pose the same constraints.  The headline "
                "holds the DEM's supported particles (supports = \"particles\"); the paper's nodal supports sit on "
                "the box sides, about a radius outside those particles, and let the mesh settle more.",
                "The paper's units for G_t are garbled: the no-rotation / rotation ratio depends on g_t (the "
                "sensitivity table), so it is shown over a decade rather than tuned.",
                f"grainpolar {__version__}; seeds: shipped packing {SEED}, others {list(seeds)}.",
            ],
        )
        seconds.update({f"report: {k}": v for k, v in info["seconds"].items()})
        seconds["report"] = time.perf_counter() - t0
        seconds["total"] = time.perf_counter() - t_all

        content["example"] = {"name": "chang-ma", "seed": SEED, "paper": PAPER, "ratios": ratios,
                              "findings": found, "other_seeds": others, "variants": sensitivity,
                              "gt_sensitivity": gt_table, "packing": structure_vs_paper(packing, result.contacts),
                              "settlement_particle": sp, "seconds": seconds}
        write_summary(tmp / "results" / "summary.json", content)
    files = sorted(str(f.relative_to(Path(out_dir).absolute())) for f in Path(out_dir).absolute().rglob("*") if f.is_file())
    return {"table": table, "ratios": ratios, "findings": found, "files": files, "seconds": seconds,
            "packing": {"n": packing.n, "contacts": result.contacts.n}}


def variants(result) -> list[dict]:
    """Settlement of the paper's mesh under both kinematics and both ways of supporting.

    Shows where the difference between MFEM and the DEM comes from: with
    nodal supports the mesh is held on the box sides, about a radius outside
    the DEM's supported particles, and the pressure acts on the mesh edge.
    """
    from ..mfem.method import solve_mfem

    case, p, c = result.case, result.packing, result.contacts
    mesh = result.results["mfem"].mesh
    args = (p, c, case.springs(p), mesh, case.supports(p), case.loads(p))
    row = result.settlements["dem"].row
    rows = []
    for kin in ("affine", "interpolated"):
        for mode in ("nodes", "particles"):
            entry = {"kinematics": kin, "supports": mode}
            for rot, key in ((True, "with rotation [in]"), (False, "without rotation [in]")):
                r = solve_mfem(*args, side_tolerance=case.side_tolerance, kinematics=kin, rotation=rot,
                               support_mode=mode)
                entry[key] = float(-r.movements[row, 1])
            entry["DEM [in]"] = result.settlements["dem"].value
            rows.append(entry)
    return rows


def structure_vs_paper(packing, contacts) -> dict:
    """The packing's statistics beside the paper's (N, contacts, coordination, crystallinity, gaps)."""
    from ..structure import GAP_QUANTILES, crystallinity, gap_quantiles

    q = dict(zip((f"q{100 * v:g}" for v in GAP_QUANTILES), map(float, gap_quantiles(packing, contacts))))
    return {
        "particles": packing.n,
        "paper particles": PAPER_PACKING["particles"],
        "contacts": contacts.n,
        "paper contacts": PAPER_PACKING["contacts"],
        "coordination": 2 * contacts.n / packing.n,
        "paper coordination": PAPER_PACKING["coordination"],
        "crystallinity |psi6|": crystallinity(packing, contacts),
        "mean radius [in]": float(packing.radii.mean()),
        "paper radius [in]": PAPER_PACKING["radius [in]"],
        **{f"gap/(r_i+r_j) {k}": v for k, v in q.items()},
    }


def _settlement_particle(result) -> dict:
    """Where the settlement is read: row, id, depth of its top below the box top, its load."""
    p = result.packing
    st = result.settlements["dem"]
    rows, f = result.case.loads(p)[0].forces(p)
    load = float(np.abs(f[rows == st.row, 1]).sum())
    return {"row": int(st.row), "id": int(p.ids[st.row]), "x [in]": float(p.centres[st.row, 0]),
            "depth [in]": float(BOX[3] - p.centres[st.row, 1] - p.radii[st.row]), "load [lb]": load}


def gt_sensitivity(result, values=GT_VALUES) -> list[dict]:
    """The settlement ratios against the rotational spring g_t, everything else as shipped.

    Returns
    -------
    list of dict
        One row per g_t [lb in/rad]: the three settlements [in] (particle
        supports, as the case) and the two ratios.
    """
    from ..dem import solve_dem
    from ..mfem.method import solve_mfem
    from ..springs import Springs

    case, p, c = result.case, result.packing, result.contacts
    base = case.springs(p)
    mesh = result.results["mfem"].mesh
    row = result.settlements["dem"].row
    common = dict(supports=case.supports(p), loads=case.loads(p), side_tolerance=case.side_tolerance)
    # without rotation w = 0 at every particle: no relative rotation, g_t does no work
    without = float(-result.results["mfem-no-rotation"].movements[row, 1])
    rows = []
    for gt in values:
        springs = Springs(base.kn, base.ks, gt)
        dem = -solve_dem(p, c, springs, **common).movements[row, 1]
        mf = -solve_mfem(p, c, springs, mesh, **common, support_mode="particles", post=False).movements[row, 1]
        rows.append({"g_t [lb in/rad]": gt, "DEM [in]": float(dem), "MFEM [in]": float(mf),
                     "MFEM without rotation [in]": without, "MFEM / DEM": float(mf / dem),
                     "no rotation / rotation": without / float(mf)})
    return rows


def _summary_text(result, s, ratios) -> str:
    p, c = result.packing, result.contacts
    return (
        f"A packing of {p.n} disks with {c.n} contacts (coordination {2 * c.n / p.n:.2f}) in the paper's "
        f"7 in x 8.1 in box carries 75 lb/in on 1.33 in of its surface next to the centre line.  "
        f"Settlement under the load: DEM {s['dem']:.4f} in, MFEM {s['mfem']:.4f} in, MFEM without rotation "
        f"{s['mfem-no-rotation']:.4f} in (paper: 0.278, 0.263, 0.227), with MFEM holding the particles the DEM "
        f"holds.  Ratios MFEM/DEM {ratios[0]['grainpolar']:.3f} (paper 0.946) and no-rotation/rotation "
        f"{ratios[1]['grainpolar']:.3f} (paper 0.863); with the paper's nodal supports "
        f"{ratios[2]['grainpolar']:.3f} and {ratios[3]['grainpolar']:.3f}.\n\nThe findings table checks each of "
        "the paper's qualitative statements on the computed fields of this packing and of five other packings "
        "generated with other seeds."
    )


def _write_table(path: Path, table, ratios) -> None:
    lines = ["quantity,grainpolar,paper"]
    lines += [f"settlement {r['method']} [in],{r['settlement [in]']:.10g},{r['paper [in]']}" for r in table]
    lines += [f"{r['ratio']} ({r['supports']}),{r['grainpolar']:.10g},{r['paper']}" for r in ratios]
    path.write_text("\n".join(lines) + "\n")


def _remove_tree(path: Path) -> None:
    import shutil

    shutil.rmtree(path, ignore_errors=True)
