"""Report figures of a stepped (nonlinear) run: the load-settlement curve and the contact-state map.

:func:`step_figure_builders` returns builders in the form
:func:`grainpolar.report.case.write_case_report` takes (``builder(data)`` ->
list of :class:`~grainpolar.report.figures.Figure`), closed over the stepped
results (the step table and the final contact states are not in
:class:`~grainpolar.report.data.ReportData`).  :func:`steps_section` is the
report's section with the run's limit, peak and stop reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..stepping.table import StepTable
from .document import Section
from .figures import Figure, _plt, method_label

__all__ = ["step_figure_builders", "steps_section", "fig_load_settlement", "fig_contact_states", "STATE_COLOURS",
           "folder_step_report", "StepRecord", "fig_mechanism"]

#: Colour of each contact state (codes of :data:`grainpolar.cases.steps.CONTACT_STATES`).
STATE_COLOURS = ("0.65", "tab:red", "tab:blue", "tab:green")


def fig_load_settlement(stepped: dict, force: str = "force", length: str = "length") -> list[Figure]:
    """The load (footing reaction or applied load) against the settlement, one curve per stepped method.

    ``stepped``: method name -> :class:`~grainpolar.cases.steps.SteppedResult`.
    The peak is marked; stage boundaries are where the marker changes.
    """
    if not stepped:
        return []
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    data = {}
    for name, res in stepped.items():
        T = res.steps.table
        on = res.curve_rows()
        if not on.any():
            continue
        s, load, stage = T["settlement"][on], T["load"][on], T["stage"][on]
        s, load = np.concatenate([[0.0], s]), np.concatenate([[0.0], load])
        ax.plot(s, load, lw=1.2, label=method_label(name))
        for k in np.unique(stage):
            sel = np.concatenate([[False], stage == k])
            ax.plot(s[sel], load[sel], "o", ms=3 if sel.sum() < 200 else 0, label=f"stage {k}: {res.stage_names[k]}")
        p = int(np.argmax(load))
        ax.plot([s[p]], [load[p]], "k*", ms=10, label=f"peak {load[p]:.4g} at {s[p]:.4g}")
        data[name] = {"settlement": s, "load": load}
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel(f"settlement [{length}]")
    ax.set_ylabel(f"load [{force}]")
    if data:
        ax.legend(fontsize="small")
    else:  # e.g. a run that stopped in its gravity stage, before any footing step
        ax.text(0.5, 0.5, "no converged step on the curve", transform=ax.transAxes, ha="center", va="center")
    ax.set_title("Load-settlement curve", fontsize="medium")
    stops = [f"{method_label(k)}: {r.steps.stopped}" for k, r in stepped.items() if r.steps.stopped]
    caption = ("Load against settlement, one point per converged step: with a footing, its reaction against its "
               "settlement over the footing's stages; else the resultant of the applied loads against the "
               "load-weighted movement along them; the star marks the peak.")
    if stops:
        caption += " Stopped early: " + "; ".join(stops) + "."
    return [Figure("load_settlement", fig, caption, data)]


def fig_contact_states(contacts, stepped: dict, packing) -> list[Figure]:
    """Contacts as centre-to-centre lines coloured by their state (stick, slip, open, rolling): at the last step,
    and at the peak of the load-settlement curve where that is another step.

    3D: the contacts whose midpoint lies within one mean diameter of the
    middle ``z`` plane, projected on ``x``-``y``.
    """
    out = []
    for name, res in stepped.items():
        last = int(res.steps.table["step"][-1]) if len(res.steps.table) else None
        out.append(_state_map(contacts, res, packing, res.state_codes, f"contact_states_{name}",
                              f"Contact states at the last step, {method_label(name)}",
                              "Contact states at the last converged step"))
        peak = getattr(res, "peak_step", None)
        if peak is not None and peak != last and res.peak_codes is not None:
            out.append(_state_map(contacts, res, packing, res.peak_codes, f"contact_states_peak_{name}",
                                  f"Contact states at the peak (step {peak}), {method_label(name)}",
                                  f"Contact states at the peak of the load-settlement curve (step {peak})"))
    return out


def _state_map(contacts, res, packing, code, fig_name: str, title: str, what: str) -> Figure:
    """One map of contact states ``code`` (C,) of a stepped result."""
    from matplotlib.collections import LineCollection

    from ..cases.steps import CONTACT_STATES

    x = np.asarray(packing.centres, dtype=float)
    i, j = np.asarray(contacts.i), np.asarray(contacts.j)
    solved = ~(res.removed[i] | res.removed[j])
    keep = solved.copy()
    where = ""
    if packing.dim == 3:
        mid = 0.5 * (x[i, 2] + x[j, 2])
        zc = 0.5 * (packing.extent[2] + packing.extent[5])
        keep &= np.abs(mid - zc) <= 2.0 * float(np.mean(packing.radii))
        where = f" Contacts within one mean diameter of z = {zc:.3g}, projected on x-y."
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 5.0), layout="constrained")
    counts = {}
    # zip stops at the drawn states: "apart" (a watched pair not in contact, CONTACT_STATES[4]) has no colour
    for k, (state, colour) in enumerate(zip(CONTACT_STATES, STATE_COLOURS)):
        sel = keep & (code == k)
        counts[state] = int((code[solved] == k).sum())
        if sel.any():
            seg = np.stack([x[i[sel], :2], x[j[sel], :2]], axis=1)
            ax.add_collection(LineCollection(seg, colors=colour, linewidths=0.6 if state == "stick" else 1.4,
                                             label=f"{state} ({counts[state]})"))
    ax.set_xlim(packing.extent[0], packing.extent[packing.dim])
    ax.set_ylim(packing.extent[1], packing.extent[packing.dim + 1])
    ax.set_aspect("equal")
    ax.legend(fontsize="small", loc="upper right")
    ax.set_title(title, fontsize="medium")
    return Figure(fig_name, fig, f"{what}: stick (grey), sliding on the Coulomb cone (red), open (blue), rolling or "
                  f"twisting on its limit (green); a contact both sliding and rolling is drawn as sliding.{where}",
                  counts)


def fig_mechanism(data, stepped: dict) -> list[Figure]:
    """The incremental displacements of the step at the peak (the failure mechanism), as arrows.

    Drawn for the stepped methods whose movements at the peak step and the
    step before it were kept (:meth:`~grainpolar.cases.steps.SteppedResult.peak_increment`).
    """
    import copy
    from dataclasses import replace

    from .figures import fig_displacements

    out = []
    for name, res in stepped.items():
        inc = getattr(res, "peak_increment", lambda: None)()
        if inc is None or name not in data.results:
            continue
        step, dU = inc
        view = copy.copy(data)
        view.results = {name: replace(data.results[name], movements=np.asarray(dU, dtype=float))}
        for f in fig_displacements(view):
            f.name = f"mechanism_{name}"
            f.caption = (f"Failure mechanism: the movement increment of step {step}, the peak of the "
                         f"load-settlement curve. " + f.caption)
            f.data["step"] = step
            out.append(f)
    return out


def step_figure_builders(contacts, stepped: dict) -> list:
    """Builders for :func:`~grainpolar.report.case.write_case_report`'s ``figure_builders``."""
    if not stepped:
        return []

    def fig_load_settlement_curve(data):
        return fig_load_settlement(stepped, data.force, data.length)

    def fig_contact_state_map(data):
        return fig_contact_states(contacts, stepped, data.packing)

    def fig_failure_mechanism(data):
        return fig_mechanism(data, stepped)

    return [fig_load_settlement_curve, fig_contact_state_map, fig_failure_mechanism]


