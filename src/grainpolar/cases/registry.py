"""The registry of solution methods a case names in ``[solve] methods``."""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["METHODS", "register_method"]

Method = Callable[..., Any]  # fn(case, packing, contacts) -> DemResult

#: Registered solution methods: name -> ``fn(case, packing, contacts) -> DemResult``.
METHODS: dict[str, Method] = {}


def register_method(name: str, fn: Method | None = None):
    """Register a solution method (usable as a decorator).

    Parameters
    ----------
    name : str
        The name used in ``[solve] methods`` and ``--methods``.
    fn : callable, optional
        ``fn(case, packing, contacts) -> DemResult``.
    """

    def deco(f):
        METHODS[name] = f
        return f

    return deco(fn) if fn is not None else deco

