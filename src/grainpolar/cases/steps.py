"""The ``"dem"`` method of a nonlinear case: contact laws and load stages through :func:`grainpolar.stepping.solve_steps`.

A case with a ``[contact]`` table or ``[[stage]]`` s is solved step by step
(:meth:`grainpolar.cases.case.Case.stages`, :meth:`~grainpolar.cases.case.Case.contact_law`).
The result is a :class:`SteppedResult`: the final state as the
:class:`~grainpolar.dem.DemResult` fields that every writer and report figure
reads (movements, contact forces, particle stresses, out-of-balance forces),
plus the path (``steps``: the :class:`~grainpolar.stepping.SteppingResult`)
and the contact states of the full contact list.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..boundary import load_vector
from ..contacts import Contacts
from ..dem import DemResult, out_of_balance
from ..kinematics import dofs_per_particle, relative_movements
from ..micropolar import particle_stresses
from ..packing import Packing
from ..stepping import GravityLoad, gravity_vector, solve_steps

__all__ = ["SteppedResult", "solve_case_steps", "contact_state_names", "CONTACT_STATES", "footing_stages",
           "stage_pressure_loads", "OverlapWarning"]

#: Contact states of the state map and of ``<method>_contacts.csv``'s ``state`` column, by code
#: ("apart": a watched pair, ``[contact] reach``, whose gap has not closed: not a contact, not drawn).
CONTACT_STATES = ("stick", "slip", "open", "rolling", "apart")


@dataclass(repr=False)
class SteppedResult(DemResult):
    """The last converged state of a stepped solution (a :class:`~grainpolar.dem.DemResult`) and its path.

    Attributes
    ----------
    steps : grainpolar.stepping.SteppingResult
        The table of steps, limit point, stop reason, contact states (of the kept contacts).
    open, sliding, rolling, twisting : ndarray of bool, shape (C,)
        Contact flags over the case's full contact list (False for contacts of removed particles).
    local_forces : ndarray, shape (C, m)
        Contact forces and moments in the contact frame (``f_n`` first, tension positive).
    stage_names : list of str
    footing_stages : list of int
        Indices of the stages that push a footing (their rows make the load-settlement curve and its peak).
    kept_steps : dict of int -> ndarray (N, ndof)
        Movements at the steps ``[output] steps`` / ``every`` ask for (the ``step`` column, from 1).
    watched : ndarray of bool, shape (C,), or None
        The case's contacts that are watched pairs (``[contact] reach``), None without a reach.
    network : Contacts or None
        The contacts the run ended with, when the updated geometry's network grew
        (:mod:`grainpolar.stepping.network`): the case's and the pairs that came within reach, sorted by pair;
        the per-contact arrays (``forces``, the flags, ``watched``) are over it.  None: the case's contacts.
    peak_step : int or None
        The step (``step`` column) at the peak of the load-settlement curve.
    peak_codes : ndarray of int8, shape (C,), or None
        The contacts' states at that step, codes of :data:`CONTACT_STATES` (as :attr:`state_codes`).
    """

    steps: object = None
    open: np.ndarray | None = None
    sliding: np.ndarray | None = None
    rolling: np.ndarray | None = None
    twisting: np.ndarray | None = None
    local_forces: np.ndarray | None = None
    stage_names: list = field(default_factory=list)
    footing_stages: list = field(default_factory=list)
    kept_steps: dict = field(default_factory=dict)
    watched: np.ndarray | None = None
    network: Contacts | None = None
    peak_step: int | None = None
    peak_codes: np.ndarray | None = None

    @property
    def state_codes(self) -> np.ndarray:
        """Per contact, shape (C,): 0 stick, 1 slip, 2 open, 3 rolling (open wins, then slip, then rolling), 4 apart."""
        return state_codes(self.open, self.sliding, self.rolling | self.twisting, self.watched)

    def peak_increment(self):
        """``(step, dU)``: the movement increment ``(N, ndof)`` of the step at the peak of the load-settlement
        curve (the failure mechanism), or None when the movements of that step and of the one before it were
        not kept (``[output] every = 1``, or ``steps`` naming both)."""
        on = self.curve_rows()
        if not on.any():
            return None
        T = self.steps.table
        step = int(T["step"][on][int(np.argmax(T["load"][on]))])
        if step not in self.kept_steps or (step > 1 and step - 1 not in self.kept_steps):
            return None
        before = self.kept_steps[step - 1] if step > 1 else np.zeros_like(self.kept_steps[step])
        return step, self.kept_steps[step] - before

    def curve_rows(self) -> np.ndarray:
        """Rows of the step table on the load-settlement curve, shape (k,) of bool: the footing stages' when
        some stage pushes a footing (the other stages' ``load`` is their applied load), else every row."""
        stage = self.steps.table["stage"]
        if not self.footing_stages:
            return np.ones(stage.size, dtype=bool)
        return np.isin(stage, self.footing_stages)


def state_codes(open_, sliding, rolling, watched=None) -> np.ndarray:
    """Codes of :data:`CONTACT_STATES` from the flags, shape (C,) int8: open wins, then slip, then rolling (or
    twisting); a watched pair that is open is apart."""
    code = np.zeros(open_.size, dtype=np.int8)
    code[rolling] = 3
    code[sliding] = 1
    code[open_] = 2
    if watched is not None:
        code[watched & open_] = 4
    return code


def _flags(contacts: Contacts, kept_c: np.ndarray, state) -> dict:
    """The flags of a stepped state over ``contacts`` (False for the contacts not solved, ``~kept_c``).

    MFEM's affine kinematics has two incidences a contact: it slides (opens, ...) where a half does.
    """
    halves = np.asarray(state.open).size == 2 * int(kept_c.sum())
    out = {}
    for name in ("open", "sliding", "rolling", "twisting"):
        a = np.zeros(contacts.n, dtype=bool)
        flag = np.asarray(getattr(state, name), dtype=bool)
        a[kept_c] = flag[: kept_c.sum()] | flag[kept_c.sum():] if halves else flag
        out[name] = a
    return out


def _peak_codes(packing: Packing, contacts: Contacts, watched, peak) -> np.ndarray:
    """Codes of :func:`state_codes` at the curve's peak (``extra["peak"]``) over the final ``contacts``.

    A pair the network did not hold yet at the peak (a grown one) is apart.
    """
    n = packing.n
    at = np.searchsorted(contacts.i * n + contacts.j, np.asarray(peak["i"]) * n + np.asarray(peak["j"]))
    held = np.zeros(contacts.n, dtype=bool)
    held[at] = True
    flags = _flags(contacts, held, peak["state"])
    w = np.zeros(contacts.n, dtype=bool) if watched is None else np.asarray(watched, dtype=bool)
    flags["open"] |= ~held  # not in the network at the peak: apart
    return state_codes(flags["open"], flags["sliding"], flags["rolling"] | flags["twisting"], w | ~held)


def contact_state_names(codes: np.ndarray) -> np.ndarray:
    """The names of :data:`CONTACT_STATES` for codes, shape (C,)."""
    return np.asarray(CONTACT_STATES, dtype=object)[np.asarray(codes, dtype=np.int64)]


def _stage_vector(packing: Packing, stage, removed: np.ndarray) -> np.ndarray:
    """A stage's load vector over all DOFs, shape (N * ndof,) (as the stepping applies it)."""
    ordinary = [ld for ld in stage.loads if not isinstance(ld, GravityLoad)]
    f = load_vector(packing, ordinary, exclude=removed)
    for ld in stage.loads:
        if isinstance(ld, GravityLoad):
            f = f + gravity_vector(packing, ld, exclude=removed)
    return f


def _final_loads(packing: Packing, stages, table, removed) -> np.ndarray:
    """The applied loads at the last converged step, shape (N * ndof,)."""
    f = np.zeros(packing.n * dofs_per_particle(packing.dim))
    if not len(table):
        return f
    last = table.rows[-1]
    for s_idx, stage in enumerate(stages[: int(last["stage"]) + 1]):
        lf = stage.factor if s_idx < int(last["stage"]) else float(last["load_factor"])
        if lf:
            f = f + lf * _stage_vector(packing, stage, removed)
    return f


def _kept(steps_wanted, every, n_steps: int) -> set[int]:
    out = set(int(s) for s in (steps_wanted or ()) if 1 <= int(s) <= n_steps)
    if every:
        out |= set(range(every, n_steps + 1, every))
    return out


def solve_case_steps(case, packing: Packing, contacts: Contacts, progress=None, method: str = "dem",
                     mesh=None) -> SteppedResult:
    """Solve a nonlinear case along its stages.

    Parameters
    ----------
    case : grainpolar.cases.case.Case
    packing : Packing
    contacts : Contacts
    method : {"dem", "mfem", "mfem-no-rotation"}
        The stepping DEM, or MFEM with the same laws and stages on ``mesh``
        (:func:`grainpolar.mfem.stepping.solve_mfem_steps`, the case's
        ``[mfem] kinematics``).
    mesh : grainpolar.mfem.Mesh, optional
        For the MFEM methods.
    progress : callable, optional
        ``progress(label)`` after each converged step, e.g.
        ``"step 3 (stage 1 'footing', load factor 0.3): 4 iterations"``.

    Returns
    -------
    SteppedResult
        ``steps.stopped`` says why a run ended early (a limit point under
        load control, or a step that did not converge at its smallest size).

    Raises
    ------
    CaseError
        A stage inconsistent with the packing.
    """
    t0 = time.perf_counter()
    law = case.contact_law(packing)
    stages = case.stages(packing)
    spec_out, spec_solve = case.spec.output, case.spec.solve
    keep = bool(spec_out.steps or spec_out.every)
    names = [s.name for s in stages]

    def on_step(row):
        if progress is not None:
            s = int(row["stage"])
            progress(f"step {row['step']} (stage {s} {names[s]!r}, load factor {row['load_factor']:.4g}): "
                     f"{row['iterations']} iterations")

    watched = case.watched(packing)  # the case's contacts hold its watched pairs ([contact] reach)
    if method == "dem":
        res = solve_steps(packing, contacts, law, stages, side_tolerance=case.side_tolerance, solver=case.solver,
                          rtol=case.stepping_rtol, max_iter=spec_solve.max_iter, newton=spec_solve.newton,
                          iteration=spec_solve.iteration, mechanisms=spec_solve.mechanisms,
                          max_detached=spec_solve.max_detached, keep_movements=keep, progress=on_step,
                          watched=watched, geometry=spec_solve.geometry, stabilize=spec_solve.stabilize)
    else:
        from ..mfem.stepping import solve_mfem_steps

        spec = case.spec.mfem
        res = solve_mfem_steps(packing, contacts, law, mesh, stages,
                               kinematics=spec.kinematics if spec else "affine", rotation=method == "mfem",
                               rtol=case.stepping_rtol, max_iter=spec_solve.max_iter, iteration=spec_solve.iteration,
                               keep_movements=keep, progress=on_step, watched=watched)
    network = None
    if "grown" in res.extra:  # the updated geometry's network grew (stepping.network): the results are on it
        network = contacts = res.extra["network"]
        watched = res.extra["watched"]
    removed = np.asarray(res.removed, dtype=bool)
    U, F = res.movements, res.forces
    overlaps = _overlaps(packing, contacts, U, law, method, removed)
    D = relative_movements(contacts, U)
    S = particle_stresses(packing, contacts, F)
    f_ext = _final_loads(packing, stages, res.table, removed)
    net = out_of_balance(packing, contacts, F, f_ext)
    kept_c = ~(removed[contacts.i] | removed[contacts.j])
    flags = _flags(contacts, kept_c, res.state)
    halves = np.asarray(res.state.open).size == 2 * int(kept_c.sum())  # MFEM's affine kinematics: two incidences
    peak = res.extra.get("peak")
    local = np.zeros((contacts.n, np.asarray(res.state.forces).shape[1]))
    # the two halves' sum in the contact's own frame (the first C incidences are the contacts from i)
    local[kept_c] = np.einsum("cab,cb->ca", res.law.frame[: contacts.n], F[kept_c]) if halves else res.state.forces
    T = res.table
    kept_steps = {}
    if keep:
        for s in sorted(_kept(spec_out.steps, spec_out.every, len(res.history))):
            kept_steps[s] = res.history[s - 1]
    ndof = dofs_per_particle(packing.dim)
    return SteppedResult(
        movements=U, relative=D, forces=F, stresses=S,
        residual=float(T.rows[-1]["residual"]) if len(T) else 0.0,
        energy=float(T.rows[-1]["stored_energy"]) if len(T) else 0.0,
        out_of_balance=net, removed=removed, dofs=int((~removed).sum() * ndof),
        seconds=time.perf_counter() - t0, solve_info=None,
        timings={"stepping": float(res.seconds)},
        extra={k: res.extra[k] for k in ("soft_elements", "kinematics", "rotation") if k in res.extra}
        | {"overlaps": overlaps},
        steps=res, local_forces=local, stage_names=names,
        footing_stages=[k for k, st in enumerate(stages) if st.footing is not None], kept_steps=kept_steps,
        watched=watched, network=network, peak_step=None if peak is None else int(peak["step"]),
        peak_codes=None if peak is None else _peak_codes(packing, contacts, watched, peak), **flags,
    )


class OverlapWarning(UserWarning):
    """Particles that are not in contact came to overlap: the contact network did not grow where they met."""


def _overlaps(packing, contacts, U, law, method, removed=None) -> dict:
    """Pairs the solution makes overlap outside the contact network (:func:`~grainpolar.laws.gaps.overlapping_pairs`).

    Warned about (:class:`OverlapWarning`): on the 1000-disk deposited footing the fixed network let the
    footing push disks through neighbours by up to 1.68 radii, and the load was 0.43 of the one with
    contacts that form (``[contact] reach``).  The overlaps are those of the moved packing, among every pair
    of solved particles (``removed`` left out).
    """
    import warnings

    from ..laws.gaps import overlapping_pairs

    found = overlapping_pairs(packing, contacts, U, exclude=removed)
    if found["count"]:
        a, b = found["rows"]
        hint = ("give [contact] reach (e.g. 0.1: pairs within 1.1 (r_i + r_j) become contacts when their gap "
                "closes)" if law.reach == 0 else
                f"pairs beyond the reach {law.reach:g} are not watched: a larger reach watches them")
        msg = (f"{method}: {found['count']} pair(s) of particles that are not in contact overlap at the end, by up "
               f"to {found['largest']:.3g} of the smaller radius (particles {packing.ids[a]} and "
               f"{packing.ids[b]}); {hint} (every pair of the moved packing checked)")
        warnings.warn(msg, OverlapWarning, stacklevel=3)
    return found


def footing_stages(case) -> bool:
    """Whether any stage of the case pushes a footing (the settlement is the footing's)."""
    return any(st.footing is not None for st in case.spec.stage)


def stage_pressure_loads(stages) -> list:
    """The pressure and point loads of every stage, in order (for the settlement rule)."""
    return [ld for st in stages for ld in st.loads if not isinstance(ld, GravityLoad)]