def steps_section(name: str, info: dict) -> Section:
    """The report section of a stepped method from its ``summary.json`` entry
    (:func:`grainpolar.cases.outputs.stepping_summary`): stages, peak, limit, why it stopped."""
    table = {k: info.get(k) for k in ("steps", "peak_load", "settlement_at_peak", "peak_step", "final_load",
                                      "final_settlement", "iterations", "cuts", "sliding", "open", "rolling",
                                      "work", "stored_energy", "dissipated_energy", "seconds")}
    stages = ", ".join(f"{k}: {s}" for k, s in enumerate(info["stages"]))
    text = f"Stages: {stages}.  "
    if info["stopped"]:
        text += f"The run stopped before the end of its last stage: {info['stopped']}."
    else:
        text += "Every stage ran to its end."
    visc = info.get("viscous")
    if visc is not None:  # a stabilized path: how far its steps are from static
        share = visc.get("dissipated_over_work")
        text += (f"  The steps were stabilized by dashpots on the contacts ([solve] stabilize): the largest viscous "
                 f"force left at a step's end was {visc['largest_force']:.3g} of the load scale"
                 + (f", and the dashpots did {share:.3g} of the work." if share is not None else "."))
    over = info.get("overlapping_pairs")
    if over is not None:  # particles passing through neighbours the contact network does not hold apart
        text += (f"  Pairs of particles outside the contact network that overlap at the end: {over['count']}"
                 + (f" (the deepest by {over['largest_over_radius']:.3g} of the smaller radius; [contact] reach "
                    "lets such pairs become contacts)." if over["count"] else "."))
    return Section(f"Load steps ({method_label(name)})", text, table)


