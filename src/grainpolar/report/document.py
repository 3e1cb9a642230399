"""A run report: ``report.md`` (figures linked) and ``report.html`` (self-contained).

One call writes both::

    from grainpolar.report import Finding, write_report, packing_statistics
    write_report(
        "results",
        "Strip load on a disk packing (Chang & Ma, section 4)",
        summary="What was run and what came out, in a paragraph.",
        findings=[Finding("MFEM settlement below the DEM's", {"MFEM/DEM": 0.946}, holds=True)],
        settlement=[{"method": "dem", "settlement [in]": 0.278}, ...],
        packing=packing_statistics(packing, contacts),
        case_text=open("case.toml").read(),
        timings={"dem": {"assembly": 0.01, "solve": 0.02}},
        figures=[("results/fig5_displacements.png", "Displacements, DEM vs MFEM (Fig. 5)")],
    )

The HTML embeds each figure as a base64 PNG (``<img src="data:image/png;base64,...">``),
escapes every text with :func:`html.escape` and carries its own small style
sheet, so the one file can be mailed or archived.  Both files are written
atomically (a temporary file in the same folder, then :func:`os.replace`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
import numbers
import os
import platform
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import OutputError, ParameterError

__all__ = [
    "Finding",
    "FigureEntry",
    "Section",
    "packing_statistics",
    "collect_versions",
    "write_report",
    "render_markdown",
    "render_html",
]


# ------------------------------------------------------------------ content
@dataclass
class Finding:
    """One checked statement.

    Parameters
    ----------
    statement : str
        What is claimed, e.g. "MFEM settles less than the DEM (paper: 0.263 vs 0.278 in)".
    values : dict or str
        What was measured, e.g. ``{"DEM [in]": 0.257, "MFEM [in]": 0.286}``.
    holds : bool or None
        Whether the statement holds; None when not decided.
    count : (int, int) or str, optional
        How often it holds over several runs: ``(5, 6)`` is written "5 of 6".
    unit : str
        What the count counts ("packings", "seeds", ...).
    """

    statement: str
    values: dict | str = field(default_factory=dict)
    holds: bool | None = None
    count: tuple | str | None = None
    unit: str = "runs"

    def verdict(self) -> str:
        """``holds``, ``does not hold``, ``5 of 6 runs`` or ``not decided``."""
        parts = []
        if self.holds is not None:
            parts.append("holds" if self.holds else "does not hold")
        if self.count is not None:
            c = self.count
            parts.append(c if isinstance(c, str) else f"{int(c[0])} of {int(c[1])} {self.unit}")
        return ", ".join(parts) if parts else "not decided"

    def measured(self) -> str:
        if isinstance(self.values, str):
            return self.values
        return "; ".join(f"{k} = {_fmt(v)}" for k, v in self.values.items())


@dataclass
class FigureEntry:
    """A figure: its file(s) and caption.

    ``path`` is one file or several (e.g. what :func:`grainpolar.plots.save_figure`
    returns); the PNG among them is embedded in the HTML and linked in the
    Markdown (else the first file is linked).
    """

    path: str | os.PathLike | list
    caption: str = ""

    def files(self) -> list[Path]:
        p = self.path
        return [Path(x) for x in p] if isinstance(p, (list, tuple)) else [Path(p)]

    def png(self) -> Path | None:
        for f in self.files():
            if f.suffix.lower() == ".png":
                return f
        f = self.files()[0]
        alt = f.with_suffix(".png")
        return alt if alt.is_file() else None


@dataclass
class Section:
    """An extra section: a heading, paragraphs of text and/or a table.

    ``text`` paragraphs are separated by blank lines; ``table`` as in
    :func:`write_report`'s ``tables``; ``pre`` is shown verbatim.
    """

    title: str
    text: str = ""
    table: object = None
    pre: str | None = None


def packing_statistics(packing, contacts=None) -> dict:
    """The counts a report states about a packing.

    Returns
    -------
    dict
        ``particles``, ``dimension``, ``box``, ``radius mean / min / max``,
        ``solid fraction``, and with contacts ``contacts``, ``coordination
        2C/N``, ``coordination without rattlers`` and ``rattlers`` (particles
        without contacts).
    """
    r = packing.radii
    out = {
        "particles": int(packing.n),
        "dimension": int(packing.dim),
        "box": "[" + ", ".join(f"{v:g}" for v in packing.extent) + "]",
        "radius mean": float(r.mean()) if r.size else math.nan,
        "radius min": float(r.min()) if r.size else math.nan,
        "radius max": float(r.max()) if r.size else math.nan,
        "solid fraction": packing.solid_fraction,
    }
    if contacts is not None:
        counts = contacts.counts(packing.n)
        rattlers = int(np.sum(counts == 0))
        out["contacts"] = int(contacts.n)
        out["coordination 2C/N"] = 2.0 * contacts.n / packing.n if packing.n else math.nan
        kept = packing.n - rattlers
        out["coordination without rattlers"] = 2.0 * contacts.n / kept if kept else math.nan
        out["rattlers"] = rattlers
    return out


def collect_versions() -> dict:
    """Versions of grainpolar, python, numpy, scipy (those of ``summary.json``), matplotlib and meshio, and the platform."""
    from importlib import metadata

    from ..results import _versions

    out = dict(_versions())
    for name in ("matplotlib", "meshio"):
        try:  # from the installed metadata: importing them here took 0.2 s where the figures were drawn elsewhere
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:  # optional
            pass
    out["platform"] = platform.platform()
    return out


# ------------------------------------------------------------------ tables
def _fmt(v) -> str:
    """A cell: floats to 4 significant digits, bools as yes/no, None empty."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        x = float(v)
        if math.isnan(x):
            return "–"
        return f"{x:.4g}"
    return str(v)


