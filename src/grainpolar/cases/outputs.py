"""The output folder of a nonlinear case (contact laws, load stages).

Beside what :func:`grainpolar.results.write_results` writes for a linear run
(``summary.json``, ``<method>_particles.csv`` of the final state,
``case.toml``, and the report unless ``--no-report``), a stepped method
writes::

    <method>_steps.csv       one row per converged step (grainpolar.stepping.table.COLUMNS)
    <method>_contacts.csv    the final contacts: ids, forces, moments, normal force, flags, state
    paraview/steps_<method>.pvd, paraview/steps/<method>_step_<k>.vtu
                             particle movements at the steps of [output] steps / every

and ``summary.json`` gains ``results.<method>.stepping``: why the run
stopped (``stopped``, ``limit``), the peak load and the settlement at the
peak, the number of steps and the seconds.  The report adds the
load-settlement curve and the contact-state map (:mod:`grainpolar.report.steps`).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from ..io.table import table_suffix, write_table
from ..output import check_output_dir, staged_folder
from ..stepping import write_steps_csv
from .steps import contact_state_names

__all__ = ["is_stepped", "stepping_summary", "write_contacts_csv", "write_contacts", "contact_table", "contact_columns",
           "write_step_series",
           "write_stepped_results", "stepped_write_steps"]


def is_stepped(case_result) -> bool:
    """Whether some result of a case is a stepped (nonlinear) one."""
    return any(getattr(r, "steps", None) is not None for r in case_result.results.values())


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def stepping_summary(res) -> dict:
    """``results.<method>.stepping`` of ``summary.json`` for a stepped result.

    Keys: ``stopped`` (None when every stage ran to its end), ``limit`` (the
    load-control limit point or None), ``steps``, ``stages`` (names),
    ``footing_stages`` (indices of the stages pushing a footing), ``peak_load``,
    ``settlement_at_peak``, ``peak_step`` (at the largest footing reaction
    over the footing stages, or without a footing the largest applied load),
    ``curve`` (``"footing"`` or ``"loads"``), ``final_load``, ``final_settlement``, ``iterations``
    (total), ``cuts``, ``sliding``/``open``/``rolling``/``twisting`` (final
    counts), ``work``, ``stored_energy``, ``dissipated_energy``, ``seconds`` and
    ``overlapping_pairs`` (``count``, ``largest_over_radius``: pairs outside the contact network
    that the solution makes overlap, see :class:`~grainpolar.cases.steps.OverlapWarning`); on a
    stabilized path (``[solve] stabilize``) ``viscous`` (``largest_force``: the largest ``viscous_force``
    of a step, ``dissipated_over_work``: the dashpots' work over the loads').
    """
    sr = res.steps
    T = sr.table
    out = {"stopped": sr.stopped, "limit": None, "steps": len(T), "stages": list(res.stage_names),
           "footing_stages": [int(k) for k in res.footing_stages], "seconds": float(sr.seconds)}
    if sr.limit is not None:
        out["limit"] = {k: (_num(v) if isinstance(v, (float, np.floating)) else v) for k, v in sr.limit.items()}
    on = res.curve_rows()
    if on.any():
        load, s = T["load"][on], T["settlement"][on]
        k = int(np.argmax(load))
        last = T.rows[-1]
        out.update(peak_load=_num(load[k]), settlement_at_peak=_num(s[k]), peak_step=int(T["step"][on][k]),
                   final_load=_num(last["load"]), final_settlement=_num(last["settlement"]),
                   curve="footing" if res.footing_stages else "loads",
                   iterations=int(T["iterations"].sum()), cuts=int(T["cuts"].sum()),
                   sliding=int(last["sliding"]), open=int(last["open"]), rolling=int(last["rolling"]),
                   twisting=int(last["twisting"]), work=_num(last["work"]), stored_energy=_num(last["stored_energy"]),
                   dissipated_energy=_num(last["dissipated_energy"]))
        if last["viscous_dissipation"] != 0 or T["viscous_force"].any():
            out["viscous"] = {"largest_force": _num(T["viscous_force"].max()),
                              "dissipated_over_work": _num(last["viscous_dissipation"] / last["work"]) if last["work"] else None}
    overlaps = (getattr(res, "extra", None) or {}).get("overlaps")
    if overlaps is not None:
        out["overlapping_pairs"] = {"count": int(overlaps["count"]), "largest_over_radius": _num(overlaps["largest"])}
    return out


def contact_columns(dim: int) -> list[str]:
    """Columns of ``<method>_contacts.csv``.

    ``id_i, id_j`` (particle ids), the force and moment on particle ``i``
    (global: 2D ``fx fy m``, 3D ``fx fy fz mx my mz``), ``fn`` (normal
    force, tension positive), ``fs`` (size of the tangential force), the
    flags ``open sliding rolling twisting`` (0/1), ``watched`` (1: a pair
    that was not a contact of the packing, watched with ``[contact] reach``)
    ``state`` (stick, slip, open or rolling; apart: a watched pair whose
    gap has not closed) and ``state_at_peak`` (the same at the step of the
    load-settlement curve's peak; apart for a pair the network did not hold
    yet).
    """
    comps = ["fx", "fy", "m"] if dim == 2 else ["fx", "fy", "fz", "mx", "my", "mz"]
    return ["id_i", "id_j"] + comps + ["fn", "fs", "open", "sliding", "rolling", "twisting", "watched", "state",
                                       "state_at_peak"]


def contact_table(packing, contacts, res) -> dict:
    """A stepped result's final contacts: column name (:func:`contact_columns`) -> array, shape (C,)."""
    d = packing.dim
    from ..laws import components

    F = np.asarray(res.forces, dtype=float)
    local = np.asarray(res.local_forces, dtype=float)  # contact frame (n, s(, t), ...): f_n > 0 is tension
    ids = np.asarray(packing.ids, dtype=np.int64)
    arrays = [ids[contacts.i], ids[contacts.j]] + [F[:, k] for k in range(F.shape[1])]
    arrays += [local[:, 0], np.linalg.norm(local[:, components(d)["tangential"]], axis=1)]
    watched = np.zeros(contacts.n, bool) if getattr(res, "watched", None) is None else res.watched
    arrays += [np.asarray(f).astype(np.int64) for f in (res.open, res.sliding, res.rolling, res.twisting, watched)]
    arrays.append(np.asarray(contact_state_names(res.state_codes)).astype(str))
    at_peak = getattr(res, "peak_codes", None)
    arrays.append(np.asarray(contact_state_names(res.state_codes if at_peak is None else at_peak)).astype(str))
    return dict(zip(contact_columns(d), arrays, strict=True))


