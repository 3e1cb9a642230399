"""The incremental static DEM: stages of steps, Newton iterations, step cutting, energies.

Each step starts from the last step's increment, scaled to its size (with the
merit iteration, when that is nearer equilibrium than the converged state:
halves the solves on a lattice footing, 65 -> 31), and is brought to static
equilibrium of every particle (out-of-balance
force ``<= rtol`` times the load scale, the larger of the norms of the
external and of the contact forces on the particles) by Newton iterations
with the consistent tangent of the contact laws (:mod:`grainpolar.laws`),
always from the converged state of the last step (path-dependent return
mapping).  A step that does not converge is halved, up to the stage's
``max_cuts`` times.  Under load control, a step that cannot be brought to
equilibrium at the smallest size is a limit point: the run stops there and
reports the last converged load.  Under displacement control (a rigid footing
or supports whose values change) the same failure stops the run with its
reason, while the softening past a peak is followed (the footing load may
fall).

Energies per step (trapezoidal rule over the step, see
:func:`grainpolar.laws.dissipation`): the work of the loads and of the
prescribed movements (reactions), the elastic energy stored in the contacts
and the dissipated energy (friction, rolling, twisting, opening), so that
``work = stored + dissipated`` to the equilibrium tolerance.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from ..boundary import constraints
from ..contacts import Contacts
from ..dem import RattlerWarning
from .._validate import one_of
from ..diagnose import contact_clusters
from ..errors import ParameterError
from ..kinematics import dofs_per_particle
from ..laws import (
    BoundLaw,
    ContactLaw,
    ContactState,
    dissipation,
    initial_state,
    stored_energy,
    update_local,
)
from ..packing import Packing
from .iteration import Converged, Runaway, StepFailed, StepSystem
from .network import grow, merged_network, missed, new_pairs
from .space import ParticleSpace
from .stages import checked_stages
from .table import StepTable

__all__ = ["DEFAULT_MAX_ITER", "SteppingResult", "MechanismWarning", "solve_steps", "run_stages", "contact_network"]

#: Linear solves a step may take before it is cut.  30 was too few (a deposited 1000-disk footing stalled on
#: steps that converged in 40-70).  160 takes fewer solves on the deposited footings of
#: ``benchmarks/stepping_footing_scale.py`` (2000 disks: 1459 against 1772, the same curve within 0.17 %) and
#: gets further at 1e4 disks (0.48 of the stage against 0.36), but there it detaches five times as many
#: particles in stalls (48 by 0.44 against 9 by 0.36) and its curve lies 7 % lower at 0.3 of the stage: 80 stays the
#: default until it is known which curve is right (docs/performance.md)
DEFAULT_MAX_ITER = 80

#: A step that fails at the smallest cut is tried once more with this many times ``max_iter`` solves before the
#: run stops (or a limit point is declared): a step out of solves is not yet a step without equilibrium.  The
#: 2000-disk footing with watched pairs stopped at 0.96 of its stage on a step at 1e-3 after 81 solves, where
#: a particle was still falling; with 320 solves the fall is found and the particle detached
#: (docs/performance.md).  Runs that never reach the smallest cut are unchanged.
LAST_CHANCE = 4

#: A runaway (or a stall, :class:`~grainpolar.stepping.iteration.Runaway`) in a step that can still be cut
#: cuts it; its particles are detached only when they run away again, at the smallest step, or when the step
#: finds no equilibrium at its smallest size with them in.  A too-large step can carry particles that would
#: stand through a state where they do not (a footing pushed 0.6 radii in one step detached the disks under it).
CONFIRM_RUNAWAYS = True


class MechanismWarning(UserWarning):
    """Particles that had no static equilibrium were detached from the model."""

log = logging.getLogger(__name__)


@dataclass
class SteppingResult:
    """The path of an incremental static DEM solution.

    Attributes
    ----------
    table : StepTable
        One row per converged step (see :data:`grainpolar.stepping.table.COLUMNS`).
    movements : ndarray, shape (N, ndof)
        Particle movements at the last converged step [length, rad].
    forces : ndarray, shape (C, ndof)
        Contact forces and moments on particle ``i``, global components.
    state : ContactState
        Contact states (contact frame) of the contacts of the solved particles.
    law : BoundLaw
    contacts : Contacts
        The contacts ``state`` refers to (those of the kept particles, rows of the full packing).
    removed : ndarray of bool, shape (N,)
        Particles left out (no contacts, or in clusters that no stage supports).
    detached : ndarray of int
        Rows of the particles taken out during the run (``mechanisms="detach"``),
        in the order they were.
    limit : dict or None
        Under load control, where the path stopped at a limit point:
        ``stage``, ``load_factor``, ``load``, ``step``, ``reason``.
    stopped : str or None
        Why the run ended before its last stage's end, if it did.
    history : list of ndarray
        Movements ``(N, ndof)`` after each step, when ``keep_movements``.
    seconds : float
    extra : dict
        ``unknowns``: the final solution in the solver's unknowns (the DEM's
        kept particle DOFs, MFEM's nodal DOFs); what else a method adds.
    """

    table: StepTable
    movements: np.ndarray
    forces: np.ndarray
    state: ContactState
    law: BoundLaw
    contacts: Contacts
    removed: np.ndarray
    detached: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    limit: dict | None = None
    stopped: str | None = None
    history: list = field(default_factory=list)
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


def _removed(packing, contacts, stages, side_tolerance, min_contacts):
    """Rattlers (unsupported, fewer than ``min_contacts`` contacts, found repeatedly) and clusters no stage holds."""
    ndof = dofs_per_particle(packing.dim)
    held = np.zeros(packing.n, dtype=bool)
    for st in stages:
        cd, _ = constraints(packing, st.supports, side_tolerance)
        held[cd // ndof] = True
        if st.footing is not None:
            held[st.footing.rows(packing)] = True
    drop = np.zeros(packing.n, dtype=bool)
    while True:  # removing a particle takes a contact from each neighbour
        live = ~drop[contacts.i] & ~drop[contacts.j]
        count = np.bincount(contacts.i[live], minlength=packing.n) + np.bincount(contacts.j[live], minlength=packing.n)
        # a support stands in for contacts, but not for all of them: a particle with none has a free DOF
        weak = ~drop & (count < min_contacts) & (~held | (count == 0))
        if not weak.any():
            break
        drop |= weak
    live = ~drop[contacts.i] & ~drop[contacts.j]
    n_cl, label = contact_clusters(packing.n, contacts.i[live], contacts.j[live])
    cl_held = np.bincount(label, weights=held & ~drop, minlength=n_cl) > 0
    drop |= ~cl_held[label]
    if drop.any():
        warnings.warn(
            f"removed {int(drop.sum())} particle(s) with fewer than {min_contacts} contact(s) or in clusters no "
            f"stage supports (first: row {int(np.flatnonzero(drop)[0])}); they carry no load",
            RattlerWarning,
            stacklevel=3,
        )
    return drop


def contact_network(packing, contacts, law, watched=None):
    """The contacts and watched pairs to solve (the DEM's and MFEM's stepping alike).

    Returns
    -------
    contacts : Contacts
        ``contacts``, joined by the pairs within ``law.reach`` (sorted by pair) when ``watched`` is not given.
    watched : ndarray of bool, shape (C,), or None
        None when there are no watched pairs.
    """
    if watched is not None:
        watched = np.asarray(watched, dtype=bool)
        if watched.shape != (contacts.n,):
            raise ParameterError(f"watched: expected a bool mask of shape ({contacts.n},), got shape {watched.shape}")
        if watched.any() and (law.tension or law.hertz is not None):
            raise ParameterError("watched pairs need a contact law with tension = false and linear springs")
        return contacts, (watched if watched.any() else None)
    if law.reach > 0:
        from ..laws.gaps import with_watched_pairs

        contacts, watched = with_watched_pairs(packing, contacts, law.reach)
        return contacts, (watched if watched.any() else None)
    return contacts, None


def solve_steps(
    packing: Packing,
    contacts: Contacts,
    law: ContactLaw,
    stages,
    side_tolerance: float = 0.05,
    solver: str = "auto",
    rtol: float = 1e-8,
    max_iter: int = DEFAULT_MAX_ITER,
    newton: str = "full",
    tangent_floor: float = 1e-9,
    iteration: str = "merit",
    mechanisms: str = "detach",
    krylov: bool | None = None,
    keep_movements: bool = False,
    min_contacts: int | None = None,
    max_detached: float = 0.01,
    progress=None,
    watched=None,
    geometry: str = "small",
    stabilize: float = 0.0,
) -> SteppingResult:
    """Solve the static DEM with a nonlinear contact law along stages of load steps.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    law : ContactLaw
    stages : sequence of Stage
        Run in order, each from the state the previous one left.
    side_tolerance : float
        A particle lies on a side when its gap is ``<= side_tolerance`` x diameter.
    solver : str
        Back end for symmetric tangents (see :mod:`grainpolar.solvers`);
        non-symmetric tangents (sliding, rolling) are solved by SuperLU.
    rtol : float
        Equilibrium tolerance: out-of-balance force over the load scale.
    max_iter : int
        Linear solves a step may take before it is cut (default
        :data:`DEFAULT_MAX_ITER`).
    newton : {"full", "modified"}
        With ``iteration="newton"``: ``full``, the consistent tangent at every
        iteration; ``modified``, the tangent of the converged state, factored
        once a step.
    tangent_floor : float
        Relative stiffness added in the solve (not to the forces) to the
        components that carry none (open, sliding, rolling contacts).
    iteration : {"merit", "newton"}
        The scheme of a step (:mod:`grainpolar.stepping.iteration`): ``merit``
        (default), Newton on the consistent tangent globalized by the convex
        potential of the laws with their limits frozen; ``newton``, Newton with
        a line search on the out-of-balance norm (``newton`` says which).
    mechanisms : {"detach", "stop"}
        What to do when particles of a step keep moving (more than half their
        radius: no static equilibrium holds them on the fixed contact network,
        e.g. a particle whose support below opened: in a dynamic DEM it would
        fall and find new contacts).  ``detach`` (default): warn
        (:class:`MechanismWarning`), fix those particles where they are, let
        their contacts carry nothing from then on, and redo the step (listed
        in ``SteppingResult.detached``, counted in the ``detached`` column),
        as long as the detached particles stay within ``max_detached`` of the solved ones
        (more is the packing failing, not a particle falling out: the step is
        cut, and at the smallest size it is a limit point).  A runaway in a
        step that can still be cut cuts it first (:data:`CONFIRM_RUNAWAYS`):
        its particles are detached when they run away again, at the smallest
        step, or when the smallest step finds no equilibrium with them in.
        ``stop``: treat every runaway as a failed step.
    krylov : bool, optional
        Solve the non-symmetric tangent systems by GMRES preconditioned with
        the AMG V-cycle of the frozen potential's Hessian instead of SuperLU
        (:class:`~grainpolar.stepping.TangentSolver`); default: above
        :data:`~grainpolar.stepping.system.KRYLOV_LIMIT` DOFs.
    keep_movements : bool
        Keep the movements of every step in ``history``.
    min_contacts : int, optional
        Particles with fewer contacts (counted again after each removal) and
        no support in any stage are left out, with a warning.  Default: 1 for the linear law (as the linear
        DEM), ``d`` otherwise: a particle on fewer contacts becomes a mechanism
        as soon as they slide, roll or open (a disk hanging on one contact
        swings freely once its rolling moment is at its limit), while a
        deposit's top layer rests on ``d`` (``d + 1`` would take it away:
        118 of 1000 deposited disks); a particle on ``d`` contacts that cannot
        stand is detached (``mechanisms``).
    max_detached : float
        Fraction of the solved particles that ``mechanisms="detach"`` may take
        out (default 0.01).  A deposit with free rolling (``rolling = 0``) has
        more particles that cannot stand on their contacts: 9 of 300 deposited
        disks (3 %) at the law's switch-on.
    progress : callable, optional
        Called after each step with the row (a dict).
    watched : ndarray of bool, shape (C,), optional
        The contacts that are watched pairs (:func:`grainpolar.laws.gaps.with_watched_pairs`: they
        carry nothing until their gap closes); the others decide which particles are rattlers.
        Default, with ``law.reach > 0``: the pairs within the reach are joined to ``contacts`` here,
        and ``extra["network"]`` (the contacts ``forces`` refers to) and ``extra["watched"]`` say which.
        ``extra`` also holds ``peak`` (the step at the peak of the load-settlement curve: ``step``,
        ``load``, the contacts' ``state`` and their pairs ``i``, ``j``, packing rows), ``factorizations``
        (of tangents), ``lu`` (``"pardiso"`` or ``"superlu"``,
        :func:`grainpolar.stepping.system.direct_factor`) and ``superlu_fallbacks`` (tangents PARDISO
        handed to SuperLU).
    geometry : {"small", "updated"}
        ``small`` (default): every step on the contacts' geometry of the packing as given (small
        movements).  ``updated``: after each converged step the contacts' normals, tangents, points and
        arms are rebuilt at the moved particles, their forces kept in their turned frames (a
        co-rotational update), so that large movements and rotations of groups (a packing sheared
        far, the column under a footing pushed aside) are followed.  With ``law.reach > 0`` the network
        grows with them: the pairs within the reach at the moved packing join it as watched pairs
        (:mod:`grainpolar.stepping.network`; ``extra["grown"]`` lists them, ``extra["network"]`` is the
        network the results are on; a step that closes a pair from beyond the reach is cut), so a
        particle that travels meets the ones in its way.  The energy balance then holds to first order
        in the step instead of to the equilibrium tolerance, since the frames turn between steps (a
        lattice footing pushed 0.3 in 15, 30, 60 steps: 9.7e-4, 5.0e-4, 2.5e-4 of the work).  A linear
        prestress stage is solved on the packing as given.
    stabilize : float
        0 (default): every step in static equilibrium.  ``s > 0``: each contact of a step of the contact law
        gets a dashpot ``c = s k`` (its springs, per component; times the nominal step over a cut step's
        size) on its relative movement in the step, so that a particle that loses its static equilibrium
        moves a little each step instead of stopping the run (as in a damped dynamic DEM), while a rigid
        movement carries no viscous force.  The dashpots are in the reactions; their work is the table's
        ``viscous_dissipation`` (in ``dissipated_energy``) and their force left at the free DOFs, over the
        load scale, its ``viscous_force``.  The path tends to the static one at first order in ``s``
        (docs/theory.md); 1e-4 took a 289-disk footing through its peak to the collapse, 0.2 % off the static
        curve before the peak (docs/verification.md).  Needs ``iteration="merit"``.

    Returns
    -------
    SteppingResult
    """
    t_start = time.perf_counter()
    if not 0.0 <= max_detached <= 1.0:
        msg = f"max_detached must be a fraction in [0, 1], got {max_detached!r}"
        raise ParameterError(msg)
    one_of(newton, "newton", ("full", "modified"))
    one_of(iteration, "iteration", ("merit", "newton"))
    one_of(mechanisms, "mechanisms", ("detach", "stop"))
    one_of(geometry, "geometry", ("small", "updated"))
    if geometry == "updated" and packing.is_periodic:
        raise ParameterError("geometry 'updated' is not available for a periodic packing")
    if not rtol > 0:
        msg = f"rtol must be > 0, got {rtol}"
        raise ParameterError(msg)
    if not (np.isfinite(stabilize) and stabilize >= 0):
        raise ParameterError(f"stabilize must be a finite number >= 0, got {stabilize!r}")
    if stabilize > 0 and iteration != "merit":
        raise ParameterError(f"stabilize needs iteration='merit' (its viscous potential), got iteration={iteration!r}")
    stages = checked_stages(stages)
    if not isinstance(law, ContactLaw):
        msg = f"law: expected a grainpolar.laws.ContactLaw, got {type(law).__name__}"
        raise ParameterError(msg)
    if min_contacts is None:
        min_contacts = 1 if law.linear else packing.dim
    contacts, watched = contact_network(packing, contacts, law, watched)
    drop = _removed(packing, contacts if watched is None else contacts.subset(~watched), stages, side_tolerance,
                    int(min_contacts))
    keep_rows = np.flatnonzero(~drop)
    scheme = "merit" if iteration == "merit" else ("newton" if newton == "full" else "modified")
    sysm = StepSystem(packing, contacts, law, keep_rows, solver, rtol, max_iter, scheme, tangent_floor, krylov=krylov,
                      watched=watched)
    sysm.geometry = geometry
    space = ParticleSpace(packing, contacts, drop, sysm, side_tolerance, max_detached)
    res = run_stages(space, sysm, law, stages, mechanisms, keep_movements, progress, stabilize)
    res.removed = drop
    if "grown" in res.extra:  # the network the run ended with: every contact of res.forces
        contacts, watched = merged_network(packing, contacts, watched, *res.extra["grown"])
    if watched is not None:
        res.extra.update(network=contacts, watched=watched)
    res.seconds = time.perf_counter() - t_start
    return res


def run_stages(space, sysm, law: ContactLaw, stages, mechanisms: str = "detach", keep_movements: bool = False,
               progress=None, stabilize: float = 0.0) -> SteppingResult:
    """Run the stages on a space of unknowns and its step system (the DEM's or MFEM's).

    Parameters
    ----------
    space : ParticleSpace or grainpolar.mfem.stepping.NodalSpace
        Loads, prescribed unknowns and footing of each stage in the unknowns;
        particle movements and contact forces of a solution.
    sysm : StepSystem
        The contacts, their law and state, the iterations of a step.
    law : ContactLaw
    stages, mechanisms, keep_movements, progress
        As for :func:`solve_steps`.

    Returns
    -------
    SteppingResult
        With ``removed`` all False (the caller sets it) and ``seconds`` of the stages.
    """
    t_start = time.perf_counter()
    packing = space.packing
    ndof = space.ndof
    n = space.n
    C = sysm.contacts.n
    state = initial_state(C, packing.dim)
    if sysm.law.gap is not None:  # a watched pair is open until its gap closes (the rule of reference_state)
        state.open[:] = sysm.law.gap > 0.0
    cur = Converged(np.zeros(n), state, np.zeros((C, ndof)), np.zeros(n), 0, 0.0)
    table = StepTable()
    history = []
    f_base = np.zeros(n)
    f_prev = np.zeros(n)
    energy = {"work": 0.0, "friction": 0.0, "rolling": 0.0, "twisting": 0.0, "opening": 0.0, "viscous": 0.0}
    f_visc = np.zeros(n)  # the dashpots' force at the last converged step (every DOF; a stabilized path's)
    footing_settlement = 0.0
    limit = None
    stopped = None
    detached = []
    grown = []  # the pairs the steps of an updated geometry added to the network, solved rows (2, K) each
    # the load-settlement curve's stages (the footing's, else all) and the state at its peak so far
    curve_stages = {k for k, st in enumerate(stages) if st.footing is not None} or set(range(len(stages)))
    peak = None
    unbalanced = False
    extrapolate = sysm.iteration == "merit"
    grows = sysm.geometry == "updated" and law.reach > 0  # the network grows (stepping.network)
    step_no = 0

    def ramp(s_idx, n_steps, max_cuts, f_at, uc_at, cm, stage, record):
        """Steps t = 1/n_steps .. 1 (halved on failure); False when the run stopped."""
        nonlocal cur, f_prev, step_no, limit, stopped, unbalanced, f_visc, peak
        last_increment = None  # within a stage's ramp only
        t, dt_nom = 0.0, 1.0 / n_steps
        dt = dt_nom
        dt_min = dt_nom / 2**max_cuts
        cuts = 0
        last_chance = False  # the step at the smallest cut is being tried with LAST_CHANCE x max_iter solves
        suspects = np.zeros(0, dtype=np.int64)  # rows of the runaways that were cut, not detached
        tried = np.zeros(0, dtype=np.int64)  # those of the tries of the step being solved
        while t < 1.0 - 1e-12:
            dt = min(dt, 1.0 - t)
            smallest = dt / 2 < dt_min * (1 - 1e-9)  # this step cannot be cut again
            t_new = 1.0 if 1.0 - (t + dt) < 1e-12 else t + dt
            f_ext = f_at(t_new)
            uc = uc_at(t_new)
            t0 = time.perf_counter()
            fixed = space.fixed()
            guess = None
            if extrapolate and last_increment is not None:  # the path goes on as it went: the last increment, scaled
                guess = cur.U + last_increment[0] * (dt / last_increment[1])
            # the damping of a stabilized step resists a rate (movement per nominal step): a cut step's is as strong
            sysm.viscous = (None if not stabilize > 0 or sysm.active is sysm.linear_law
                            else sysm.dashpots(stabilize * dt_nom / dt))
            budget = sysm.max_iter
            if last_chance:
                sysm.max_iter = LAST_CHANCE * budget
            try:
                new = sysm.step(cur, f_ext, cm | fixed, np.where(fixed, cur.U, uc), guess)
            except Runaway as exc:
                # a few particles falling out is local; many at once is the packing failing (a limit point)
                local = len(detached) + exc.rows.size <= space.max_detached()
                if mechanisms == "detach" and space.detachable and local:
                    # a runaway of a step that can still be cut may be the step's size, not a mechanism: it is
                    # cut first, and the particles go when they run away again (or at the smallest step)
                    if not CONFIRM_RUNAWAYS or smallest or np.isin(exc.rows, suspects).any():
                        _detach(exc, s_idx, record(t, None, None)[0], cm | fixed)
                        suspects, tried = (np.setdiff1d(a, np.asarray(detached, dtype=np.int64)) for a in (suspects, tried))
                        continue
                    suspects, tried = np.union1d(suspects, exc.rows), np.union1d(tried, exc.rows)
                    log.info("%s: the step is cut before they are detached", exc)
                failed = exc
            except StepFailed as exc:
                failed = exc
            else:
                failed = None
            finally:
                sysm.max_iter = budget
            found = None
            if failed is None and grows and sysm.active is not sysm.linear_law:
                found = new_pairs(sysm, new.U)
                # a pair that closed from beyond the reach within the step was not in its network: the step is cut
                # (at the smallest step it is kept, and the pair joins the network where it stands)
                closed = 0 if smallest else missed(sysm, found)
                if closed:
                    failed = StepFailed(f"{closed} pair(s) of particles beyond the reach came to overlap within the step")
            if failed is not None:
                exc = failed
                if smallest:
                    if tried.size and mechanisms == "detach" and len(detached) + tried.size <= space.max_detached():
                        # no equilibrium at the smallest step with the particles that ran away in its larger tries:
                        # they were a mechanism after all
                        _detach(sysm.runaway_of(tried, f"{exc}, at the smallest step, after {tried.size} particle(s) "
                                                f"ran away in its larger tries"), s_idx, record(t, None, None)[0],
                                cm | fixed)
                        suspects, tried = np.setdiff1d(suspects, np.asarray(detached, dtype=np.int64)), tried[:0]
                        continue
                    if not last_chance and LAST_CHANCE > 1 and not isinstance(exc, Runaway):
                        last_chance = True
                        log.info("step at the smallest cut failed (%s): tried again with %d solves", exc,
                                 LAST_CHANCE * sysm.max_iter)
                        continue
                    lf, ld, dc = record(t, None, None)
                    again = f", tried last with {LAST_CHANCE} x max_iter solves" if last_chance else ""
                    reason = (f"stage {s_idx}, load factor {lf:.6g}: {exc}, at the smallest step (1/{round(1 / dt_min)} "
                              f"of the stage, {max_cuts} halvings of its {n_steps} step(s){again})")
                    if dc:
                        stopped = reason
                    else:
                        limit = {"stage": s_idx, "load_factor": lf, "load": ld, "step": step_no, "reason": reason}
                        stopped = "limit point: " + reason
                    log.info("stepping stopped: %s", stopped)
                    return False
                dt /= 2
                cuts += 1
                continue
            # energies: work of the loads on free DOFs and of the reactions on prescribed ones
            held = cm | fixed
            # a stabilized path's dashpots are part of the contacts: in the reactions, and their work by the same
            # trapezoidal rule (the last step's force at the start: it stays until the particles come to rest)
            v_new = sysm.viscous_force(new.U, cur.U)
            A_old = np.where(held, cur.P + f_visc, f_prev)
            A_new = np.where(held, new.P + v_new, f_ext)
            energy["work"] += 0.5 * float((A_old + A_new) @ (new.U - cur.U))
            energy["viscous"] += 0.5 * float((f_visc + v_new) @ (new.U - cur.U))
            if unbalanced:
                # the first step after a detachment starts out of balance by the forces of the cut contacts: the
                # trapezoidal rule's share of that imbalance is what a dynamic DEM would lose as the fall's kinetic energy
                energy["opening"] += 0.5 * float(np.where(held, 0.0, f_prev - f_visc - cur.P) @ (new.U - cur.U))
                unbalanced = False
            f_visc = v_new
            diss = dissipation(sysm.active, cur.state, new.state)
            for k in ("friction", "rolling", "twisting", "opening"):
                energy[k] += float(diss[k].sum())
            stored = float(stored_energy(sysm.active, new.state).sum())
            lf, load, settlement = record(t_new, replace(new, P=new.P + v_new) if sysm.viscous is not None else new,
                                          f_ext)
            step_no += 1
            is_open = new.state.open
            # watched pairs in contact by their gap, not the flag: a linear stage's springs close every contact
            watched = sysm.watched  # a grown network's (stepping.network)
            closed_w = 0 if watched is None else int((watched & (sysm.law.normal_opening(new.state.total) <= 0)).sum())
            row = dict(
                step=step_no, stage=s_idx, load_factor=lf, settlement=settlement, load=load,
                iterations=new.iterations, residual=new.residual, sliding=int(new.state.sliding.sum()),
                open=int(is_open.sum()) if watched is None else int((is_open & ~watched).sum()),
                rolling=int(new.state.rolling.sum()), twisting=int(new.state.twisting.sum()), cuts=cuts,
                new_contacts=closed_w,
                detached=len(detached), work=energy["work"], stored_energy=stored,
                dissipated_energy=(energy["friction"] + energy["rolling"] + energy["twisting"] + energy["opening"]
                                   + energy["viscous"]),
                friction_dissipation=energy["friction"], rolling_dissipation=energy["rolling"],
                twisting_dissipation=energy["twisting"], opening_loss=energy["opening"],
                viscous_dissipation=energy["viscous"],
                viscous_force=sysm.relative(np.where(held, 0.0, v_new), new.P, f_ext, ~held),
                seconds=time.perf_counter() - t0,
            )
            table.append(**row)
            if s_idx in curve_stages and (peak is None or load > peak["load"]):  # the first of equal loads, as argmax
                peak = {"step": step_no, "load": load, "state": new.state, "i": sysm.contacts_full.i,
                        "j": sysm.contacts_full.j}
            space.after_step(step_no, s_idx, lf, new.state)
            if progress is not None:
                progress(row)
            log.debug("step %d (stage %d, t = %.4g): %d iterations, residual %.1e", step_no, s_idx, t_new,
                      new.iterations, new.residual)
            last_increment = (new.U - cur.U, dt)
            cur, f_prev, t = new, f_ext, t_new
            if sysm.geometry == "updated" and sysm.active is not sysm.linear_law:
                # the next step on the moved packing: the same local forces, turned (not in a linear prestress stage,
                # a fictitious state the law is switched on from)
                sysm.update_geometry(cur.U, cur.state.total)
                F, P = sysm.internal_forces(cur.state.forces)
                cur = Converged(cur.U, cur.state, F, P, cur.iterations, cur.residual)
                if found is not None:  # the pairs that came within reach join the network, as a collider's
                    cur, pairs = grow(sysm, cur, found)
                    if pairs.size:
                        grown.append(pairs)
            tried = tried[:0]
            last_chance = False
            if keep_movements:
                history.append(space.movements(cur.U))
            if cuts and dt < dt_nom:
                dt = min(2 * dt, dt_nom)
            cuts = 0
        return True


    def _detach(exc, s_idx, lf, held):
        """Take the particles of a runaway out of the model; their contacts' stored energy is lost.

        ``held``: the step's prescribed DOFs (groups left joined to none of them go too).
        """
        nonlocal cur, unbalanced, f_visc
        unbalanced = True
        f_visc = np.zeros(n)  # the dashpots' forces go with the cut contacts' into the first step's imbalance
        before = stored_energy(sysm.active, cur.state)
        was = sysm.detached.copy()
        was_cut = was[sysm.contacts.i] | was[sysm.contacts.j]
        cut = sysm.detach(exc.kept, held)
        exc.rows = sysm.keep_rows[np.flatnonzero(sysm.detached & ~was)]
        energy["opening"] += float(before[cut].sum())
        forces = cur.state.forces.copy()
        forces[cut] = 0.0
        state = replace(cur.state, forces=forces)
        F, P = sysm.internal_forces(forces)
        cur = Converged(cur.U, state, F, P, cur.iterations, cur.residual)
        detached.extend(int(r) for r in exc.rows)
        warnings.warn(
            f"stage {s_idx}, load factor {lf:.6g}: {exc}; detached {exc.rows.size} particle(s) (rows "
            f"{', '.join(str(int(r)) for r in exc.rows[:8])}{' ...' if exc.rows.size > 8 else ''}): they stay "
            f"where they are and their {int((cut & ~was_cut).sum())} contact(s) carry nothing from now on",
            MechanismWarning,
            stacklevel=4,
        )
        log.info("detached particles %s", exc.rows.tolist())

    def _release(s_idx, stage, f_end, cm, uc, record):
        """Switch the contact law on from the linear state and release the forces it removes."""
        nonlocal cur, f_prev
        lin = cur.state
        start = ContactState(total=lin.total, plastic=np.zeros_like(lin.plastic), forces=lin.forces,
                             open=lin.open, sliding=lin.sliding, rolling=lin.rolling, twisting=lin.twisting)
        sysm.active = sysm.law
        mapped, _ = update_local(sysm.law, start, np.zeros_like(lin.total))
        F, P = sysm.internal_forces(mapped.forces)
        # the switch moves nothing: what the contacts lose is dissipated there (the trapezoidal rule is exact
        # for the cones; the tension energy of the contacts that open goes to the opening loss)
        diss = dissipation(sysm.law, start, mapped)
        lost = float(stored_energy(sysm.linear_law, lin).sum() - stored_energy(sysm.law, mapped).sum())
        for k in ("friction", "rolling", "twisting"):
            energy[k] += float(diss[k].sum())
            lost -= float(diss[k].sum())
        energy["opening"] += lost
        f_rel = np.where(cm, 0.0, P - f_end)
        cur = Converged(cur.U, mapped, F, P, 0, 0.0)
        f_prev = f_end + f_rel
        log.info("stage %d: contact law switched on, %d open, %d sliding, %d rolling; out-of-balance %.2e released in "
                 "%d sub-steps", s_idx, int(mapped.open.sum()), int(mapped.sliding.sum()), int(mapped.rolling.sum()),
                 float(np.linalg.norm(f_rel)), stage.release)
        return ramp(s_idx, stage.release, stage.max_cuts, lambda t: f_end + (1.0 - t) * f_rel, lambda t: uc, cm,
                    stage, lambda t, new, f: record(1.0, new, f))

    for s_idx, stage in enumerate(stages):
        sysm.active = sysm.linear_law if stage.law == "linear" else sysm.law
        f_stage = space.loads(stage)
        cm, u_to, footing = space.constraints(stage, cur.U)
        if footing is not None:
            fnormal, f_sign = footing
        u_from = cur.U.copy()
        displacement_control = stage.footing is not None or bool(np.any(np.abs(u_to - u_from)[cm] > 0))
        fsum = float(np.abs(f_stage).sum())
        resultant = space.resultant(f_stage)
        base_settlement = footing_settlement

        def record(t_new, new, f_ext, stage=stage, f_stage=f_stage, fsum=fsum, resultant=resultant,
                   base_settlement=base_settlement, displacement_control=displacement_control):
            nonlocal footing_settlement
            lf = stage.factor * t_new
            if new is None:
                return lf, lf * resultant, displacement_control
            if stage.footing is not None:
                footing_settlement = base_settlement + t_new * stage.footing.settlement
                load = float(-f_sign * (new.P[fnormal] - f_ext[fnormal]).sum())
                return lf, load, footing_settlement
            settlement = float(f_stage @ new.U) / fsum if fsum > 0 else footing_settlement
            return lf, lf * resultant, settlement

        def f_at(t, f_base=f_base, stage=stage, f_stage=f_stage):
            return f_base + stage.factor * t * f_stage

        def uc_at(t, cm=cm, u_from=u_from, u_to=u_to):
            return np.where(cm, u_from + t * (u_to - u_from), 0.0)

        if not ramp(s_idx, stage.steps, stage.max_cuts, f_at, uc_at, cm, stage, record):
            break
        f_base = f_base + stage.factor * f_stage
        later = any(st.law is None for st in stages[s_idx + 1:])
        if stage.law == "linear" and later and not law.linear:
            if not _release(s_idx, stage, f_base, cm, uc_at(1.0), record):
                break

    extra_grown = {}
    if grown:
        rows = sysm.keep_rows[np.concatenate(grown, axis=1)]  # the pairs added, the packing's rows (2, K)
        space.contacts = merged_network(packing, space.contacts, None, rows[0], rows[1])[0]
        extra_grown = {"grown": rows}
    return SteppingResult(
        table=table, movements=space.movements(cur.U), forces=space.contact_forces(cur.F), state=cur.state,
        law=sysm.law, contacts=sysm.contacts_full, removed=np.zeros(packing.n, dtype=bool),
        detached=np.array(detached, dtype=np.int64), limit=limit, stopped=stopped, history=history,
        seconds=time.perf_counter() - t_start,
        extra={"unknowns": cur.U, "factorizations": sysm.solver.factorizations,
               "lu": getattr(sysm.solver, "direct", "superlu"),  # MFEM's nodal systems: SuperLU
               "superlu_fallbacks": getattr(sysm.solver, "fallbacks", 0)} | extra_grown
        | ({} if peak is None else {"peak": peak}),
    )
