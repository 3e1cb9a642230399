"""The case report: `grainpolar run` writes it, `grainpolar report` redraws it, and the data behind its figures."""

from __future__ import annotations

import re
import shutil

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from grainpolar import cli  # noqa: E402
from grainpolar.report import elastic, fields  # noqa: E402
from grainpolar.report import figures as F  # noqa: E402
from grainpolar.report.data import DATA_FILE, ReportData  # noqa: E402

from casefiles import DATA, HEAD  # noqa: E402

CASE_2D = HEAD + """
[[support]]
side = "right"
ux = 0.0

[[load]]
kind = "pressure"
side = "top"
from = 0.0
to = 1.5
value = 75.0

[solve]
methods = ["dem", "mfem"]

[mfem]
elements = [2, 2]
order = 2
"""

CASE_3D = """
[packing]
file = "packing.csv"
contact_tolerance = 0.05
box = [0.0, 0.0, 0.0, 5.0, 5.0, 5.0]

[springs]
kn = 1000.0
ks = 400.0
kt = 400.0
gt = 100.0
gn = 100.0
gs = 100.0

[[support]]
side = "left"
ux = 0.0
ry = 0.0
rz = 0.0

[[support]]
side = "back"
uz = 0.0
rx = 0.0
ry = 0.0

[[support]]
side = "right"
ux = 0.0

[[support]]
side = "front"
uz = 0.0

[[support]]
side = "bottom"
ux = 0.0
uy = 0.0
uz = 0.0

[[load]]
kind = "pressure"
side = "top"
from = 0.0
to = 1.5
from2 = 0.0
to2 = 1.5
value = 20.0

[solve]
methods = ["dem", "mfem"]

[mfem]
elements = [2, 2, 2]
order = 1
"""

FIGS_2D = ["settlement_profile", "stress_depth", "displacements", "field_ux", "field_uy", "field_rot", "field_sxx",
           "field_syy", "field_sxy", "field_couple", "difference_ux", "difference_uy", "difference_rot",
           "out_of_balance", "force_chains"]
FIGS_3D = ["settlement_profile", "stress_depth", "surface_settlement", "displacements", "field_ux", "field_uy",
           "field_uz", "field_rz", "field_sxx", "field_syy", "field_sxy", "difference_ux", "difference_uy",
           "difference_uz", "difference_rz", "out_of_balance", "force_chains"]


def _run(folder, text):
    (folder / "case.toml").write_text(text)
    code = cli.main(["run", str(folder / "case.toml"), "--out", str(folder / "out"), "--quiet"])
    assert code == 0
    return folder / "out"


@pytest.fixture(scope="module")
def out2d(tmp_path_factory):
    folder = tmp_path_factory.mktemp("case2d")
    shutil.copy(DATA / "packing.csv", folder / "packing.csv")
    return _run(folder, CASE_2D)


@pytest.fixture(scope="module")
def out3d(tmp_path_factory):
    from grainpolar.generate import RadiusDistribution, random_spheres
    from grainpolar.io import write_packing

    folder = tmp_path_factory.mktemp("case3d")
    p = random_spheres(120, (0, 0, 0, 5, 5, 5), radii=RadiusDistribution.uniform(0.45, 0.55), seed=3)
    write_packing(folder / "packing.csv", p)
    return _run(folder, CASE_3D)


def _check_folder(out, names, meshes):
    for f in ["report.html", "report.md", DATA_FILE, "summary.json", "case.toml", "paraview/particles.vtu",
              "paraview/contacts.vtu", "paraview/results.pvd"] + [f"paraview/mesh_{m}.vtu" for m in meshes]:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    for n in names:
        for ext in ("png", "svg"):
            assert (out / "figures" / f"{n}.{ext}").stat().st_size > 0, (n, ext)
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == sorted(names)
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    assert html.count('src="data:image/png;base64,') == len(names)  # self-contained: every figure embedded
    for n in names:
        assert f"figures/{n}.png" in md
    pvd = (out / "paraview" / "results.pvd").read_text()
    for m in ["particles", "contacts"] + [f"mesh_{m}" for m in meshes]:
        assert f'file="{m}.vtu"' in pvd


def test_run_2d_writes_every_file(out2d):
    _check_folder(out2d, FIGS_2D, ["mfem"])


def test_run_3d_writes_every_file(out3d):
    _check_folder(out3d, FIGS_3D, ["mfem"])


