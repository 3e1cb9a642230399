"""Run reports: the document writer and the report of a whole case.

Modules::

    document.py   report.md / report.html from blocks (findings, tables, figures): write_report
    data.py       ReportData: what a finished output folder holds to re-render (report_data.npz)
    fields.py     colour limits by the data, particles binned on grids, coarse displacement grids
    elastic.py    isotropic moduli from the assembly tensor; strip load and Boussinesq closed forms
    figures.py    the figures of a case (fields, settlement profile, stress against depth, ...)
    case.py       write_case_report(out_dir, data): every figure, ParaView files and the report

``from grainpolar.report import write_report, Finding, packing_statistics``
works as before this package was split.
"""

from .document import (
    FigureEntry,
    Finding,
    Section,
    collect_versions,
    packing_statistics,
    render_html,
    render_markdown,
    write_report,
)

__all__ = [
    "Finding",
    "FigureEntry",
    "Section",
    "packing_statistics",
    "collect_versions",
    "write_report",
    "render_markdown",
    "render_html",
    "ReportData",
    "write_case_report",
    "render_folder",
]


def __getattr__(name):  # the case report pulls in matplotlib: import it on use
    if name == "ReportData":
        from .data import ReportData

        return ReportData
    if name in ("write_case_report", "render_folder"):
        from . import case as _case

        return getattr(_case, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
