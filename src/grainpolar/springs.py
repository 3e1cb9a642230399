"""Contact springs and the generalized contact stiffness K^c (eqns 5-8)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contacts import Contacts
from .errors import ParameterError

__all__ = ["Springs", "contact_stiffness"]

_NAMES_2D = ("kn", "ks", "gt")
_NAMES_3D = ("kn", "ks", "kt", "gn", "gs", "gt")


@dataclass(frozen=True)
class Springs:
    """Spring constants at the contacts.

    Each constant is a scalar or an array of shape (C,), one per contact.

    Parameters
    ----------
    kn, ks, kt : float or array_like
        Stretch springs along n, s, t [force/length].  ``kt`` defaults to ``ks``.
    gn, gs, gt : float or array_like
        Rotation springs about n, s, t [force*length/rad].  In 2D only ``gt``
        (rotation about x3) acts; ``gn, gs`` default to ``gt`` in 3D.

    Notes
    -----
    In 2D the springs that act are ``k_n`` (along n), ``k_s`` (in-plane
    tangent s) and ``g_t`` (rotation about x3).
    """

    kn: float | np.ndarray
    ks: float | np.ndarray
    gt: float | np.ndarray = 0.0
    kt: float | np.ndarray | None = None
    gn: float | np.ndarray | None = None
    gs: float | np.ndarray | None = None

    def values(self, n_contacts: int, dim: int, broadcast: bool = True) -> dict[str, np.ndarray]:
        """The constants as arrays of shape (C,), checked.

        With ``broadcast=False`` a constant given as a scalar stays a 0-d array
        (for kernels that need not gather it per contact).

        Raises
        ------
        ParameterError
            For a wrong length, a NaN or a negative value, or ``kn <= 0``.
        """
        raw = {
            "kn": self.kn,
            "ks": self.ks,
            "kt": self.ks if self.kt is None else self.kt,
            "gn": self.gt if self.gn is None else self.gn,
            "gs": self.gt if self.gs is None else self.gs,
            "gt": self.gt,
        }
        out = {}
        for name in _NAMES_2D if dim == 2 else _NAMES_3D:
            v = np.asarray(raw[name], dtype=float)
            if v.ndim == 0 and broadcast:
                v = np.full(n_contacts, float(v))
            if v.shape != (n_contacts,) and not (v.ndim == 0 and not broadcast):
                msg = f"spring constant {name}: expected a scalar or {n_contacts} values (one per contact), got shape {v.shape}"
                raise ParameterError(msg)
            if not np.all(np.isfinite(v)) or np.any(v < 0) or (name == "kn" and np.any(v == 0)):
                need = "> 0" if name == "kn" else ">= 0"
                flat = np.atleast_1d(v)  # a scalar stays 0-d with broadcast=False
                bad = flat[~(np.isfinite(flat) & (flat > 0 if name == "kn" else flat >= 0))][0]
                msg = f"spring constant {name} must be finite and {need}, got {bad}"
                raise ParameterError(msg)
            out[name] = v
        return out


def contact_stiffness(contacts: Contacts, springs: Springs) -> np.ndarray:
    """Generalized contact stiffness K^c in global coordinates (eqn 8).

    Parameters
    ----------
    contacts : Contacts
    springs : Springs

    Returns
    -------
    ndarray, shape (C, 3, 3) in 2D or (C, 6, 6) in 3D
        2D: ``[[k, 0], [0, g_t]]`` with ``k = k_n nn + k_s ss`` (2x2).
        3D: ``[[k, 0], [0, g]]`` with ``k = k_n nn + k_s ss + k_t tt`` and
        ``g = g_n nn + g_s ss + g_t tt`` (eqns 5, 6).  Units: force/length in
        the k block, force*length/rad in the g block.
    """
    d = contacts.dim
    v = springs.values(contacts.n, d)
    n = contacts.normal
    s = contacts.tangents[:, 0]
    nn = n[:, :, None] * n[:, None, :]
    ss = s[:, :, None] * s[:, None, :]
    if d == 2:
        K = np.zeros((contacts.n, 3, 3))
        K[:, :2, :2] = v["kn"][:, None, None] * nn + v["ks"][:, None, None] * ss
        K[:, 2, 2] = v["gt"]
        return K
    t = contacts.tangents[:, 1]
    tt = t[:, :, None] * t[:, None, :]
    K = np.zeros((contacts.n, 6, 6))
    K[:, :3, :3] = v["kn"][:, None, None] * nn + v["ks"][:, None, None] * ss + v["kt"][:, None, None] * tt
    K[:, 3:, 3:] = v["gn"][:, None, None] * nn + v["gs"][:, None, None] * ss + v["gt"][:, None, None] * tt
    return K
