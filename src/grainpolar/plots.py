"""Figures of packings, boundary conditions, meshes and particle fields (the paper's Figs 2-11).

Every plotting function takes ``ax=None`` (a new figure is made when it is
None) and returns the :class:`matplotlib.axes.Axes` it drew on; none calls
``plt.show()``.  Particles are drawn as disks of their true radius (a
:class:`~matplotlib.collections.PatchCollection` of circles) coloured by a
value, with a colour bar that names the quantity and its units; axes have an
equal aspect and the box outline is drawn.

==========================  =========================================================
function                    paper figure
==========================  =========================================================
:func:`plot_packing`        Fig. 2: particles and the contact network
:func:`plot_boundary_conditions`  Fig. 3: supports (pins, rollers, fixed rotation), pressure
:func:`plot_mesh`           Fig. 4: element edges (curves through the edge nodes), nodes
:func:`plot_displacements`  Figs 5, 7: displacement arrows, two results overlaid
:func:`plot_rotations`      Fig. 6: rotations, diverging colours centred at zero
:func:`plot_field`          Figs 8-11: a stress or couple-stress component per particle
:func:`comparison_figure`   side-by-side panels sharing one colour scale and colour bar
:func:`plot_slice`          3D: spheres cut by a plane, coloured by value
==========================  =========================================================

Units: the functions take the length and force unit names (``length="in"``,
``force="lb"`` by default, the paper's).  Stresses in 2D are force per length
(``lb/in``) and couple stresses force (``lb``); in 3D force per area and force
per length.  Stresses are tension positive (the project's convention).

matplotlib is imported only inside the functions; when no backend has been
chosen (no ``MPLBACKEND``, no ``backend`` in matplotlibrc, pyplot not yet
imported) the non-interactive Agg backend is selected.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._validate import as_array
from .errors import OutputError, ParameterError

__all__ = [
    "QUANTITIES",
    "Quantity",
    "quantity",
    "plot_packing",
    "plot_boundary_conditions",
    "plot_mesh",
    "plot_displacements",
    "plot_rotations",
    "plot_field",
    "comparison_figure",
    "plot_slice",
    "save_figure",
]

_AXIS_NAMES = ("x", "y", "z")
_FAINT = "0.85"  # fill of particles drawn as a background
_EDGE = "0.55"


# ---------------------------------------------------------------- matplotlib
def _pyplot():
    """matplotlib.pyplot, selecting Agg first when no backend has been chosen."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        try:
            chosen = matplotlib.rcParams._get_backend_or_none()
        except AttributeError:  # an older matplotlib: leave its choice alone
            chosen = "unknown"
        if chosen is None:
            matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes(ax, figsize=(6.0, 5.0)):
    if ax is not None:
        return ax
    fig = _pyplot().figure(figsize=figsize, layout="constrained")
    return fig.add_subplot()


# ----------------------------------------------------------------- quantities
_TENSION = "tension +, compression −"
_COMPRESSION = "compression +, tension −"


class Quantity(NamedTuple):
    """A per-particle quantity ready to plot (see :func:`quantity`)."""

    values: np.ndarray
    label: str
    units: str
    diverging: bool
    note: str | None


#: Named 2D per-particle quantities: name -> (source, column or reducer, label, unit kind, note).
#: ``source`` is ``"movements"`` (``ux uy rot``) or ``"stresses"``
#: (``s11 s12 s21 s22 m13 m23``); ``note`` is the sign convention written under
#: the colour bar label (None: the tension-positive note of a normal stress).
QUANTITIES = {
    "ux": ("movements", 0, "horizontal displacement $u_1$", "length", "rightward +"),
    "uy": ("movements", 1, "vertical displacement $u_2$", "length", "upward +"),
    "rot": ("movements", 2, r"rotation $\omega_3$", "angle", "counter-clockwise +"),
    "s11": ("stresses", 0, r"horizontal stress $\sigma_{11}$", "stress", None),
    "s12": ("stresses", 1, r"shear stress $\sigma_{12}$", "stress", ""),
    "s21": ("stresses", 2, r"shear stress $\sigma_{21}$", "stress", ""),
    "s22": ("stresses", 3, r"vertical stress $\sigma_{22}$", "stress", None),
    "shear": ("stresses", "shear", r"shear stress $(\sigma_{12}+\sigma_{21})/2$", "stress", ""),
    "m13": ("stresses", 4, "couple stress $m_{13}$", "couple", ""),
    "m23": ("stresses", 5, "couple stress $m_{23}$", "couple", ""),
    "couple": ("stresses", "couple", r"couple stress $|m| = (m_{13}^2+m_{23}^2)^{1/2}$", "couple", ""),
}


def _unit(kind: str, dim: int, length: str, force: str) -> str:
    if kind == "length":
        return length
    if kind == "angle":
        return "rad"
    if kind == "stress":
        return f"{force}/{length}" if dim == 2 else f"{force}/{length}$^2$"
    if kind == "couple":
        return force if dim == 2 else f"{force}/{length}"
    return ""


