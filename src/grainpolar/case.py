"""Case files: a TOML description of a boundary value problem, and its runner.

A case file names the packing, the contact springs, the supports, the loads,
the methods to solve with and where the results go::

    [packing]
    file = "packing.csv"          # relative to the case file
    contact_tolerance = 0.01
    side_tolerance = 0.05

    [springs]
    kn = 1000.0
    ks = 400.0
    gt = 100.0

    [[support]]
    side = "bottom"
    ux = 0.0
    uy = 0.0

    [[load]]
    kind = "pressure"
    side = "top"
    from = 0.0
    to = 1.33
    value = 75.0

    [solve]
    methods = ["dem"]

    [output]
    dir = "results"

Optional keys beyond these: a top-level ``title``; in ``[packing]``
``format`` (else from the file suffix), ``dim`` (2 or 3, for files that
always carry z), ``contacts`` (an explicit ``i,j`` contact list), ``box``
(4 or 6 numbers) and ``rattlers`` (``"remove"`` or ``"error"``); in
``[springs]`` the 3D constants ``kt gn gs``; ``[solve] solver`` and
``rtol``; ``[mfem]`` ``elements order mesh kinematics supports``.

A ``[contact]`` table (``friction tension rolling twisting``) or ``[[stage]]``
tables (``name steps factor max_cuts law release``, ``[[stage.load]]`` with
``kind = "gravity"`` too, ``[[stage.support]]``, ``[stage.footing]``) make a
*nonlinear* case, which ``"dem"`` solves step by step
(:mod:`grainpolar.cases.steps`); see the user guide.

:func:`load_case` parses and validates the file (types, value ranges, key
names, list lengths) and resolves its paths; it reads nothing else.  The
checks that need the packing (side and DOF names against its dimension,
particle rows in range, pressure intervals inside the side, sides with no
particles) run when the packing is first used: :meth:`Case.validate`,
called by :func:`run_case`.  Every problem is a
:class:`~grainpolar.errors.CaseError` with a one-line message naming the key
(``support[1].uy``; arrays of tables are counted from 0), what was expected
and what was found.

Methods
-------
:data:`METHODS` maps a method name to ``fn(case, packing, contacts) ->
DemResult``.  ``"dem"`` is built in; the MFEM adds ``"mfem"`` and
``"mfem-no-rotation"`` with :func:`register_method`.

Settlement
----------
Each result carries a *settlement*: with a pressure load, the inward
displacement (along the side's inward normal) of the loaded particle
nearest the start ``from`` of the **first** pressure load, i.e. under the
load at its start, as the paper reads it on the centre line
(:meth:`~grainpolar.boundary.PressureLoad.settlement_particle`), and beside
it the load-weighted settlement ``sum f.u / sum |f|`` of that load.  With no
pressure load, among the particles of the first force load, the
displacement along that particle's load direction with the largest
magnitude (positive when the particle moves with its force).  With neither
(or a first force load with moments only) it is None.

(The code lives in :mod:`grainpolar.cases`: ``schema``, ``case``, ``run``;
this module re-exports it under its old name.)
"""

from __future__ import annotations

from .cases.registry import METHODS, register_method
from .cases.schema import _SECTIONS, _keys, KNOWN_SOLVERS, CaseSpec, CaseWarning  # noqa: F401  (_SECTIONS, _keys: tests)
from .cases.case import Case, case_from_dict, load_case
from .cases.run import CaseResult, Settlement, case_steps, run_case, settlement  # noqa: F401

__all__ = [
    "METHODS",
    "KNOWN_SOLVERS",
    "CaseWarning",
    "Case",
    "CaseResult",
    "Settlement",
    "CaseSpec",
    "load_case",
    "case_from_dict",
    "register_method",
    "run_case",
    "case_steps",
]
