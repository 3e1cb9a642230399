"""The case-file schema: pydantic models of every table, TOML parsing and the one-line error messages.

Nothing here reads a packing or solves: :mod:`grainpolar.cases.case` builds a
:class:`~grainpolar.cases.case.Case` from a validated :class:`CaseSpec`, and
:mod:`grainpolar.cases.run` runs it.  A validation error becomes a
:class:`~grainpolar.errors.CaseError` naming the key path (``support[1].uy``;
arrays of tables counted from 0), what was expected and what was found
(:func:`validation_error`).
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, PlainValidator, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from ..errors import CaseError

__all__ = [
    "CaseWarning", "KNOWN_SOLVERS", "CaseSpec", "PackingSpec", "SpringsSpec", "SupportSpec", "PressureSpec",
    "ForceSpec", "SolveSpec", "MfemSpec", "OutputSpec", "ContactSpec", "GravitySpec", "FootingSpec", "StageSpec",
    "parse_toml", "validation_error",
]


class CaseWarning(UserWarning):
    """A case that is valid but probably not what was meant (e.g. zero springs)."""


KNOWN_SOLVERS = ("auto", "cholmod", "amg", "superlu", "pardiso", "petsc")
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
    solver: Literal["auto", "cholmod", "amg", "superlu", "pardiso", "petsc"] = "auto"
    rtol: Annotated[float, Field(allow_inf_nan=False, gt=0.0)] = 1e-8  # solvers.DEFAULT_RTOL (no scipy here)
    # stepping (a nonlinear case): steps of the one stage made of [[load]] when there is no [[stage]],
    # linear solves a step may take before it is cut, the iteration scheme (and its Newton variant), and
    # what to do with particles that have no static equilibrium (see grainpolar.stepping.solve_steps)
    steps: Annotated[int, Field(ge=1)] = 10
    max_iter: Annotated[int, Field(ge=1)] = 80  # stepping.DEFAULT_MAX_ITER (tested equal)
    iteration: Literal["merit", "newton"] = "merit"
    newton: Literal["full", "modified"] = "full"
    mechanisms: Literal["detach", "stop"] = "detach"
    # the fraction of the particles that may be detached before it is the packing failing (a limit point)
    max_detached: Annotated[float, Field(ge=0.0, le=1.0)] = 0.01
    # "updated": the DEM's contacts rebuilt at the moved packing after each step (large movements)
    geometry: Literal["small", "updated"] = "small"
    # viscous stabilization of the DEM's steps (grainpolar.stepping.solve_steps(stabilize=...)); 0: static equilibrium
    stabilize: Annotated[float, Field(allow_inf_nan=False, ge=0.0)] = 0.0


class MfemSpec(_Model):
    """The ``[mfem]`` table (validated now, used by the MFEM)."""

    elements: list[Annotated[int, Field(gt=0)]] | None = None
    order: Literal[1, 2, 3] = 2
    mesh: str | None = None
    kinematics: Literal["affine", "interpolated"] = "affine"
    supports: Literal["nodes", "particles"] = "nodes"
    # "top": the structured mesh stretched to the packing's upper envelope (a deposit's free surface, 2D)
    fit: Literal["box", "top"] = "box"

    @field_validator("elements")
    @classmethod
    def _two_or_three(cls, v):
        if v is not None and len(v) not in (2, 3):
            raise PydanticCustomError("elements_length", "expected 2 (2D) or 3 (3D) positive integers, found {n}", {"n": len(v)})
        return v


class OutputSpec(_Model):
    """The ``[output]`` table."""

    dir: str = "results"
    # the per-particle/per-contact tables: "auto" is Parquet above 100 000 particles (grainpolar.io.table)
    format: Literal["auto", "csv", "parquet"] = "auto"
    # a nonlinear case: particle fields of these steps (the ``step`` column, from 1), or of every k-th step
    steps: list[Annotated[int, Field(ge=1)]] | None = None
    every: Annotated[int, Field(ge=1)] | None = None


class ContactSpec(_Model):
    """The ``[contact]`` table: the contact law (:class:`grainpolar.laws.ContactLaw`); each option off by default."""

    friction: Annotated[float, Field(ge=0.0)] = math.inf  # Coulomb mu; inf: no sliding
    tension: bool = True  # false: contacts open and carry nothing in tension
    rolling: Annotated[float, Field(ge=0.0)] | None = None  # eta: |m_r| <= eta r* f_n
    twisting: Annotated[float, Field(ge=0.0)] | None = None  # eta_t (3D)
    # pairs within (1 + reach)(r_i + r_j) that are not contacts become contacts when their gap closes (0: none)
    reach: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0
    # normal and tangential stiffness: "linear" ([springs] kn, ks) or "hertz-mindlin" (young, poisson; no tension)
    model: Literal["linear", "hertz-mindlin"] = "linear"
    young: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None  # Young's modulus E of the particles
    poisson: Annotated[float, Field(gt=-1.0, le=0.5)] | None = None  # Poisson's ratio nu

    @model_validator(mode="before")
    @classmethod
    def _hertz_never_pulls(cls, data):
        """A Hertz-Mindlin contact opens at zero overlap: ``tension`` defaults to false with it."""
        if isinstance(data, dict) and data.get("model") == "hertz-mindlin" and "tension" not in data:
            data = {**data, "tension": False}
        return data


class GravitySpec(_Model):
    """A ``[[stage.load]]`` table with ``kind = "gravity"``: the weight of every particle."""

    kind: Literal["gravity"]
    density: NonNegative
    g: NonNegative = 9.81
    axis: Literal["x", "y", "z"] = "y"


StageLoadSpec = Annotated[PressureSpec | ForceSpec | GravitySpec, Field(discriminator="kind")]


class FootingSpec(_Model):
    """The ``[stage.footing]`` table: a rigid footing pushed in by a settlement (displacement control)."""

    settlement: Finite
    side: str = "top"
    from_: Finite | None = Field(None, alias="from")
    to: Finite | None = None
    from2: Finite | None = None
    to2: Finite | None = None
    rough: bool = True
    particles: list[Row] | None = None


class StageSpec(_Model):
    """One ``[[stage]]`` table (:class:`grainpolar.stepping.Stage`)."""

    name: str | None = None
    steps: Annotated[int, Field(ge=1)] = 10
    factor: Finite = 1.0
    max_cuts: Annotated[int, Field(ge=0)] = 6
    law: Literal["contact", "linear"] = "contact"
    release: Annotated[int, Field(ge=1)] = 4
    load: list[StageLoadSpec] = []
    support: list[SupportSpec] | None = None  # None: the case's [[support]]
    footing: FootingSpec | None = None


class CaseSpec(_Model):
    """The whole case file."""

    title: str | None = None
    packing: PackingSpec
    springs: SpringsSpec
    support: list[SupportSpec] = []
    load: list[LoadSpec] = []
    contact: ContactSpec | None = None
    stage: list[StageSpec] = []
    solve: SolveSpec = SolveSpec()
    mfem: MfemSpec = MfemSpec()
    output: OutputSpec = OutputSpec()

    @property
    def nonlinear(self) -> bool:
        """A ``[contact]`` table or ``[[stage]]`` s: solved step by step (:func:`grainpolar.stepping.solve_steps`)."""
        return self.contact is not None or bool(self.stage)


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
    ("contact",): ContactSpec,
    ("stage",): StageSpec,
    ("stage", "load", "pressure"): PressureSpec,
    ("stage", "load", "force"): ForceSpec,
    ("stage", "load", "gravity"): GravitySpec,
    ("stage", "support"): SupportSpec,
    ("stage", "footing"): FootingSpec,
}

_TAGS = ("pressure", "force", "gravity")


def _load_kinds(section: tuple) -> list[str]:
    """The ``kind`` s a load table of this section may have."""
    return list(_TAGS) if section[:1] == ("stage",) else ["pressure", "force"]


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
        if part == "load" and k + 2 < len(loc) and isinstance(loc[k + 1], int) and loc[k + 2] in _TAGS:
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
        if parent_sec[-1:] == ("support",):
            what = " (not a DOF: ux uy rot in 2D, ux uy uz rx ry rz in 3D)"
        elif parent_sec[-2:] == ("load", "force"):
            what = " (not a load component: fx fy m in 2D, fx fy fz mx my mz in 3D)"
        return f"unknown key {key!r} {where}{what}{hint} (valid keys: {', '.join(valid)})"
    path = _path_text(loc)
    if typ == "missing":
        what = "table" if section in _SECTIONS else "key"
        return f"{path}: missing required {what}; expected {_expected_for(section)}, found nothing"
    if typ in ("union_tag_not_found", "union_tag_invalid"):
        kinds = _load_kinds(section)
        expected = " or ".join(", ".join(repr(k) for k in kinds).rsplit(", ", 1))
        if typ == "union_tag_not_found":
            return f"{path}: missing required key 'kind'; expected {expected}"
        tag = ctx.get("tag")
        if tag == "gravity":
            return f"{path}.kind: a 'gravity' load goes in a stage ([[stage.load]]); a [[load]] is {expected}"
        close = difflib.get_close_matches(str(tag), kinds, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"{path}.kind: expected {expected}, found {_describe(tag)}{hint}"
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
        name = ".".join(p for p in section if p not in _TAGS)
        return f"a table [{name}] with keys {', '.join(_keys(model))}"
    if section[:1] == ("stage",) and section[1:2] == ("load",):
        section = section[1:]  # a stage's loads: as [[load]]
    return {
        ("stage", "footing", "settlement"): "the footing's settlement into the packing over the stage (a number)",
        ("load", "gravity", "density"): "the density of the particles (a number >= 0)",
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



parse_toml = _parse_toml
validation_error = _validation_error
