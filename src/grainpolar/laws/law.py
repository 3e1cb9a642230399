"""Contact law parameters and their per-contact constants in the contact frame.

A :class:`ContactLaw` holds what the user chooses (springs, Coulomb friction,
no-tension, rolling and twisting resistance); :meth:`ContactLaw.bind` turns it
into a :class:`BoundLaw` for one packing and contact list: the diagonal local
stiffness, the frame rotation ``R`` (local components ``D_loc = R D``) and the
caps of the cones, all as arrays with the contact on the leading axis.

Local components (the frame of :mod:`grainpolar.contacts`: ``n``, ``s``, ``t``)

* 2D, m = 3: ``(u_n, u_s, theta)``, forces ``(f_n, f_s, m)``; stiffness ``(k_n, k_s, g_t)``.
* 3D, m = 6: ``(u_n, u_s, u_t, theta_n, theta_s, theta_t)``, forces
  ``(f_n, f_s, f_t, m_n, m_s, m_t)``; stiffness ``(k_n, k_s, k_t, g_n, g_s, g_t)``.

Signs as in :mod:`grainpolar.kinematics`: ``u_n > 0`` separates the particles
and ``f_n > 0`` is tension; the compressive normal force is ``p = -f_n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..contacts import Contacts
from ..errors import ParameterError
from ..packing import Packing
from ..springs import Springs
from .hertz import HertzMindlin, hertz_constants

__all__ = ["ContactLaw", "BoundLaw", "components"]


def components(dim: int) -> dict[str, list[int]]:
    """Local component indices of each part of the law.

    Returns
    -------
    dict
        ``normal``, ``tangential`` (sliding), ``rolling`` and ``twisting``
        (empty in 2D) -> list of indices into the m local components.
    """
    if dim == 2:
        return {"normal": [0], "tangential": [1], "rolling": [2], "twisting": []}
    return {"normal": [0], "tangential": [1, 2], "rolling": [4, 5], "twisting": [3]}


def _coefficient(value, name: str, allow_none: bool) -> float:
    if value is None and allow_none:
        return math.inf
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        msg = f"contact law {name}: expected a number >= 0 (or inf), got {value!r}"
        raise ParameterError(msg) from exc
    if math.isnan(v) or v < 0:
        msg = f"contact law {name}: expected a number >= 0 (or inf), got {value!r}"
        raise ParameterError(msg)
    return v


@dataclass(frozen=True)
class ContactLaw:
    """Elastic springs with optional Coulomb sliding, no-tension opening and rolling resistance.

    Every option is off by default, so the default law is the linear spring
    law of :func:`grainpolar.springs.contact_stiffness`.

    Parameters
    ----------
    springs : Springs
        Stiffness ``k_n, k_s (, k_t)`` [force/length] and ``g_t (, g_n, g_s)``
        [force*length/rad], as for the linear DEM.
    friction : float
        Coulomb coefficient ``mu >= 0``: ``|f_s| <= mu p`` (2D) or
        ``|(f_s, f_t)| <= mu p`` (3D circular cone), ``p = max(-f_n, 0)``.
        ``inf`` (default): no sliding.  A contact in tension (``tension=True``,
        ``f_n > 0``) has ``p = 0`` and carries no shear when ``mu`` is finite.
    tension : bool, optional
        ``True`` (default with springs): the normal spring also pulls.
        ``False`` (default, and the only choice, with ``hertz``): a contact
        with ``u_n > 0`` is open and carries nothing (shear and moments
        included); its elastic tangential and rotational movements are reset, so
        it closes again with no shear.
    rolling : float or None
        ``eta >= 0``: elastic-perfectly plastic rolling resistance
        ``|m_r| <= eta r* p`` (EPSD model, Ai et al. 2011; YADE's CohFrictMat
        ``etaRoll``), ``r* = 2 r_i r_j / (r_i + r_j)`` the harmonic mean radius.
        ``None`` (default) or ``inf``: the rotation spring never yields.
    twisting : float or None
        3D: ``eta_t``: ``|m_n| <= eta_t r* p`` for the twisting moment.
    hertz : HertzMindlin, optional
        Hertz normal and no-slip Mindlin tangential stiffness
        (:mod:`grainpolar.laws.hertz`) instead of the springs' ``k_n, k_s (, k_t)``;
        the rotation springs ``g`` stay.  The reference is pre-stressed: each
        contact starts at its overlap in the packing, ``delta_0 = max(r_i + r_j
        - |l|, 0)``, carrying ``p_0 = (4/3) E* sqrt(R) delta_0^(3/2)``; the
        first step's equilibrium includes these forces (see
        :func:`grainpolar.laws.update.update_local`).  A Hertz contact opens at
        zero overlap and never pulls (``tension`` is false).
    reach : float
        Pairs that are not contacts of the packing but whose centres are
        within ``(1 + reach)(r_i + r_j)`` are watched (``tension=False``,
        springs only; :func:`grainpolar.laws.gaps.with_watched_pairs`): each
        carries nothing until its gap ``g`` closes (its normal movement reaches
        ``-g``), then acts by this law, and opens again when its particles
        part.  0 (default): the contact network is fixed, and particles may
        pass through neighbours they had no contact with.
    """

    springs: Springs
    friction: float = math.inf
    tension: bool | None = None
    rolling: float | None = None
    twisting: float | None = None
    hertz: HertzMindlin | None = None
    reach: float = 0.0

    def __post_init__(self):
        if not isinstance(self.springs, Springs):
            msg = f"contact law springs: expected a grainpolar.Springs, got {type(self.springs).__name__}"
            raise ParameterError(msg)
        object.__setattr__(self, "friction", _coefficient(self.friction, "friction", False))
        object.__setattr__(self, "rolling", _coefficient(self.rolling, "rolling", True))
        object.__setattr__(self, "twisting", _coefficient(self.twisting, "twisting", True))
        if self.tension is None:
            object.__setattr__(self, "tension", self.hertz is None)
        if not isinstance(self.tension, (bool, np.bool_)):
            msg = f"contact law tension: expected true or false, got {self.tension!r}"
            raise ParameterError(msg)
        if self.hertz is not None:
            if not isinstance(self.hertz, HertzMindlin):
                msg = f"contact law hertz: expected a grainpolar.laws.HertzMindlin, got {type(self.hertz).__name__}"
                raise ParameterError(msg)
            if self.tension:
                msg = ("contact law hertz: a Hertz-Mindlin contact carries no tension (its force is zero at zero "
                       "overlap); leave tension out or set it False")
                raise ParameterError(msg)
        reach = _coefficient(self.reach, "reach", False)
        if not math.isfinite(reach):
            raise ParameterError(f"contact law reach: expected a finite number >= 0, got {self.reach!r}")
        object.__setattr__(self, "reach", reach)
        if reach > 0 and (self.tension or self.hertz is not None):
            msg = ("contact law reach: watched pairs close when their gap does and open again, so they need "
                   "tension = false and linear springs (not hertz)")
            raise ParameterError(msg)

    @property
    def linear(self) -> bool:
        """True when the law is the linear spring law (nothing slides, opens or rolls)."""
        return (self.tension and self.hertz is None and math.isinf(self.friction) and math.isinf(self.rolling)
                and math.isinf(self.twisting))

    def bind(self, packing: Packing, contacts: Contacts, watched=None) -> "BoundLaw":
        """Per-contact constants of this law for a packing's contacts.

        Parameters
        ----------
        packing : Packing
        contacts : Contacts
        watched : ndarray of bool, shape (C,), optional
            The contacts that are watched pairs (see ``reach``): their normal
            movement is counted from their gap, ``max(contacts.gap, 0)``.

        Raises
        ------
        ParameterError
            For spring constants of the wrong length or value.
        """
        d = contacts.dim
        C = contacts.n
        v = self.springs.values(C, d)
        names = ("kn", "ks", "gt") if d == 2 else ("kn", "ks", "kt", "gn", "gs", "gt")
        stiffness = np.stack([v[nm] for nm in names], axis=1)
        R = contact_frames_of(contacts)
        ri, rj = packing.radii[contacts.i], packing.radii[contacts.j]
        rstar = 2.0 * ri * rj / (ri + rj)
        overlap0 = scale = None
        if self.hertz is not None:
            overlap0, scale, kn, kt = hertz_constants(self.hertz, ri, rj, contacts.gap)
            stiffness[:, 0] = kn
            stiffness[:, 1:d] = kt[:, None]
        return BoundLaw(
            dim=d,
            stiffness=stiffness,
            frame=R,
            friction=self.friction,
            tension=bool(self.tension),
            roll_cap=self.rolling * rstar if math.isfinite(self.rolling) else None,
            twist_cap=self.twisting * rstar if (d == 3 and math.isfinite(self.twisting)) else None,
            rstar=rstar,
            overlap0=overlap0,
            overlap_scale=scale,
            gap=None if watched is None else np.where(np.asarray(watched, bool), np.maximum(contacts.gap, 0.0), 0.0),
        )


def contact_frames_of(contacts: Contacts) -> np.ndarray:
    """``R`` of each contact (``D_loc = R D``), shape (C, m, m): rows the normal and the tangents.

    2D: ``(n, s)`` on the movements and 1 on the rotation; 3D: ``(n, s, t)`` on both the
    movements and the rotations.
    """
    d, C = contacts.dim, contacts.n
    m = 3 if d == 2 else 6
    R = np.zeros((C, m, m))
    if d == 2:
        R[:, 0, :2] = contacts.normal
        R[:, 1, :2] = contacts.tangents[:, 0]
        R[:, 2, 2] = 1.0
    else:
        Q = np.concatenate([contacts.normal[:, None, :], contacts.tangents], axis=1)  # rows n, s, t
        R[:, :3, :3] = Q
        R[:, 3:, 3:] = Q
    return R


@dataclass(frozen=True, eq=False)
class BoundLaw:
    """A :class:`ContactLaw` at C given contacts.

    Attributes
    ----------
    dim : int
    stiffness : ndarray, shape (C, m)
        Diagonal local stiffness (see the module docstring for the order).
    frame : ndarray, shape (C, m, m)
        Orthonormal rotation ``R`` with ``D_loc = R D``, ``F = R^T F_loc``.
    friction : float
        ``mu`` (``inf``: no sliding).
    tension : bool
    roll_cap, twist_cap : ndarray, shape (C,), or None
        ``eta r*`` and ``eta_t r*`` [length]; None when the spring never yields.
    rstar : ndarray, shape (C,)
        Harmonic mean radius ``2 r_i r_j / (r_i + r_j)`` [length].
    overlap0 : ndarray, shape (C,), or None
        Hertz-Mindlin only: the reference overlap ``delta_0`` [length]; the
        overlap is ``delta = delta_0 - u_n``.  Its normal and tangential
        ``stiffness`` are then the tangents at the overlap ``overlap_scale``
        (:func:`grainpolar.laws.hertz.hertz_constants`).
    overlap_scale : float or None
        Hertz-Mindlin only: that scale ``s`` [length].
    gap : ndarray, shape (C,), or None
        Springs without tension only: the gap ``g >= 0`` a contact closes at
        (watched pairs; 0 for the packing's contacts) [length]; the normal
        force is ``k_n (u_n + g)`` while ``u_n + g <= 0``.  None: all 0.
    """

    dim: int
    stiffness: np.ndarray
    frame: np.ndarray
    friction: float
    tension: bool
    roll_cap: np.ndarray | None
    twist_cap: np.ndarray | None
    rstar: np.ndarray
    overlap0: np.ndarray | None = None
    overlap_scale: float | None = None
    gap: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.stiffness.shape[0]

    def normal_opening(self, total: np.ndarray) -> np.ndarray:
        """``u_n + g`` of each contact (the gap counted in) from the movements ``total`` (C, m) [length], (C,)."""
        return total[:, 0] if self.gap is None else total[:, 0] + self.gap

    @property
    def hertz(self) -> bool:
        """True for Hertz-Mindlin stiffness (normal and tangential springs depend on the overlap)."""
        return self.overlap0 is not None

    def isotropic_cones(self) -> str | None:
        """None when every yielding cone's components share one stiffness, else what differs.

        The circular 3D cones need ``k_s = k_t`` (friction) and ``g_s = g_t``
        (rolling) for the potential of :mod:`grainpolar.laws.potential`.
        """
        if self.dim == 2:
            return None
        k = self.stiffness
        for limit, a, b, names in ((self.friction, 1, 2, ("ks", "kt")), (self.roll_cap, 4, 5, ("gs", "gt"))):
            finite = limit is not None and not (np.ndim(limit) == 0 and np.isinf(limit))
            if finite and not np.allclose(k[:, a], k[:, b], rtol=1e-12, atol=0.0):
                c = int(np.flatnonzero(~np.isclose(k[:, a], k[:, b], rtol=1e-12, atol=0.0))[0])
                return f"{names[0]} = {float(k[c, a])!r} and {names[1]} = {float(k[c, b])!r} at contact {c}"
        return None

    def to_local(self, generalized: np.ndarray) -> np.ndarray:
        """Global ``(C, m)`` relative movements or forces in the contact frame."""
        return np.einsum("cab,cb->ca", self.frame, generalized)

    def to_global(self, local: np.ndarray) -> np.ndarray:
        """Contact-frame ``(C, m)`` vectors in global components (``R^T v``)."""
        return np.einsum("cba,cb->ca", self.frame, local)

    def tangent_to_global(self, local: np.ndarray) -> np.ndarray:
        """Contact-frame tangents ``(C, m, m)`` in global components (``R^T K R``)."""
        return np.einsum("cba,cbd,cde->cae", self.frame, local, self.frame, optimize=True)
