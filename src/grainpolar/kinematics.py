"""Contact kinematics: relative movements and forces at the contacts (eqns 1, 2, 7).

Conventions (theory notes): for a contact seen from particle ``i`` with
neighbour ``j``, contact vectors ``r = x_c - x_i`` and ``r^c = x_c - x_j``,

    delta = (u_j + w_j x r^c) - (u_i + w_i x r),    theta = w_j - w_i,

and the generalized force on ``i`` (tension positive) is ``F = K^c D`` with
``D = (delta, theta)``.  In 2D ``w x r = w3 (-r2, r1)`` and ``D = (delta1,
delta2, theta3)``.
"""

from __future__ import annotations

import numpy as np

from .contacts import Contacts

__all__ = [
    "dofs_per_particle",
    "contact_operator",
    "relative_movements",
    "contact_forces",
    "rigid_body_modes",
]


def dofs_per_particle(dim: int) -> int:
    """3 in 2D (u1, u2, w3); 6 in 3D (u1, u2, u3, w1, w2, w3)."""
    return 3 if dim == 2 else 6


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]x`` with ``[v]x a = v x a``, shape (C, 3, 3)."""
    z = np.zeros(v.shape[0])
    return np.stack(
        [
            np.stack([z, -v[:, 2], v[:, 1]], axis=1),
            np.stack([v[:, 2], z, -v[:, 0]], axis=1),
            np.stack([-v[:, 1], v[:, 0], z], axis=1),
        ],
        axis=1,
    )


def contact_operator(contacts: Contacts) -> tuple[np.ndarray, np.ndarray]:
    """The matrices mapping particle movements to contact relative movements.

    ``D = B_i U_i + B_j U_j`` for every contact.

    Returns
    -------
    B_i, B_j : ndarray, shape (C, 3, 3) in 2D or (C, 6, 6) in 3D
        Rows: components of D; columns: the particle's DOFs.
    """
    r, rc = contacts.arm_i, contacts.arm_j
    C = contacts.n
    if contacts.dim == 2:
        Bi = np.zeros((C, 3, 3))
        Bj = np.zeros((C, 3, 3))
        Bi[:, 0, 0] = Bi[:, 1, 1] = Bi[:, 2, 2] = -1.0
        Bj[:, 0, 0] = Bj[:, 1, 1] = Bj[:, 2, 2] = 1.0
        # -(w_i x r) = w_i (r2, -r1);  +(w_j x rc) = w_j (-rc2, rc1)
        Bi[:, 0, 2] = r[:, 1]
        Bi[:, 1, 2] = -r[:, 0]
        Bj[:, 0, 2] = -rc[:, 1]
        Bj[:, 1, 2] = rc[:, 0]
        return Bi, Bj
    eye = np.eye(3)
    Bi = np.zeros((C, 6, 6))
    Bj = np.zeros((C, 6, 6))
    Bi[:, :3, :3] = -eye
    Bi[:, 3:, 3:] = -eye
    Bj[:, :3, :3] = eye
    Bj[:, 3:, 3:] = eye
    # w x r = -[r]x w
    Bi[:, :3, 3:] = _skew(r)
    Bj[:, :3, 3:] = -_skew(rc)
    return Bi, Bj


def relative_movements(contacts: Contacts, movements: np.ndarray) -> np.ndarray:
    """Generalized relative movement D = (delta, theta) at each contact (eqns 1, 2).

    Parameters
    ----------
    contacts : Contacts
    movements : ndarray, shape (N, 3) in 2D or (N, 6) in 3D
        Particle displacements and rotations ``(u, w)`` [length, rad].

    Returns
    -------
    ndarray, shape (C, 3) or (C, 6)
    """
    d = contacts.dim
    Ui, Uj = movements[contacts.i], movements[contacts.j]
    r, rc = contacts.arm_i, contacts.arm_j
    if d == 2:
        wi, wj = Ui[:, 2:3], Uj[:, 2:3]
        cross_j = wj * np.stack([-rc[:, 1], rc[:, 0]], axis=1)
        cross_i = wi * np.stack([-r[:, 1], r[:, 0]], axis=1)
        delta = Uj[:, :2] + cross_j - Ui[:, :2] - cross_i
        return np.concatenate([delta, wj - wi], axis=1)
    delta = Uj[:, :3] + np.cross(Uj[:, 3:], rc) - Ui[:, :3] - np.cross(Ui[:, 3:], r)
    return np.concatenate([delta, Uj[:, 3:] - Ui[:, 3:]], axis=1)


def contact_forces(stiffness: np.ndarray, relative: np.ndarray) -> np.ndarray:
    """Generalized contact force F = K^c D on the reference particle i (eqn 7).

    Parameters
    ----------
    stiffness : ndarray, shape (C, 3, 3) or (C, 6, 6)
        K^c from :func:`grainpolar.springs.contact_stiffness`.
    relative : ndarray, shape (C, 3) or (C, 6)
        D from :func:`relative_movements`.

    Returns
    -------
    ndarray, shape (C, 3) or (C, 6)
        ``(f, m)``: force [force] and moment [force*length] on particle i,
        tension positive; particle j receives ``-F``.
    """
    return np.einsum("cab,cb->ca", stiffness, relative)


def rigid_body_modes(centres: np.ndarray, origin=None) -> np.ndarray:
    """Rigid-body motions of a set of particles, shape (N*ndof, m).

    2D: translations in x1, x2 and the rotation about x3 (m = 3);
    3D: three translations and three rotations (m = 6).  A rotation ``w0``
    moves particle centres by ``w0 x x`` and rotates every particle by ``w0``.
    The rotations are about ``origin`` (shape (d,)), by default the mean
    centre; a part of a packing (one MPI rank's) passes the whole one's.
    """
    N, d = centres.shape
    if origin is None:
        origin = centres.mean(axis=0) if N else np.zeros(d)
    x = centres - np.asarray(origin, dtype=float)
    if d == 2:
        B = np.zeros((N, 3, 3))
        B[:, 0, 0] = B[:, 1, 1] = 1.0
        B[:, 0, 2] = -x[:, 1]
        B[:, 1, 2] = x[:, 0]
        B[:, 2, 2] = 1.0
        return B.reshape(N * 3, 3)
    B = np.zeros((N, 6, 6))
    for a in range(3):
        B[:, a, a] = 1.0
        axis = np.zeros(3)
        axis[a] = 1.0
        B[:, :3, 3 + a] = np.cross(axis, x)
        B[:, 3 + a, 3 + a] = 1.0
    return B.reshape(N * 6, 6)
