"""The incremental potential of the contact laws with their limits frozen.

With the caps ``g`` of the cones held fixed (a Tresca-like problem: the
Coulomb limit ``mu p`` and the rolling limit ``eta r* p`` taken from a given
normal force instead of the current one), one step of the return mapping of
:mod:`grainpolar.laws.update` is the gradient of a convex, continuously
differentiable, piecewise quadratic function of the contact movements:

* normal: ``(1/2) k_n u_n^2``, with ``tension=False`` only for ``u_n <= 0``
  (``u_n + g`` for a watched pair of gap ``g``);
* each cone, elastic movement ``e = D - D_p,old`` (``q`` components, one
  stiffness ``k``): ``(1/2) k |e|^2`` while ``k |e| <= g``, else
  ``g |e| - g^2 / (2k)``.

Its force is the radial return with cap ``g`` and its Hessian is symmetric
(``k I`` sticking, ``(g/|e|)(I - t t^T)`` on the limit), so each frozen
problem is a convex minimization that Newton's method with a line search on
the potential solves from any start.  When ``g`` equals the limit at the
current normal force the forces are those of the Coulomb return mapping
(:func:`grainpolar.laws.update_local`); :func:`caps` gives that ``g``.

Hertz-Mindlin (``law.hertz``): the normal energy is ``W_n(delta) = (8/15) E*
sqrt(R) delta^(5/2)`` for ``delta = delta_0 - u_n > 0`` (0 apart), convex and
twice continuously differentiable in ``u_n`` (its Hessian ``k_n(delta)`` goes
to 0 at zero overlap); the tangential stiffness ``k_t(delta)`` is frozen with
the caps (:func:`caps` gives it from the normal force), so the frozen problem
stays convex and its gradient at the iterate is still the true force.

A cone's components must share one stiffness for this (``k_s = k_t`` for
3D friction, ``g_s = g_t`` for 3D rolling): :meth:`BoundLaw.isotropic_cones`
says where they do not.
"""

from __future__ import annotations

import numpy as np

from .hertz import hertz_normal
from .law import BoundLaw, components
from .state import ContactState

__all__ = ["caps", "frozen_potential"]

_PARTS = (("tangential", "friction"), ("rolling", "roll_cap"), ("twisting", "twist_cap"))


def _coefficient(law: BoundLaw, attr: str):
    value = getattr(law, attr)
    if value is None:
        return None
    if np.ndim(value) == 0 and np.isinf(value):
        return None
    return value


def caps(law: BoundLaw, normal_force: np.ndarray, closed: np.ndarray) -> dict[str, np.ndarray]:
    """The limit of each cone at given normal forces.

    Parameters
    ----------
    law : BoundLaw
    normal_force : ndarray, shape (C,)
        ``f_n`` (tension positive) [force].
    closed : ndarray of bool, shape (C,)
        Contacts that are closed (always all of them with ``tension=True``).

    Returns
    -------
    dict
        ``tangential``, ``rolling``, ``twisting`` -> caps, shape (C,)
        [force or force*length]: ``c p`` with ``p = max(-f_n, 0)`` for a finite
        coefficient ``c``; for a cone that never yields, ``inf`` on closed
        contacts and ``0`` on open ones (an open contact carries nothing).
        Hertz-Mindlin also ``tangential_stiffness``, shape (C,): ``k_t`` at
        the overlap of that normal force, ``delta = (3 p sqrt(s) / (2 K_n))^(2/3)``.
    """
    p = np.where(closed, np.maximum(-normal_force, 0.0), 0.0)
    out = {}
    for part, attr in _PARTS:
        c = _coefficient(law, attr)
        out[part] = np.where(closed, np.inf, 0.0) if c is None else c * p
    if law.hertz:
        kn, s = law.stiffness[:, 0], law.overlap_scale
        live = kn > 0
        delta = np.cbrt(np.where(live, 1.5 * p * np.sqrt(s) / np.where(live, kn, 1.0), 0.0)) ** 2
        out["tangential_stiffness"] = law.stiffness[:, components(law.dim)["tangential"][0]] * np.sqrt(delta / s)
    return out


