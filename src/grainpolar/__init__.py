"""grainpolar: a micromechanical micropolar continuum for granular packings.

The pipeline reads off the module names::

    Packing -> Contacts -> (micropolar | dem | mfem) -> results -> io / plots / report
"""

from .errors import GrainpolarError
from .packing import Packing

__version__ = "0.1.0"

__all__ = ["GrainpolarError", "Packing", "__version__"]
