"""The per-contact state of a contact law: movements since the reference, forces, flags."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["ContactState", "initial_state"]


@dataclass(frozen=True, eq=False)
class ContactState:
    """State of C contacts, all in the contact frame (see :mod:`grainpolar.laws.law`).

    Attributes
    ----------
    total : ndarray, shape (C, m)
        Relative movement since the reference ``D_loc`` [length, rad].
    plastic : ndarray, shape (C, m)
        Its inelastic part: slip (tangential), plastic rolling and twisting
        rotations, and what an open contact moved while open; the normal entry
        is always 0.  Elastic part = ``total - plastic``.
    forces : ndarray, shape (C, m)
        Contact force and moment on particle ``i`` (tension positive) [force, force*length].
    open, sliding, rolling, twisting : ndarray of bool, shape (C,)
        Open (no-tension), sliding on the Coulomb cone, rolling and twisting
        on their plastic limits (only for closed contacts).
    """

    total: np.ndarray
    plastic: np.ndarray
    forces: np.ndarray
    open: np.ndarray
    sliding: np.ndarray
    rolling: np.ndarray
    twisting: np.ndarray

    @property
    def n(self) -> int:
        return self.total.shape[0]

    @property
    def elastic(self) -> np.ndarray:
        """Elastic relative movement ``total - plastic``, shape (C, m)."""
        return self.total - self.plastic

    def subset(self, keep) -> "ContactState":
        """The state of the contacts ``keep`` (mask or indices)."""
        return ContactState(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))

    def copy(self) -> "ContactState":
        return replace(self, **{f: getattr(self, f).copy() for f in self.__dataclass_fields__})


def initial_state(n_contacts: int, dim: int) -> ContactState:
    """The reference state: no movement, no force, every contact closed and sticking."""
    m = 3 if dim == 2 else 6
    z = np.zeros((n_contacts, m))
    f = np.zeros(n_contacts, dtype=bool)
    return ContactState(total=z, plastic=z.copy(), forces=z.copy(), open=f, sliding=f.copy(), rolling=f.copy(),
                        twisting=f.copy())
