"""Running a case: each method of ``[solve] methods``, the settlement rule, :class:`CaseResult`."""

from __future__ import annotations

import difflib
import inspect
import time
from dataclasses import dataclass, field

import numpy as np

from .. import _numba_preload, forked
from ..boundary import PointLoad, PressureLoad, load_names, pressure_forces, side_axis
from ..contacts import Contacts
from ..packing import Packing
from .case import STEPPING_METHODS, Case, nonlinear_method_message
from .registry import METHODS, register_method

__all__ = ["Settlement", "CaseResult", "settlement", "stepped_settlement", "case_steps", "run_case"]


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
        the load among the first force load's particles) or ``"footing"``
        (a nonlinear case's footing settlement) or ``"none"``.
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
    report_inputs : dict or None
        What the report needs that the solution does not change
        (:func:`grainpolar.report.data.report_inputs`: the assembly tensor,
        whether the centres give the contacts' geometry), when
        :func:`run_case` was asked for it; else None.
    figure_workers : grainpolar.report.early.EarlyFigures or None
        The report's figure workers, forked when the solve began
        (``report_inputs=True``, a linear case); :func:`~grainpolar.results.write_results`
        hands them the report data, or closes them.
    """

    case: Case
    packing: Packing
    contacts: Contacts
    results: dict = field(default_factory=dict)
    settlements: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    report_inputs: dict | None = None
    figure_workers: object = field(default=None, repr=False, compare=False)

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


def stepped_settlement(case: Case, packing: Packing, res) -> Settlement:
    """The settlement of a stepped result (:class:`~grainpolar.cases.steps.SteppedResult`).

    With a footing in some stage: the footing's settlement at the last
    converged step (the ``settlement`` column; rule ``"footing"``).  Else the
    rule of :func:`settlement` on the loads of every stage.
    """
    from .steps import footing_stages, stage_pressure_loads

    T = res.steps.table
    if footing_stages(case):
        value = float(T.rows[-1]["settlement"]) if len(T) else 0.0
        return Settlement(value, None, None, "footing", value)
    loads = stage_pressure_loads(case.stages(packing))
    return settlement(case, packing, res.movements, loads, res.removed)


def _dem(case: Case, packing: Packing, contacts: Contacts, progress=None):
    if case.nonlinear:
        from .steps import solve_case_steps

        return solve_case_steps(case, packing, contacts, progress=progress)
    from ..dem import solve_dem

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


def _report_inputs(case: Case, packing, contacts) -> dict:
    from ..report.data import report_inputs

    # the first pressure's side: the one the report's settlement figures draw (report.figures.load_geometry)
    first = next((ld for ld in case.loads(packing) if isinstance(ld, PressureLoad)), None)
    # the case's contacts come from contacts_from_pairs (detected, listed or watched): their geometry is the centres'
    return report_inputs(packing, contacts, case.springs(packing), () if first is None else (first.side,),
                         tensor_contacts=case.packing_contacts(packing), from_centres=True)


def run_case(case: Case, methods=None, progress=None, report_inputs: bool = False) -> CaseResult:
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
    report_inputs : bool
        Also compute what the report needs that the solution does not change
        (``CaseResult.report_inputs``: the assembly tensor, ...), in a forked
        process while the methods solve: the solves keep one core busy, this
        takes the other (at 1e6 disks 0.9-1.2 s that the report would
        otherwise add after the solve).  In a linear case the report's
        figure workers are forked then too (``CaseResult.figure_workers``,
        :mod:`grainpolar.report.early`): pass the result to
        :func:`~grainpolar.results.write_results` with ``report=True``, which
        closes them.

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
        if case.nonlinear and m not in STEPPING_METHODS:
            raise case.error(nonlinear_method_message(m))
    steps = case_steps(case, methods)
    total = len(steps)
    report = progress if progress is not None else (lambda *a: None)
    seconds = {}

    report(steps[0], 0, total)
    t0 = time.perf_counter()
    _preload_kernels(case)
    packing = case.packing()
    case.validate(packing)
    seconds["read"] = time.perf_counter() - t0

    report(steps[1], 1, total)
    t0 = time.perf_counter()
    contacts = case.contacts(packing)
    seconds["contacts"] = time.perf_counter() - t0

    if any(m.startswith("mfem") for m in methods):  # a missing mesh is a case error: say so before solving
        from ..mfem.methods import case_mesh

        case._cache[("mfem-mesh",)] = case_mesh(case, packing)
    out = CaseResult(case=case, packing=packing, contacts=contacts, seconds=seconds)
    # at this process's priority, unlike the figure workers: niced, its tensor came after the solve and the report
    # waited for it (2D 1e6 disks, 5 triples: the report's share 23.7 % against 18.8 %)
    pending = forked.start(_report_inputs, case, packing, contacts) if report_inputs else None
    if report_inputs and not case.nonlinear:  # a stepped case's report has its own figures, made after the solve
        from ..report import early

        out.figure_workers = early.start(packing, contacts)
    try:
        _solve_methods(case, packing, contacts, methods, out, steps, report, progress)
        if pending is not None:
            out.report_inputs = pending.result()
            pending = None
    except BaseException:
        if out.figure_workers is not None:  # no report to draw
            out.figure_workers.close()
            out.figure_workers = None
        raise
    finally:
        if pending is not None:  # a method failed: the report's inputs are not wanted
            pending.cancel()
    report("done", total, total)
    return out


def _preload_kernels(case: Case) -> None:
    """Import numba on a thread while a large packing is read (:mod:`grainpolar._numba_preload`)."""
    try:
        large = case.packing_file.stat().st_size >= _numba_preload.PRELOAD_BYTES
    except OSError:  # the read names the file
        return
    if large:
        _numba_preload.start()


def _solve_methods(case, packing, contacts, methods, out, steps, report, progress) -> None:
    """Each method's result and settlement into ``out`` (:func:`run_case`)."""
    total = len(steps)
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
        out.seconds[m] = time.perf_counter() - t0
        out.results[m] = res
        if getattr(res, "network", None) is not None:  # a grown network (the updated geometry, a DEM-only case)
            out.contacts = res.network
        key = np.packbits(np.asarray(res.removed, dtype=bool)).tobytes()
        if first_pressure is not None and key not in loaded:
            loaded[key] = pressure_forces(packing, first_pressure, res.removed)
        if getattr(res, "steps", None) is not None:  # a stepped (nonlinear) result
            out.settlements[m] = stepped_settlement(case, packing, res)
        else:
            out.settlements[m] = settlement(case, packing, res.movements, loads, res.removed, loaded.get(key))
        res.settlement = out.settlements[m]


from ..mfem import methods as _mfem_methods  # noqa: E402,F401  registers "mfem" and "mfem-no-rotation"
