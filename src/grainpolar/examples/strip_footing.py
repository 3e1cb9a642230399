"""A rough rigid strip footing on a gravity-loaded deposited packing, pushed in under displacement control (half model).

The packing (:mod:`grainpolar.examples.granular`: disks deposited under
gravity, radii 0.4-0.6) fills a box of half-width ``W``; ``x = 0`` is the
symmetry plane (``ux = 0`` and rotation 0), the right side has ``ux = 0``,
the bottom is fixed.  Stage ``gravity``: the weight of every disk (density 1,
``g = 10``), the linear prestress stage then the contact law switched on;
stage ``footing``: a rough rigid footing of half-width ``B/2`` on the top
surface at ``x in [0, B/2]``, pushed down by ``settlement`` (displacement
control).  Both laws (friction 0.5, no tension, rolling resistance 0.1 and
free rolling) are run; the friction angle of each comes from the biaxial
test of the same packing statistics and law (:mod:`grainpolar.examples.biaxial`,
run inside or read from a folder).

Bearing capacity: ``q = load / (B/2)`` (the half model's reaction over its
half-width), ``N_gamma = 2 q_peak / (gamma B)`` with ``B`` the full width and
``gamma = density g n`` (``n`` the packing's bulk solid fraction), next to

* Vesic (1973): ``N_gamma = 2 (N_q + 1) tan phi``,
* Meyerhof (1963): ``N_gamma = (N_q - 1) tan(1.4 phi)``,

with ``N_q = exp(pi tan phi) tan^2(45 deg + phi/2)`` (Prandtl-Reissner).

References
----------
A.S. Vesic, Analysis of ultimate loads of shallow foundations, J. Soil Mech.
Found. Div. ASCE 99 (SM1) (1973) 45-73.
G.G. Meyerhof, Some recent research on the bearing capacity of foundations,
Can. Geotech. J. 1 (1) (1963) 16-26.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from . import biaxial as bx
from . import footing_mfem as fm
from . import granular as gr

__all__ = [
    "FULL",
    "QUICK",
    "SEED",
    "STEPS",
    "bearing",
    "case_text",
    "footing_case",
    "make_packing",
    "n_gamma_classical",
    "run",
]

SEED = 5
#: disks, half-width of the box, footing half-width B/2, settlement / B at the end, steps of the footing stage
FULL = {"n": 5000, "width": 80.0, "half_width": 6.0, "settlement": 0.15, "steps": 40}
QUICK = {"n": 300, "width": 20.0, "half_width": 2.5, "settlement": 0.15, "steps": 30}
RTOL = gr.RTOL

#: The steps ``run`` reports to ``progress``.
STEPS = ("packing", "biaxial (friction angle)", "solve rolling-0.1", "solve rolling-0", "report")


def make_packing(n: int, width: float, seed: int = SEED):
    """``n`` deposited disks (radii 0.4-0.6) in a box of half-width ``width`` (left, right, bottom held)."""
    return gr.deposited_sample(n, width, seed)


def n_gamma_classical(phi_deg: float) -> dict:
    """``N_q``, Vesic's and Meyerhof's ``N_gamma`` for a friction angle [deg]."""
    t = math.tan(math.radians(phi_deg))
    nq = math.exp(math.pi * t) * math.tan(math.radians(45.0 + phi_deg / 2.0)) ** 2
    return {"N_q": nq, "vesic": 2.0 * (nq + 1.0) * t, "meyerhof": (nq - 1.0) * math.tan(math.radians(1.4 * phi_deg))}


def footing_case(packing, eta: float, half_width: float, settlement: float, steps: int,
                 packing_file: str = "packing.csv", out: str = "results", rtol: float = RTOL,
                 geometry: str = "small", stabilize: float = 0.0) -> str:
    """The case file (TOML) of the footing of one law; ``settlement`` is the total [length]."""
    return f"""# Rough rigid strip footing on a deposited packing (grainpolar example strip-footing), half model:
# x = 0 is the symmetry plane.  Friction 0.5, no tension, rolling {eta!r}.
title = "Strip footing, half model, friction 0.5, rolling {eta!r}"

{gr.packing_table(packing, packing_file)}
{gr.law_tables(eta, geometry)}
[[support]]                      # symmetry plane
side = "left"
ux = 0.0
rot = 0.0

[[support]]
side = "right"
ux = 0.0

