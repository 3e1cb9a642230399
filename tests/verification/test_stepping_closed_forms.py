"""Closed forms of the contact laws on small assemblies (issue 13, docs/verification.md).

Each expected number is derived by hand (the derivations are in
docs/verification.md, section "Contact laws: closed forms"), never taken
from a previous run:

* a hexagonal lattice of equal disks under biaxial compression along a lattice
  direction, driven by the affine field on its boundary: the 60/120 degree
  contacts start sliding at the strain ratio ``a/b = (sqrt3 k_s/k_n + 3 mu) /
  (sqrt3 k_s/k_n - mu)`` (major stress along the 0 degree contacts), the
  contact forces and the stress ratio after it, the friction dissipation;
* a disk on two fixed disks and a sphere on three fixed spheres (``tension =
  false``), loaded by their weight and a growing horizontal force: the loads at
  which the back contact starts sliding and opens, the movement on the front
  contacts alone after it, the limit ``H/W = tan(beta + atan mu)`` of the disk;
  without friction the law has no equilibrium past the opening (a limit);
* a twisting moment on a pair of spheres (limit ``eta_t r* f_n``);
* step-size objectivity and the energy balance ``work = stored + dissipated``.

The pair tests of :mod:`tests.verification.test_stepping` are not repeated.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import grainpolar as gp
from grainpolar.boundary import PointLoad, Support
from grainpolar.generate import hexagonal_lattice
from grainpolar.laws import ContactLaw
from grainpolar.micropolar import particle_stresses
from grainpolar.packing import Packing
from grainpolar.stepping import Stage, solve_steps

KN, KS, GT = 1000.0, 400.0, 50.0
ALPHA = KS / KN
SQ3 = math.sqrt(3.0)


def _energy_balance(table, rtol=1e-8):
    """work of the loads and prescribed movements = stored + dissipated, at every step."""
    w = table["work"]
    gap = np.abs(w - table["stored_energy"] - table["dissipated_energy"])
    assert gap.max() <= rtol * np.abs(w).max(), f"energy balance off by {gap.max() / np.abs(w).max():.2e}"


# ------------------------------------------------------------ hexagonal lattice
def _hex_patch():
    p = hexagonal_lattice(6, 6)  # R = 0.5, d = 1: 36 disks, 16 with all six neighbours
    c = gp.detect_contacts(p, 0.01)
    theta = np.degrees(np.arctan2(c.normal[:, 1], c.normal[:, 0])) % 180.0
    family = np.rint(theta / 60.0).astype(int) % 3  # 0, 60, 120 degrees
    assert np.allclose(theta, 60.0 * family + 180.0 * (theta > 150))
    return p, c, family


def _affine(p, rows, e1, e2):
    """The boundary disks moved by u = (e1 x, e2 y) about the patch centre, rotations held."""
    x = p.centres - p.centres.mean(axis=0)
    return [Support({"ux": e1 * x[rows, 0], "uy": e2 * x[rows, 1], "rot": 0.0}, particles=rows)]


def hex_onset(mu, major):
    """Strain ratio (major / minor compression) at which the 60 and 120 degree contacts start sliding."""
    if major == "x":  # a/b, a along the 0 degree contacts
        return (SQ3 * ALPHA + 3 * mu) / (SQ3 * ALPHA - mu)
    return (SQ3 * ALPHA + mu) / (SQ3 * ALPHA - 3 * mu)  # b/a, b across them


def hex_forces(a, b, mu):
    """(f_n, f_s) of the 0, 60 and 120 degree families under compressions a (x) and b (y), d = 1."""
    p0, p60 = KN * a, KN * (a + 3 * b) / 4
    F = KS * (a - b) * SQ3 / 4  # elastic shear of the 60 degree family
    F = math.copysign(min(abs(F), mu * p60), F)
    return np.array([[-p0, 0.0], [-p60, F], [-p60, -F]])


def hex_stress_ratio(a, b, mu):
    """Compressive sigma_11 / sigma_22 of a disk with its six neighbours."""
    f = hex_forces(a, b, mu)
    p0, p60, F = -f[0, 0], -f[1, 0], f[1, 1]
    return (p0 + p60 / 2 + SQ3 * F / 2) / (1.5 * p60 - SQ3 * F / 2)


@pytest.mark.parametrize("mu, major", [(0.3, "x"), (0.1, "y")])
def test_hexagonal_lattice_slides_at_the_predicted_stress_ratio(mu, major):
    p, c, family = _hex_patch()
    boundary = np.flatnonzero(c.counts(p.n) < 6)
    rho = hex_onset(mu, major)
    eps, n_steps, end = 1e-3, 16, 1.4 * rho  # isotropic eps, then the major compression to end * eps
    e_end = (-end * eps, -eps) if major == "x" else (-eps, -end * eps)
    stages = [Stage(1, supports=_affine(p, boundary, -eps, -eps)),
              Stage(n_steps, supports=_affine(p, boundary, *e_end))]
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT), friction=mu), stages, rtol=1e-10)
    T = res.table
    assert res.stopped is None and len(T) == 1 + n_steps
    ratio = 1.0 + T["load_factor"][1:] * (end - 1.0)
    before, after = ratio < rho * (1 - 1e-9), ratio > rho * (1 + 1e-9)
    assert before.sum() >= n_steps // 2 and after.sum() >= n_steps // 4  # the onset lies inside the path
    sliding = T["sliding"][1:]
    assert np.all(sliding[before] == 0) and T["sliding"][0] == 0
    assert np.all(sliding[after] == np.count_nonzero(family > 0))  # every 60 and 120 degree contact
    assert np.all(res.state.sliding == (family > 0))
    # the contact forces at the end (local frame: f_n along n, f_s along s = (-n2, n1); f on i)
    a, b = (end * eps, eps) if major == "x" else (eps, end * eps)
    fn = np.einsum("cd,cd->c", res.forces[:, :2], c.normal)
    fs = np.einsum("cd,cd->c", res.forces[:, :2], c.tangents[:, 0])
    expected = hex_forces(a, b, mu)[family]
    scale = KN * max(a, b)
    np.testing.assert_allclose(fn, expected[:, 0], atol=1e-8 * scale)
    np.testing.assert_allclose(fs, expected[:, 1], atol=1e-8 * scale)
    assert np.all(np.abs(fs[family > 0]) == pytest.approx(-mu * fn[family > 0], rel=1e-9))
    # the stress ratio of the disks with six neighbours: above the onset ratio, as the closed form after sliding
    s = particle_stresses(p, c, res.forces)[c.counts(p.n) == 6]
    measured = s[:, 0] / s[:, 3] if major == "x" else s[:, 3] / s[:, 0]
    onset = hex_stress_ratio(rho * eps, eps, mu) if major == "x" else 1 / hex_stress_ratio(eps, rho * eps, mu)
    closed = hex_stress_ratio(a, b, mu) if major == "x" else 1 / hex_stress_ratio(a, b, mu)
    np.testing.assert_allclose(measured, closed, rtol=1e-8)
    assert closed > onset > 1.5
    _energy_balance(T)
    # 2 % short of the onset strain ratio: nothing slides, the stress ratio is within 2 % below the onset's
    near = 0.98 * rho
    e_near = (-near * eps, -eps) if major == "x" else (-eps, -near * eps)
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT), friction=mu), stages[:1] + [
        Stage(4, supports=_affine(p, boundary, *e_near))], rtol=1e-10)
    assert res.table["sliding"].max() == 0
    s = particle_stresses(p, c, res.forces)[c.counts(p.n) == 6]
    measured = s[:, 0] / s[:, 3] if major == "x" else s[:, 3] / s[:, 0]
    assert np.all((measured < onset) & (measured > 0.98 * onset))


def test_hexagonal_lattice_friction_dissipation():
    """Each sliding contact dissipates mu p dslip, p = k_n (a + 3b)/4, dslip = (sqrt3 - mu/alpha) da / 4 (d = 1).

    The onset ratio is a stage end, so the trapezoidal rule of the energy account is exact.
    """
    mu, eps = 0.3, 1e-3
    p, c, family = _hex_patch()
    boundary = np.flatnonzero(c.counts(p.n) < 6)
    rho = hex_onset(mu, "x")
    a0, a1 = rho * eps, 1.4 * rho * eps
    stages = [Stage(1, supports=_affine(p, boundary, -eps, -eps)),
              Stage(3, supports=_affine(p, boundary, -a0, -eps)),
              Stage(4, supports=_affine(p, boundary, -a1, -eps))]
    res = solve_steps(p, c, ContactLaw(gp.Springs(KN, KS, GT), friction=mu), stages, rtol=1e-10)
    T = res.table
    per_contact = mu * KN * (SQ3 - mu / ALPHA) / 16 * ((a1**2 - a0**2) / 2 + 3 * eps * (a1 - a0))
    assert T["friction_dissipation"][3] <= 1e-9 * per_contact  # nothing before the onset
    assert T["friction_dissipation"][-1] == pytest.approx(np.count_nonzero(family > 0) * per_contact, rel=1e-8)
    _energy_balance(T)


# ------------------------------------------------------ a particle on supports
def reduced_stiffness(normals, R):
    """Stiffness of the top particle in (u_x, u_y, w_z) on fixed supports at ``normals`` (top -> support).

    Per contact, from the energy (1/2)[k_n (n.u)^2 + k_s |t|^2 + g |w|^2] with
    t = (I - nn) u + R w x n and in-plane u, w = w_z e_z:
    K_uu = (k_n - k_s) a a^T + k_s I, K_uw = k_s R e, K_ww = k_s R^2 |e|^2 + g_t,
    a = (n_x, n_y), e = (-n_y, n_x).  (3D: out-of-plane movements vanish by the
    mirror symmetry z -> -z of the supports.)
    """
    K = np.zeros((3, 3))
    for n in np.atleast_2d(normals):
        a, e = n[:2], np.array([-n[1], n[0]])
        K[:2, :2] += (KN - KS) * np.outer(a, a) + KS * np.eye(2)
        K[:2, 2] += KS * R * e
        K[2, :2] += KS * R * e
        K[2, 2] += KS * R**2 * (e @ e) + GT
    return K


def _on_supports(dim, beta_deg, R=1.0):
    """A particle (last row) on 2 (2D) or 3 (3D) fixed ones; the back support (row 0) faces -x."""
    beta = math.radians(beta_deg)
    s, c = math.sin(beta), math.cos(beta)
    if dim == 2:
        n = np.array([[-s, -c], [s, -c]])
    else:
        az = np.radians([180.0, 60.0, -60.0])
        n = np.column_stack([s * np.cos(az), np.full(3, -c), s * np.sin(az)])
    top = np.zeros(dim)
    top[1] = 2 * R * c
    p = Packing(np.vstack([top + 2 * R * n, top]), np.full(len(n) + 1, R))
    k = len(n)
    con = gp.contacts_from_pairs(p, list(range(k)), [k] * k)
    names = ("ux", "uy", "rot") if dim == 2 else ("ux", "uy", "uz", "rx", "ry", "rz")
    sup = [Support({nm: 0.0 for nm in names}, particles=np.arange(k))]
    return p, con, sup, n


def _push(p, sup, W, H, n_steps, max_cuts=4, fz=0.0):
    top = np.array([p.n - 1])
    horizontal = {"fx": H} if p.dim == 2 else {"fx": H, "fz": fz}
    return [Stage(1, loads=[PointLoad(top, {"fy": -W})], supports=sup),
            Stage(n_steps, loads=[PointLoad(top, horizontal)], supports=sup, max_cuts=max_cuts)]


def _back_contact_loads(n, R, mu):
    """H/W at which the back contact starts sliding, and at which it opens (it slides, the front ones stick).

    Elastic on all contacts: u = K^-1 (H, -W, 0); sliding of the back contact where
    k_s |c u_x - s u_y + R w_z| = mu k_n (-s u_x - c u_y).  Opening: the back contact
    carries nothing at p = 0, so the movement is that of the front contacts alone,
    and p = k_n n_back . u = 0.
    """
    a = n[0, :2]
    tb = np.array([-a[1], a[0]])  # in-plane tangent of the back contact
    K = reduced_stiffness(n, R)
    uH, uW = np.linalg.solve(K, [1.0, 0.0, 0.0]), np.linalg.solve(K, [0.0, -1.0, 0.0])

    def excess(u):  # shear - mu p of the back contact, linear in the movement
        return KS * (tb @ u[:2] + R * u[2]) - mu * KN * (a @ u[:2])

    h_slide = -excess(uW) / excess(uH)
    Kf = reduced_stiffness(n[1:], R)
    fH, fW = np.linalg.solve(Kf, [1.0, 0.0, 0.0]), np.linalg.solve(Kf, [0.0, -1.0, 0.0])
    h_open = -(a @ fW[:2]) / (a @ fH[:2])
    h_open_elastic = -(a @ uW[:2]) / (a @ uH[:2])
    return h_slide, h_open, h_open_elastic, Kf


def test_disk_on_two_supports_closed_forms_agree_with_the_reduced_stiffness():
    """The 2D loads written out (docs) equal those of the reduced 3x3 stiffness: the derivation is consistent."""
    beta, R, mu = math.radians(35.0), 1.0, 0.5
    s, c = math.sin(beta), math.cos(beta)
    _, _, _, n = _on_supports(2, 35.0, R)
    gam = GT / (KS * R**2 + GT)
    kx = 2 * KN * s**2 + 2 * KS * c**2 * gam
    v = 1.0 / (2 * (KN * c**2 + KS * s**2))
    h_slide = kx * v * (mu * KN * c - KS * s) / (KS * c * gam + mu * KN * s)
    X = KN / KS + KN * R**2 / GT
    cot2 = 1.0 / math.tan(2 * beta)
    h_open = (c * cot2 + s * X) / (c * X - s * cot2)
    h_elastic = (c / s) * (KN * s**2 + KS * c**2 * gam) / (KN * c**2 + KS * s**2)
    got = _back_contact_loads(n, R, mu)[:3]
    np.testing.assert_allclose(got, [h_slide, h_open, h_elastic], rtol=1e-12)
    np.testing.assert_allclose([h_slide, h_open, h_elastic], [0.249186, 0.724591, 0.638467], atol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_particle_on_supports_slides_then_opens_at_the_predicted_loads(dim):
    """Weight W, then H growing: the back contact slides at H_s, opens at H_o and carries nothing after;
    the particle then rests on the front contact(s) alone, elastic (its movement K_front^-1 (H, -W, 0)).
    """
    mu, W, R = 0.5, 10.0, 1.0
    beta = 35.0 if dim == 2 else 40.0
    p, con, sup, n = _on_supports(dim, beta, R)
    h_slide, h_open, _, Kf = _back_contact_loads(n, R, mu)
    h_max, n_steps = (1.6, 32) if dim == 2 else (0.8, 16)  # short of the front contacts' sliding
    res = solve_steps(p, con, ContactLaw(gp.Springs(KN, KS, GT), friction=mu, tension=False),
                      _push(p, sup, W, h_max * W, n_steps), rtol=1e-10, min_contacts=1, keep_movements=True)
    T = res.table
    h = T["load_factor"][1:] * h_max  # H / W of each step of the push
    sliding, opened = T["sliding"][1:], T["open"][1:]
    step = h_max / n_steps
    k_slide, k_open = int(np.argmax(sliding > 0)), int(np.argmax(opened > 0))
    assert T["sliding"][0] == 0 and T["open"][0] == 0
    assert h[k_slide] - step < h_slide <= h[k_slide] and sliding[:k_slide].max() == 0
    assert h[k_open] - step < h_open <= h[k_open] and opened[:k_open].max() == 0
    assert np.all(sliding[k_slide:k_open] == 1) and np.all(opened[k_open:] == 1)
    assert not res.state.sliding[0] and res.state.open[0]
    assert np.all(res.forces[0] == 0.0)  # the open contact carries nothing, moments included
    # on the front contacts alone: the movement of their elastic springs
    top = np.array([hist[-1] for hist in res.history[1 + k_open:]])
    for U, hk in zip(top, h[k_open:]):
        q = U[[0, 1, 2]] if dim == 2 else U[[0, 1, 5]]
        # rtol 1e-7: the equilibrium holds to rtol 1e-10 of the load, the movements to its condition number times that
        np.testing.assert_allclose(q, np.linalg.solve(Kf, [hk * W, -W, 0.0]), rtol=1e-7, atol=1e-12)
        if dim == 3:
            assert np.abs(U[[2, 3, 4]]).max() <= 1e-9 * np.abs(U).max()
    assert res.stopped is None and len(T) == 1 + n_steps
    _energy_balance(T)


def test_disk_on_one_support_slides_off_at_tan_beta_plus_phi():
    """After the back contact opened the disk rests on the front one alone: it slides where the load
    (H, -W) leaves the friction cone, H/W = tan(beta + atan mu); under load control that is a limit."""
    mu, W, beta = 0.5, 10.0, 35.0
    p, con, sup, _ = _on_supports(2, beta)
    h_limit = math.tan(math.radians(beta) + math.atan(mu))  # 1.84677
    top = np.array([p.n - 1])
    step, cuts = 0.02, 4
    stages = _push(p, sup, W, 1.6 * W, 8) + [Stage(20, loads=[PointLoad(top, {"fx": 20 * step * W})], supports=sup,
                                                   max_cuts=cuts)]
    res = solve_steps(p, con, ContactLaw(gp.Springs(KN, KS, GT), friction=mu, tension=False), stages, rtol=1e-10,
                      min_contacts=1, max_iter=12)
    T = res.table
    assert T["open"][8] == 1 and T["sliding"][8:].max() == 0  # open before stage 2, the front contact sticks
    assert res.limit is not None and res.limit["stage"] == 2, res.stopped
    assert 1.6 + res.limit["load_factor"] * 20 * step == pytest.approx(h_limit, abs=step / 2**cuts * 1.01)
    _energy_balance(T)


@pytest.mark.parametrize("dim", [2, 3])
def test_no_tension_without_friction_has_no_equilibrium_past_the_opening(dim):
    """friction = inf, tension = false: at p = 0 the back contact still holds its elastic shear, open it holds
    none, so between the elastic opening load and that of the front contacts alone no state is in equilibrium:
    under load control the path ends at the elastic opening load (a limit, within the cut size)."""
    W, R = 10.0, 1.0
    p, con, sup, n = _on_supports(dim, 35.0 if dim == 2 else 40.0, R)
    _, h_open_front, h_elastic, _ = _back_contact_loads(n, R, 0.5)
    h_max, n_steps, cuts = 1.0, 40, 4
    # the gap with no equilibrium (2D 0.086 W, 3D 0.041 W); a larger step would land past it, where the
    # particle rests on the front contacts alone, and step over the limit
    assert h_open_front - h_elastic > h_max / n_steps
    res = solve_steps(p, con, ContactLaw(gp.Springs(KN, KS, GT), tension=False), _push(p, sup, W, h_max * W,
                      n_steps, cuts), rtol=1e-10, min_contacts=1, max_iter=12)
    assert res.limit is not None and res.limit["stage"] == 1
    assert res.limit["load_factor"] * h_max == pytest.approx(h_elastic, abs=h_max / n_steps / 2**cuts * 1.01)
    assert res.table["open"].max() == 0
    _energy_balance(res.table)


def test_twisting_moment_on_a_pair_of_spheres_is_a_limit_at_eta_t_rstar_fn():
    """Load control: a moment about the normal beyond eta_t r* f_n has no equilibrium."""
    eta_t, P, M, n_steps, cuts = 0.15, 10.0, 3.0, 10, 5  # capacity eta_t r* P = 1.5 (r* = 1): load factor 0.5
    p = Packing(np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]), np.ones(2))
    c = gp.contacts_from_pairs(p, [0], [1])
    held = {k: 0.0 for k in ("ux", "uy", "uz", "rx", "ry", "rz")}
    sup = [Support(held, particles=np.array([0])), Support({"uy": 0.0, "uz": 0.0, "ry": 0.0, "rz": 0.0},
                                                           particles=np.array([1]))]
    stages = [Stage(1, loads=[PointLoad(np.array([1]), {"fx": -P})], supports=sup),
              Stage(n_steps, loads=[PointLoad(np.array([1]), {"mx": M})], supports=sup, max_cuts=cuts)]
    law = ContactLaw(gp.Springs(KN, KS, GT), friction=0.5, twisting=eta_t)
    res = solve_steps(p, c, law, stages, rtol=1e-12, min_contacts=1, max_iter=8, keep_movements=True)
    assert res.limit is not None and res.limit["stage"] == 1
    assert res.limit["load_factor"] * M == pytest.approx(eta_t * P, abs=M / n_steps / 2**cuts * 1.01)
    T = res.table
    lf = T["load_factor"][1:]
    # elastic until then (a step that lands on the limit itself may carry either flag: a tie to rounding)
    below = np.r_[True, lf < 0.5 - 1e-9]
    assert T["twisting"][below].max() == 0 and T["sliding"].max() == 0 and T["rolling"].max() == 0
    # the twist is M t / g_n
    twist = np.array([U[1, 3] for U in res.history[1:]])
    np.testing.assert_allclose(twist, lf * M / GT, rtol=1e-9)
    _energy_balance(T)


# ------------------------------------------------------------ step size
def _movement_path(res, cols):
    return np.array([U[-1, cols] for U in res.history])


def test_halving_the_steps_moves_the_load_displacement_curve_by_less_than_one_percent():
    """2D: the 1-component cone's return mapping is exact for monotonic sliding, so halving the steps
    changes nothing (to the tolerance); 3D, pushed obliquely (the sliding direction turns): < 1 %."""
    mu, W = 0.5, 10.0
    law = ContactLaw(gp.Springs(KN, KS, GT), friction=mu, tension=False)
    # 2D up to 0.7 W (the back contact slides from 0.249 W, opens at 0.7246 W)
    p, con, sup, _ = _on_supports(2, 35.0)
    runs = [solve_steps(p, con, law, _push(p, sup, W, 0.7 * W, n), rtol=1e-10, min_contacts=1, keep_movements=True)
            for n in (7, 14)]
    coarse, fine = (_movement_path(r, [0, 1, 2]) for r in runs)
    assert runs[0].table["sliding"][-1] == 1 and runs[0].table["open"].max() == 0
    np.testing.assert_allclose(fine[::2], coarse, rtol=1e-7, atol=1e-12)
    # 3D, the force at 30 degrees from the supports' mirror plane, up to 0.5 W (sliding from ~0.17 W)
    p, con, sup, _ = _on_supports(3, 40.0)
    ang = math.radians(30.0)
    H = 0.5 * W
    runs = [solve_steps(p, con, law, _push(p, sup, W, H * math.cos(ang), n, fz=H * math.sin(ang)), rtol=1e-10,
                        min_contacts=1, keep_movements=True) for n in (5, 10)]
    assert all(r.stopped is None for r in runs) and runs[0].table["sliding"][-1] == 1
    assert runs[0].table["open"].max() == 0
    direction = np.array([math.cos(ang), 0.0, math.sin(ang)])
    curves = []
    for r in runs:
        lf = r.table["load_factor"][1:]
        u = _movement_path(r, [0, 1, 2])[1:] @ direction
        curves.append((lf, u))
    (lf_c, u_c), (lf_f, u_f) = curves
    moved = np.abs(np.interp(lf_c, lf_f, u_f) - u_c)
    assert moved.max() < 0.01 * np.abs(u_c).max()
    for r in runs:
        _energy_balance(r.table)
