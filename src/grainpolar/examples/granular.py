"""Shared set-up of the nonlinear examples ``biaxial`` and ``strip-footing``.

Both examples use the same packing statistics (disks deposited under gravity
by :func:`grainpolar.generate.deposited_disks`, radii uniform in
[0.4, 0.6]), the same springs and the same two contact laws (friction 0.5,
no tension, with rolling resistance ``eta = 0.1`` and with free rolling
``eta = 0``; neighbours within :data:`REACH` become contacts when their gap
closes), so the friction angle measured by the biaxial test is that of the
footing's packing.  Each law's run is a case file (``[contact]`` and
``[[stage]]`` tables) solved by :func:`grainpolar.case.run_case` and written
by :func:`grainpolar.cases.outputs.write_stepped_results` with its report,
as ``grainpolar run`` does.

Units: lengths in radii of order 0.5, forces per unit thickness (2D); the
springs ``k_n = 1e5``, ``k_s = 4e4`` [force/length], ``g_t = 1e3``
[force length/rad]; density 1 [mass/area], ``g = 10``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError

__all__ = [
    "CONTACT_TOLERANCE",
    "DENSITY",
    "FRICTION",
    "GT",
    "KN",
    "KS",
    "LAWS",
    "RADII",
    "SIDE_TOLERANCE",
    "G",
    "bulk_solid_fraction",
    "chosen_laws",
    "checked_solve_options",
    "checked_stabilize",
    "version_of",
    "deposited_sample",
    "json_ready",
    "law_tables",
    "geometry_text",
    "reach_for",
    "packing_table",
    "solve_tables",
    "run_law_case",
    "width_for",
]

RADII = (0.4, 0.6)
KN, KS, GT = 1e5, 4e4, 1e3
FRICTION = 0.5
#: law label -> rolling coefficient eta (0: the rolling moment is always zero, free rolling)
LAWS = {"rolling-0.1": 0.1, "rolling-0": 0.0}
#: pairs within (1 + REACH)(r_i + r_j) become contacts when their gap closes: on the fixed network the
#: 1000-disk deposited footing pushed disks through neighbours by up to 1.7 radii (docs/verification.md)
REACH = 0.1
#: the contact geometries the examples run on (``--geometry``): the packing's as given (default), or rebuilt at
#: the moved packing after each step (``[solve] geometry = "updated"``)
GEOMETRIES = ("small", "updated")
#: the reach on the updated geometry: with 0.1 the quick strip footing's packing lost its support under the
#: footing (pairs that would meet were not watched; its load fell to nothing past a peak of 563); 0.5 and 1.0
#: agree within 0.5 % (q 3088 and 3082 at 0.145 B, biaxial phi 38.7 and 38.5 degrees; docs/performance.md)
REACH_UPDATED = 0.5
DENSITY, G = 1.0, 10.0
CONTACT_TOLERANCE = 0.01
SIDE_TOLERANCE = 0.05
#: equilibrium tolerance of every step (1e-6 stalled the full biaxial at 1.6e-5) and solves a step may take
RTOL = 1e-5
MAX_ITER = 80
#: particles that may be detached: with free rolling 9 of 300 deposited disks (3 %) cannot stand at the switch-on
MAX_DETACHED = 0.05
#: the solid fraction deposited_disks gives in the bulk (its docstring), used to size boxes
_PHI_BULK = 0.8
_MEAN_R2 = (RADII[0] ** 2 + RADII[0] * RADII[1] + RADII[1] ** 2) / 3.0  # E[r^2] for r uniform in RADII


def width_for(n: int, aspect: float) -> float:
    """Box width [length] for ``n`` deposited disks to stand ``aspect`` times as high as wide."""
    return math.sqrt(n * math.pi * _MEAN_R2 / (_PHI_BULK * aspect))


def deposited_sample(n: int, width: float, seed: int, held_sides=("left", "right", "bottom")):
    """``n`` disks deposited in a box of ``width``, less those that the stepping would leave out.

    A deposited disk rests on two below, so the top layer has two contacts.
    With a nonlinear law :func:`grainpolar.stepping.solve_steps` leaves out a
    particle with fewer than 3 contacts that no support holds (a disk on two
    contacts is a mechanism as soon as one slides); this removes them here,
    repeatedly, so that the shipped ``packing.csv`` is the packing solved.
    Particles on ``held_sides`` (within ``SIDE_TOLERANCE`` diameters) stay.

    Returns
    -------
    Packing
        Box ``(0, 0, width, top)``, ``top`` the highest disk's top.
    """
    from ..contacts import detect_contacts
    from ..generate import RadiusDistribution, deposited_disks
    from ..packing import Packing

    p = deposited_disks(n, width, radii=RadiusDistribution.uniform(*RADII), seed=seed)
    x, r = p.centres, p.radii
    gap = {"left": x[:, 0] - r, "right": width - x[:, 0] - r, "bottom": x[:, 1] - r}
    held = np.zeros(p.n, dtype=bool)
    for side in held_sides:
        held |= gap[side] <= SIDE_TOLERANCE * 2 * r
    c = detect_contacts(p, CONTACT_TOLERANCE)
    drop = np.zeros(p.n, dtype=bool)
    while True:
        live = ~drop[c.i] & ~drop[c.j]
        count = np.bincount(c.i[live], minlength=p.n) + np.bincount(c.j[live], minlength=p.n)
        weak = ~drop & (count < 3) & (~held | (count == 0))
        if not weak.any():
            break
        drop |= weak
    keep = ~drop
    top = float((x[keep, 1] + r[keep]).max())
    return Packing(x[keep], r[keep], np.array([0.0, 0.0, width, top]))


def bulk_solid_fraction(packing, margin: float = 2.0) -> float:
    """Solid fraction of the band ``margin <= y <= top - 2 margin`` (disks counted by their centres)."""
    x, r = packing.centres, packing.radii
    top = packing.box[3]
    lo, hi = margin, top - 2 * margin
    sel = (x[:, 1] >= lo) & (x[:, 1] <= hi)
    if hi <= lo or not sel.any():
        return float(packing.solid_fraction)
    return float(np.pi * np.sum(r[sel] ** 2) / (packing.box[2] * (hi - lo)))


def version_of(base: dict, **overrides) -> dict:
    """A copy of an example's version (its ``FULL`` or ``QUICK``) with the overrides that are not None."""
    return {**base, **{k: v for k, v in overrides.items() if v is not None}}


