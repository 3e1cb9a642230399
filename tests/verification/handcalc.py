"""Contact mechanics written out by hand for the verification tests.

Eqns 1, 2 (relative movements), 7 (contact forces), the particle loads that
balance them, and eqn 31 (particle stresses), in plain numpy and independent
of the package's kernels (``kinematics``, ``springs``, ``assembly``,
``micropolar``): only the contact pairs (and, in 3D, the tangent frame
convention) are taken from a :class:`grainpolar.contacts.Contacts`.

Conventions (docs/theory.md): ``delta = (u_b + w_b x r^c) - (u_a + w_a x r)``,
``theta = w_b - w_a`` with ``a = i``, ``b = j``, ``r = x_c - x_i``,
``r^c = x_c - x_j``; ``f = k delta`` and ``m = g theta`` act on ``i``.
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class Geometry:
    """Contact geometry from the pairs and the particles alone.

    ``l = x_j - x_i``, ``n = l / |l|``, contact point ``x_c = x_i + (R_i + g/2) n``
    in the middle of the gap ``g = |l| - R_i - R_j``, ``r = x_c - x_i``,
    ``r^c = x_c - x_j``; tangents ``s = (-n2, n1)`` in 2D, in 3D the package's
    frame (a convention, checked orthonormal and right-handed here).
    """

    i: np.ndarray
    j: np.ndarray
    l: np.ndarray
    n: np.ndarray
    r: np.ndarray
    rc: np.ndarray
    tangents: tuple

    @property
    def dim(self):
        return self.l.shape[1]


def geometry(packing, contacts):
    """:class:`Geometry` of the contact pairs ``(contacts.i, contacts.j)`` of ``packing``."""
    i, j = contacts.i, contacts.j
    x, R = packing.centres, packing.radii
    l = x[j] - x[i]
    dist = np.linalg.norm(l, axis=1)
    n = l / dist[:, None]
    gap = dist - R[i] - R[j]
    xc = x[i] + (R[i] + gap / 2)[:, None] * n
    if packing.dim == 2:
        tangents = (np.stack([-n[:, 1], n[:, 0]], axis=1),)
    else:
        s, t = contacts.tangents[:, 0], contacts.tangents[:, 1]
        basis = np.stack([n, s, t], axis=1)
        assert np.allclose(np.einsum("cai,cbi->cab", basis, basis), np.eye(3), atol=1e-12)
        assert np.allclose(np.cross(n, s), t, atol=1e-12)  # right-handed
        tangents = (s, t)
    return Geometry(i, j, l, n, xc - x[i], xc - x[j], tangents)


def cross2(w, r):
    """``w e_3 x r`` for a scalar rotation w (C,) and in-plane vectors r (C, 2)."""
    return w[:, None] * np.stack([-r[:, 1], r[:, 0]], axis=1)


def relative_movements(g, U):
    """Eqns 1, 2: ``(delta, theta)`` of j with respect to i, shape (C, 3) or (C, 6)."""
    d = g.dim
    u, w = U[:, :d], U[:, d:]
    i, j = g.i, g.j
    if d == 2:
        delta = (u[j] + cross2(w[j, 0], g.rc)) - (u[i] + cross2(w[i, 0], g.r))
        return np.column_stack([delta, w[j, 0] - w[i, 0]])
    delta = (u[j] + np.cross(w[j], g.rc)) - (u[i] + np.cross(w[i], g.r))
    return np.column_stack([delta, w[j] - w[i]])


def contact_forces(g, springs, D):
    """Eqn 7: ``f = k_n (delta.n) n + k_s (delta.s) s [+ k_t (delta.t) t]``, ``m = g theta``.

    ``springs``: dict of scalars ``kn, ks, gt`` (2D) or ``kn, ks, kt, gn, gs, gt`` (3D).
    """
    d = g.dim
    delta, theta = D[:, :d], D[:, d:]
    dot = lambda a, b: np.sum(a * b, axis=1)[:, None]  # noqa: E731
    n = g.n
    if d == 2:
        (s,) = g.tangents
        f = springs["kn"] * dot(delta, n) * n + springs["ks"] * dot(delta, s) * s
        return np.column_stack([f, springs["gt"] * theta])
    s, t = g.tangents
    f = springs["kn"] * dot(delta, n) * n + springs["ks"] * dot(delta, s) * s + springs["kt"] * dot(delta, t) * t
    m = springs["gn"] * dot(theta, n) * n + springs["gs"] * dot(theta, s) * s + springs["gt"] * dot(theta, t) * t
    return np.column_stack([f, m])


def _moment(r, f):
    return (r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0])[:, None] if r.shape[1] == 2 else np.cross(r, f)


def balancing_loads(n_particles, g, F):
    """External generalized loads that balance the contact forces, shape (N, ndof).

    The contact acts on i with ``f`` and moment ``m + r x f`` about i's centre, on j
    with ``-f`` and ``-(m + r^c x f)``; the loads are minus their sums per particle.
    """
    d = g.dim
    f, m = F[:, :d], F[:, d:]
    on_i = np.column_stack([f, m + _moment(g.r, f)])
    on_j = -np.column_stack([f, m + _moment(g.rc, f)])
    out = np.zeros((n_particles, F.shape[1]))
    np.add.at(out, g.i, -on_i)
    np.add.at(out, g.j, -on_j)
    return out


def energy(D, F):
    """Strain energy of the contacts, ``(1/2) sum_c D . F``."""
    return 0.5 * float(np.sum(D * F))


def cell_volumes(packing):
    """``V^a = v^a / n``: solid volume over the solid fraction of the box (eqns 25, 26)."""
    d = packing.dim
    r = packing.radii
    v = np.pi * r**2 if d == 2 else 4.0 / 3.0 * np.pi * r**3
    box = np.asarray(packing.box, float)
    n = v.sum() / np.prod(box[d:] - box[:d])
    return v / n


def volume_stress_sums(n_particles, g, F):
    """``V^a (s^a, m^a) = (1/2) sum_c [l_j f_k, l_j (m + r^c x f)_k]`` over both sides (eqn 31).

    From i: ``l``, force ``f``, neighbour's contact vector ``r^c = x_c - x_j``;
    from j: ``-l``, ``-f``, ``-m``, ``r^c = x_c - x_i``.  Shape (N, 6) or (N, 18),
    components in the order of ``component_names``.
    """
    d = g.dim
    f, m = F[:, :d], F[:, d:]

    def terms(l, f, m, rc):
        lf = np.einsum("cj,ck->cjk", l, f).reshape(len(l), -1)
        lc = np.einsum("cj,ck->cjk", l, m + _moment(rc, f)).reshape(len(l), -1)
        return np.column_stack([lf, lc])

    out = np.zeros((n_particles, 6 if d == 2 else 18))
    np.add.at(out, g.i, terms(g.l, f, m, g.rc))
    np.add.at(out, g.j, terms(-g.l, -f, -m, g.r))
    return 0.5 * out


def particle_stresses(packing, g, F):
    """Eqn 31 with ``V^a = v^a / n``, shape (N, 6) or (N, 18)."""
    return volume_stress_sums(packing.n, g, F) / cell_volumes(packing)[:, None]
