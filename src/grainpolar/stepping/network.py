"""A contact network that grows on the updated geometry: the pairs that come within reach as the packing moves.

The watched pairs of ``ContactLaw(reach=...)`` are found once, in the packing
as read.  On the updated geometry (``solve_steps(geometry="updated")``) the
packing can move by several diameters, and two particles that started
farther apart than the reach then pass through each other: on the quick
strip footing (reach 0.5, 0.4 B of settlement) 39 such pairs overlapped by up
to 2.09 radii at the end, and the footing's load fell to nothing.  After
every converged step of the law, :func:`grow` looks for the pairs within
``(1 + reach)(r_i + r_j)`` of each other at the moved packing that are not
yet in the network, and adds them as watched pairs (open, carrying nothing,
their gap the one they have now), as a dynamic DEM's collider does.  The
network never shrinks: a pair that moved apart stays, open.
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from ..contacts import Contacts, contacts_from_pairs
from ..laws.gaps import _not_among, moved_pairs
from ..laws.state import ContactState
from ..packing import Packing

__all__ = ["grow", "merged_network", "missed", "new_pairs"]


def _joined(old, new, order):
    """A dataclass of per-contact arrays (leading dimension C): ``old``'s and ``new``'s rows, taken in ``order``.

    The fields that are not per-contact arrays (the law's friction, dimension, ...) are ``old``'s; a
    per-contact field that is None in ``old`` only is 0 there (the gaps of a network that had no watched
    pair).
    """
    out = {}
    for f in fields(old):
        a, b = getattr(old, f.name), getattr(new, f.name)
        if not isinstance(b, np.ndarray) or b.ndim == 0:
            continue
        if a is None:
            a = np.zeros((order.size - b.shape[0],) + b.shape[1:], dtype=b.dtype)
        out[f.name] = np.concatenate([a, b])[order]
    return replace(old, **out)


def _new_state(C: int, m: int) -> ContactState:
    """The state of C pairs that have just come within reach: open, nothing moved, nothing carried."""
    z = np.zeros((C, m))
    f = np.zeros(C, dtype=bool)
    return ContactState(total=z, plastic=z.copy(), forces=z.copy(), open=np.ones(C, dtype=bool), sliding=f,
                        rolling=f.copy(), twisting=f.copy())


def new_pairs(sysm, U: np.ndarray):
    """The pairs within reach at the packing moved by ``U`` (the solved DOFs) that are not in the network.

    One search of the moved packing a step: the stepping cuts a step that makes some of them touch or
    overlap (:func:`missed`), and :func:`grow` adds them after a step it keeps.  Detached particles are not
    looked at.

    Returns
    -------
    i, j : ndarray of int, shape (K,)
        Solved particle rows, sorted by pair.
    distance : ndarray, shape (K,)
        Their distances at the moved packing [length].
    """
    n = sysm.packing.n
    i, j, dist = moved_pairs(sysm.packing, U.reshape(n, sysm.ndof), 1.0 + sysm.contact_law.reach,
                             exclude=sysm.detached)
    new = _not_among(sysm.contacts, i, j, n)
    return i[new], j[new], dist[new]


def missed(sysm, found) -> int:
    """How many of the pairs ``found`` (:func:`new_pairs`) touch or overlap: a step whose particles travel farther
    than the reach closes pairs the network did not hold, and is cut (its smaller steps find them within reach
    first)."""
    i, j, dist = found
    return int((dist <= sysm.radii[i] + sysm.radii[j]).sum())


def grow(sysm, cur, found):
    """Add the pairs within reach at the moved packing to the step system; return the converged state on them.

    Called after :meth:`~grainpolar.stepping.iteration.StepSystem.update_geometry` (so its contacts are those
    of the moved packing at ``cur.U``; they are the same pairs as before it).

    Parameters
    ----------
    sysm : grainpolar.stepping.iteration.StepSystem
        Its contacts, laws, watched flags, reference movements, operator and tangent solver are extended
        and sorted by pair again (the assembly's order).
    cur : grainpolar.stepping.iteration.Converged
        The converged step, on the network before.
    found : tuple
        :func:`new_pairs` at ``cur.U``.

    Returns
    -------
    cur : Converged
        The same step on the grown network (the new pairs' forces 0: its ``P`` is unchanged).
    pairs : ndarray of int, shape (2, K)
        The new pairs as solved particle rows (K = 0: nothing changed).
    """
    from .iteration import Converged, _OperatorPattern, linear_law

    law = sysm.contact_law
    n, ndof, d = sysm.packing.n, sysm.ndof, sysm.packing.dim
    i, j, _ = found
    if not i.size:
        return cur, np.zeros((2, 0), dtype=np.int64)
    moved = Packing(sysm.packing.centres + cur.U.reshape(n, ndof)[:, :d], sysm.radii)
    extra = contacts_from_pairs(moved, i, j)
    C0, K = sysm.contacts.n, extra.n
    order = np.argsort(np.concatenate([sysm.contacts.i, extra.i]) * n + np.concatenate([sysm.contacts.j, extra.j]),
                       kind="stable")
    ones = np.ones(K, dtype=bool)
    was_active = "law" if sysm.active is sysm.law else "linear_law"
    sysm.law = _joined(sysm.law, law.bind(moved, extra, watched=ones), order)
    sysm.linear_law = _joined(sysm.linear_law, linear_law(law, moved, extra, ones), order)
    sysm.active = getattr(sysm, was_active)
    sysm.contacts = _joined(sysm.contacts, extra, order)
    sysm.watched = np.concatenate([np.zeros(C0, dtype=bool) if sysm.watched is None else sysm.watched, ones])[order]
    sysm.distance0 = np.concatenate([sysm.distance0, extra.distance])[order]
    m = sysm.law.stiffness.shape[1]
    sysm.D_ref = np.concatenate([sysm.D_ref, np.zeros((K, m))])[order]
    rows = sysm.keep_rows
    sysm.contacts_full = replace(sysm.contacts, i=rows[sysm.contacts.i], j=rows[sysm.contacts.j])
    sysm._pattern = _OperatorPattern(sysm.contacts, sysm.law.frame, n)
    sysm.L, sysm.LT = sysm._pattern.operators(sysm.contacts, sysm.law.frame)
    sysm.solver.new_graph(sysm.contacts)
    state = _joined(cur.state, _new_state(K, m), order)
    F = np.concatenate([cur.F, np.zeros((K, cur.F.shape[1]))])[order]
    return Converged(cur.U, state, F, cur.P, cur.iterations, cur.residual), np.stack([extra.i, extra.j])


def merged_network(packing: Packing, contacts: Contacts, watched, rows_i, rows_j):
    """The packing's network (``contacts``, ``watched``) with the pairs ``(rows_i, rows_j)`` added as watched pairs.

    For the results: every contact the run ended with, in the packing's rows and sorted by pair (the geometry
    that of the packing as read).

    Returns
    -------
    contacts : Contacts
    watched : ndarray of bool, shape (C,)
    """
    extra = contacts_from_pairs(packing, rows_i, rows_j)
    n = packing.n
    order = np.argsort(np.concatenate([contacts.i, extra.i]) * n + np.concatenate([contacts.j, extra.j]),
                       kind="stable")
    w = np.zeros(contacts.n, dtype=bool) if watched is None else np.asarray(watched, dtype=bool)
    return _joined(contacts, extra, order), np.concatenate([w, np.ones(extra.n, dtype=bool)])[order]
