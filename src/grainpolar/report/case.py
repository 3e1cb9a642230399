"""The report of a case: figures, ParaView files, ``report.md`` and ``report.html``.

``grainpolar run`` calls :func:`write_case_report` on its staging folder
after writing ``report_data.npz``; ``grainpolar report OUTDIR`` calls
:func:`render_folder`, which reads that file back and draws the same report
without solving.  What a folder holds afterwards::

    report.html  report.md          the report (the HTML embeds every figure as a PNG)
    figures/<name>.png, .svg         every figure in both formats
    paraview/particles.vtu           particles with every method's fields
    paraview/contacts.vtu            contacts as lines with forces
    paraview/mesh_<method>.vtu       each MFEM mesh with its nodal fields
    paraview/results.pvd             a collection opening all of them
    report_data.npz                  what the report is drawn from

An example adds its own pages with ``sections=`` / ``findings=`` /
``extra_figures=`` (see :func:`write_case_report`).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from .data import DATA_FILE, ReportData
from .document import Section, collect_versions, write_report

log = logging.getLogger(__name__)

__all__ = ["write_case_report", "render_folder", "draw_figures", "start_figures", "FigureJob", "write_document",
           "write_paraview", "report_tables", "FIGURE_FORMATS"]

FIGURE_FORMATS = ("png", "svg")
_DPI = 100


def _step(progress, label, index, total):
    if progress is not None:
        progress(label, index, total)


def write_paraview(out_dir, data: ReportData, progress=None) -> list[Path]:
    """``paraview/particles.vtu``, ``contacts.vtu``, ``mesh_<method>.vtu`` and ``results.pvd``."""
    from ..io.vtk import method_key, write_contacts_vtu, write_mesh_vtu, write_particles_vtu, write_pvd

    folder = Path(out_dir) / "paraview"
    mfem = [k for k, m in data.results.items() if m.mesh is not None]
    total = 3 + len(mfem)
    _step(progress, "ParaView: particles", 0, total)
    # fields in single precision: what ParaView draws, half the bytes (765 -> about 400 MB at 1e6 disks)
    files = [write_particles_vtu(folder / "particles.vtu", data.packing, data.results, float32=True)]
    _step(progress, "ParaView: contacts", 1, total)
    files.append(write_contacts_vtu(folder / "contacts.vtu", data.packing, data.contacts, data.results, float32=True))
    for n, k in enumerate(mfem):
        _step(progress, f"ParaView: mesh {k}", 2 + n, total)
        files.append(write_mesh_vtu(folder / f"mesh_{method_key(k)}.vtu", data.results[k]))
    _step(progress, "ParaView: collection", total - 1, total)
    files.append(write_pvd(folder / "results.pvd", [f.name for f in files]))
    return files


def _packing_table(data) -> dict:
    p, c = data.packing, data.contacts
    counts = np.bincount(np.concatenate([c.i, c.j]), minlength=p.n) if c.n else np.zeros(p.n, int)
    rattlers = int(np.sum(counts == 0))
    kept = p.n - rattlers
    return {"particles": p.n, "dimension": p.dim, "box": "[" + ", ".join(f"{v:g}" for v in p.extent) + "]",
            f"radius mean [{data.length}]": float(p.radii.mean()), "radius min": float(p.radii.min()),
            "radius max": float(p.radii.max()), "solid fraction": float(p.solid_fraction), "contacts": c.n,
            "coordination 2C/N": 2.0 * c.n / p.n if p.n else float("nan"),
            "coordination without rattlers": 2.0 * c.n / kept if kept else float("nan"), "rattlers": rattlers}


def report_tables(data) -> dict:
    """The report's tables: settlement, force balance, isotropic moduli (heading -> rows)."""
    from .elastic import isotropic_moduli
    from .figures import force_balance, method_label

    p = data.packing
    rows = []
    for k, m in data.results.items():
        st = data.settlements.get(k, {})
        row = st.get("row")
        rows.append({"method": method_label(k), f"settlement [{data.length}]": st.get("value"),
                     "at particle id": None if row is None else int(p.ids[row]), "rule": st.get("rule"),
                     "residual": m.residual, "DOFs": m.dofs, "seconds": m.seconds})
    tables = {"Settlement": rows}
    fb = force_balance(data)
    if fb:
        tables["Force balance: the load against the support reactions"] = fb
    try:
        mod = isotropic_moduli(data.tensor, p.dim)
    except Exception:  # noqa: BLE001 - a degenerate tensor: no moduli
        mod = None
    if mod is not None:
        unit = f"{data.force}/{data.length}" + ("" if p.dim == 2 else "²")
        tables["Isotropic moduli of the assembly tensor"] = [
            {"quantity": "E" + (" (plane strain)" if p.dim == 2 else ""), "value": mod["E"], "unit": unit},
            {"quantity": "ν", "value": mod["nu"], "unit": ""},
            {"quantity": "λ", "value": mod["lambda"], "unit": unit},
            {"quantity": "μ (from the normal stiffnesses)", "value": mod["mu"], "unit": unit},
            {"quantity": "mean a_ijij, i ≠ j (shear; not used)", "value": mod["G_shear"], "unit": unit},
        ]
    return tables


