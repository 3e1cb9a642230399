"""Micropolar tensors and particle stresses (eqns 20-40).

Index convention (eqn 20): the first index is the direction of the derivative
or of the branch vector.  Strain ``e_ji = d_j u_i - Xi_jik w_k``,
``g_ji = d_j w_i``; stress ``s_jk = (1/2V^a) sum_c l_j f_k``,
``m_jk = (1/2V^a) sum_c l_j (m_k + (r^c x f)_k)``.

Component orders of the project's tensor outputs:

* 2D: strain ``(e11, e12, e21, e22, g13, g23)``, stress
  ``(s11, s12, s21, s22, m13, m23)``; A is 6 x 6.
* 3D: ``e_11, e_12, ..., e_33`` (row-major in (j, i)), then ``g_11 ... g_33``;
  stress likewise; A is 18 x 18.

Each contact is seen twice, once from each particle: from ``i`` with
``l = x_j - x_i``, neighbour contact vector ``r^c = x_c - x_j`` and force
``F``; from ``j`` with ``-l``, ``r^c = x_c - x_i`` and ``-F``.
"""

from __future__ import annotations

import numpy as np

from ._grouping import add_by_key
from .contacts import Contacts
from .packing import Packing
from .springs import Springs, contact_stiffness

__all__ = [
    "component_names",
    "n_components",
    "fabric_operator",
    "incidences",
    "constitutive_tensors",
    "tensor_factors",
    "factors_to_tensors",
    "assembly_tensor",
    "particle_stresses",
    "average_stress",
    "strain_from_gradients",
]

_CHUNK_ENTRIES = 2**24  # incidences x entries per block when summing L^T K L (bounds memory)


def n_components(dim: int) -> int:
    """Number of generalized strain/stress components: 6 (2D) or 18 (3D)."""
    return 6 if dim == 2 else 18


def component_names(dim: int, kind: str = "stress") -> list[str]:
    """Names of the generalized components in the project's order.

    Parameters
    ----------
    dim : int
    kind : {"stress", "strain"}
    """
    a, b = ("s", "m") if kind == "stress" else ("e", "g")
    if dim == 2:
        return [f"{a}11", f"{a}12", f"{a}21", f"{a}22", f"{b}13", f"{b}23"]
    idx = [f"{j}{i}" for j in "123" for i in "123"]
    return [a + k for k in idx] + [b + k for k in idx]


def fabric_operator(branch: np.ndarray, arm: np.ndarray) -> np.ndarray:
    """The fabric operator L with ``D = L E`` (eqns 21-22).

    Parameters
    ----------
    branch : ndarray, shape (K, d)
        Branch vectors ``l`` from the reference particle to its neighbour.
    arm : ndarray, shape (K, d)
        The **neighbour's** contact vector ``r^c = x_c - x_neighbour``.

    Returns
    -------
    ndarray, shape (K, 3, 6) in 2D or (K, 6, 18) in 3D
        ``delta_i = e_ji l_j + Xi_ikl l_j r^c_l g_jk``, ``theta_i = g_ji l_j``.
    """
    K, d = branch.shape
    l, rc = branch, arm
    if d == 2:
        L = np.zeros((K, 3, 6))
        # columns: e11 e12 e21 e22 g13 g23 ; e_ji sits at 2 j + i
        L[:, 0, 0] = l[:, 0]
        L[:, 0, 2] = l[:, 1]
        L[:, 1, 1] = l[:, 0]
        L[:, 1, 3] = l[:, 1]
        # delta_1 = -l_j rc_2 g_j3 ; delta_2 = l_j rc_1 g_j3 ; theta_3 = l_j g_j3
        L[:, 0, 4:6] = -l * rc[:, 1:2]
        L[:, 1, 4:6] = l * rc[:, 0:1]
        L[:, 2, 4:6] = l
        return L
    L = np.zeros((K, 6, 18))
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    # Xi_ikl rc_l : (K, i, k)
    X = np.einsum("ikl,pl->pik", eps, rc)
    for j in range(3):
        for i in range(3):
            L[:, i, 3 * j + i] = l[:, j]  # delta_i <- e_ji
            L[:, 3 + i, 9 + 3 * j + i] = l[:, j]  # theta_i <- g_ji
        L[:, :3, 9 + 3 * j : 12 + 3 * j] = X * l[:, j, None, None]  # delta_i <- g_jk
    return L


