"""The return mapping of the contact laws: forces, new state and consistent tangent.

Pure and vectorized over contacts.  From the converged state of the last step
and the step's increment of relative movement:

1. normal: ``f_n = k_n u_n``; with ``tension=False`` a contact with
   ``u_n > 0`` is open: no force, no moment, zero tangent, and its elastic
   tangential and rotational movements are reset (it closes again unloaded);
2. each cone (sliding ``(f_s[, f_t])``, rolling ``m_r``, twisting ``m_n``)
   by elastic predictor ``f_tr = k (e_old + de)`` and radial return
   ``f = f_tr cap / |f_tr|`` when ``|f_tr| > cap``, ``cap = c p`` with
   ``p = max(-f_n, 0)`` and ``c = mu``, ``eta r*`` or ``eta_t r*``; the
   plastic movement grows by ``(f_tr - f) / k``;
3. the consistent tangent of a yielding cone,
   ``df/de = (cap / |f_tr|)(I - t t^T) k + c t (dp/du_n)``, ``t = f_tr / |f_tr|``,
   ``dp/du_n = -k_n``: non-symmetric through the coupling to the normal movement.
"""

from __future__ import annotations

import numpy as np

from .law import BoundLaw, components
from .state import ContactState

__all__ = ["update_local", "update", "stored_energy", "dissipation"]


def _cone(D, Dp, F, Kt, k, idx, factor, p, dp_dn, closed):
    """Predictor / radial return of one cone in place; returns the yielding mask (C,)."""
    e = D[:, idx] - Dp[:, idx]
    kk = k[:, idx]
    ftr = kk * e
    rows = np.arange(D.shape[0])
    if factor is None or (np.ndim(factor) == 0 and np.isinf(factor)):
        F[:, idx] = ftr
        for a, ia in enumerate(idx):
            Kt[:, ia, ia] = kk[:, a]
        return np.zeros(D.shape[0], dtype=bool)
    cap = factor * p
    norm = np.sqrt(np.einsum("ca,ca->c", ftr, ftr))
    yielding = closed & (norm > cap)
    safe = np.where(yielding, norm, 1.0)
    scale = np.where(yielding, cap / safe, 1.0)
    f = ftr * scale[:, None]
    F[:, idx] = f
    with np.errstate(divide="ignore", invalid="ignore"):
        dp = np.where(kk > 0, (ftr - f) / np.where(kk > 0, kk, 1.0), 0.0)
    Dp[:, idx] += dp
    t = ftr / safe[:, None]
    q = len(idx)
    # stick: diag(k); slip: scale (I - t t) diag(k) + factor t (dp/du_n)
    proj = np.eye(q)[None] - t[:, :, None] * t[:, None, :]
    slip_t = scale[:, None, None] * proj * kk[:, None, :]
    stick_t = np.zeros((D.shape[0], q, q))
    stick_t[:, np.arange(q), np.arange(q)] = kk
    block = np.where(yielding[:, None, None], slip_t, stick_t)
    Kt[np.ix_(rows, idx, idx)] = block
    fac = factor if np.ndim(factor) == 0 else factor[:, None]
    coupling = np.where(yielding[:, None], fac * t * dp_dn[:, None], 0.0)
    Kt[:, idx, 0] = coupling
    return yielding


def update_local(law: BoundLaw, state: ContactState, d_local: np.ndarray):
    """Return mapping in the contact frame.

    Parameters
    ----------
    law : BoundLaw
    state : ContactState
        The converged state the increment starts from.
    d_local : ndarray, shape (C, m)
        Increment of the relative movement since ``state``, contact frame.

    Returns
    -------
    new_state : ContactState
    tangent : ndarray, shape (C, m, m)
        ``dF_loc / dD_loc`` (consistent, non-symmetric where a cone yields).
    """
    k = law.stiffness
    C, m = k.shape
    D = state.total + d_local
    Dp = state.plastic.copy()
    F = np.zeros((C, m))
    Kt = np.zeros((C, m, m))
    parts = components(law.dim)
    fn = k[:, 0] * D[:, 0]
    closed = np.ones(C, dtype=bool) if law.tension else D[:, 0] <= 0.0
    F[:, 0] = np.where(closed, fn, 0.0)
    Kt[:, 0, 0] = np.where(closed, k[:, 0], 0.0)
    p_raw = -fn
    pressed = closed & (p_raw > 0)
    p = np.where(pressed, p_raw, 0.0)
    dp_dn = np.where(pressed, -k[:, 0], 0.0)
    sliding = _cone(D, Dp, F, Kt, k, parts["tangential"], law.friction, p, dp_dn, closed)
    rolling = _cone(D, Dp, F, Kt, k, parts["rolling"], law.roll_cap, p, dp_dn, closed)
    if parts["twisting"]:
        twisting = _cone(D, Dp, F, Kt, k, parts["twisting"], law.twist_cap, p, dp_dn, closed)
    else:
        twisting = np.zeros(C, dtype=bool)
    is_open = ~closed
    if is_open.any():
        rest = np.arange(1, m)
        Dp[np.ix_(is_open, rest)] = D[np.ix_(is_open, rest)]  # elastic movements reset: it closes unloaded
        F[is_open] = 0.0
        Kt[is_open] = 0.0
    new = ContactState(total=D, plastic=Dp, forces=F, open=is_open, sliding=sliding & closed,
                       rolling=rolling & closed, twisting=twisting & closed)
    return new, Kt


