"""Writing the results of a case: ``summary.json`` and per-method particle CSVs.

The output folder holds::

    summary.json            counts, packing statistics, versions, per-method results,
                            and ``files``: what each file holds
    <method>_particles.csv  one row per particle: id, centre, radius, movements, stresses
                            (``.parquet`` instead: ``[output] format``, see below)
    case.toml               a copy of the case file (when there is one)

The particle (and contact) tables are written by pyarrow
(:mod:`grainpolar.io.table`): ``[output] format = "auto"`` (the default) writes
CSV up to 100 000 particles and Parquet above (one 2D method at 1e6 disks:
CSV 2.7 s and 244 MB, Parquet 0.34 s and 104 MB; Python formatting took
12.5 s); ``"csv"`` or ``"parquet"`` force one.  ``summary.json`` says which (``table_format``).

and with ``report=True`` (what ``grainpolar run`` does unless ``--no-report``)
also ``report_data.npz`` (everything the report is drawn from, so that
``grainpolar report OUTDIR`` redraws it without solving), ``report.html``,
``report.md``, ``figures/`` and ``paraview/`` (see :mod:`grainpolar.report.case`).

Everything is written into a temporary sibling folder that is then renamed
into place (:func:`os.replace`), so an interrupted run leaves either the old
results or the new ones, never a mix.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import platform
import shutil
from pathlib import Path

import numpy as np

from .errors import OutputError
from .io.table import PARQUET_ABOVE, table_format, table_suffix, write_table
from .output import check_output_dir, staged_folder
from .micropolar import component_names

__all__ = ["particle_columns", "particle_table", "check_output_dir", "summary", "write_results", "write_steps",
           "write_particles", "write_method_particles", "write_particles_csv", "write_particles_parquet", "write_summary", "results_format",
           "list_files"]


def particle_columns(dim: int) -> list[str]:
    """Column names of ``<method>_particles.csv``.

    2D: ``id,x,y,r,ux,uy,rot,s11,s12,s21,s22,m13,m23``; 3D:
    ``id,x,y,z,r,ux,uy,uz,rx,ry,rz`` and the 18 stress names of
    :func:`grainpolar.micropolar.component_names`.
    """
    if dim == 2:
        return ["id", "x", "y", "r", "ux", "uy", "rot"] + component_names(2)
    return ["id", "x", "y", "z", "r", "ux", "uy", "uz", "rx", "ry", "rz"] + component_names(3)


def results_format(case_result) -> str:
    """``"csv"`` or ``"parquet"``: the format of a case's result tables (``[output] format``, ``"auto"`` by size)."""
    output = getattr(getattr(case_result.case, "spec", None), "output", None)
    return table_format(getattr(output, "format", "auto"), case_result.packing.n)


def _format_entry(case_result) -> dict:
    output = getattr(getattr(case_result.case, "spec", None), "output", None)
    requested = getattr(output, "format", "auto")
    rule = f"auto: Parquet above {PARQUET_ABOVE} particles, else CSV" if requested == "auto" else f"{requested}: as asked"
    return {"format": results_format(case_result), "requested": requested, "rule": rule}


