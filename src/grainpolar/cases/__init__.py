"""Case files: the schema (:mod:`.schema`), the :class:`Case` object (:mod:`.case`), the runner (:mod:`.run`).

:mod:`grainpolar.case` re-exports everything here under its old name.
"""

from .registry import METHODS, register_method
from .schema import KNOWN_SOLVERS, CaseSpec, CaseWarning
from .case import Case, case_from_dict, load_case
from .run import CaseResult, Settlement, case_steps, run_case, settlement

__all__ = ["METHODS", "KNOWN_SOLVERS", "CaseWarning", "Case", "CaseResult", "Settlement", "CaseSpec", "load_case",
           "case_from_dict", "register_method", "run_case", "case_steps", "settlement"]