def write_contacts_csv(path, packing, contacts, res) -> None:
    """Write a stepped result's final contacts (columns of :func:`contact_columns`) as CSV, by pyarrow.

    Floats in the shortest text that reads back bit for bit (:mod:`grainpolar.io.table`).
    """
    write_table(path, contact_table(packing, contacts, res), "csv")


def write_contacts(path, packing, contacts, res, fmt: str = "csv") -> None:
    """Write the final contacts as CSV (:func:`write_contacts_csv`) or Parquet (``fmt``)."""
    if fmt == "csv":
        write_contacts_csv(path, packing, contacts, res)
    else:
        write_table(path, contact_table(packing, contacts, res), fmt)


def write_step_series(folder, packing, name: str, res) -> list[Path]:
    """``paraview/steps/<name>_step_<k>.vtu`` for the kept steps and ``paraview/steps_<name>.pvd`` (time = step).

    Each ``.vtu`` holds ``radius``, ``id``, ``displacement`` (N, 3) and
    ``rotation`` of that step (the stepping keeps movements, not forces, per step).
    """
    from xml.sax.saxutils import quoteattr

    from ..io.vtk import _VTK_VERTEX, _movement_fields, _points, _write_raw, method_key

    folder = Path(folder)
    key = method_key(name)
    sub = folder / "steps"
    sub.mkdir(parents=True, exist_ok=True)
    files = []
    cells = np.arange(packing.n, dtype=np.int64)[:, None]
    base = {"radius": np.asarray(packing.radii, dtype=float), "id": np.asarray(packing.ids, dtype=np.int64)}
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for step, U in sorted(res.kept_steps.items()):
        disp, rot = _movement_fields(np.asarray(U, dtype=float), packing.dim)
        path = sub / f"{key}_step_{step:05d}.vtu"
        _write_raw(path, _points(packing.centres), cells, _VTK_VERTEX, base | {"displacement": disp, "rotation": rot}, {})
        files.append(path)
        rel = path.relative_to(folder).as_posix()
        lines.append(f'    <DataSet timestep="{step}" part="0" file={quoteattr(rel)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    pvd = folder / f"steps_{key}.pvd"
    pvd.write_text("\n".join(lines), encoding="utf-8")
    return files + [pvd]


def stepped_write_steps(case_result, report: bool) -> list[str]:
    """Labels of the steps :func:`write_stepped_results` reports to ``progress``."""
    from ..results import write_steps

    return write_steps(case_result, report)


def write_stepped_results(case_result, out_dir=None, force: bool = False, report: bool = False, progress=None) -> Path:
    """Write a nonlinear case's results atomically (what :func:`grainpolar.results.write_results` does for one).

    Parameters and errors as :func:`grainpolar.results.write_results`; the
    files are listed in the module notes.
    """
    from ..results import _check_finite, list_files, summary, write_method_particles, write_summary

    case = case_result.case
    inputs = case.inputs
    out = check_output_dir(case.output_dir if out_dir is None else out_dir, force, protect=inputs)
    _check_finite(case_result)
    content = list_files(summary(case_result), case_result, report)
    fmt = content["table_format"]["format"]
    suffix = table_suffix(fmt)
    stepped = {k: r for k, r in case_result.results.items() if getattr(r, "steps", None) is not None}
    for name, res in stepped.items():
        entry = content["results"][name]
        entry["stepping"] = stepping_summary(res)
        entry["files"] |= {"steps": f"{name}_steps.csv", "contacts": f"{name}_contacts{suffix}"}
        content["files"][f"{name}_steps.csv"] = f"method {name}: one row per converged step"
        w = getattr(res, "watched", None)
        watched = "" if w is None else f", {int(np.sum(w))} of them watched pairs ([contact] reach)"
        content["files"][f"{name}_contacts{suffix}"] = (
            f"method {name}: the final contacts, one row per contact ({case_result.contacts.n}{watched}); "
            f"columns {', '.join(contact_columns(case_result.packing.dim))}")
        if res.kept_steps:
            entry["files"]["paraview_steps"] = f"paraview/steps_{name}.pvd"
            content["files"][f"paraview/steps_{name}.pvd"] = f"method {name}: particle movements of the kept steps"
    c = case.spec.contact
    content["contact"] = None if c is None else {"friction": _num(c.friction), "tension": c.tension,
                                                 "rolling": c.rolling, "twisting": c.twisting, "model": c.model,
                                                 "young": c.young, "poisson": c.poisson}
    steps = stepped_write_steps(case_result, report)
    step = (lambda k: progress(steps[k], k, len(steps))) if progress is not None else (lambda k: None)
    with staged_folder(out, force, protect=inputs) as tmp:
        step(0)
        write_method_particles(tmp, case_result, fmt)
        for name, res in stepped.items():
            write_steps_csv(tmp, res.steps.table, name)
            write_contacts(tmp / f"{name}_contacts{suffix}", case_result.packing, case_result.contacts, res, fmt)
            if res.kept_steps:
                write_step_series(tmp / "paraview", case_result.packing, name, res)
        write_summary(tmp / "summary.json", content)
        if case.path is not None and Path(case.path).is_file():
            shutil.copyfile(case.path, tmp / "case.toml")
        if report:
            _write_report(tmp, case_result, stepped, step, len(steps))
    return out


def _write_report(tmp: Path, case_result, stepped: dict, step, n_steps: int) -> None:
    """The report data, ParaView files, the case figures with the steps' figures first, and the document."""
    from ..report.case import write_case_report
    from ..report.data import DATA_FILE, ReportData
    from ..report.steps import step_figure_builders, steps_section

    step(1)
    data = ReportData.from_case_result(case_result)
    data.save(tmp / DATA_FILE)

    def sub(label, index, total):
        step(min(2 + index, n_steps - 1))

    write_case_report(tmp, data, progress=sub, figure_builders=step_figure_builders(case_result.contacts, stepped),
                      sections=[steps_section(name, stepping_summary(res)) for name, res in stepped.items()])

