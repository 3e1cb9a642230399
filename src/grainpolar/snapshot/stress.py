"""Stresses of a snapshot: particle Cauchy and couple stress, their average, the virial, the out-of-balance.

Particle stresses (eqns 31-33), with the paper's choices by default::

    s_jk = (1/V^a) sum_c a_j f_k
    m_jk = (1/V^a) sum_c a_j (m_k + (r^c x f)_k)

over the contacts ``c`` of particle ``a``, ``f`` and ``m`` the force and
contact couple **on** ``a``, ``r^c`` the neighbour's contact vector, and

* ``arm="half-branch"`` (the paper): ``a = l / 2``, half the branch vector
  to the neighbour; ``arm="contact"``: ``a = x_c - x_a``, from the centre to
  the contact point (YADE's ``bodyStressTensors``);
* ``volume="cell"`` (the paper): ``V^a = v^a / n`` (eqns 25-26), the
  particle's share of the box; ``volume="solid"``: ``V^a = 4/3 pi R^3``, the
  sphere's volume, **also for disks** (as YADE divides).

``arm="half-branch", volume="cell"`` is exactly
:func:`grainpolar.micropolar.particle_stresses`, what every solver of the
package reports.  YADE's ``bodyStressTensors`` is ``arm="contact",
volume="solid"`` transposed (YADE puts the force index first); see
``docs/snapshots.md``.

Whatever the arm and the volume, the volume-weighted sum of the particles'
Cauchy stresses is the virial of the contacts, ``sum_a V^a s^a =
sum_c l f`` (the two arms of a contact differ by its branch vector), so the
assembly average ``(1/V) sum_a V^a s^a`` equals the virial stress; LAMMPS'
``compute pressure`` reports its opposite (compression positive):
``P_ab = -(1/V) sum_c l_a f_b`` with ``l = x_j - x_i`` and ``f`` on ``i``,
``p = P_aa / d``.
"""

from __future__ import annotations

import numpy as np

from .._grouping import add_by_key
from ..dem import out_of_balance
from ..errors import ParameterError
from ..micropolar import component_names, incidences, particle_stresses
from .snapshot import Snapshot

__all__ = [
    "ARMS",
    "VOLUMES",
    "average_stress",
    "snapshot_stresses",
    "stress_summary",
    "stress_volumes",
    "unbalanced",
    "virial_pressure",
]

ARMS = ("half-branch", "contact")
VOLUMES = ("cell", "solid")


def _check(name: str, value: str, valid) -> str:
    if value not in valid:
        msg = f"{name}: expected one of {', '.join(valid)}, got {value!r}"
        raise ParameterError(msg)
    return value


def stress_volumes(packing, volume: str = "cell") -> np.ndarray:
    """The volume each particle's stress is divided by, shape (N,) [length^d, or length^3 for "solid"].

    ``"cell"``: ``V^a = v^a / n`` (:attr:`grainpolar.packing.Packing.particle_volumes`);
    ``"solid"``: ``4/3 pi R^3`` in 2D and 3D (YADE's).
    """
    _check("volume", volume, VOLUMES)
    if volume == "cell":
        return packing.particle_volumes
    return (4.0 / 3.0) * np.pi * packing.radii**3


def _arm_sums(packing, contacts, forces: np.ndarray, arm: str) -> np.ndarray:
    """``sum_c a_j f_k`` and ``sum_c a_j (m + r^c x f)_k`` per particle with the chosen arm, shape (N, 6|18)."""
    d = packing.dim
    particle, branch, rc, _ = incidences(contacts)
    f_all = np.concatenate([forces, -forces])  # on the reference particle: F from i, -F from j
    S = np.zeros((packing.n, 6 if d == 2 else 18))

    def values(rows):
        f, mom, r, l = f_all[rows, :d], f_all[rows, d:], rc[rows], branch[rows]
        a = 0.5 * l if arm == "half-branch" else r + l  # own contact vector: x_c - x_a = r^c + l
        for j in range(d):
            for k in range(d):
                yield a[:, j] * f[:, k]
        if d == 2:
            couple = mom[:, 0] + r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]
            for j in range(2):
                yield a[:, j] * couple
        else:
            couple = mom + np.cross(r, f)
            for j in range(3):
                for k in range(3):
                    yield a[:, j] * couple[:, k]

    add_by_key(S, particle, values)
    return S


def snapshot_stresses(snapshot: Snapshot, arm: str = "half-branch", volume: str = "cell") -> np.ndarray:
    """Particle Cauchy and couple stresses of a snapshot (module notes).

    Parameters
    ----------
    snapshot : Snapshot
    arm : {"half-branch", "contact"}
    volume : {"cell", "solid"}

    Returns
    -------
    ndarray, shape (N, 6) in 2D or (N, 18) in 3D
        In the order of :func:`grainpolar.micropolar.component_names`
        (branch index first) [force/length^(d-1), force/length^(d-2);
        with ``volume="solid"`` per length^3].
    """
    _check("arm", arm, ARMS)
    V = stress_volumes(snapshot.packing, volume)
    p, c, F = snapshot.packing, snapshot.contacts, snapshot.forces
    if arm == "half-branch":
        S = particle_stresses(p, c, F)  # eqn 31 as every solver reports it: divided by V^a = v^a / n
        return S if volume == "cell" else S * (p.particle_volumes / V)[:, None]
    return _arm_sums(p, c, F, arm) / V[:, None]


