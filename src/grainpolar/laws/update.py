"""The return mapping of the contact laws: forces, new state and consistent tangent.

Pure and vectorized over contacts.  From the converged state of the last step
and the step's increment of relative movement:

1. normal: ``f_n = k_n u_n``; with ``tension=False`` a contact with
   ``u_n > 0`` is open: no force, no moment, zero tangent, and its elastic
   tangential and rotational movements are reset (it closes again unloaded);
   a watched pair (``law.gap``, see ``ContactLaw.reach``) counts its gap in:
   ``f_n = k_n (u_n + g)``, open while ``u_n + g > 0``;
2. each cone (sliding ``(f_s[, f_t])``, rolling ``m_r``, twisting ``m_n``)
   by elastic predictor ``f_tr = k (e_old + de)`` and radial return
   ``f = f_tr cap / |f_tr|`` when ``|f_tr| > cap``, ``cap = c p`` with
   ``p = max(-f_n, 0)`` and ``c = mu``, ``eta r*`` or ``eta_t r*``; the
   plastic movement grows by ``(f_tr - f) / k``;
3. the consistent tangent of a yielding cone,
   ``df/de = (cap / |f_tr|)(I - t t^T) k + c t (dp/du_n)``, ``t = f_tr / |f_tr|``,
   ``dp/du_n = -k_n``: non-symmetric through the coupling to the normal movement.

Hertz-Mindlin stiffness (``law.hertz``, :mod:`grainpolar.laws.hertz`): the
overlap is ``delta = delta_0 - u_n`` (``u_n`` the movement since the
reference, ``delta_0`` the overlap of the packing as read), the normal force
``p = (4/3) E* sqrt(R) delta^(3/2)`` with tangent ``k_n(delta)``, and the
contact is open for ``delta <= 0`` (no tension; a contact that only touches
carries nothing and has no stiffness, so it is flagged open and the
stepping solver's floor stiffness keeps its tangent regular).  The tangential trial force is
``f_tr = k_t(delta) (e_old + du_s)``: the elastic tangential movement
``e = u_s - slip`` times the Mindlin stiffness at the *current* overlap (the
force of LIGGGHTS' tangential history; YADE's HertzMindlin adds ``k_t du_s``
to the old force instead, which makes a step's result depend on how the step
is cut).  While sticking, ``f_s`` depends on ``u_n`` through ``k_t``: the
tangent gains ``df_s/du_n = f_tr d(ln k_t)/du_n = -f_tr / (2 delta)``; on the
cone the direction ``f_tr / |f_tr| = e / |e|`` does not depend on ``k_t`` and
the tangent is that of the linear law with ``k = k_t(delta)``,
``dp/du_n = -k_n(delta)``.  Rolling and twisting keep the springs' ``g``.

Pre-stress: at the reference (no movement) a Hertz contact already carries
``p_0 = p(delta_0)``.  These forces enter the first step's equilibrium as
internal forces that the loads and supports must balance: a packing read from
a DEM in equilibrium stays where it is, any imbalance of the overlaps is
relaxed in the first step (a first stage without loads makes that relaxation
a stage of its own).  :func:`reference_state` has these forces;
:func:`stored_energy` counts the normal energy from the reference.
"""

from __future__ import annotations

import numpy as np

from .hertz import hertz_normal
from .law import BoundLaw, components
from .state import ContactState, initial_state

__all__ = ["update_local", "update", "stored_energy", "dissipation", "reference_state", "tangential_stiffening"]


def _cone(D, Dp, F, Kt, k, idx, factor, p, dp_dn, closed, kk=None, dlog=None):
    """Predictor / radial return of one cone in place; returns the yielding mask (C,).

    ``kk`` (C, q): the cone's stiffness when it is not ``k[:, idx]`` (Hertz-Mindlin);
    ``dlog`` (C,): ``d(ln kk)/du_n`` when it varies with the normal movement.
    """
    e = D[:, idx] - Dp[:, idx]
    kk = k[:, idx] if kk is None else kk
    ftr = kk * e
    rows = np.arange(D.shape[0])
    if factor is None or (np.ndim(factor) == 0 and np.isinf(factor)):
        F[:, idx] = ftr
        for a, ia in enumerate(idx):
            Kt[:, ia, ia] = kk[:, a]
        if dlog is not None:
            Kt[:, idx, 0] = ftr * dlog[:, None]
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
    stick = 0.0 if dlog is None else ftr * dlog[:, None]
    coupling = np.where(yielding[:, None], fac * t * dp_dn[:, None], stick)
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
    if law.hertz:
        delta = law.overlap0 - D[:, 0]
        closed = delta > 0.0
        p, kn_now, _, root = hertz_normal(k[:, 0], law.overlap_scale, delta)
        F[:, 0] = -p
        Kt[:, 0, 0] = kn_now
        dp_dn = -kn_now
        tang = parts["tangential"]
        pos = delta > 0.0
        dlog = np.where(pos, -0.5 / np.where(pos, delta, 1.0), 0.0)  # k_t ~ sqrt(delta_0 - u_n)
        sliding = _cone(D, Dp, F, Kt, k, tang, law.friction, p, dp_dn, closed, k[:, tang] * root[:, None], dlog)
    else:
        un = law.normal_opening(D)  # a watched pair's gap counted in
        fn = k[:, 0] * un
        closed = np.ones(C, dtype=bool) if law.tension else un <= 0.0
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