def test_figures_drawn_in_parallel_equal_those_drawn_in_one_process(out2d, tmp_path):
    from grainpolar.report.case import draw_figures

    data = ReportData.load(out2d / DATA_FILE)
    builders = [F.fig_settlement_profile, F.fig_differences, F.fig_force_chains]  # 5 figures, 3 builders
    one = draw_figures(tmp_path / "one", data, workers=1, formats=("png",), builders=builders)
    two = draw_figures(tmp_path / "two", data, workers=2, formats=("png",), builders=builders)
    assert [c for _, c in one] == [c for _, c in two] and len(one) == 5
    for (p1, _), (p2, _) in zip(one, two):
        assert p1[0].name == p2[0].name and p1[0].read_bytes() == p2[0].read_bytes()


def _strip_time(text):
    return re.sub(r"Generated \d{4}-\d\d-\d\d \d\d:\d\d UTC", "", text)


def test_report_redraws_without_solving(out2d, monkeypatch, capsys):
    from grainpolar.case import METHODS

    before_md = _strip_time((out2d / "report.md").read_text())
    before_html = _strip_time((out2d / "report.html").read_text())
    before_png = {p.name: p.read_bytes() for p in (out2d / "figures").glob("*.png")}
    (out2d / "figures" / "settlement_profile.png").write_bytes(b"")  # damaged: must be redrawn

    def no_solve(*a, **k):
        raise AssertionError("grainpolar report must not solve")

    for m in list(METHODS):
        monkeypatch.setitem(METHODS, m, no_solve)
    assert cli.main(["report", str(out2d), "--quiet"]) == 0
    assert _strip_time((out2d / "report.md").read_text()) == before_md
    assert _strip_time((out2d / "report.html").read_text()) == before_html
    assert {p.name: p.read_bytes() for p in (out2d / "figures").glob("*.png")} == before_png