def _versions() -> dict:
    import numpy
    import scipy

    from . import __version__

    out = {"grainpolar": __version__, "python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__}
    try:
        import pydantic

        out["pydantic"] = pydantic.VERSION
    except ImportError:  # pragma: no cover
        pass
    return out


def _finite_or_none(x):
    return None if x is None else float(x)


def summary(case_result) -> dict:
    """The content of ``summary.json`` as a dict (JSON-ready).

    Keys: ``case``, ``title``, ``created``, ``versions``, ``dim``,
    ``n_particles``, ``n_contacts``, ``coordination`` (2C/N),
    ``solid_fraction``, ``n_watched`` (pairs watched with ``[contact]
    reach``, not counted in ``n_contacts``), ``box``, ``springs``, ``seconds`` and
    ``results.<method>`` with ``settlement``, ``settlement_particle``,
    ``settlement_id``, ``settlement_rule``, ``settlement_weighted`` (load-weighted,
    ``sum f.u / sum |f|``), ``dofs``, ``seconds``,
    ``residual``, ``energy``, ``solver``, ``solver_reason``, ``iterations``,
    ``removed_particles``, ``removed_ids``, ``timings`` and ``files``
    (``particles``: the file name); ``table_format`` (``format``,
    ``requested``, ``rule``) and ``files``: every table written, file name ->
    what it holds (rows and columns).
    """
    cr = case_result
    p, c, case = cr.packing, cr.contacts, cr.case
    watched = case.watched(p)
    for res in cr.results.values():  # a grown network (the updated geometry): its watched pairs
        if getattr(res, "network", None) is not None:
            watched = res.watched
    n_watched = 0 if watched is None else int(watched.sum())
    s = case.spec.springs
    springs = {k: getattr(s, k) for k in ("kn", "ks", "gt", "kt", "gn", "gs") if getattr(s, k) is not None}
    out = {
        "case": None if case.path is None else str(case.path),
        "title": case.spec.title,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "versions": _versions(),
        "dim": int(p.dim),
        "n_particles": int(p.n),
        "n_contacts": int(c.n - n_watched),
        "coordination": float(2.0 * (c.n - n_watched) / p.n) if p.n else 0.0,
        "solid_fraction": float(p.solid_fraction),
        "n_watched": n_watched,
        "box": [float(v) for v in p.extent],
        "springs": springs,
        "seconds": {k: float(v) for k, v in cr.seconds.items()},
        "results": {},
        "table_format": _format_entry(cr),
        "files": {"summary.json": "this summary"},
    }
    suffix = table_suffix(out["table_format"]["format"])
    cols = ", ".join(particle_columns(p.dim))
    for name, res in cr.results.items():
        st = cr.settlements.get(name)
        info = res.solve_info
        removed = np.flatnonzero(np.asarray(res.removed, dtype=bool))
        out["results"][name] = {
            "settlement": None if st is None else _finite_or_none(st.value),
            "settlement_particle": None if st is None or st.row is None else int(st.row),
            "settlement_id": None if st is None or st.row is None else int(p.ids[st.row]),
            "settlement_rule": None if st is None else st.rule,
            "settlement_weighted": None if st is None or st.weighted is None else _finite_or_none(st.weighted),
            "dofs": int(res.dofs),
            "seconds": float(res.seconds),
            "residual": float(res.residual),
            "energy": float(res.energy),
            "solver": None if info is None else info.method,
            "solver_reason": None if info is None else info.reason,
            "iterations": None if info is None or info.iterations is None else int(info.iterations),
            "removed_particles": int(removed.size),
            "removed_ids": [int(v) for v in p.ids[removed]],
            "timings": {k: float(v) for k, v in (res.timings or {}).items()},
            "files": {"particles": f"{name}_particles{suffix}"},
        }
        if info is not None and "ranks" in info.extra:  # a distributed run: its split among the MPI ranks
            out["results"][name]["mpi"] = {k: info.extra[k] for k in ("ranks", "particles", "ghosts", "contacts", "peak_rss")}
        out["files"][f"{name}_particles{suffix}"] = f"method {name}: one row per particle ({p.n}); columns {cols}"
    return out


def _check_finite(case_result) -> None:
    """OutputError naming the method and field of the first NaN or infinity."""
    for name, res in case_result.results.items():
        for fld in ("movements", "stresses"):
            a = np.asarray(getattr(res, fld), dtype=float)
            bad = ~np.isfinite(a)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                raise OutputError(
                    f"results of method {name!r}: field {fld!r} contains NaN or infinity "
                    f"({int(bad.sum())} value(s), first at particle row {row}); nothing written"
                )
        for fld in ("residual", "energy"):
            v = float(getattr(res, fld))
            if not math.isfinite(v):
                raise OutputError(f"results of method {name!r}: field {fld!r} is {v}; nothing written")
        st = case_result.settlements.get(name)
        if st is not None and st.value is not None and not math.isfinite(st.value):
            raise OutputError(f"results of method {name!r}: field 'settlement' is {st.value}; nothing written")


def particle_table(packing, result) -> dict:
    """One method's particle table: column name (:func:`particle_columns`) -> array, shape (N,)."""
    cols = particle_columns(packing.dim)
    mov = np.asarray(result.movements, dtype=float)
    sig = np.asarray(result.stresses, dtype=float)
    arrays = [np.asarray(packing.ids, dtype=np.int64)] + [packing.centres[:, k] for k in range(packing.dim)]
    arrays += [np.asarray(packing.radii, dtype=float)] + [mov[:, k] for k in range(mov.shape[1])]
    arrays += [sig[:, k] for k in range(sig.shape[1])]
    if len(arrays) != len(cols):
        msg = f"particle table: {len(arrays)} columns for the {len(cols)} names {cols}"
        raise OutputError(msg)
    return dict(zip(cols, arrays))


def write_particles_csv(path, packing, result) -> None:
    """Write one method's particle table as CSV (columns of :func:`particle_columns`).

    Written by pyarrow (:func:`grainpolar.io.table.write_table`): floats in
    the shortest text that reads back bit for bit, no Python loop per particle.
    """
    write_table(path, particle_table(packing, result), "csv")


def write_particles_parquet(path, packing, result) -> None:
    """Write one method's particle table as Parquet (the columns of :func:`particle_columns`)."""
    write_table(path, particle_table(packing, result), "parquet")


def write_particles(folder, name: str, packing, result, fmt: str) -> Path:
    """``folder/<name>_particles.csv`` or ``.parquet`` (``fmt``); returns the path."""
    path = Path(folder) / f"{name}_particles{table_suffix(fmt)}"
    (write_particles_csv if fmt == "csv" else write_particles_parquet)(path, packing, result)
    return path


def write_method_particles(folder, case_result, fmt: str) -> list[Path]:
    """:func:`write_particles` of every method of a case result, in the order run."""
    return [write_particles(folder, name, case_result.packing, res, fmt) for name, res in case_result.results.items()]


def list_files(content: dict, case_result, report: bool) -> dict:
    """Add the case copy and the report's files to ``content["files"]`` (what :func:`write_results` writes)."""
    files = content.setdefault("files", {})
    case_path = case_result.case.path
    if case_path is not None and Path(case_path).is_file():
        files["case.toml"] = "a copy of the case file"
    if report:
        files |= {"report_data.npz": "everything the report is drawn from (grainpolar report OUTDIR redraws it)",
                  "report.html": "the report", "report.md": "the report as Markdown",
                  "figures/": "the report's figures (PNG and SVG)",
                  "paraview/": "ParaView files: particles.vtu, contacts.vtu, mesh_<method>.vtu, results.pvd"}
    return content


def write_summary(path, content: dict) -> None:
    """Write ``summary.json`` (strict JSON: NaN or infinity is an OutputError)."""
    try:
        text = json.dumps(content, indent=2, allow_nan=False)
    except ValueError as exc:
        raise OutputError(f"summary: {exc}") from None
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text + "\n")