def _hertz_stiffness(law: BoundLaw, state: ContactState) -> np.ndarray:
    """Hertz-Mindlin: the local stiffness at the state's overlap (normal: the tangent k_n(delta)), shape (C, m)."""
    tang = components(law.dim)["tangential"]
    _, kn, _, root = hertz_normal(law.stiffness[:, 0], law.overlap_scale, law.overlap0 - state.total[:, 0])
    k = law.stiffness.copy()
    k[:, 0] = kn
    k[:, tang] *= root[:, None]
    return k


def reference_state(law: BoundLaw) -> ContactState:
    """The reference state of a bound law: no movement, every contact sticking.

    Its forces are those of the law at no movement: zero for the spring law
    (as :func:`~grainpolar.laws.initial_state`), the pre-stress
    ``f_n = -p(delta_0)`` for Hertz-Mindlin contacts that overlap in the
    packing (those with ``delta_0 = 0`` are open).
    """
    st = initial_state(law.n, law.dim)
    if law.hertz:
        st.forces[:, 0] = -hertz_normal(law.stiffness[:, 0], law.overlap_scale, law.overlap0)[0]
        st.open[:] = law.overlap0 <= 0.0
    elif law.gap is not None:
        st.open[:] = law.gap > 0.0  # a watched pair is open until its gap closes
    return st


def stored_energy(law: BoundLaw, state: ContactState) -> np.ndarray:
    """Elastic energy ``(1/2) sum_k k_k e_k^2`` of each contact [force*length], shape (C,).

    An open contact stores nothing.  Hertz-Mindlin: the normal energy
    ``W_n(delta) - W_n(delta_0)``, ``W_n = (8/15) E* sqrt(R) delta^(5/2)``,
    counted from the pre-stressed reference (so it is 0 there, and negative
    where a contact unloads below its pre-stress), plus
    ``|f_s|^2 / (2 k_t) = (1/2) k_t(delta) |e_s|^2`` at the current overlap
    and ``(1/2) g e^2`` for the rotations.
    """
    e = state.elastic
    if law.hertz:
        k = _hertz_stiffness(law, state)
        w = law.overlap0 - state.total[:, 0]
        kn, s = law.stiffness[:, 0], law.overlap_scale
        normal = hertz_normal(kn, s, w)[2] - hertz_normal(kn, s, law.overlap0)[2]
        return normal + 0.5 * np.einsum("ca,ca,ca->c", k[:, 1:], e[:, 1:], e[:, 1:])
    if not law.tension:
        e = e.copy()
        e[:, 0] = np.minimum(law.normal_opening(e), 0.0)  # the normal plastic movement stays 0
    return 0.5 * np.einsum("ca,ca,ca->c", law.stiffness, e, e)


def tangential_stiffening(law: BoundLaw, old: ContactState, new: ContactState) -> np.ndarray:
    """Hertz-Mindlin: ``-(1/2)(k_t,new - k_t,old) e_old . e_new`` of a step, shape (C,) [force*length].

    The change of the tangential energy ``(1/2) k_t |e|^2`` that the varying
    ``k_t(delta)`` makes and no force works for (:func:`dissipation` books it
    with friction); zero for constant springs.
    """
    if not law.hertz:
        return np.zeros(new.n)
    tang = components(law.dim)["tangential"]
    k_old, k_new = _hertz_stiffness(law, old)[:, tang[0]], _hertz_stiffness(law, new)[:, tang[0]]
    dot = np.einsum("ca,ca->c", old.elastic[:, tang], new.elastic[:, tang])
    return 0.5 * (k_old - k_new) * dot


def dissipation(law: BoundLaw, old: ContactState, new: ContactState) -> dict[str, np.ndarray]:
    """Inelastic work of a step, per contact and kind [force*length].

    The trapezoidal rule on the inelastic movements,
    ``(1/2)(F_old + F_new) . (D_p,new - D_p,old)`` (normal: the separation
    ``max(u_n, 0)``), is what makes ``(1/2)(F_old + F_new) . dD = d(stored) +
    dissipated`` exact for the diagonal local springs.

    Hertz-Mindlin: the tangential spring ``k_t(delta)`` changes with the
    overlap, so ``(1/2) k_t |e|^2`` changes at a fixed elastic movement
    although no force works on it (Mindlin's law without micro-slip is not
    hyperelastic).  Over a step that change is ``-(1/2)(k_t,new - k_t,old)
    e_old . e_new`` exactly (with the trapezoidal work); it is booked with the
    ``friction`` term (alone: :func:`tangential_stiffening`): negative when the
    overlap grows, so a stiffening contact "dissipates" less than it slips.
    The Hertz normal force has no kink at zero overlap and no term here; the
    trapezoidal rule integrates it with an error ``O(k_n ddelta^3 / delta)``
    a step, so the balance holds to second order in the step size.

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
    if law.hertz:
        out["friction"] = out["friction"] + tangential_stiffening(law, old, new)
        out["opening"] = np.where(new.open, work[:, 1:].sum(axis=1), 0.0)
        return out
    opening = np.where(new.open, work[:, 1:].sum(axis=1), 0.0)
    if not law.tension:
        opened = np.maximum(law.normal_opening(new.total), 0.0) - np.maximum(law.normal_opening(old.total), 0.0)
        opening = opening + fm[:, 0] * opened
    out["opening"] = opening
    return out