def _summary_text(data) -> str:
    from .figures import method_label

    p, c = data.packing, data.contacts
    kind = "disks" if p.dim == 2 else "spheres"
    parts = [f"{p.n} {kind} with {c.n} contacts (coordination {2 * c.n / max(p.n, 1):.2f}), solved by "
             + ", ".join(method_label(k) for k in data.results) + "."]
    st = [(method_label(k), s["value"]) for k, s in data.settlements.items() if s.get("value") is not None]
    if st:
        parts.append("Settlement: " + ", ".join(f"{k} {v:.4g} {data.length}" for k, v in st) + ".")
    parts.append(f"Units: lengths in {data.length}, forces in {data.force}; stresses tension positive.")
    return " ".join(parts)


_NOTES = [
    "Colour maps: a field that changes sign has a diverging map centred at zero (blue negative, red positive); "
    "a one-signed field a sequential map between its data limits.",
    "Fields of more than a few thousand particles are drawn as the mean of the particles in each cell of a grid; "
    "displacements as the mean movement per cell of a coarse grid.",
    "Isotropic moduli: lambda + 2 mu = mean a_iiii and lambda = mean a_iijj (i != j) of the assembly-average tensor; "
    "E = mu (3 lambda + 2 mu)/(lambda + mu), nu = lambda / (2 (lambda + mu)); in 2D the plane-strain constants "
    "of a unit thickness.",
    "The elastic solutions assume a half-space; the box's base and walls make the packing stiffer at depth.",
]


def draw_figures(fig_dir, data: ReportData, *, progress=None, formats=FIGURE_FORMATS, first: int = 0,
                 total: int | None = None, workers: int | None = None, builders=None) -> list:
    """Draw every figure of :data:`grainpolar.report.figures.FIGURES` into ``fig_dir``.

    The figure builders run in up to ``workers`` forked processes (default:
    the CPU count, at most one per builder): matplotlib draws on one core,
    and the figures are independent.  The files are the same as drawn in
    one process; where ``fork`` is not available they are drawn here.
    ``builders`` replaces the list of builders: callables ``builder(data)``
    returning a list of :class:`grainpolar.report.figures.Figure` (an
    example's own figures; closures are fine, the workers are forked).

    Returns
    -------
    list of (list of Path, str)
        Each figure's files (one per format) and caption, in report order.
    """
    job = start_figures(fig_dir, data, formats=formats, workers=workers, builders=builders)
    return job.collect(progress=progress, first=first, total=total)


class FigureJob:
    """Figures being drawn by forked workers (:func:`start_figures`); :meth:`collect` waits for them.

    Between the start and :meth:`collect` the calling process is free: the
    report writes the ParaView files and ``report_data.npz`` meanwhile (disk
    writes beside the workers' drawing).
    """

    def __init__(self, fig_dir, data, formats, builders, pool=None, jobs=None):
        self.fig_dir, self.data, self.formats, self.builders = fig_dir, data, formats, builders
        self._pool, self._jobs = pool, jobs

    def collect(self, progress=None, first: int = 0, total: int | None = None) -> list:
        """Wait for (or, without workers, draw) every figure; ``progress(label, first + k, total)`` per builder."""
        n = len(self.builders)
        total = n if total is None else total
        out = []
        try:
            for k in range(n):
                _step(progress, _label(self.builders[k]), first + k, total)
                if self._jobs is None:
                    out.append(_draw_builder(self.builders[k], self.fig_dir, self.data, self.formats))
                else:
                    out.append(self._jobs[k].result())
        finally:
            self.close()
        return [entry for part in out for entry in part]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            _FORKED.clear()


