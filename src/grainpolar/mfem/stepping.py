"""MFEM with sliding, opening and rolling contacts: the stepping solver on nodal unknowns.

The same contact laws, per-contact state, iterations, stages, step cutting and
energies as the stepping DEM (:mod:`grainpolar.stepping`): only the map from
the unknowns to the contacts' relative movements changes,
``D_loc = L U_nodes``, and with it the internal forces ``L^T F_loc`` and the
tangent ``L^T K_t L``.

* ``interpolated``: ``L = L_DEM T``, the DEM's contacts moved by the
  interpolated particle movements (eqn 53); the tangent is ``T^T K_t T``.
* ``affine`` (the paper's): every contact seen from each of its particles (an
  *incidence*), moved by the strain and curvature at that particle,
  ``D = L^c B(x_a) U_e`` (eqns 19-22), with half the springs, so that the
  linear case is eqn 58 exactly: ``sum_a V^a B^T A^a B`` with
  ``A^a = (1/2V^a) sum_c L^T K L`` (eqn 36); with the law each incidence
  slides, opens and rolls on its own, and the element tangent is eqn 58 with
  each particle's tangent tensor from its incidences' current tangents.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from .._grouping import segment_products
from .._validate import one_of
from ..assembly import block_pattern
from ..boundary import PointLoad, PressureLoad, load_vector, side_axis
from ..contacts import Contacts, contact_frames
from ..errors import MeshError, ParameterError, SingularSystemError
from ..kinematics import dofs_per_particle
from ..laws import ContactLaw, components
from ..micropolar import fabric_operator, particle_stresses
from ..packing import Packing
from ..solvers import PreparedSolver
from ..stepping.iteration import StepSystem, contact_frame_operator, linear_law
from ..stepping.solve import DEFAULT_MAX_ITER, contact_network, run_stages
from ..stepping.space import Space
from ..stepping.stages import GravityLoad, checked_stages, gravity_vector
from ..stepping.system import assemble_tangent
from .loads import pressure_load_vector
from .locate import locate
from .mesh import Mesh
from .stiffness import (
    assemble_elements,
    deficient_elements,
    element_pattern,
    interpolation_matrix,
    strain_operator,
)
from .supports import side_node_constraints

__all__ = ["MfemStepSystem", "NodalSpace", "SoftElementWarning", "incidence_contacts", "mfem_step_system", "solve_mfem_steps"]

log = logging.getLogger(__name__)


class SoftElementWarning(UserWarning):
    """An element's particle sums lost rank as its contacts slid or opened."""


def incidence_contacts(contacts: Contacts) -> Contacts:
    """Every contact seen from each of its particles: ``(i, j)`` and then ``(j, i)`` (normal, branch, arms swapped).

    Returns
    -------
    Contacts
        2C incidences; incidence ``c`` and ``C + c`` are contact ``c`` from ``i`` and from ``j``.
    """
    flipped = -contacts.normal
    tangents = contact_frames(flipped) if contacts.n else contacts.tangents
    cat = np.concatenate
    return Contacts(
        i=cat([contacts.i, contacts.j]), j=cat([contacts.j, contacts.i]),
        branch=cat([contacts.branch, -contacts.branch]), distance=cat([contacts.distance, contacts.distance]),
        normal=cat([contacts.normal, flipped]), tangents=cat([contacts.tangents, tangents]),
        gap=cat([contacts.gap, contacts.gap]), point=cat([contacts.point, contacts.point]),
        arm_i=cat([contacts.arm_i, contacts.arm_j]), arm_j=cat([contacts.arm_j, contacts.arm_i]),
    )


def _dirichlet(K: sp.spmatrix, constrained: np.ndarray, r: np.ndarray, du_c: np.ndarray | None):
    """``K`` with the prescribed rows and columns replaced by a scaled identity, and the right-hand side.

    The solve then gives ``du_c`` at the prescribed unknowns and, at the free
    ones, the answer to ``K_ff dU_f = r_f - K_fc du_c``.
    """
    K = K.tocsr()
    free = (~constrained).astype(float)
    du = np.zeros(constrained.size) if du_c is None else np.where(constrained, du_c, 0.0)
    scale = float(np.abs(K.diagonal()).max()) or 1.0
    rhs = np.where(constrained, scale * du, r - K @ du)
    Df = sp.diags(free)
    return (Df @ K @ Df + sp.diags(np.where(constrained, scale, 0.0))).tocsc(), rhs