def incidences(contacts: Contacts) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every contact seen from both of its particles.

    Returns
    -------
    particle : ndarray of int, shape (2C,)
        The reference particle.
    branch : ndarray, shape (2C, d)
        Branch vector from it to its neighbour.
    arm : ndarray, shape (2C, d)
        The neighbour's contact vector ``r^c``.
    sign : ndarray, shape (2C,)
        +1 where the reference particle is ``i`` (force ``F``), -1 for ``j`` (force ``-F``).
    """
    particle = np.concatenate([contacts.i, contacts.j])
    branch = np.concatenate([contacts.branch, -contacts.branch])
    arm = np.concatenate([contacts.arm_j, contacts.arm_i])
    sign = np.concatenate([np.ones(contacts.n), -np.ones(contacts.n)])
    return particle, branch, arm, sign


def _sum_symmetric_by_particle(values_fn, particle: np.ndarray, n: int, m: int) -> np.ndarray:
    """Sum symmetric per-incidence (K, m, m) arrays into per-particle ones, in chunks.

    One weighted ``bincount`` per upper-triangle entry: much faster than
    ``reduceat`` over stacked small matrices.
    """
    iu, ju = np.triu_indices(m)
    out = np.zeros((iu.size, n))
    chunk = max(1, _CHUNK_ENTRIES // (m * m))
    for start in range(0, particle.size, chunk):
        sel = np.arange(start, min(start + chunk, particle.size))
        vals = values_fn(sel)[:, iu, ju]
        p = particle[sel]
        for k in range(iu.size):
            out[k] += np.bincount(p, weights=vals[:, k], minlength=n)
    full = np.empty((n, m, m))
    full[:, iu, ju] = out.T
    full[:, ju, iu] = out.T
    return full


def constitutive_tensors(packing: Packing, contacts: Contacts, springs: Springs) -> np.ndarray:
    """Per-particle constitutive tensors ``A^a = (1/2V^a) sum_c L^T K^c L`` (eqn 36).

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    springs : Springs

    Returns
    -------
    ndarray, shape (N, 6, 6) in 2D or (N, 18, 18) in 3D
        Blocks ``[[a, b], [b^T, c]]`` (eqns 37-40) in the component order of
        :func:`component_names` [force/length^(d-2) ... per unit volume].
    """
    if packing.dim == 2:
        return _constitutive_tensors_2d(packing, contacts, springs)
    return _constitutive_tensors_general(packing, contacts, springs)


#: Distinct entries of the symmetric factors of ``L^T K L = Q (x) (l l^T)`` in 2D.
Q_PAIRS = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
LL_PAIRS = ((0, 0), (0, 1), (1, 1))


def tensor_factors(packing: Packing, contacts: Contacts, springs: Springs) -> np.ndarray:
    """2D particle tensors in Kronecker-factored form, ``2 V^a A^a = sum_c Q_c (x) (l l^T)_c``.

    In 2D ``L = M (x) l^T`` acting on the strain ordered by column,
    ``(e_j1, e_j2, g_j3)``, with ``M = [[1, 0, -rc2], [0, 1, rc1], [0, 0, 1]]``,
    so ``L^T K L = (M^T K M) (x) (l l^T)`` (eqn 36 without forming L): six
    entries of ``Q = M^T K M`` times three of ``l l^T`` per incidence, summed
    by particle.  The ``k`` block of ``Q`` and ``l l^T`` are the same from both
    particles of a contact; only the rotation entries depend on the
    neighbour's contact vector ``r^c``.

    Parameters
    ----------
    packing, contacts, springs
        A 2D packing, its contacts and springs.

    Returns
    -------
    ndarray, shape (N, 6, 3)
        ``S[a, q, l] = sum_c Q_q l_l`` over the contacts of particle ``a``, with
        ``q`` in :data:`Q_PAIRS` and ``l`` in :data:`LL_PAIRS`
        [force * length, force * length^2, force * length^3 by entry].
    """
    if packing.dim != 2:
        raise ValueError("tensor_factors is the 2D closed form")
    from ._tensor_kernels import factor_sums  # one compiled pass (1e6 disks: 0.65 s by chunked bincount)

    S = np.zeros((packing.n, 18))
    v = springs.values(contacts.n, 2, broadcast=False)  # scalars stay scalars: nothing to gather
    kn, ks, gt = (np.atleast_1d(np.asarray(v[k], dtype=np.float64)) for k in ("kn", "ks", "gt"))
    c = contacts
    factor_sums(c.i, c.j, c.normal, c.branch, c.arm_i, c.arm_j, kn, ks, gt, S)
    return S.reshape(-1, 6, 3)


def factors_to_tensors(S: np.ndarray) -> np.ndarray:
    """Expand :func:`tensor_factors` into full (N, 6, 6) matrices in the project's component order."""
    N = S.shape[0]
    A = np.empty((N, 6, 6))
    # project order: e_ji at 2 j + i (i = column a < 2), g_j3 at 4 + j
    idx = lambda a, j: 2 * j + a if a < 2 else 4 + j  # noqa: E731
    for a in range(3):
        for b in range(3):
            q = Q_PAIRS.index((min(a, b), max(a, b)))
            for j in range(2):
                for k in range(2):
                    A[:, idx(a, j), idx(b, k)] = S[:, q, LL_PAIRS.index((min(j, k), max(j, k)))]
    return A


def _constitutive_tensors_2d(packing: Packing, contacts: Contacts, springs: Springs) -> np.ndarray:
    """2D closed form of eqn 36 (see :func:`tensor_factors`)."""
    A = factors_to_tensors(tensor_factors(packing, contacts, springs))
    return A / (2.0 * packing.particle_volumes)[:, None, None]


