"""The microstructural finite element method (section 3): assemble, constrain, solve, post-process.

Two kinematics share the interpolation ``U_particles = T U_nodes`` (eqn 53):

* ``affine`` (the paper's, default): element stiffness by particle sums,
  ``C^pq = sum_a V^a B_p(x_a)^T A^a B_q(x_a)`` (eqn 58), each particle's
  tensor ``A^a`` from its own contacts, as if the field were affine around it.
* ``interpolated``: ``T^T K_DEM T``, the exact DEM restricted to the
  interpolated particle movements -- a Ritz approximation of the DEM, whose
  strain energy under loads on particles is never above the DEM's.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..assembly import apply_dirichlet, spring_stiffness
from ..boundary import (
    PointLoad,
    constraints,
    load_vector,
)
from ..contacts import Contacts
from ..dem import DemResult, assemble_stiffness, contact_results, out_of_balance
from ..errors import MeshError, ParameterError, SingularSystemError
from ..kinematics import dofs_per_particle, rigid_body_modes
from ..micropolar import constitutive_tensors, tensor_factors
from ..packing import Packing
from ..solvers import DEFAULT_RTOL, solve
from ..springs import Springs
from .loads import pressure_load_vector
from .locate import locate
from .mesh import Mesh
from .moments import moment_stiffness
from .post import equilibrium_residuals, nodal_projection
from .stiffness import (
    assemble_elements,
    deficient_elements,
    element_pattern,
    element_stiffness,
    interpolate,
    interpolation_matrix,
)
from .supports import side_node_constraints

__all__ = ["MfemResult", "solve_mfem", "KINEMATICS"]

log = logging.getLogger(__name__)

KINEMATICS = ("affine", "interpolated")
_MAX_CONSTRAINED_COLUMNS = 20000  # the null space of the particle constraints is dense over them


@dataclass(repr=False)
class MfemResult(DemResult):
    """A :class:`DemResult` for the MFEM solution, with the nodal fields.

    Extra attributes
    ----------------
    mesh : Mesh
    nodal : ndarray, shape (M, 3) or (M, 6)
        Nodal ``(u, w)`` (``w = 0`` without rotation).
    nodal_stresses : ndarray, shape (M, 6) or (M, 18)
        Particle stresses projected on the nodes (least squares, weights V^a).
    particles_per_element : ndarray of int, shape (E,)
    balance : dict
        Out-of-balance force of the particles: ``max`` and ``rms`` relative to
        the mean contact force magnitude.
    equilibrium : dict
        Residuals of eqns 48, 49 estimated from the projected particle stresses.
    """

    mesh: Mesh | None = None
    nodal: np.ndarray | None = None
    nodal_stresses: np.ndarray | None = None
    particles_per_element: np.ndarray | None = None
    balance: dict = field(default_factory=dict)
    equilibrium: dict = field(default_factory=dict)


def _check_elements(Ce, node_coords, counts, rotation):
    bad, zero = deficient_elements(Ce, node_coords, rotation)
    if bad.size:
        e = int(bad[0])
        d = node_coords.shape[-1]
        n_rigid = (3 if d == 2 else 6) if rotation else d
        what = "" if rotation else " (without rotation)"
        msg = (
            f"element {e} holds {int(counts[e])} particle(s): its stiffness{what} has {int(zero[0])} zero modes, "
            f"more than the {n_rigid} rigid-body ones ({bad.size} such element(s)); use fewer or lower-order elements"
        )
        raise MeshError(msg)


def solve_mfem(
    packing: Packing,
    contacts: Contacts,
    springs: Springs,
    mesh: Mesh,
    supports=(),
    loads=(),
    side_tolerance: float = 0.05,
    kinematics: str = "affine",
    rotation: bool = True,
    support_mode: str = "nodes",
    solver: str = "auto",
    rtol: float = DEFAULT_RTOL,
    post: bool = True,
    progress=None,
    elements=None,
) -> MfemResult:
    """Solve a boundary value problem by MFEM.

    Parameters
    ----------
    packing, contacts, springs
        As for :func:`grainpolar.dem.solve_dem`.
    mesh : Mesh
        Covers every particle centre.
    supports : sequence of Support
        Side supports act on the mesh nodes of that side (``support_mode =
        "nodes"``, the paper's way) or on the DEM's supported particles
        (``"particles"``: their interpolated movements are constrained,
        ``T_s U = prescribed``, by a null-space method).  Supports given by
        particle rows always act on those particles.
    loads : sequence of PressureLoad or PointLoad
        Pressures integrated on element edges/faces (eqn 59); point loads
        through the interpolation (``T^T f``).
    kinematics : {"affine", "interpolated"}
    rotation : bool
        False: nodal rotations and couples removed (w = 0), method
        ``mfem-no-rotation``.
    support_mode : {"nodes", "particles"}
    solver : str
        Linear solver back end.
    rtol : float
        Relative residual target of iterative solvers.
    post : bool
        Compute the particle-level fields (contact forces and particle stresses
        from the interpolated movements, out-of-balance forces, nodal stresses,
        eqn 48/49 residuals).  With ``False`` only the nodal solution, the
        particle movements, the energy and the residual are set, and
        ``relative``, ``forces``, ``stresses`` and ``out_of_balance`` are None.
    progress : callable, optional
        ``progress(stage)`` when each stage starts: ``"locate"``,
        ``"assembly"``, ``"boundary"``, ``"solve"``, ``"movements"`` and
        (with ``post``) ``"post"`` -- the stages of ``timings``, as
        :func:`grainpolar.dem.solve_dem` reports its own.  Nothing is printed.
    elements : (ndarray, ndarray), optional
        The element stiffness sums (E, n, n) and the particles per element
        (E,), computed elsewhere (the particles' share of each MPI rank,
        summed: :func:`grainpolar.parallel.mfem.element_sums`); the affine
        kinematics only.  ``contacts`` is then needed only by ``post``.

    Returns
    -------
    MfemResult
    """
    if kinematics not in KINEMATICS:
        msg = f"kinematics must be one of {list(KINEMATICS)}, got {kinematics!r}"
        raise ParameterError(msg)
    if support_mode not in ("nodes", "particles"):
        msg = f"mfem supports must be 'nodes' or 'particles', got {support_mode!r}"
        raise ParameterError(msg)
    if mesh.dim != packing.dim:
        msg = f"the mesh is {mesh.dim}D but the packing is {packing.dim}D"
        raise MeshError(msg)
    stage = progress if progress is not None else (lambda name: None)
    t_start = time.perf_counter()
    timings = {}
    d = packing.dim
    nd_full = dofs_per_particle(d)
    ndof = nd_full if rotation else d
    M, E = mesh.num_nodes, mesh.num_cells

    stage("locate")
    t0 = time.perf_counter()
    cell, xi = locate(mesh, packing.centres)
    counts = np.bincount(cell, minlength=E) if elements is None else elements[1]
    if np.any(counts == 0):
        e = int(np.flatnonzero(counts == 0)[0])
        msg = f"{int(np.sum(counts == 0))} element(s) hold no particle (first: element {e}): the stiffness is singular"
        raise MeshError(msg)
    shape = mesh.element.shape(xi)
    by_moments = _by_moments(mesh, kinematics)
    dshape = None if by_moments else mesh.physical_grad(cell, xi)
    timings["locate"] = time.perf_counter() - t0

    stage("assembly")
    t0 = time.perf_counter()
    if elements is None:
        Ce = element_matrices(packing, contacts, springs, mesh, cell, xi, shape, dshape, rotation, kinematics)
    else:
        if kinematics != "affine":
            raise ParameterError("element stiffness sums given (elements=): only for the affine kinematics")
        Ce, counts = elements
    _check_elements(Ce, mesh.nodes[mesh.cells[0]] if by_moments else mesh.nodes[mesh.cells], counts, rotation)
    if kinematics == "interpolated":
        _check_interpolation(cell, shape, counts)
    node_dofs = (np.arange(M)[:, None] * nd_full + np.arange(ndof)).ravel()
    T_cache = {}

    def interpolation():
        """Sparse T of eqn 53 over the solved nodal DOFs (built only when needed)."""
        if "T" not in T_cache:
            T_full = interpolation_matrix(mesh.cells[cell], shape, M, nd_full)
            T_cache["T"] = T_full[:, node_dofs] if not rotation else T_full
        return T_cache["T"]

    pattern = None
    if kinematics == "affine":
        if "pattern" not in mesh._cache:
            mesh._cache["pattern"] = element_pattern(mesh.cells, M)
        K, pattern = assemble_elements(mesh.cells, Ce, M, ndof, mesh._cache["pattern"])
    else:
        Kd, _ = assemble_stiffness(packing, contacts, springs)
        T = interpolation()
        K = (T.T @ (Kd.tocsr() @ T)).tocsr()
    timings["assembly"] = time.perf_counter() - t0

    stage("boundary")
    # loads
    t0 = time.perf_counter()
    f = np.zeros(M * ndof)
    point = [ld for ld in loads if isinstance(ld, PointLoad)]
    if point:
        f += interpolation().T @ load_vector(packing, point)
    f += pressure_load_vector(mesh, packing, loads, ndof)

    # supports: nodal (side supports in "nodes" mode) and particle constraints
    node_c, node_v = [], []
    particle_supports = []
    for s in supports:
        if s.particles is None and support_mode == "nodes":
            dofs, vals = side_node_constraints(mesh, s, ndof, d)
            node_c.append(dofs)
            node_v.append(vals)
        else:
            particle_supports.append(s)
    cdofs = np.concatenate(node_c) if node_c else np.zeros(0, np.int64)
    cvals = np.concatenate(node_v) if node_v else np.zeros(0)
    cdofs, first = np.unique(cdofs, return_index=True)
    cvals = cvals[first]
    pdofs, pvals = constraints(packing, particle_supports, side_tolerance)
    if not rotation:
        # particle DOFs keep their full numbering p * nd_full + k: T has nd_full rows per
        # particle; particle rotations are zero without rotation, so their supports drop out
        keep = pdofs % nd_full < d
        pdofs, pvals = pdofs[keep], pvals[keep]
    timings["boundary"] = time.perf_counter() - t0

    stage("solve")
    t0 = time.perf_counter()
    U, info, residual = _solve_constrained(
        K, pattern, f, (cell, shape), cdofs, cvals, pdofs, pvals, mesh, ndof, d, rotation, solver, rtol
    )
    timings["solve"] = time.perf_counter() - t0

    stage("movements")
    t0 = time.perf_counter()
    Un = U.reshape(M, ndof)
    nodal = np.zeros((M, nd_full))
    nodal[:, :ndof] = Un
    movements = interpolate(mesh, cell, shape, nodal)  # eqn 53 at the particle centres
    Ue = Un[mesh.cells].reshape(E, -1)  # element DOFs node-major
    if kinematics == "affine":  # K may hold the prescribed rows by now: the energy from the elements
        energy = 0.5 * float(np.einsum("ei,eij,ej->", Ue, Ce, Ue, optimize=True))
    else:
        energy = 0.5 * float(U @ (K @ U))
    timings["movements"] = time.perf_counter() - t0
    result = MfemResult(
        movements=movements,
        relative=None,
        forces=None,
        stresses=None,
        residual=residual,
        energy=energy,
        out_of_balance=None,
        removed=np.zeros(packing.n, dtype=bool),
        dofs=int(M * ndof),
        seconds=0.0,
        solve_info=info,
        timings=timings,
        extra={"kinematics": kinematics, "rotation": rotation},
        mesh=mesh,
        nodal=nodal,
        particles_per_element=counts,
    )
    if post:
        stage("post")
        t0 = time.perf_counter()
        if dshape is None:
            dshape = mesh.physical_grad(cell, xi)
        _post_process(result, packing, contacts, springs, loads, cell, shape, dshape)
        timings["post"] = time.perf_counter() - t0
    result.seconds = time.perf_counter() - t_start
    log.info("MFEM (%s%s): %d DOFs, %.2f s", kinematics, "" if rotation else ", no rotation", U.size, result.seconds)
    return result


def _by_moments(mesh: Mesh, kinematics: str) -> bool:
    """Structured 2D meshes, affine: element sums by moments (the same numbers, no per-particle operators)."""
    return mesh.structured is not None and mesh.dim == 2 and kinematics == "affine"


def element_matrices(packing, contacts, springs, mesh, cell, xi, shape, dshape, rotation: bool,
                     kinematics: str = "affine", rows=None) -> np.ndarray:
    """Element stiffness sums ``C^e = sum_a V^a B^T A^a B`` over the particles of each element (eqn 58).

    Parameters
    ----------
    packing, contacts, springs
        The particles and their contacts.
    mesh : Mesh
    cell, xi, shape, dshape
        The summed particles' elements, local coordinates, shape functions and
        their physical gradients (``dshape`` may be None on structured 2D meshes).
    rotation : bool
    kinematics : str
    rows : ndarray of int, optional
        Sum only these particles (default: all): a part of a packing (one
        MPI rank's own particles) gives its share, as long as each of them has
        all its contacts in ``contacts`` (``V^a A^a`` does not depend on the
        packing's volume).

    Returns
    -------
    ndarray, shape (E, n, n)
    """
    E = mesh.num_cells
    pick = slice(None) if rows is None else rows
    if _by_moments(mesh, kinematics):
        factors = tensor_factors(packing, contacts, springs)[pick]
        return moment_stiffness(cell, xi, factors, mesh.element, mesh.structured.spacing, E, rotation=rotation)
    A = constitutive_tensors(packing, contacts, springs)[pick]
    weighted = A * packing.particle_volumes[pick, None, None]  # V^a A^a
    return element_stiffness(cell, shape, dshape, weighted, E, rotation=rotation)


def _post_process(result, packing, contacts, springs, loads, cell, shape, dshape) -> None:
    """Particle-level fields of an MFEM solution: contact forces from the interpolated
    movements, particle stresses, out-of-balance forces, nodal stresses, eqn 48/49 residuals."""
    d = packing.dim
    Kc = spring_stiffness(contacts, springs)  # = contact_stiffness, bit for bit, faster
    D, F, S, contact_energy = contact_results(packing, contacts, springs, result.movements, stiffness=Kc)
    net = out_of_balance(packing, contacts, F, load_vector(packing, loads))
    mean_f = float(np.mean(np.linalg.norm(F[:, :d], axis=1))) if contacts.n else 1.0
    force_net = np.linalg.norm(net[:, :d], axis=1)
    result.balance = {
        "max": float(force_net.max() / mean_f) if mean_f > 0 else 0.0,
        "rms": float(np.sqrt(np.mean(force_net**2)) / mean_f) if mean_f > 0 else 0.0,
    }
    result.relative, result.forces, result.stresses, result.out_of_balance = D, F, S, net
    result.nodal_stresses = nodal_projection(result.mesh, cell, shape, packing.particle_volumes, S)
    result.equilibrium = equilibrium_residuals(result.mesh, cell, shape, dshape, result.nodal_stresses, packing)
    result.extra["contact_energy"] = contact_energy


def _solve_constrained(K, pattern, f, located, cdofs, cvals, pdofs, pvals, mesh, ndof, d, rotation, solver, rtol):
    """Solve ``K U = f`` with nodal DOFs prescribed and particle constraints ``T_s U = g``.

    Nodal constraints are applied in place when ``K`` is a BSR matrix with its
    ``pattern`` (the matrix is changed), else eliminated; particle constraints
    (``located = (cell, shape)``: each particle's element and shape function
    values) by a null-space basis of their independent combinations
    (:func:`_independent_constraints`: per element and component, so that the
    dense SVD has about as many rows as the nodal DOFs they touch, not one
    row per supported particle).
    Returns ``(U, info, residual)``.
    """
    n = K.shape[0]
    near = rigid_body_modes(mesh.nodes)
    if not rotation:  # only the translations remain rigid motions when w = 0
        near = near.reshape(mesh.num_nodes, -1, near.shape[1])[:, :d, :d].reshape(-1, d)
    if pdofs.size == 0 and pattern is not None:
        # prescribed nodal DOFs in place: the BSR block structure stays (AMG works per node)
        constrained = np.zeros(n, dtype=bool)
        constrained[cdofs] = True
        values = np.zeros(n)
        values[cdofs] = cvals
        rhs = apply_dirichlet(K, pattern, f, constrained, values)
        near[cdofs] = 0.0
        _check_free_modes(K, near, ndof)
        U, info = solve(K, rhs, method=solver, dim=d, near_null=near, rtol=rtol)
        residual = float(np.linalg.norm(K @ U - rhs) / (np.linalg.norm(rhs) or 1.0))
        return U, info, residual
    K = K.tocsr()
    U = np.zeros(n)
    U[cdofs] = cvals
    free = np.ones(n, dtype=bool)
    free[cdofs] = False
    fidx = np.flatnonzero(free)
    Kff = K[fidx][:, fidx].tocsr()
    rhs = f[fidx] - K[fidx] @ U
    if pdofs.size == 0:
        _check_free_modes(Kff, near[fidx], ndof)
        x, info = solve(Kff, rhs, method=solver, dim=d, near_null=near[fidx], rtol=rtol)
        U[fidx] = x
        residual = float(np.linalg.norm(Kff @ x - rhs) / (np.linalg.norm(rhs) or 1.0))
        return U, info, residual
    Gs, gs = _independent_constraints(pdofs, pvals, *located, mesh, dofs_per_particle(d), ndof)
    G = Gs[:, fidx].tocsc()
    g = gs - Gs @ U
    cols = np.flatnonzero(np.diff(G.indptr) > 0)
    if cols.size > _MAX_CONSTRAINED_COLUMNS:
        msg = (
            f"particle supports touch {cols.size} nodal DOFs (limit {_MAX_CONSTRAINED_COLUMNS}); "
            "use supports = \"nodes\" for meshes this large"
        )
        raise ParameterError(msg)
    x, info, residual = _solve_nullspace(Kff, G, g, rhs, fidx % ndof, cols, solver, d)
    U[fidx] = x
    return U, info, residual


def _solve_nullspace(K, G, g, f, component, cols, solver, d):
    """Minimise ``x.K x / 2 - f.x`` subject to ``G x = g`` by a null-space basis, by component.

    Each constraint row acts on one displacement component (the
    interpolation is per component), so the rank-revealing SVD and the
    null-space basis ``Z_k`` are computed for each component's touched
    columns apart: blocks of a sixth of the size in 3D.  With ``x = x_p + Z y``
    over the touched columns and the identity over the others (``o``), the
    reduced matrix has a sparse block ``K_oo``, a dense coupling
    ``K_oc Z`` and a dense block ``Z^T K_cc Z``; it is solved by the Schur
    complement of ``K_oo`` (a sparse factor with many right-hand sides and a
    dense Cholesky factor), never as a sparse matrix with dense blocks.

    Parameters
    ----------
    K : sparse (n, n)
        Stiffness over the free nodal DOFs.
    G : sparse csc (r, n), g : ndarray (r,)
        Constraint rows and values.
    f : ndarray (n,)
    component : ndarray of int, shape (n,)
        Component of each free DOF.
    cols : ndarray of int
        The columns that ``G`` touches.

    Returns ``(x, info, residual)``.
    """
    import scipy.linalg

    from ..solvers import SolveInfo

    t0 = time.perf_counter()
    n = K.shape[0]
    K = K.tocsr()
    Gr = G.tocsr()
    row_comp = component[Gr.indices[Gr.indptr[:-1]]] if Gr.shape[0] else np.zeros(0, np.int64)
    x_p = np.zeros(n)
    blocks = []  # (columns, Z_k) per component
    for k in np.unique(component[cols]):  # a loop over the few displacement components
        ck = cols[component[cols] == k]
        rk = np.flatnonzero(row_comp == k)
        Gd = Gr[rk][:, ck].toarray()
        Uu, sv, Vt = np.linalg.svd(Gd, full_matrices=True)
        rank = int(np.sum(sv > 1e-10 * (sv[0] if sv.size else 1.0)))
        x_p[ck] = Vt[:rank].T @ ((Uu[:, :rank].T @ g[rk]) / sv[:rank])
        if Vt.shape[0] > rank:
            blocks.append((ck, Vt[rank:].T))
    gx = G @ x_p
    if np.linalg.norm(gx - g) > 1e-8 * (np.linalg.norm(g) + 1e-300) and np.linalg.norm(g) > 0:
        msg = "the particle supports cannot all hold at once in the MFEM trial space (inconsistent prescribed values)"
        raise SingularSystemError(msg)
    others = np.setdiff1d(np.arange(n), cols)
    q = sum(Z.shape[1] for _, Z in blocks)
    if q + others.size == 0:
        msg = "the particle supports fix every nodal DOF of this mesh: use a finer mesh or supports = \"nodes\""
        raise MeshError(msg)
    r = f - K @ x_p
    # K Z column block by column block: sparse times dense
    KZ = np.zeros((n, q))
    start = 0
    for ck, Z in blocks:
        KZ[:, start:start + Z.shape[1]] = K[:, ck] @ Z
        start += Z.shape[1]
    A_qq = np.zeros((q, q))
    r_q = np.zeros(q)
    start = 0
    for ck, Z in blocks:
        A_qq[start:start + Z.shape[1]] = Z.T @ KZ[ck]
        r_q[start:start + Z.shape[1]] = Z.T @ r[ck]
        start += Z.shape[1]
    A_oq = KZ[others]
    r_o = r[others]
    if np.linalg.norm(np.r_[r_o, r_q]) <= 1e-12 * (np.linalg.norm(r) or 1.0) and np.linalg.norm(f) > 0:
        # what the constraints leave free (e.g. a few nodal rotations) takes none of the loads
        msg = (
            "the particle supports fix every nodal DOF that the loads act on (the loads move nothing): "
            "use a finer mesh or supports = \"nodes\""
        )
        raise MeshError(msg)
    method = "cholmod" if solver in ("auto", "amg") else solver
    try:
        if others.size:
            X, _ = solve(K[others][:, others].tocsr(), np.column_stack([r_o, A_oq]), method=method, dim=d)
            S = A_qq - A_oq.T @ X[:, 1:]
            y_q = scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), r_q - A_oq.T @ X[:, 0]) if q else np.zeros(0)
            y_o = X[:, 0] - X[:, 1:] @ y_q
        else:
            y_q = scipy.linalg.cho_solve(scipy.linalg.cho_factor(A_qq), r_q)
            y_o = np.zeros(0)
    except np.linalg.LinAlgError:
        msg = "the MFEM system with particle supports is singular: the supports leave a rigid motion free"
        raise SingularSystemError(msg) from None
    x = x_p.copy()
    x[others] += y_o
    start = 0
    for ck, Z in blocks:
        x[ck] += Z @ y_q[start:start + Z.shape[1]]
        start += Z.shape[1]
    # residual of the reduced equations: the equilibrium left in the directions the constraints leave free
    res = f - K @ x
    red = np.r_[res[others], np.concatenate([Z.T @ res[ck] for ck, Z in blocks]) if blocks else np.zeros(0)]
    red0 = np.r_[r_o, r_q]
    residual = float(np.linalg.norm(red) / (np.linalg.norm(red0) or 1.0))
    info = SolveInfo(method=method, reason="particle supports: null space by component, Schur complement",
                     seconds=time.perf_counter() - t0, extra={"null_space": int(q), "others": int(others.size)})
    return x, info, residual


def _independent_constraints(pdofs, pvals, cell, shape, mesh, nd_full, ndof):
    """Independent combinations of the particle constraints ``T_s U = g``, sparse.

    A supported particle's DOF ``k`` is the interpolation (eqn 53) of the
    component ``k`` of its element's nodes, so the constraints fall into
    groups (element, component) over a few nodal DOFs each.  Several
    particles in one element make a group redundant or nearly so; each
    group is replaced by the orthonormal rows of its row space (a batched
    SVD, singular values below ``1e-10`` of the group's largest dropped),
    with the right-hand side transformed alike.  Consistent constraints give
    the same solution.

    Parameters
    ----------
    pdofs : ndarray of int, shape (m,)
        Particle DOFs ``p * nd_full + k`` that are prescribed.
    pvals : ndarray, shape (m,)
    cell : ndarray of int, shape (N,)
        Each particle's element.
    shape : ndarray, shape (N, nen)
        The element's shape functions at the particle.
    mesh : Mesh

    Returns
    -------
    G : scipy.sparse.csr_matrix, shape (r, M * ndof)
    g : ndarray, shape (r,)
    """
    p, k = np.divmod(pdofs, nd_full)
    key = cell[p] * nd_full + k
    order = np.argsort(key, kind="stable")
    key, p, k, vals = key[order], p[order], k[order], pvals[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    group = np.cumsum(np.r_[False, key[1:] != key[:-1]])
    slot = np.arange(key.size) - starts[group]
    n_groups, width = starts.size, int(slot.max()) + 1
    nen = shape.shape[1]
    A = np.zeros((n_groups, width, nen))
    A[group, slot] = shape[p]
    b = np.zeros((n_groups, width))
    b[group, slot] = vals
    Uq, sv, Vt = np.linalg.svd(A, full_matrices=False)
    keep = sv > 1e-10 * sv[:, :1]
    gi, ji = np.nonzero(keep)
    rhs = np.einsum("gw,gw->g", Uq[gi, :, ji], b[gi]) / sv[gi, ji]
    first = starts[gi]
    cols = mesh.cells[cell[p[first]]] * ndof + k[first][:, None]  # (r, nen)
    rows = np.repeat(np.arange(gi.size), nen)
    G = sp.csr_matrix((Vt[gi, ji].ravel(), (rows, cols.ravel())), shape=(gi.size, mesh.num_nodes * ndof))
    return G, rhs


def _check_interpolation(cell, shape, counts):
    """Under interpolated kinematics every element's nodes must be seen by its particles.

    The Gram matrix ``sum_a Phi(x_a) Phi(x_a)^T`` of an element's particles is
    singular when some nodal motion moves none of them, which makes
    ``T^T K T`` singular.
    """
    order = np.argsort(cell, kind="stable")
    c = cell[order]
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    N = shape[order]
    G = np.add.reduceat(N[:, :, None] * N[:, None, :], starts, axis=0)
    w = np.linalg.eigvalsh(G)
    zero = np.sum(w <= 1e-10 * w.max(axis=1, keepdims=True), axis=1)
    bad = np.flatnonzero(zero > 0)
    if bad.size:
        e = int(c[starts[bad[0]]])
        msg = (
            f"element {e} holds {int(counts[e])} particle(s), too few to determine its {shape.shape[1]} nodes "
            f"under interpolated kinematics ({bad.size} such element(s)); use fewer or lower-order elements"
        )
        raise MeshError(msg)


def _check_free_modes(Kff, near, ndof):
    """Refuse a system whose supports leave a rigid motion of the mesh free.

    A rigid motion has zero energy unless a constraint touches it; restricted
    to the free DOFs it keeps zero energy exactly when no constraint does.
    """
    if near.shape[0] == 0:
        return
    energy = np.einsum("im,im->m", near, Kff @ near)
    scale = np.abs(Kff.diagonal()).max() * np.einsum("im,im->m", near, near)
    free = np.flatnonzero(energy <= 1e-12 * scale)
    if free.size:
        axes = "xyz"
        m = near.shape[1]
        dim = {2: 2, 3: 2 if ndof == 3 else 3, 6: 3}[m]
        labels = [f"translation in {a}" for a in axes[:dim]]
        if m > dim:
            labels += ["rotation about z"] if dim == 2 else [f"rotation about {a}" for a in axes]
        msg = f"the MFEM supports leave {', '.join(labels[k] for k in free)} free (add a support that stops it)"
        raise SingularSystemError(msg)
