"""Biaxial compression of a deposited sample: the macroscopic friction angle of the footing's packing.

A sample of disks deposited under gravity (:mod:`grainpolar.examples.granular`:
the generator, radii, springs and laws of ``strip-footing``), about twice as
high as wide, is

1. confined by a pressure ``sigma_3`` on its right side and its top (stage
   ``confine``: the linear prestress stage, ``law = "linear"``, then the
   contact law switched on, the top particles held in place by the platen
   during the switch-on: under the pressure alone some of them have no
   equilibrium once the law is on and run away); the left side has ``ux = 0``, the bottom is fixed (``ux = uy = 0``: with
   ``uy = 0`` alone bottom disks of small samples slide off at the switch-on);
2. compressed by a rigid smooth platen over the whole top, pushed down by
   ``strain * H`` (displacement control, ``rough = false``), ``sigma_3`` kept
   on the right side (stage ``compress``).

The platen's reaction over the width is ``sigma_1 - sigma_3`` (the reaction
counts what the platen adds to the confining pressure its particles carry),
so ``sigma_1 = sigma_3 + load / W``; the axial strain is the platen's
movement over the height ``H``.  At the peak of ``sigma_1 / sigma_3`` the
macroscopic friction angle is ``phi = asin((s1 - s3) / (s1 + s3))``.  Both
laws (friction 0.5 with rolling resistance 0.1 and with free rolling) are run.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from . import granular as gr

__all__ = [
    "FULL",
    "QUICK",
    "SEED",
    "STEPS",
    "biaxial_case",
    "case_text",
    "make_packing",
    "read_result",
    "run",
    "stress_strain",
]

SEED = 11
SIGMA3 = 100.0  # confining pressure [force/length]
ASPECT = 2.0  # height / width
#: size and path of the full and quick versions: disks, axial strain at the end, steps of the compression
FULL = {"n": 1200, "strain": 0.03, "steps": 30}
QUICK = {"n": 200, "strain": 0.02, "steps": 10}
RTOL = gr.RTOL

#: The steps ``run`` reports to ``progress``.
STEPS = ("packing", "solve rolling-0.1", "solve rolling-0", "report")


def make_packing(n: int, seed: int = SEED):
    """``n`` deposited disks (radii 0.4-0.6) in a box about half as wide as high (left and bottom held)."""
    return gr.deposited_sample(n, gr.width_for(n, ASPECT), seed, held_sides=("left", "bottom"))


def biaxial_case(packing, eta: float, strain: float, steps: int, packing_file: str = "packing.csv",
                 out: str = "results", rtol: float = RTOL, geometry: str = "small", stabilize: float = 0.0) -> str:
    """The case file (TOML) of the biaxial test of one law on ``packing``."""
    W, H = float(packing.box[2]), float(packing.box[3])
    return f"""# Biaxial compression of a deposited sample (grainpolar example biaxial): friction 0.5, rolling {eta!r}.
# Stage 1: sigma_3 = {SIGMA3!r} on the right side and the top (linear prestress, then the law switched on);
# stage 2: a smooth rigid platen over the whole top pushed down by {strain!r} x H, sigma_3 kept on the right.
title = "Biaxial compression, friction 0.5, rolling {eta!r}"

{gr.packing_table(packing, packing_file)}
{gr.law_tables(eta, geometry)}
{gr.solve_tables(rtol, out, geometry, stabilize)}
[[stage]]
name = "confine"
steps = 2
law = "linear"
release = 4
[[stage.load]]
kind = "pressure"
side = "right"
value = {SIGMA3!r}
[[stage.load]]
kind = "pressure"
side = "top"
value = {SIGMA3!r}
[[stage.support]]
side = "left"
ux = 0.0
[[stage.support]]
side = "bottom"
ux = 0.0
uy = 0.0
[stage.footing]                  # the platen, held where it is: the top particles cannot fall into the sample
settlement = 0.0
side = "top"
from = 0.0
to = {W!r}
rough = false