def test_no_report_and_report_of_such_a_folder(tmp_path, capsys):
    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    (tmp_path / "case.toml").write_text(CASE_2D.replace('["dem", "mfem"]', '["dem"]'))
    assert cli.main(["run", str(tmp_path / "case.toml"), "--out", str(tmp_path / "o"), "--quiet", "--no-report"]) == 0
    assert not (tmp_path / "o" / "report.html").exists() and not (tmp_path / "o" / DATA_FILE).exists()
    capsys.readouterr()
    assert cli.main(["report", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no report data" in err[0] and "--no-report" in err[0]


# ------------------------------------------------------------ data behind the figures
def test_color_scale_symmetric_only_when_the_field_changes_sign():
    s = fields.color_scale([np.array([-1.0, 0.5]), np.array([2.0])])
    assert s.diverging and (s.vmin, s.vmax) == (-2.0, 2.0) and s.cmap == "RdBu_r"
    s = fields.color_scale([np.array([0.5, 3.0])])
    assert not s.diverging and (s.vmin, s.vmax) == (0.5, 3.0) and s.cmap == "Reds"
    s = fields.color_scale([np.array([-3.0, -0.1, np.nan])])
    assert not s.diverging and (s.vmin, s.vmax) == (-3.0, -0.1) and s.cmap == "Blues_r"
    s = fields.color_scale([np.array([-1e-9, 5.0])])  # round-off below zero is not a sign change
    assert not s.diverging and s.vmax == 5.0


def test_field_figures_choose_their_scale_by_sign(out2d):
    data = ReportData.load(out2d)
    figs = F.fig_fields(data) + F.fig_differences(data)
    assert len(figs) == 10
    for f in figs:
        allv = np.concatenate([np.asarray(v, float) for v in f.data["values"].values()])
        top = np.nanmax(np.abs(allv))
        changes = np.nanmin(allv) < -1e-3 * top and np.nanmax(allv) > 1e-3 * top
        sc = f.data["scale"]
        if f.name == "field_couple":
            assert not sc.diverging  # a magnitude
        else:
            assert sc.diverging == changes, f.name
        if sc.diverging:
            assert sc.vmin == -sc.vmax == -top
        else:
            assert (sc.vmin, sc.vmax) == (np.nanmin(allv), np.nanmax(allv))
        F._plt().close(f.fig)
    syy = next(f for f in figs if f.name == "field_syy").data["scale"]
    assert syy.diverging  # tension appears below the surface: the strip case changes sign


def test_binning_conserves_totals():
    rng = np.random.default_rng(1)
    xy = rng.uniform([0, 0], [3, 2], size=(500, 2))
    f = rng.normal(size=(500, 2))
    g = fields.grid_for((0, 0, 3, 2), 24)
    cells = fields.bin_particles(xy, f, g, "sum")
    assert cells.shape == (g.shape[1], g.shape[0], 2)
    np.testing.assert_allclose(cells.sum(axis=(0, 1)), f.sum(axis=0), rtol=0, atol=1e-12)
    mean = fields.bin_particles(xy, f[:, 0], g, "mean")
    count = fields.bin_particles(xy, np.ones(500), g, "sum")
    np.testing.assert_allclose(np.nansum(mean * count), f[:, 0].sum(), atol=1e-12)


def test_out_of_balance_cells_sum_to_the_particle_total(out2d, monkeypatch):
    data = ReportData.load(out2d)
    monkeypatch.setattr(F, "DISK_LIMIT", 10)  # force the binned drawing
    (fig,) = F.fig_out_of_balance(data)
    total = _free_out_of_balance(data, "mfem").sum(axis=0)
    np.testing.assert_allclose(fig.data["sums"]["MFEM"].sum(axis=(0, 1)), total, atol=1e-9)
    F._plt().close(fig.fig)


def _free_out_of_balance(data, method):
    """CASE_2D's supports written out: ux held on left, right and bottom, uy on the bottom."""
    from grainpolar.boundary import side_particles

    p, tol = data.packing, data.side_tolerance
    f = data.results[method].out_of_balance[:, :2].copy()
    for side in ("left", "right", "bottom"):
        f[side_particles(p, side, tol), 0] = 0.0
    f[side_particles(p, "bottom", tol), 1] = 0.0
    return f


def test_out_of_balance_leaves_out_only_the_held_components(out2d):
    """A particle on the left wall (ux held) shows its free |f_y|, not a blank; one on the base (ux, uy held)
    is blank.  The map blanked every supported particle: a 3D section on a symmetry plane (uz held) was
    all grey."""
    from grainpolar.boundary import side_particles

    data = ReportData.load(out2d)
    (fig,) = F.fig_out_of_balance(data)
    F._plt().close(fig.fig)
    shown = fig.data["values"]["MFEM"]
    p = data.packing
    bottom = side_particles(p, "bottom", data.side_tolerance)
    wall = np.setdiff1d(side_particles(p, "left", data.side_tolerance), bottom)
    assert wall.size and np.all(np.isnan(shown[bottom]))
    oob = data.results["mfem"].out_of_balance
    np.testing.assert_allclose(shown[wall], np.abs(oob[wall, 1]), rtol=1e-12)
    free = np.setdiff1d(np.arange(p.n), np.r_[bottom, side_particles(p, "left", data.side_tolerance),
                                              side_particles(p, "right", data.side_tolerance)])
    np.testing.assert_allclose(shown[free], np.linalg.norm(oob[free, :2], axis=1), rtol=1e-12)
    np.testing.assert_allclose(np.nan_to_num(shown), np.linalg.norm(_free_out_of_balance(data, "mfem"), axis=1),
                               rtol=1e-12)


def test_out_of_balance_of_a_3d_symmetry_section_is_not_blank(out3d):
    data = ReportData.load(out3d)
    (fig,) = F.fig_out_of_balance(data)
    F._plt().close(fig.fig)
    shown = fig.data["values"]["MFEM"]
    assert np.mean(np.isfinite(shown)) > 0.5  # the section's particles hold uz only: their x, y forces show


def test_panels_right_of_the_first_have_no_y_label_and_the_arrow_key_stays_in_the_figure(out2d):
    data = ReportData.load(out2d)
    (fig,) = F.fig_displacements(data)
    figs = [fig] + F.fig_fields(data)[:1]
    try:
        for f in figs:
            panels = [ax for ax in f.fig.axes if ax.get_label() != "<colorbar>"][:2]
            assert panels[0].get_ylabel().startswith("y [") and panels[1].get_ylabel() == ""
        key = next(a for a in fig.fig.axes[0].artists if type(a).__name__ == "QuiverKey")
        fig.fig.canvas.draw()
        arrow = key.vector.get_window_extent()
        assert arrow.x0 >= 0.0 and arrow.x1 <= fig.fig.bbox.width
    finally:
        for f in figs:
            F._plt().close(f.fig)


def test_strip_load_closed_form_at_chosen_points():
    p, a, b = 75.0, -1.5, 1.5
    z = np.array([0.3, 1.0, 4.0])
    sx, sz, txz = elastic.strip_load_stresses(0.0, z, a, b, p)
    alpha = 2 * np.arctan(b / z)
    np.testing.assert_allclose(sz, p / np.pi * (alpha + np.sin(alpha)), rtol=1e-13)
    np.testing.assert_allclose(sx, p / np.pi * (alpha - np.sin(alpha)), rtol=1e-13)
    np.testing.assert_allclose(txz, 0.0, atol=1e-12)
    # against Flamant's line load sz = 2 q z^3 / (pi r^4) summed over the strip (an independent form)
    s, w = np.polynomial.legendre.leggauss(400)
    xs, ws = 0.5 * (b - a) * s + 0.5 * (a + b), 0.5 * (b - a) * w
    for x0, z0 in [(0.7, 0.5), (2.5, 1.2)]:
        r2 = (x0 - xs) ** 2 + z0**2
        flamant = np.sum(ws * 2 * p * z0**3 / (np.pi * r2**2))
        assert elastic.strip_load_stresses(x0, z0, a, b, p)[1] == pytest.approx(flamant, rel=1e-8)


def test_rectangle_overlay_equals_newmark_and_the_surface_limit():
    rect = (-1.0, 1.0, -0.5, 0.5)
    z = np.array([0.2, 1.0, 3.0])
    for x, y in [(0.0, 0.0), (1.0, 0.2), (2.0, 1.5)]:
        _, _, sz = elastic.rectangle_stresses(x, y, z, rect, 20.0, 0.3)
        np.testing.assert_allclose(sz, elastic.rectangle_vertical_stress(x, y, z, rect, 20.0), rtol=1e-8)
    sx, sy, sz = elastic.rectangle_stresses(0.0, 0.0, np.array([1e-3]), (-1.0, 1.0, -1.0, 1.0), 20.0, 0.25)
    assert sz[0] == pytest.approx(20.0, rel=1e-3) and sx[0] == pytest.approx(20.0 * (1 + 2 * 0.25) / 2, rel=2e-3)


def test_depth_figure_overlay_is_the_closed_form(out2d, out3d):
    data = ReportData.load(out2d)
    geo = F.load_geometry(data)
    assert geo.full == (-1.5, 1.5) and geo.mirrored == ("left",)  # mirrored at the held left side
    prof = F.depth_profiles(data, geo)
    z = prof["centre/elastic/depth"]
    sx, sz, _ = elastic.strip_load_stresses(0.0, z, -1.5, 1.5, 75.0)
    np.testing.assert_allclose(prof["centre/elastic/vertical"], -sz, rtol=1e-12)  # tension positive
    np.testing.assert_allclose(prof["centre/elastic/horizontal"], -sx, rtol=1e-12)
    d3 = ReportData.load(out3d)
    g3 = F.load_geometry(d3)
    assert g3.full == (-1.5, 1.5) and g3.full2 == (-1.5, 1.5)
    p3 = F.depth_profiles(d3, g3)
    z3 = p3["edge/elastic/depth"][[5, 40]]
    sz3 = elastic.rectangle_vertical_stress(1.5, 0.0, z3, (-1.5, 1.5, -1.5, 1.5), 20.0)
    np.testing.assert_allclose(p3["edge/elastic/vertical"][[5, 40]], -sz3, rtol=1e-7)


def test_isotropic_moduli_of_an_isotropic_tensor():
    lam, mu = 300.0, 200.0
    for d in (2, 3):
        n = d * d
        A = np.zeros((2 * n if d == 3 else 6,) * 2)
        I = np.eye(d)
        a = (lam * np.einsum("ij,kl->ijkl", I, I) + mu * (np.einsum("ik,jl->ijkl", I, I)
                                                         + np.einsum("il,jk->ijkl", I, I)))
        A[:n, :n] = a.reshape(n, n)
        A[n:, n:] = np.eye(A.shape[0] - n)
        got = elastic.isotropic_moduli(A, d)
        assert got["lambda"] == pytest.approx(lam) and got["mu"] == pytest.approx(mu)
        assert got["E"] == pytest.approx(mu * (3 * lam + 2 * mu) / (lam + mu))
        assert got["nu"] == pytest.approx(lam / (2 * (lam + mu)))


def test_force_balance_table(out2d):
    rows = F.force_balance(ReportData.load(out2d))
    assert [r["method"] for r in rows] == ["DEM", "MFEM"]
    dem = rows[0]
    assert dem["applied load [force]"] == pytest.approx(75.0 * 1.5)
    assert dem["reaction / load"] == pytest.approx(1.0, rel=1e-6)  # the DEM is in equilibrium


def test_field_captions_name_their_field_whole(out2d):
    """A caption is the field's label less its sign note; the couple stress's formula was cut at its '('."""
    data = ReportData.load(out2d)
    figs = F.fig_fields(data)
    caps = {f.name: f.caption for f in figs}
    for f in figs:
        F._plt().close(f.fig)
    assert caps["field_couple"].startswith(r"couple stress $|m| = (m_{xz}^2+m_{yz}^2)^{1/2}$ (")
    assert caps["field_sxx"].startswith(r"normal stress $\sigma_{xx}$ (particles")  # "(tension +)" dropped
    assert all(c.count("$") % 2 == 0 for c in caps.values())


def test_force_chains_of_a_large_packing_zoom_on_the_load(out2d, monkeypatch):
    """Beyond CHAIN_LIMIT contacts the figure shows a window at the loaded surface holding about
    that many contacts (a whole large packing draws as a blur), and says so."""
    import matplotlib.pyplot as plt

    data = ReportData.load(out2d / DATA_FILE)
    monkeypatch.setattr(F, "CHAIN_LIMIT", data.contacts.n // 4)
    (fig,) = F.fig_force_chains(data)
    plt.close(fig.fig)
    idx = fig.data["contacts"]
    assert 0 < idx.size <= data.contacts.n // 4 and "Zoomed on the loaded region" in fig.caption
    xy = data.packing.centres[np.r_[data.contacts.i[idx], data.contacts.j[idx]]]
    x0, y0, x1, y1 = data.packing.extent
    side = np.sqrt(0.25 * (x1 - x0) * (y1 - y0))  # a quarter of the contacts: a window of a quarter of the area
    assert np.ptp(xy[:, 0]) <= side and np.ptp(xy[:, 1]) <= side
    assert xy[:, 1].max() >= y1 - 0.1 * side  # at the loaded surface
    # the load (to x = 1.5) is wider than the window: the window straddles its edge, loaded and unloaded
    # contacts side by side (from the load's start it showed only the uniformly loaded chains of the 1e5 run)
    assert xy[:, 0].min() < 1.5 < xy[:, 0].max() and "around the load's edge" in fig.caption


def test_report_writes_its_data_and_paraview_files_while_the_figures_are_drawn(out2d, tmp_path, monkeypatch):
    """write_case_report(save_data=True) writes report_data.npz itself, beside the forked figure workers,
    and the report names it; the data read back is the data drawn."""
    from grainpolar.report.case import write_case_report

    data = ReportData.load(out2d)
    monkeypatch.setattr(F, "FIGURES", [F.fig_settlement_profile, F.fig_force_chains])  # two workers, fast
    info = write_case_report(tmp_path, data, formats=("png",), save_data=True)
    again = ReportData.load(tmp_path)
    assert np.array_equal(again.results["mfem"].movements, data.results["mfem"].movements)
    assert set(info["seconds"]) == {"save data", "paraview", "figures", "report"}
    assert (tmp_path / "paraview" / "results.pvd").is_file() and len(info["figures"]) == 2
    assert "report_data.npz (what `grainpolar report` redraws" in (tmp_path / "report.md").read_text()


def test_line_figures_are_laid_out_by_hand_and_keep_every_label_inside(out2d):
    """settlement_profile and stress_depth have fixed margins (constrained layout took a third to a half of
    their drawing time); every axis with its titles, labels and legend stays inside the figure."""
    data = ReportData.load(out2d)
    figs = F.fig_settlement_profile(data) + F.fig_stress_depth(data)
    try:
        for f in figs:
            assert f.fig.get_layout_engine() is None
            f.fig.canvas.draw()
            r = f.fig.canvas.get_renderer()
            W, H = f.fig.bbox.width, f.fig.bbox.height
            for ax in f.fig.axes:
                b = ax.get_tightbbox(r)
                assert b.x0 >= 0 and b.y0 >= 0 and b.x1 <= W and b.y1 <= H, (f.name, b)
    finally:
        for f in figs:
            F._plt().close(f.fig)


def test_3d_settlement_profile_is_the_band_mean_per_diameter_bin(out3d):
    """In 3D the profile averages the band's surface particles in bins one mean diameter long (the
    particles at different distances from the line, joined in x order, drew a sawtooth)."""
    data = ReportData.load(out3d)
    geo = F.load_geometry(data)
    prof = F.settlement_profile(data, geo)
    p = data.packing
    t = p.centres[prof["rows"], 0]
    dmean = 2.0 * p.radii.mean()
    nb = int(round(5.0 / dmean))
    assert prof["t"].size <= nb and np.all(np.diff(prof["t"]) > 0) and prof["count"].sum() == prof["rows"].size
    edges = np.linspace(0.0, 5.0, nb + 1)
    first = (t >= edges[0]) & (t < edges[1])  # the first bin by hand
    s = -geo.sign * data.results["dem"].movements[prof["rows"], 1]
    assert first.any()
    np.testing.assert_allclose(prof["dem"][0], s[first].mean(), rtol=1e-12)
    np.testing.assert_allclose(prof["t"][0], t[first].mean(), rtol=1e-12)


def test_report_data_leaves_out_what_the_centres_give(out2d, out3d):
    """The contacts' normals and gaps are not stored (the centres give them) and their indices are int32."""
    from grainpolar.case import load_case
    from grainpolar.contacts import detect_contacts

    for out in (out2d, out3d):
        z = np.load(out / DATA_FILE)
        assert "contacts__normal" not in z.files and "contacts__gap" not in z.files
        assert z["contacts__i"].dtype == np.int32 and z["contacts__j"].dtype == np.int32
        data = ReportData.load(out)
        case = load_case(out.parent / "case.toml")
        c = detect_contacts(case.packing(), case.spec.packing.contact_tolerance)
        order = np.lexsort((c.j, c.i))
        got = np.lexsort((data.contacts.j, data.contacts.i))
        np.testing.assert_array_equal(data.contacts.i[got], c.i[order])
        np.testing.assert_allclose(data.contacts.normal[got], c.normal[order], rtol=0, atol=1e-14)
        np.testing.assert_allclose(data.contacts.gap[got], c.gap[order], rtol=0, atol=1e-14)


def test_run_case_computes_the_report_inputs_beside_the_solve(tmp_path, monkeypatch):
    """run_case(report_inputs=True) hands the assembly tensor and the contact-geometry check to a forked
    process while the methods solve (the solve keeps one core busy); the report takes them from the result
    instead of computing them after the solve."""
    from grainpolar import forked, micropolar
    from grainpolar.case import load_case, run_case
    from grainpolar.report import data as D

    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    (tmp_path / "case.toml").write_text(CASE_2D.replace('["dem", "mfem"]', '["dem"]'))
    case = load_case(tmp_path / "case.toml")
    started = []
    real = forked.start
    monkeypatch.setattr(forked, "start", lambda fn, *a: started.append(fn) or real(fn, *a))
    # a case's contacts have the centres' geometry by construction (contacts_from_pairs): not checked (0.35 s at 1e6)
    monkeypatch.setattr(D, "geometry_from_centres", lambda *a: pytest.fail("the geometry was checked"))
    res = run_case(case, report_inputs=True)
    assert len(started) == 1
    expected = micropolar.assembly_tensor(res.packing, res.contacts, case.springs(res.packing))
    np.testing.assert_allclose(res.report_inputs["tensor"], expected, rtol=1e-13, atol=1e-13 * np.abs(expected).max())
    assert res.report_inputs["geometry_from_centres"] is True
    assert run_case(case).report_inputs is None and len(started) == 1
    monkeypatch.setattr(micropolar, "assembly_tensor", lambda *a: pytest.fail("the tensor was computed again"))
    data = ReportData.from_case_result(res)
    assert np.array_equal(data.tensor, res.report_inputs["tensor"]) and data.geometry_from_centres is True
    data.save(tmp_path / DATA_FILE)
    assert "contacts__normal" not in np.load(tmp_path / DATA_FILE).files
    # the loaded side's envelope too (the settlement figures'): not found again while the figures draw
    from grainpolar import boundary

    rows = boundary.surface_envelope(res.packing, "top")[0]
    np.testing.assert_array_equal(res.report_inputs["surface_rows"]["top"], rows)
    monkeypatch.setattr(boundary, "surface_envelope", lambda *a, **k: pytest.fail("the envelope was found again"))
    (fig,) = F.fig_settlement_profile(data)
    assert fig.fig.axes[0].lines[0].get_xdata().size == rows.size


@pytest.mark.parametrize("how", ["detected", "listed", "watched"])
def test_a_cases_contacts_have_the_centres_geometry(tmp_path, how):
    """What lets run_case skip the geometry check: detected, listed and watched contacts are the centres'."""
    from grainpolar.case import load_case
    from grainpolar.report import data as D

    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    text = CASE_2D.replace('["dem", "mfem"]', '["dem"]')
    if how == "listed":
        from grainpolar.contacts import detect_contacts
        from grainpolar.io import read_packing

        c = detect_contacts(read_packing(tmp_path / "packing.csv"), 0.05)
        (tmp_path / "pairs.csv").write_text("i,j\n" + "".join(f"{a},{b}\n" for a, b in zip(c.j, c.i)))
        text = text.replace('file = "packing.csv"', 'file = "packing.csv"\ncontacts = "pairs.csv"')
    elif how == "watched":
        text += "\n[contact]\ntension = false\nfriction = 0.5\nreach = 0.3\n"
    (tmp_path / "case.toml").write_text(text)
    case = load_case(tmp_path / "case.toml")
    contacts = case.contacts()
    assert how != "watched" or case.watched().any()
    assert D.geometry_from_centres(case.packing(), contacts)


def test_report_data_keeps_the_normals_that_the_centres_do_not_give(tmp_path):
    """A contact list whose normals are its own (e.g. read from a contact file) keeps them in the file."""
    from grainpolar.case import load_case, run_case
    from grainpolar.report import data as D

    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    (tmp_path / "case.toml").write_text(CASE_2D.replace('["dem", "mfem"]', '["dem"]'))
    res = run_case(load_case(tmp_path / "case.toml"))
    data = ReportData.from_case_result(res)
    assert data.geometry_from_centres is None and D.geometry_from_centres(data.packing, data.contacts)
    data.contacts.normal = data.contacts.normal[:, ::-1].copy()  # not the centres' any more
    assert not D.geometry_from_centres(data.packing, data.contacts)
    data.save(tmp_path / DATA_FILE)
    again = ReportData.load(tmp_path / DATA_FILE)
    np.testing.assert_array_equal(again.contacts.normal, data.contacts.normal)


def test_report_data_holds_the_fields_in_single_precision_and_the_run_draws_from_them(tmp_path, monkeypatch):
    """report_data.npz stores the methods' fields as float32 (at 1e6 disks 80 MB less to write beside the
    figures); the run's figures are drawn from those rounded numbers, so a redraw draws the same."""
    from grainpolar.case import load_case, run_case
    from grainpolar.report.case import write_case_report

    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    (tmp_path / "case.toml").write_text(CASE_2D)
    res = run_case(load_case(tmp_path / "case.toml"))
    data = ReportData.from_case_result(res)
    drawn = tmp_path / "drawn.npz"

    def spy(d):  # runs in a forked worker: it says what it was given through a file
        np.savez(drawn, **{f"{k}_{a}": getattr(m, a) for k, m in d.results.items()
                           for a in ("movements", "stresses", "forces", "out_of_balance", "nodal")
                           if getattr(m, a) is not None})
        return []

    monkeypatch.setattr(F, "FIGURES", [F.fig_settlement_profile])
    write_case_report(tmp_path / "o", data, formats=("png",), save_data=True, figure_builders=[spy])
    z = np.load(tmp_path / "o" / DATA_FILE)
    for key in ("m0", "m1"):
        for a in ("movements", "stresses", "forces", "out_of_balance"):
            assert z[f"{key}__{a}"].dtype == np.float32
    assert z["m1__nodal"].dtype == np.float32
    assert z["packing__centres"].dtype == np.float64 and z["tensor"].dtype == np.float64
    again = ReportData.load(tmp_path / "o")
    got = np.load(drawn)
    for name, m in again.results.items():
        assert m.movements.dtype == np.float64
        for a in ("movements", "stresses", "forces", "out_of_balance", "nodal"):
            if getattr(m, a) is not None:
                assert np.array_equal(got[f"{name}_{a}"], getattr(m, a)), (name, a)
        exact = res.results[name].movements
        np.testing.assert_allclose(m.movements, exact, rtol=0, atol=1e-7 * np.abs(exact).max())
    assert data.results["dem"].movements is not again.results["dem"].movements  # the caller's data untouched
    assert np.array_equal(data.results["dem"].movements, res.results["dem"].movements)


def test_binning_with_a_precomputed_cell_index_is_the_same():
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 10, (500, 2))
    v = rng.normal(size=(500, 3))
    v[7, 1] = np.nan
    g = fields.grid_for((0, 0, 10, 10), 36)
    idx = g.index(xy)
    w = rng.uniform(0.5, 2.0, 500)
    for mode, weights in (("mean", None), ("mean", w), ("sum", None)):
        a = fields.bin_particles(xy, v, g, mode, weights)
        b = fields.bin_particles(xy, v, g, mode, weights, index=idx)
        assert np.array_equal(a, b, equal_nan=True)
    # the mean by hand in one cell
    cell = idx[0]
    members = (idx == cell) & np.isfinite(v).all(axis=1)
    np.testing.assert_allclose(fields.bin_particles(xy, v, g, index=idx).reshape(-1, 3)[cell],
                               v[members].mean(axis=0), rtol=1e-14)


def test_the_arrow_key_of_the_displacements_does_not_cover_an_axis_label(out2d, out3d):
    """The key ("0.05 length (arrows drawn x20)") sat at the figure's bottom edge, over the x label."""
    for out in (out2d, out3d):
        data = ReportData.load(out)
        (f,) = F.fig_displacements(data)
        try:
            f.fig.canvas.draw()
            r = f.fig.canvas.get_renderer()
            (key,) = [a for a in f.fig.axes[0].get_children() if type(a).__name__ == "QuiverKey"]
            box = key.text.get_window_extent(r)
            W, H = f.fig.bbox.width, f.fig.bbox.height
            assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= W and box.y1 <= H
            for ax in f.fig.axes:
                for label in (ax.xaxis.label, *ax.get_xticklabels()):
                    if label.get_text():
                        assert not box.overlaps(label.get_window_extent(r)), (out.name, label.get_text())
        finally:
            F._plt().close(f.fig)


def test_field_maps_split_in_two_builders_are_fig_fields_in_order(out2d):
    """The report draws the field maps as two builders (one forked worker each): together fig_fields, same order."""
    data = ReportData.load(out2d)
    whole = [f.name for f in F.fig_fields(data)]
    halves = [f.name for f in F.fig_movement_fields(data) + F.fig_stress_fields(data)]
    assert halves == whole and len(whole) == 7
    k = F.FIGURES.index(F.fig_movement_fields)
    assert F.FIGURES[k + 1] is F.fig_stress_fields and F.fig_fields not in F.FIGURES


def test_pyplot_warmed_in_a_thread_then_the_workers_fork(out2d, tmp_path, monkeypatch):
    """preload_pyplot's thread is joined before the figure workers are forked; the figures are the ones
    drawn in one process, and the longest builders are handed out first."""
    from grainpolar.report import case as C

    monkeypatch.setattr(C, "_WARMED", [])
    monkeypatch.setattr(C, "_PYPLOT", [])
    C.preload_pyplot()
    assert len(C._PYPLOT) == 1
    data = ReportData.load(out2d / DATA_FILE)
    builders = [F.fig_settlement_profile, F.fig_force_chains, F.fig_stress_fields]
    two = C.draw_figures(tmp_path / "two", data, workers=2, formats=("png",), builders=builders)
    assert not C._PYPLOT and C._WARMED == [True]
    one = C.draw_figures(tmp_path / "one", data, workers=1, formats=("png",), builders=builders)
    assert [p[0].read_bytes() for p, _ in one] == [p[0].read_bytes() for p, _ in two]
    assert sorted(builders, key=C._cost_rank) == [F.fig_stress_fields, F.fig_force_chains, F.fig_settlement_profile]


def test_binned_maps_take_their_colour_scale_from_the_drawn_cells(out2d, monkeypatch):
    """A binned map's colour limits are its cells' extremes, not its particles'.  With the particles'
    extremes the couple-stress map of a 1e5-disk strip load was one dark colour: its few large
    values under the load's edges are far above any cell's mean."""
    data = ReportData.load(out2d)
    monkeypatch.setattr(F, "DISK_LIMIT", 10)  # force the binned drawing
    figs = F.fig_fields(data)
    for f in figs:
        F._plt().close(f.fig)
        cells = np.concatenate([np.ravel(v) for v in f.data["panels"].values()])
        lo, hi = np.nanmin(cells), np.nanmax(cells)
        sc = f.data["scale"]
        if sc.diverging:
            assert sc.vmax == -sc.vmin == max(-lo, hi), f.name
        elif sc.log:
            assert sc.vmax == hi and sc.vmin == max(np.min(cells[cells > 0]), fields.LOG_FLOOR * hi), f.name
        else:
            assert (sc.vmin, sc.vmax) == (lo, hi), f.name
    couple = next(f for f in figs if f.name == "field_couple")
    particles = np.concatenate([np.ravel(v) for v in couple.data["values"].values()])
    assert np.nanmax(particles) > couple.data["scale"].vmax  # the case the scale is about
    assert "cells' means" in couple.caption


def test_a_magnitude_spanning_decades_gets_a_log_scale():
    """Couple stress of a large packing: a few cells at the walls and under the load's edges are 100-1000
    times the median cell; on a linear scale the whole map was its darkest colour."""
    rng = np.random.default_rng(3)
    v = 10.0 ** rng.uniform(-4, -3, 1000)
    v[:5] = 0.2  # the peaks
    v[5] = 0.0
    s = fields.color_scale([v], diverging=False)
    assert s.log and s.vmax == 0.2 and s.vmin == max(v[v > 0].min(), fields.LOG_FLOOR * 0.2)
    assert s.shown(np.array([0.0, np.nan, 0.1]))[0] == s.vmin and np.isnan(s.shown(np.array([np.nan]))[0])
    import matplotlib.colors as mc

    assert isinstance(s.norm(), mc.LogNorm)
    assert not fields.color_scale([v[6:]], diverging=False).log  # one decade: linear
    assert not fields.color_scale([v - 0.1]).log  # signed fields stay linear
