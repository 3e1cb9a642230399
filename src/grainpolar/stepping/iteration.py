"""One load step brought to static equilibrium: the iterations and their system.

Two schemes (``iteration`` of :func:`grainpolar.stepping.solve_steps`):

``"merit"`` (default)
    Newton iterations with the consistent (non-symmetric) tangent of the
    return mapping, globalized by a line search on a merit function that
    suits the contact laws: the incremental potential of
    :func:`grainpolar.laws.frozen_potential` with the cones' limits (``mu p``,
    ``eta r* p``) frozen at the normal forces of the current iterate, minus
    the work of the loads.  That potential is convex and continuously
    differentiable and its gradient at the iterate is the true out-of-balance
    force, so a Newton direction that descends it is cut back (Armijo) until
    it does, and where the Newton direction does not descend (or is cut below
    1/16), the direction of the frozen potential's own symmetric Hessian,
    always a descent direction, is taken instead.  Quadratic once the stick,
    slip and open flags settle; no chatter while they change.

``"newton"``
    Newton iterations with the consistent tangent and a backtracking line
    search on the out-of-balance norm.  It chatters on packings where many
    contacts sit on their limits, e.g. when a prestressed packing switches
    the law on (``benchmarks/stepping_iterations.py``).

Every update is capped at ``move_limit`` x the mean radius (rotations times
the radius): a step whose particles keep moving, iteration after iteration,
by more than half their radius has no static equilibrium near the start (a
mechanism) and fails with the rows of the particles that run away.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..contacts import Contacts
from ..errors import ParameterError, SingularSystemError
from ..kinematics import contact_operator, dofs_per_particle, rigid_body_modes
from ..laws import (
    BoundLaw,
    ContactLaw,
    ContactState,
    caps,
    components,
    contact_frames_of,
    frozen_potential,
    update_local,
)
from ..packing import Packing
from .system import TangentSolver

__all__ = ["Converged", "StepFailed", "Runaway", "StepSystem", "ITERATIONS", "contact_frame_operator", "linear_law"]

#: a merit iteration whose best out-of-balance has not fallen by 1 % for this many solves has stalled
STALL_SOLVES = 10
#: particles holding more than this share of the largest out-of-balance force: at most
#: STALL_PARTICLES of them make a stall a local mechanism (:meth:`StepSystem._stalled`)
STALL_SHARE, STALL_PARTICLES = 1e-3, 8

#: the iteration schemes of a step
ITERATIONS = ("merit", "newton", "modified")


@dataclass
class Converged:
    """A step in equilibrium."""

    U: np.ndarray  # movements of the kept DOFs, (n,)
    state: ContactState
    F: np.ndarray  # contact forces, global (C, m)
    P: np.ndarray  # B^T F at every DOF, (n,)
    iterations: int  # linear solves
    residual: float


class StepFailed(Exception):
    """A step that did not reach equilibrium (the caller cuts it or stops)."""


class Runaway(StepFailed):
    """A step in which particles kept moving: ``rows`` (of the whole packing) have no static equilibrium."""

    def __init__(self, msg: str, rows: np.ndarray, kept: np.ndarray):
        super().__init__(msg)
        self.rows = rows
        self.kept = kept


def _floor(law: BoundLaw, state: ContactState, Kl: np.ndarray, floor: float) -> np.ndarray:
    """Consistent tangent with ``floor * k`` on the components that carry no stiffness.

    Open contacts (all components), sliding ones (tangential), rolling and
    twisting ones (their rotations) keep a tiny stiffness so that a particle
    held only by such contacts does not make the tangent singular; the forces
    are untouched, so the iteration still converges to the exact equilibrium.
    """
    if floor <= 0:
        return Kl
    parts = components(law.dim)
    K = Kl.copy()
    k = law.stiffness
    for flag, idx in ((state.open, range(k.shape[1])), (state.sliding, parts["tangential"]),
                      (state.rolling, parts["rolling"]), (state.twisting, parts["twisting"])):
        if flag.any():
            for a in idx:
                K[flag, a, a] += floor * k[flag, a]
    return K


def linear_law(law: ContactLaw, packing: Packing, contacts: Contacts, watched=None) -> BoundLaw:
    """The linear springs of ``law`` (a linear stage's law), with no stiffness at the watched pairs."""
    bound = ContactLaw(law.springs).bind(packing, contacts)
    if watched is None or not np.any(watched):
        return bound
    k = bound.stiffness.copy()
    k[np.asarray(watched, bool)] = 0.0  # not a contact yet: a linear (tension) spring at a gap would pull it shut
    return replace(bound, stiffness=k)


def _frame_operator_parts(contacts: Contacts, frame: np.ndarray):
    """Values, rows and columns of ``L`` (COO order: the blocks of i, then those of j)."""
    Bi, Bj = contact_operator(contacts)
    C, m = contacts.n, Bi.shape[1]
    Li = np.einsum("cab,cbd->cad", frame, Bi)
    Lj = np.einsum("cab,cbd->cad", frame, Bj)
    rows = np.broadcast_to((np.arange(C)[:, None] * m + np.arange(m))[:, :, None], (C, m, m))
    cols_i = np.broadcast_to((contacts.i[:, None] * m + np.arange(m))[:, None, :], (C, m, m))
    cols_j = np.broadcast_to((contacts.j[:, None] * m + np.arange(m))[:, None, :], (C, m, m))
    return (np.concatenate([Li.ravel(), Lj.ravel()]), np.concatenate([rows.ravel(), rows.ravel()]),
            np.concatenate([cols_i.ravel(), cols_j.ravel()]))


def contact_frame_operator(contacts: Contacts, frame: np.ndarray, n_particles: int) -> sp.csr_matrix:
    """Sparse ``L`` with ``D_loc = L U``: the contacts' relative movements (eqns 1, 2) in their frames.

    Parameters
    ----------
    contacts : Contacts
    frame : ndarray, shape (C, m, m)
        ``R`` of each contact (``D_loc = R D``).
    n_particles : int

    Returns
    -------
    scipy.sparse.csr_matrix, shape (C * m, n_particles * m)
    """
    values, rows, cols = _frame_operator_parts(contacts, frame)
    m = frame.shape[1]
    return sp.csr_matrix((values, (rows, cols)), shape=(contacts.n * m, n_particles * m))


class _OperatorPattern:
    """The CSR structure of ``L`` and ``L^T`` for one set of pairs, and where each COO value goes in them.

    An updated geometry changes the values of ``L`` (frames and arms), never its pairs: writing them
    straight into the kept structure skips the COO -> CSR conversion (1e5 deposited disks: 0.6-1.0 s
    a step with it, on a shared machine).
    """

    def __init__(self, contacts: Contacts, frame: np.ndarray, n_particles: int):
        _, rows, cols = _frame_operator_parts(contacts, frame)
        m = frame.shape[1]
        marks = sp.csr_matrix((np.arange(1, rows.size + 1, dtype=np.float64), (rows, cols)),
                              shape=(contacts.n * m, n_particles * m))
        marks_t = marks.T.tocsr()
        self.shape = marks.shape
        self.L = (marks.indptr, marks.indices, marks.data.astype(np.int64) - 1)
        self.LT = (marks_t.indptr, marks_t.indices, marks_t.data.astype(np.int64) - 1)

    def operators(self, contacts: Contacts, frame: np.ndarray):
        """``L`` and ``L^T`` (CSR) of these pairs with this geometry's values."""
        values = _frame_operator_parts(contacts, frame)[0]
        (p, i, g), (pt, it, gt) = self.L, self.LT
        return (sp.csr_matrix((values[g], i, p), shape=self.shape),
                sp.csr_matrix((values[gt], it, pt), shape=self.shape[::-1]))


class StepSystem:
    """The kept particles, their contacts, the bound law, the tangent solver and the step iterations.

    Parameters
    ----------
    packing : Packing
        The whole packing.
    contacts : Contacts
    law : ContactLaw
    keep_rows : ndarray of int
        Rows of the particles that are solved (the others are left out).
    solver : str
        Back end of the symmetric solves (:mod:`grainpolar.solvers`).
    rtol : float
    max_iter : int
        Linear solves a step may take.
    iteration : {"merit", "newton", "modified"}
    floor : float
        Relative stiffness added in the solves to components that carry none.
    move_limit : float
        Largest movement of one update, as a fraction of the mean radius.
    krylov : bool, optional
        GMRES for the non-symmetric solves (default: above the direct crossover).
    watched : ndarray of bool, shape (C,), optional
        The contacts that are watched pairs (:func:`grainpolar.laws.gaps.with_watched_pairs`).
    """

    #: ``"small"``: the contacts' geometry of the packing as given, throughout; ``"updated"``: rebuilt at
    #: the moved packing after every converged step (:meth:`update_geometry`; the DEM's ``geometry``)
    geometry = "small"
    #: the movements and contact movements of the geometry ``L`` was built on (None: the packing's own, at U = 0)
    U_ref = D_ref = None
    #: the CSR structure of ``L`` kept for the updated geometry's values (:class:`_OperatorPattern`)
    _pattern = None
    #: viscous stabilization of the step being solved: a dashpot ``c`` on each component of each contact, shape
    #: (C, m) in the contact frame, so that the out-of-balance force is ``f_ext - L^T (F + c L (U - U_start))``
    #: (None: static equilibrium; ``solve_steps(stabilize=...)``)
    viscous = None

    def __init__(self, packing: Packing, contacts: Contacts, law: ContactLaw, keep_rows, solver, rtol, max_iter,
                 iteration, floor, move_limit=0.25, krylov=None, watched=None):
        self.keep_rows = keep_rows
        self.new_index = np.full(packing.n, -1)
        self.new_index[keep_rows] = np.arange(keep_rows.size)
        drop_c = (self.new_index[contacts.i] < 0) | (self.new_index[contacts.j] < 0)
        self.contacts_full = contacts.subset(~drop_c) if drop_c.any() else contacts
        self.packing = packing.subset(keep_rows) if keep_rows.size < packing.n else packing
        self.contacts = self.contacts_full.renumber(self.new_index) if keep_rows.size < packing.n else contacts
        self.watched = None if watched is None else np.asarray(watched, bool)[~drop_c]
        self.contact_law = law  # unbound: the pairs a grown network adds are bound by it (stepping.network)
        self.law = law.bind(self.packing, self.contacts, watched=self.watched)
        differs = self.law.isotropic_cones() if iteration == "merit" else None
        if differs:
            msg = (f"iteration 'merit' needs circular cones (ks = kt with friction, gs = gt with rolling), got {differs}; "
                   "use iteration='newton' for elliptical ones")
            raise ParameterError(msg)
        self.linear_law = linear_law(law, self.packing, self.contacts, self.watched)
        self.linear_only = law.linear
        self.active = self.law  # the law of the stage being solved
        self.ndof = dofs_per_particle(packing.dim)
        self.kept_dofs = (keep_rows[:, None] * self.ndof + np.arange(self.ndof)).ravel()
        self.solver = TangentSolver(self.contacts, self.packing.n, self.packing.centres, solver, krylov)
        self.rtol, self.max_iter, self.iteration, self.floor = rtol, max_iter, iteration, floor
        self.radii = self.packing.radii
        self.move = move_limit * float(self.radii.mean()) if self.radii.size else np.inf
        self.detached = np.zeros(self.packing.n, dtype=bool)
        self.L, self.LT = self._operator()
        self.distance0 = self.contacts.distance

    # --- evaluations -------------------------------------------------------------------------------------------
    def _operator(self):
        """Sparse ``L`` (C m x N m) with ``D_loc = L U``: eqns 1, 2 in the contact frame; ``B^T F = L^T F_loc``.

        Built once: the iterations evaluate the contacts' movements and the
        particles' internal forces a dozen times a solve, and a sparse product
        costs a fraction of the grouped sums of :func:`grainpolar.dem.out_of_balance`.
        """
        L = contact_frame_operator(self.contacts, self.law.frame, self.packing.n)
        return L, L.T.tocsr()

    def _tangent(self, local: np.ndarray) -> np.ndarray:
        """Contact tangents ``(C, m, m)`` as the tangent solver takes them: in global components."""
        return self.active.tangent_to_global(local)

    def _local(self, U):
        """Contact-frame relative movements ``(C, m)`` of the unknowns U (since the reference state).

        On an updated geometry (:meth:`update_geometry`) they are the movements at its
        reference plus those of ``U - U_ref`` on it.
        """
        if self.U_ref is None:
            return (self.L @ U).reshape(self.contacts.n, -1)
        return (self.L @ (U - self.U_ref)).reshape(self.contacts.n, -1) + self.D_ref

    def update_geometry(self, U: np.ndarray, total: np.ndarray) -> None:
        """Rebuild the contacts' geometry at the moved packing (``U``), from where the next step's movements count.

        The contacts keep their pairs, their state and their forces in their own frames; their normals,
        tangents, contact points and arms are those of the particles moved by ``U``, and so are the
        operator ``L`` and the tangents' arms.  A contact frame turns with its branch vector (a
        co-rotational update), so a rigid rotation of a loaded pair leaves its forces as they were
        instead of reading the turn as a stretch.  The contacts' relative movements ``total`` (at
        ``U``) become the reference the next movements add to.

        Parameters
        ----------
        U : ndarray, shape (N * ndof,)
            Movements of the solved particles since the start [length, rad].
        total : ndarray, shape (C, m)
            Contact-frame relative movements at ``U`` (the converged state's ``total``).
        """
        d = self.packing.dim
        centres = self.packing.centres + U.reshape(-1, self.ndof)[:, :d]
        self.contacts = self.contacts.moved(centres, self.radii)
        frame = contact_frames_of(self.contacts)
        for name in ("law", "linear_law"):
            law = getattr(self, name)
            new = replace(law, frame=frame)
            if self.active is law:
                self.active = new
            setattr(self, name, new)
        if self._pattern is None:
            self._pattern = _OperatorPattern(self.contacts, frame, self.packing.n)
        self.L, self.LT = self._pattern.operators(self.contacts, frame)
        self.solver.contacts = self.contacts
        D_ref = np.array(total, dtype=float, copy=True)
        # the normal movement from the distances themselves: summed from linearized steps it would read each step's
        # turn d_theta as a shortening of the branch by l d_theta^2 / 2 (a pair turned 90 degrees in 180 steps:
        # 7 times its preload's movement)
        D_ref[:, 0] = self.contacts.distance - self.distance0
        self.U_ref, self.D_ref = U.copy(), D_ref
        # the results' contacts (the whole packing's rows) are these in the same order: their geometry, not recomputed
        self.contacts_full = replace(self.contacts, i=self.contacts_full.i, j=self.contacts_full.j)

    def internal_forces(self, F_local):
        """Contact forces in global components ``(C, m)`` and ``B^T F`` at every kept DOF, from contact-frame forces."""
        return self.active.to_global(F_local), self.LT @ F_local.ravel()

    def evaluate(self, state_n: ContactState, U: np.ndarray):
        """State, forces, consistent tangent and ``B^T F`` at movements U from the converged state."""
        new, Kl = update_local(self.active, state_n, self._local(U) - state_n.total)
        F, P = self.internal_forces(new.forces)
        return new, F, Kl, P

    def out_of_balance(self, f_ext, P, U, start_U, free):
        """Out-of-balance force at the free DOFs (zero at the others), less the dashpots' of a stabilized step."""
        r = f_ext - P
        if self.viscous is not None:
            r = r - self.viscous_force(U, start_U)
        return np.where(free, r, 0.0)

    def dashpots(self, stabilize: float) -> np.ndarray:
        """Dashpots ``stabilize x k`` on each component of each contact, (C, m) [force/length / step, moment/rad / step].

        In proportion to the springs (the watched pairs' none, the detached contacts' none): a dashpot
        resists the contact's relative movement, not the particles' own, so a rigid or uniform movement
        (a sample compressed as a whole) carries no viscous force, as Rayleigh's stiffness-proportional damping.
        """
        return stabilize * self.linear_law.stiffness

    def viscous_force(self, U, start_U):
        """The dashpots' force ``L^T c L (U - U_start)`` at every DOF of a stabilized step (zeros without one), (n,)."""
        if self.viscous is None:
            return np.zeros(U.size)
        dD = (self.L @ (U - start_U)).reshape(self.contacts.n, -1)
        return self.LT @ (self.viscous * dD).ravel()

    def _damped(self, K):
        """Contact-frame tangents ``(C, m, m)`` with the dashpots of a stabilized step on their diagonal."""
        if self.viscous is None:
            return K
        K = K.copy()
        idx = np.arange(K.shape[1])
        K[:, idx, idx] += self.viscous
        return K

    @staticmethod
    def relative(r, P, f_ext, free):
        """Out-of-balance force at the free DOFs over the load scale (the larger of |f_ext| and |B^T F|)."""
        res = float(np.linalg.norm(r[free]))
        scale = max(float(np.linalg.norm(f_ext)), float(np.linalg.norm(P)))
        return res / scale if scale > 0 else 0.0

    def _movement(self, du):
        """Per-particle size of an update: max of |u| and |w| r [length], shape (N,)."""
        d = self.packing.dim
        x = du.reshape(-1, self.ndof)
        u = np.sqrt(np.einsum("pa,pa->p", x[:, :d], x[:, :d]))
        w = np.sqrt(np.einsum("pa,pa->p", x[:, d:], x[:, d:])) * self.radii
        return np.maximum(u, w)

    def _limit(self, du):
        """The update scaled down so that no particle moves more than ``move``.

        Not for the linear law: its solve is exact, and a tall packing settles by many radii under its
        weight (a 1e6-disk MFEM run spent 30 minutes in capped updates of its linear gravity step).
        """
        if not du.size or self.active is self.linear_law or self.linear_only:
            return du
        size = self._movement(du)
        if not size.max() > self.move:
            return du
        return du * (self.move / float(size.max()))

    def _runaway(self, U, start_U, free):
        """Raise Runaway naming the particles that moved more than half their radius in this step.

        Only the free DOFs count: a particle carried by a prescribed movement (a footing's step of more
        than half a radius) is not falling, and detaching it left the footing pushing nothing.
        """
        far = self._movement(np.where(free, U - start_U, 0.0)) > 0.5 * self.radii
        if far.any():
            rows = self.keep_rows[np.flatnonzero(far)]
            listed = ", ".join(str(int(r)) for r in rows[:8]) + (" ..." if rows.size > 8 else "")
            msg = (f"{rows.size} particle(s) moved more than half their radius in one step (rows {listed}): no "
                   "static equilibrium holds them on their contacts (a mechanism)")
            raise Runaway(msg, rows, np.flatnonzero(far))

    def runaway_of(self, rows: np.ndarray, msg: str) -> Runaway:
        """A Runaway of the given rows (of the whole packing) for :meth:`detach`, with its reason."""
        rows = np.asarray(rows, dtype=np.int64)
        return Runaway(msg, rows, self.new_index[rows])

    def _stalled(self, r, rel):
        """Raise Runaway for the few particles that hold all of a stalled iteration's out-of-balance force.

        A particle at the free surface whose contacts sit at a kink of the law (a normal force of almost
        nothing, rolling on its limit) can make Newton's trial points flip those contacts back and forth
        while the iterate stays where it is: measured at 1e4 deposited disks, three surface particles far
        from the footing held the whole out-of-balance (3.4e-6) through 300 solves.  They are taken as a
        local mechanism (detached like a falling particle); a stall spread over many particles is left to
        the step cutting.
        """
        size = np.abs(r).reshape(-1, self.ndof).max(axis=1)
        hot = np.flatnonzero(size > STALL_SHARE * size.max()) if size.size else size
        if not 0 < hot.size <= STALL_PARTICLES:
            return
        rows = self.keep_rows[hot]
        listed = ", ".join(str(int(k)) for k in rows)
        msg = (f"{hot.size} particle(s) hold the whole out-of-balance force ({rel:.1e}) and the iterations made no "
               f"progress for {STALL_SOLVES} solves (rows {listed}): their contacts cycle between states at a kink "
               "of the contact law, no static equilibrium is found for them (a local mechanism)")
        raise Runaway(msg, rows, hot)

    def detach(self, kept: np.ndarray, held: np.ndarray | None = None) -> np.ndarray:
        """Take particles (kept indices) out of the model: their contacts carry nothing from now on.

        Particles left with no contact that carries anything go with them, and
        so do the groups of particles left joined only to each other whose
        prescribed DOFs (``held``) leave a rigid-body movement free: no contact
        resists it, and the next tangent would be singular.  Measured at the
        law's switch-on on 1e5 deposited disks: 937 loose particles detached,
        then SuperLU found the tangent exactly singular; and in the full strip
        footing's free-rolling switch-on, a pair left joined to each other,
        one of them on the right side (``ux`` held), free to move up and down.

        Parameters
        ----------
        kept : ndarray of int
            Particles to take out (indices of the solved particles).
        held : ndarray of bool, shape (N * ndof,), optional
            The DOFs prescribed in the step being solved; a group is held when
            they stop all its rigid-body movements (:meth:`_held_groups`).
            Default: every group is.

        Returns
        -------
        ndarray of bool, shape (C,)
            The contacts taken out (the caller fixes the particles' DOFs, ``detached``).
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.packing.n
        gone = self.detached.copy()
        gone[kept] = True
        held_dofs = None if held is None else np.asarray(held, bool)
        while True:
            cut = gone[self.contacts.i] | gone[self.contacts.j]
            live = np.bincount(self.contacts.i[~cut], minlength=n) + np.bincount(self.contacts.j[~cut], minlength=n)
            lone = ~gone & (live == 0)  # free DOFs with no stiffness
            if held is not None:
                i, j = self.contacts.i[~cut], self.contacts.j[~cut]
                graph = coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n, n))
                _, label = connected_components(graph, directed=False)
                lone |= ~gone & ~self._held_groups(label, held_dofs & ~np.repeat(gone, self.ndof))[label]
            if not lone.any():
                break
            gone |= lone
        for name in ("law", "linear_law"):
            law = getattr(self, name)
            k = law.stiffness.copy()
            k[cut] = 0.0
            new = replace(law, stiffness=k)
            if self.active is law:
                self.active = new
            setattr(self, name, new)
        self.detached |= gone
        return cut

    def _held_groups(self, label: np.ndarray, held: np.ndarray) -> np.ndarray:
        """Whether the prescribed DOFs ``held`` (N * ndof,) stop every rigid-body movement of each group ``label``.

        A group's rigid movements are stopped when the rows of its rigid-body modes at its prescribed DOFs
        have full rank (3 in 2D, 6 in 3D); lever arms are taken from the group's centre over its size, so
        the test does not depend on where the group lies.  Shape (groups,) bool.
        """
        n, m = self.packing.n, self.ndof
        groups = int(label.max()) + 1 if n else 0
        count = np.bincount(label, minlength=groups)
        centre = np.stack([np.bincount(label, weights=x, minlength=groups) for x in self.packing.centres.T], 1)
        centre /= np.maximum(count, 1)[:, None]
        arm = self.packing.centres - centre[label]
        size = np.sqrt(np.bincount(label, weights=np.einsum("pa,pa->p", arm, arm), minlength=groups)
                       / np.maximum(count, 1))
        size = np.maximum(size, self.radii.mean() if n else 1.0)
        modes = rigid_body_modes(arm / size[label][:, None], np.zeros(arm.shape[1]))  # (N m, m)
        dof = np.flatnonzero(held)
        gram = np.zeros((groups, m, m))
        np.add.at(gram, label[dof // m], np.einsum("ka,kb->kab", modes[dof], modes[dof]))
        stopped = np.zeros(groups, dtype=bool)
        some = np.flatnonzero(np.bincount(label[dof // m], minlength=groups) >= m)
        if some.size:
            g = gram[some]
            scale = np.trace(g, axis1=1, axis2=2)[:, None]
            stopped[some] = np.linalg.eigvalsh(g)[:, 0] > 1e-9 * scale[:, 0]
        return stopped

    def step(self, start: Converged, f_ext: np.ndarray, cm: np.ndarray, uc: np.ndarray, guess=None) -> Converged:
        """Equilibrium with ``f_ext`` and ``U[cm] = uc[cm]``, from the converged ``start``.

        ``guess`` (merit iteration): movements to start the iterations from
        (e.g. the last step's increment extrapolated); the start is kept when
        its out-of-balance force is the smaller.
        """
        try:
            if self.iteration == "merit":
                return self._step_merit(start, f_ext, cm, uc, guess)
            return self._step_newton(start, f_ext, cm, uc)
        except SingularSystemError as exc:
            raise StepFailed(str(exc)) from exc

    # --- scheme "merit" ---------------------------------------------------------------------------------------
    def _frozen(self, state_n, U, g, f_ext, free, floor=0.0, start_U=None):
        E, Fl, H, flags = frozen_potential(self.active, state_n, self._local(U), g, floor)
        _, P = self.internal_forces(Fl)
        pi = float(E.sum()) - float(f_ext[free] @ U[free])
        if self.viscous is not None:  # the dashpots' potential: convex, its gradient L^T c L (U - U_start)
            dD = (self.L @ (U - start_U)).reshape(self.contacts.n, -1)
            pi += 0.5 * float(np.einsum("ca,ca->", self.viscous, dD * dD))
        return pi, P, H, flags

    def _search(self, state_n, U, du, r, g, f_ext, free, pi, min_alpha, rel=None, start_U=None):
        """Backtracking (Armijo) on the frozen potential along du: (trial, alpha, evaluation), or (None, 0, None).

        With ``rel`` (the iterate's relative out-of-balance), the full step is
        taken at once when it halves the true out-of-balance force: near the
        solution the frozen potential is not the true problem's, and Armijo on
        it would cut the quadratic steps of Newton's method.  The full step's
        :meth:`evaluate` is returned with it, for the next iteration to start
        from (None for a shorter step); below ``min_alpha``:
        ``(None, 0.0, None)``.
        """
        slope = float(r @ du)
        if not slope > 0:
            return None, 0.0, None
        evaluation = None
        if rel is not None:
            trial = U + du
            evaluation = self.evaluate(state_n, trial)
            P = evaluation[3]
            if self.relative(self.out_of_balance(f_ext, P, trial, start_U, free), P, f_ext, free) <= 0.5 * rel:
                return trial, 1.0, evaluation
        alpha = 1.0
        while alpha >= min_alpha:
            trial = U + alpha * du
            pi_t = self._frozen(state_n, trial, g, f_ext, free, start_U=start_U)[0]
            if pi_t <= pi - 1e-4 * alpha * slope + 1e-12 * abs(pi):
                return trial, alpha, evaluation if alpha == 1.0 else None  # U + 1.0 du is U + du, bit for bit
            alpha *= 0.5
        return None, 0.0, None

    def _step_merit(self, start, f_ext, cm, uc, guess=None):
        """Newton on the consistent tangent, with the frozen potential at each iterate as merit function.

        The frozen-cap potential with the caps of the current iterate has the
        iterate's true forces as gradient, so the Newton direction is tried on
        it first; where it is no descent direction, or the line search cuts it
        below 1/16, the frozen Hessian's direction (always a descent direction)
        is taken instead.  The stiffness added to the components that carry
        none (the floor) adapts as in Levenberg-Marquardt: x1000 (up to 1e-2 of
        the springs) after an update that had to be capped or cut, /10 (down to
        ``floor``) after a full one; it changes the path, never the equilibrium.
        """
        free = ~cm
        U = start.U.copy()
        U[cm] = uc[cm]
        evaluation = None  # that of U where it was already evaluated (the start chosen, a search's full step)
        if guess is not None:
            G = np.where(cm, uc, guess)
            rel_of, evaluated = [], []
            for V in (U, G):
                evaluated.append(self.evaluate(start.state, V))
                P = evaluated[-1][3]
                rel_of.append(self.relative(self.out_of_balance(f_ext, P, V, start.U, free), P, f_ext, free))
            pick = int(rel_of[1] < rel_of[0])
            U, evaluation = (U, G)[pick], evaluated[pick]
        solves = 0
        reg = self.floor
        refresh = True
        best, best_at = np.inf, 0
        while True:
            new, F, Kl, P = self.evaluate(start.state, U) if evaluation is None else evaluation
            r = self.out_of_balance(f_ext, P, U, start.U, free)
            rel = self.relative(r, P, f_ext, free)
            if not np.isfinite(rel):
                raise StepFailed("the out-of-balance force is not finite")
            if rel <= self.rtol:
                return Converged(U, new, F, P, solves, rel)
            if solves >= self.max_iter:
                self._runaway(U, start.U, free)
                msg = f"the iterations did not converge (relative out-of-balance {rel:.2e} after {solves} solves)"
                raise StepFailed(msg)
            if rel < 0.99 * best:
                best, best_at = rel, solves
            elif solves - best_at >= STALL_SOLVES:
                self._stalled(r, rel)
            g = caps(self.active, new.forces[:, 0], ~new.open)
            pi, Pt, H, flags = self._frozen(start.state, U, g, f_ext, free, reg, start.U)
            krylov = self.solver.krylov
            if krylov and refresh:  # GMRES's preconditioner: the V-cycle of the frozen Hessian
                self.solver.precondition(self._tangent(self._damped(H)), cm)
                refresh = False
            # (an elastic predictor for the first solve of a step was measured: 30-90 % more solves)
            rhs = self._factor(new, Kl, cm, r, floor=reg)
            raw = self.solver.solve(rhs)
            refresh = self.solver.last_iterations > self.solver.REFRESH
            du = self._limit(raw)
            capped = du is not raw
            solves += 1
            trial, alpha, evaluation = self._search(start.state, U, du, r, g, f_ext, free, pi, 1.0 / 16, rel, start.U)
            if trial is None:
                if krylov:
                    if refresh:
                        self.solver.precondition(self._tangent(self._damped(H)), cm)
                        refresh = False
                    raw = self.solver.solve_preconditioner(self.solver.rhs(r))
                else:
                    rhs = self.solver.factor(self._tangent(self._damped(H)), True, cm, r)
                    raw = self.solver.solve(rhs)
                du = self._limit(raw)
                capped = capped or du is not raw
                solves += 1
                trial, alpha, evaluation = self._search(start.state, U, du, r, g, f_ext, free, pi, 1e-8, start_U=start.U)
                if trial is None:
                    trial = U + du * 1e-8
            # measured on lattice footings (benchmarks/stepping_iterations.py): x1000 up to 1e-2 beats x10 and x100
            reg = min(1e3 * reg, 1e-2) if (capped or alpha < 1.0) else max(self.floor, 0.1 * reg)
            U = trial
            if capped:  # still moving at the cap: a particle already past half its radius is falling (a mechanism),
                self._runaway(U, start.U, free)  # said now, not after max_iter solves (1e4 disks: 80 solves a fall)

    # --- schemes "newton" and "modified" -------------------------------------------------------------------------
    def _factor(self, new, Kl, cm, r, du_c=None, floor=None):
        symmetric = not (new.sliding.any() or new.rolling.any() or new.twisting.any())
        Kg = self._tangent(self._damped(_floor(self.active, new, Kl, self.floor if floor is None else floor)))
        return self.solver.factor(Kg, symmetric, cm, r, du_c)

    def _step_newton(self, start, f_ext, cm, uc):
        """Newton iterations with the consistent tangent from ``start``."""
        free = ~cm
        U = start.U.copy()
        # predictor: the tangent of the converged state, the load increment and the prescribed increment
        new, F, Kl, P = self.evaluate(start.state, U)
        du_c = np.where(cm, uc - U, 0.0)
        rhs = self._factor(new, Kl, cm, f_ext - P, du_c)
        du0 = self.solver.solve(rhs)
        U = U + self._limit(du0)
        U[cm] = uc[cm]
        first = None
        du = None
        last = np.inf
        for it in range(1, self.max_iter + 1):
            new, F, Kl, P = self.evaluate(start.state, U)
            r = f_ext - P
            rel = self.relative(r, P, f_ext, free)
            if du is not None and not rel < last:
                # backtracking on the out-of-balance norm: the active sets of the cones may chatter
                alpha = 1.0
                while not rel < last and alpha > 1.0 / 64:
                    alpha *= 0.5
                    U = U - alpha * du
                    new, F, Kl, P = self.evaluate(start.state, U)
                    r = f_ext - P
                    rel = self.relative(r, P, f_ext, free)
            if not np.isfinite(rel):
                raise StepFailed("the out-of-balance force is not finite")
            if rel <= self.rtol:
                return Converged(U, new, F, P, it, rel)
            first = rel if first is None else first
            if it == self.max_iter or (it > 3 and rel > 1e3 * first):
                self._runaway(U, start.U, free)
                raise StepFailed(f"Newton did not converge (relative out-of-balance {rel:.2e} after {it} iterations)")
            last = rel
            if self.iteration == "newton":
                rhs = self._factor(new, Kl, cm, r)
            else:
                rhs = self.solver.rhs(r)
            du = self._limit(self.solver.solve(rhs))
            U = U + du
        raise StepFailed("Newton did not converge")  # pragma: no cover