[[stage]]
name = "compress"
steps = {int(steps)}
[[stage.support]]
side = "left"
ux = 0.0
[[stage.support]]
side = "bottom"
ux = 0.0
uy = 0.0
[stage.footing]
settlement = {strain * H!r}
side = "top"
from = 0.0
to = {W!r}
rough = false
"""


def case_text(quick: bool = False, geometry: str = "small", stabilize: float = 0.0) -> str:
    """The case file of the first law, full or ``quick`` version, on a ``geometry`` (its packing and box come from ``run``)."""
    from ..packing import Packing

    stabilize = gr.checked_solve_options(geometry, stabilize)
    cfg = QUICK if quick else FULL
    W = gr.width_for(cfg["n"], ASPECT)
    box = Packing(np.array([[W / 2, W]]), np.array([0.5]), np.array([0.0, 0.0, W, ASPECT * W]))
    return biaxial_case(box, gr.LAWS["rolling-0.1"], cfg["strain"], cfg["steps"], geometry=geometry, stabilize=stabilize)


def stress_strain(res, packing) -> dict:
    """The stress-strain curve of a biaxial run and its peak.

    Returns
    -------
    dict
        ``strain`` (k,), ``ratio`` (k,) = sigma_1 / sigma_3 (from the start of
        the compression: strain 0, ratio 1), ``peak_ratio``, ``peak_strain``,
        ``sigma1``, ``phi_deg`` at the peak, ``peak_at_end``, ``stopped``.
        A run that stopped before the compression, or stopped while the
        ratio still rose, has no angle (NaN).
    """
    W, H = float(packing.box[2]), float(packing.box[3])
    T = res.steps.table
    on = T["stage"] == 1
    if not on.any():  # stopped before the compression: no curve, no angle
        nan = float("nan")
        return {"strain": np.zeros(1), "ratio": np.full(1, nan), "peak_ratio": nan, "peak_strain": nan,
                "sigma1": nan, "phi_deg": nan, "peak_at_end": True, "stopped": res.steps.stopped}
    start = np.flatnonzero(T["stage"] == 0)[-1]  # the confined state
    strain = np.concatenate([[0.0], T["settlement"][on] / H])
    s1 = SIGMA3 + np.concatenate([[T["load"][start]], T["load"][on]]) / W
    ratio = s1 / SIGMA3
    k = int(np.argmax(ratio))
    phi = math.degrees(math.asin((s1[k] - SIGMA3) / (s1[k] + SIGMA3)))
    if res.steps.stopped and k == ratio.size - 1:  # stopped while still rising: no peak, no angle
        phi = float("nan")
    return {"strain": strain, "ratio": ratio, "peak_ratio": float(ratio[k]), "peak_strain": float(strain[k]),
            "sigma1": float(s1[k]), "phi_deg": phi, "peak_at_end": k == ratio.size - 1, "stopped": res.steps.stopped}


def _figure(fig_dir: Path, curves: dict) -> list:
    from ..plots import save_figure
    from ..report.figures import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    for label, c in curves.items():
        ax.plot(100 * c["strain"], c["ratio"], "-o", ms=2.5, label=f"{label}: peak {c['peak_ratio']:.3g}, "
                f"phi {c['phi_deg']:.1f} deg")
        ax.plot([100 * c["peak_strain"]], [c["peak_ratio"]], "k*", ms=9)
    ax.set_xlabel("axial strain [%]")
    ax.set_ylabel("sigma_1 / sigma_3")
    ax.legend(fontsize="small")
    ax.set_title(f"Biaxial compression, sigma_3 = {SIGMA3:g}", fontsize="medium")
    paths = save_figure(fig, fig_dir / "stress_strain")
    plt.close(fig)
    return [(paths, ("Stress ratio sigma_1 / sigma_3 against the axial strain, one point per converged step, both "
             "laws; the star marks the peak."))]


def run(out_dir, force: bool = False, progress=None, quick: bool = False, n: int | None = None,
        steps: int | None = None, strain: float | None = None, law_reports: bool = True, laws=None,
        rtol: float | None = None, geometry: str = "small", stabilize: float = 0.0) -> dict:
    """Run the biaxial test of both laws and write everything into ``out_dir`` (atomically).

    Parameters
    ----------
    out_dir : path-like
    force : bool
        Replace an existing output folder that grainpolar wrote.
    progress : callable, optional
        ``progress(label, index, total)``.
    quick : bool
        The quick version (:data:`QUICK`) instead of :data:`FULL`.
    n, steps, strain : optional
        Override the version's number of disks, compression steps and final
        axial strain (the tests run a tiny sample).
    law_reports : bool
        Each law's folder with its figures and report (False: its results only, faster).
    laws : sequence of str, optional
        Labels of :data:`grainpolar.examples.granular.LAWS` to run (default both).
    rtol : float, optional
        Equilibrium tolerance of every step (default :data:`RTOL`).
    geometry : {"small", "updated"}
        The contacts on the packing as given (default), or rebuilt at the moved packing after
        each step with pairs within :data:`~grainpolar.examples.granular.REACH_UPDATED` watched.
    stabilize : float
        ``[solve] stabilize`` of the DEM runs: dashpots of ``stabilize`` x the springs on each contact, so that
        a particle that loses its equilibrium moves slowly instead of stopping the run (default 0: static steps).

    Returns
    -------
    dict
        ``laws`` (label -> peak_ratio, peak_strain, sigma1, phi_deg, ...),
        ``table``, ``lines`` (what the CLI prints), ``files``, ``seconds``.

    Raises
    ------
    OutputError
        ``out_dir`` cannot take the results (exists and is not empty without
        ``force``, or its parent is a file).
    """
    from ..io import write_packing
    from ..output import check_output_dir, staged_folder
    from ..report.document import Section, packing_statistics, write_report

    version = gr.version_of(QUICK if quick else FULL, n=n, steps=steps, strain=strain)
    chosen = gr.chosen_laws(laws)
    stabilize = gr.checked_solve_options(geometry, stabilize)
    report = progress or (lambda *a: None)
    total = len(STEPS)
    seconds = {}
    t_all = time.perf_counter()
    check_output_dir(out_dir, force)
    with staged_folder(out_dir, force) as tmp:
        report(STEPS[0], 0, total)
        t0 = time.perf_counter()
        packing = make_packing(int(version["n"]))
        write_packing(tmp / "packing.csv", packing)
        seconds["packing"] = time.perf_counter() - t0
        curves, runs = {}, {}
        for k, (label, eta) in enumerate(chosen.items()):
            report(STEPS[1 + k], 1 + k, total)
            t0 = time.perf_counter()
            (tmp / "cases").mkdir(exist_ok=True)
            path = tmp / "cases" / f"{label}.toml"
            path.write_text(biaxial_case(packing, eta, version["strain"], version["steps"], "../packing.csv", label,
                                         RTOL if rtol is None else rtol, geometry, stabilize))
            res = gr.run_law_case(path, tmp / label, report=law_reports)
            runs[label] = res
            curves[label] = stress_strain(res.results["dem"], packing)
            seconds[f"solve {label}"] = time.perf_counter() - t0
        report(STEPS[3], 3, total)
        t0 = time.perf_counter()
        figures = _figure(tmp / "figures", curves)
        table = [{"law": f"friction {gr.FRICTION}, rolling {eta:g}", "peak sigma_1/sigma_3": curves[lb]["peak_ratio"],
                  "axial strain at peak [%]": 100 * curves[lb]["peak_strain"], "phi [deg]": curves[lb]["phi_deg"],
                  "peak at the last step": "yes" if curves[lb]["peak_at_end"] else "no",
                  "steps": len(runs[lb].results["dem"].steps.table),
                  "seconds": seconds[f"solve {lb}"]} for lb, eta in chosen.items()]
        stops = [f"{lb}: {c['stopped']}" for lb, c in curves.items() if c["stopped"]]
        W, H = float(packing.box[2]), float(packing.box[3])
        write_report(
            tmp, "Biaxial compression of a deposited sample",
            summary=(f"{packing.n} deposited disks (radii 0.4-0.6) in a {W:.3g} x {H:.3g} sample, confined by "
                     f"sigma_3 = {SIGMA3:g} on the right side and the top, compressed by a smooth rigid platen to "
                     f"{100 * version['strain']:.3g} % axial strain in {version['steps']} steps.  Friction angle at "
                     "the peak, phi = asin((s1 - s3)/(s1 + s3)): " +
                     ", ".join(f"{lb} {c['phi_deg']:.1f} deg" for lb, c in curves.items()) + "."),
            tables={"Peak and friction angle": table},
            packing=packing_statistics(packing), figures=figures,
            timings={k: round(v, 2) for k, v in seconds.items()},
            notes=["Each law's folder (" + ", ".join(f"`{lb}/`" for lb in chosen) + ") is the output of "
                   "`grainpolar run` on its case file (`cases/`): steps, contacts, load-settlement curve (platen "
                   "reaction against its movement), contact states, failure mechanism and fields.",
                   ("sigma_1 = sigma_3 + reaction / W: the platen's reaction counts what it adds to the confining "
                   "pressure on its particles.")] + (["Stopped early: " + "; ".join(stops)] if stops else []),
            sections=[Section("Set-up", text="Left side ux = 0, bottom fixed (ux = uy = 0), rotations free; contacts found "
                              f"at a gap tolerance of {gr.CONTACT_TOLERANCE}, {gr.geometry_text(geometry, stabilize)}; "
                              "equilibrium of every step to a relative out-of-balance "
                              f"{RTOL if rtol is None else rtol:g}.")],
        )
        seconds["report"] = time.perf_counter() - t0
        seconds["total"] = time.perf_counter() - t_all
        summary = {"example": "biaxial", "quick": bool(quick), "geometry": geometry, "stabilize": stabilize,
                   "version": version, "seed": SEED,
                   "sigma3": SIGMA3,
                   "n": packing.n, "width": W, "height": H, "seconds": seconds,
                   "laws": {lb: {"rolling": chosen[lb], **{k: v for k, v in c.items() if k not in ("strain", "ratio")}}
                            for lb, c in curves.items()}}
        (tmp / "summary.json").write_text(json.dumps(gr.json_ready(summary), indent=2) + "\n")
    root = Path(out_dir).absolute()
    files = sorted(str(f.relative_to(root)) for f in root.rglob("*") if f.is_file())
    lines = [f"{r['law']}: peak sigma_1/sigma_3 {r['peak sigma_1/sigma_3']:.3f} at {r['axial strain at peak [%]']:.2f} % "
             f"axial strain, phi {r['phi [deg]']:.1f} deg ({r['steps']} steps, {r['seconds']:.1f} s)" for r in table]
    lines += [f"stopped early: {s}" for s in stops]
    lines.append(f"{len(files)} files written to {out_dir} in {seconds['total']:.1f} s")
    if geometry != "small" or stabilize > 0:
        lines.insert(0, f"geometry: {gr.geometry_text(geometry, stabilize)}")
    return {"laws": summary["laws"], "table": table, "lines": lines, "files": files, "seconds": seconds}


def read_result(folder, geometry: str | None = None) -> dict:
    """The ``laws`` of a biaxial output folder's ``summary.json`` (label -> phi_deg, peak_ratio, ...).

    ``geometry``: the contact geometry the run must have been on (a summary without one is "small").

    Raises
    ------
    InputFileError
        The folder holds no biaxial ``summary.json``, or one of another geometry.
    """
    from ..errors import InputFileError

    path = Path(folder) / "summary.json"
    try:
        content = json.loads(path.read_text())
        laws = content["laws"]
        for lb in laws:
            laws[lb]["phi_deg"] = float("nan") if laws[lb]["phi_deg"] is None else float(laws[lb]["phi_deg"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        msg = f"expected the summary.json of a 'grainpolar example biaxial' folder ({exc})"
        raise InputFileError(path, msg) from exc
    found = content.get("geometry", "small")
    if geometry is not None and found != geometry:
        msg = (f"the biaxial run is on the {found!r} geometry, expected {geometry!r} (run it with "
               f"'grainpolar example biaxial --geometry {geometry}')")
        raise InputFileError(path, msg)
    return laws