class NodalTangentSolver:
    """``K_t dU = r`` on the nodal unknowns, every tangent factored by SuperLU (MFEM's systems are small).

    Parameters
    ----------
    assemble : callable
        ``assemble(tangent (C, m, m) in the contact frames, symmetric) -> sparse (n, n)``.
    """

    krylov = False
    REFRESH = 30

    def __init__(self, assemble):
        self.assemble = assemble
        self.factorizations = 0
        self.last_iterations = 0
        self.lu = None

    def factor(self, tangent, symmetric, constrained, r, du_c=None):
        K = self.assemble(tangent, symmetric)
        K, rhs = _dirichlet(K, constrained, r, du_c)
        self.constrained = constrained
        self.lu = PreparedSolver(K, "superlu", 2, None, 1e-12)
        self.factorizations += 1
        return rhs

    def rhs(self, r):
        return np.where(self.constrained, 0.0, r)

    def solve(self, rhs):
        x, _ = self.lu.solve(rhs)
        if not np.all(np.isfinite(x)):
            msg = "the solve of the nodal tangent system gave NaN or infinite movements"
            raise SingularSystemError(msg)
        return x


class MfemStepSystem(StepSystem):
    """The step iterations of :class:`~grainpolar.stepping.iteration.StepSystem` on MFEM's nodal unknowns.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    law : ContactLaw
    mesh : Mesh
    cell, shape, dshape : ndarray
        Element, shape functions ``(N, nen)`` and their physical gradients
        ``(N, nen, d)`` at each particle centre.
    kinematics : {"affine", "interpolated"}
    rotation : bool
    rtol, max_iter, iteration, floor, move_limit
        As for :class:`StepSystem`.
    watched : ndarray of bool, shape (C,), optional
        The contacts that are watched pairs (:func:`grainpolar.laws.gaps.with_watched_pairs`).
    """

    def __init__(self, packing: Packing, contacts: Contacts, law: ContactLaw, mesh: Mesh, cell, shape, dshape,
                 kinematics: str, rotation: bool, rtol, max_iter, iteration, floor, move_limit=0.25, watched=None):
        d = packing.dim
        self.packing, self.mesh, self.kinematics, self.rotation = packing, mesh, kinematics, rotation
        self.contacts_full = contacts
        self.nd_full = dofs_per_particle(d)
        self.ndof = self.nd_full if rotation else d
        M = mesh.num_nodes
        T = interpolation_matrix(mesh.cells[cell], shape, M, self.nd_full)
        node_dofs = (np.arange(M)[:, None] * self.nd_full + np.arange(self.ndof)).ravel()
        self.T = (T if rotation else T[:, node_dofs]).tocsr()
        self.cell = cell
        solved = incidence_contacts(contacts) if kinematics == "affine" else contacts
        self.contacts = solved
        if watched is not None:  # the incidences of a watched pair are watched
            watched = np.asarray(watched, bool)
            watched = np.concatenate([watched, watched]) if kinematics == "affine" else watched
        self.watched = watched
        self.law = law.bind(packing, solved, watched=watched)
        self.linear_law = linear_law(law, packing, solved, watched)
        self.linear_only = law.linear
        if kinematics == "affine":  # each incidence carries half the contact: sum_a V^a A^a has (1/2) L^T K L
            self.law = replace(self.law, stiffness=0.5 * self.law.stiffness)
            self.linear_law = replace(self.linear_law, stiffness=0.5 * self.linear_law.stiffness)
        differs = self.law.isotropic_cones() if iteration == "merit" else None
        if differs:
            msg = (f"iteration 'merit' needs circular cones (ks = kt with friction, gs = gt with rolling), got {differs}; "
                   "use iteration='newton' for elliptical ones")
            raise ParameterError(msg)
        self.active = self.law
        self.rtol, self.max_iter, self.iteration, self.floor = rtol, max_iter, iteration, floor
        # a node moves with the particles around it: the size of their updates is measured on the mean radius
        self.radii = np.full(M, float(packing.radii.mean()) if packing.n else 1.0)
        self.move = move_limit * float(self.radii[0])
        m = self.nd_full
        if kinematics == "affine":
            # D_loc,c = M_c B(x_a) U_e with M_c = R_c L^c: incidence c's contact-frame movement from the strain and
            # curvature at its particle a, which eqns 19-20 give from the element's DOFs
            self.B = strain_operator(shape, dshape, rotation)  # (N, ncomp, ne)
            self.M = np.matmul(self.law.frame, fabric_operator(solved.branch, solved.arm_j))  # (2C, m, ncomp)
            Gl = np.matmul(self.M, self.B[solved.i])  # (2C, m, ne)
            nodes = mesh.cells[cell[solved.i]]  # (2C, nen)
            cols = (nodes[:, :, None] * self.ndof + np.arange(self.ndof)).reshape(solved.n, -1)
            rows = np.broadcast_to((np.arange(solved.n)[:, None] * m + np.arange(m))[:, :, None], Gl.shape)
            L = sp.csr_matrix((Gl.ravel(), (rows.ravel(), np.broadcast_to(cols[:, None, :], Gl.shape).ravel())),
                              shape=(solved.n * m, M * self.ndof))
            del Gl
            if "pattern" not in mesh._cache:
                mesh._cache["pattern"] = element_pattern(mesh.cells, M)
            assemble = self._assemble_affine
        else:
            L = (contact_frame_operator(solved, self.law.frame, packing.n) @ self.T).tocsr()
            self.pattern = block_pattern(solved.i, solved.j, packing.n)
            assemble = self._assemble_interpolated
        self.L, self.LT = L, L.T.tocsr()
        self.solver = NodalTangentSolver(assemble)

    def _tangent(self, local: np.ndarray) -> np.ndarray:
        """The nodal solver assembles from the contact-frame tangents (the affine kinematics without rotating
        them to global components at all)."""
        return local

    def element_tangents(self, local: np.ndarray) -> np.ndarray:
        """Element tangents (eqn 58), shape (E, ne, ne), from the incidences' contact-frame tangents ``(2C, m, m)``.

        Each particle's tangent tensor ``sum_c M_c^T K_c M_c`` (``2 V^a A^a`` of eqn 36 with the current
        tangents), then ``sum_a B_a^T (2 V^a A^a) B_a`` over the element's particles.
        """
        A = segment_products(self.contacts.i, self.M, np.matmul(local, self.M), self.packing.n)
        return segment_products(self.cell, self.B, np.matmul(A, self.B), self.mesh.num_cells)

    def _assemble_affine(self, tangent, symmetric):
        Ce = self.element_tangents(tangent)
        K, _ = assemble_elements(self.mesh.cells, Ce, self.mesh.num_nodes, self.ndof, self.mesh._cache["pattern"])
        return K

    def _assemble_interpolated(self, tangent, symmetric):
        Kp = assemble_tangent(self.pattern, self.contacts, self.active.tangent_to_global(tangent), symmetric).tocsr()
        return (self.T.T @ (Kp @ self.T)).tocsr()

    def _runaway(self, U, start_U, free):
        """Nodes have no mechanism to detach: a step that does not converge is cut."""

    def _stalled(self, r, rel):
        """Nor a stall: the iterations go on to max_iter, then the step is cut."""

    def soft_elements(self, state) -> np.ndarray:
        """Elements (affine kinematics) whose stiffness from the contacts that still carry it has zero modes
        beyond the rigid ones: each incidence's springs less the open ones (all), the sliding (shear), rolling
        and twisting ones, shape (k,) int."""
        if self.kinematics != "affine":
            return np.zeros(0, dtype=np.int64)
        k = self.active.stiffness * ~state.open[:, None]
        comp = components(self.packing.dim)
        for flags, part in ((state.sliding, "tangential"), (state.rolling, "rolling"), (state.twisting, "twisting")):
            if comp[part]:
                k[np.ix_(flags, comp[part])] = 0.0
        local = np.zeros(k.shape + (k.shape[1],))
        idx = np.arange(k.shape[1])
        local[:, idx, idx] = k
        Ce = self.element_tangents(local)
        bad, _ = deficient_elements(Ce, self.mesh.nodes[self.mesh.cells], self.rotation)
        return bad