def start_figures(fig_dir, data: ReportData, *, formats=FIGURE_FORMATS, workers: int | None = None,
                  builders=None) -> FigureJob:
    """Start drawing the figures in forked workers and return at once (see :func:`draw_figures`)."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    from .figures import FIGURES

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    builders = list(FIGURES if builders is None else builders)
    n = len(builders)
    if n == 0:
        return FigureJob(fig_dir, data, formats, builders)
    workers = min(n, os.cpu_count() or 1) if workers is None else max(1, min(workers, n))
    if workers == 1 or "fork" not in mp.get_all_start_methods() or _FORKED:
        return FigureJob(fig_dir, data, formats, builders)  # drawn here, in collect
    while _PYPLOT:  # a thread importing it (preload_pyplot) holds import locks: no fork before it ends
        _PYPLOT.pop().join()
    if not _WARMED:  # imported and warmed once, here, not in each worker (0.5 s of CPU apiece)
        _warm_pyplot()
    # the children read it, nothing is pickled
    _FORKED.update(data=data, fig_dir=fig_dir, formats=formats, builders=builders)
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"))
    try:
        # the longest builders first, so that the shorter ones fill the workers' remaining time
        # (the workers take the next job when free; at 2D 1e6 the last one ended 0.6 s after the other)
        order = sorted(range(n), key=lambda k: _cost_rank(builders[k]))
        jobs = {k: pool.submit(_draw_forked, k) for k in order}
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        _FORKED.clear()
        raise
    return FigureJob(fig_dir, data, formats, builders, pool, jobs)


def _warm_pyplot() -> None:
    """Import pyplot and draw a small figure with math text to PNG and SVG once.

    What the first drawing of a process builds (the math-text parser's grammar,
    the fonts, the tick machinery: 0.2-0.3 s) is then inherited by every forked
    figure worker instead of being built again in each.
    """
    import io

    from ..plots import _pyplot

    plt = _pyplot()
    fig = plt.figure(figsize=(2.0, 1.5))
    ax = fig.add_subplot()
    ax.plot([0.0, 1.0], [0.0, 1.0], marker="o")
    # every kind of glyph the figures' labels use: Greek, italic, digits and brackets in math text
    ax.set_xlabel(r"$(\sigma_{xx} + \omega_z)^{1/2}$ [force/length]")
    ax.set_title("title\nline")
    for fmt in ("png", "svg"):
        fig.savefig(io.BytesIO(), format=fmt, dpi=_DPI)
    plt.close(fig)
    _WARMED.append(True)


_FORKED: dict = {}
_WARMED: list = []  # [True] once _warm_pyplot ran in this process
_PYPLOT: list = []  # the thread of preload_pyplot, joined before the figure workers are forked


def preload_pyplot() -> None:
    """Start importing matplotlib's pyplot in a thread, for :func:`start_figures` (which waits for it).

    The import takes about 0.4 s of one core.  Started before the result
    tables and the report data are written (pyarrow, zlib and the file
    writes release the GIL), it overlaps them instead of delaying the
    figure workers (2D 1e6 disks: about 0.25 s of the report's 2.3 s).
    """
    import threading

    if _WARMED or _PYPLOT:
        return
    thread = threading.Thread(target=_warm_pyplot, name="grainpolar-pyplot", daemon=True)
    thread.start()
    _PYPLOT.append(thread)


#: the report's builders from the longest to the shortest (measured at 2D 1e6 disks: 1.1, 0.8, 0.5, 0.4,
#: 0.2, 0.15 s of CPU); other builders (an example's own) come after these
_BY_COST = ("fig_fields", "fig_stress_fields", "fig_movement_fields", "fig_differences", "fig_force_chains",
            "fig_stress_depth", "fig_out_of_balance", "fig_displacements", "fig_surface_settlement",
            "fig_settlement_profile")


def _cost_rank(builder) -> int:
    name = getattr(builder, "__name__", "")
    return _BY_COST.index(name) if name in _BY_COST else len(_BY_COST)


def _label(builder) -> str:
    name = getattr(builder, "__name__", "figure")
    return "figures: " + name.removeprefix("fig_").replace("_", " ")


def _draw_forked(k: int) -> list:
    return _draw_builder(_FORKED["builders"][k], _FORKED["fig_dir"], _FORKED["data"], _FORKED["formats"])


def _draw_builder(builder, fig_dir: Path, data: ReportData, formats) -> list:
    """The figures of one builder: ``[(paths, caption), ...]``."""
    from ..plots import _pyplot

    plt = _pyplot()
    figures = []
    for f in builder(data):
        paths = []
        try:
            for n, fmt in enumerate(formats):
                path = fig_dir / f"{f.name}.{fmt}"
                meta = {"Date": None} if fmt == "svg" else {}
                f.fig.savefig(path, format=fmt, dpi=_DPI, metadata=meta)  # constrained layout: no tight box needed
                paths.append(path)
                if n == 0:  # the layout is settled by the first draw: the other formats keep it, not redo it
                    f.fig.set_layout_engine("none")
        finally:
            plt.close(f.fig)
        figures.append((paths, f.caption))
    return figures


def write_document(out_dir, data: ReportData, figures, *, title=None, summary=None, findings=(), sections=(),
                   extra_figures=(), notes=(), tables=None, paraview: bool = True):
    """``report.md`` and ``report.html`` of a case from its drawn figures (see :func:`write_case_report`)."""
    redraw = ("report_data.npz (what `grainpolar report` redraws this report from), "
              if (Path(out_dir) / DATA_FILE).is_file() else "")
    secs = [Section("Files", "ParaView: open paraview/results.pvd (particles: Point Gaussian representation scaled "
                    "by 'radius'; contacts as lines; each MFEM mesh with its nodal fields).  Figures: figures/ "
                    f"(PNG and SVG).  Data: {redraw}summary.json and <method>_particles.csv.")] if paraview else []
    timings = {k: dict(m.timings) | {"total": m.seconds} for k, m in data.results.items()}
    # an example's table of the same heading replaces the generic one in place; new ones come after
    all_tables = report_tables(data) | dict(tables or {})
    return write_report(
        out_dir, title or data.title, summary=_summary_text(data) if summary is None else summary, findings=findings,
        tables=all_tables, packing=_packing_table(data), figures=list(figures) + list(extra_figures),
        timings=timings, versions=collect_versions(), case_text=data.case_text, notes=list(_NOTES) + list(notes),
        sections=list(secs) + list(sections),
    )


def write_case_report(out_dir, data: ReportData, *, progress=None, paraview: bool = True, formats=FIGURE_FORMATS,
                      title: str | None = None, summary: str | None = None, findings=(), sections=(),
                      extra_figures=(), notes=(), tables=None, figure_builders=(), save_data: bool = False,
                      early=None) -> dict:
    """Draw every figure of a case and write the report (and the ParaView files) into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        The output folder (or the staging folder of one).
    data : ReportData
    progress : callable, optional
        ``progress(label, index, total)`` before each step (figures one by one).
    paraview : bool
        Also write ``paraview/`` (see :func:`write_paraview`).
    formats : sequence of str
        Figure formats; the PNG is embedded in the HTML.
    title : str, optional
        Default ``data.title``.
    summary : str, optional
        The report's opening paragraph (default: counts and settlements).
    findings, sections, extra_figures, notes
        An example's own content, passed on to
        :func:`grainpolar.report.write_report` (``extra_figures``, already
        drawn files, come after the case figures).
    tables : dict, optional
        An example's tables (heading -> rows): one with the heading of a
        generic table (e.g. ``"Settlement"``) replaces it, the others follow.
    figure_builders : sequence of callable
        An example's own figure builders, ``builder(data)`` returning a list
        of :class:`grainpolar.report.figures.Figure`; drawn with the case
        figures in the same forked workers, and placed before them.
    save_data : bool
        Also write ``report_data.npz`` (what ``grainpolar report`` redraws
        from); the report is then drawn from its single-precision fields
        (:meth:`ReportData.single_precision`), as a redraw will be.
    early : grainpolar.report.early.EarlyFigures, optional
        Figure workers forked while the case solved (:func:`grainpolar.report.early.start`):
        they draw the figures when they can (the report's own builders,
        the packing they inherited), else the figures are drawn as without
        them; closed in either case.

    The report data is written first (beside the pyplot import of
    :func:`preload_pyplot`, when started), then the figures are drawn by
    forked workers while this process writes the ParaView files (at a
    million disks about 0.3 GB of disk writes beside the drawing).

    Returns
    -------
    dict
        ``figures`` (list of (paths, caption)), ``report`` (md, html),
        ``paraview`` (paths), ``seconds`` (per stage).
    """
    from .figures import FIGURES

    out_dir = Path(out_dir)
    seconds = {}
    builders = list(figure_builders) + list(FIGURES)
    total = len(builders) + 2 + (1 if paraview else 0)
    pv = []
    if save_data:
        data = data.single_precision()
        out_dir.mkdir(parents=True, exist_ok=True)
    job = None
    if early is not None:
        try:
            if early.usable(data, builders):  # the workers draw while this process writes the data file
                job = early.submit(out_dir / "figures", data, formats, builders)
        except Exception as exc:  # noqa: BLE001  (no shared file, data that does not pickle: drawn the usual way)
            log.debug("figure workers of the solve not used: %s", exc)
        finally:
            if job is None:
                early.close()

    def save():
        t0 = time.perf_counter()
        data.save(out_dir / DATA_FILE)
        seconds["save data"] = time.perf_counter() - t0

    unsaved = save_data
    if job is None:
        if unsaved:  # before the usual workers: while the pyplot import of preload_pyplot, if any, ends beside it
            save()
            unsaved = False
        job = start_figures(out_dir / "figures", data, formats=formats, builders=builders)
    try:
        if unsaved:  # beside the early workers' drawing
            save()
        if paraview:
            t0 = time.perf_counter()
            pv = write_paraview(out_dir, data, progress=None if progress is None else
                                (lambda lab, i, n: progress(lab, 0, total)))
            seconds["paraview"] = time.perf_counter() - t0
    except BaseException:
        job.close()
        raise
    t0 = time.perf_counter()
    figures = job.collect(progress=progress, first=int(paraview), total=total)
    # the figures' wall time beyond the writes done meanwhile (all of it when drawn here, in collect):
    # the stages add up to the report's wall time
    seconds["figures"] = time.perf_counter() - t0
    _step(progress, "report", total - 1, total)
    t0 = time.perf_counter()
    md, html = write_document(out_dir, data, figures, title=title, summary=summary, findings=findings,
                              sections=sections, extra_figures=extra_figures, notes=notes, tables=tables,
                              paraview=paraview)
    seconds["report"] = time.perf_counter() - t0
    _step(progress, "done", total, total)
    return {"figures": figures, "report": (md, html), "paraview": pv, "seconds": seconds}


def render_folder(out_dir, *, progress=None, paraview: bool = False) -> dict:
    """Redraw the report of a finished output folder from its ``report_data.npz``, without solving.

    The figures are drawn into a staging folder that then replaces
    ``figures/`` (:func:`grainpolar.output.staged_folder`); ``report.md`` and
    ``report.html`` are then replaced atomically.  With ``paraview`` the
    ParaView files are written again too.

    Raises
    ------
    InputFileError
        No such folder, or it has no report data (``grainpolar run --no-report``).
    """
    from ..errors import InputFileError
    from ..output import staged_folder
    from .figures import FIGURES

    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise InputFileError(out_dir, "no such output folder")
    seconds = {}
    t0 = time.perf_counter()
    data = ReportData.load(out_dir / DATA_FILE)
    seconds["load"] = time.perf_counter() - t0
    total = len(FIGURES) + 1 + int(paraview)
    t0 = time.perf_counter()
    final = out_dir / "figures"
    from .steps import folder_step_report

    step_builders, step_sections = folder_step_report(out_dir, data)  # a nonlinear run's step figures
    total += len(step_builders)
    with staged_folder(final, force=True) as tmp:
        drawn = draw_figures(tmp, data, progress=progress, total=total, builders=step_builders + list(FIGURES))
    figures = [([final / p.name for p in paths], cap) for paths, cap in drawn]
    seconds["figures"] = time.perf_counter() - t0
    _step(progress, "report", len(FIGURES) + len(step_builders), total)
    t0 = time.perf_counter()
    md, html = write_document(out_dir, data, figures, paraview=(out_dir / "paraview").is_dir() or paraview,
                              sections=step_sections)
    seconds["report"] = time.perf_counter() - t0
    pv = []
    if paraview:
        _step(progress, "ParaView files", total - 1, total)
        pv = write_paraview(out_dir, data)
    _step(progress, "done", total, total)
    return {"figures": figures, "report": (md, html), "paraview": pv, "seconds": seconds}