[[support]]
side = "bottom"
ux = 0.0
uy = 0.0

{gr.solve_tables(rtol, out, geometry, stabilize)}

[[stage]]
name = "gravity"
steps = 2
law = "linear"
release = 4
[[stage.load]]
kind = "gravity"
density = {gr.DENSITY!r}
g = {gr.G!r}

[[stage]]
name = "footing"
steps = {int(steps)}
[stage.footing]
settlement = {settlement!r}
side = "top"
from = 0.0
to = {half_width!r}
rough = true
"""


def case_text(quick: bool = False, geometry: str = "small", stabilize: float = 0.0) -> str:
    """The case file of the first law, full or ``quick`` version, on a ``geometry`` (its packing and box come from ``run``)."""
    from ..packing import Packing

    stabilize = gr.checked_solve_options(geometry, stabilize)
    f = QUICK if quick else FULL
    box = Packing(np.array([[1.0, 1.0]]), np.array([0.5]), np.array([0.0, 0.0, f["width"], 50.0]))
    return footing_case(box, gr.LAWS["rolling-0.1"], f["half_width"], f["settlement"] * 2 * f["half_width"], f["steps"],
                        geometry=geometry, stabilize=stabilize)


def bearing(res, half_width: float, gamma: float) -> dict:
    """The footing curve of a run: ``settlement`` / B, ``q``, ``n_gamma`` (k,) and the peak.

    Returns
    -------
    dict
        ``s_over_b``, ``q``, ``n_gamma`` (from the start of the footing stage:
        0, 0), ``q_peak``, ``n_gamma_peak``, ``settlement_peak``, ``peak_step``,
        ``peak_at_end``, ``final_over_peak``, ``stopped``.
    """
    T = res.steps.table
    on = res.curve_rows()
    B = 2.0 * half_width
    s = np.concatenate([[0.0], T["settlement"][on]])
    q = np.concatenate([[0.0], T["load"][on] / half_width])
    k = int(np.argmax(q))
    ng = 2.0 * q / (gamma * B)
    if not on.any():  # stopped before the footing stage: no curve
        q, ng = np.array([np.nan]), np.array([np.nan])
    return {"s_over_b": s / B, "q": q, "n_gamma": ng, "q_peak": float(q[k]), "n_gamma_peak": float(ng[k]),
            "settlement_peak": float(s[k]), "peak_step": int(T["step"][on][k - 1]) if k > 0 else 0,
            "peak_at_end": k == q.size - 1, "final_over_peak": float(q[-1] / q[k]) if q[k] > 0 else float("nan"),
            "stopped": res.steps.stopped}


def _figure(fig_dir: Path, curves: dict, classical: dict) -> list:
    from ..plots import save_figure
    from ..report.figures import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.6, 4.4), layout="constrained")
    for (label, c), colour in zip(curves.items(), ("tab:blue", "tab:orange")):
        ax.plot(c["s_over_b"], c["n_gamma"], "-o", ms=2.5, color=colour,
                label=f"{label}: peak N_gamma {c['n_gamma_peak']:.3g}")
        k = int(np.argmax(c["n_gamma"]))
        ax.plot([c["s_over_b"][k]], [c["n_gamma"][k]], "k*", ms=9)
        cl = classical[label]
        ax.axhline(cl["vesic"], color=colour, ls="--", lw=0.9, label=f"Vesic, phi {cl['phi_deg']:.1f}: {cl['vesic']:.3g}")
        ax.axhline(cl["meyerhof"], color=colour, ls=":", lw=0.9, label=f"Meyerhof: {cl['meyerhof']:.3g}")
    ax.set_xlabel("settlement / B")
    ax.set_ylabel("2 q / (gamma B)")
    ax.legend(fontsize="small")
    ax.set_title("Strip footing: bearing pressure against settlement", fontsize="medium")
    paths = save_figure(fig, fig_dir / "footing_curves")
    plt.close(fig)
    return [(paths, ("Bearing pressure q (the half model's reaction over B/2) as 2 q / (gamma B) against settlement / B "
             "for both laws, one point per converged step; the stars mark the peaks (N_gamma), the dashed and dotted "
             "lines the classical N_gamma of Vesic (1973) and Meyerhof (1963) for the friction angle of the biaxial "
             "test of the same law."))]


def _law_figures(tmp: Path, label: str) -> list:
    """The mechanism, rotation field and contact states of a law's folder, for the example's page."""
    captions = {"mechanism_dem": "failure mechanism (movement increment of the peak step)",
                "field_rot": "rotation field at the end (shear bands)",
                "contact_states_peak_dem": "contact states at the peak (stick, slip, open, rolling)",
                "contact_states_dem": "contact states at the end"}
    out = []
    for name, what in captions.items():
        png = tmp / label / "figures" / f"{name}.png"
        if png.is_file():
            out.append((png, f"{label}: {what}."))
    return out


def run(out_dir, force: bool = False, progress=None, quick: bool = False, biaxial=None, n: int | None = None,
        width: float | None = None, half_width: float | None = None, steps: int | None = None,
        settlement: float | None = None, biaxial_options: dict | None = None, law_reports: bool = True, laws=None,
        rtol: float | None = None, mfem=None, geometry: str = "small", stabilize: float = 0.0) -> dict:
    """Run the footing of both laws (and the biaxial test for their friction angles) into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
    force : bool
    progress : callable, optional
        ``progress(label, index, total)``.
    quick : bool
        The quick version (:data:`QUICK`, and the biaxial's quick) instead of :data:`FULL`.
    biaxial : path-like, optional
        A ``grainpolar example biaxial`` output folder to read the friction
        angles from; default: run the biaxial test (its quick version with
        ``quick``) into ``out_dir/biaxial``.
    n, width, half_width, steps, settlement : optional
        Override the version's disks, box half-width, footing half-width B/2,
        footing steps and settlement / B (the tests run a tiny one).
    biaxial_options : dict, optional
        Keyword arguments of :func:`grainpolar.examples.biaxial.run` (``n``,
        ``steps``, ``strain``, ``law_reports``) when it is run here.
    law_reports : bool
        Each law's folder with its figures and report (False: its results only, faster).
    laws : sequence of str, optional
        Labels of :data:`grainpolar.examples.granular.LAWS` to run (default both).
    rtol : float, optional
        Equilibrium tolerance of every step (default :data:`RTOL`).
    mfem : sequence of (nx, ny, order), optional
        Meshes of the MFEM study on each law's path (default
        :data:`~grainpolar.examples.footing_mfem.MESHES`, quick:
        ``QUICK_MESHES``); empty: none.
    geometry : {"small", "updated"}
        The DEM's contacts on the packing as given (default), or rebuilt at the moved packing after
        each step with pairs within :data:`~grainpolar.examples.granular.REACH_UPDATED` watched (the
        biaxial test too; a ``biaxial`` folder must be of the same geometry).  MFEM stays on the
        packing's geometry.
    stabilize : float
        ``[solve] stabilize`` of the DEM runs (the biaxial test's too): dashpots of ``stabilize`` x the springs
        on each contact, so that a particle that loses its equilibrium moves slowly instead of stopping the
        run (default 0: static steps).  MFEM's steps stay static.

    Returns
    -------
    dict
        ``laws`` (label -> q_peak, n_gamma_peak, phi_deg, vesic, meyerhof,
        ...), ``table``, ``lines``, ``files``, ``seconds``.

    Raises
    ------
    OutputError
        ``out_dir`` cannot take the results.
    InputFileError
        ``biaxial`` is not a biaxial output folder.
    """
    from ..io import write_packing
    from ..output import check_output_dir, staged_folder
    from ..report.document import Section, packing_statistics, write_report

    version = gr.version_of(QUICK if quick else FULL, n=n, width=width, half_width=half_width, steps=steps,
                            settlement=settlement)
    chosen = gr.chosen_laws(laws)
    report = progress or (lambda *a: None)
    total = len(STEPS)
    seconds = {}
    t_all = time.perf_counter()
    check_output_dir(out_dir, force)
    stabilize = gr.checked_solve_options(geometry, stabilize)
    phis = bx.read_result(biaxial, geometry) if biaxial is not None else None
    if phis is not None and not set(chosen) <= set(phis):
        from ..errors import InputFileError

        msg = f"the biaxial run has the laws {sorted(phis)}, expected {sorted(chosen)}"
        raise InputFileError(Path(biaxial) / "summary.json", msg)
    with staged_folder(out_dir, force) as tmp:
        report(STEPS[0], 0, total)
        t0 = time.perf_counter()
        packing = make_packing(int(version["n"]), float(version["width"]))
        write_packing(tmp / "packing.csv", packing)
        fraction = gr.bulk_solid_fraction(packing)
        gamma = gr.DENSITY * gr.G * fraction
        seconds["packing"] = time.perf_counter() - t0

        report(STEPS[1], 1, total)
        t0 = time.perf_counter()
        if phis is None:
            bres = bx.run(tmp / "biaxial", quick=quick, laws=list(chosen), geometry=geometry, stabilize=stabilize,
                          **(biaxial_options or {}))
            phis = bres["laws"]
            source = "the biaxial test run here (`biaxial/`" + (", quick version)" if quick else ")")
        else:
            source = f"the biaxial folder {biaxial}"
        seconds["biaxial"] = time.perf_counter() - t0

        b = float(version["half_width"])
        B = 2.0 * b
        curves, runs, classical = {}, {}, {}
        meshes = (fm.QUICK_MESHES if quick else fm.MESHES) if mfem is None else tuple(mfem)
        mfem_rows, mfem_figures = [], []
        (tmp / "cases").mkdir()
        for k, (label, eta) in enumerate(chosen.items()):
            report(STEPS[2 + k], 2 + k, total)
            t0 = time.perf_counter()
            path = tmp / "cases" / f"{label}.toml"
            path.write_text(footing_case(packing, eta, b, version["settlement"] * B, version["steps"],
                                         "../packing.csv", label, RTOL if rtol is None else rtol, geometry, stabilize))
            runs[label] = gr.run_law_case(path, tmp / label, report=law_reports)
            curves[label] = bearing(runs[label].results["dem"], b, gamma)
            phi = float(phis[label]["phi_deg"])
            classical[label] = {"phi_deg": phi, **n_gamma_classical(phi)}
            seconds[f"solve {label}"] = time.perf_counter() - t0
            if meshes:  # MFEM on the same law and stages, mesh by mesh (issue 14)
                dem = runs[label].results["dem"]
                dem_curve = fm.curve(dem.steps.table, dem.footing_stages[0], b)
                rows, m_curves = fm.mesh_study(runs[label], tmp / label, meshes, b, dem_curve,
                                               seconds[f"solve {label}"])
                mfem_rows += [{"law": label, **r} for r in rows]
                mfem_figures += fm.study_figure(tmp / "figures", label, dem_curve, m_curves, B)

        report(STEPS[4], 4, total)
        t0 = time.perf_counter()
        figures = _figure(tmp / "figures", curves, classical)
        for label in chosen:
            figures += _law_figures(tmp, label)
        figures += mfem_figures
        table = []
        for label, eta in chosen.items():
            c, cl = curves[label], classical[label]
            table.append({"law": f"friction {gr.FRICTION}, rolling {eta:g}", "q_peak": c["q_peak"],
                          "settlement at peak / B": c["settlement_peak"] / B, "N_gamma": c["n_gamma_peak"],
                          "phi (biaxial) [deg]": cl["phi_deg"], "N_gamma Vesic": cl["vesic"],
                          "N_gamma Meyerhof": cl["meyerhof"], "final / peak load": c["final_over_peak"],
                          "steps": len(runs[label].results["dem"].steps.table),
                          "seconds": seconds[f"solve {label}"]})
        stops = [f"{lb}: {c['stopped']}" for lb, c in curves.items() if c["stopped"]]
        r01, r0 = curves.get("rolling-0.1"), curves.get("rolling-0")
        change = "" if r01 is None or r0 is None else (f"Rolling resistance 0.1 against free rolling: peak q {r01['q_peak']:.4g} against {r0['q_peak']:.4g} "
                  f"({r01['q_peak'] / r0['q_peak']:.2f} x), friction angle {classical['rolling-0.1']['phi_deg']:.1f} "
                  f"against {classical['rolling-0']['phi_deg']:.1f} deg." if r0["q_peak"] > 0 else
                  "Free rolling carried no footing load (see the stop reason).")
        W, H = float(packing.box[2]), float(packing.box[3])
        write_report(
            tmp, "Rough strip footing on a deposited packing (half model)",
            summary=(f"{packing.n} deposited disks (radii 0.4-0.6) in a half model {W:.3g} wide and {H:.3g} deep "
                     f"(bulk solid fraction {fraction:.3f}, gamma = {gamma:.4g}) under their weight; a rough rigid "
                     f"footing of half-width B/2 = {b:g} pushed down to settlement {version['settlement']:g} B in "
                     f"{version['steps']} steps.  N_gamma = 2 q_peak / (gamma B): " +
                     ", ".join(f"{r['law']} {r['N_gamma']:.3g} (Vesic {r['N_gamma Vesic']:.3g}, Meyerhof "
                               f"{r['N_gamma Meyerhof']:.3g} for phi {r['phi (biaxial) [deg]']:.1f} deg)"
                               for r in table) + ".\n\n" + change),
            tables={"Bearing capacity": table, **({"MFEM against the DEM (same law and stages)": mfem_rows}
                                                   if mfem_rows else {})},
            packing=packing_statistics(packing), figures=figures,
            timings={k: round(v, 2) for k, v in seconds.items()},
            notes=[f"Friction angles from {source}.",
                   ("N_q = exp(pi tan phi) tan^2(45 deg + phi/2); Vesic (1973): N_gamma = 2 (N_q + 1) tan phi; "
                   "Meyerhof (1963): N_gamma = (N_q - 1) tan(1.4 phi)."),
                   ("The contact states are drawn at the peak and at the last converged step (one map where the "
                   "peak is the last step, final / peak load = 1); the rotation field is the last step's."),
                   "Each law's folder (" + ", ".join(f"`{lb}/`" for lb in chosen) + ") is the output of "
                   "`grainpolar run` on its case file (`cases/`)."] + (["Stopped early: " + "; ".join(stops)]
                                                                       if stops else []),
            sections=[Section("Set-up", text=(
                "Symmetry plane x = 0: ux = 0 and rotation 0; right side ux = 0; bottom fixed.  Contacts found "
                f"at a gap tolerance of {gr.CONTACT_TOLERANCE}, {gr.geometry_text(geometry, stabilize)}; disks "
                "with fewer than 3 contacts off the supports are left out of the deposit (the top layer rests on "
                f"two); every step in equilibrium to a relative out-of-balance {RTOL if rtol is None else rtol:g}."))],
        )
        seconds["report"] = time.perf_counter() - t0
        seconds["total"] = time.perf_counter() - t_all
        laws = {lb: {"rolling": chosen[lb], **classical[lb],
                     **{k: v for k, v in curves[lb].items() if k not in ("s_over_b", "q", "n_gamma")}}
                for lb in chosen}
        summary = {"example": "strip-footing", "quick": bool(quick), "geometry": geometry, "stabilize": stabilize,
                   "version": version, "seed": SEED,
                   "n": packing.n, "width": W, "height": H, "solid_fraction": fraction, "gamma": gamma,
                   "seconds": seconds, "laws": laws, "mfem": mfem_rows}
        (tmp / "summary.json").write_text(json.dumps(gr.json_ready(summary), indent=2) + "\n")
    root = Path(out_dir).absolute()
    files = sorted(str(f.relative_to(root)) for f in root.rglob("*") if f.is_file())
    lines = [f"{r['law']}: q_peak {r['q_peak']:.4g} at settlement {r['settlement at peak / B']:.3g} B, N_gamma "
             f"{r['N_gamma']:.3g} (Vesic {r['N_gamma Vesic']:.3g}, Meyerhof {r['N_gamma Meyerhof']:.3g}, phi "
             f"{r['phi (biaxial) [deg]']:.1f} deg), final/peak {r['final / peak load']:.3f} ({r['steps']} steps, "
             f"{r['seconds']:.1f} s)" for r in table]
    lines += [f"{r['law']}: MFEM {r['mesh']}{'' if r['rotation'] else ', no rotation'}: " +
              (f"q_peak {r['q_peak']:.4g} ({_against_dem(r['q_peak / DEM'])}), {r['seconds']:.1f} s"
               if r["seconds"] is not None else str(r["stopped"])) for r in mfem_rows]
    lines += [f"stopped early: {s}" for s in stops]
    lines.append(f"{len(files)} files written to {out_dir} in {seconds['total']:.1f} s")
    if geometry != "small" or stabilize > 0:
        lines.insert(0, f"geometry: {gr.geometry_text(geometry, stabilize)}")
    return {"laws": laws, "table": table, "lines": lines, "files": files, "seconds": seconds}


def _against_dem(ratio) -> str:
    """The MFEM peak over the DEM's, or why there is none (a DEM that stopped before its footing stage)."""
    if ratio is None or not np.isfinite(ratio):
        return "the DEM has no footing load to compare with"
    return f"{ratio:.2f} x the DEM's"
