"""What a report is drawn from, and its file ``report_data.npz`` in the output folder.

:class:`ReportData` holds the packing, the contact list, every method's
particle and contact results (and an MFEM method's mesh and nodal fields),
the loads and supports, the settlements and the assembly-average tensor.
``grainpolar run`` builds it from the solved case
(:meth:`ReportData.from_case_result`), writes it with :meth:`ReportData.save`
and draws the report from it; ``grainpolar report OUTDIR`` loads it
(:meth:`ReportData.load`) and draws the same report without solving.

The file is a plain (uncompressed) numpy ``.npz``: arrays named
``packing__centres``, ``contacts__i``, ``<method>__movements``, ... and one
JSON string ``meta`` (title, units, methods, loads, supports, settlements,
timings).  The packing and the tensor are float64; the methods' fields
(movements, stresses, contact forces, out-of-balance forces, MFEM nodal
fields) are stored as float32, seven significant digits, more than a figure
or a table of the report shows.  ``grainpolar run`` draws its report from
those rounded numbers too (:meth:`ReportData.single_precision`), so a
reloaded report is drawn from the very numbers of the run.  The exact results
are in the run's result tables.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..errors import InputFileError, OutputError

__all__ = ["ReportData", "MethodData", "DATA_FILE", "FORMAT_VERSION", "report_inputs", "geometry_from_centres"]

#: The file name inside an output folder.
DATA_FILE = "report_data.npz"
#: Bumped when the layout of the file changes.
FORMAT_VERSION = 2
#: Versions :meth:`ReportData.load` reads (1: the fields in float64).
READ_VERSIONS = (1, 2)

_METHOD_ARRAYS = ("movements", "stresses", "forces", "out_of_balance", "removed")
#: the fields stored in single precision
_SINGLE = ("movements", "stresses", "forces", "out_of_balance", "nodal", "nodal_stresses")
_MESH_ARRAYS = ("mesh_nodes", "mesh_cells", "nodal", "nodal_stresses", "particles_per_element")


@dataclass
class MethodData:
    """One method's results, as the report and the ParaView writers read them.

    Attributes
    ----------
    movements : ndarray, shape (N, 3) or (N, 6)
    stresses : ndarray, shape (N, 6) or (N, 18)
    forces : ndarray, shape (C, 3) or (C, 6)
        Contact forces and moments on particle ``i`` (tension positive).
    out_of_balance : ndarray, shape (N, 3) or (N, 6)
        Applied force plus the sum of contact forces on each particle.
    removed : ndarray of bool, shape (N,)
    residual, energy, seconds : float
    dofs : int
    timings : dict of str -> float
    mesh : Mesh or None
        MFEM only, with ``nodal`` (M, 3|6), ``nodal_stresses`` (M, 6|18) and
        ``particles_per_element`` (E,).
    """

    movements: np.ndarray
    stresses: np.ndarray
    forces: np.ndarray
    out_of_balance: np.ndarray
    removed: np.ndarray
    residual: float = float("nan")
    energy: float = float("nan")
    seconds: float = float("nan")
    dofs: int = 0
    timings: dict = field(default_factory=dict)
    mesh: object = None
    nodal: np.ndarray | None = None
    nodal_stresses: np.ndarray | None = None
    particles_per_element: np.ndarray | None = None


@dataclass
class ReportData:
    """Everything a case report is drawn from.

    Attributes
    ----------
    packing : Packing
    contacts : SimpleNamespace or Contacts
        ``i, j`` (C,), ``normal`` (C, d), ``gap`` (C,) and ``n``.
    results : dict of str -> MethodData
        In the order run.
    tensor : ndarray, shape (6, 6) or (18, 18)
        The assembly-average constitutive tensor ``A``.
    title : str
    length, force : str
        Unit names for labels (a case file has none: ``"length"``, ``"force"``).
    loads : list of dict
        ``{"kind": "pressure", "side", "value", "start", "stop", "start2", "stop2"}``
        or ``{"kind": "force", "particles", "values"}``.
    supports : list of dict
        ``{"side" or "particles", "dofs": [names]}``.
    side_tolerance : float
    settlements : dict of str -> dict
        ``{"value", "row", "rule"}`` per method.
    seconds : dict of str -> float
        Wall times of the run's steps.
    case_text : str or None
        The case file.
    springs : dict
    """

    packing: object
    contacts: object
    results: dict
    tensor: np.ndarray
    title: str = "grainpolar run"
    length: str = "length"
    force: str = "force"
    loads: list = field(default_factory=list)
    supports: list = field(default_factory=list)
    side_tolerance: float = 0.05
    settlements: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    case_text: str | None = None
    springs: dict = field(default_factory=dict)
    #: whether the contacts' normals and gaps are those the centres give (None: :meth:`save` checks)
    geometry_from_centres: bool | None = None
    #: side -> rows of the particles forming its envelope (computed beside the solve; not in the file)
    surface_rows: dict = field(default_factory=dict)

    # ------------------------------------------------------------ building
    @classmethod
    def from_case_result(cls, case_result, tensor=None, length: str = "length", force: str = "force") -> "ReportData":
        """The report data of a solved case (:class:`grainpolar.case.CaseResult`).

        ``tensor`` is the assembly-average ``A``; when not given, the case
        result's (:func:`report_inputs`, ``run_case(..., report_inputs=True)``)
        or computed here.
        """
        from ..boundary import PointLoad, PressureLoad

        cr = case_result
        case, p = cr.case, cr.packing
        inputs = getattr(cr, "report_inputs", None) or {}
        if tensor is None:
            tensor = inputs.get("tensor")
        if tensor is None:
            from ..micropolar import assembly_tensor

            tensor = assembly_tensor(p, case.packing_contacts(p), case.springs(p))  # the watched pairs left out
        loads = []
        for ld in case.loads(p):
            if isinstance(ld, PressureLoad):
                loads.append({"kind": "pressure", "side": ld.side, "value": float(ld.value), "start": ld.start,
                              "stop": ld.stop, "start2": ld.start2, "stop2": ld.stop2})
            elif isinstance(ld, PointLoad):
                vals = {k: np.asarray(v, float).tolist() for k, v in ld.values.items()}
                loads.append({"kind": "force", "particles": np.asarray(ld.particles).tolist(), "values": vals})
        supports = []
        for s in case.supports(p):
            entry = {"dofs": sorted(s.values)}
            if s.particles is not None:
                entry["particles"] = np.asarray(s.particles).tolist()
            else:
                entry["side"] = s.side
            supports.append(entry)
        results = {}
        for name, res in cr.results.items():
            m = MethodData(
                movements=np.asarray(res.movements, float), stresses=np.asarray(res.stresses, float),
                forces=np.asarray(res.forces, float), out_of_balance=np.asarray(res.out_of_balance, float),
                removed=np.asarray(res.removed, bool), residual=float(res.residual), energy=float(res.energy),
                seconds=float(res.seconds), dofs=int(res.dofs),
                timings={k: float(v) for k, v in (res.timings or {}).items()},
            )
            if getattr(res, "mesh", None) is not None and getattr(res, "nodal", None) is not None:
                m.mesh, m.nodal = res.mesh, np.asarray(res.nodal, float)
                m.nodal_stresses = None if res.nodal_stresses is None else np.asarray(res.nodal_stresses, float)
                ppe = getattr(res, "particles_per_element", None)
                m.particles_per_element = None if ppe is None else np.asarray(ppe)
            results[name] = m
        settlements = {k: {"value": s.value, "row": s.row, "rule": s.rule} for k, s in cr.settlements.items()}
        text = None
        if case.path is not None and Path(case.path).is_file():
            text = Path(case.path).read_text(encoding="utf-8")
        sp = case.spec.springs
        springs = {k: getattr(sp, k) for k in ("kn", "ks", "gt", "kt", "gn", "gs") if getattr(sp, k) is not None}
        title = case.spec.title or (f"{Path(case.path).stem}: " if case.path else "") + f"{p.dim}D case, {p.n} particles"
        c = cr.contacts
        contacts = SimpleNamespace(i=np.asarray(c.i), j=np.asarray(c.j), normal=np.asarray(c.normal, float),
                                   gap=np.asarray(c.gap, float), n=int(c.n))
        return cls(packing=p, contacts=contacts, results=results, tensor=np.asarray(tensor, float), title=title,
                   length=length, force=force, loads=loads, supports=supports,
                   side_tolerance=float(case.side_tolerance), settlements=settlements,
                   seconds={k: float(v) for k, v in cr.seconds.items()}, case_text=text, springs=springs,
                   geometry_from_centres=inputs.get("geometry_from_centres"),
                   surface_rows=dict(inputs.get("surface_rows") or {}))

    def single_precision(self) -> "ReportData":
        """A copy whose methods' fields are rounded to float32 (held as float64): what :meth:`save` stores.

        At 1e6 disks this halves the 160 MB of fields the file holds, and the
        0.5 s of writing them, beside the figures being drawn.
        """
        from dataclasses import replace

        def rounded(m: MethodData) -> MethodData:
            return replace(m, **{a: np.asarray(getattr(m, a), np.float32).astype(np.float64) for a in _SINGLE
                                 if getattr(m, a) is not None})

        return replace(self, results={name: rounded(m) for name, m in self.results.items()})

    # ---------------------------------------------------------- derived
    def surface(self, side: str) -> np.ndarray:
        """Rows of the particles forming the envelope of ``side`` (:func:`grainpolar.boundary.surface_envelope`)."""
        if side not in self.surface_rows:
            from ..boundary import surface_envelope

            self.surface_rows[side] = surface_envelope(self.packing, side)[0]
        return self.surface_rows[side]

    def pressure_loads(self):
        """The pressure loads as :class:`~grainpolar.boundary.PressureLoad`."""
        from ..boundary import PressureLoad

        return [PressureLoad(d["side"], d["value"], d["start"], d["stop"], d["start2"], d["stop2"])
                for d in self.loads if d["kind"] == "pressure"]

    def support_objects(self):
        """The supports as :class:`~grainpolar.boundary.Support` (prescribed values 0: only rows and DOFs matter)."""
        from ..boundary import Support

        out = []
        for s in self.supports:
            vals = dict.fromkeys(s["dofs"], 0.0)
            if "particles" in s:
                out.append(Support(vals, particles=np.asarray(s["particles"], dtype=np.int64)))
            else:
                out.append(Support(vals, side=s["side"]))
        return out

    # ------------------------------------------------------------ file
    def save(self, path) -> Path:
        """Write ``report_data.npz`` (see the module notes).

        Raises
        ------
        OutputError
            The file cannot be written.
        """
        p, c = self.packing, self.contacts
        index = np.int32 if p.n < 2**31 else np.int64
        arrays = {
            "packing__centres": p.centres, "packing__radii": p.radii, "packing__ids": np.asarray(p.ids),
            "packing__box": p.extent, "contacts__i": np.asarray(c.i, index), "contacts__j": np.asarray(c.j, index),
            "tensor": self.tensor,
        }
        same = self.geometry_from_centres
        if same is None:
            same = geometry_from_centres(p, c)
        if p.is_periodic or not same:  # not the centres' (e.g. a contact file); the file keeps no cell
            arrays |= {"contacts__normal": c.normal, "contacts__gap": c.gap}
        methods = {}
        for k, (name, m) in enumerate(self.results.items()):
            key = f"m{k}"
            for a in _METHOD_ARRAYS:
                arrays[f"{key}__{a}"] = _stored(a, getattr(m, a))
            info = {"name": name, "residual": m.residual, "energy": m.energy, "seconds": m.seconds, "dofs": m.dofs,
                    "timings": m.timings, "mesh": None}
            if m.mesh is not None:
                arrays[f"{key}__mesh_nodes"], arrays[f"{key}__mesh_cells"] = m.mesh.nodes, m.mesh.cells
                arrays[f"{key}__nodal"] = _stored("nodal", m.nodal)
                for a in ("nodal_stresses", "particles_per_element"):
                    if getattr(m, a) is not None:
                        arrays[f"{key}__{a}"] = _stored(a, getattr(m, a))
                info["mesh"] = {"dim": int(m.mesh.element.dim), "order": int(m.mesh.element.order),
                                "structured": m.mesh.structured is not None}
            methods[key] = info
        meta = {
            "format": FORMAT_VERSION, "title": self.title, "length": self.length, "force": self.force,
            "loads": self.loads, "supports": self.supports, "side_tolerance": self.side_tolerance,
            "settlements": self.settlements, "seconds": self.seconds, "case_text": self.case_text,
            "springs": self.springs, "methods": methods,
        }
        arrays["meta"] = np.array(json.dumps(meta))
        path = Path(path)
        try:
            with open(path, "wb") as fh:
                np.savez(fh, **arrays)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write the report data ({exc.strerror or exc})") from None
        return path

    @classmethod
    def load(cls, path) -> "ReportData":
        """Read ``report_data.npz`` (a file, or an output folder holding one).

        Raises
        ------
        InputFileError
            No such file (e.g. the run was made with ``--no-report``), or not
            one written by this version.
        """
        from ..mfem.elements import element_for
        from ..mfem.mesh import Mesh
        from ..packing import Packing

        path = Path(path)
        if path.is_dir():
            path = path / DATA_FILE
        if not path.is_file():
            msg = ("no report data; the folder must be written by 'grainpolar run' without --no-report "
                   "(rerun the case to make it)")
            raise InputFileError(path, msg)
        try:
            z = np.load(path, allow_pickle=False)
            meta = json.loads(str(z["meta"]))
        except (OSError, ValueError, KeyError) as exc:
            raise InputFileError(path, f"not a grainpolar report data file ({exc})") from None
        if meta.get("format") not in READ_VERSIONS:
            msg = f"report data format {meta.get('format')!r}, this version reads {FORMAT_VERSION}; rerun the case"
            raise InputFileError(path, msg)
        packing = Packing(z["packing__centres"], z["packing__radii"], box=z["packing__box"], ids=z["packing__ids"])
        i, j = z["contacts__i"].astype(np.int64), z["contacts__j"].astype(np.int64)
        if "contacts__normal" in z.files:
            normal, gap = z["contacts__normal"], z["contacts__gap"]
        else:  # left out as the centres give them (at 1e6 disks 72 MB of the file)
            from ..contacts import pair_geometry

            normal, gap = pair_geometry(packing, i, j)[2:]
        contacts = SimpleNamespace(i=i, j=j, normal=normal, gap=gap, n=int(i.size))
        results = {}
        for key, info in meta["methods"].items():
            m = MethodData(**{a: _loaded(a, z[f"{key}__{a}"]) for a in _METHOD_ARRAYS}, residual=info["residual"],
                           energy=info["energy"], seconds=info["seconds"], dofs=info["dofs"], timings=info["timings"])
            if info["mesh"] is not None:
                el = element_for(info["mesh"]["dim"], info["mesh"]["order"])
                m.mesh = Mesh(z[f"{key}__mesh_nodes"], z[f"{key}__mesh_cells"], el)
                m.nodal = _loaded("nodal", z[f"{key}__nodal"])
                for a in ("nodal_stresses", "particles_per_element"):
                    if f"{key}__{a}" in z.files:
                        setattr(m, a, _loaded(a, z[f"{key}__{a}"]))
            results[info["name"]] = m
        return cls(packing=packing, contacts=contacts, results=results, tensor=z["tensor"], title=meta["title"],
                   length=meta["length"], force=meta["force"], loads=meta["loads"], supports=meta["supports"],
                   side_tolerance=meta["side_tolerance"], settlements=meta["settlements"], seconds=meta["seconds"],
                   case_text=meta["case_text"], springs=meta["springs"])


def geometry_from_centres(packing, contacts) -> bool:
    """Whether the contacts' normals and gaps are those the centres give (then the file leaves them out).

    Not for a contact list read from a file that gives its own normals.  At
    1e6 disks 0.25 s: :func:`report_inputs` asks it beside the solve.
    """
    from ..contacts import pair_geometry

    normal, gap = pair_geometry(packing, contacts.i, contacts.j)[2:]
    return bool(np.allclose(normal, contacts.normal, rtol=0.0, atol=1e-12) and np.allclose(
        gap, contacts.gap, rtol=1e-12, atol=1e-12 * packing.radii.max()))


def report_inputs(packing, contacts, springs, sides=(), tensor_contacts=None, from_centres=None) -> dict:
    """What a case's report needs that its solution does not change.

    ``grainpolar run`` computes it in a forked process while the DEM solves
    (:func:`grainpolar.case.run_case` with ``report_inputs=True``).

    Parameters
    ----------
    sides : sequence of str
        Sides whose surface envelope the figures draw (a pressure load's).
    tensor_contacts : Contacts, optional
        The contacts of the tensor when not all of ``contacts`` (a case's
        watched pairs are not contacts of the packing); default ``contacts``.
    from_centres : bool, optional
        Whether the contacts' normals and gaps are the centres' when the caller
        knows (a case's contacts are made by
        :func:`~grainpolar.contacts.contacts_from_pairs` from the centres);
        default: checked (:func:`geometry_from_centres`, 0.35 s at 3e6 contacts).

    Returns
    -------
    dict
        ``tensor``: the assembly-average constitutive tensor, shape (6, 6) or
        (18, 18); ``geometry_from_centres``: :func:`geometry_from_centres`;
        ``surface_rows``: side -> rows of the envelope's particles (0.3 s
        over the top of 1e6 disks).
    """
    from ..boundary import surface_envelope
    from ..micropolar import assembly_tensor

    return {"tensor": assembly_tensor(packing, contacts if tensor_contacts is None else tensor_contacts, springs),
            "geometry_from_centres": geometry_from_centres(packing, contacts) if from_centres is None else bool(from_centres),
            "surface_rows": {side: surface_envelope(packing, side)[0] for side in dict.fromkeys(sides)}}


def _stored(name: str, a):
    """An array as the file holds it: the fields of :data:`_SINGLE` in float32."""
    return np.asarray(a, np.float32) if name in _SINGLE else a


def _loaded(name: str, a):
    """An array as the report draws it: the single-precision fields back in float64 (exactly)."""
    return np.asarray(a, np.float64) if name in _SINGLE else a