def write_steps(case_result, report: bool = False) -> list[str]:
    """Labels of the steps :func:`write_results` reports to ``progress``."""
    steps = ["write results"]
    if report:
        from .report.figures import FIGURES

        steps += ["report data", "ParaView files"] + [f"figure {k + 1}/{len(FIGURES)}" for k in range(len(FIGURES))]
        steps += ["report"]
    return steps


def write_results(case_result, out_dir=None, force: bool = False, report: bool = False, progress=None) -> Path:
    """Write a case's results atomically.

    Parameters
    ----------
    case_result : grainpolar.case.CaseResult
    out_dir : path-like, optional
        The output folder (default: the case's ``[output] dir``).
    force : bool
        Replace an existing non-empty folder (atomically: the old one is
        renamed aside, the new one renamed in, then the old one deleted).
    report : bool
        Also write the report data, the figures, ``report.html``/``.md`` and
        the ParaView files (default False: the tables only).
    progress : callable, optional
        ``progress(label, index, total)`` before each step of
        :func:`write_steps` (index 0-based).

    Returns
    -------
    Path
        The output folder.

    Raises
    ------
    OutputError
        The folder exists and is not empty (without ``force``), is a file,
        cannot be written, or a result holds NaN or infinity (naming the
        method and the field).  Nothing is left behind on failure.
    """
    early = getattr(case_result, "figure_workers", None)  # forked while the case solved (report.early)
    try:
        return _write_results(case_result, out_dir, force, report, progress, early)
    finally:
        if early is not None:  # drawn with (write_case_report closes them), or not wanted
            early.close()
            case_result.figure_workers = None


def _write_results(case_result, out_dir, force, report, progress, early) -> Path:
    from .cases.outputs import is_stepped, write_stepped_results

    if is_stepped(case_result):  # a nonlinear case: also the steps, the contacts and their report figures
        return write_stepped_results(case_result, out_dir, force=force, report=report, progress=progress)
    inputs = case_result.case.inputs  # never written over, even with force
    out = check_output_dir(case_result.case.output_dir if out_dir is None else out_dir, force, protect=inputs)
    _check_finite(case_result)
    content = list_files(summary(case_result), case_result, report)
    steps = write_steps(case_result, report)
    step = (lambda k: progress(steps[k], k, len(steps))) if progress is not None else (lambda k: None)
    if report and early is None:
        from .report.case import preload_pyplot

        preload_pyplot()  # beside the tables' writing, before the figure workers fork
    with staged_folder(out, force, protect=inputs) as tmp:
        step(0)
        write_method_particles(tmp, case_result, content["table_format"]["format"])
        write_summary(tmp / "summary.json", content)
        case_path = case_result.case.path
        if case_path is not None and Path(case_path).is_file():
            shutil.copyfile(case_path, tmp / "case.toml")
        if report:
            _write_report(tmp, case_result, step, len(steps), early)
    return out


def _write_report(tmp: Path, case_result, step, n_steps: int, early=None) -> None:
    """The report data, ParaView files, figures and report of :func:`write_results` (``report=True``)."""
    from .report.case import write_case_report
    from .report.data import ReportData

    first = 1
    step(first)
    data = ReportData.from_case_result(case_result)

    def sub(label, index, total):  # ParaView, then one step per figure builder, then the document
        step(min(first + 1 + index, n_steps - 1))

    write_case_report(tmp, data, progress=sub, save_data=True, early=early)  # DATA_FILE written beside the figure drawing