def quantity(result, name: str, length: str = "in", force: str = "lb") -> Quantity:
    """A named 2D per-particle quantity of a result, with its label and units.

    Parameters
    ----------
    result : DemResult or ndarray
        A result (its ``movements`` or ``stresses`` are used), or the array
        itself: movements ``(N, 3)`` or stresses ``(N, 6)``.
    name : str
        A key of :data:`QUANTITIES`: ``ux uy rot s11 s12 s21 s22 shear m13 m23 couple``.
    length, force : str
        Unit names.

    Returns
    -------
    Quantity
        ``values`` (N,), ``label``, ``units`` (e.g. ``lb/in`` for a 2D
        stress, ``lb`` for a 2D couple stress), ``diverging`` (False only for
        the magnitude ``couple``) and ``note`` (the sign convention; pass
        it to :func:`plot_field` as the values: ``plot_field(p, quantity(r, "s22"))``).
    """
    if name not in QUANTITIES:
        msg = f"unknown quantity {name!r}; expected one of {list(QUANTITIES)}"
        raise ParameterError(msg)
    source, col, label, kind, note = QUANTITIES[name]
    arr = np.asarray(getattr(result, source) if hasattr(result, source) else result, dtype=float)
    width = 3 if source == "movements" else 6
    if arr.ndim != 2 or arr.shape[1] != width:
        msg = f"quantity {name!r} needs 2D {source} of shape (N, {width}), got {arr.shape}"
        raise ParameterError(msg)
    if col == "shear":
        values = 0.5 * (arr[:, 1] + arr[:, 2])
    elif col == "couple":
        values = np.hypot(arr[:, 4], arr[:, 5])
    else:
        values = arr[:, col]
    return Quantity(values, label, _unit(kind, 2, length, force), name != "couple", note)


# ------------------------------------------------------------------ drawing
def _plane(packing, axes=(0, 1)):
    """Centres, radii and extent projected on two axes."""
    e = packing.extent
    d = packing.dim
    a, b = axes
    return packing.centres[:, [a, b]], packing.radii, np.array([e[a], e[b], e[d + a], e[d + b]])


def _box(ax, ext2d, **kw):
    from matplotlib.patches import Rectangle

    x0, y0, x1, y1 = ext2d
    style = {"fill": False, "edgecolor": "k", "linewidth": 1.0, "zorder": 5} | kw
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, **style))


def _frame(ax, ext2d, length, names=("x", "y"), margin=0.04):
    x0, y0, x1, y1 = ext2d
    m = margin * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - m, x1 + m)
    ax.set_ylim(y0 - m, y1 + m)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{names[0]} [{length}]")
    ax.set_ylabel(f"{names[1]} [{length}]")


def _disks(ax, centres, radii, values=None, cmap=None, norm=None, **kw):
    """Add the disks as one ``EllipseCollection`` in data units; coloured by ``values`` when given.

    One collection of circles scaled from the unit circle, not a ``Circle``
    patch per particle: at 1000 disks a field figure took 0.45 s to build
    and draw with patches (2 ms of Python per disk and figure).
    """
    from matplotlib.collections import EllipseCollection

    xy = np.asarray(centres, dtype=float).reshape(-1, 2)
    d = 2.0 * np.asarray(radii, dtype=float).ravel()
    if values is None:
        style = {"facecolor": _FAINT, "edgecolor": _EDGE, "linewidth": 0.5} | kw
    else:
        style = {"edgecolor": "0.3", "linewidth": 0.3} | kw
    coll = EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=xy, offset_transform=ax.transData, **style)
    if values is not None:
        coll.set_cmap(cmap)
        coll.set_norm(norm)
        coll.set_array(np.ma.masked_invalid(np.asarray(values, dtype=float)))
    ax.add_collection(coll, autolim=False)
    return coll


def _colormap(name, bad="0.9"):
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad=bad)


def _symmetric_limit(*arrays) -> float:
    vals = [np.abs(np.asarray(a, dtype=float)) for a in arrays]
    top = max((float(np.nanmax(v)) if np.isfinite(v).any() else 0.0) for v in vals)
    return top if top > 0 else 1.0