def _constitutive_tensors_general(packing: Packing, contacts: Contacts, springs: Springs) -> np.ndarray:
    """Eqn 36 by forming ``L^T K L`` per incidence (any dimension)."""
    Kc = contact_stiffness(contacts, springs)
    particle, branch, arm, _ = incidences(contacts)
    Kc2 = np.concatenate([Kc, Kc])  # K^c does not change with the sign of n
    m = n_components(packing.dim)

    def ltkl(sel):
        L = fabric_operator(branch[sel], arm[sel])
        return np.einsum("kai,kab,kbj->kij", L, Kc2[sel], L, optimize=True)

    S = _sum_symmetric_by_particle(ltkl, particle, packing.n, m)
    return S / (2.0 * packing.particle_volumes)[:, None, None]


def assembly_tensor(packing: Packing, contacts: Contacts, springs: Springs) -> np.ndarray:
    """Assembly average ``A = (1/V) sum_a V^a A^a = (1/2V) sum_a sum_c L^T K L``.

    Returns
    -------
    ndarray, shape (6, 6) in 2D or (18, 18) in 3D
    """
    if packing.dim == 2:  # the factors summed over the particles first: no (N, 6, 6) tensors (1e6 disks: 0.25 s)
        S = tensor_factors(packing, contacts, springs).sum(axis=0, keepdims=True)
        return factors_to_tensors(S)[0] / (2.0 * packing.volume)
    A = constitutive_tensors(packing, contacts, springs)
    return np.einsum("a,aij->ij", packing.particle_volumes, A) / packing.volume


def particle_stresses(packing: Packing, contacts: Contacts, forces: np.ndarray) -> np.ndarray:
    """Particle Cauchy and couple stresses from contact forces (eqns 31-33).

    Parameters
    ----------
    packing : Packing
    contacts : Contacts
    forces : ndarray, shape (C, 3) in 2D or (C, 6) in 3D
        Generalized contact force ``(f, m)`` on particle ``i``.

    Returns
    -------
    ndarray, shape (N, 6) in 2D or (N, 18) in 3D
        ``(s_jk, m_jk)`` in the order of :func:`component_names`
        [force/length^(d-1) and force/length^(d-2)].
    """
    d = packing.dim
    n_sig = d * d
    S = np.zeros((packing.n, 2 * n_sig if d == 3 else 6))

    def side(arm):
        # s_jk = l_j f_k is the same from both particles ((-l)(-f)); the couple term
        # m_jk = l_j (m + r^c x f)_k uses the neighbour's contact vector r^c
        def values(c):
            l, f, mom, rc = contacts.branch[c], forces[c, :d], forces[c, d:], arm[c]
            for j in range(d):
                for k in range(d):
                    yield l[:, j] * f[:, k]
            if d == 2:
                couple = mom[:, 0] + rc[:, 0] * f[:, 1] - rc[:, 1] * f[:, 0]
                for j in range(2):
                    yield l[:, j] * couple
            else:
                couple = mom + np.cross(rc, f)
                for j in range(3):
                    for k in range(3):
                        yield l[:, j] * couple[:, k]

        return values

    add_by_key(S, contacts.i, side(contacts.arm_j))
    add_by_key(S, contacts.j, side(contacts.arm_i))
    return S / (2.0 * packing.particle_volumes)[:, None]


def average_stress(packing: Packing, stresses: np.ndarray) -> np.ndarray:
    """Volume average ``(1/V) sum_a V^a S^a`` of particle stresses, shape (6,) or (18,)."""
    return packing.particle_volumes @ stresses / packing.volume


def strain_from_gradients(grad_u: np.ndarray, w: np.ndarray, grad_w: np.ndarray) -> np.ndarray:
    """Generalized strain E = (e, g) from displacement and rotation fields (eqns 13-14, 19).

    Parameters
    ----------
    grad_u : ndarray, shape (..., d, d)
        ``grad_u[..., j, i] = d_j u_i``.
    w : ndarray, shape (...,) in 2D (w3) or (..., 3) in 3D
        Particle rotation [rad].
    grad_w : ndarray, shape (..., 2) in 2D (d_j w3) or (..., 3, 3) in 3D (``[j, i] = d_j w_i``)

    Returns
    -------
    ndarray, shape (..., 6) or (..., 18)
        In the order of :func:`component_names` (kind="strain").
    """
    d = grad_u.shape[-1]
    if d == 2:
        e = grad_u.copy()
        # e_ji = d_j u_i - Xi_ji3 w3 : e12 -= w3, e21 += w3
        e[..., 0, 1] -= w
        e[..., 1, 0] += w
        return np.concatenate([e.reshape(e.shape[:-2] + (4,)), grad_w], axis=-1)
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    e = grad_u - np.einsum("jik,...k->...ji", eps, w)
    lead = e.shape[:-2]
    return np.concatenate([e.reshape(lead + (9,)), grad_w.reshape(lead + (9,))], axis=-1)