def frozen_potential(law: BoundLaw, state: ContactState, total: np.ndarray, g: dict, floor: float = 0.0):
    """Potential, forces and Hessian of the frozen-cap problem at total movements.

    Parameters
    ----------
    law : BoundLaw
    state : ContactState
        The converged state of the last step (its plastic movements start the cones).
    total : ndarray, shape (C, m)
        Relative movement since the reference, contact frame.
    g : dict
        Caps from :func:`caps`, shape (C,) each (Hertz-Mindlin: with the
        frozen ``tangential_stiffness``; without it, ``k_t`` at ``total``).
    floor : float
        Relative stiffness ``floor * k`` added to the Hessian's diagonal (not
        to the forces or the potential), so that the Hessian of an open or
        sliding contact is not singular.

    Returns
    -------
    energy : ndarray, shape (C,)
        [force*length].
    forces : ndarray, shape (C, m)
        Gradient of the energy, contact frame [force, force*length].
    hessian : ndarray, shape (C, m, m)
        Symmetric, contact frame.
    flags : dict
        ``open``, ``sliding``, ``rolling``, ``twisting`` (bool, shape (C,)).
    """
    k = law.stiffness
    C, m = k.shape
    parts = components(law.dim)
    u = total[:, 0]
    forces = np.zeros((C, m))
    hessian = np.zeros((C, m, m))
    kt_frozen = None
    if law.hertz:
        delta = law.overlap0 - u
        closed = delta > 0.0
        p, kn_now, energy, root = hertz_normal(k[:, 0], law.overlap_scale, delta)
        forces[:, 0] = -p
        hessian[:, 0, 0] = kn_now
        kt_frozen = g.get("tangential_stiffness")
        if kt_frozen is None:
            kt_frozen = k[:, parts["tangential"][0]] * root
    else:
        u = law.normal_opening(total)  # a watched pair's gap counted in
        closed = np.ones(C, dtype=bool) if law.tension else u <= 0.0
        energy = np.where(closed, 0.5 * k[:, 0] * u * u, 0.0)
        forces[:, 0] = np.where(closed, k[:, 0] * u, 0.0)
        hessian[:, 0, 0] = np.where(closed, k[:, 0], 0.0)
    flags = {"open": ~closed}
    for part, name in (("tangential", "sliding"), ("rolling", "rolling"), ("twisting", "twisting")):
        idx = parts[part]
        if not idx:
            flags[name] = np.zeros(C, dtype=bool)
            continue
        kk = kt_frozen if (part == "tangential" and kt_frozen is not None) else k[:, idx[0]]
        cap = g[part]
        e = total[:, idx] - state.plastic[:, idx]
        norm = np.sqrt(np.einsum("ca,ca->c", e, e))
        stiff = kk > 0
        y = kk * norm
        slip = stiff & (y > cap)
        safe = np.where(slip, norm, 1.0)
        capf = np.where(slip, cap, 0.0)
        energy += np.where(slip, capf * norm - capf * capf / (2.0 * np.where(stiff, kk, 1.0)), 0.5 * kk * norm * norm)
        scale = np.where(slip, capf / (kk * safe + (~stiff)), 1.0)  # f = scale * k e
        forces[:, idx] = (scale * kk)[:, None] * e
        q = len(idx)
        t = e / safe[:, None]
        eye = np.eye(q)[None]
        block = np.where(slip[:, None, None], (capf / safe)[:, None, None] * (eye - t[:, :, None] * t[:, None, :]),
                         kk[:, None, None] * eye)
        hessian[np.ix_(np.arange(C), idx, idx)] = block
        flags[name] = slip & closed
    if floor > 0:
        ii = np.arange(m)
        hessian[:, ii, ii] += floor * k
    return energy, forces, hessian, flags