def _norm(values_list, diverging: bool, vmax=None):
    from matplotlib.colors import Normalize

    if diverging:
        a = float(vmax) if vmax is not None else _symmetric_limit(*values_list)
        return Normalize(-a, a)
    finite = np.concatenate([np.asarray(v, dtype=float).ravel() for v in values_list])
    finite = finite[np.isfinite(finite)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if vmax is not None:
        hi = float(vmax)
    if hi <= lo:
        hi = lo + 1.0
    return Normalize(lo, hi)


def _field_label(label: str, units: str, note: str | None) -> str:
    text = f"{label} [{units}]" if units else label
    return f"{text}\n({note})" if note else text


def _sign_note(note, diverging: bool, compression_negative: bool):
    if note is not None:
        return note
    if not diverging:
        return ""
    return _TENSION if compression_negative else _COMPRESSION


def _particle_values(packing, values, name="values"):
    return as_array(values, name, (packing.n,), finite=False)


def _need_2d(packing, what):
    if packing.dim != 2:
        msg = f"{what} draws a 2D packing; use plot_slice for a 3D one"
        raise ParameterError(msg)


# ------------------------------------------------------------------ figures
def plot_packing(packing, contacts=None, ax=None, contact_values=None, length: str = "in", title=None):
    """Particles and their contact network (Fig. 2).

    Parameters
    ----------
    packing : Packing
        A 2D packing.
    contacts : Contacts, optional
        Drawn as lines between the centres.
    ax : matplotlib Axes, optional
    contact_values : array_like, shape (C,), optional
        A value per contact (e.g. the normal force); the line width is then
        proportional to its magnitude (a force-chain picture).
    length : str
        Length unit name.
    title : str, optional
        Default: the particle and contact counts and the coordination number.

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.collections import LineCollection

    _need_2d(packing, "plot_packing")
    ax = _axes(ax)
    xy, r, ext = _plane(packing)
    _disks(ax, xy, r, facecolor="0.9", edgecolor="0.4", linewidth=0.6)
    if contacts is not None:
        seg = np.stack([xy[contacts.i], xy[contacts.j]], axis=1)
        if contact_values is None:
            widths = 0.8
        else:
            v = np.abs(as_array(contact_values, "contact_values", (contacts.n,)))
            widths = 0.3 + 3.0 * v / (v.max() if v.max() > 0 else 1.0)
        ax.add_collection(LineCollection(seg, colors="tab:red", linewidths=widths, zorder=3), autolim=False)
    _box(ax, ext)
    _frame(ax, ext, length)
    if title is None:
        title = f"{packing.n} particles"
        if contacts is not None:
            z = 2.0 * contacts.n / max(packing.n, 1)
            title += f", {contacts.n} contacts (coordination {z:.2f})"
    ax.set_title(title, fontsize="medium")
    return ax


def plot_boundary_conditions(packing, supports, loads, side_tolerance: float = 0.05, ax=None, length: str = "in",
                             force: str = "lb"):
    """Supports and loads of a 2D problem (Fig. 3).

    Supported particles are marked by the DOFs they fix: a triangle (pin)
    for ``ux = uy = 0``, a circle (roller) for ``ux = 0`` alone, a square
    (roller) for ``uy = 0`` alone, and a cross for a fixed rotation.  A
    pressure is drawn as arrows over its interval on its side, labelled with
    its value; the particles that carry it (its surface envelope) are shaded.
    Point loads are arrows on their particles.

    Parameters
    ----------
    packing : Packing
    supports : sequence of Support
    loads : sequence of PressureLoad or PointLoad
    side_tolerance : float
        As for :func:`grainpolar.dem.solve_dem`.
    ax : matplotlib Axes, optional
    length, force : str
        Unit names.

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.lines import Line2D

    from .boundary import PressureLoad, side_axis, surface_envelope

    _need_2d(packing, "plot_boundary_conditions")
    ax = _axes(ax, figsize=(6.5, 5.5))
    xy, r, ext = _plane(packing)
    _disks(ax, xy, r)
    fixed = {k: np.zeros(packing.n, bool) for k in ("ux", "uy", "rot")}
    for s in supports:
        rows = s.rows(packing, side_tolerance)
        for key in s.values:
            if key in fixed:
                fixed[key][rows] = True
    pin = fixed["ux"] & fixed["uy"]
    styles = [
        (pin, dict(marker="^", color="k", markersize=7), "pin: $u_1 = u_2 = 0$"),
        (fixed["ux"] & ~pin, dict(marker="o", color="tab:blue", markerfacecolor="none", markersize=7,
                                  markeredgewidth=1.5), "roller: $u_1 = 0$"),
        (fixed["uy"] & ~pin, dict(marker="s", color="tab:green", markerfacecolor="none", markersize=7,
                                  markeredgewidth=1.5), "roller: $u_2 = 0$"),
        (fixed["rot"], dict(marker="x", color="tab:red", markersize=6, markeredgewidth=1.5),
         r"rotation fixed: $\omega_3 = 0$"),
    ]
    handles = []
    for mask, style, label in styles:
        if mask.any():
            ax.plot(xy[mask, 0], xy[mask, 1], linestyle="none", zorder=6, **style)
            handles.append(Line2D([], [], linestyle="none", label=f"{label} ({int(mask.sum())})", **style))

    span = max(ext[2] - ext[0], ext[3] - ext[1])
    arrow_len = 0.08 * span
    loaded_any = False
    for ld in loads:
        if isinstance(ld, PressureLoad):
            axis, sign, _ = side_axis(ld.side, 2)
            (a, b), _ = ld.interval(packing)
            rows, _m = surface_envelope(packing, ld.side, (a, b))
            _disks(ax, xy[rows], r[rows], facecolor="tab:orange", edgecolor="0.3", linewidth=0.6, alpha=0.8)
            loaded_any = True
            n_arrows = max(int(round((b - a) / (0.1 * span))) + 1, 3)
            t = np.linspace(a, b, n_arrows)
            face = ext[2 + axis] if sign > 0 else ext[axis]
            tip = face + sign * 0.01 * span
            tail = tip + sign * arrow_len
            direction = -sign if ld.value >= 0 else sign
            start, end = (tail, tip) if direction == -sign else (tip, tail)
            for tk in t:
                p0, p1 = [0.0, 0.0], [0.0, 0.0]
                p0[axis], p1[axis] = start, end
                p0[1 - axis] = p1[1 - axis] = tk
                ax.annotate("", xy=p1, xytext=p0, annotation_clip=False,
                            arrowprops=dict(arrowstyle="-|>", color="tab:orange", lw=1.5, shrinkA=0, shrinkB=0))
            line = np.array([[a, tail], [b, tail]]) if axis == 1 else np.array([[tail, a], [tail, b]])
            ax.plot(line[:, 0], line[:, 1], color="tab:orange", lw=1.5, clip_on=False)
            mid = [0.0, 0.0]
            mid[axis] = tail + sign * 0.02 * span
            mid[1 - axis] = 0.5 * (a + b)
            ax.text(mid[0], mid[1], f"p = {abs(ld.value):g} {force}/{length}\nover {b - a:g} {length}",
                    ha="center" if axis == 1 else ("left" if sign > 0 else "right"),
                    va=("bottom" if sign > 0 else "top") if axis == 1 else "center", fontsize="small",
                    color="tab:orange", clip_on=False)
        else:
            rows = np.asarray(ld.particles, dtype=np.int64)
            fx = np.broadcast_to(np.asarray(ld.values.get("fx", 0.0), dtype=float), rows.shape)
            fy = np.broadcast_to(np.asarray(ld.values.get("fy", 0.0), dtype=float), rows.shape)
            mag = np.hypot(fx, fy)
            scale = arrow_len / (mag.max() if mag.max() > 0 else 1.0)
            for (x, y), u, v in zip(xy[rows], fx * scale, fy * scale):
                ax.annotate("", xy=(x, y), xytext=(x - u, y - v), annotation_clip=False,
                            arrowprops=dict(arrowstyle="-|>", color="tab:purple", lw=1.2, shrinkA=0, shrinkB=0))
            handles.append(Line2D([], [], color="tab:purple", marker=r"$\downarrow$", linestyle="none",
                                  markersize=10, label=f"point loads ({rows.size} particles, max {mag.max():.3g} {force})"))
    if loaded_any:
        handles.append(Line2D([], [], linestyle="none", marker="o", markersize=8, color="tab:orange",
                              label="particles carrying the pressure"))
    _box(ax, ext)
    _frame(ax, ext, length)
    x0, y0, x1, y1 = ext
    ax.set_ylim(y0 - 0.04 * span, y1 + 0.2 * span)
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize="small",
                  frameon=False)
    ax.set_title("Boundary conditions", fontsize="medium")
    return ax


