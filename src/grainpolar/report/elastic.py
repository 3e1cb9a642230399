"""Classical elastic solutions for a surface load, and the moduli to use them with.

Overlaid on the stress-against-depth figures of a case report:

* 2D: a uniform strip load ``p`` on ``a <= x <= b`` of an elastic
  half-space (plane strain; the stresses do not depend on the moduli),
  :func:`strip_load_stresses`;
* 3D: a uniform load on a rectangle, the Boussinesq point-load stresses
  integrated over it (:func:`rectangle_stresses`, depends on Poisson's
  ratio), with Newmark's closed form of the vertical stress
  (:func:`rectangle_vertical_stress`) as its check.

Signs: these functions return stresses **compression positive**, the
geotechnical habit; the report negates them to the project's tension-positive
convention before overlaying.  ``z`` is the depth below the loaded surface.

Moduli
------
:func:`isotropic_moduli` takes the assembly-average tensor ``A`` (the
project's component order, rows stress, columns strain) and returns the
isotropic ``lambda, mu`` whose normal stiffnesses match it on average:
``lambda + 2 mu = mean_i a_iiii`` and ``lambda = mean_{i != j} a_iijj``, hence
``mu = (mean a_iiii - mean a_iijj) / 2``; then ``E = mu (3 lambda + 2 mu) /
(lambda + mu)``, ``nu = lambda / (2 (lambda + mu))``.  In 2D these are the
plane-strain constants of a unit thickness (E in force/length); in 3D the
usual ones (force/length^2).  The shear part of ``A`` (``a_1212``, the
micropolar asymmetric part) is reported as ``G_shear = mean of a_ijij, i != j``
for comparison but not used.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = ["isotropic_moduli", "strip_load_stresses", "rectangle_vertical_stress", "rectangle_stresses",
           "boussinesq_point"]


def isotropic_moduli(A, dim: int) -> dict:
    """Isotropic ``lambda, mu, E, nu`` (and ``G_shear``) from the assembly tensor (see the module notes).

    Parameters
    ----------
    A : array_like, shape (6, 6) in 2D or (18, 18) in 3D
    dim : int

    Returns
    -------
    dict
        ``lambda``, ``mu``, ``E``, ``nu``, ``G_shear`` [force/length^(d-1)].
    """
    A = np.asarray(A, dtype=float)
    n = 6 if dim == 2 else 18
    if A.shape != (n, n):
        raise ParameterError(f"A: expected shape ({n}, {n}) for a {dim}D tensor, got {A.shape}")
    d = dim

    def col(j, i):  # strain e_ji, row-major in (j, i)
        return d * j + i

    normal = [A[col(i, i), col(i, i)] for i in range(d)]
    lateral = [A[col(i, i), col(j, j)] for i in range(d) for j in range(d) if i != j]
    shear = [A[col(i, j), col(i, j)] for i in range(d) for j in range(d) if i != j]
    l2m, lam = float(np.mean(normal)), float(np.mean(lateral))
    mu = 0.5 * (l2m - lam)
    if not mu > 0 or not lam + mu > 0:
        msg = f"the assembly tensor has no positive isotropic part (lambda + 2 mu = {l2m:g}, lambda = {lam:g})"
        raise ParameterError(msg)
    E = mu * (3 * lam + 2 * mu) / (lam + mu)
    nu = lam / (2 * (lam + mu))
    return {"lambda": lam, "mu": mu, "E": float(E), "nu": float(nu), "G_shear": float(np.mean(shear))}


def strip_load_stresses(x, z, a: float, b: float, p: float):
    """Stresses of a uniform strip load ``p`` on ``a <= x <= b`` of an elastic half-space (plane strain).

    Parameters
    ----------
    x, z : array_like
        Horizontal position and depth (> 0) [length], broadcast together.
    a, b : float
        The loaded interval (``a < b``) [length].
    p : float
        Pressure [force/length], pushing down.

    Returns
    -------
    sx, sz, txz : ndarray
        Compression positive [force/length]: with ``t_k = arctan((x - x_k)/z)``,
        ``alpha = t_a - t_b`` and ``beta = t_a + t_b``:
        ``sz = p/pi (alpha + sin alpha cos beta)``,
        ``sx = p/pi (alpha - sin alpha cos beta)``,
        ``txz = p/pi sin alpha sin beta`` (Poulos and Davis 1974, 2.1.2).
    """
    if not b > a:
        raise ParameterError(f"strip load: expected a < b, got a = {a}, b = {b}")
    x, z = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(z, dtype=float))
    if np.any(z <= 0):
        raise ParameterError("strip load: the depth z must be > 0")
    ta, tb = np.arctan((x - a) / z), np.arctan((x - b) / z)
    alpha, beta = ta - tb, ta + tb
    s, c = np.sin(alpha), np.cos(beta)
    k = p / np.pi
    return k * (alpha - s * c), k * (alpha + s * c), k * s * np.sin(beta)


def _newmark_corner(B, L, z):
    """Vertical stress per unit pressure under the corner of a B x L rectangle (odd in B and in L)."""
    R1, R2 = L * L + z * z, B * B + z * z
    R3 = np.sqrt(B * B + L * L + z * z)
    return (np.arctan(B * L / (z * R3)) + B * L * z / R3 * (1.0 / R1 + 1.0 / R2)) / (2 * np.pi)


def rectangle_vertical_stress(x, y, z, rect, p: float):
    """Newmark's closed form: vertical stress under a uniform load on a rectangle.

    Parameters
    ----------
    x, y, z : array_like
        Point (horizontal ``x, y``, depth ``z > 0``) [length].
    rect : (x1, x2, y1, y2)
        The loaded rectangle on the surface.
    p : float
        Pressure [force/length^2].

    Returns
    -------
    ndarray
        ``sz``, compression positive: the corner formula
        ``p/(2 pi) [atan(BL/(z R3)) + B L z / R3 (1/(L^2+z^2) + 1/(B^2+z^2))]``
        summed over the four corners with signed ``B, L``.
    """
    x1, x2, y1, y2 = (float(v) for v in rect)
    x, y, z = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, z)))
    out = (_newmark_corner(x2 - x, y2 - y, z) - _newmark_corner(x1 - x, y2 - y, z)
           - _newmark_corner(x2 - x, y1 - y, z) + _newmark_corner(x1 - x, y1 - y, z))
    return p * out


def boussinesq_point(x, y, z, P: float, nu: float):
    """Stresses of a point force ``P`` (downward) at the origin of an elastic half-space.

    Returns
    -------
    sx, sy, sz : ndarray
        Compression positive [force/length^2] at ``(x, y)``, depth ``z > 0``.
    """
    x, y, z = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, z)))
    r2 = x * x + y * y
    R = np.sqrt(r2 + z * z)
    k = P / (2 * np.pi)
    safe = np.where(r2 > 0, r2, 1.0)
    ax = np.where(r2 > 0, (x * x - y * y) / (safe * R * (R + z)) + y * y * z / (R**3 * safe), 0.5 / (z * z))
    ay = np.where(r2 > 0, (y * y - x * x) / (safe * R * (R + z)) + x * x * z / (R**3 * safe), 0.5 / (z * z))
    sx = k * (3 * x * x * z / R**5 - (1 - 2 * nu) * ax)
    sy = k * (3 * y * y * z / R**5 - (1 - 2 * nu) * ay)
    sz = k * 3 * z**3 / R**5
    return sx, sy, sz


def _graded(a: float, b: float, n: int):
    """Gauss points and weights on [a, b], clustered at ``a`` (u = s^2 mapping)."""
    s, w = np.polynomial.legendre.leggauss(n)
    s, w = 0.5 * (s + 1), 0.5 * w
    return a + (b - a) * s * s, (b - a) * 2 * s * w


def rectangle_stresses(x: float, y: float, z, rect, p: float, nu: float, n: int = 40):
    """Boussinesq stresses integrated over a uniformly loaded rectangle, along a vertical line.

    Parameters
    ----------
    x, y : float
        The vertical line [length].
    z : array_like, shape (k,)
        Depths (> 0).
    rect : (x1, x2, y1, y2)
    p : float
        Pressure [force/length^2].
    nu : float
        Poisson's ratio (the horizontal stresses depend on it).
    n : int
        Gauss points per direction in each of the four parts the rectangle
        is cut into at the line (graded towards the cut).

    Returns
    -------
    sx, sy, sz : ndarray, shape (k,)
        Compression positive.
    """
    x1, x2, y1, y2 = (float(v) for v in rect)
    z = np.atleast_1d(np.asarray(z, dtype=float))
    if np.any(z <= 0):
        raise ParameterError("rectangle load: the depth z must be > 0")
    cx, cy = min(max(x, x1), x2), min(max(y, y1), y2)
    out = np.zeros((3, z.size))
    for xa, xb in ((cx, x1), (cx, x2)):
        if xa == xb:
            continue
        gx, wx = _graded(xa, xb, n)
        wx = np.abs(wx)
        for ya, yb in ((cy, y1), (cy, y2)):
            if ya == yb:
                continue
            gy, wy = _graded(ya, yb, n)
            wy = np.abs(wy)
            X, Y = np.meshgrid(gx - x, gy - y, indexing="ij")
            W = (wx[:, None] * wy[None, :]).ravel()
            s = boussinesq_point(X.ravel()[:, None], Y.ravel()[:, None], z[None, :], p, nu)
            out += np.stack([np.einsum("q,qk->k", W, c) for c in s])
    return out[0], out[1], out[2]
