"""Memory the machine can give: checked before a large allocation, not after it fails."""

from __future__ import annotations

import os

from .errors import ResourceError

__all__ = ["available_memory", "require_memory"]


def available_memory() -> float | None:
    """Bytes a new allocation can get now, or None when the platform does not say.

    ``MemAvailable`` of ``/proc/meminfo`` (Linux: free memory plus the caches the
    kernel can drop), else the physical memory (``os.sysconf``).
    """
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def require_memory(what: str, needed: float, hint: str | None = None) -> None:
    """Raise :class:`~grainpolar.errors.ResourceError` when ``needed`` bytes exceed what is available.

    Parameters
    ----------
    what : str
        What would need the memory, as the user asked for it (the start of the message).
    needed : float
        Estimated bytes.
    hint : str, optional
        What to change, for the message.
    """
    available = available_memory()
    if available is not None and needed > available:
        raise ResourceError(what, needed, available, hint)
