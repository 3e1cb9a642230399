"""Figures: artists, colour bars, symmetric diverging limits, shared scales, files."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection  # noqa: E402
from matplotlib.quiver import Quiver, QuiverKey  # noqa: E402

from grainpolar import plots  # noqa: E402
from grainpolar.boundary import PointLoad, PressureLoad, Support, side_particles  # noqa: E402
from grainpolar.contacts import detect_contacts  # noqa: E402
from grainpolar.dem import solve_dem  # noqa: E402
from grainpolar.errors import ParameterError  # noqa: E402
from grainpolar.io import read_packing  # noqa: E402
from grainpolar.mfem import Mesh, structured_mesh  # noqa: E402
from grainpolar.mfem.method import solve_mfem  # noqa: E402
from grainpolar.packing import Packing  # noqa: E402
from grainpolar.springs import Springs  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "yade_strip_small"
SUPPORTS = [
    Support({"ux": 0.0, "rot": 0.0}, side="left"),
    Support({"ux": 0.0}, side="right"),
    Support({"ux": 0.0, "uy": 0.0}, side="bottom"),
]
LOADS = [PressureLoad("top", 75.0, 0.0, 1.33)]


@pytest.fixture(scope="module")
def case():
    P = read_packing(DATA / "packing.csv", box=[0.0, 0.0, 5.0, 4.5])
    C = detect_contacts(P, 0.01)
    S = Springs(1000.0, 400.0, 100.0)
    R = solve_dem(P, C, S, SUPPORTS, LOADS)
    M = structured_mesh(P.extent, (2, 2), 3)
    Rm = solve_mfem(P, C, S, M, SUPPORTS, LOADS)
    Rn = solve_mfem(P, C, S, M, SUPPORTS, LOADS, rotation=False)
    return {"P": P, "C": C, "R": R, "M": M, "Rm": Rm, "Rn": Rn}


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def disks(ax):
    return [c for c in ax.collections if isinstance(c, EllipseCollection)]


def colorbar_of(ax):
    cbs = [c.colorbar for c in disks(ax) if c.colorbar is not None]
    assert len(cbs) == 1
    return cbs[0]


def symmetric(coll):
    lo, hi = coll.get_clim()
    return hi > 0 and np.isclose(lo, -hi)


# ---------------------------------------------------------------- Fig. 2
def test_packing_disks_and_contacts(case):
    P, C = case["P"], case["C"]
    ax = plots.plot_packing(P, C)
    (coll,) = disks(ax)
    # one circle per particle, at its centre with its diameter, in data units
    np.testing.assert_array_equal(coll.get_offsets(), P.centres)
    np.testing.assert_allclose(coll.get_widths(), 2 * P.radii, rtol=1e-15)
    np.testing.assert_allclose(coll.get_heights(), 2 * P.radii, rtol=1e-15)
    (lines,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(lines.get_segments()) == C.n
    assert ax.get_aspect() == 1.0
    assert any(p.get_width() == pytest.approx(5.0) and p.get_height() == pytest.approx(4.5) for p in ax.patches)
    assert ax.get_xlabel() == "x [in]" and "292 contacts" in ax.get_title()


def test_packing_force_chains_scale_line_widths(case):
    P, C, R = case["P"], case["C"], case["R"]
    ax = plots.plot_packing(P, C, contact_values=R.forces[:, 0])
    (lines,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    w = lines.get_linewidths()
    assert len(w) == C.n and np.argmax(w) == np.argmax(np.abs(R.forces[:, 0]))


def test_packing_on_given_axes_returns_them(case):
    fig, ax = plt.subplots()
    assert plots.plot_packing(case["P"], ax=ax) is ax
    assert not [c for c in ax.collections if isinstance(c, LineCollection)]


# ---------------------------------------------------------------- Fig. 3
def test_boundary_conditions_marks_and_pressure(case):
    P = case["P"]
    ax = plots.plot_boundary_conditions(P, SUPPORTS, LOADS, 0.05)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    n_pin = side_particles(P, "bottom", 0.05).size
    assert any(lab.startswith("pin") and f"({n_pin})" in lab for lab in labels)
    assert any(lab.startswith("roller: $u_1 = 0$") for lab in labels)
    assert any("rotation fixed" in lab for lab in labels)
    # marker lines: pins, rollers, fixed rotations
    marks = {ln.get_marker(): len(ln.get_xdata()) for ln in ax.get_lines() if ln.get_linestyle() == "None"}
    assert marks["^"] == n_pin and marks["x"] == side_particles(P, "left", 0.05).size
    arrows = [a for a in ax.texts if getattr(a, "arrow_patch", None) is not None]
    assert len(arrows) >= 3
    assert any("75 lb/in" in t.get_text() and "1.33 in" in t.get_text() for t in ax.texts)


def test_boundary_conditions_point_loads(case):
    P = case["P"]
    loads = [PointLoad(np.array([158, 119]), {"fy": -10.0})]
    ax = plots.plot_boundary_conditions(P, SUPPORTS[:1], loads)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("point loads (2 particles" in lab for lab in labels)


# ---------------------------------------------------------------- Fig. 4
@pytest.mark.parametrize("order", [1, 2, 3])
def test_mesh_edges_and_nodes(case, order):
    P = case["P"]
    mesh = structured_mesh(P.extent, (2, 2), order)
    ax = plots.plot_mesh(P, mesh)
    (edges,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(edges.get_segments()) == 12  # 2 x 2 elements: 12 distinct edges
    nodes = sum(len(ln.get_xdata()) for ln in ax.get_lines())
    assert nodes == mesh.num_nodes
    assert f"{mesh.num_cells} elements" in ax.get_title()


def test_mesh_edges_are_curves_through_the_edge_nodes():
    base = structured_mesh((0.0, 0.0, 2.0, 1.0), (1, 1), 2)
    nodes = base.nodes.copy()
    top_mid = np.flatnonzero(np.isclose(nodes[:, 0], 1.0) & np.isclose(nodes[:, 1], 1.0))
    nodes[top_mid, 1] = 1.3  # a curved top edge
    mesh = Mesh(nodes, base.cells, base.element)
    ax = plots.plot_mesh(None, mesh)
    (edges,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    seg = np.concatenate(edges.get_segments())
    assert np.min(np.linalg.norm(seg - nodes[top_mid], axis=1)) < 1e-12  # passes through the moved node
    assert seg[:, 1].max() > 1.3 - 1e-12 and seg[:, 1].max() < 1.34


# -------------------------------------------------------------- Figs 5, 7
def test_displacements_overlay_shares_scale(case):
    P, R, Rm = case["P"], case["R"], case["Rm"]
    ax = plots.plot_displacements(P, R, label="DEM", color="tab:red", scale=2.0)
    plots.plot_displacements(P, Rm.movements, ax=ax, label="MFEM", color="tab:blue")
    qs = [c for c in ax.collections if isinstance(c, Quiver)]
    assert len(qs) == 2
    # arrows drawn 2x true length: quiver's scale is data units per arrow unit
    assert all(q.scale == pytest.approx(0.5) and q.scale_units == "xy" for q in qs)
    assert np.allclose(qs[0].U, R.movements[:, 0]) and np.allclose(qs[1].V, Rm.movements[:, 1])
    keys = [a for a in ax.get_children() if isinstance(a, QuiverKey)]
    assert len(keys) == 1 and "arrows drawn ×2" in keys[0].text.get_text()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("DEM") and labels[1].startswith("MFEM")


def test_displacements_default_scale_is_round(case):
    ax = plots.plot_displacements(case["P"], case["R"])
    (q,) = [c for c in ax.collections if isinstance(c, Quiver)]
    s = 1.0 / q.scale
    mant = s / 10 ** np.floor(np.log10(s))
    assert any(np.isclose(mant, m) for m in (1.0, 2.0, 5.0))


def test_displacements_reject_wrong_shape(case):
    with pytest.raises(ParameterError, match="movements"):
        plots.plot_displacements(case["P"], np.zeros((3, 3)))


# ---------------------------------------------------------------- Fig. 6
def test_rotations_diverging_centred(case):
    P, R = case["P"], case["R"]
    ax = plots.plot_rotations(P, R)
    (coll,) = disks(ax)
    assert symmetric(coll)
    assert coll.get_clim()[1] == pytest.approx(np.abs(R.movements[:, 2]).max())
    assert coll.get_cmap().name.startswith("RdBu")
    assert "rotation" in colorbar_of(ax).ax.get_ylabel() and "[rad]" in colorbar_of(ax).ax.get_ylabel()
    ticks = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(ticks) == 1 and len(ticks[0].get_segments()) == P.n


# ------------------------------------------------------------ Figs 8-11
@pytest.mark.parametrize("name", ["s11", "s22", "shear", "m13"])
def test_field_symmetric_limits(case, name):
    P, Rm = case["P"], case["Rm"]
    q = plots.quantity(Rm, name)
    ax = plots.plot_field(P, q)
    (coll,) = disks(ax)
    assert symmetric(coll)
    assert coll.get_clim()[1] == pytest.approx(np.abs(q.values).max())
    label = colorbar_of(ax).ax.get_ylabel()
    assert f"[{q.units}]" in label
    assert ("tension +" in label) == (name in ("s11", "s22"))


def test_field_units_and_sign_conventions(case):
    Rm = case["Rm"]
    assert plots.quantity(Rm, "s22").units == "lb/in"
    assert plots.quantity(Rm, "m13").units == "lb"
    assert plots.quantity(Rm, "ux", length="m").units == "m"
    assert np.allclose(plots.quantity(Rm, "shear").values, 0.5 * (Rm.stresses[:, 1] + Rm.stresses[:, 2]))
    assert np.allclose(plots.quantity(Rm.stresses, "couple").values, np.hypot(*Rm.stresses[:, 4:6].T))
    with pytest.raises(ParameterError, match="unknown quantity"):
        plots.quantity(Rm, "s33")


def test_field_plain_values_and_compression_positive(case):
    P = case["P"]
    v = np.linspace(-3.0, 1.0, P.n)
    v[5] = np.nan  # a rattler: drawn grey
    ax = plots.plot_field(P, v, label="mean stress", units="kPa", compression_negative=False)
    (coll,) = disks(ax)
    assert coll.get_clim() == pytest.approx((-3.0, 3.0))
    coll.update_scalarmappable()
    assert coll.get_facecolor()[5] == pytest.approx((0.9, 0.9, 0.9, 1.0))
    assert colorbar_of(ax).ax.get_ylabel() == "mean stress [kPa]\n(compression +, tension −)"


def test_field_magnitude_not_diverging(case):
    P, Rm = case["P"], case["Rm"]
    ax = plots.plot_field(P, plots.quantity(Rm, "couple"))
    (coll,) = disks(ax)
    m = np.hypot(Rm.stresses[:, 4], Rm.stresses[:, 5])
    assert coll.get_clim() == pytest.approx((m.min(), m.max()))
    assert coll.get_cmap().name == "viridis"


def test_field_vmax_saturates_with_extended_colorbar(case):
    P, Rm = case["P"], case["Rm"]
    ax = plots.plot_field(P, plots.quantity(Rm, "s22"), vmax=20.0)
    assert disks(ax)[0].get_clim() == pytest.approx((-20.0, 20.0))
    assert colorbar_of(ax).extend in ("min", "both")


def test_field_rejects_wrong_length(case):
    with pytest.raises(ParameterError, match="expected shape"):
        plots.plot_field(case["P"], np.zeros(5))


# ---------------------------------------------------------- comparisons
def test_comparison_shares_one_scale_and_one_colorbar(case):
    P, Rm, Rn = case["P"], case["Rm"], case["Rn"]
    fig = plots.comparison_figure(P, {"with rotation": Rm, "without rotation": Rn}, "s11")
    panels = fig.axes[:2]
    assert len(fig.axes) == 3  # two panels and one colour bar
    colls = [disks(ax)[0] for ax in panels]
    assert colls[0].get_clim() == colls[1].get_clim()
    top = max(np.abs(Rm.stresses[:, 0]).max(), np.abs(Rn.stresses[:, 0]).max())
    assert colls[0].get_clim() == pytest.approx((-top, top))
    assert "horizontal stress" in fig.axes[2].get_ylabel() and "tension +" in fig.axes[2].get_ylabel()
    assert panels[0].get_title().startswith("with rotation")


def test_comparison_rotation_and_plain_fields(case):
    P, R, Rm = case["P"], case["R"], case["Rm"]
    fig = plots.comparison_figure(P, {"DEM": R, "MFEM": Rm}, "rotation")
    assert len(fig.axes) == 3
    top = max(np.abs(R.movements[:, 2]).max(), np.abs(Rm.movements[:, 2]).max())
    assert disks(fig.axes[0])[0].get_clim() == pytest.approx((-top, top))
    assert "[rad]" in fig.axes[2].get_ylabel()
    fig = plots.comparison_figure(P, {"a": np.ones(P.n), "b": -2 * np.ones(P.n), "c": np.zeros(P.n)}, "field",
                                  label="x", units="u")
    assert len(fig.axes) == 4
    assert all(disks(ax)[0].get_clim() == pytest.approx((-2, 2)) for ax in fig.axes[:3])


def test_comparison_displacements_same_arrow_scale(case):
    fig = plots.comparison_figure(case["P"], {"with": case["Rm"], "without": case["Rn"]}, "displacement")
    scales = [c.scale for ax in fig.axes for c in ax.collections if isinstance(c, Quiver)]
    assert len(scales) == 2 and scales[0] == scales[1]


def test_comparison_needs_panels(case):
    with pytest.raises(ParameterError):
        plots.comparison_figure(case["P"], {}, "s22")


# ------------------------------------------------------------------ 3D
def lattice3d(n=4):
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    return Packing(g, np.full(len(g), 0.5), box=[0, 0, 0, n, n, n])


def test_slice_circles_of_intersection():
    P = lattice3d()
    v = P.centres[:, 2] - 2.0
    ax = plots.plot_slice(P, v, "x", 1.3, label="s33", units="lb/in$^2$")
    (coll,) = disks(ax)
    assert len(coll.get_offsets()) == 16  # one layer of the 4 x 4 x 4 lattice
    rho = np.sqrt(0.25 - 0.2**2)
    assert coll.get_widths() == pytest.approx(np.full(16, 2 * rho), rel=1e-12)
    assert symmetric(coll) and ax.get_xlabel() == "y [in]" and ax.get_ylabel() == "z [in]"
    assert "[lb/in$^2$]" in colorbar_of(ax).ax.get_ylabel()
    ax = plots.plot_slice(P, v, 2, 0.0)  # the boundary plane: no sphere reaches it
    assert len(disks(ax)[0].get_offsets()) == 0


def test_slice_and_2d_functions_check_dimension(case):
    with pytest.raises(ParameterError, match="3D"):
        plots.plot_slice(case["P"], np.zeros(case["P"].n), "x", 0.0)
    with pytest.raises(ParameterError, match="2D"):
        plots.plot_field(lattice3d(), np.zeros(64))
    with pytest.raises(ParameterError, match="axis"):
        plots.plot_slice(lattice3d(), np.zeros(64), "w", 0.0)


# ----------------------------------------------------------------- files
def test_save_figure_png_and_svg(case, tmp_path):
    ax = plots.plot_rotations(case["P"], case["R"])
    paths = plots.save_figure(ax.figure, tmp_path / "sub" / "fig6.rotation")
    assert [p.name for p in paths] == ["fig6.rotation.png", "fig6.rotation.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[0].stat().st_size > 10_000
    assert b"<svg" in paths[1].read_bytes()[:2000]
    again = plots.save_figure(ax, tmp_path / "fig6.png", formats=("png",), close=True)
    assert again == [tmp_path / "fig6.png"] and again[0].stat().st_size > 0
    assert not plt.fignum_exists(ax.figure.number)
