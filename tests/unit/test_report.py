"""The report writer: Markdown with relative links, self-contained HTML, atomic writes."""

import base64
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from grainpolar.contacts import detect_contacts  # noqa: E402
from grainpolar.errors import ParameterError  # noqa: E402
from grainpolar.io import read_packing  # noqa: E402
from grainpolar.plots import plot_packing, save_figure  # noqa: E402
from grainpolar.report import Finding, Section, collect_versions, packing_statistics, write_report  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "yade_strip_small"
CASE = """[packing]
file = "packing.csv"   # a <comment> & more
[springs]
kn = 1000.0
"""
SETTLEMENT = [
    {"method": "dem", "settlement [in]": 0.25712, "paper [in]": 0.278},
    {"method": "mfem", "settlement [in]": 0.28515, "paper [in]": 0.263},
    {"method": "mfem-no-rotation", "settlement [in]": 0.22301, "paper [in]": 0.227},
]


@pytest.fixture(scope="module")
def packing():
    P = read_packing(DATA / "packing.csv", box=[0.0, 0.0, 5.0, 4.5])
    return P, detect_contacts(P, 0.01)


@pytest.fixture()
def report(tmp_path, packing):
    P, C = packing
    out = tmp_path / "results"
    ax = plot_packing(P, C)
    figs = save_figure(ax.figure, out / "figures" / "fig2_packing", close=True)
    findings = [
        Finding("MFEM settles less than the DEM", {"MFEM/DEM": 1.109, "paper": 0.946}, holds=False),
        Finding("no rotation settles less", {"ratio": 0.782}, holds=True, count=(5, 6), unit="packings"),
        {"statement": "tension below the load", "values": "s11 > 0 in 12 particles", "count": "most seeds"},
    ]
    md, html = write_report(
        out,
        "Strip load <small>",
        summary="First paragraph.\n\nSecond & last paragraph.",
        findings=findings,
        settlement=SETTLEMENT,
        packing=packing_statistics(P, C),
        figures=[(figs, "The packing & its contacts (Fig. 2)")],
        timings={"dem": {"assembly": 0.0123, "solve": 0.0045}, "mfem": {"solve": 0.02}},
        case_text=CASE,
        notes=["mean radius 0.19 in, not the paper's 0.25 in"],
        sections=[Section("Mesh", text="2 x 2 quad16.", table={"nodes": 49, "elements": 4})],
    )
    return out, md, html, figs


def test_files_written_and_no_temporaries(report):
    out, md, html, _ = report
    assert md == out / "report.md" and html == out / "report.html"
    assert md.stat().st_size > 0 and html.stat().st_size > 0
    assert sorted(p.name for p in out.iterdir()) == ["figures", "report.html", "report.md"]


def test_markdown_tables_and_relative_links(report):
    out, md, _, _ = report
    text = md.read_text()
    assert text.startswith("# Strip load <small>")
    assert "](figures/fig2_packing.png)" in text and "[svg](figures/fig2_packing.svg)" in text
    assert "| method | settlement [in] | paper [in] |" in text
    assert "| mfem-no-rotation | 0.223 | 0.227 |" in text  # 4 significant digits
    assert "| 2 | no rotation settles less | ratio = 0.782 | holds, 5 of 6 packings |" in text
    assert "| 1 | MFEM settles less than the DEM | MFEM/DEM = 1.109; paper = 0.946 | does not hold |" in text
    assert "most seeds" in text
    assert "| particles | 159 |" in text and "| contacts | 292 |" in text
    assert "```\n[packing]" in text
    assert "| dem | 0.0123 | 0.0045 |" in text and "| mfem |  | 0.02 |" in text


def test_html_self_contained_with_embedded_png(report):
    _, _, html, figs = report
    text = html.read_text()
    assert text.startswith("<!DOCTYPE html>") and "<style>" in text
    (b64,) = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert base64.b64decode(b64) == figs[0].read_bytes()
    assert "src=\"figures/" not in text and "http" not in text.split("<body>")[1].split("data:image")[0]
    assert "<td>mfem-no-rotation</td>" in text and ">0.223</td>" in text
    assert '<tr class="holds">' in text and '<tr class="fails">' in text
    assert "<h1>Strip load &lt;small&gt;</h1>" in text
    assert "<pre>[packing]\nfile = &quot;packing.csv&quot;   # a &lt;comment&gt; &amp; more" in text
    assert "<p>Second &amp; last paragraph.</p>" in text
    assert "The packing &amp; its contacts (Fig. 2)" in text
    assert "<h2>Versions</h2>" in text and f"<td>{collect_versions()['numpy']}</td>" in text


def test_missing_png_is_reported_not_fatal(tmp_path):
    md, html = write_report(tmp_path, "t", figures=[(tmp_path / "nope.svg", "lost")], versions={})
    assert "no PNG of this figure" in html.read_text()
    assert "](nope.svg)" in md.read_text()
    assert "Versions" not in md.read_text()


def test_overwrite_replaces(tmp_path):
    write_report(tmp_path, "first", versions={})
    md, _ = write_report(tmp_path, "second", versions={})
    assert md.read_text().startswith("# second")


def test_packing_statistics(packing):
    P, C = packing
    s = packing_statistics(P, C)
    assert s["particles"] == 159 and s["contacts"] == C.n
    assert s["coordination 2C/N"] == pytest.approx(2 * C.n / 159)
    assert s["solid fraction"] == pytest.approx(np.pi * np.sum(P.radii**2) / 22.5)
    assert s["rattlers"] == int(np.sum(C.counts(P.n) == 0))


def test_findings_verdicts():
    assert Finding("a", holds=True).verdict() == "holds"
    assert Finding("a", holds=False, count=(1, 3), unit="seeds").verdict() == "does not hold, 1 of 3 seeds"
    assert Finding("a").verdict() == "not decided"


def test_bad_table_and_finding(tmp_path):
    with pytest.raises(ParameterError, match="table"):
        write_report(tmp_path, "t", tables={"x": [1, 2]}, versions={})
    with pytest.raises(ParameterError, match="finding"):
        write_report(tmp_path, "t", findings=["just text"], versions={})
    plt.close("all")
