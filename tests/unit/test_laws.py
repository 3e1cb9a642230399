"""Contact laws: closed forms of one contact, flags, energy bookkeeping, consistent tangent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grainpolar.contacts import contacts_from_pairs
from grainpolar.errors import ParameterError
from grainpolar.laws import ContactLaw, components, dissipation, initial_state, stored_energy, update, update_local
from grainpolar.packing import Packing
from grainpolar.springs import Springs

KN, KS, GT = 1000.0, 400.0, 50.0


def pair(dim, radii=(1.0, 1.0)):
    x = np.zeros((2, dim))
    x[1, 0] = radii[0] + radii[1]
    p = Packing(x, np.array(radii))
    return p, contacts_from_pairs(p, [0], [1])


def random_contacts(dim, n=40, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 10, (n, dim))
    p = Packing(x, rng.uniform(0.4, 0.6, n))
    i = np.arange(n - 1)
    return p, contacts_from_pairs(p, i, i + 1)


def springs(dim):
    return Springs(KN, KS, GT) if dim == 2 else Springs(KN, KS, GT, kt=300.0, gn=20.0, gs=30.0)


def run_path(law, path):
    """Apply a sequence of local increments (C, m); return the states."""
    st = initial_state(law.n, law.dim)
    out = [st]
    for dd in path:
        st, _ = update_local(law, st, dd)
        out.append(st)
    return out


# ---------------------------------------------------------------- parameters
def test_law_rejects_bad_coefficients():
    with pytest.raises(ParameterError, match="friction: expected a number >= 0"):
        ContactLaw(Springs(1.0, 1.0), friction=-0.1)
    with pytest.raises(ParameterError, match="rolling"):
        ContactLaw(Springs(1.0, 1.0), rolling=float("nan"))
    with pytest.raises(ParameterError, match="tension: expected true or false"):
        ContactLaw(Springs(1.0, 1.0), tension="no")
    assert ContactLaw(Springs(1.0, 1.0)).linear
    assert not ContactLaw(Springs(1.0, 1.0), friction=0.5).linear


def test_rstar_is_the_harmonic_mean_radius():
    p, c = pair(2, (1.0, 3.0))
    law = ContactLaw(Springs(KN, KS, GT), rolling=0.2).bind(p, c)
    assert law.rstar[0] == pytest.approx(1.5)
    assert law.roll_cap[0] == pytest.approx(0.3)


# ---------------------------------------------------------------- closed forms
@pytest.mark.parametrize("dim", [2, 3])
def test_preloaded_pair_pushed_tangentially(dim):
    """Force saturates at mu f_n, unloads at k_s, dissipates mu f_n times the slip."""
    mu, un = 0.4, -0.01  # compressive preload p = k_n 0.01 = 10
    p, c = pair(dim)
    law = ContactLaw(springs(dim), friction=mu).bind(p, c)
    m = law.stiffness.shape[1]
    s = 1  # first tangent
    P = KN * 0.01
    steps = []
    first = np.zeros((1, m))
    first[0, 0] = un
    steps.append(first)
    du = 0.001
    for _ in range(30):  # 0.03 of tangential movement; sticks to 0.01 (k_s u_s = 4 = mu p)
        d = np.zeros((1, m))
        d[0, s] = du
        steps.append(d)
    for _ in range(5):  # unload by 0.005
        d = np.zeros((1, m))
        d[0, s] = -du
        steps.append(d)
    states = run_path(law, steps)
    fs = np.array([st.forces[0, s] for st in states])
    us = np.array([st.total[0, s] for st in states])
    loading = slice(1, 32)
    expect = np.minimum(KS * us[loading], mu * P)
    np.testing.assert_allclose(fs[loading], expect, rtol=1e-12, atol=1e-12)
    assert states[31].sliding[0] and not states[5].sliding[0]
    # elastic unloading at k_s from the saturated force
    np.testing.assert_allclose(fs[31:], mu * P - KS * (us[31] - us[31:]), rtol=1e-12)
    assert not states[-1].sliding[0]
    # dissipation = mu p times the slip (slip = 0.03 - mu p / k_s)
    slip = us[31] - mu * P / KS
    diss = sum(dissipation(law, a, b)["friction"][0] for a, b in zip(states[:-1], states[1:]))
    assert states[-1].plastic[0, s] == pytest.approx(slip, rel=1e-12)
    assert diss == pytest.approx(mu * P * slip, rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_pulled_apart_opens_and_closes(dim):
    """Opens at zero force, carries nothing (shear and moment too), closes again unloaded."""
    p, c = pair(dim)
    law = ContactLaw(springs(dim), tension=False).bind(p, c)
    m = law.stiffness.shape[1]
    d = np.zeros((1, m))
    d[0, 0], d[0, 1], d[0, -1] = -0.002, 0.003, 0.01  # compressed, sheared, rotated
    st1, _ = update_local(law, initial_state(1, dim), d)
    assert st1.forces[0, 0] == pytest.approx(-2.0) and not st1.open[0]
    pull = np.zeros((1, m))
    pull[0, 0], pull[0, 1] = 0.0025, 0.001  # u_n = +0.0005: open
    st2, K2 = update_local(law, st1, pull)
    assert st2.open[0]
    assert np.all(st2.forces == 0.0) and np.all(K2 == 0.0)
    assert stored_energy(law, st2)[0] == 0.0
    back = np.zeros((1, m))
    back[0, 0], back[0, 1] = -0.0015, 0.002  # u_n = -0.001: closed; shear from the closing point only
    st3, _ = update_local(law, st2, back)
    assert not st3.open[0]
    assert st3.forces[0, 0] == pytest.approx(-1.0)
    assert st3.forces[0, 1] == pytest.approx(KS * 0.002)
    assert st3.forces[0, -1] == pytest.approx(0.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_rolling_moment_saturates(dim):
    eta = 0.3
    p, c = pair(dim, (1.0, 1.0))
    law = ContactLaw(springs(dim), rolling=eta).bind(p, c)
    m = law.stiffness.shape[1]
    r = components(dim)["rolling"][-1]
    g = law.stiffness[0, r]
    steps = [np.eye(m)[[0]] * -0.01]
    for _ in range(20):
        steps.append(np.eye(m)[[r]] * 0.01)
    states = run_path(law, steps)
    mr = np.array([st.forces[0, r] for st in states[1:]])
    th = np.array([st.total[0, r] for st in states[1:]])
    cap = eta * 1.0 * KN * 0.01
    np.testing.assert_allclose(mr, np.minimum(g * th, cap), rtol=1e-12)
    assert states[-1].rolling[0]


def test_twisting_moment_saturates_3d():
    p, c = pair(3, (1.0, 2.0))
    law = ContactLaw(springs(3), twisting=0.1).bind(p, c)
    steps = [np.eye(6)[[0]] * -0.01] + [np.eye(6)[[3]] * 0.01] * 10
    states = run_path(law, steps)
    cap = 0.1 * (4.0 / 3.0) * KN * 0.01
    assert states[-1].forces[0, 3] == pytest.approx(cap)
    assert states[-1].twisting[0]
    assert states[2].forces[0, 3] == pytest.approx(20.0 * 0.01)  # g_n theta before yielding


def test_3d_cone_is_circular():
    """A tangential push at 45 degrees saturates on the circle, in the direction of the trial force."""
    p, c = pair(3)
    law = ContactLaw(Springs(KN, KS, GT), friction=0.5).bind(p, c)
    d = np.zeros((1, 6))
    d[0, 0] = -0.01
    d[0, 1] = d[0, 2] = 0.02
    st, _ = update_local(law, initial_state(1, 3), d)
    f = st.forces[0, 1:3]
    assert np.hypot(*f) == pytest.approx(0.5 * 10.0)
    assert f[0] == pytest.approx(f[1])


# ---------------------------------------------------------------- tangent
def states_for_fd(dim, kind, seed=3, law=None):
    """A law, a converged state and an increment that leaves every contact in one regime."""
    if law is None:
        p, c = random_contacts(dim, seed=seed)
        law = ContactLaw(springs(dim), friction=0.3, tension=False, rolling=0.05, twisting=0.05).bind(p, c)
    rng = np.random.default_rng(seed)
    C, m = law.stiffness.shape
    pre = np.zeros((C, m))
    pre[:, 0] = -0.01  # p = 10
    pre[:, 1:] = rng.uniform(-1, 1, (C, m - 1)) * 1e-4
    st0, _ = update_local(law, initial_state(C, dim), pre)
    d = np.zeros((C, m))
    d[:, 0] = rng.uniform(-1, 1, C) * 1e-3
    parts = components(dim)
    if kind == "stick":
        d[:, 1:] = rng.uniform(-1, 1, (C, m - 1)) * 1e-4
    elif kind == "slip":
        d[:, parts["tangential"]] = rng.choice([-1, 1], (C, len(parts["tangential"]))) * rng.uniform(0.02, 0.04, (C, len(parts["tangential"])))
    elif kind == "rolling":
        rot = parts["rolling"] + parts["twisting"]
        d[:, rot] = rng.choice([-1, 1], (C, len(rot))) * rng.uniform(0.3, 0.6, (C, len(rot)))
    elif kind == "open":
        d[:, 0] = 0.01 + rng.uniform(0.001, 0.01, C)
        d[:, 1:] = rng.uniform(-1, 1, (C, m - 1)) * 1e-3
    return law, st0, d


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["stick", "slip", "rolling", "open"])
def test_consistent_tangent_equals_finite_differences(dim, kind):
    law, st0, d = states_for_fd(dim, kind)
    new, K = update_local(law, st0, d)
    flag = {"stick": ~(new.sliding | new.rolling | new.open), "slip": new.sliding, "rolling": new.rolling, "open": new.open}[kind]
    assert flag.all(), f"not every contact is in the {kind} regime"
    C, m = d.shape
    h = 1e-7
    fd = np.zeros((C, m, m))
    for b in range(m):  # loop over the local DOF, not over contacts
        e = np.zeros(m)
        e[b] = h
        fp = update_local(law, st0, d + e)[0].forces
        fm = update_local(law, st0, d - e)[0].forces
        fd[:, :, b] = (fp - fm) / (2 * h)
    scale = np.abs(K).max()
    assert np.abs(fd - K).max() <= 1e-6 * scale
    if kind == "slip":
        assert not np.allclose(K, np.swapaxes(K, 1, 2))  # the coupling to u_n makes it non-symmetric


@pytest.mark.parametrize("dim", [2, 3])
def test_global_update_is_the_rotated_local_one(dim):
    law, st0, d = states_for_fd(dim, "slip")
    Dg = law.to_global(d)
    new, f, mom, Kg = update(law, st0, Dg[:, :dim], Dg[:, dim:])
    ref, Kl = update_local(law, st0, d)
    np.testing.assert_allclose(np.concatenate([f, mom], axis=1), law.to_global(ref.forces), atol=1e-13)
    # global tangent: dF/dD by finite differences in global components
    h = 1e-7
    m = d.shape[1]
    for b in range(m):
        e = np.zeros(m)
        e[b] = h
        _, fp, mp, _ = update(law, st0, (Dg + e)[:, :dim], (Dg + e)[:, dim:])
        _, fm, mm, _ = update(law, st0, (Dg - e)[:, :dim], (Dg - e)[:, dim:])
        col = (np.concatenate([fp, mp], 1) - np.concatenate([fm, mm], 1)) / (2 * h)
        np.testing.assert_allclose(col, Kg[:, :, b], atol=1e-6 * np.abs(Kg).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_energy_bookkeeping_of_a_random_path(dim):
    """(1/2)(F0 + F1).dD = d(stored) + dissipated on every step, through stick, slip, rolling, open."""
    p, c = random_contacts(dim, seed=5)
    law = ContactLaw(springs(dim), friction=0.3, tension=False, rolling=0.05, twisting=0.05).bind(p, c)
    rng = np.random.default_rng(1)
    C, m = law.stiffness.shape
    st = initial_state(C, dim)
    seen = np.zeros(4, bool)
    for k in range(40):
        d = rng.normal(0, 2e-3, (C, m))
        d[:, 0] -= 1e-3 * math.cos(k / 5)
        new, _ = update_local(law, st, d)
        w = 0.5 * np.einsum("ca,ca->c", st.forces + new.forces, d)
        diss = sum(dissipation(law, st, new).values())
        np.testing.assert_allclose(w, stored_energy(law, new) - stored_energy(law, st) + diss, atol=1e-13)
        seen |= [new.sliding.any(), new.rolling.any(), new.open.any(), (~new.open).any()]
        st = new
    assert seen.all()


# ---------------------------------------------------------------- the frozen-cap potential
def _circular(dim):
    return Springs(KN, KS, GT) if dim == 2 else Springs(KN, KS, GT, gn=20.0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["stick", "slip", "rolling", "open"])
def test_frozen_potential_gradient_and_hessian_are_its_derivatives(dim, kind):
    """Forces = d(energy)/dD and Hessian = d(forces)/dD by central differences; with the caps of the
    current normal force the forces are those of the Coulomb return mapping."""
    from grainpolar.laws import caps, frozen_potential

    p, c = random_contacts(dim, seed=3)
    law = ContactLaw(_circular(dim), friction=0.3, tension=False, rolling=0.05, twisting=0.05).bind(p, c)
    _, st0, d = states_for_fd(dim, kind, law=law)
    total = st0.total + d
    new, _ = update_local(law, st0, d)
    g = caps(law, new.forces[:, 0], ~new.open)
    E, F, H, flags = frozen_potential(law, st0, total, g)
    np.testing.assert_allclose(F, new.forces, rtol=1e-12, atol=1e-12 * np.abs(new.forces).max())
    for name in ("open", "sliding", "rolling"):
        assert np.array_equal(flags[name], getattr(new, name))
    C, m = d.shape
    h = 1e-7
    dE = np.zeros((C, m))
    dF = np.zeros((C, m, m))
    for b in range(m):  # loop over the local DOF, not over contacts
        e = np.zeros(m)
        e[b] = h
        Ep, Fp, _, _ = frozen_potential(law, st0, total + e, g)
        Em, Fm, _, _ = frozen_potential(law, st0, total - e, g)
        dE[:, b] = (Ep - Em) / (2 * h)
        dF[:, :, b] = (Fp - Fm) / (2 * h)
    assert np.abs(dE - F).max() <= 1e-6 * np.abs(F).max()
    assert np.abs(dF - H).max() <= 1e-6 * np.abs(H).max()
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 2), atol=1e-12 * np.abs(H).max())
    # convex: the Hessian has no negative eigenvalue
    assert np.linalg.eigvalsh(H).min() >= -1e-9 * np.abs(H).max()