class NodalSpace(Space):
    """MFEM's unknowns for the stage driver: nodal ``(u[, w])``; supports and footing on mesh nodes.

    Side supports hold the nodes of that side; the footing moves the nodes
    of its side within its interval; pressures are integrated on element
    sides (eqn 59), point loads and gravity reach the nodes by ``T^T``.
    """

    def __init__(self, packing: Packing, system: MfemStepSystem):
        self.packing, self.system = packing, system
        self.mesh = system.mesh
        self.ndof = system.ndof
        self.n = self.mesh.num_nodes * self.ndof
        self.soft: list[dict] = []
        self.soft_seen = np.zeros(0, dtype=np.int64)

    def loads(self, stage) -> np.ndarray:
        p = self.packing
        on_particles = np.zeros(p.n * self.system.nd_full)
        point = [ld for ld in stage.loads if isinstance(ld, PointLoad)]
        if point:
            on_particles += load_vector(p, point)
        for ld in stage.loads:
            if isinstance(ld, GravityLoad):
                on_particles += gravity_vector(p, ld)
        # T keeps every particle DOF (rotations zero without rotation)
        return pressure_load_vector(self.mesh, p, stage.loads, self.ndof) + self.system.T.T @ on_particles

    def _footing_nodes(self, footing) -> np.ndarray:
        nodes = self.mesh.side_nodes(footing.side)
        iv, iv2 = PressureLoad(footing.side, 1.0, footing.start, footing.stop, footing.start2, footing.stop2).interval(
            self.packing)
        _, _, tang = side_axis(footing.side, self.packing.dim)
        x = self.mesh.nodes[nodes]
        tol = 1e-9 * float(np.ptp(self.mesh.nodes, axis=0).max())
        keep = (x[:, tang[0]] >= iv[0] - tol) & (x[:, tang[0]] <= iv[1] + tol)
        if iv2 is not None and len(tang) > 1:
            keep &= (x[:, tang[1]] >= iv2[0] - tol) & (x[:, tang[1]] <= iv2[1] + tol)
        if not keep.any():
            msg = f"footing: no mesh node on side {footing.side!r} within {iv}"
            raise MeshError(msg)
        return nodes[keep]

    def constraints(self, stage, U):
        d, ndof = self.packing.dim, self.ndof
        cm = np.zeros(self.n, dtype=bool)
        target = np.zeros(self.n)
        for s in stage.supports:
            if s.particles is not None:
                msg = "MFEM stepping: supports act on mesh nodes by side; a support by particle rows is not supported"
                raise ParameterError(msg)
            dofs, vals = side_node_constraints(self.mesh, s, ndof, d)
            cm[dofs] = True
            target[dofs] = vals
        footing = None
        if stage.footing is not None:
            ft = stage.footing
            if ft.particles is not None:
                msg = "MFEM stepping: the footing acts on mesh nodes by side and interval, not on particle rows"
                raise ParameterError(msg)
            axis, sign, _ = side_axis(ft.side, d)
            nodes = self._footing_nodes(ft)
            dofs, delta = ft.prescribed(nodes, d, ndof)
            cm[dofs] = True
            target[dofs] = U[dofs] + delta
            footing = (nodes * ndof + axis, sign)
        return cm, target, footing

    def fixed(self) -> np.ndarray:
        return np.zeros(self.n, dtype=bool)

    def after_step(self, step: int, stage: int, load_factor: float, state) -> None:
        """Warn once per element when its particle sums lose rank (contacts sliding, opening, rolling)."""
        bad = self.system.soft_elements(state)
        new = np.setdiff1d(bad, self.soft_seen)
        if new.size:
            self.soft_seen = np.union1d(self.soft_seen, new)
            self.soft.append({"step": step, "stage": stage, "load_factor": load_factor, "elements": new.tolist()})
            listed = ", ".join(str(int(e)) for e in new[:8]) + (" ..." if new.size > 8 else "")
            warnings.warn(f"stage {stage}, step {step} (load factor {load_factor:.6g}): {new.size} element(s) lost "
                          f"rank as their contacts slid, opened or rolled (elements {listed}); the nodal tangent is "
                          "held by the floor stiffness there", SoftElementWarning, stacklevel=2)

    def max_detached(self) -> int:
        return 0

    def movements(self, U: np.ndarray) -> np.ndarray:
        """Particle movements ``(N, nd)`` interpolated from the nodes (eqn 53); rotations zero without rotation."""
        return (self.system.T @ U).reshape(self.packing.n, -1)

    def contact_forces(self, F: np.ndarray) -> np.ndarray:
        """Forces on particle ``i`` of every contact ``(C, nd)``: the affine kinematics' two halves added."""
        if self.system.kinematics != "affine":
            return F
        C = self.system.contacts_full.n
        return F[:C] - F[C:]


