"""The figures of a case report, readable from a hundred to a million particles.

Each ``fig_*`` function takes a :class:`~grainpolar.report.data.ReportData`
and returns a list of :class:`Figure` (name, matplotlib figure, caption and
``data``: the numbers drawn, for tests and for the report's tables), or an
empty list when it does not apply (e.g. no pressure load, no MFEM method).

How a field is drawn depends on how many particles show:

* up to :data:`DISK_LIMIT` particles (in 3D: cut by the section plane) as
  disks of their true radius (3D: the circles of section);
* beyond, binned onto a grid (:func:`grainpolar.report.fields.bin_particles`,
  the mean of the particles in each cell; 3D: those within a slab of one
  mean diameter either side of the plane) and drawn as an image, rasterized
  in SVG.

Displacements are arrows of the mean movement per cell of a coarse grid
(about :data:`ARROW_CELLS` cells) with the drawing scale stated.  Colour
scales follow :func:`grainpolar.report.fields.color_scale`; every comparison
has one colour bar and its panels in the order the methods were run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..boundary import SIDES, side_axis, side_particles
from .fields import bin_particles, coarse_displacements, color_scale, grid_for

__all__ = ["Figure", "DISK_LIMIT", "ARROW_CELLS", "LoadGeometry", "load_geometry", "all_figures", "FIGURES"]

#: Most particles drawn as disks; more are binned onto a grid.
DISK_LIMIT = 3000
#: About this many cells carry one displacement arrow each.
ARROW_CELLS = 400
#: Most contacts drawn in a force-chain figure (the strongest ones).
CHAIN_LIMIT = 40_000
#: Most cells of a field image.
IMAGE_CELLS = 40_000
_AX = "xyz"
_LABELS = {"dem": "DEM", "mfem": "MFEM", "mfem-no-rotation": "MFEM without rotation"}


@dataclass
class Figure:
    """A figure of the report: file stem, the matplotlib figure, caption and the data drawn."""

    name: str
    fig: object
    caption: str
    data: dict = field(default_factory=dict)


def method_label(name: str) -> str:
    return _LABELS.get(name, name)


def _plt():
    from ..plots import _pyplot

    return _pyplot()


# ------------------------------------------------------------- geometry
@dataclass
class LoadGeometry:
    """Where the first pressure load acts, in the coordinates the figures use.

    ``axis``/``sign``: the loaded side's normal; ``tang``: tangential axes;
    ``face``: the side's coordinate; ``interval`` (and ``interval2`` in 3D):
    the loaded range in the model; ``full``/``full2``: the load of the whole
    body when the model is cut at a symmetry plane (the load starts on a side
    whose normal displacement is held), else the same as the interval;
    ``centre``: the load centre of the whole body (tangential coordinates);
    ``edge``: its edge along the first tangential axis.
    """

    side: str
    value: float
    axis: int
    sign: int
    tang: tuple
    face: float
    interval: tuple
    interval2: tuple | None
    full: tuple
    full2: tuple | None
    centre: tuple
    edge: float
    mirrored: tuple

    def depth(self, centres: np.ndarray) -> np.ndarray:
        """Depth below the loaded face of each point (K, d)."""
        return self.sign * (self.face - centres[:, self.axis])


def _held_sides(data) -> dict:
    """Side -> set of DOF names held on it."""
    out: dict = {}
    for s in data.supports:
        if "side" in s:
            out.setdefault(s["side"], set()).update(s["dofs"])
    return out


def load_geometry(data) -> LoadGeometry | None:
    """The geometry of the first pressure load, or None without one."""
    loads = data.pressure_loads()
    if not loads:
        return None
    p = data.packing
    ld, d, ext = loads[0], p.dim, p.extent
    axis, sign, tang = side_axis(ld.side, d)
    iv, iv2 = ld.interval(p)
    held = _held_sides(data)
    tol = 1e-9 * float(np.max(ext[d:] - ext[:d]))
    fulls, mirrored = [], []
    for k, rng in zip(tang, (iv, iv2)):
        if rng is None:
            continue
        a, b = sorted(float(v) for v in rng)
        lo_side = next(s for s, (ax, sg) in SIDES.items() if ax == k and sg == -1)
        hi_side = next(s for s, (ax, sg) in SIDES.items() if ax == k and sg == +1)
        dof = "u" + _AX[k]
        if abs(a - ext[k]) <= tol and dof in held.get(lo_side, ()):
            fulls.append((2 * a - b, b))
            mirrored.append(lo_side)
        elif abs(b - ext[d + k]) <= tol and dof in held.get(hi_side, ()):
            fulls.append((a, 2 * b - a))
            mirrored.append(hi_side)
        else:
            fulls.append((a, b))
    centre = tuple(0.5 * (f[0] + f[1]) for f in fulls)
    edge = fulls[0][1] if fulls[0][1] <= ext[d + tang[0]] + tol else fulls[0][0]
    face = float(ext[d + axis] if sign > 0 else ext[axis])
    return LoadGeometry(ld.side, float(ld.value), axis, sign, tang, face, tuple(iv), None if iv2 is None else tuple(iv2),
                        fulls[0], fulls[1] if d == 3 else None, centre, float(edge), tuple(mirrored))


# ------------------------------------------------------------- quantities
def _units(data, kind: str) -> str:
    L, F, d = data.length, data.force, data.packing.dim
    return {"length": L, "angle": "rad", "stress": f"{F}/{L}" if d == 2 else f"{F}/{L}²",
            "couple": F if d == 2 else f"{F}/{L}", "force": F}[kind]


def quantities(data, normal_axis: int | None = None) -> list[tuple]:
    """The fields compared between methods: ``(key, label, unit kind, getter(MethodData) -> (N,))``.

    2D: ``u_x u_y w_z s_xx s_yy`` shear and the couple-stress magnitude.
    3D (on a section with normal ``normal_axis``): the displacements, the
    rotation about the normal, the two in-plane normal stresses and shear.
    """
    d = data.packing.dim
    if d == 2:
        return [
            ("ux", "displacement $u_x$", "length", lambda m: m.movements[:, 0]),
            ("uy", "displacement $u_y$", "length", lambda m: m.movements[:, 1]),
            ("rot", r"rotation $\omega_z$ (counter-clockwise +)", "angle", lambda m: m.movements[:, 2]),
            ("sxx", r"normal stress $\sigma_{xx}$ (tension +)", "stress", lambda m: m.stresses[:, 0]),
            ("syy", r"normal stress $\sigma_{yy}$ (tension +)", "stress", lambda m: m.stresses[:, 3]),
            ("sxy", r"shear stress $(\sigma_{xy}+\sigma_{yx})/2$", "stress",
             lambda m: 0.5 * (m.stresses[:, 1] + m.stresses[:, 2])),
            ("couple", r"couple stress $|m| = (m_{xz}^2+m_{yz}^2)^{1/2}$", "couple",
             lambda m: np.hypot(m.stresses[:, 4], m.stresses[:, 5])),
        ]
    n = 2 if normal_axis is None else normal_axis
    a, b = (k for k in range(3) if k != n)
    out = [(f"u{_AX[k]}", f"displacement $u_{_AX[k]}$", "length", (lambda k: lambda m: m.movements[:, k])(k))
           for k in range(3)]
    out.append((f"r{_AX[n]}", rf"rotation $\omega_{_AX[n]}$", "angle", lambda m: m.movements[:, 3 + n]))
    for k in (a, b):
        out.append((f"s{_AX[k]}{_AX[k]}", rf"normal stress $\sigma_{{{_AX[k]}{_AX[k]}}}$ (tension +)", "stress",
                    (lambda k: lambda m: m.stresses[:, 4 * k])(k)))
    out.append((f"s{_AX[a]}{_AX[b]}", rf"shear stress $(\sigma_{{{_AX[a]}{_AX[b]}}}+\sigma_{{{_AX[b]}{_AX[a]}}})/2$",
                "stress", lambda m: 0.5 * (m.stresses[:, 3 * a + b] + m.stresses[:, 3 * b + a])))
    return out


# ------------------------------------------------------------- views
@dataclass
class View:
    """The particles a planar figure shows: rows, in-plane positions, radii, extent, axis names."""

    rows: np.ndarray
    xy: np.ndarray
    radii: np.ndarray
    extent: tuple
    axes: tuple
    title: str = ""
    disks: bool = True
    _index: np.ndarray | None = field(default=None, repr=False)

    def binned(self, values) -> np.ndarray:
        """Mean of per-particle values in the cells of :meth:`grid` (image order), the cells found once a view."""
        g = self.grid()
        if self._index is None:
            self._index = g.index(self.xy)
        return bin_particles(self.xy, values, g, "mean", index=self._index)

    def grid(self, cells=None):
        n = self.rows.size
        cells = int(min(IMAGE_CELLS, max(16, n // 4))) if cells is None else cells
        dmean = 2.0 * float(np.mean(self.radii)) if n else 0.0
        return grid_for(self.extent, cells, min_size=1.5 * dmean)


def plane_view(data, normal_axis: int | None = None, position: float | None = None) -> View:
    """The particles of a 2D packing, or of a 3D section plane ``x_normal = position``.

    3D default: the plane through the load centre normal to the load's
    second tangential axis (the symmetry plane of a quarter model), else the
    mid plane ``z = mid``.  With few particles cut, the circles of section;
    else the particles within one mean diameter of the plane, binned.
    """
    p = data.packing
    e, d = p.extent, p.dim
    if d == 2:
        return View(np.arange(p.n), p.centres, p.radii, tuple(e), ("x", "y"), disks=p.n <= DISK_LIMIT)
    geo = load_geometry(data)
    if normal_axis is None:
        normal_axis = geo.tang[1] if geo is not None else 2
    if position is None:
        position = geo.centre[1] if geo is not None else 0.5 * (e[normal_axis] + e[3 + normal_axis])
    rmean = float(p.radii.mean())  # a plane on a wall (a symmetry plane) cuts no sphere: one radius inside
    position = float(np.clip(position, e[normal_axis] + rmean, e[3 + normal_axis] - rmean))
    others = tuple(k for k in range(3) if k != normal_axis)
    ext2 = (e[others[0]], e[others[1]], e[3 + others[0]], e[3 + others[1]])
    dist = p.centres[:, normal_axis] - position
    cut = np.flatnonzero(np.abs(dist) < p.radii)
    name = f"{_AX[normal_axis]} = {position:.3g} {data.length}"
    if cut.size <= DISK_LIMIT:
        rho = np.sqrt(np.maximum(p.radii[cut] ** 2 - dist[cut] ** 2, 0.0))
        return View(cut, p.centres[cut][:, others], rho, ext2, (_AX[others[0]], _AX[others[1]]),
                    f"section {name} ({cut.size} particles cut)", True)
    h = 2.0 * float(p.radii.mean())
    lo, hi = position - 0.5 * h, position + 0.5 * h
    if lo < e[normal_axis]:
        lo, hi = e[normal_axis], e[normal_axis] + h
    if hi > e[3 + normal_axis]:
        lo, hi = e[3 + normal_axis] - h, e[3 + normal_axis]
    slab = np.flatnonzero((p.centres[:, normal_axis] >= lo) & (p.centres[:, normal_axis] <= hi))
    return View(slab, p.centres[slab][:, others], p.radii[slab], ext2, (_AX[others[0]], _AX[others[1]]),
                f"slab {lo:.3g} ≤ {_AX[normal_axis]} ≤ {hi:.3g} {data.length} ({slab.size} particles)", False)


def _frame(ax, view, length):
    from matplotlib.patches import Rectangle

    x0, y0, x1, y1 = view.extent
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="k", linewidth=0.8, zorder=5))
    m = 0.02 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - m, x1 + m)
    ax.set_ylim(y0 - m, y1 + m)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{view.axes[0]} [{length}]")
    # panels right of the first share its y axis: their label would sit in the gap between panels
    ax.set_ylabel("" if getattr(ax, "_gp_inner", False) else f"{view.axes[1]} [{length}]")


def draw_values(ax, view, values, scale, length, image=None):
    """Draw one panel of a per-particle field (values on ``view.rows``); returns the mappable and the drawn data.

    ``image``: the binned values of a binned view when the caller has them already (``view.binned(values)``).
    """
    from ..plots import _colormap, _disks

    norm = scale.norm()
    cmap = _colormap(scale.cmap)
    if view.disks:
        drawn = np.asarray(values, float)
        m = _disks(ax, view.xy, view.radii, scale.shown(drawn), cmap, norm, edgecolor="0.35", linewidth=0.15)
    else:
        g = view.grid()
        img = view.binned(values) if image is None else image
        x0, y0, x1, y1 = g.extent
        m = ax.imshow(np.ma.masked_invalid(scale.shown(img)), origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, norm=norm,
                      interpolation="nearest", rasterized=True, aspect="equal")
        drawn = img
    _frame(ax, view, length)
    return m, drawn


def _panels(n, view, extra_w=1.4, height=3.6, extra_bottom=0.0):
    """A row of ``n`` equal-aspect panels placed by hand (no layout engine: cheap at any size).

    Returns the figure and the panel axes; ``fig._gp_cbar`` is the rectangle
    left for a colour bar right of the panels.  ``extra_bottom`` [inches]
    leaves a strip under the axis labels (for a key).
    """
    plt = _plt()
    x0, y0, x1, y1 = view.extent
    aspect = min(max((x1 - x0) / (y1 - y0), 0.4), 2.5)
    left, gap, bottom, top = 0.75, 0.3, 0.55 + extra_bottom, 0.65
    pw = height * aspect
    W = left + n * pw + (n - 1) * gap + extra_w
    H = bottom + height + top
    fig = plt.figure(figsize=(W, H))
    axes = []
    for k in range(n):
        rect = ((left + k * (pw + gap)) / W, bottom / H, pw / W, height / H)
        ax = fig.add_axes(rect, sharex=axes[0] if axes else None, sharey=axes[0] if axes else None)
        axes.append(ax)
    for ax in axes[1:]:
        ax.tick_params(labelleft=False)
        ax._gp_inner = True  # _frame leaves its y label out
    fig._gp_cbar = ((left + n * pw + (n - 1) * gap + 0.25) / W, bottom / H, 0.18 / W, height / H)
    return fig, axes


def _colorbar(fig, mappable, axes, label):
    vals = mappable.get_array()
    v = np.ma.masked_invalid(np.ma.asarray(vals, dtype=float)).compressed() if vals is not None else np.zeros(0)
    nrm = mappable.norm
    lo = bool(v.size and v.min() < nrm.vmin - 1e-12 * abs(nrm.vmin))
    hi = bool(v.size and v.max() > nrm.vmax + 1e-12 * abs(nrm.vmax))
    ext = "both" if lo and hi else "min" if lo else "max" if hi else "neither"
    rect = getattr(fig, "_gp_cbar", None)
    if rect is not None:
        return fig.colorbar(mappable, cax=fig.add_axes(rect), label=label, extend=ext)
    return fig.colorbar(mappable, ax=axes, label=label, shrink=0.9, extend=ext)


def comparison(data, view, panels: dict, label: str, unit: str, name: str, caption: str, diverging=None) -> Figure:
    """Panels of one field (title -> values on ``view.rows``) on one shared colour scale and colour bar.

    The scale spans what is drawn: the particles' values, or for a binned
    view the cells' means.  A few extreme particles (the couple stress under a
    load's edge) would otherwise stretch the scale far beyond every cell, and
    a large packing's map would be one colour.
    """
    vals = list(panels.values())
    images = [None] * len(vals) if view.disks else [view.binned(v) for v in vals]
    scale = color_scale(vals if view.disks else images, diverging)
    fig, axes = _panels(len(panels), view)
    drawn, mappable = {}, None
    for ax, (title, v), img in zip(axes, panels.items(), images):
        mappable, drawn[title] = draw_values(ax, view, v, scale, data.length, img)
        finite = np.asarray(v, float)[np.isfinite(v)]
        rng = f"{finite.min() + 0.0:.3g} .. {finite.max() + 0.0:.3g} {unit}" if finite.size else "no values"
        ax.set_title(f"{title}\nrange {rng}", fontsize="medium")
    _colorbar(fig, mappable, axes, f"{label} [{unit}]" if unit else label)
    how = ("particles as disks" if view.disks else
           f"mean of the particles in each of {view.grid().shape[0]} x {view.grid().shape[1]} cells, the colour"
           " scale spanning the cells' means and each title the particles' range")
    if scale.log:
        how += f"; a log scale, values below {scale.vmin:.3g} {unit} drawn at its foot"
    where = f" {view.title}." if view.title else ""
    return Figure(name, fig, f"{caption} ({how}; one colour scale for all panels).{where}",
                  {"scale": scale, "panels": drawn, "values": panels})


# ------------------------------------------------------------- figures
def fig_fields(data, kinds=None) -> list[Figure]:
    """Each field of :func:`quantities` (of the unit kinds ``kinds``, default all), all methods side by side."""
    view = plane_view(data)
    normal = None
    if data.packing.dim == 3:
        normal = next(k for k in range(3) if _AX[k] not in view.axes)
    out = []
    for key, label, kind, get in quantities(data, normal):
        if kinds is not None and kind not in kinds:
            continue
        panels = {method_label(k): get(m)[view.rows] for k, m in data.results.items()}
        diverging = False if key == "couple" else None
        # the caption drops a trailing sign note "(tension +)", never a parenthesis inside the math
        caption = label.rsplit(" (", 1)[0] if label.endswith("+)") else label
        out.append(comparison(data, view, panels, label, _units(data, kind), f"field_{key}", caption, diverging))
    return out


def fig_movement_fields(data) -> list[Figure]:
    """The displacement and rotation maps of :func:`fig_fields`."""
    return fig_fields(data, ("length", "angle"))


def fig_stress_fields(data) -> list[Figure]:
    """The stress and couple-stress maps of :func:`fig_fields` (the report's two halves: one forked worker each)."""
    return fig_fields(data, ("stress", "couple"))


#: inches under the displacement panels' x labels for the arrow key
_KEY_STRIP = 0.3


def fig_displacements(data) -> list[Figure]:
    """Mean in-plane movement per coarse cell as arrows, one panel per method, one arrow scale."""
    view = plane_view(data)
    p = data.packing
    inplane = [k for k in range(p.dim) if _AX[k] in view.axes]
    g = grid_for(view.extent, ARROW_CELLS) if view.rows.size > 600 else None
    arrows = {}
    for k, m in data.results.items():
        u = m.movements[view.rows][:, inplane]
        if g is None:
            arrows[method_label(k)] = (view.xy[:, 0], view.xy[:, 1], u[:, 0], u[:, 1])
        else:
            arrows[method_label(k)] = coarse_displacements(view.xy, u, g)
    umax = max((float(np.max(np.hypot(a[2], a[3]))) if len(a[2]) else 0.0) for a in arrows.values())
    cell = g.cell[0] if g is not None else 2.0 * float(np.mean(view.radii))
    from ..plots import _nice

    scale = _nice(0.9 * cell / umax) if umax > 0 else 1.0
    ref = _nice(umax, below=True) if umax > 0 else 1.0
    fig, axes = _panels(len(arrows), view, extra_w=0.4, extra_bottom=_KEY_STRIP)
    keyed = None
    for ax, (title, (X, Y, U, V)) in zip(axes, arrows.items()):
        q = ax.quiver(X, Y, U, V, angles="xy", scale_units="xy", scale=1.0 / scale, color="tab:blue", width=0.004,
                      zorder=4)
        _frame(ax, view, data.length)
        ax.set_title(f"{title}\nmax {float(np.max(np.hypot(U, V))) if len(U) else 0.0:.3g} {data.length}",
                     fontsize="medium")
        keyed = q if keyed is None else keyed
    # the key arrow is centred on X: under the first panel's left edge it stays inside the figure; it sits in
    # its own strip under the x labels (at the figure's bottom edge it covered the label)
    x_key = axes[0].get_position().x0
    y_key = 0.5 * _KEY_STRIP / fig.get_figheight()
    axes[0].quiverkey(keyed, x_key, y_key, ref, f"{ref:g} {data.length} (arrows drawn ×{scale:g})", labelpos="E",
                      coordinates="figure", fontproperties={"size": "small"})
    how = (f"mean movement of the particles in each of {g.shape[0]} x {g.shape[1]} cells" if g is not None
           else "one arrow per particle")
    where = f" {view.title}." if view.title else ""
    return [Figure("displacements", fig, f"In-plane displacements ({how}), drawn {scale:g} times their length, "
                   f"the same scale in every panel; the key arrow is {ref:g} {data.length}.{where}",
                   {"scale": scale, "reference": ref, "arrows": arrows})]


def fig_differences(data) -> list[Figure]:
    """DEM minus each MFEM method, for each displacement and rotation component."""
    if "dem" not in data.results:
        return []
    others = [k for k in data.results if k != "dem" and data.results[k].mesh is not None]
    if not others:
        return []
    view = plane_view(data)
    d = data.packing.dim
    normal = None if d == 2 else next(k for k in range(3) if _AX[k] not in view.axes)
    out = []
    dem = data.results["dem"]
    for key, label, kind, get in quantities(data, normal):
        if kind not in ("length", "angle"):
            continue
        base = get(dem)[view.rows]
        panels = {f"DEM − {method_label(k)}": base - get(data.results[k])[view.rows] for k in others}
        out.append(comparison(data, view, panels, f"difference of {label.split(' (')[0]}", _units(data, kind),
                              f"difference_{key}", f"DEM minus MFEM: {label.split(' (')[0]}"))
    return out


def _held_translations(data) -> np.ndarray:
    """Which translations of each particle a support holds (N, d): those components carry reactions."""
    p = data.packing
    held = np.zeros((p.n, p.dim), bool)
    for s in data.support_objects():
        cols = [k for k in range(p.dim) if f"u{_AX[k]}" in s.values]
        if cols:
            held[np.ix_(np.asarray(s.rows(p, data.side_tolerance), dtype=np.int64), cols)] = True
    return held


def free_out_of_balance(data, result, rows) -> np.ndarray:
    """The out-of-balance force of ``rows`` less its held components (K, d).

    A held translation's component is the support's reaction, not an
    error of the solution: it is set to 0; a particle with every
    translation held is NaN (left blank).  A particle held only across the
    section plane of a 3D figure (e.g. ``uz`` on a symmetry plane) keeps
    its in-plane components.
    """
    held = _held_translations(data)[rows]
    f = np.array(result.out_of_balance[rows][:, : data.packing.dim], dtype=float)
    f[held] = 0.0
    f[held.all(axis=1)] = np.nan
    return f


def fig_out_of_balance(data) -> list[Figure]:
    """The out-of-balance force of each MFEM solution, less the held components (:func:`free_out_of_balance`)."""
    mfem = [k for k, m in data.results.items() if m.mesh is not None]
    if not mfem:
        return []
    view = plane_view(data)
    panels, sums = {}, {}
    for k in mfem:
        f = free_out_of_balance(data, data.results[k], view.rows)
        if view.disks:
            panels[method_label(k)] = np.linalg.norm(f, axis=1)
        else:
            g = view.grid()
            cells = bin_particles(view.xy, np.nan_to_num(f), g, "sum")  # forces add up: the cell sums
            sums[method_label(k)] = cells
            panels[method_label(k)] = np.linalg.norm(cells, axis=-1)
    unit = _units(data, "force")
    if view.disks:
        return [comparison(data, view, panels, "out-of-balance force |f|", unit, "out_of_balance",
                           "Out-of-balance force of each particle in the MFEM solutions (the DEM's is zero to "
                           "round-off), less its components along held DOFs (the support reactions); particles "
                           "with every translation held left blank", diverging=False)]
    scale = color_scale(list(panels.values()), diverging=False)
    fig, axes = _panels(len(panels), view)
    from ..plots import _colormap

    g = view.grid()
    x0, y0, x1, y1 = g.extent
    for ax, (title, img) in zip(axes, panels.items()):
        m = ax.imshow(scale.shown(img), origin="lower", extent=(x0, x1, y0, y1), cmap=_colormap(scale.cmap),
                      norm=scale.norm(), interpolation="nearest", rasterized=True)
        _frame(ax, view, data.length)
        ax.set_title(title, fontsize="medium")
    _colorbar(fig, m, axes, f"out-of-balance force per cell |Σf| [{unit}]")
    return [Figure("out_of_balance", fig, "Out-of-balance force of the MFEM solutions: the vector sum over the "
                   f"particles in each of {g.shape[0]} x {g.shape[1]} cells, less the components along held DOFs "
                   "(the support reactions)" + (f"; a log scale, values below {scale.vmin:.3g} {unit} drawn at its "
                                                "foot." if scale.log else "."),
                   {"scale": scale, "panels": panels, "sums": sums})]


def fig_force_chains(data) -> list[Figure]:
    """Contacts as lines of width proportional to the normal force, for the first method."""
    from matplotlib.collections import LineCollection

    if not data.results or data.contacts.n == 0:
        return []
    p, c = data.packing, data.contacts
    name = "dem" if "dem" in data.results else next(iter(data.results))
    F = data.results[name].forces
    fn = np.einsum("cd,cd->c", F[:, : p.dim], c.normal)
    view = plane_view(data)
    keep = np.ones(c.n, bool)
    if p.dim == 3:
        inside = np.zeros(p.n, bool)
        inside[view.rows] = True
        keep = inside[c.i] & inside[c.j]
    idx = np.flatnonzero(keep)
    note = ""
    geo = load_geometry(data) if p.dim == 2 else None
    if idx.size > CHAIN_LIMIT and geo is not None:
        # a window under the load holding about CHAIN_LIMIT / 4 contacts: a whole large packing is a blur
        view, idx = _chain_window(view, geo, p.centres, c, idx)
        note = (f" Zoomed on the loaded region around the load's edge: {idx.size} of the packing's "
                f"{int(keep.sum())} contacts.")
    if idx.size > CHAIN_LIMIT:
        idx = idx[np.argsort(-np.abs(fn[idx]))[:CHAIN_LIMIT]]
        note += f" The {CHAIN_LIMIT} largest of {int(keep.sum())} contacts are drawn."
    cols = [k for k in range(p.dim) if _AX[k] in view.axes]
    seg = np.stack([p.centres[c.i[idx]][:, cols], p.centres[c.j[idx]][:, cols]], axis=1)
    top = float(np.abs(fn[idx]).max()) if idx.size else 1.0
    top = top if top > 0 else 1.0
    span = max(view.extent[2] - view.extent[0], view.extent[3] - view.extent[1])
    dmean = 2.0 * float(p.radii.mean())
    # points: the widest line 0.4 of a drawn diameter (the panel is 5.5 in = 396 pt), so parallel chains stay apart
    wmax = float(np.clip(0.4 * 396.0 * dmean / span, 0.4, 4.0))
    widths = wmax * np.abs(fn[idx]) / top
    colors = np.where(fn[idx] < 0, "0.15", "tab:red")
    fig, axes = _panels(1, view, extra_w=0.3, height=5.5)
    ax = axes[0]
    if view.disks and p.dim == 2:
        from ..plots import _disks

        _disks(ax, view.xy, view.radii, facecolor="0.95", edgecolor="0.8", linewidth=0.3)
    ax.add_collection(LineCollection(seg, linewidths=widths, colors=colors, capstyle="round", zorder=3,
                                     rasterized=idx.size > 5000), autolim=False)
    _frame(ax, view, data.length)
    ax.set_title(f"{method_label(name)}: contact normal forces (max |f_n| {top:.3g} {data.force})", fontsize="medium")
    where = f" {view.title}." if view.title else ""
    return [Figure("force_chains", fig, f"Force chains of the {method_label(name)} solution: each contact a line "
                   f"between the centres, its width proportional to |f_n| (widest {wmax:.2g} pt = {top:.3g} "
                   f"{data.force}); black compression, red tension.{note}{where}",
                   {"normal_force": fn[idx], "widths": widths, "contacts": idx})]


def _chain_window(view, geo: LoadGeometry, centres: np.ndarray, contacts, idx: np.ndarray):
    """The view and contacts of a square window at the load's start, of about CHAIN_LIMIT / 4 contacts (2D)."""
    import dataclasses

    x0, y0, x1, y1 = view.extent
    lo, hi = np.array([x0, y0]), np.array([x1, y1])
    side = float(np.sqrt(CHAIN_LIMIT / 4 / idx.size * np.prod(hi - lo)))  # lines a few points apart
    t, a = geo.tang[0], geo.axis
    w_lo, w_hi = lo.copy(), hi.copy()
    start = float(np.clip(geo.interval[0] - 0.25 * side, lo[t], max(lo[t], hi[t] - side)))
    if geo.edge > start + 0.75 * side:  # a wide load: a window from its start shows uniform chains; show its edge
        start = float(np.clip(geo.edge - 0.5 * side, lo[t], max(lo[t], hi[t] - side)))
    w_lo[t], w_hi[t] = start, min(hi[t], start + side)
    if geo.sign > 0:
        w_lo[a], w_hi[a] = max(lo[a], geo.face - side), geo.face
    else:
        w_lo[a], w_hi[a] = geo.face, min(hi[a], geo.face + side)
    inside = np.all((centres >= w_lo) & (centres <= w_hi), axis=1)
    sel = idx[inside[contacts.i[idx]] & inside[contacts.j[idx]]]
    return dataclasses.replace(view, extent=(w_lo[0], w_lo[1], w_hi[0], w_hi[1])), sel


def settlement_profile(data, geo: LoadGeometry) -> dict:
    """Inward displacement of the surface particles along the loaded side, per method.

    Returns
    -------
    dict
        ``t`` (k,): position along the first tangential axis; ``rows`` (k,);
        ``<method>`` (k,): the settlement (inward normal displacement) of each.
        In 3D the surface particles within two mean diameters of the line
        through the load centre along the first tangential axis, averaged in
        bins one mean diameter long (particles at different distances from
        the line drew a sawtooth): ``t`` the bins' mean positions, ``rows``
        the band's particles, ``count`` (k,) the particles of each bin.
    """
    p = data.packing
    rows = data.surface(geo.side)
    if p.dim == 3:
        t2 = p.centres[rows, geo.tang[1]]
        c2 = min(max(geo.centre[1], p.extent[geo.tang[1]]), p.extent[3 + geo.tang[1]])
        band = 2.0 * float(p.radii.mean())
        near = np.abs(t2 - c2) <= band
        if p.extent[geo.tang[1]] <= c2 <= p.extent[geo.tang[1]] + 1e-12:
            near = t2 - c2 <= 2 * band
        rows = rows[near]
    t = p.centres[rows, geo.tang[0]]
    order = np.argsort(t, kind="stable")
    rows, t = rows[order], t[order]
    out = {"t": t, "rows": rows}
    if p.dim == 3 and rows.size:
        lo, hi = p.extent[geo.tang[0]], p.extent[3 + geo.tang[0]]
        nb = max(1, int(round((hi - lo) / (2.0 * float(p.radii.mean())))))
        b = np.clip(((t - lo) / (hi - lo) * nb).astype(np.int64), 0, nb - 1)
        cnt = np.bincount(b, minlength=nb)
        good = cnt > 0
        out["t"] = np.bincount(b, t, minlength=nb)[good] / cnt[good]
        out["count"] = cnt[good]
        for k, m in data.results.items():
            s = -geo.sign * m.movements[rows, geo.axis]
            out[k] = np.bincount(b, s, minlength=nb)[good] / cnt[good]
        return out
    for k, m in data.results.items():
        out[k] = -geo.sign * m.movements[rows, geo.axis]
    return out


def fig_settlement_profile(data) -> list[Figure]:
    geo = load_geometry(data)
    if geo is None:
        return []
    prof = settlement_profile(data, geo)
    plt = _plt()
    # margins by hand (inches: left 0.85, right 0.2, bottom 0.6, top 0.45): constrained layout cost a
    # third of this figure's drawing time
    fig, ax = plt.subplots(figsize=(7.0, 4.2), gridspec_kw=dict(left=0.85 / 7.0, right=1 - 0.2 / 7.0,
                                                                 bottom=0.6 / 4.2, top=1 - 0.45 / 4.2))
    a, b = geo.interval
    ax.axvspan(a, b, color="tab:orange", alpha=0.15, label=f"load {abs(geo.value):g} on [{a:g}, {b:g}]")
    markers = "os^vDx"
    for n, k in enumerate(data.results):
        ax.plot(prof["t"], prof[k], marker=markers[n % 6], markersize=3 if prof["t"].size < 300 else 0, lw=1.2,
                label=method_label(k))
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel(f"{_AX[geo.tang[0]]} along the {geo.side} side [{data.length}]")
    ax.set_ylabel(f"settlement (inward displacement) [{data.length}]")
    ax.legend(fontsize="small")
    ax.set_title(f"Settlement of the {geo.side} surface", fontsize="medium")
    where = ""
    if data.packing.dim == 3:
        where = (f" Surface particles within two mean diameters of {_AX[geo.tang[1]]} = "
                 f"{geo.centre[1]:.3g} {data.length}, averaged in bins one mean diameter long.")
    return [Figure("settlement_profile", fig, "Settlement profile: inward displacement of the particles forming "
                   f"the {geo.side} surface, every method on one plot; the loaded interval shaded.{where}", prof)]


def depth_profiles(data, geo: LoadGeometry) -> dict:
    """Stresses against depth under the load centre and edge, binned by depth, with the elastic solution.

    Returns
    -------
    dict
        ``lines``: ``{"centre": t, "edge": t}`` (first tangential coordinate);
        per line ``<line>/depth`` (k,) bin centres and, per method,
        ``<line>/<method>/vertical`` and ``/horizontal`` (k,) mean particle
        stresses (tension positive), ``<line>/elastic/vertical`` and
        ``/horizontal`` at the same depths (tension positive), and
        ``moduli`` from :func:`grainpolar.report.elastic.isotropic_moduli`.
    """
    from .elastic import isotropic_moduli, rectangle_stresses, strip_load_stresses

    p = data.packing
    d = p.dim
    depth = geo.depth(p.centres)
    dmean = 2.0 * float(p.radii.mean())
    ext = p.extent
    height = float(ext[d + geo.axis] - ext[geo.axis])
    w = max(1.0 * dmean, 0.01 * float(ext[d + geo.tang[0]] - ext[geo.tang[0]]))
    try:
        moduli = isotropic_moduli(data.tensor, d)
    except Exception:  # noqa: BLE001 - a degenerate tensor: no 3D overlay
        moduli = None
    vi = d * geo.axis + geo.axis
    hi = d * geo.tang[0] + geo.tang[0]
    out = {"lines": {"centre": geo.centre[0], "edge": geo.edge}, "moduli": moduli, "half_width": w}
    for line, t0 in out["lines"].items():
        t0c = min(max(t0, ext[geo.tang[0]]), ext[d + geo.tang[0]])
        sel = np.abs(p.centres[:, geo.tang[0]] - t0c) <= w
        if d == 3:
            c2 = min(max(geo.centre[1], ext[geo.tang[1]]), ext[3 + geo.tang[1]])
            sel &= np.abs(p.centres[:, geo.tang[1]] - c2) <= w
        rows = np.flatnonzero(sel)
        nb = int(np.clip(rows.size // 6, 4, 40))
        edges = np.linspace(0.0, height, nb + 1)
        k = np.clip(np.searchsorted(edges, depth[rows], side="right") - 1, 0, nb - 1)
        cnt = np.bincount(k, minlength=nb)
        zc = 0.5 * (edges[1:] + edges[:-1])
        good = cnt > 0
        out[f"{line}/depth"] = zc[good]
        out[f"{line}/count"] = cnt[good]
        for name, m in data.results.items():
            for comp, col in (("vertical", vi), ("horizontal", hi)):
                s = np.bincount(k, m.stresses[rows, col], minlength=nb)
                out[f"{line}/{name}/{comp}"] = s[good] / cnt[good]
        z = np.linspace(0.0, height, 101)[1:]  # a smooth curve for the closed form
        out[f"{line}/elastic/depth"] = z
        if d == 2:
            sx, sz, _ = strip_load_stresses(t0c, z, geo.full[0], geo.full[1], geo.value)
        elif moduli is not None:
            c2 = min(max(geo.centre[1], ext[geo.tang[1]]), ext[3 + geo.tang[1]])
            rect = (*geo.full, *geo.full2)
            sx, _, sz = rectangle_stresses(t0c, c2, z, rect, geo.value, moduli["nu"])
        else:
            sx = sz = np.full(z.shape, np.nan)
        out[f"{line}/elastic/vertical"], out[f"{line}/elastic/horizontal"] = -sz, -sx
    return out


def fig_stress_depth(data) -> list[Figure]:
    geo = load_geometry(data)
    if geo is None:
        return []
    prof = depth_profiles(data, geo)
    d = data.packing.dim
    plt = _plt()
    # margins by hand (inches: left 0.85, right 0.2, bottom 0.6, top 0.75 for two-line titles, 0.3
    # between panels): constrained layout cost half of this figure's drawing time
    fig, axes = plt.subplots(1, 4, figsize=(14.0, 4.8), sharey=True,
                             gridspec_kw=dict(left=0.85 / 14.0, right=1 - 0.2 / 14.0, bottom=0.6 / 4.8,
                                              top=1 - 0.75 / 4.8, wspace=0.3 / ((14.0 - 1.05 - 0.9) / 4)))
    v, h = _AX[geo.axis], _AX[geo.tang[0]]
    unit = _units(data, "stress")
    markers = "os^vDx"
    for col, (line, comp) in enumerate([("centre", "vertical"), ("centre", "horizontal"), ("edge", "vertical"),
                                        ("edge", "horizontal")]):
        ax = axes[col]
        z = prof[f"{line}/depth"]
        for n, k in enumerate(data.results):
            ax.plot(prof[f"{line}/{k}/{comp}"], z, marker=markers[n % 6], ms=3, lw=1.0, label=method_label(k))
        ax.plot(prof[f"{line}/elastic/{comp}"], prof[f"{line}/elastic/depth"], "k--", lw=1.3,
                label="elastic half-space")
        ax.axvline(0.0, color="0.7", lw=0.6)
        s = rf"$\sigma_{{{v}{v}}}$" if comp == "vertical" else rf"$\sigma_{{{h}{h}}}$"
        ax.set_xlabel(f"{s} [{unit}] (tension +)")
        ax.set_title(f"{comp} stress under the load {line}\n({h} = {prof['lines'][line]:.3g} {data.length})",
                     fontsize="medium")
    axes[0].invert_yaxis()
    axes[0].set_ylabel(f"depth below the {geo.side} surface [{data.length}]")
    axes[0].legend(fontsize="small")
    mod = prof["moduli"]
    if d == 2:
        closed = (f"the strip load {abs(geo.value):g} {unit} on {h} in [{geo.full[0]:.3g}, {geo.full[1]:.3g}] of an "
                  "elastic half-space (plane strain; independent of the moduli)")
    else:
        nu = "?" if mod is None else f"{mod['nu']:.3f}"
        closed = (f"Boussinesq's solution integrated over the loaded rectangle {h} in [{geo.full[0]:.3g}, "
                  f"{geo.full[1]:.3g}] x [{geo.full2[0]:.3g}, {geo.full2[1]:.3g}] with ν = {nu}")
    mirrored = f" The model is cut at the symmetry plane(s) {', '.join(geo.mirrored)}: the whole body's load is used." \
        if geo.mirrored else ""
    mods = "" if mod is None else (f" Isotropic moduli of the assembly tensor: E = {mod['E']:.4g}, ν = "
                                   f"{mod['nu']:.3f}.")
    return [Figure("stress_depth", fig, "Stresses against depth under the load centre and edge: the mean of the "
                   f"particles within {prof['half_width']:.3g} {data.length} of each line, in depth bins; dashed: "
                   f"{closed}.{mirrored}{mods}", prof)]


def fig_surface_settlement(data) -> list[Figure]:
    """3D: inward displacement of the loaded surface's particles, binned on the side, per method."""
    geo = load_geometry(data)
    p = data.packing
    if geo is None or p.dim != 3:
        return []
    rows = data.surface(geo.side)
    t = list(geo.tang)
    e = p.extent
    view = View(rows, p.centres[rows][:, t], p.radii[rows], (e[t[0]], e[t[1]], e[3 + t[0]], e[3 + t[1]]),
                (_AX[t[0]], _AX[t[1]]), f"The {len(rows)} particles forming the {geo.side} surface.",
                len(rows) <= DISK_LIMIT)
    panels = {method_label(k): -geo.sign * m.movements[rows, geo.axis] for k, m in data.results.items()}
    fig = comparison(data, view, panels, "settlement (inward displacement)", data.length, "surface_settlement",
                     f"Settlement of the {geo.side} surface seen from above")
    for ax in fig.fig.axes[: len(panels)]:
        a, b = geo.interval
        a2, b2 = geo.interval2
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((a, a2), b - a, b2 - a2, fill=False, edgecolor="tab:orange", lw=1.5, ls="--",
                               zorder=6))
    fig.caption += " Dashed: the loaded area."
    return [fig]


def force_balance(data) -> list[dict]:
    """Applied pressure force against the support reactions on the opposite side, per method (table rows)."""
    geo = load_geometry(data)
    if geo is None:
        return []
    p = data.packing
    opposite = next(s for s, (ax, sg) in SIDES.items() if ax == geo.axis and sg == -geo.sign)
    dof = "u" + _AX[geo.axis]
    rows = np.zeros(p.n, bool)
    for s in data.supports:
        if s.get("side") == opposite and dof in s["dofs"]:
            rows[side_particles(p, opposite, data.side_tolerance)] = True
    applied = 0.0
    for ld in data.pressure_loads():
        if ld.side == geo.side:
            iv, iv2 = ld.interval(p)
            applied += ld.value * (iv[1] - iv[0]) * (1.0 if iv2 is None else iv2[1] - iv2[0])
    out = []
    for k, m in data.results.items():
        reaction = float(geo.sign * np.sum(-m.out_of_balance[rows, geo.axis])) if rows.any() else float("nan")
        out.append({"method": method_label(k), f"applied load [{data.force}]": applied,
                    f"{opposite} reaction [{data.force}]": reaction,
                    "reaction / load": reaction / applied if applied else float("nan")})
    return out


#: Figure builders in report order.
FIGURES = [fig_settlement_profile, fig_stress_depth, fig_surface_settlement, fig_displacements, fig_movement_fields,
           fig_stress_fields, fig_differences, fig_out_of_balance, fig_force_chains]


def all_figures(data, progress=None):
    """Yield every figure of the report (one builder at a time, so memory stays low)."""
    for k, build in enumerate(FIGURES):
        if progress is not None:
            progress(build.__name__.removeprefix("fig_").replace("_", " "), k, len(FIGURES))
        yield from build(data)