def _table(data) -> tuple[list[str], list[list[str]]]:
    """Header and formatted rows from a list of dicts, ``(header, rows)`` or a dict."""
    if isinstance(data, dict):
        return ["quantity", "value"], [[str(k), _fmt(v)] for k, v in data.items()]
    if isinstance(data, tuple) and len(data) == 2 and not isinstance(data[0], dict):
        header, rows = data
        return [str(h) for h in header], [[_fmt(v) for v in row] for row in rows]
    rows = list(data)
    if not rows:
        return [], []
    if not all(isinstance(r, dict) for r in rows):
        msg = "a table is a list of dicts, a (header, rows) pair or a dict"
        raise ParameterError(msg)
    header = []
    for r in rows:
        header += [k for k in r if k not in header]
    return [str(h) for h in header], [[_fmt(r.get(h)) for h in header] for r in rows]


def _timing_table(timings) -> tuple[list[str], list[list[str]]]:
    """``{method: {stage: s}}`` as a method x stage table, ``{name: s}`` as two columns."""
    if timings and all(isinstance(v, dict) for v in timings.values()):
        stages = []
        for t in timings.values():
            stages += [k for k in t if k not in stages]
        header = ["method"] + [f"{s} [s]" for s in stages]
        return header, [[str(m)] + [_fmt(t.get(s)) for s in stages] for m, t in timings.items()]
    return ["step", "time [s]"], [[str(k), _fmt(v)] for k, v in timings.items()]


