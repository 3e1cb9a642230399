"""The incremental static DEM: contact laws that slide, open and roll, loaded in stages of steps.

Packing -> contacts -> laws -> stepping: :func:`solve_steps` runs
:class:`Stage` s (loads ramped by a load factor, supports and a
:class:`RigidFooting` ramped by displacement control) with Newton iterations
on the consistent tangent, automatic step cutting, limit-point detection
under load control and an energy account per step (:class:`StepTable`,
:func:`write_steps_csv`).
"""

from .solve import MechanismWarning, SteppingResult, solve_steps
from .stages import GravityLoad, RigidFooting, Stage, gravity_vector
from .system import TangentSolver, assemble_tangent
from .table import COLUMNS, StepTable, write_steps_csv

__all__ = [
    "Stage",
    "RigidFooting",
    "GravityLoad",
    "gravity_vector",
    "solve_steps",
    "SteppingResult",
    "MechanismWarning",
    "StepTable",
    "COLUMNS",
    "write_steps_csv",
    "assemble_tangent",
    "TangentSolver",
]