def average_stress(snapshot: Snapshot, stresses: np.ndarray, volume: str = "cell") -> np.ndarray:
    """Assembly average ``(1/V) sum_a V^a S^a`` with the volumes the stresses were divided by, shape (6,) or (18,)."""
    V = stress_volumes(snapshot.packing, volume)
    return V @ stresses / snapshot.packing.volume


def virial_pressure(snapshot: Snapshot) -> tuple[np.ndarray, float]:
    """The contacts' virial as LAMMPS ``compute pressure`` reports it (static part, compression positive).

    Returns
    -------
    tensor : ndarray, shape (d, d)
        ``P_ab = -(1/V) sum_c l_a f_b`` over the box volume V [force/length^(d-1)].
    pressure : float
        ``P_aa / d``.
    """
    c, d = snapshot.contacts, snapshot.dim
    f = snapshot.forces[:, :d]
    P = -(c.branch.T @ f) / snapshot.packing.volume
    return P, float(np.trace(P) / d)


def unbalanced(snapshot: Snapshot) -> np.ndarray:
    """Net contact force and moment on each particle, shape (N, 3) or (N, 6) (zero in static equilibrium).

    :func:`grainpolar.dem.out_of_balance` with the wall contacts of
    :attr:`Snapshot.boundary` as the external forces (and their moments about
    the centre); body forces (gravity) and walls the file does not list are
    not in it.
    """
    p = snapshot.packing
    ext = np.zeros((p.n, p.dofs_per_particle))
    b = snapshot.boundary
    if b is not None and b.n:
        d = p.dim
        arm = b.point - p.centres[b.rows]
        if d == 2:
            about = b.couple[:, 0] + arm[:, 0] * b.force[:, 1] - arm[:, 1] * b.force[:, 0]
            cols = [b.force[:, 0], b.force[:, 1], about]
        else:
            about = b.couple + np.cross(arm, b.force)
            cols = [b.force[:, k] for k in range(3)] + [about[:, k] for k in range(3)]
        for k, v in enumerate(cols):
            ext[:, k] += np.bincount(b.rows, weights=v, minlength=p.n)
    return out_of_balance(p, snapshot.contacts, snapshot.forces, ext)


def stress_summary(snapshot: Snapshot, stresses: np.ndarray, arm: str, volume: str, net: np.ndarray) -> dict:
    """The content of ``summary.json`` of ``grainpolar stress`` (JSON-ready).

    Keys: ``forces`` (file), ``format``, ``dim``, ``n_particles``,
    ``n_contacts``, ``contacts_left_out``, ``contacts_merged``,
    ``boundary_contacts`` (wall contacts taken as external forces),
    ``timestep``, ``has_moments``, ``contact_points`` (``"file"`` or
    ``"line of centres"``), ``arm``, ``volume``, ``box_volume``,
    ``periodic`` (the axes along which the box is a periodic cell, e.g.
    ``["x", "y"]``; empty when its sides are walls), ``average_stress`` (component name -> value), ``virial`` (LAMMPS
    ``pressure_tensor`` rows, ``pressure``, and ``average_minus_virial``, the
    largest ``|s_avg + P|`` over the Cauchy components), ``unbalanced``
    (largest net force and moment with the particle ids, the mean contact
    force, ``max_force_ratio`` and YADE's ``unbalancedForce`` ratio
    ``mean |net force| / mean |contact force|``).
    """
    p, d = snapshot.packing, snapshot.dim
    names = component_names(d)
    avg = average_stress(snapshot, stresses, volume)
    P, pressure = virial_pressure(snapshot)
    sig = avg[: d * d].reshape(d, d)
    fmag = np.linalg.norm(snapshot.forces[:, :d], axis=1)
    nf = np.linalg.norm(net[:, :d], axis=1)
    nm = np.abs(net[:, 2]) if d == 2 else np.linalg.norm(net[:, 3:], axis=1)
    mean_f = float(fmag.mean()) if fmag.size else 0.0
    kf = int(np.argmax(nf)) if nf.size else None
    km = int(np.argmax(nm)) if nm.size else None
    return {
        "forces": snapshot.source,
        "format": snapshot.format,
        "dim": int(d),
        "n_particles": int(p.n),
        "n_contacts": int(snapshot.contacts.n),
        "contacts_left_out": int(snapshot.left_out),
        "contacts_merged": int(snapshot.merged),
        "boundary_contacts": 0 if snapshot.boundary is None else int(snapshot.boundary.n),
        "timestep": None if snapshot.timestep is None else float(snapshot.timestep),
        "has_moments": bool(snapshot.has_moments),
        "contact_points": "file" if snapshot.has_points else "line of centres",
        "arm": arm,
        "volume": volume,
        "box_volume": float(p.volume),
        "periodic": [a for a, on in zip("xyz", p.periodic) if on],
        "average_stress": {n: float(v) for n, v in zip(names, avg)},
        "virial": {"convention": "LAMMPS compute pressure, static part: P_ab = -(1/V) sum_c l_a f_b",
                   "pressure_tensor": P.tolist(), "pressure": pressure,
                   "average_minus_virial": float(np.abs(sig + P).max()) if P.size else 0.0},
        "unbalanced": {
            "max_force": float(nf[kf]) if kf is not None else 0.0,
            "max_force_id": int(p.ids[kf]) if kf is not None else None,
            "max_moment": float(nm[km]) if km is not None else 0.0,
            "max_moment_id": int(p.ids[km]) if km is not None else None,
            "mean_contact_force": mean_f,
            "max_force_ratio": float(nf[kf] / mean_f) if kf is not None and mean_f > 0 else None,
            "unbalanced_force": float(nf.mean() / mean_f) if nf.size and mean_f > 0 else None,
        },
    }