# --------------------------------------------------------------- the report
def _sections(title, summary, findings, tables, packing, figures, timings, versions, case_text, notes, sections):
    """The report as a neutral list of blocks, shared by both renderers."""
    blocks = [("h1", title), ("meta", f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC")]
    if summary:
        blocks.append(("text", summary))
    if findings:
        rows = [[str(k + 1), f.statement, f.measured(), f.verdict()] for k, f in enumerate(findings)]
        blocks += [("h2", "Findings"), ("findings", (["#", "finding", "measured", "verdict"], rows, findings))]
    for name, data in (tables or {}).items():
        blocks += [("h2", name), ("table", _table(data))]
    if packing:
        blocks += [("h2", "Packing"), ("table", _table(packing))]
    if figures:
        blocks.append(("h2", "Figures"))
        blocks += [("figure", (k + 1, f)) for k, f in enumerate(figures)]
    for s in sections or ():
        blocks.append(("h2", s.title))
        if s.text:
            blocks.append(("text", s.text))
        if s.table is not None:
            blocks.append(("table", _table(s.table)))
        if s.pre is not None:
            blocks.append(("pre", s.pre))
    if notes:
        blocks += [("h2", "Notes"), ("list", [notes] if isinstance(notes, str) else list(notes))]
    if timings:
        blocks += [("h2", "Timings"), ("table", _timing_table(timings))]
    if versions:
        blocks += [("h2", "Versions"), ("table", _table(versions))]
    if case_text:
        blocks += [("h2", "Case"), ("pre", case_text)]
    return blocks


def _md_cell(s: str) -> str:
    return s.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _md_table(header, rows) -> str:
    if not header:
        return "(empty)\n"
    lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _rel(path: Path, out_dir: Path) -> str:
    try:
        return Path(os.path.relpath(Path(path).resolve(), out_dir.resolve())).as_posix()
    except ValueError:  # another drive on Windows
        return Path(path).resolve().as_posix()


def render_markdown(blocks, out_dir: Path) -> str:
    """The Markdown text of the report blocks (figures linked relative to ``out_dir``)."""
    out = []
    for kind, data in blocks:
        if kind == "h1":
            out.append(f"# {data}\n")
        elif kind == "h2":
            out.append(f"## {data}\n")
        elif kind == "meta":
            out.append(f"*{data}*\n")
        elif kind == "text":
            out.append(data.strip() + "\n")
        elif kind == "table":
            out.append(_md_table(*data))
        elif kind == "findings":
            header, rows, _ = data
            out.append(_md_table(header, rows))
        elif kind == "figure":
            k, f = data
            link = f.png() or f.files()[0]
            cap = f.caption.replace("\n", " ")
            out.append(f"![Figure {k}: {_md_cell(cap)}]({_rel(link, out_dir)})\n\n**Figure {k}.** {cap}\n")
            others = [p for p in f.files() if p != link]
            if others:
                out.append("Also: " + ", ".join(f"[{p.suffix.lstrip('.')}]({_rel(p, out_dir)})" for p in others) + "\n")
        elif kind == "list":
            out.append("\n".join(f"- {item}" for item in data) + "\n")
        elif kind == "pre":
            fence = "````" if "```" in data else "```"
            out.append(f"{fence}\n{data.rstrip()}\n{fence}\n")
    return "\n".join(out)


_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; max-width: 1100px; margin: 2em auto;
       padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; border-bottom: 2px solid #ccc; padding-bottom: .2em; }
h2 { font-size: 1.25em; margin-top: 1.8em; border-bottom: 1px solid #ddd; }
.meta { color: #777; font-size: .9em; }
table { border-collapse: collapse; margin: .6em 0; font-size: .92em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.holds td.verdict { background: #e3f4e1; color: #1d5e1a; font-weight: 600; }
tr.fails td.verdict { background: #fbe3e1; color: #8a1c12; font-weight: 600; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: .92em; color: #444; }
pre { background: #f7f7f7; border: 1px solid #e2e2e2; padding: .8em; overflow-x: auto; font-size: .88em; }
.missing { color: #8a1c12; }
"""


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _html_table(header, rows, row_classes=None) -> str:
    e = html.escape
    if not header:
        return "<p>(empty)</p>"
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr></thead>", "<tbody>"]
    for k, row in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        cells = []
        for j, c in enumerate(row):
            klass = "verdict" if row_classes is not None and j == len(row) - 1 else "num" if _is_number(c) else ""
            cells.append(f'<td class="{klass}">{e(c)}</td>' if klass else f"<td>{e(c)}</td>")
        out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def render_html(blocks) -> str:
    """The self-contained HTML text of the report blocks (PNG figures embedded)."""
    e = html.escape
    title = next((d for k, d in blocks if k == "h1"), "report")
    body = []
    for kind, data in blocks:
        if kind == "h1":
            body.append(f"<h1>{e(data)}</h1>")
        elif kind == "h2":
            body.append(f"<h2>{e(data)}</h2>")
        elif kind == "meta":
            body.append(f'<p class="meta">{e(data)}</p>')
        elif kind == "text":
            body += [f"<p>{e(p.strip())}</p>" for p in data.strip().split("\n\n") if p.strip()]
        elif kind == "table":
            body.append(_html_table(*data))
        elif kind == "findings":
            header, rows, findings = data
            classes = [None if f.holds is None else "holds" if f.holds else "fails" for f in findings]
            body.append(_html_table(header, rows, classes))
        elif kind == "figure":
            k, f = data
            png = f.png()
            cap = f"<figcaption><b>Figure {k}.</b> {e(f.caption)}</figcaption>"
            if png is not None and png.is_file():
                b64 = base64.b64encode(png.read_bytes()).decode("ascii")
                alt = e(f"Figure {k}: {f.caption}", quote=True)
                body.append(f'<figure><img src="data:image/png;base64,{b64}" alt="{alt}">{cap}</figure>')
            else:
                missing = e(str(f.files()[0]))
                body.append(f'<figure><p class="missing">(no PNG of this figure: {missing})</p>{cap}</figure>')
        elif kind == "list":
            body.append("<ul>" + "".join(f"<li>{e(str(item))}</li>" for item in data) + "</ul>")
        elif kind == "pre":
            body.append(f"<pre>{e(data.rstrip())}</pre>")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary sibling, then rename it over ``path`` (ordinary permissions)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "x", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _as_figure(entry) -> FigureEntry:
    if isinstance(entry, FigureEntry):
        return entry
    if isinstance(entry, dict):
        return FigureEntry(entry["path"], entry.get("caption", ""))
    if isinstance(entry, (tuple, list)) and len(entry) == 2 and isinstance(entry[1], str):
        return FigureEntry(entry[0], entry[1])
    return FigureEntry(entry, "")


def _as_finding(entry) -> Finding:
    if isinstance(entry, Finding):
        return entry
    if isinstance(entry, dict):
        return Finding(**entry)
    msg = f"a finding is a Finding or a dict of its fields, got {type(entry).__name__}"
    raise ParameterError(msg)


def write_report(
    out_dir,
    title: str,
    *,
    summary: str = "",
    findings=(),
    settlement=None,
    tables: dict | None = None,
    packing: dict | None = None,
    figures=(),
    timings: dict | None = None,
    versions: dict | None = None,
    case_text: str | None = None,
    notes=(),
    sections=(),
    name: str = "report",
) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or path-like
        Made if missing.  The Markdown links figures relative to it.
    title : str
    summary : str
        Paragraphs (blank-line separated) under the title.
    findings : sequence of Finding or dict
        Checked statements: a table with the measured values and the verdict
        ("holds", "does not hold", "5 of 6 packings").
    settlement : table, optional
        The settlement table, e.g. ``[{"method": "dem", "settlement [in]": 0.278,
        "paper [in]": 0.278}, ...]``, under the heading "Settlement".
    tables : dict of str -> table, optional
        Heading -> a list of dicts (one per row; keys are the columns, e.g.
        ``[{"method": "dem", "time [s]": 0.05}]``), a ``(header, rows)`` pair, or a dict (two columns).  Floats are written
        with 4 significant digits.
    packing : dict, optional
        Packing statistics, e.g. :func:`packing_statistics`.
    figures : sequence
        ``(path or paths, caption)`` pairs, dicts ``{"path", "caption"}`` or
        :class:`FigureEntry`; the PNG is embedded in the HTML.
    timings : dict, optional
        ``{method: {stage: seconds}}`` or ``{step: seconds}``.
    versions : dict, optional
        Default :func:`collect_versions`; pass ``{}`` to leave the section out.
    case_text : str, optional
        The case file (TOML), shown verbatim.
    notes : str or sequence of str
        A bulleted list (e.g. deviations from the paper, things left undone).
    sections : sequence of Section
        Extra sections, after the figures.
    name : str
        File stem (default ``report``).

    Returns
    -------
    (Path, Path)
        The Markdown and HTML files.

    Raises
    ------
    OutputError
        The folder or a file cannot be written.
    ParameterError
        A malformed table or finding.
    """
    out_dir = Path(out_dir)
    findings = [_as_finding(f) for f in findings]
    figures = [_as_figure(f) for f in figures]
    versions = collect_versions() if versions is None else versions
    tables = ({"Settlement": settlement} if settlement is not None else {}) | dict(tables or {})
    blocks = _sections(title, summary, findings, tables, packing, figures, timings, versions, case_text, notes,
                       sections)
    md_path, html_path = out_dir / f"{name}.md", out_dir / f"{name}.html"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_atomic(md_path, render_markdown(blocks, out_dir))
        _write_atomic(html_path, render_html(blocks))
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot write the report ({exc})") from exc
    return md_path, html_path