@dataclass
class _Steps:
    table: StepTable
    stopped: str | None


@dataclass
class StepRecord:
    """A stepped method as read back from an output folder (what the step figures draw).

    Built by :func:`folder_step_report` from ``<method>_steps.csv``,
    ``<method>_contacts.csv`` and ``summary.json``; it has the attributes
    of :class:`~grainpolar.cases.steps.SteppedResult` the figures read.
    """

    steps: _Steps
    state_codes: np.ndarray
    removed: np.ndarray
    stage_names: list
    footing_stages: list
    peak_step: int | None = None
    peak_codes: np.ndarray | None = None

    def curve_rows(self) -> np.ndarray:
        stage = self.steps.table["stage"]
        return np.isin(stage, self.footing_stages) if self.footing_stages else np.ones(stage.size, dtype=bool)


def _read_table(path) -> StepTable:
    import csv

    from ..stepping.table import _INT

    table = StepTable()
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            table.rows.append({k: int(v) if k in _INT else float(v) for k, v in row.items()})
    return table


def folder_step_report(out_dir, data) -> tuple[list, list]:
    """The step figures' builders and sections of a finished output folder, for ``grainpolar report``.

    Methods with ``<method>_steps.csv``, ``<method>_contacts.csv`` and a
    ``stepping`` entry in ``summary.json`` are drawn; a linear folder gives
    ``([], [])``.
    """
    import csv
    import json

    from ..cases.steps import CONTACT_STATES

    out_dir = Path(out_dir)
    try:
        summary = json.loads((out_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return [], []
    stepped, sections = {}, []
    for name, m in data.results.items():
        info = (summary.get("results", {}).get(name) or {}).get("stepping")
        steps_csv, contacts_csv = out_dir / f"{name}_steps.csv", out_dir / f"{name}_contacts.csv"
        if info is None or not steps_csv.is_file() or not contacts_csv.is_file():
            continue
        with open(contacts_csv, newline="") as fh:
            rows = list(csv.DictReader(fh))
        codes = np.array([CONTACT_STATES.index(r["state"]) for r in rows], dtype=np.int8)
        # folders written before the column: no map at the peak
        at_peak = (np.array([CONTACT_STATES.index(r["state_at_peak"]) for r in rows], dtype=np.int8)
                   if rows and "state_at_peak" in rows[0] else None)
        stepped[name] = StepRecord(_Steps(_read_table(steps_csv), info.get("stopped")), codes,
                                   np.asarray(m.removed, dtype=bool), list(info.get("stages", [])),
                                   list(info.get("footing_stages", [])), info.get("peak_step"), at_peak)
        sections.append(steps_section(name, info))
    return step_figure_builders(data.contacts, stepped), sections