def _edge_curves(mesh, samples: int = 25):
    """Element edges as curves through their nodes, shape (edges, samples, 2), shared edges once.

    25 samples (24 intervals) hit the edge nodes of orders 1, 2 and 3 exactly.
    """
    el = mesh.element
    edge_nodes = mesh.cells[:, el.edges]  # (E, 4, p + 1)
    flat = edge_nodes.reshape(-1, el.order + 1)
    key = np.sort(flat, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    flat = flat[np.sort(first)]
    s = np.linspace(-1.0, 1.0, samples)[:, None]
    shape = el.facet_element.shape(s)  # (samples, p + 1)
    return np.einsum("sn,end->esd", shape, mesh.nodes[flat])


def plot_mesh(packing, mesh, ax=None, length: str = "in", node_numbers: bool = False):
    """The MFEM mesh over the faint packing (Fig. 4).

    Each element edge is drawn as the curve through its edge nodes (the
    isoparametric edge of order 1-3); corner nodes are filled squares, the
    other nodes open circles.

    Parameters
    ----------
    packing : Packing or None
    mesh : Mesh
        A 2D mesh.
    ax : matplotlib Axes, optional
    length : str
    node_numbers : bool
        Write each node's index next to it.

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.collections import LineCollection

    if mesh.dim != 2:
        raise ParameterError("plot_mesh draws a 2D mesh")
    ax = _axes(ax)
    if packing is not None:
        _need_2d(packing, "plot_mesh")
        xy, r, ext = _plane(packing)
        _disks(ax, xy, r, facecolor="0.93", edgecolor="0.75", linewidth=0.4)
        _box(ax, ext, edgecolor="0.5", linewidth=0.8, linestyle="--")
    else:
        lo, hi = mesh.nodes.min(axis=0), mesh.nodes.max(axis=0)
        ext = np.concatenate([lo, hi])
    ax.add_collection(LineCollection(_edge_curves(mesh), colors="tab:blue", linewidths=1.5, zorder=4),
                      autolim=False)
    el = mesh.element
    corner = np.zeros(mesh.num_nodes, bool)
    corner_local = np.flatnonzero(np.all((el.node_ijk == 0) | (el.node_ijk == el.order), axis=1))
    corner[mesh.cells[:, corner_local].ravel()] = True
    nx, ny = mesh.nodes[:, 0], mesh.nodes[:, 1]
    ax.plot(nx[corner], ny[corner], "s", color="tab:blue", markersize=5, zorder=6, label="corner nodes")
    if (~corner).any():
        ax.plot(nx[~corner], ny[~corner], "o", color="tab:blue", markerfacecolor="white", markersize=4.5, zorder=6,
                label="edge and interior nodes")
    if node_numbers:
        for k, (x, y) in enumerate(mesh.nodes):
            ax.annotate(str(k), (x, y), xytext=(2, 2), textcoords="offset points", fontsize=6, color="tab:blue")
    lo, hi = np.minimum(ext[:2], mesh.nodes.min(axis=0)), np.maximum(ext[2:], mesh.nodes.max(axis=0))
    _frame(ax, np.concatenate([lo, hi]), length)
    ax.set_title(f"{mesh.num_cells} elements {el.name} ({el.n_nodes} nodes), {mesh.num_nodes} nodes",
                 fontsize="medium")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize="small", frameon=False)
    return ax


def _nice(x: float, below: bool = False) -> float:
    """A round number 1, 2 or 5 x 10^k: the nearest to ``x`` (> 0) on a log scale, or the nearest below."""
    if not x > 0 or not math.isfinite(x):
        return 1.0
    k = math.floor(math.log10(x))
    steps = np.array([1.0, 2.0, 5.0, 10.0]) * 10.0**k
    if below:
        return float(steps[steps <= x * (1 + 1e-12)].max())
    return float(steps[np.argmin(np.abs(np.log(steps / x)))])


def plot_displacements(packing, movements, ax=None, scale=None, label="displacement", color="tab:blue",
                       length: str = "in", key_length=None, background: bool = True):
    """Particle displacements as arrows from the centres (Figs 5, 7).

    Call twice on the same Axes to overlay two results (e.g. DEM and MFEM):
    the second call reuses the first call's arrow scale, so arrows compare,
    and the legend lists both.

    Parameters
    ----------
    packing : Packing
    movements : array_like, shape (N, 3) or (N, 2), or a DemResult
        ``(ux, uy[, rot])`` per particle [length]; only ``ux, uy`` are used.
    ax : matplotlib Axes, optional
    scale : float, optional
        Arrows are drawn ``scale`` times their true length.  Default: the
        scale of an earlier call on ``ax``, else a round number that draws
        the largest arrow about 1.5 mean diameters long.
    label : str
        Legend entry.
    color : str
        Later calls draw thinner arrows, so that an overlaid result stays
        visible inside the first one.
    length : str
        Length unit name.
    key_length : float, optional
        Length of the reference arrow (the quiver key) [length]; default a
        round number near the largest displacement.  Only the first call on
        an Axes draws a key.
    background : bool
        Draw the faint packing and box (first call on an Axes only).

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.lines import Line2D

    _need_2d(packing, "plot_displacements")
    mov = np.asarray(getattr(movements, "movements", movements), dtype=float)
    if mov.ndim != 2 or mov.shape[0] != packing.n or mov.shape[1] < 2:
        msg = f"movements: expected shape ({packing.n}, 3), got {mov.shape}"
        raise ParameterError(msg)
    u = mov[:, :2]
    ax = _axes(ax)
    state = ax.__dict__.setdefault("_grainpolar_quiver", {"handles": [], "scale": None})
    xy, r, ext = _plane(packing)
    first = not state["handles"]
    if first and background:
        _disks(ax, xy, r, facecolor="0.93", edgecolor="0.7", linewidth=0.4)
        _box(ax, ext)
        _frame(ax, ext, length)
    umax = float(np.max(np.hypot(u[:, 0], u[:, 1]))) if len(u) else 0.0
    if scale is None:
        scale = state["scale"]
    if scale is None:
        scale = _nice(1.5 * 2.0 * float(np.mean(r)) / umax) if umax > 0 else 1.0
    scale = float(scale)
    if not scale > 0:
        raise ParameterError(f"scale: must be > 0, got {scale}")
    state["scale"] = scale
    q = ax.quiver(xy[:, 0], xy[:, 1], u[:, 0], u[:, 1], angles="xy", scale_units="xy", scale=1.0 / scale,
                  color=color, width=0.0055 if first else 0.0028, headwidth=3.5, headlength=4.0, headaxislength=3.5, zorder=6,
                  label=label)
    if first:
        ref = float(key_length) if key_length is not None else _nice(umax, below=True) if umax > 0 else 1.0
        # above the box, inside the axes (so that layouts and tight bounding boxes keep it)
        span = max(ext[2] - ext[0], ext[3] - ext[1])
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, max(hi, ext[3] + 0.11 * span))
        ax.quiverkey(q, ext[0] + 0.02 * span, ext[3] + 0.06 * span, ref,
                     f"reference {ref:g} {length} (arrows drawn ×{scale:g})", labelpos="E", coordinates="data",
                     fontproperties={"size": "small"})
    state["handles"].append(Line2D([], [], color=color, marker=r"$\rightarrow$", markersize=14, linestyle="none",
                                   label=f"{label} (max {umax:.3g} {length})"))
    ax.legend(handles=state["handles"], loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2,
              fontsize="small", frameon=False)
    return ax


