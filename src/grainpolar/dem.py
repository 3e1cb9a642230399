"""The exact linear static discrete element system (3 DOFs a disk, 6 a sphere).

``K U = f`` with ``K = sum_c B_c^T K^c B_c`` assembled from the per-contact
blocks in one vectorized pass; supports prescribe any DOF; loads are
pressures on the surface envelope and point forces/moments.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ._grouping import add_by_key
from .assembly import apply_dirichlet, assemble_contact_stiffness, assemble_spring_stiffness, block_pattern, spring_stiffness
from .boundary import PressureLoad, constraints, load_vector
from .contacts import Contacts
from .diagnose import check_mechanisms, check_supported, contact_clusters
from .errors import ParameterError, SingularSystemError
from .kinematics import contact_forces, dofs_per_particle, relative_movements, rigid_body_modes
from .micropolar import particle_stresses
from .packing import Packing
from .solvers import DEFAULT_RTOL, PreparedSolver, SolveInfo
from .springs import Springs, contact_stiffness

__all__ = ["RattlerWarning", "SolveWarning", "DemResult", "assemble_stiffness", "solve_dem", "solve_dem_cases", "contact_results", "out_of_balance", "Boundary", "boundary_stage"]

log = logging.getLogger(__name__)


class RattlerWarning(UserWarning):
    """Particles without contacts (or clusters without supports) were removed."""


class SolveWarning(UserWarning):
    """A solve whose residual is far above its target."""


@dataclass(repr=False)
class DemResult:
    """The solution of a static DEM or MFEM problem, particle by particle.

    Attributes
    ----------
    movements : ndarray, shape (N, 3) or (N, 6)
        ``(u, w)`` of each particle [length, rad]; zero for removed particles.
    relative : ndarray, shape (C, 3) or (C, 6)
        Contact relative movements ``D`` (eqns 1, 2).
    forces : ndarray, shape (C, 3) or (C, 6)
        Contact forces and moments on particle ``i`` (eqn 7).
    stresses : ndarray, shape (N, 6) or (N, 18)
        Particle Cauchy and couple stresses (eqn 31).
    residual : float
        ``|K U - f| / |f|`` over the free DOFs.
    energy : float
        Strain energy ``(1/2) sum_c D . K^c D`` [force*length].
    out_of_balance : ndarray, shape (N, 3) or (N, 6)
        ``f + sum of contact forces`` on each particle (zero at free DOFs for
        the DEM; minus the support reactions at supported DOFs).
    removed : ndarray of bool, shape (N,)
        Particles left out of the system (rattlers, unsupported clusters).
    dofs : int
        Unknowns of the solved system.
    seconds : float
    solve_info : SolveInfo
    timings : dict
        Seconds per stage: ``boundary``, ``assembly``, ``constraints``,
        ``solve`` (with the solver's setup in the first case), ``solver_setup``
        (that setup alone, first case only), ``post``.
    settlement : grainpolar.case.Settlement or None
        Set by :func:`grainpolar.case.run_case` (the case's settlement rule).
    """

    movements: np.ndarray
    relative: np.ndarray
    forces: np.ndarray
    stresses: np.ndarray
    residual: float
    energy: float
    out_of_balance: np.ndarray
    removed: np.ndarray
    dofs: int
    seconds: float
    solve_info: SolveInfo | None = None
    timings: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    settlement: object = None

    def __repr__(self) -> str:
        """A short summary: counts, settlement, residual, energy, solver (not the arrays)."""
        n, m = self.movements.shape
        parts = [f"{n} particles ({'2D' if m == 3 else '3D'})", f"{self.dofs} DOFs"]
        if self.forces is not None:
            parts.append(f"{self.forces.shape[0]} contacts")
        if np.any(self.removed):
            parts.append(f"{int(np.sum(self.removed))} removed")
        st = getattr(self.settlement, "value", None)
        if st is not None:
            parts.append(f"settlement {st:.6g}")
        parts += [f"residual {self.residual:.2e}", f"energy {self.energy:.6g}"]
        if self.solve_info is not None:
            parts.append(f"solver {self.solve_info.method}")
        parts.append(f"{self.seconds:.3g} s")
        return f"{type(self).__name__}({', '.join(parts)})"


def assemble_stiffness(packing: Packing, contacts: Contacts, springs: Springs, stiffness=None, *, spring_form=None):
    """Global DEM stiffness as a BSR matrix with the DOF block size.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    springs : Springs
    stiffness : ndarray, shape (C, m, m), optional
        Precomputed K^c.
    spring_form : bool, optional
        ``stiffness`` is symmetric without displacement-rotation coupling (as
        :func:`grainpolar.springs.contact_stiffness` makes it), which skips
        terms; found from ``stiffness`` when not given (True without it).

    Returns
    -------
    scipy.sparse.bsr_matrix, shape (N * ndof, N * ndof)
    """
    pattern = block_pattern(contacts.i, contacts.j, packing.n)
    # closed-form blocks written straight into the BSR data (no (C, b, b) temporaries)
    if stiffness is None:  # K^c of the springs, made chunk by chunk inside the kernel
        data = assemble_spring_stiffness(pattern, contacts, springs)
    else:
        flags = {"coupled": False, "symmetric": True} if spring_form else {}
        data = assemble_contact_stiffness(
            pattern, contacts.i, contacts.j, stiffness, contacts.arm_i, contacts.arm_j, **flags
        )
    return pattern.matrix(data), pattern


def out_of_balance(packing: Packing, contacts: Contacts, forces: np.ndarray, f_ext: np.ndarray) -> np.ndarray:
    """Net generalized force on each particle: external plus contact forces and moments.

    Contact ``c`` acts on ``i`` with ``f`` and moment ``m + r x f`` about i's
    centre, and on ``j`` with ``-f`` and ``-m - r^c x f``.

    Returns
    -------
    ndarray, shape (N, ndof)
    """
    d = packing.dim
    net = f_ext.reshape(packing.n, -1).copy()

    def side(arm, sign):
        def values(c):
            f, m, r = forces[c, :d], forces[c, d:], arm[c]
            for k in range(d):
                yield sign * f[:, k]
            if d == 2:
                yield sign * (m[:, 0] + r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0])
            else:
                mr = m + np.cross(r, f)
                for k in range(3):
                    yield sign * mr[:, k]

        return values

    add_by_key(net, contacts.i, side(contacts.arm_i, 1.0))
    add_by_key(net, contacts.j, side(contacts.arm_j, -1.0))
    return net


def contact_results(packing: Packing, contacts: Contacts, springs: Springs, movements: np.ndarray, stiffness=None):
    """Relative movements, forces, particle stresses and energy for given movements.

    Returns
    -------
    relative, forces : ndarray, shape (C, m)
    stresses : ndarray, shape (N, 6) or (N, 18)
    energy : float
    """
    Kc = contact_stiffness(contacts, springs) if stiffness is None else stiffness
    D = relative_movements(contacts, movements)
    F = contact_forces(Kc, D)
    S = particle_stresses(packing, contacts, F)
    energy = 0.5 * float(np.einsum("ca,ca->", D, F))
    return D, F, S, energy


def new_index_of(keep_rows: np.ndarray, n: int) -> np.ndarray:
    """Map old particle rows to rows among ``keep_rows`` (-1 for the removed), shape (n,)."""
    idx = np.full(n, -1)
    idx[keep_rows] = np.arange(keep_rows.size)
    return idx


def _remove_unsupported(packing, i, j, constrained, f_ext, mode):
    """Rattlers and clusters with no support: remove (with a warning) or raise.

    Returns ``(drop (N,) bool, label (N,) cluster of each particle)``.
    """
    ndof = dofs_per_particle(packing.dim)
    n_cl, label = contact_clusters(packing.n, i, j)
    held = np.bincount(label, weights=constrained.reshape(-1, ndof).any(axis=1), minlength=n_cl) > 0
    ncon = np.bincount(i, minlength=packing.n) + np.bincount(j, minlength=packing.n)
    rattler = ncon == 0
    floating = ~held[label] & ~rattler
    drop = rattler | floating
    if not drop.any():
        return drop, label
    loaded = np.abs(f_ext.reshape(packing.n, ndof)).sum(axis=1) > 0
    if mode == "error" or (drop & loaded).any():
        what = []
        if rattler.any():
            what.append(f"{int(rattler.sum())} particle(s) with no contacts (first: row {int(np.flatnonzero(rattler)[0])})")
        if floating.any():
            what.append(
                f"{int(floating.sum())} particle(s) in clusters not connected to any support "
                f"(first: row {int(np.flatnonzero(floating)[0])})"
            )
        hint = " and some of them are loaded" if (drop & loaded).any() else "; set rattlers = \"remove\" to drop them"
        msg = "the system is singular: " + "; ".join(what) + hint
        raise SingularSystemError(msg)
    warnings.warn(
        f"removed {int(rattler.sum())} rattler(s) (no contacts) and {int(floating.sum())} particle(s) in "
        "clusters not connected to any support",
        RattlerWarning,
        stacklevel=5,
    )
    return drop, label


@dataclass
class Boundary:
    """The boundary stage of a linear DEM solve: what is prescribed, loaded and left out.

    Attributes
    ----------
    cdofs : ndarray of int
        Prescribed DOFs (particle row * ndof + component).
    cvals : ndarray
        Their values [length, rad].
    constrained : ndarray of bool, shape (N * ndof,)
    drop : ndarray of bool, shape (N,)
        Particles left out (rattlers, clusters without supports).
    fs : list of ndarray, shape (N * ndof,)
        The load vector of each load case.
    keep_rows : ndarray of int
        The particles kept.
    """

    cdofs: np.ndarray
    cvals: np.ndarray
    constrained: np.ndarray
    drop: np.ndarray
    fs: list
    keep_rows: np.ndarray


def boundary_stage(packing: Packing, i: np.ndarray, j: np.ndarray, springs: Springs, supports, load_cases,
                   side_tolerance: float, rattlers: str) -> Boundary:
    """Supports, loads, rattlers and the checks that name a singular system, from the contact pairs alone.

    Parameters
    ----------
    packing : Packing
    i, j : ndarray of int, shape (C,)
        The contact pairs (the geometry is not needed).
    springs : Springs
    supports, load_cases, side_tolerance, rattlers
        As for :func:`solve_dem_cases`.

    Returns
    -------
    Boundary

    Raises
    ------
    SingularSystemError
        Rattlers or unsupported clusters (with ``rattlers="error"`` or when
        loaded), free rigid motions, mechanisms.
    """
    if rattlers not in ("remove", "error"):
        msg = f"rattlers must be 'remove' or 'error', got {rattlers!r}"
        raise ParameterError(msg)
    d = packing.dim
    ndof = dofs_per_particle(d)
    nd = packing.n * ndof
    cdofs, cvals = constraints(packing, supports, side_tolerance)
    constrained = np.zeros(nd, dtype=bool)
    constrained[cdofs] = True
    # removed particles carry no pressure (the envelope of the rest takes it); point loads on them are errors
    if not load_cases:
        raise ParameterError("load_cases: expected at least one load case")
    point = [ld for loads in load_cases for ld in loads if not isinstance(ld, PressureLoad)]
    drop, label = _remove_unsupported(packing, i, j, constrained, load_vector(packing, point), rattlers)
    fs = [load_vector(packing, loads, exclude=drop) for loads in load_cases]
    keep_rows = np.flatnonzero(~drop)
    # relabel clusters of the kept particles compactly
    _, label_kept = np.unique(label[keep_rows], return_inverse=True)
    cmask_kept = constrained.reshape(packing.n, ndof)[keep_rows].ravel()
    check_supported(packing.centres[keep_rows], label_kept, cmask_kept, ndof)
    kept_c = ~drop[i]
    values = {k: v[kept_c] for k, v in springs.values(i.size, d).items()}
    new_index = new_index_of(keep_rows, packing.n)
    check_mechanisms(keep_rows.size, d, new_index[i[kept_c]], new_index[j[kept_c]], values, cmask_kept)
    return Boundary(cdofs, cvals, constrained, drop, fs, keep_rows)


def solve_dem(
    packing: Packing,
    contacts: Contacts,
    springs: Springs,
    supports=(),
    loads=(),
    side_tolerance: float = 0.05,
    solver: str = "auto",
    rattlers: str = "remove",
    rtol: float = DEFAULT_RTOL,
    progress=None,
) -> DemResult:
    """Solve the exact linear static DEM problem.

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    springs : Springs
    supports : sequence of grainpolar.boundary.Support
    loads : sequence of PressureLoad or PointLoad
    side_tolerance : float
        A particle lies on a side when its gap is ``<= side_tolerance`` x diameter.
    solver : str
        ``auto``, ``cholmod``, ``amg``, ``superlu`` or ``pardiso``.
    rattlers : {"remove", "error"}
        What to do with particles without contacts and clusters without supports.
    rtol : float
        Relative residual target of iterative solvers.
    progress : callable, optional
        ``progress(stage)`` when each stage starts: ``"boundary"``,
        ``"assembly"``, ``"constraints"``, ``"solve"``, ``"post"`` (the
        stages of ``timings``).  Nothing is printed.

    Returns
    -------
    DemResult
    """
    return _solve(packing, contacts, springs, supports, [loads], side_tolerance, solver, rattlers, rtol,
                  progress)[0]


def solve_dem_cases(
    packing: Packing,
    contacts: Contacts,
    springs: Springs,
    supports=(),
    load_cases=((),),
    side_tolerance: float = 0.05,
    solver: str = "auto",
    rattlers: str = "remove",
    rtol: float = DEFAULT_RTOL,
) -> list[DemResult]:
    """:func:`solve_dem` for several load cases on the same packing and supports.

    The stiffness is assembled and constrained once and the solver set up once
    (CHOLMOD factor, AMG hierarchy, ...); each case then costs one solve with
    the kept factor or hierarchy plus its post-processing.

    Parameters
    ----------
    load_cases : sequence of sequences of PressureLoad or PointLoad
        One list of loads per case.
    packing, contacts, springs, supports, side_tolerance, solver, rattlers, rtol
        As for :func:`solve_dem`.  A particle removed as a rattler must carry
        no point load in any case.

    Returns
    -------
    list of DemResult
        One per case, in order.  ``timings`` repeat the shared stages
        (boundary, assembly, constraints); ``solve`` includes the solver setup in
        the first case only; ``seconds`` is the wall time from the start of the
        call to the end of that case.
    """
    return _solve(packing, contacts, springs, supports, list(load_cases), side_tolerance, solver, rattlers, rtol)


def _solve(packing, contacts, springs, supports, load_cases, side_tolerance, solver, rattlers, rtol,
           progress=None) -> list[DemResult]:
    stage = progress if progress is not None else (lambda name: None)
    t_start = time.perf_counter()
    timings = {}
    d = packing.dim
    ndof = dofs_per_particle(d)
    nd = packing.n * ndof
    stage("boundary")
    t0 = time.perf_counter()
    bnd = boundary_stage(packing, contacts.i, contacts.j, springs, supports, load_cases, side_tolerance, rattlers)
    cdofs, cvals, constrained, drop, fs, keep_rows = bnd.cdofs, bnd.cvals, bnd.constrained, bnd.drop, bnd.fs, bnd.keep_rows
    timings["boundary"] = time.perf_counter() - t0

    # the system over the kept particles (contacts never touch removed ones)
    stage("assembly")
    t0 = time.perf_counter()
    sub = packing.subset(keep_rows) if drop.any() else packing
    new_index = new_index_of(keep_rows, packing.n)
    # an unsupported cluster has contacts of its own: leave them out with it
    keep_c = ~drop[contacts.i] if drop.any() else slice(None)
    sub_contacts = contacts.subset(keep_c).renumber(new_index) if drop.any() else contacts
    # K^c made chunk by chunk inside the assembly: the (C, b, b) array for the contact forces is made
    # after the solve (0.22 GB less while the solver's hierarchy lives, at 2D 1e6)
    K, pattern = assemble_stiffness(sub, sub_contacts, springs)
    timings["assembly"] = time.perf_counter() - t0

    stage("constraints")
    t0 = time.perf_counter()
    u_c = np.zeros(nd)
    u_c[cdofs] = cvals
    kept_dofs = (keep_rows[:, None] * ndof + np.arange(ndof)).ravel()
    uc, cm = u_c[kept_dofs], constrained[kept_dofs]
    f0 = fs[0][kept_dofs]
    rhs0 = apply_dirichlet(K, pattern, f0, cm, uc)  # K now holds the prescribed rows
    del pattern  # its slot maps (2D 1e6: 56 MB) are not needed by the solve, where the peak is
    near_null = rigid_body_modes(sub.centres)
    near_null[cm] = 0.0
    timings["constraints"] = time.perf_counter() - t0
    stage("solve")  # the solver's setup (factor, hierarchy) is part of the first solve
    prepared = PreparedSolver(K, solver, d, near_null, rtol)
    results = []
    Kc = None
    for k, f in enumerate(fs):
        # f - K u_c on the free DOFs, diag * u_c on the prescribed ones: only f changes
        rhs = rhs0 + np.where(cm, 0.0, f[kept_dofs] - f0)
        if k:
            stage("solve")
        x, info = prepared.solve(rhs)
        if k == len(fs) - 1:
            del prepared, K  # the hierarchy or factor goes before the last post stage (peak memory)
        stage("post")
        if Kc is None:
            Kc = spring_stiffness(contacts, springs)  # = contact_stiffness(contacts, springs), bit for bit
        scale = float(np.linalg.norm(rhs[~cm])) or 1.0
        results.append(_post_case(x, info, scale, f, dict(timings), packing, contacts, springs, Kc, drop, constrained,
                                  u_c, kept_dofs, rtol, t_start))
    return results


def _post_case(x, info, scale, f, timings, packing, contacts, springs, Kc, drop, constrained, u_c, kept_dofs, rtol,
               t_start) -> DemResult:
    """Movements, contact forces, stresses and residual of one solved case.

    ``x`` holds the kept DOFs (``kept_dofs``); ``scale`` is ``|rhs|`` over
    the free DOFs, the residual's denominator.
    """
    nd = constrained.size
    ndof = dofs_per_particle(packing.dim)
    timings["solve"] = info.seconds
    if "setup_seconds" in info.extra:  # the part of "solve" spent on the factor or the hierarchy
        timings["solver_setup"] = info.extra["setup_seconds"]
    if not np.all(np.isfinite(x)):
        msg = f"the {info.method} solve returned NaN or infinite movements: the system is singular or a mechanism"
        raise SingularSystemError(msg)

    t0 = time.perf_counter()
    U = np.zeros(nd)
    U[kept_dofs] = x
    U[constrained] = u_c[constrained]
    U = U.reshape(packing.n, ndof)
    D, F, S, energy = contact_results(packing, contacts, springs, U, stiffness=Kc)
    net = out_of_balance(packing, contacts, F, f)
    free = ~constrained.reshape(packing.n, ndof) & ~drop[:, None]
    residual = float(np.linalg.norm(net[free]) / scale)
    timings["post"] = time.perf_counter() - t0
    if residual > max(1e3 * rtol, 1e-6):
        warnings.warn(
            f"the DEM solve ({info.method}) left a relative residual of {residual:.1e}: the system is "
            "ill-conditioned or the iterative solver did not converge",
            SolveWarning,
            stacklevel=4,
        )
    log.info("DEM: %d DOFs, residual %.2e, %.2f s", nd, residual, time.perf_counter() - t_start)
    return DemResult(
        movements=U,
        relative=D,
        forces=F,
        stresses=S,
        residual=residual,
        energy=energy,
        out_of_balance=net,
        removed=drop,
        dofs=int(kept_dofs.size),
        seconds=time.perf_counter() - t_start,
        solve_info=info,
        timings=timings,
    )
