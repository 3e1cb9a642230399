"""Case files: a TOML description of a boundary value problem, and its runner.

A case file names the packing, the contact springs, the supports, the loads,
the methods to solve with and where the results go::

    [packing]
    file = "packing.csv"          # relative to the case file
    contact_tolerance = 0.01
    side_tolerance = 0.05

    [springs]
    kn = 1000.0
    ks = 400.0
    gt = 100.0

    [[support]]
    side = "bottom"
    ux = 0.0
    uy = 0.0

    [[load]]
    kind = "pressure"
    side = "top"
    from = 0.0
    to = 1.33
    value = 75.0

    [solve]
    methods = ["dem"]

    [output]
    dir = "results"

Optional keys beyond these: a top-level ``title``; in ``[packing]``
``format`` (else from the file suffix), ``dim`` (2 or 3, for files that
always carry z), ``contacts`` (an explicit ``i,j`` contact list), ``box``
(4 or 6 numbers) and ``rattlers`` (``"remove"`` or ``"error"``); in
``[springs]`` the 3D constants ``kt gn gs``; ``[solve] solver`` and
``rtol``; ``[mfem]`` ``elements order mesh kinematics supports``.

:func:`load_case` parses and validates the file (types, value ranges, key
names, list lengths) and resolves its paths; it reads nothing else.  The
checks that need the packing (side and DOF names against its dimension,
particle rows in range, pressure intervals inside the side, sides with no
particles) run when the packing is first used: :meth:`Case.validate`,
called by :func:`run_case`.  Every problem is a
:class:`~grainpolar.errors.CaseError` with a one-line message naming the key
(``support[1].uy``; arrays of tables are counted from 0), what was expected
and what was found.

Methods
-------
:data:`METHODS` maps a method name to ``fn(case, packing, contacts) ->
DemResult``.  ``"dem"`` is built in; the MFEM adds ``"mfem"`` and
``"mfem-no-rotation"`` with :func:`register_method`.

Settlement
----------
Each result carries a *settlement*: with a pressure load, the inward
displacement (along the side's inward normal) of the loaded particle
nearest the start ``from`` of the **first** pressure load, i.e. under the
load at its start, as the paper reads it on the centre line
(:meth:`~grainpolar.boundary.PressureLoad.settlement_particle`), and beside
it the load-weighted settlement ``sum f.u / sum |f|`` of that load.  With no
pressure load, among the particles of the first force load, the
displacement along that particle's load direction with the largest
magnitude (positive when the particle moves with its force).  With neither
(or a first force load with moments only) it is None.
"""

from __future__ import annotations

import difflib
import inspect
import math
import re
import time
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainValidator, ValidationError, field_validator
from pydantic_core import PydanticCustomError

from .boundary import (
    SIDES,
    PointLoad,
    PressureLoad,
    Support,
    constraints,
    dof_names,
    load_names,
    pressure_forces,
    side_axis,
    side_particles,
)
from .contacts import Contacts, contacts_from_pairs, detect_contacts
from .errors import CaseError, InputFileError, ParameterError
from .packing import Packing
from .springs import Springs

__all__ = [
    "METHODS",
    "KNOWN_SOLVERS",
    "CaseWarning",
    "Case",
    "CaseResult",
    "Settlement",
    "CaseSpec",
    "load_case",
    "case_from_dict",
    "register_method",
    "run_case",
    "case_steps",
]


class CaseWarning(UserWarning):
    """A case that is valid but probably not what was meant (e.g. zero springs)."""


KNOWN_SOLVERS = ("auto", "cholmod", "amg", "superlu", "pardiso")
_ALL_DOFS = ("ux", "uy", "uz", "rot", "rx", "ry", "rz")
_ALL_LOADS = ("fx", "fy", "fz", "m", "mx", "my", "mz")


# =================================================================== schema
def _as_float(value, what: str) -> float:
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v):
        raise PydanticCustomError("scalar_or_list", "expected finite numbers, {what} is {v}", {"what": what, "v": str(value)[:40]})
    return v


