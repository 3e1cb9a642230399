"""The :class:`Case` object: a validated case file, its paths resolved, and the checks that need the packing.

:func:`load_case` reads and validates a file (:mod:`grainpolar.cases.schema`),
:func:`case_from_dict` a parsed dict; :class:`Case` turns the tables into the
library's objects (packing, contacts, springs, supports, loads) when asked.
"""

from __future__ import annotations

import difflib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..boundary import SIDES, PointLoad, PressureLoad, Support, constraints, dof_names, load_names, side_axis, side_particles
from ..contacts import Contacts, contacts_from_pairs, detect_contacts
from ..errors import CaseError, InputFileError, ParameterError
from ..packing import Packing
from ..springs import Springs
from ..stepping import GravityLoad, RigidFooting, Stage
from .registry import METHODS
from .schema import CaseSpec, CaseWarning, FootingSpec, GravitySpec, PressureSpec, _parse_toml, _validation_error

__all__ = ["Case", "case_from_dict", "load_case"]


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
        from ..io import read_packing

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
        """The contacts: the explicit list of ``packing.contacts``, else detected; with ``[contact] reach``
        also the watched pairs (:meth:`watched` says which), sorted by pair with them.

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
            from ..io import read_contact_list

            i, j = read_contact_list(self.contacts_file, packing.n)
            try:
                c = contacts_from_pairs(packing, i, j)
            except ParameterError as exc:
                raise InputFileError(self.contacts_file, str(exc)) from None
        else:
            c = detect_contacts(packing, self.spec.packing.contact_tolerance)
        watched = None
        if self.reach > 0:  # the pairs that become contacts when their gap closes, joined to the contacts (sorted by pair)
            from ..laws.gaps import with_watched_pairs

            self.contact_law(packing)  # its error (a reach with tension) before the pairs are searched
            c, watched = with_watched_pairs(packing, c, self.reach)
        self._cache[key] = c
        self._cache[("watched", id(packing))] = watched
        return c

    @property
    def reach(self) -> float:
        """``[contact] reach`` (0 without the table)."""
        return self.spec.contact.reach if self.spec.contact is not None else 0.0

    def watched(self, packing: Packing | None = None):
        """The contacts of :meth:`contacts` that are watched pairs (``[contact] reach``): bool (C,), or None."""
        if self.reach == 0:  # none, and no contact search for them (an MPI run's root has its own contacts)
            return None
        packing = self.packing() if packing is None else packing
        self.contacts(packing)
        return self._cache[("watched", id(packing))]

    def packing_contacts(self, packing: Packing | None = None) -> Contacts:
        """The packing's own contacts: :meth:`contacts` without the watched pairs."""
        c = self.contacts(packing)
        w = self.watched(packing)
        return c if w is None else c.subset(~w)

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
        return self._supports_of(self.spec.support, "support", self.packing() if packing is None else packing)

    def _supports_of(self, specs, prefix: str, packing: Packing) -> list[Support]:
        """``[[support]]`` tables (or a stage's) as Support objects; ``prefix`` names them in messages."""
        dim, names = packing.dim, dof_names(packing.dim)
        out = []
        for k, s in enumerate(specs):
            where = f"{prefix}[{k}]"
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
            raise self.error(f"{prefix}: {exc}") from None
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
        return self._loads_of(self.spec.load, "load", self.packing() if packing is None else packing)

    def _loads_of(self, specs, prefix: str, packing: Packing) -> list:
        """``[[load]]`` tables (or a stage's, gravity included) as load objects, checked against the packing."""
        dim = packing.dim
        out: list = []
        for k, ld in enumerate(specs):
            where = f"{prefix}[{k}]"
            if isinstance(ld, GravitySpec):
                axis = "xyz".index(ld.axis)
                if axis >= dim:
                    raise self.error(f"{where}.axis: axis {ld.axis!r} needs a 3D packing; the packing is {dim}D: "
                                     "expected 'x' or 'y'")
                out.append(GravityLoad(density=ld.density, g=ld.g, axis=axis))
            elif isinstance(ld, PressureSpec):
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

    # ------------------------------------------------------ nonlinear case
    @property
    def nonlinear(self) -> bool:
        """True with a ``[contact]`` table or ``[[stage]]`` s: ``"dem"`` runs :func:`grainpolar.stepping.solve_steps`."""
        return self.spec.nonlinear

    @property
    def stepping_rtol(self) -> float:
        """``[solve] rtol`` when given, else 1e-8 (the equilibrium tolerance of each step)."""
        return self.spec.solve.rtol if "rtol" in self.spec.solve.model_fields_set else 1e-8

    def contact_law(self, packing: Packing | None = None):
        """The :class:`~grainpolar.laws.ContactLaw` of ``[contact]`` (the linear law without the table).

        Raises
        ------
        CaseError
            ``twisting`` for a 2D packing, or a law the springs do not allow.
        """
        from ..laws import ContactLaw

        packing = self.packing() if packing is None else packing
        c = self.spec.contact
        springs = self.springs(packing)
        if c is None:
            return ContactLaw(springs)
        if packing.dim == 2 and c.twisting is not None:
            raise self.error("contact.twisting: only for 3D packings; the packing is 2D (its rolling moment is 'rolling')")
        hertz = self._hertz(c)
        try:
            law = ContactLaw(springs, friction=c.friction, tension=c.tension, rolling=c.rolling, twisting=c.twisting,
                             hertz=hertz, reach=c.reach)
        except ParameterError as exc:
            raise self.error(f"contact: {exc}") from None
        return law

    def _hertz(self, c):
        """The :class:`~grainpolar.laws.HertzMindlin` of ``[contact] model = "hertz-mindlin"`` (None for "linear")."""
        from ..laws import HertzMindlin

        if c.model != "hertz-mindlin":
            for key in ("young", "poisson"):
                if getattr(c, key) is not None:
                    raise self.error(f"contact.{key}: only with model = \"hertz-mindlin\" (the linear model's "
                                     "springs are [springs] kn, ks)")
            return None
        for key, what in (("young", "Young's modulus of the particles, a number > 0"),
                          ("poisson", "Poisson's ratio, a number in (-1, 0.5]")):
            if getattr(c, key) is None:
                raise self.error(f"contact.{key}: model \"hertz-mindlin\" needs {key} ({what}), found nothing")
        if c.tension:
            raise self.error("contact.tension: a \"hertz-mindlin\" contact carries no tension (its force is zero "
                             "at zero overlap); leave tension out or set it to false")
        return HertzMindlin(c.young, c.poisson)

    def _footing(self, f: FootingSpec, where: str, packing: Packing) -> RigidFooting:
        dim = packing.dim
        self._check_side(f.side, dim, where)
        if dim == 2 and (f.from2 is not None or f.to2 is not None):
            key = "from2" if f.from2 is not None else "to2"
            raise self.error(f"{where}.{key}: a second interval is only for 3D packings; the packing is 2D")
        if f.particles is not None:
            self._check_rows(f.particles, packing.n, where)
        else:
            self._check_interval(packing, PressureLoad(f.side, 1.0, f.from_, f.to, f.from2, f.to2), where)
        footing = RigidFooting(settlement=f.settlement, side=f.side, start=f.from_, stop=f.to, start2=f.from2,
                               stop2=f.to2, rough=f.rough,
                               particles=None if f.particles is None else np.asarray(f.particles, dtype=np.int64))
        try:
            footing.rows(packing)
        except ParameterError as exc:
            raise self.error(f"{where}: {exc}") from None
        return footing

    def stages(self, packing: Packing | None = None) -> list:
        """The loading path as :class:`~grainpolar.stepping.Stage` s, checked against the packing.

        Without ``[[stage]]`` tables, one stage of ``[solve] steps`` steps
        with the case's loads and supports.  A stage naming no
        ``[[stage.support]]`` holds the case's ``[[support]]``.

        Raises
        ------
        CaseError
            As :meth:`supports` and :meth:`loads`, with the key path
            ``stage[k].load[j]``, ``stage[k].footing``.
        """
        packing = self.packing() if packing is None else packing
        key = ("stages", id(packing))
        if key not in self._cache:
            self._cache[key] = self._stages(packing)
        return self._cache[key]

    def _stages(self, packing: Packing) -> list:
        if not self.spec.stage:
            return [Stage(self.spec.solve.steps, loads=self.loads(packing), supports=self.supports(packing),
                          name="loads")]
        default = None
        out = []
        for k, st in enumerate(self.spec.stage):
            where = f"stage[{k}]"
            if st.support is None:
                default = self.supports(packing) if default is None else default
                sup = default
            else:
                sup = self._supports_of(st.support, f"{where}.support", packing)
            loads = self._loads_of(st.load, f"{where}.load", packing)
            footing = None if st.footing is None else self._footing(st.footing, f"{where}.footing", packing)
            out.append(Stage(st.steps, loads=loads, supports=sup, footing=footing, factor=st.factor,
                             max_cuts=st.max_cuts, name=st.name or f"stage {k}",
                             law="linear" if st.law == "linear" else None, release=st.release))
        return out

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
        if self.nonlinear:
            self.contact_law(packing)
            self.stages(packing)
        el = self.spec.mfem.elements
        if el is not None and len(el) != packing.dim:
            raise self.error(
                f"mfem.elements: expected {packing.dim} positive integers for a {packing.dim}D packing, found {len(el)}"
            )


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

    def supports_ok(specs, prefix):
        for k, s in enumerate(specs):
            support_ok(s, f"{prefix}[{k}]")

    def loads_ok(specs, prefix):
        for k, ld in enumerate(specs):
            load_ok(ld, f"{prefix}[{k}]")

    def support_ok(s, where):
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

    def load_ok(ld, where):
        if isinstance(ld, GravitySpec):
            return
        if isinstance(ld, (PressureSpec, FootingSpec)):
            side_ok(ld.side, where)
            for a, b, ka, kb in ((ld.from_, ld.to, "from", "to"), (ld.from2, ld.to2, "from2", "to2")):
                if a is not None and b is not None and not a < b:
                    raise CaseError(path, f"{where}: expected {ka} < {kb}, found {ka} = {a!r}, {kb} = {b!r}")
        else:
            rows_ok(ld.particles, where)
            if not ld.components():
                raise CaseError(path, f"{where}: expected at least one component (fx fy m in 2D; fx fy fz mx my mz in 3D), found none")
            values_ok(ld.components(), len(ld.particles), where)

    supports_ok(spec.support, "support")
    loads_ok(spec.load, "load")
    if spec.stage and spec.load:
        raise CaseError(path, f"load: a case with [[stage]] tables takes its loads inside the stages ([[stage.load]]); "
                              f"found {len(spec.load)} top-level [[load]] table(s)")
    stepping_keys = [("solve", k) for k in ("steps", "max_iter", "iteration", "newton", "mechanisms", "max_detached",
                                            "geometry", "stabilize") if k in spec.solve.model_fields_set]
    stepping_keys += [("output", k) for k in ("steps", "every") if k in spec.output.model_fields_set]
    if not spec.nonlinear and stepping_keys:
        table, key = stepping_keys[0]
        raise CaseError(path, f"{table}.{key}: only for a nonlinear case (one with [contact] or [[stage]] tables), "
                              "solved in steps; this case is linear")
    others = ", ".join(repr(m) for m in spec.solve.methods if m != "dem")
    for key, asked, what, why in (
            ("geometry", spec.solve.geometry == "updated", "'updated'", "whose nodal kinematics stay on the packing's geometry"),
            ("stabilize", spec.solve.stabilize > 0, "the viscous stabilization", "whose steps are solved to static equilibrium")):
        if asked and others:  # the DEM's options alone
            raise CaseError(path, f"solve.{key}: {what} is for the DEM only (method 'dem'); methods also lists {others}, {why}")
    if spec.solve.stabilize > 0 and spec.solve.iteration != "merit":
        raise CaseError(path, f"solve.stabilize: the viscous stabilization needs iteration = \"merit\", found "
                              f"{spec.solve.iteration!r}")
    if spec.stage and "steps" in spec.solve.model_fields_set:
        raise CaseError(path, "solve.steps: a case with [[stage]] tables takes the steps of each stage "
                              "([[stage]] steps); [solve] steps is for a case without stages")
    for k, st in enumerate(spec.stage):
        where = f"stage[{k}]"
        if st.support is not None:
            supports_ok(st.support, f"{where}.support")
        loads_ok(st.load, f"{where}.load")
        if st.footing is not None:
            f = st.footing
            if f.particles is not None:
                rows_ok(f.particles, f"{where}.footing")
            load_ok(f, f"{where}.footing")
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
        if spec.nonlinear and m not in STEPPING_METHODS:
            raise CaseError(path, f"solve.methods[{k}]: {nonlinear_method_message(m)}")


#: Methods that solve a case with contact laws or stages (the stepping DEM and MFEM on the same path).
STEPPING_METHODS = ("dem", "mfem", "mfem-no-rotation")


def nonlinear_method_message(method: str) -> str:
    """Why ``method`` cannot solve a case with contact laws or stages."""
    return (f"{method!r} cannot solve a case with [contact] or [[stage]] (contact laws, load steps); use 'dem', "
            "'mfem' or 'mfem-no-rotation'")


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

