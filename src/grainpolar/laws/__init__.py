"""Contact laws: Coulomb sliding, no-tension opening, rolling and twisting resistance;
optional Hertz-Mindlin stiffness (:mod:`grainpolar.laws.hertz`).

The data flow is packing -> contacts -> laws -> (DEM | MFEM): a
:class:`ContactLaw` is bound to a contact list (:meth:`ContactLaw.bind`), a
:class:`ContactState` holds each contact's movements, forces and flags, and
:func:`update` maps a step's increments of relative movement to the new state,
the forces and the consistent tangent.
"""

from .hertz import HertzMindlin
from .law import BoundLaw, ContactLaw, components, contact_frames_of
from .potential import caps, frozen_potential
from .state import ContactState, initial_state
from .update import dissipation, reference_state, stored_energy, tangential_stiffening, update, update_local

__all__ = [
    "ContactLaw",
    "BoundLaw",
    "HertzMindlin",
    "ContactState",
    "components",
    "contact_frames_of",
    "initial_state",
    "reference_state",
    "update",
    "update_local",
    "stored_energy",
    "dissipation",
    "tangential_stiffening",
    "caps",
    "frozen_potential",
]