def _scalar_or_list(value):
    """A number, or a non-empty list of numbers (one per particle); finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float, list)):
        raise PydanticCustomError("scalar_or_list", "expected a number or a list of numbers, found {found}", {"found": _describe(value)})
    if isinstance(value, list):
        if not value:
            raise PydanticCustomError("scalar_or_list", "expected a number or a list of numbers, found an empty list", {})
        for k, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise PydanticCustomError(
                    "scalar_or_list", "expected a list of numbers, item {k} is {found}", {"k": k, "found": _describe(v)}
                )
        return [_as_float(v, f"item {k}") for k, v in enumerate(value)]
    return _as_float(value, "the value")


Value = Annotated[float | list[float], PlainValidator(_scalar_or_list)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(allow_inf_nan=False, ge=0.0)]
Row = Annotated[int, Field(ge=0)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, populate_by_name=False, frozen=True)


class PackingSpec(_Model):
    """The ``[packing]`` table."""

    file: str
    format: str | None = None
    dim: Literal[2, 3] | None = None
    contacts: str | None = None
    contact_tolerance: NonNegative = 0.01
    side_tolerance: NonNegative = 0.05
    box: list[Finite] | None = None
    rattlers: Literal["remove", "error"] = "remove"


class SpringsSpec(_Model):
    """The ``[springs]`` table."""

    kn: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]
    ks: NonNegative
    gt: NonNegative = 0.0
    kt: NonNegative | None = None
    gn: NonNegative | None = None
    gs: NonNegative | None = None


class SupportSpec(_Model):
    """One ``[[support]]`` table: a side or particle rows, and prescribed DOFs."""

    side: str | None = None
    particles: list[Row] | None = None
    ux: Value | None = None
    uy: Value | None = None
    uz: Value | None = None
    rot: Value | None = None
    rx: Value | None = None
    ry: Value | None = None
    rz: Value | None = None

    def dofs(self) -> dict:
        return {k: getattr(self, k) for k in _ALL_DOFS if getattr(self, k) is not None}


class PressureSpec(_Model):
    """A ``[[load]]`` table with ``kind = "pressure"``."""

    kind: Literal["pressure"]
    side: str
    value: Finite
    from_: Finite | None = Field(None, alias="from")
    to: Finite | None = None
    from2: Finite | None = None
    to2: Finite | None = None


class ForceSpec(_Model):
    """A ``[[load]]`` table with ``kind = "force"``: point forces and moments."""

    kind: Literal["force"]
    particles: list[Row]
    fx: Value | None = None
    fy: Value | None = None
    fz: Value | None = None
    m: Value | None = None
    mx: Value | None = None
    my: Value | None = None
    mz: Value | None = None

    def components(self) -> dict:
        return {k: getattr(self, k) for k in _ALL_LOADS if getattr(self, k) is not None}


LoadSpec = Annotated[PressureSpec | ForceSpec, Field(discriminator="kind")]


class SolveSpec(_Model):
    """The ``[solve]`` table."""

    methods: list[str] = ["dem"]
    solver: Literal["auto", "cholmod", "amg", "superlu", "pardiso"] = "auto"
    rtol: Annotated[float, Field(allow_inf_nan=False, gt=0.0)] = 1e-10


class MfemSpec(_Model):
    """The ``[mfem]`` table (validated now, used by the MFEM)."""

    elements: list[Annotated[int, Field(gt=0)]] | None = None
    order: Literal[1, 2, 3] = 2
    mesh: str | None = None
    kinematics: Literal["affine", "interpolated"] = "affine"
    supports: Literal["nodes", "particles"] = "nodes"

    @field_validator("elements")
    @classmethod
    def _two_or_three(cls, v):
        if v is not None and len(v) not in (2, 3):
            raise PydanticCustomError("elements_length", "expected 2 (2D) or 3 (3D) positive integers, found {n}", {"n": len(v)})
        return v


class OutputSpec(_Model):
    """The ``[output]`` table."""

    dir: str = "results"


class CaseSpec(_Model):
    """The whole case file."""

    title: str | None = None
    packing: PackingSpec
    springs: SpringsSpec
    support: list[SupportSpec] = []
    load: list[LoadSpec] = []
    solve: SolveSpec = SolveSpec()
    mfem: MfemSpec = MfemSpec()
    output: OutputSpec = OutputSpec()


#: section path (without list indices and union tags) -> model, for key suggestions
_SECTIONS: dict[tuple, type[_Model]] = {
    (): CaseSpec,
    ("packing",): PackingSpec,
    ("springs",): SpringsSpec,
    ("support",): SupportSpec,
    ("load", "pressure"): PressureSpec,
    ("load", "force"): ForceSpec,
    ("solve",): SolveSpec,
    ("mfem",): MfemSpec,
    ("output",): OutputSpec,
}


def _keys(model: type[_Model]) -> list[str]:
    return [f.alias or name for name, f in model.model_fields.items()]


# ============================================================ error messages
def _describe(value) -> str:
    """How a TOML value looks, for 'found ...'."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, int):
        return f"the integer {value}"
    if isinstance(value, float):
        return f"the number {value!r}"
    if isinstance(value, str):
        s = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {s!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"an array of {len(value)} item(s)"
    if value is None:
        return "nothing"
    return f"a {type(value).__name__} ({str(value)[:40]})"


def _path_text(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _clean_loc(loc: tuple) -> tuple[tuple, tuple]:
    """Drop union tags from a pydantic location; also return the section key."""
    out, section = [], []
    k = 0
    while k < len(loc):
        part = loc[k]
        out.append(part)
        if isinstance(part, str):
            section.append(part)
        if part == "load" and k + 2 < len(loc) and isinstance(loc[k + 1], int) and loc[k + 2] in ("pressure", "force"):
            out.append(loc[k + 1])
            section.append(loc[k + 2])
            k += 3
            continue
        k += 1
    return tuple(out), tuple(section)


_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "list_type": "an array",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "dict_type": "a table",
    "bool_type": "true or false",
    "finite_number": "a finite number",
}


def _message(err: dict) -> str:
    loc, section = _clean_loc(tuple(err["loc"]))
    typ = err["type"]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    if typ == "extra_forbidden":
        key = str(loc[-1])
        parent_loc, parent_sec = loc[:-1], section[:-1]
        model = _SECTIONS.get(parent_sec)
        valid = _keys(model) if model else []
        if not parent_loc:
            where = "at the top level"
        elif isinstance(parent_loc[-1], int):
            where = f"in {_path_text(parent_loc)}"
        else:
            where = f"in [{_path_text(parent_loc)}]"
        close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        what = ""
        if parent_sec == ("support",):
            what = " (not a DOF: ux uy rot in 2D, ux uy uz rx ry rz in 3D)"
        elif parent_sec and parent_sec[0] == "load" and parent_sec[-1] == "force":
            what = " (not a load component: fx fy m in 2D, fx fy fz mx my mz in 3D)"
        return f"unknown key {key!r} {where}{what}{hint} (valid keys: {', '.join(valid)})"
    path = _path_text(loc)
    if typ == "missing":
        what = "table" if section in _SECTIONS else "key"
        return f"{path}: missing required {what}; expected {_expected_for(section)}, found nothing"
    if typ == "union_tag_not_found":
        return f"{path}: missing required key 'kind'; expected 'pressure' or 'force'"
    if typ == "union_tag_invalid":
        close = difflib.get_close_matches(str(ctx.get("tag")), ["pressure", "force"], n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"{path}.kind: expected 'pressure' or 'force', found {_describe(ctx.get('tag'))}{hint}"
    if typ == "literal_error":
        exp = ctx.get("expected", "")
        close = difflib.get_close_matches(str(value), re.findall(r"'([^']*)'", str(exp)), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close and isinstance(value, str) else ""
        return f"{path}: expected one of {exp}, found {_describe(value)}{hint}"
    if typ in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[typ]
        bound = next(iter(ctx.values())) if ctx else ""
        return f"{path}: expected a value {op} {bound}, found {_describe(value)}"
    if typ in _EXPECTED:
        return f"{path}: expected {_EXPECTED[typ]}, found {_describe(value)}"
    msg = err.get("msg", typ)
    return f"{path}: {msg[0].lower() + msg[1:] if msg else typ}"


def _expected_for(section: tuple) -> str:
    model = _SECTIONS.get(section)
    if model is not None:
        return f"a table [{section[0]}] with keys {', '.join(_keys(model))}"
    return {
        ("packing", "file"): "the packing file name (a string)",
        ("springs", "kn"): "the normal spring constant kn (a number > 0)",
        ("springs", "ks"): "the tangential spring constant ks (a number >= 0)",
        ("load", "pressure", "side"): "a side name",
        ("load", "pressure", "value"): "the pressure (a number)",
        ("load", "force", "particles"): "a list of particle rows",
    }.get(section, "a value")


def _validation_error(path, exc: ValidationError) -> CaseError:
    errors = exc.errors(include_url=False)
    # unknown keys first: a misspelt key explains a 'missing' one
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")
    msg = _message(errors[0])
    if len(errors) > 1:
        msg += f" (and {len(errors) - 1} more problem(s))"
    return CaseError(path, msg)


# =========================================================== the Case object
Method = Callable[["Case", Packing, Contacts], Any]

#: Registered solution methods: name -> ``fn(case, packing, contacts) -> DemResult``.
METHODS: dict[str, Method] = {}


def register_method(name: str, fn: Method | None = None):
    """Register a solution method (usable as a decorator).

    Parameters
    ----------
    name : str
        The name used in ``[solve] methods`` and ``--methods``.
    fn : callable, optional
        ``fn(case, packing, contacts) -> DemResult``.
    """

    def deco(f):
        METHODS[name] = f
        return f

    return deco(fn) if fn is not None else deco


@dataclass
class Case:
    """A validated case, its paths resolved; it computes nothing until asked.

    Attributes
    ----------
    spec : CaseSpec
        The validated content of the case file.
    path : Path or None
        The case file (None for a case built from a dict).
    base : Path
        Folder that relative paths refer to (the case file's folder).
    packing_file, contacts_file, mesh_file : Path or None
        Resolved input files.
    output_dir : Path
        Resolved output folder.
    source : str or None
        The case file as named by the caller (for messages).
    """

    spec: CaseSpec
    path: Path | None
    base: Path
    packing_file: Path
    contacts_file: Path | None
    mesh_file: Path | None
    output_dir: Path
    source: str | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    # ---------------------------------------------------------------- basics
    @property
    def inputs(self) -> dict:
        """The files this case reads, ``{label: Path}`` (``"case file"``, ``"packing.file"``, ...).

        Output folders must not hold them (``protect=`` of :func:`grainpolar.output.check_output_dir`).
        """
        named = {"case file": self.path, "packing.file": self.packing_file,
                 "packing.contacts": self.contacts_file, "mfem.mesh": self.mesh_file}
        return {k: Path(v) for k, v in named.items() if v is not None}

    @property
    def methods(self) -> list[str]:
        """The methods of ``[solve] methods``."""
        return list(self.spec.solve.methods)

    @property
    def solver(self) -> str:
        return self.spec.solve.solver

    @property
    def rtol(self) -> float:
        return self.spec.solve.rtol

    @property
    def side_tolerance(self) -> float:
        return self.spec.packing.side_tolerance

    @property
    def rattlers(self) -> str:
        return self.spec.packing.rattlers

    def error(self, message: str) -> CaseError:
        """A :class:`CaseError` about this case file."""
        return CaseError(self.source if self.source is not None else self.path, message)

    # -------------------------------------------------------------- inputs
    def packing(self) -> Packing:
        """Read the packing (once; later calls return the same object).

        Raises
        ------
        InputFileError
            The file cannot be read.
        CaseError
            The ``box`` does not fit the packing.
        """
        if "packing" in self._cache:
            return self._cache["packing"]
        from .io import read_packing

        ps = self.spec.packing
        box = None if ps.box is None else np.asarray(ps.box, dtype=float)
        try:
            p = read_packing(self.packing_file, format=ps.format, dim=ps.dim, box=box)
        except InputFileError as exc:
            if box is not None and "box" in exc.detail:
                raise self.error(f"packing.box: {exc.detail}") from None
            raise
        except ParameterError as exc:
            raise self.error(f"packing: {exc}") from None
        self._cache["packing"] = p
        return p

    def contacts(self, packing: Packing | None = None) -> Contacts:
        """The contacts: the explicit list of ``packing.contacts``, else detected.

        Parameters
        ----------
        packing : Packing, optional
            Default: :meth:`packing`.
        """
        packing = self.packing() if packing is None else packing
        key = ("contacts", id(packing))
        if key in self._cache:
            return self._cache[key]
        if self.contacts_file is not None:
            from .io import read_contact_list

            i, j = read_contact_list(self.contacts_file, packing.n)
            try:
                c = contacts_from_pairs(packing, i, j)
            except ParameterError as exc:
                raise InputFileError(self.contacts_file, str(exc)) from None
        else:
            c = detect_contacts(packing, self.spec.packing.contact_tolerance)
        self._cache[key] = c
        return c

    def _dim(self, packing: Packing | None) -> int:
        return (self.packing() if packing is None else packing).dim

    def springs(self, packing: Packing | None = None) -> Springs:
        """The spring constants; warns (:class:`CaseWarning`) when a tangential or rotation spring is zero.

        Raises
        ------
        CaseError
            3D-only constants (``kt gn gs``) for a 2D packing.
        """
        s = self.spec.springs
        dim = self._dim(packing)
        if dim == 2:
            for name in ("kt", "gn", "gs"):
                if getattr(s, name) is not None:
                    raise self.error(
                        f"springs.{name}: only for 3D packings; the packing is 2D (its springs are kn, ks, gt)"
                    )
        key = ("springs_warned", dim)
        if key not in self._cache:
            self._cache[key] = True
            vals = {"ks": s.ks, "gt": s.gt}
            if dim == 3:
                vals.update(kt=s.ks if s.kt is None else s.kt, gn=s.gt if s.gn is None else s.gn, gs=s.gt if s.gs is None else s.gs)
            zero = [k for k, v in vals.items() if v == 0]
            if zero:
                warnings.warn(
                    f"{self.path or 'case'}: springs {', '.join(zero)} = 0: the contacts resist less motion and the "
                    "packing may have mechanisms (a singular system)",
                    CaseWarning,
                    stacklevel=2,
                )
        return Springs(kn=s.kn, ks=s.ks, gt=s.gt, kt=s.kt, gn=s.gn, gs=s.gs)

    def _check_side(self, side: str, dim: int, where: str) -> None:
        valid = [n for n, (a, _) in SIDES.items() if a < dim]
        if side not in valid:
            raise self.error(
                f"{where}.side: side {side!r} needs a 3D packing; the packing is {dim}D: expected one of {', '.join(valid)}"
            )

    def _check_rows(self, rows: list[int], n: int, where: str) -> None:
        bad = [r for r in rows if r >= n]
        if bad:
            raise self.error(
                f"{where}.particles: particle row {bad[0]} does not exist; expected 0-based rows 0..{n - 1} "
                f"(the packing has {n} particles)"
            )

    def supports(self, packing: Packing | None = None) -> list[Support]:
        """The supports as :class:`~grainpolar.boundary.Support` objects, checked against the packing.

        Raises
        ------
        CaseError
            A side or DOF that the packing's dimension lacks, a side with no
            particles, particle rows out of range, conflicting prescriptions.
        """
        packing = self.packing() if packing is None else packing
        dim, names = packing.dim, dof_names(packing.dim)
        out = []
        for k, s in enumerate(self.spec.support):
            where = f"support[{k}]"
            for dof in s.dofs():
                if dof not in names:
                    other = "3D" if dim == 2 else "2D"
                    raise self.error(
                        f"{where}.{dof}: DOF {dof!r} is for {other} packings; the packing is {dim}D: "
                        f"expected DOFs {', '.join(names)}"
                    )
            if s.side is not None:
                self._check_side(s.side, dim, where)
                if side_particles(packing, s.side, self.side_tolerance).size == 0:
                    raise self.error(
                        f"{where}.side: no particle lies on side {s.side!r} (within side_tolerance = "
                        f"{self.side_tolerance} diameters of the box {np.round(packing.extent, 10).tolist()})"
                    )
                out.append(Support(values=s.dofs(), side=s.side))
            else:
                self._check_rows(s.particles, packing.n, where)
                out.append(Support(values=s.dofs(), particles=np.asarray(s.particles, dtype=np.int64)))
        try:
            constraints(packing, out, self.side_tolerance)
        except ParameterError as exc:
            raise self.error(f"support: {exc}") from None
        return out

    def loads(self, packing: Packing | None = None) -> list[PressureLoad | PointLoad]:
        """The loads as :class:`PressureLoad` / :class:`PointLoad` objects, checked against the packing.

        Raises
        ------
        CaseError
            A side or component that the packing's dimension lacks, an
            interval outside the side, an interval with no particle under it,
            particle rows out of range.
        """
        packing = self.packing() if packing is None else packing
        dim = packing.dim
        out: list = []
        for k, ld in enumerate(self.spec.load):
            where = f"load[{k}]"
            if isinstance(ld, PressureSpec):
                self._check_side(ld.side, dim, where)
                if dim == 2 and (ld.from2 is not None or ld.to2 is not None):
                    key = "from2" if ld.from2 is not None else "to2"
                    raise self.error(f"{where}.{key}: a second interval is only for 3D packings; the packing is 2D")
                pl = PressureLoad(side=ld.side, value=ld.value, start=ld.from_, stop=ld.to, start2=ld.from2, stop2=ld.to2)
                self._check_interval(packing, pl, where)
                out.append(pl)
            else:
                names = load_names(dim)
                for comp in ld.components():
                    if comp not in names:
                        other = "3D" if dim == 2 else "2D"
                        raise self.error(
                            f"{where}.{comp}: component {comp!r} is for {other} packings; the packing is {dim}D: "
                            f"expected {', '.join(names)}"
                        )
                self._check_rows(ld.particles, packing.n, where)
                out.append(PointLoad(particles=np.asarray(ld.particles, dtype=np.int64), values=ld.components()))
        return out

    def _check_interval(self, packing: Packing, pl: PressureLoad, where: str) -> None:
        axis, _, tang = side_axis(pl.side, packing.dim)
        ext, d = packing.extent, packing.dim
        ivs = pl.interval(packing)
        keys = (("from", "to"), ("from2", "to2"))
        axes = "xyz"
        for iv, k, (ka, kb) in zip(ivs, tang, keys):
            if iv is None:
                continue
            lo, hi = float(ext[k]), float(ext[d + k])
            a, b = float(iv[0]), float(iv[1])
            tol = max(1e-9 * (hi - lo), 0.01 * float(packing.radii.min()))
            if not b > a:
                raise self.error(f"{where}: expected {ka} < {kb}, found {ka} = {a!r}, {kb} = {b!r}")
            if a < lo - tol or b > hi + tol:
                raise self.error(
                    f"{where}: interval [{a!r}, {b!r}] ({ka}, {kb}) along {axes[k]} is outside side {pl.side!r}, "
                    f"which spans [{lo:.10g}, {hi:.10g}]"
                )
        # some particle must lie under the loaded interval (its projection overlaps it)
        c, r = packing.centres, packing.radii
        under = np.ones(packing.n, dtype=bool)
        for iv, k in zip(ivs, tang):
            if iv is None:
                continue
            under &= (c[:, k] + r > iv[0]) & (c[:, k] - r < iv[1])
        if not under.any():
            span = " x ".join(f"[{iv[0]:.10g}, {iv[1]:.10g}]" for iv in ivs if iv is not None)
            raise self.error(f"{where}: no particle lies under the loaded interval {span} of side {pl.side!r}")

    def validate(self, packing: Packing | None = None) -> None:
        """Run every check that needs the packing (springs, supports, loads, mfem sizes).

        Raises
        ------
        CaseError
        """
        packing = self.packing() if packing is None else packing
        self.springs(packing)
        self.supports(packing)
        self.loads(packing)
        el = self.spec.mfem.elements
        if el is not None and len(el) != packing.dim:
            raise self.error(
                f"mfem.elements: expected {packing.dim} positive integers for a {packing.dim}D packing, found {len(el)}"
            )


# ========================================================== reading a case
_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_AT_END = re.compile(r"\s*\(at end of document\)\s*$")


def _parse_toml(path, text: str) -> dict:
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # tomllib.TOMLDecodeError and anything else tomllib rejects
        msg = str(exc)
        line = column = None
        m = _POSITION.search(msg)
        if m:
            line, column = int(m.group(1)), int(m.group(2))
            msg = msg[: m.start()]
        elif _AT_END.search(msg):
            line = text.count("\n") + 1
            msg = _AT_END.sub("", msg) + " at the end of the file"
        raise CaseError(path, f"TOML syntax error: {msg}", line, column) from None
    except RecursionError:
        raise CaseError(path, "TOML syntax error: nesting too deep") from None


def _semantic_checks(path, spec: CaseSpec) -> None:
    """Checks that need no packing, beyond what the pydantic schema says."""
    known_sides = list(SIDES)
    if spec.packing.box is not None:
        b = spec.packing.box
        if len(b) not in (4, 6):
            raise CaseError(path, f"packing.box: expected 4 numbers (x0, y0, x1, y1) or 6 (x0, y0, z0, x1, y1, z1), found {len(b)}")
        d = len(b) // 2
        if not all(b[d + k] > b[k] for k in range(d)):
            raise CaseError(path, f"packing.box: the upper corner {b[d:]} must exceed the lower corner {b[:d]}")

    def side_ok(side, where):
        if side not in SIDES:
            close = difflib.get_close_matches(side, known_sides, n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise CaseError(path, f"{where}.side: unknown side {side!r}; expected one of {', '.join(known_sides)}{hint}")

    def values_ok(values: dict, n: int | None, where: str):
        for key, v in values.items():
            if isinstance(v, list):
                if n is None:
                    raise CaseError(path, f"{where}.{key}: a list of values needs 'particles'; with 'side' give one value")
                if len(v) != n:
                    raise CaseError(path, f"{where}.{key}: expected one value or {n} (one per particle), found {len(v)} value(s)")

    def rows_ok(rows, where):
        if not rows:
            raise CaseError(path, f"{where}.particles: expected at least one particle row, found an empty array")
        seen = set()
        for r in rows:
            if r in seen:
                raise CaseError(path, f"{where}.particles: particle row {r} is listed twice")
            seen.add(r)

    for k, s in enumerate(spec.support):
        where = f"support[{k}]"
        if (s.side is None) == (s.particles is None):
            found = "both" if s.side is not None else "neither"
            raise CaseError(path, f"{where}: expected exactly one of 'side' or 'particles', found {found}")
        if not s.dofs():
            raise CaseError(path, f"{where}: expected at least one prescribed DOF (ux uy rot in 2D; ux uy uz rx ry rz in 3D), found none")
        if s.side is not None:
            side_ok(s.side, where)
        else:
            rows_ok(s.particles, where)
        values_ok(s.dofs(), None if s.particles is None else len(s.particles), where)
    for k, ld in enumerate(spec.load):
        where = f"load[{k}]"
        if isinstance(ld, PressureSpec):
            side_ok(ld.side, where)
            for a, b, ka, kb in ((ld.from_, ld.to, "from", "to"), (ld.from2, ld.to2, "from2", "to2")):
                if a is not None and b is not None and not a < b:
                    raise CaseError(path, f"{where}: expected {ka} < {kb}, found {ka} = {a!r}, {kb} = {b!r}")
        else:
            rows_ok(ld.particles, where)
            if not ld.components():
                raise CaseError(path, f"{where}: expected at least one component (fx fy m in 2D; fx fy fz mx my mz in 3D), found none")
            values_ok(ld.components(), len(ld.particles), where)
    methods = spec.solve.methods
    if not methods:
        raise CaseError(path, f"solve.methods: expected at least one method ({', '.join(METHODS)}), found an empty array")
    for k, m in enumerate(methods):
        if m not in METHODS:
            close = difflib.get_close_matches(m, list(METHODS), n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise CaseError(path, f"solve.methods[{k}]: unknown method {m!r}; known methods: {', '.join(METHODS)}{hint}")
        if m in methods[:k]:
            raise CaseError(path, f"solve.methods[{k}]: method {m!r} is listed twice")


def case_from_dict(data: dict, path=None, base=None) -> Case:
    """Validate a parsed case (a dict as from TOML) and resolve its paths.

    Parameters
    ----------
    data : dict
        The case content.
    path : path-like, optional
        The case file, for messages and as the base of relative paths.
    base : path-like, optional
        Folder for relative paths (default: the case file's folder, else the
        current folder).

    Returns
    -------
    Case

    Raises
    ------
    CaseError
    """
    path = None if path is None else Path(path)
    try:
        spec = CaseSpec.model_validate(data)
    except ValidationError as exc:
        raise _validation_error(path, exc) from None
    _semantic_checks(path, spec)
    if base is None:
        base = path.parent if path is not None else Path.cwd()
    base = Path(base).absolute()

    def resolve(name: str | None, key: str, must_exist: bool) -> Path | None:
        if name is None:
            return None
        if not name.strip():
            raise CaseError(path, f"{key}: expected a file name, found an empty string")
        if "\x00" in name:
            raise CaseError(path, f"{key}: expected a file name, found a string with a NUL character")
        try:
            p = Path(name).expanduser()
        except RuntimeError:  # ~user that does not exist
            p = Path(name)
        p = p if p.is_absolute() else base / p
        if must_exist:
            try:
                ok, is_dir = p.is_file(), p.is_dir()
            except (OSError, ValueError) as exc:
                raise CaseError(path, f"{key}: cannot use {name!r} as a file name ({exc})") from None
            if not ok:
                what = "is a folder, expected a file" if is_dir else "file not found"
                raise CaseError(path, f"{key}: {what}: {p}")
        return p

    return Case(
        spec=spec,
        path=None if path is None else path.absolute(),
        base=base,
        packing_file=resolve(spec.packing.file, "packing.file", True),
        contacts_file=resolve(spec.packing.contacts, "packing.contacts", True),
        mesh_file=resolve(spec.mfem.mesh, "mfem.mesh", True),
        output_dir=resolve(spec.output.dir, "output.dir", False),
        source=None if path is None else str(path),
    )


def load_case(path) -> Case:
    """Read and validate a case file.

    Parameters
    ----------
    path : str or path-like
        The TOML case file.  Relative paths inside it refer to its folder.

    Returns
    -------
    Case
        Validated, paths resolved; nothing read or computed yet.

    Raises
    ------
    CaseError
        A missing or unreadable file, a TOML syntax error (with line and
        column), an unknown key (with the nearest valid one), a wrong type,
        a missing required key, a value out of range, an unknown side,
        DOF, component or method, mismatched list lengths, a missing input
        file.  The message names the key path, what was expected and what
        was found.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise CaseError(p, "case file not found") from None
    except IsADirectoryError:
        raise CaseError(p, "is a folder, expected a case file (TOML)") from None
    except OSError as exc:
        raise CaseError(p, f"cannot read the case file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = 1 + raw.count(b"\n", 0, exc.start)
        raise CaseError(p, f"not UTF-8 text (byte 0x{raw[exc.start:exc.start + 1].hex()})", line) from None
    data = _parse_toml(p, text)
    return case_from_dict(data, path=p)


# ================================================================ running
@dataclass
class Settlement:
    """The settlement of one result and how it was taken.

    Attributes
    ----------
    value : float or None
        [length]; None when the case defines none (no force in its loads).
    row : int or None
        The particle it was taken at.
    direction : ndarray, shape (d,), or None
        Unit vector along which the displacement was measured.
    rule : str
        ``"pressure"`` (inward movement of the loaded particle nearest the
        first pressure's start) or ``"force"`` (largest displacement along
        the load among the first force load's particles) or ``"none"``.
    weighted : float or None
        [length] The load-weighted settlement ``sum f.u / sum |f|`` over
        the particles the same load acts on (work-conjugate to it, and
        independent of which particle is picked); None with no force.
    """

    value: float | None
    row: int | None
    direction: np.ndarray | None
    rule: str
    weighted: float | None = None


@dataclass
class CaseResult:
    """What :func:`run_case` computed.

    Attributes
    ----------
    case : Case
    packing : Packing
    contacts : Contacts
    results : dict of str -> DemResult
        One result per method, in the order run.
    settlements : dict of str -> Settlement
    seconds : dict of str -> float
        Wall time of each step (``read``, ``contacts``, each method).
    """

    case: Case
    packing: Packing
    contacts: Contacts
    results: dict = field(default_factory=dict)
    settlements: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)

    def settlement(self, method: str) -> float | None:
        """The settlement of a method's result."""
        return self.settlements[method].value

    def __repr__(self) -> str:
        runs = ", ".join(f"{m}: settlement {_short(self.settlement(m))}" for m in self.results)
        return f"CaseResult({self.packing.n} particles, {self.contacts.n} contacts; {runs})"


def _short(v) -> str:
    return "none" if v is None else f"{v:.6g}"


def settlement(case: Case, packing: Packing, movements: np.ndarray, loads=None, removed=None, loaded=None) -> Settlement:
    """The settlement of a solution (see the module notes for the rule).

    Parameters
    ----------
    case : Case
    packing : Packing
    movements : ndarray, shape (N, 3) or (N, 6)
    loads : list, optional
        :meth:`Case.loads` (default: computed).
    removed : ndarray of bool, shape (N,), optional
        Particles left out of the solution (rattlers): pressures act on the
        envelope of the others, and so is the settlement read.
    loaded : (ndarray of int, ndarray), optional
        The first pressure's rows and forces (:func:`~grainpolar.boundary.pressure_forces`
        with the same ``removed``), when known: methods that remove the same
        particles share them.
    """
    d = packing.dim
    loads = case.loads(packing) if loads is None else loads
    for ld in loads:
        if isinstance(ld, PressureLoad):
            rows, f = pressure_forces(packing, ld, removed) if loaded is None else loaded
            row = ld.settlement_particle(packing, rows)
            axis, sign, _ = side_axis(ld.side, d)
            direction = np.zeros(d)
            direction[axis] = -sign
            weighted = float(np.sum(f * movements[rows, :d]) / np.sum(np.linalg.norm(f, axis=1)))
            return Settlement(float(movements[row, :d] @ direction), int(row), direction, "pressure", weighted)
    for ld in loads:
        if isinstance(ld, PointLoad):
            rows = np.asarray(ld.particles, dtype=np.int64)
            f = np.zeros((rows.size, d))
            names = load_names(d)
            for key, val in ld.values.items():
                k = names.index(key)
                if k < d:
                    f[:, k] += np.broadcast_to(np.asarray(val, dtype=float), rows.shape)
            norm = np.linalg.norm(f, axis=1)
            ok = norm > 0
            if not ok.any():
                return Settlement(None, None, None, "none")
            dirs = f[ok] / norm[ok, None]
            along = np.einsum("kd,kd->k", movements[rows[ok], :d], dirs)
            k = int(np.argmax(np.abs(along)))
            weighted = float(np.sum(f * movements[rows, :d]) / np.sum(norm))
            return Settlement(float(along[k]), int(rows[ok][k]), dirs[k], "force", weighted)
    return Settlement(None, None, None, "none")


def case_steps(case: Case, methods=None) -> list[str]:
    """Labels of the steps :func:`run_case` reports to ``progress``."""
    methods = case.methods if methods is None else list(methods)
    return ["read packing", "contacts"] + [f"solve {m}" for m in methods]


def _dem(case: Case, packing: Packing, contacts: Contacts, progress=None):
    from .dem import solve_dem

    return solve_dem(
        packing,
        contacts,
        case.springs(packing),
        supports=case.supports(packing),
        loads=case.loads(packing),
        side_tolerance=case.side_tolerance,
        solver=case.solver,
        rattlers=case.rattlers,
        rtol=case.rtol,
        progress=progress,
    )


register_method("dem", _dem)


def run_case(case: Case, methods=None, progress=None) -> CaseResult:
    """Solve a case by each of its methods.

    Parameters
    ----------
    case : Case
        From :func:`load_case`.
    methods : sequence of str, optional
        Overrides ``[solve] methods``; each must be in :data:`METHODS`.
    progress : callable, optional
        ``progress(label, index, total)`` is called when each step starts
        (labels from :func:`case_steps`, index 0-based) and once more with
        ``("done", total, total)`` at the end; a method that reports its
        stages (the DEM: boundary, assembly, constraints, solve, post) calls
        it again with the same index and the label ``"solve dem: assembly"``.

    Returns
    -------
    CaseResult

    Raises
    ------
    CaseError
        An unknown method or a case inconsistent with its packing.
    GrainpolarError
        Unreadable inputs (InputFileError), singular systems, ...
    """
    methods = case.methods if methods is None else list(methods)
    if not methods:
        raise case.error(f"no method to run; known methods: {', '.join(METHODS)}")
    for m in methods:
        if m not in METHODS:
            close = difflib.get_close_matches(m, list(METHODS), n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise case.error(f"unknown method {m!r}; known methods: {', '.join(METHODS)}{hint}")
    steps = case_steps(case, methods)
    total = len(steps)
    report = progress if progress is not None else (lambda *a: None)
    seconds = {}

    report(steps[0], 0, total)
    t0 = time.perf_counter()
    packing = case.packing()
    case.validate(packing)
    seconds["read"] = time.perf_counter() - t0

    report(steps[1], 1, total)
    t0 = time.perf_counter()
    contacts = case.contacts(packing)
    seconds["contacts"] = time.perf_counter() - t0

    if any(m.startswith("mfem") for m in methods):  # a missing mesh is a case error: say so before solving
        from .mfem.methods import case_mesh

        case._cache[("mfem-mesh",)] = case_mesh(case, packing)
    out = CaseResult(case=case, packing=packing, contacts=contacts, seconds=seconds)
    loads = case.loads(packing)
    first_pressure = next((ld for ld in loads if isinstance(ld, PressureLoad)), None)
    loaded = {}  # the first pressure's particles, by the set of removed particles (one envelope each)
    for k, m in enumerate(methods):
        report(steps[2 + k], 2 + k, total)
        t0 = time.perf_counter()
        # a method taking ``progress`` reports its stages (assembly, solve, ...) under the same step index
        stages = {}
        if progress is not None and "progress" in inspect.signature(METHODS[m]).parameters:
            stages["progress"] = (lambda label, k=k: report(f"{steps[2 + k]}: {label}", 2 + k, total))
        res = METHODS[m](case, packing, contacts, **stages)
        seconds[m] = time.perf_counter() - t0
        out.results[m] = res
        key = np.packbits(np.asarray(res.removed, dtype=bool)).tobytes()
        if first_pressure is not None and key not in loaded:
            loaded[key] = pressure_forces(packing, first_pressure, res.removed)
        out.settlements[m] = settlement(case, packing, res.movements, loads, res.removed, loaded.get(key))
        res.settlement = out.settlements[m]
    report("done", total, total)
    return out


from .mfem import methods as _mfem_methods  # noqa: E402,F401  registers "mfem" and "mfem-no-rotation"