def chosen_laws(laws=None) -> dict:
    """The laws to run: label -> eta, of ``laws`` (labels of :data:`LAWS`; default all)."""
    from ..errors import ParameterError

    if laws is None:
        return dict(LAWS)
    laws = list(laws)
    bad = [lb for lb in laws if lb not in LAWS]
    if bad or not laws:
        msg = f"laws: expected labels from {list(LAWS)}, got {laws}"
        raise ParameterError(msg)
    return {lb: LAWS[lb] for lb in LAWS if lb in laws}


def packing_table(packing, packing_file: str) -> str:
    """The ``[packing]`` table of a sample's case file (its box given, so the sides stay where they are)."""
    W, H = float(packing.box[2]), float(packing.box[3])
    return (f'[packing]\nfile = "{packing_file}"\ncontact_tolerance = {CONTACT_TOLERANCE!r}\n'
            f"side_tolerance = {SIDE_TOLERANCE!r}\nbox = [0.0, 0.0, {W!r}, {H!r}]\n")


def solve_tables(rtol: float, out: str, geometry: str = "small", stabilize: float = 0.0) -> str:
    """The ``[solve]`` and ``[output]`` tables (every step's movements kept for the ParaView series)."""
    geo = f'geometry = "{geometry}"\n' if geometry != "small" else ""
    geo += f"stabilize = {float(stabilize)!r}\n" if stabilize > 0 else ""
    return (f'[solve]\nmethods = ["dem"]\nrtol = {rtol!r}\nmax_iter = {MAX_ITER}\nmax_detached = {MAX_DETACHED!r}\n'
            f'{geo}\n[output]\ndir = "{out}"\nevery = 1\n')


def checked_solve_options(geometry: str, stabilize) -> float:
    """Check the examples' ``geometry`` (:data:`GEOMETRIES`) and ``stabilize``; returns ``stabilize`` as a float."""
    from .._validate import one_of

    one_of(geometry, "geometry", GEOMETRIES)
    return checked_stabilize(stabilize)


def checked_stabilize(stabilize) -> float:
    """The examples' ``stabilize`` (``[solve] stabilize``): a finite number >= 0, else a ParameterError naming it."""
    try:
        value = float(stabilize)
    except (TypeError, ValueError):
        value = float("nan")
    if not (math.isfinite(value) and value >= 0):
        raise ParameterError(f"stabilize: expected a finite number >= 0 (the contacts' dashpots over their springs), "
                             f"got {stabilize!r}")
    return value


def reach_for(geometry: str) -> float:
    """The watched pairs' reach on a geometry: :data:`REACH`, or :data:`REACH_UPDATED` on the updated one."""
    return REACH_UPDATED if geometry == "updated" else REACH


def law_tables(eta: float, geometry: str = "small") -> str:
    """The ``[springs]`` and ``[contact]`` tables of a law (its reach that of the geometry)."""
    return (f"[springs]\nkn = {KN!r}\nks = {KS!r}\ngt = {GT!r}\n\n"
            f"[contact]\nfriction = {FRICTION!r}\ntension = false\nrolling = {eta!r}\nreach = {reach_for(geometry)!r}\n")


def geometry_text(geometry: str, stabilize: float = 0.0) -> str:
    """How a report names the contact geometry of its runs (and their stabilization, when they have one)."""
    if geometry == "updated":
        text = (f"contacts rebuilt at the moved packing after each step (large displacements), pairs within "
                f"(1 + {REACH_UPDATED:g})(r_i + r_j) watched")
    else:
        text = f"contacts on the packing as given (small displacements), pairs within (1 + {REACH:g})(r_i + r_j) watched"
    if stabilize > 0:
        text += (f"; every step stabilized by a dashpot of {stabilize:g} x its springs on each contact (not static: "
                 "each law's viscous_force column says by how much)")
    return text


def run_law_case(case_path, out_dir, progress=None, report: bool = True):
    """Solve a case file of one law and write its folder (results, figures, report) as ``grainpolar run``.

    ``report = False`` writes the results only (``--no-report``: steps, contacts, summary).

    Returns
    -------
    CaseResult
    """
    import warnings

    from ..case import load_case, run_case
    from ..cases.outputs import write_stepped_results

    case = load_case(case_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mechanism and rattler warnings go to summary.json / the report
        result = run_case(case, methods=["dem"], progress=progress)
        write_stepped_results(result, out_dir, report=report)
    return result


def json_ready(obj):
    """``obj`` with NaN and infinite floats as None and numpy scalars as Python ones (for ``summary.json``)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj

