"""grainpolar: a micromechanical micropolar continuum for granular packings.

The pipeline reads off the module names::

    Packing -> Contacts -> (micropolar | dem | mfem) -> results -> io / plots / report

The most used names are re-exported here; plotting and reports are imported
on use (``grainpolar.plots``, ``grainpolar.report``) so that the core needs
only numpy and scipy.
"""

from . import io, mfem
from .boundary import PointLoad, PressureLoad, Support
from .contacts import Contacts, contacts_from_pairs, detect_contacts
from .dem import DemResult, solve_dem, solve_dem_cases
from .errors import GrainpolarError
from .mfem.method import MfemResult, solve_mfem
from .micropolar import assembly_tensor, constitutive_tensors, particle_stresses
from .packing import Packing
from .springs import Springs

__version__ = "0.1.0"

__all__ = [
    "io",
    "mfem",
    "Packing",
    "Contacts",
    "detect_contacts",
    "contacts_from_pairs",
    "Springs",
    "Support",
    "PressureLoad",
    "PointLoad",
    "solve_dem",
    "solve_dem_cases",
    "DemResult",
    "solve_mfem",
    "MfemResult",
    "constitutive_tensors",
    "assembly_tensor",
    "particle_stresses",
    "GrainpolarError",
    "__version__",
]