def mfem_step_system(packing: Packing, contacts: Contacts, law: ContactLaw, mesh: Mesh, kinematics: str = "affine",
                     rotation: bool = True, rtol: float = 1e-8, max_iter: int = DEFAULT_MAX_ITER, iteration: str = "merit",
                     tangent_floor: float = 1e-9, watched=None) -> MfemStepSystem:
    """The particles located in the mesh (no element empty) and the :class:`MfemStepSystem` on them."""
    cell, xi = locate(mesh, packing.centres)
    counts = np.bincount(cell, minlength=mesh.num_cells)
    if np.any(counts == 0):
        e = int(np.flatnonzero(counts == 0)[0])
        msg = f"{int(np.sum(counts == 0))} element(s) hold no particle (first: element {e}): the stiffness is singular"
        raise MeshError(msg)
    shape = mesh.element.shape(xi)
    dshape = mesh.physical_grad(cell, xi)
    return MfemStepSystem(packing, contacts, law, mesh, cell, shape, dshape, kinematics, rotation, rtol, max_iter,
                          iteration, tangent_floor, watched=watched)


def solve_mfem_steps(packing: Packing, contacts: Contacts, law: ContactLaw, mesh: Mesh, stages,
                     kinematics: str = "affine", rotation: bool = True, rtol: float = 1e-8, max_iter: int = DEFAULT_MAX_ITER,
                     tangent_floor: float = 1e-9, iteration: str = "merit", keep_movements: bool = False,
                     progress=None, watched=None):
    """MFEM with a nonlinear contact law along stages of load steps.

    Parameters
    ----------
    packing, contacts, law, stages
        As for :func:`grainpolar.stepping.solve_steps` (supports by side act
        on the mesh nodes of that side, the footing on the nodes of its side
        within its interval).
    mesh : Mesh
        Covers every particle centre; no element may be empty.
    kinematics : {"affine", "interpolated"}
    rotation : bool
        False: ``mfem-no-rotation`` (nodal rotations removed).
    rtol, max_iter, tangent_floor, iteration, keep_movements, progress, watched
        As for :func:`grainpolar.stepping.solve_steps` (with ``law.reach > 0`` and no ``watched``,
        the pairs within the reach are joined to the contacts here: ``extra["network"]``, ``extra["watched"]``).

    Returns
    -------
    SteppingResult
        ``movements`` are the particle movements interpolated from the nodes;
        ``forces`` the contact forces (affine: the sum of the two incidences'
        halves); ``extra`` holds ``nodal`` (M, ndof), ``stresses`` (particle
        stresses from those forces) and ``soft_elements`` (step -> elements).
    """
    t_start = time.perf_counter()
    one_of(kinematics, "kinematics", ("affine", "interpolated"))
    one_of(iteration, "iteration", ("merit", "newton"))
    if mesh.dim != packing.dim:
        msg = f"the mesh is {mesh.dim}D but the packing is {packing.dim}D"
        raise MeshError(msg)
    stages = checked_stages(stages)
    contacts, watched = contact_network(packing, contacts, law, watched)
    sysm = mfem_step_system(packing, contacts, law, mesh, kinematics, rotation, rtol, max_iter, iteration,
                            tangent_floor, watched)
    space = NodalSpace(packing, sysm)
    res = run_stages(space, sysm, law, stages, "stop", keep_movements, progress)
    res.seconds = time.perf_counter() - t_start
    res.extra.update(nodal=res.extra["unknowns"].reshape(mesh.num_nodes, sysm.ndof), mesh=mesh,
                     stresses=particle_stresses(packing, contacts, res.forces), soft_elements=space.soft,
                     kinematics=kinematics, rotation=rotation, factorizations=sysm.solver.factorizations)
    if watched is not None:
        res.extra.update(network=contacts, watched=watched)
    return res
