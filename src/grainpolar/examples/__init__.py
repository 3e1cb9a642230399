"""Shipped examples: ``chang-ma`` (the paper's section 4), ``footing-3d``, and the nonlinear
``biaxial`` and ``strip-footing`` (contact laws, loading past the peak; they take ``quick=True``).

Each example module provides ``CASE_TEXT`` (the shipped case file) and
``run(out_dir, force=False, progress=None, ...) -> dict`` writing all its
outputs atomically into ``out_dir``.
"""

from __future__ import annotations

import importlib

__all__ = ["EXAMPLES", "example_module", "case_text"]

#: example name -> module
EXAMPLES = {"chang-ma": "chang_ma", "footing-3d": "footing_3d", "biaxial": "biaxial", "strip-footing": "strip_footing"}


def example_module(name: str):
    """The module of a shipped example.

    Raises
    ------
    ParameterError
        For an unknown name (the known ones are listed).
    """
    from ..errors import ParameterError

    if name not in EXAMPLES:
        msg = f"unknown example {name!r}; expected one of {list(EXAMPLES)}"
        raise ParameterError(msg)
    return importlib.import_module(f".{EXAMPLES[name]}", __name__)


def case_text(name: str, **options) -> str:
    """The case file (TOML) an example runs, with the options of its ``run`` (``quick``, ``geometry``) it takes."""
    return example_module(name).case_text(**options)