def update(law: BoundLaw, state: ContactState, d_delta: np.ndarray, d_theta: np.ndarray):
    """Return mapping for increments of the global relative movements (eqns 1, 2).

    Parameters
    ----------
    law : BoundLaw
        From :meth:`ContactLaw.bind`.
    state : ContactState
    d_delta : ndarray, shape (C, d)
        Increment of ``delta`` since ``state`` [length], global components.
    d_theta : ndarray, shape (C, 1) in 2D or (C, 3) in 3D
        Increment of ``theta`` [rad].

    Returns
    -------
    new_state : ContactState
    forces : ndarray, shape (C, d)
        Contact force on particle ``i`` (global, tension positive) [force].
    moments : ndarray, shape (C, 1) or (C, 3)
        Contact moment on ``i`` [force*length].
    tangent : ndarray, shape (C, m, m)
        ``dF/dD`` in global components, for the assembly of
        :func:`grainpolar.assembly.assemble_contact_stiffness`.
    """
    d = law.dim
    dD = np.concatenate([np.asarray(d_delta, float).reshape(law.n, d),
                         np.asarray(d_theta, float).reshape(law.n, -1)], axis=1)
    new, Kl = update_local(law, state, law.to_local(dD))
    F = law.to_global(new.forces)
    return new, F[:, :d], F[:, d:], law.tangent_to_global(Kl)


def stored_energy(law: BoundLaw, state: ContactState) -> np.ndarray:
    """Elastic energy ``(1/2) sum_k k_k e_k^2`` of each contact [force*length], shape (C,).

    An open contact stores nothing.
    """
    e = state.elastic
    if not law.tension:
        e = e.copy()
        e[:, 0] = np.minimum(e[:, 0], 0.0)
    return 0.5 * np.einsum("ca,ca,ca->c", law.stiffness, e, e)


def dissipation(law: BoundLaw, old: ContactState, new: ContactState) -> dict[str, np.ndarray]:
    """Inelastic work of a step, per contact and kind [force*length].

    The trapezoidal rule on the inelastic movements,
    ``(1/2)(F_old + F_new) . (D_p,new - D_p,old)`` (normal: the separation
    ``max(u_n, 0)``), is what makes ``(1/2)(F_old + F_new) . dD = d(stored) +
    dissipated`` exact for the diagonal local springs.

    Returns
    -------
    dict
        ``friction``, ``rolling``, ``twisting`` (contacts closed at the end of
        the step) and ``opening`` (contacts open at the end: the elastic energy
        released when they opened, plus, for any contact whose normal movement
        changed sign in the step, the trapezoidal rule's error at the kink,
        ``O(k_n du_n^2)``), each of shape (C,).
    """
    fm = 0.5 * (old.forces + new.forces)
    dp = new.plastic - old.plastic
    work = fm * dp
    parts = components(law.dim)
    closed = ~new.open
    out = {}
    for name in ("tangential", "rolling", "twisting"):
        idx = parts[name]
        w = work[:, idx].sum(axis=1) if idx else np.zeros(new.n)
        out["friction" if name == "tangential" else name] = np.where(closed, w, 0.0)
    opening = np.where(new.open, work[:, 1:].sum(axis=1), 0.0)
    if not law.tension:
        gap = np.maximum(new.total[:, 0], 0.0) - np.maximum(old.total[:, 0], 0.0)
        opening = opening + fm[:, 0] * gap
    out["opening"] = opening
    return out