def _colorbar(ax, mappable, label, axes=None):
    """A colour bar, with pointed ends where values lie beyond the colour limits."""
    v = np.ma.masked_invalid(np.ma.asarray(mappable.get_array(), dtype=float)).compressed()
    norm = mappable.norm
    low = v.size and v.min() < norm.vmin - 1e-12 * abs(norm.vmin)
    high = v.size and v.max() > norm.vmax + 1e-12 * abs(norm.vmax)
    extend = "both" if low and high else "min" if low else "max" if high else "neither"
    return ax.figure.colorbar(mappable, ax=axes if axes is not None else ax, label=label, shrink=0.85, extend=extend)


def plot_rotations(packing, movements, ax=None, vmax=None, ticks: bool = True, cmap: str = "RdBu_r",
                   length: str = "in", colorbar: bool = True, norm=None):
    """Particle rotations as disks in a diverging colour map centred at zero (Fig. 6).

    Parameters
    ----------
    packing : Packing
    movements : array_like, shape (N, 3), or a DemResult
        The third column, ``omega_3`` [rad], counter-clockwise positive.
    ax : matplotlib Axes, optional
    vmax : float, optional
        Colour limit; the scale is ``[-vmax, vmax]`` (default: the largest |rotation|).
    ticks : bool
        Draw in each disk a radius turned from the vertical by the rotation
        (magnified so that the largest turns 60 degrees), for reading the sense.
    cmap : str
        A diverging colour map.
    length : str
    colorbar : bool
    norm : matplotlib.colors.Normalize, optional
        Overrides ``vmax`` (to share one scale between panels).

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.collections import LineCollection

    _need_2d(packing, "plot_rotations")
    mov = np.asarray(getattr(movements, "movements", movements), dtype=float)
    if mov.shape != (packing.n, 3):
        msg = f"movements: expected shape ({packing.n}, 3), got {mov.shape}"
        raise ParameterError(msg)
    w = mov[:, 2]
    ax = _axes(ax)
    xy, r, ext = _plane(packing)
    norm = _norm([w], True, vmax) if norm is None else norm
    coll = _disks(ax, xy, r, w, _colormap(cmap), norm)
    if ticks:
        a = norm.vmax
        gain = (np.pi / 3) / a if a > 0 else 0.0
        phi = w * gain
        tip = xy + 0.85 * r[:, None] * np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        ax.add_collection(LineCollection(np.stack([xy, tip], axis=1), colors="k", linewidths=0.6, zorder=4),
                          autolim=False)
    _box(ax, ext)
    _frame(ax, ext, length)
    if colorbar:
        _colorbar(ax, coll, _field_label(r"rotation $\omega_3$", "rad", "counter-clockwise +"))
    return ax


def plot_field(packing, values, ax=None, label: str | None = None, units: str | None = None,
               diverging: bool | None = None, compression_negative: bool = True, vmax=None, cmap=None,
               length: str = "in", colorbar: bool = True, note=None, norm=None):
    """A scalar per particle as coloured disks (Figs 8-11).

    With ``diverging`` the colour scale is symmetric about zero, so that
    compression and tension read apart at a glance: with the project's
    tension-positive convention compression is blue, tension red, and the
    colour bar label says so.

    Parameters
    ----------
    packing : Packing
    values : array_like, shape (N,), or Quantity
        NaN marks particles without a value (drawn light grey).  A
        :class:`Quantity` (``plot_field(p, quantity(result, "s22"))``) also
        gives the defaults of ``label``, ``units``, ``diverging`` and ``note``.
    ax : matplotlib Axes, optional
    label, units : str, optional
        Colour bar label and unit (e.g. ``"lb/in"`` for a 2D stress, ``"lb"``
        for a 2D couple stress); default ``"value"`` and none.
    diverging : bool, optional
        Default True.  Symmetric limits and a diverging map (``RdBu_r``: negative blue,
        positive red); else ``viridis`` between the data limits (magnitudes).
    compression_negative : bool
        The sign convention of ``values``, stated under the colour bar label
        of a diverging field: True (default, the project's convention) gives
        "tension +, compression −".
    vmax : float, optional
        Colour limit (``[-vmax, vmax]`` when diverging); values beyond it
        saturate and the colour bar gets a pointed end.
    cmap : str, optional
    length : str
    colorbar : bool
    note : str, optional
        The sign note under the label instead of the tension/compression one
        (``""`` for none, e.g. for a shear stress).
    norm : matplotlib.colors.Normalize, optional
        Overrides ``vmax`` (to share one scale between panels).

    Returns
    -------
    matplotlib Axes
    """
    _need_2d(packing, "plot_field")
    if isinstance(values, Quantity):
        label = values.label if label is None else label
        units = values.units if units is None else units
        diverging = values.diverging if diverging is None else diverging
        note = values.note if note is None else note
        values = values.values
    label = "value" if label is None else label
    units = "" if units is None else units
    diverging = True if diverging is None else diverging
    v = _particle_values(packing, values)
    ax = _axes(ax)
    xy, r, ext = _plane(packing)
    norm = _norm([v], diverging, vmax) if norm is None else norm
    cmap = cmap or ("RdBu_r" if diverging else "viridis")
    coll = _disks(ax, xy, r, v, _colormap(cmap), norm)
    _box(ax, ext)
    _frame(ax, ext, length)
    if colorbar:
        _colorbar(ax, coll, _field_label(label, units, _sign_note(note, diverging, compression_negative)))
    return ax


def comparison_figure(packing, fields: dict, kind: str = "field", label=None, units=None, diverging=None,
                      vmax=None, length: str = "in", force: str = "lb", suptitle=None, figsize=None):
    """Side-by-side panels (e.g. DEM | MFEM) sharing one colour scale and one colour bar.

    Parameters
    ----------
    packing : Packing
    fields : dict of str -> array_like or DemResult
        Panel title -> what to draw.  For ``kind="field"`` a value per particle
        ``(N,)``; for a named quantity (a key of :data:`QUANTITIES`) a result
        or its movements/stresses; for ``"rotation"`` or ``"displacement"``
        a result or movements ``(N, 3)``.
    kind : str
        ``"field"``, ``"displacement"``, ``"rotation"`` or a quantity name
        (``s11 s22 s12 shear m13 m23 couple ux uy``).
    label, units : str, optional
        Colour bar label and units (defaults from the quantity).
    diverging : bool, optional
        Default True except for ``couple``.
    vmax : float, optional
        Shared colour limit; default the largest |value| over all panels.
    length, force : str
        Unit names.
    suptitle : str, optional
    figsize : tuple, optional

    Returns
    -------
    matplotlib Figure
        Its axes are the panels (in the order of ``fields``), then the colour bar.
    """
    if not fields:
        raise ParameterError("fields: give at least one panel")
    if kind not in ("field", "displacement", "rotation") and kind not in QUANTITIES:
        msg = f"kind: expected 'field', 'displacement', 'rotation' or one of {list(QUANTITIES)}, got {kind!r}"
        raise ParameterError(msg)
    _need_2d(packing, "comparison_figure")
    n = len(fields)
    plt = _pyplot()
    if figsize is None:  # panels shaped like the box, so tall packings are not squeezed
        ext = packing.extent
        aspect = float((ext[2] - ext[0]) / (ext[3] - ext[1]))
        figsize = (n * (5.0 * min(max(aspect, 0.4), 2.5) + 0.9) + 1.2, 5.8)
    fig, axes = plt.subplots(1, n, figsize=figsize, layout="constrained", squeeze=False,
                             sharex=True, sharey=True)
    axes = list(axes[0])
    names = list(fields)
    if kind == "displacement":
        movs = [np.asarray(getattr(f, "movements", f), dtype=float) for f in fields.values()]
        umax = max(float(np.max(np.hypot(m[:, 0], m[:, 1]))) for m in movs)
        scale = _nice(3.0 * float(np.mean(packing.radii)) / umax) if umax > 0 else 1.0  # as plot_displacements
        for ax, name, m in zip(axes, names, movs):
            plot_displacements(packing, m, ax=ax, scale=scale, label=name, length=length,
                               key_length=_nice(umax, below=True) if umax > 0 else None)
            ax.set_title(name, fontsize="medium")
    else:
        if kind == "field":
            vals = [_particle_values(packing, f, f"fields[{k!r}]") for k, f in fields.items()]
            lab, un, div, note = "value", "", True, None
        else:
            got = [quantity(f, "rot" if kind == "rotation" else kind, length, force) for f in fields.values()]
            vals = [g.values for g in got]
            _, lab, un, div, note = got[0]
        lab = label or lab
        un = un if units is None else units
        div = div if diverging is None else diverging
        norm = _norm(vals, div, vmax)
        for ax, name, v in zip(axes, names, vals):
            if kind == "rotation":
                plot_rotations(packing, np.c_[np.zeros((len(v), 2)), v], ax=ax, norm=norm, colorbar=False,
                               length=length)
            else:
                plot_field(packing, v, ax=ax, diverging=div, norm=norm, colorbar=False, length=length)
            ax.set_title(f"{name}\nrange {np.nanmin(v):.3g} .. {np.nanmax(v):.3g} {un}", fontsize="medium")
        _colorbar(axes[0], axes[0].collections[0], _field_label(lab, un, _sign_note(note, div, True)), axes=axes)
    for ax in axes[1:]:
        ax.set_ylabel("")
    if suptitle:
        fig.suptitle(suptitle)
    return fig


def plot_slice(packing, values, axis: int | str, position: float, ax=None, label: str = "value", units: str = "",
               diverging: bool = True, compression_negative: bool = True, vmax=None, length: str = "in",
               colorbar: bool = True, note=None):
    """Spheres cut by the plane ``x_axis = position``: circles of intersection coloured by value.

    Parameters
    ----------
    packing : Packing
        A 3D packing.
    values : array_like, shape (N,)
    axis : int or {"x", "y", "z"}
        Normal of the cutting plane (e.g. ``"x"`` and 0 for a symmetry plane x = 0).
    position : float
        [length]
    ax : matplotlib Axes, optional
    label, units, diverging, compression_negative, vmax, length, colorbar, note
        As for :func:`plot_field` (a 3D stress is force per area, ``lb/in^2``).

    Returns
    -------
    matplotlib Axes
        The in-plane axes are the other two in increasing order.
    """
    if packing.dim != 3:
        raise ParameterError("plot_slice cuts a 3D packing; use plot_field for a 2D one")
    if isinstance(axis, str):
        if axis not in _AXIS_NAMES:
            raise ParameterError(f"axis: expected 0, 1, 2 or 'x', 'y', 'z', got {axis!r}")
        axis = _AXIS_NAMES.index(axis)
    if axis not in (0, 1, 2):
        raise ParameterError(f"axis: expected 0, 1, 2 or 'x', 'y', 'z', got {axis!r}")
    v = _particle_values(packing, values)
    others = tuple(a for a in range(3) if a != axis)
    dist = packing.centres[:, axis] - float(position)
    cut = np.abs(dist) < packing.radii
    rho = np.sqrt(np.maximum(packing.radii[cut] ** 2 - dist[cut] ** 2, 0.0))
    xy, _, ext = _plane(packing, others)
    ax = _axes(ax)
    norm = _norm([v[cut]] if cut.any() else [np.zeros(1)], diverging, vmax)
    coll = _disks(ax, xy[cut], rho, v[cut], _colormap("RdBu_r" if diverging else "viridis"), norm)
    _box(ax, ext)
    _frame(ax, ext, length, names=(_AXIS_NAMES[others[0]], _AXIS_NAMES[others[1]]))
    ax.set_title(f"section {_AXIS_NAMES[axis]} = {position:g} {length} ({int(cut.sum())} particles cut)",
                 fontsize="medium")
    if colorbar:
        _colorbar(ax, coll, _field_label(label, units, _sign_note(note, diverging, compression_negative)))
    return ax


def save_figure(fig, path_without_suffix, formats=("png", "svg"), dpi: int = 150, close: bool = False):
    """Write a figure in several formats.

    Parameters
    ----------
    fig : matplotlib Figure or Axes
    path_without_suffix : str or path-like
        e.g. ``"out/fig5_displacements"``; a suffix that names one of
        ``formats`` is dropped.  Parent folders are made.
    formats : sequence of str
        Suffixes understood by matplotlib (``png``, ``svg``, ``pdf``).
    dpi : int
        Resolution of raster formats.
    close : bool
        Close the figure afterwards (frees pyplot's memory in scripts).

    Returns
    -------
    list of pathlib.Path
        One per format, in the order of ``formats``.

    Raises
    ------
    OutputError
        A file cannot be written.
    """
    fig = getattr(fig, "figure", fig) if not hasattr(fig, "savefig") else fig
    base = Path(path_without_suffix)
    if base.suffix.lstrip(".").lower() in {f.lower() for f in formats}:
        base = base.with_suffix("")
    paths = []
    try:
        base.parent.mkdir(parents=True, exist_ok=True)
        for fmt in formats:
            p = base.parent / f"{base.name}.{fmt}"
            fig.savefig(p, format=fmt, dpi=dpi, bbox_inches="tight")
            paths.append(p)
    except OSError as exc:
        raise OutputError(f"{base}: cannot write the figure ({exc})") from exc
    finally:
        if close:
            _pyplot().close(fig)
    return paths
